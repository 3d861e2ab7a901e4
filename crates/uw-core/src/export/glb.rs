//! Binary glTF 2.0 (`.glb`) export of a mesh (or, without triangles, a point cloud), for any
//! viewer (Blender, three.js, Windows 3D Viewer, model-viewer, ...).
//!
//! Layout per the glTF 2.0 specification: a 12-byte header (`glTF`, version 2, total length),
//! a JSON chunk padded with spaces and a BIN chunk padded with zeros, both to 4 bytes. The BIN
//! chunk holds, each at a 4-byte aligned offset: `POSITION` (f32 VEC3, with accessor `min`/`max`
//! as required), `NORMAL` (f32 VEC3), `COLOR_0` (normalised u8 VEC4, alpha 255: VEC3 u8 would
//! break the 4-byte element alignment vertex attributes need), `TEXCOORD_0` (f32 VEC2), the u32
//! indices, and the PNG texture.
//!
//! glTF is y-up with the viewer looking along −z; our camera frames are OpenCV's (y down,
//! z forward). [`GlbOptions::opencv_to_gltf`] (on by default) rotates 180° about x,
//! `(x, y, z) → (x, −y, −z)`, so the scan appears upright in front of a default viewer camera.

use crate::error::{Error, Result};
use crate::mesh::TriMesh;
use image::RgbImage;
use nalgebra::Vector3;
use serde_json::{Value, json};
use std::path::Path;

const GLB_MAGIC: u32 = 0x4654_6C67; // "glTF"
const CHUNK_JSON: u32 = 0x4E4F_534A; // "JSON"
const CHUNK_BIN: u32 = 0x004E_4942; // "BIN\0"
const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const FLOAT: u32 = 5126;
const UNSIGNED_BYTE: u32 = 5121;
const UNSIGNED_INT: u32 = 5125;

/// Options of [`encode_glb`].
#[derive(Debug, Clone, Copy)]
pub struct GlbOptions<'a> {
    /// Rotate from the OpenCV camera frame to glTF's y-up frame (see the module documentation).
    pub opencv_to_gltf: bool,
    /// Embedded base-colour texture, indexed by the mesh's UVs (needs [`TriMesh::uvs`]).
    pub texture: Option<&'a RgbImage>,
    /// The PNG file of [`Self::texture`] when the caller has it already (the `mesh.png` written
    /// beside an OBJ, say): embedded as is instead of encoding the texture again. Must be a PNG
    /// of the texture's size (checked from its header).
    pub texture_png: Option<&'a [u8]>,
}

impl Default for GlbOptions<'_> {
    fn default() -> Self {
        GlbOptions { opencv_to_gltf: true, texture: None, texture_png: None }
    }
}

fn pad4(buf: &mut Vec<u8>, byte: u8) {
    while !buf.len().is_multiple_of(4) {
        buf.push(byte);
    }
}

/// Appends one buffer view of `count` records of `rec` bytes to `bin` at a 4-byte aligned
/// offset, filled in place by `fill(i, record)` ([`super::fill_records`]), and returns its
/// index in `views`.
fn add_view(
    bin: &mut Vec<u8>,
    views: &mut Vec<Value>,
    count: usize,
    rec: usize,
    target: Option<u32>,
    fill: &(dyn Fn(usize, &mut [u8]) + Sync),
) -> usize {
    pad4(bin, 0);
    let start = bin.len();
    let mut v = json!({ "buffer": 0, "byteOffset": start, "byteLength": count * rec });
    if let Some(t) = target {
        v["target"] = json!(t);
    }
    bin.resize(start + count * rec, 0);
    super::fill_records(&mut bin[start..], rec, fill);
    views.push(v);
    views.len() - 1
}

/// PNG bytes of an 8-bit image (grey, RGB, ...): the `png` crate's fast deflate level
/// (`fdeflate`) with adaptive filters, which is what `image`'s `save` uses, spelt out so that
/// the level stays the fast one.
pub fn encode_png<P: image::PixelWithColorType<Subpixel = u8>>(
    img: &image::ImageBuffer<P, Vec<u8>>,
) -> Result<Vec<u8>> {
    use image::ImageEncoder as _;
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    let mut png = Vec::new();
    PngEncoder::new_with_quality(&mut png, CompressionType::Fast, FilterType::Adaptive)
        .write_image(img.as_raw(), img.width(), img.height(), P::COLOR_TYPE)
        .map_err(|source| Error::Image { path: "PNG (in memory)".into(), source })?;
    Ok(png)
}

/// Encodes `mesh` as GLB bytes. A mesh without triangles is written as a point primitive.
pub fn encode_glb(mesh: &TriMesh, opts: &GlbOptions) -> Result<Vec<u8>> {
    mesh.validate()?;
    if mesh.positions.is_empty() {
        return Err(Error::invalid(
            "mesh",
            "has no vertices; glTF accessors need at least one element",
        ));
    }
    if opts.texture.is_some() && mesh.uvs.is_none() {
        return Err(Error::invalid(
            "texture",
            "the mesh has no texture coordinates; set them or export without a texture",
        ));
    }
    if let Some(png) = opts.texture_png {
        let size = opts.texture.map(|t| t.dimensions());
        // PNG signature, then the IHDR chunk: length, "IHDR", width, height (big-endian).
        let header = (png.len() >= 24
            && png[..8] == *b"\x89PNG\r\n\x1a\n"
            && png[12..16] == *b"IHDR")
            .then(|| {
                (
                    u32::from_be_bytes(png[16..20].try_into().unwrap_or_default()),
                    u32::from_be_bytes(png[20..24].try_into().unwrap_or_default()),
                )
            });
        if size.is_none() || header != size {
            return Err(Error::invalid(
                "texture_png",
                format!(
                    "is not a PNG of the texture ({size:?} texture, PNG header {header:?}); give the texture's PNG with the texture, or leave it out"
                ),
            ));
        }
    }
    let flip =
        |v: &Vector3<f64>| if opts.opencv_to_gltf { Vector3::new(v.x, -v.y, -v.z) } else { *v };
    let n = mesh.positions.len();
    let mut bin: Vec<u8> = Vec::new();
    let mut views: Vec<Value> = Vec::new();
    let mut accessors: Vec<Value> = Vec::new();
    let mut attributes = serde_json::Map::new();
    let put_f32s = |r: &mut [u8], vals: &[f32]| {
        for (k, v) in vals.iter().enumerate() {
            r[4 * k..4 * k + 4].copy_from_slice(&v.to_le_bytes());
        }
    };
    // Presize for the vertex attributes and indices (the texture is appended after).
    bin.reserve(n * (12 + 12 + 4 + 8) + mesh.triangles.len() * 12 + 16);

    let f32s = |v: Vector3<f64>| [v.x as f32, v.y as f32, v.z as f32];
    let (mut lo, mut hi) = (f32s(flip(&mesh.positions[0])), f32s(flip(&mesh.positions[0])));
    for p in &mesh.positions {
        let q = f32s(flip(p));
        for k in 0..3 {
            lo[k] = lo[k].min(q[k]);
            hi[k] = hi[k].max(q[k]);
        }
    }
    let view = add_view(&mut bin, &mut views, n, 12, Some(ARRAY_BUFFER), &|i, r| {
        put_f32s(r, &f32s(flip(&mesh.positions[i])))
    });
    accessors.push(json!({
        "bufferView": view, "componentType": FLOAT, "count": n, "type": "VEC3",
        "min": lo, "max": hi,
    }));
    attributes.insert("POSITION".into(), json!(accessors.len() - 1));

    if let Some(normals) = &mesh.normals {
        let view = add_view(&mut bin, &mut views, n, 12, Some(ARRAY_BUFFER), &|i, r| {
            let q = flip(&normals[i]);
            // glTF requires unit normals; a vertex on no triangle has none, so give it +z.
            let q = if q.norm() > 0.0 { q.normalize() } else { Vector3::z() };
            put_f32s(r, &f32s(q));
        });
        accessors.push(
            json!({ "bufferView": view, "componentType": FLOAT, "count": n, "type": "VEC3" }),
        );
        attributes.insert("NORMAL".into(), json!(accessors.len() - 1));
    }
    if let Some(colors) = &mesh.colors {
        let view = add_view(&mut bin, &mut views, n, 4, Some(ARRAY_BUFFER), &|i, r| {
            let c = colors[i];
            r.copy_from_slice(&[c[0], c[1], c[2], 255]);
        });
        accessors.push(json!({
            "bufferView": view, "componentType": UNSIGNED_BYTE, "normalized": true, "count": n, "type": "VEC4",
        }));
        attributes.insert("COLOR_0".into(), json!(accessors.len() - 1));
    }
    if let Some(uvs) = &mesh.uvs {
        let view =
            add_view(&mut bin, &mut views, n, 8, Some(ARRAY_BUFFER), &|i, r| put_f32s(r, &uvs[i]));
        accessors.push(
            json!({ "bufferView": view, "componentType": FLOAT, "count": n, "type": "VEC2" }),
        );
        attributes.insert("TEXCOORD_0".into(), json!(accessors.len() - 1));
    }
    let mut primitive =
        json!({ "attributes": attributes, "mode": if mesh.triangles.is_empty() { 0 } else { 4 } });
    if !mesh.triangles.is_empty() {
        let tris = &mesh.triangles;
        let view =
            add_view(&mut bin, &mut views, tris.len(), 12, Some(ELEMENT_ARRAY_BUFFER), &|i, r| {
                for (k, v) in tris[i].iter().enumerate() {
                    r[4 * k..4 * k + 4].copy_from_slice(&v.to_le_bytes());
                }
            });
        accessors.push(json!({
            "bufferView": view, "componentType": UNSIGNED_INT, "count": mesh.triangles.len() * 3, "type": "SCALAR",
        }));
        primitive["indices"] = json!(accessors.len() - 1);
    }
    let mut doc = json!({
        "asset": { "version": "2.0", "generator": concat!("uw ", env!("CARGO_PKG_VERSION")) },
        "scene": 0,
        "scenes": [{ "nodes": [0] }],
        "nodes": [{ "mesh": 0 }],
    });
    if let Some(tex) = opts.texture {
        let owned;
        let png = match opts.texture_png {
            Some(bytes) => bytes,
            None => {
                owned = encode_png(tex)?;
                &owned[..]
            }
        };
        pad4(&mut bin, 0);
        views.push(json!({ "buffer": 0, "byteOffset": bin.len(), "byteLength": png.len() }));
        bin.extend_from_slice(png);
        let view = views.len() - 1;
        doc["images"] = json!([{ "bufferView": view, "mimeType": "image/png" }]);
        doc["samplers"] =
            json!([{ "magFilter": 9729, "minFilter": 9729, "wrapS": 33071, "wrapT": 33071 }]);
        doc["textures"] = json!([{ "source": 0, "sampler": 0 }]);
        doc["materials"] = json!([{
            "pbrMetallicRoughness": { "baseColorTexture": { "index": 0 }, "metallicFactor": 0.0, "roughnessFactor": 1.0 },
            "doubleSided": true,
        }]);
        primitive["material"] = json!(0);
    } else {
        // glTF's default material is fully metallic, which renders a scan nearly black: use a white,
        // rough dielectric; COLOR_0 multiplies its base colour.
        doc["materials"] = json!([{
            "pbrMetallicRoughness": { "baseColorFactor": [1.0, 1.0, 1.0, 1.0], "metallicFactor": 0.0, "roughnessFactor": 1.0 },
            "doubleSided": true,
        }]);
        primitive["material"] = json!(0);
    }
    pad4(&mut bin, 0);
    doc["meshes"] = json!([{ "primitives": [primitive] }]);
    doc["buffers"] = json!([{ "byteLength": bin.len() }]);
    doc["bufferViews"] = Value::Array(views);
    doc["accessors"] = Value::Array(accessors);

    let mut json_bytes = serde_json::to_vec(&doc)
        .map_err(|e| Error::Numerical(format!("glTF JSON encoding failed: {e}")))?;
    pad4(&mut json_bytes, b' ');
    let total = 12 + 8 + json_bytes.len() + 8 + bin.len();
    if total > u32::MAX as usize {
        return Err(Error::invalid(
            "mesh",
            format!("GLB would be {total} bytes, over the format's 4 GiB limit"),
        ));
    }
    let mut out = Vec::with_capacity(total);
    for v in [GLB_MAGIC, 2, total as u32, json_bytes.len() as u32, CHUNK_JSON] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out.extend_from_slice(&json_bytes);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(&CHUNK_BIN.to_le_bytes());
    out.extend_from_slice(&bin);
    Ok(out)
}

/// Writes `mesh` as a `.glb` file.
pub fn write_glb(path: impl AsRef<Path>, mesh: &TriMesh, opts: &GlbOptions) -> Result<()> {
    let path = path.as_ref();
    std::fs::write(path, encode_glb(mesh, opts)?)
        .map_err(|source| Error::Io { path: path.into(), source })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn u32_at(b: &[u8], i: usize) -> u32 {
        u32::from_le_bytes(b[i..i + 4].try_into().unwrap())
    }

    /// Splits a GLB into (JSON, BIN) after checking header, chunk types, lengths and padding.
    fn parse(b: &[u8]) -> (Value, Vec<u8>) {
        assert_eq!(u32_at(b, 0), GLB_MAGIC);
        assert_eq!(u32_at(b, 4), 2);
        assert_eq!(u32_at(b, 8) as usize, b.len());
        let jlen = u32_at(b, 12) as usize;
        assert_eq!(u32_at(b, 16), CHUNK_JSON);
        assert_eq!(jlen % 4, 0);
        let json_bytes = &b[20..20 + jlen];
        let trimmed = json_bytes.iter().rposition(|&c| c == b'}').unwrap() + 1;
        assert!(json_bytes[trimmed..].iter().all(|&c| c == b' '), "JSON padding must be spaces");
        let doc: Value = serde_json::from_slice(json_bytes).unwrap();
        let off = 20 + jlen;
        let blen = u32_at(b, off) as usize;
        assert_eq!(u32_at(b, off + 4), CHUNK_BIN);
        assert_eq!(blen % 4, 0);
        assert_eq!(off + 8 + blen, b.len());
        (doc, b[off + 8..].to_vec())
    }

    fn mesh() -> TriMesh {
        let mut m = TriMesh {
            positions: vec![
                Vector3::new(-0.1, -0.2, 0.5),
                Vector3::new(0.3, -0.2, 0.6),
                Vector3::new(0.3, 0.4, 0.7),
                Vector3::new(-0.1, 0.4, 0.55),
                Vector3::new(0.0, 0.0, 0.9),
            ],
            colors: Some(vec![[10, 20, 30]; 5]),
            uvs: Some(vec![[0.1, 0.2]; 5]),
            triangles: vec![[0, 2, 1], [0, 3, 2], [1, 2, 4]],
            normals: None,
        };
        m.compute_vertex_normals();
        m
    }

    /// Structural validity: header/chunks/padding, every buffer view 4-byte aligned and inside the
    /// buffer, buffer length = BIN length, accessor counts match the mesh, POSITION min/max equal
    /// the flipped bounds (f32), and the index data reads back as the triangles.
    #[test]
    fn glb_structure_and_min_max() {
        let m = mesh();
        let img = RgbImage::from_pixel(4, 4, image::Rgb([1, 2, 3]));
        for texture in [None, Some(&img)] {
            let b =
                encode_glb(&m, &GlbOptions { opencv_to_gltf: true, texture, texture_png: None })
                    .unwrap();
            let (doc, bin) = parse(&b);
            assert_eq!(doc["asset"]["version"], "2.0");
            assert_eq!(doc["buffers"][0]["byteLength"].as_u64().unwrap() as usize, bin.len());
            for v in doc["bufferViews"].as_array().unwrap() {
                let (o, l) = (
                    v["byteOffset"].as_u64().unwrap() as usize,
                    v["byteLength"].as_u64().unwrap() as usize,
                );
                assert_eq!(o % 4, 0);
                assert!(o + l <= bin.len());
            }
            let prim = &doc["meshes"][0]["primitives"][0];
            let acc = doc["accessors"].as_array().unwrap();
            for name in ["POSITION", "NORMAL", "COLOR_0", "TEXCOORD_0"] {
                let a = &acc[prim["attributes"][name].as_u64().unwrap() as usize];
                assert_eq!(a["count"], 5, "{name}");
            }
            let pa = &acc[prim["attributes"]["POSITION"].as_u64().unwrap() as usize];
            let min: Vec<f64> =
                pa["min"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
            let max: Vec<f64> =
                pa["max"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
            assert_eq!(min, vec![-0.1f32 as f64, -0.4f32 as f64, -0.9f32 as f64]);
            assert_eq!(max, vec![0.3f32 as f64, 0.2f32 as f64, -0.5f32 as f64]);
            let ia = &acc[prim["indices"].as_u64().unwrap() as usize];
            assert_eq!(ia["count"], 9);
            assert_eq!(ia["componentType"], UNSIGNED_INT);
            let iv = &doc["bufferViews"][ia["bufferView"].as_u64().unwrap() as usize];
            let o = iv["byteOffset"].as_u64().unwrap() as usize;
            let idx: Vec<u32> = (0..9).map(|k| u32_at(&bin, o + 4 * k)).collect();
            assert_eq!(idx, vec![0, 2, 1, 0, 3, 2, 1, 2, 4]);
            match texture {
                Some(_) => {
                    let v = &doc["bufferViews"]
                        [doc["images"][0]["bufferView"].as_u64().unwrap() as usize];
                    let o = v["byteOffset"].as_u64().unwrap() as usize;
                    let l = v["byteLength"].as_u64().unwrap() as usize;
                    let png = image::load_from_memory(&bin[o..o + l]).unwrap().to_rgb8();
                    assert_eq!(png, img);
                }
                None => assert!(doc.get("images").is_none()),
            }
        }
    }

    /// A texture given pre-encoded (`texture_png`) gives the same bytes as one encoded here;
    /// a PNG of another size, or one without its texture, is refused.
    #[test]
    fn pre_encoded_texture_is_embedded_as_is() {
        let m = mesh();
        let img = RgbImage::from_fn(6, 5, |x, y| image::Rgb([x as u8 * 40, y as u8 * 50, 7]));
        let png = encode_png(&img).unwrap();
        let own =
            encode_glb(&m, &GlbOptions { texture: Some(&img), ..Default::default() }).unwrap();
        let given = encode_glb(
            &m,
            &GlbOptions { texture: Some(&img), texture_png: Some(&png), ..Default::default() },
        )
        .unwrap();
        assert!(own == given);
        let other = encode_png(&RgbImage::new(5, 6)).unwrap();
        assert!(
            encode_glb(
                &m,
                &GlbOptions {
                    texture: Some(&img),
                    texture_png: Some(&other),
                    ..Default::default()
                }
            )
            .is_err()
        );
        assert!(
            encode_glb(
                &m,
                &GlbOptions {
                    texture: Some(&img),
                    texture_png: Some(&png[..20]),
                    ..Default::default()
                }
            )
            .is_err()
        );
        assert!(
            encode_glb(&m, &GlbOptions { texture_png: Some(&png), ..Default::default() }).is_err()
        );
    }

    /// A cloud (no triangles) becomes a POINTS primitive without indices; an empty mesh and a
    /// texture without UVs are refused.
    #[test]
    fn points_and_refusals() {
        let mut m = mesh();
        m.triangles.clear();
        let (doc, _) = parse(&encode_glb(&m, &GlbOptions::default()).unwrap());
        assert_eq!(doc["meshes"][0]["primitives"][0]["mode"], 0);
        assert!(doc["meshes"][0]["primitives"][0].get("indices").is_none());
        assert!(encode_glb(&TriMesh::default(), &GlbOptions::default()).is_err());
        m.uvs = None;
        let img = RgbImage::new(2, 2);
        assert!(
            encode_glb(
                &m,
                &GlbOptions { opencv_to_gltf: true, texture: Some(&img), texture_png: None }
            )
            .is_err()
        );
    }
}
