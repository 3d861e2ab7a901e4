//! Wavefront OBJ export: `name.obj`, and with a texture `name.mtl` + `name.png` beside it.
//!
//! Numbers are the shortest text that reads back as the same f32 (the precision the PLY and GLB
//! store). Vertices `v x y z` (with `r g b` in `[0, 1]` appended when the mesh has colours and no
//! texture: the common extension MeshLab, Blender and CloudCompare read), `vt u v` (OBJ's `v`
//! grows upward, so it is `1 − v` of [`TriMesh::uvs`]), `vn`, and 1-based faces `f a/t/n`.

use crate::error::{Error, Result};
use crate::mesh::TriMesh;
use image::RgbImage;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

/// The OBJ text of `mesh`; `material` names the `newmtl` in `mtllib` (both written when given).
pub fn encode_obj(mesh: &TriMesh, mtl: Option<(&str, &str)>) -> Result<String> {
    Ok(obj_parts(mesh, mtl)?.concat())
}

/// The OBJ text of [`encode_obj`] as consecutive parts (the header, then chunks of lines
/// formatted in parallel), so that a file can be written without joining them first.
fn obj_parts(mesh: &TriMesh, mtl: Option<(&str, &str)>) -> Result<Vec<String>> {
    mesh.validate()?;
    let mut head = String::from("# written by uw\n");
    if let Some((lib, name)) = mtl {
        let _ = writeln!(head, "mtllib {lib}\nusemtl {name}");
    }
    let mut s = vec![head];
    let colored = mesh.colors.as_deref().filter(|_| mtl.is_none());
    let n = mesh.positions.len();
    s.extend(lines(n, |i, s| {
        let p = mesh.positions[i];
        s.push('v');
        push_floats(s, [p.x as f32, p.y as f32, p.z as f32]);
        if let Some(c) = colored {
            push_floats(s, c[i].map(|v| v as f32 / 255.0));
        }
        s.push('\n');
    }));
    if let Some(uv) = &mesh.uvs {
        s.extend(lines(n, |i, s| {
            s.push_str("vt");
            push_floats(s, [uv[i][0], 1.0 - uv[i][1]]);
            s.push('\n');
        }));
    }
    if let Some(nn) = &mesh.normals {
        s.extend(lines(n, |i, s| {
            let q = nn[i];
            s.push_str("vn");
            push_floats(s, [q.x as f32, q.y as f32, q.z as f32]);
            s.push('\n');
        }));
    }
    // Per corner `a`, `a/t`, `a/t/n` or `a//n`: which of the three slots hold an index (every
    // index is the vertex's own, 1-based).
    let slots: &[bool] = match (mesh.uvs.is_some(), mesh.normals.is_some()) {
        (true, true) => &[true, true, true],
        (true, false) => &[true, true],
        (false, true) => &[true, false, true],
        (false, false) => &[true],
    };
    s.extend(lines(mesh.triangles.len(), |i, s| {
        s.push('f');
        for &v in &mesh.triangles[i] {
            let mut k = itoa::Buffer::new();
            let k = k.format(v as u64 + 1);
            for (r, &filled) in slots.iter().enumerate() {
                s.push(if r == 0 { ' ' } else { '/' });
                if filled {
                    s.push_str(k);
                }
            }
        }
        s.push('\n');
    }));
    Ok(s)
}

/// Appends each value as ` ` + the shortest decimal that reads back as the same `f32` (zmij,
/// Schubfach: `0.25`, `1.0`, `-3.5e-8`); coordinates are stored as f32 as in the PLY and GLB.
fn push_floats<const N: usize>(s: &mut String, values: [f32; N]) {
    let mut b = zmij::Buffer::new();
    for v in values {
        s.push(' ');
        s.push_str(b.format(v));
    }
}

/// The text of `line(i, out)` for `i` in `0..count`, in order, as chunks of lines formatted in
/// parallel on [`crate::par`] into one buffer each (joined, the same text as one loop).
fn lines(count: usize, line: impl Fn(usize, &mut String) + Sync + Send) -> Vec<String> {
    const CHUNK: usize = 8192;
    let chunks: Vec<usize> = (0..count.div_ceil(CHUNK)).collect();
    crate::par::par_map(&chunks, |&c| {
        let mut s = String::with_capacity(48 * CHUNK);
        for i in c * CHUNK..((c + 1) * CHUNK).min(count) {
            line(i, &mut s);
        }
        s
    })
}

/// The MTL text of a material with a diffuse texture map.
pub fn encode_mtl(name: &str, texture_file: &str) -> String {
    format!(
        "# written by uw\nnewmtl {name}\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nd 1\nillum 1\nmap_Kd {texture_file}\n"
    )
}

/// Writes `mesh` to `obj_path`; with `texture` (the image the mesh's UVs index, e.g. the left
/// rectified image) also `<stem>.mtl` and `<stem>.png` beside it. Returns the written paths.
pub fn write_obj(
    obj_path: impl AsRef<Path>,
    mesh: &TriMesh,
    texture: Option<&RgbImage>,
) -> Result<Vec<PathBuf>> {
    let png = texture.map(crate::export::glb::encode_png).transpose()?;
    write_obj_with_png(obj_path, mesh, png.as_deref())
}

/// [`write_obj`] with the texture already encoded as PNG (`texture_png`, written as is to
/// `<stem>.png`), so that a caller writing the same texture elsewhere (a GLB) encodes it once.
pub fn write_obj_with_png(
    obj_path: impl AsRef<Path>,
    mesh: &TriMesh,
    texture_png: Option<&[u8]>,
) -> Result<Vec<PathBuf>> {
    let obj_path = obj_path.as_ref();
    let io = |path: &Path, source| Error::Io { path: path.into(), source };
    if texture_png.is_some() && mesh.uvs.is_none() {
        return Err(Error::invalid(
            "texture",
            "the mesh has no texture coordinates; set them (e.g. TriMesh::set_uvs_by_projection) or export without a texture",
        ));
    }
    let mut written = Vec::new();
    let parts = match texture_png {
        None => obj_parts(mesh, None)?,
        Some(png) => {
            let stem = obj_path
                .file_stem()
                .and_then(|s| s.to_str())
                .filter(|s| !s.is_empty())
                .ok_or_else(|| {
                    Error::invalid(
                        "obj_path",
                        format!(
                            "{} needs a UTF-8 file name for the .mtl and .png",
                            obj_path.display()
                        ),
                    )
                })?;
            let (mtl_name, png_name) = (format!("{stem}.mtl"), format!("{stem}.png"));
            let mtl_path = obj_path.with_file_name(&mtl_name);
            let png_path = obj_path.with_file_name(&png_name);
            std::fs::write(&png_path, png).map_err(|e| io(&png_path, e))?;
            std::fs::write(&mtl_path, encode_mtl("texture", &png_name))
                .map_err(|e| io(&mtl_path, e))?;
            written.push(mtl_path);
            written.push(png_path);
            obj_parts(mesh, Some((&mtl_name, "texture")))?
        }
    };
    let mut file = std::fs::File::create(obj_path).map_err(|e| io(obj_path, e))?;
    for part in &parts {
        file.write_all(part.as_bytes()).map_err(|e| io(obj_path, e))?;
    }
    written.insert(0, obj_path.to_path_buf());
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn quad() -> TriMesh {
        let mut m = TriMesh {
            positions: vec![
                Vector3::new(0.0, 0.0, 1.0),
                Vector3::new(1.0, 0.0, 1.0),
                Vector3::new(1.0, 1.0, 1.0),
                Vector3::new(0.0, 1.0, 1.0),
            ],
            colors: Some(vec![[255, 0, 0], [0, 255, 0], [0, 0, 255], [255, 255, 255]]),
            uvs: Some(vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]),
            triangles: vec![[0, 2, 1], [0, 3, 2]],
            normals: None,
        };
        m.compute_vertex_normals();
        m
    }

    /// Structure of the OBJ: counts of v/vt/vn/f lines match the mesh, faces are 1-based
    /// `a/t/n` within range, `vt` flips v, and colours appear only without a texture.
    #[test]
    fn obj_structure() {
        let m = quad();
        let s = encode_obj(&m, None).unwrap();
        let count = |p: &str| s.lines().filter(|l| l.starts_with(p)).count();
        assert_eq!((count("v "), count("vt "), count("vn "), count("f ")), (4, 4, 4, 2));
        assert!(s.lines().any(|l| l == "v 1.0 1.0 1.0 0.0 0.0 1.0"), "colour missing:\n{s}");
        assert!(s.lines().any(|l| l == "vt 1.0 0.0"));
        for l in s.lines().filter(|l| l.starts_with("f ")) {
            for corner in l[2..].split(' ') {
                let idx: Vec<u32> = corner.split('/').map(|x| x.parse().unwrap()).collect();
                assert_eq!(idx.len(), 3);
                assert!(
                    idx.iter().all(|&i| (1..=4).contains(&i))
                        && idx[0] == idx[1]
                        && idx[1] == idx[2]
                );
            }
        }
        let textured = encode_obj(&m, Some(("q.mtl", "texture"))).unwrap();
        assert!(textured.contains("mtllib q.mtl\nusemtl texture\n"));
        assert!(
            textured.lines().filter(|l| l.starts_with("v ")).all(|l| l.split(' ').count() == 4)
        );
    }

    /// Every number reads back as exactly the f32 of the mesh's value (positions, 1 - v, normals),
    /// including tiny and huge magnitudes, and each face corner has the slots the mesh's
    /// attributes call for: `a/t/n`, `a/t`, `a//n`, `a`.
    #[test]
    fn numbers_round_trip_as_f32_and_faces_match_attributes() {
        let mut m = quad();
        m.colors = None;
        m.positions[1] = Vector3::new(-3.5e-8, 1.0 / 3.0, 12345.678);
        m.positions[2] = Vector3::new(0.1, -2.0e9, 7.25e-3);
        m.uvs.as_mut().unwrap()[3] = [0.123_456_7, 0.999_999_9];
        let s = encode_obj(&m, None).unwrap();
        let nums = |prefix: &str| -> Vec<Vec<f32>> {
            s.lines()
                .filter_map(|l| l.strip_prefix(prefix))
                .map(|l| l.split(' ').map(|x| x.parse::<f32>().unwrap()).collect())
                .collect()
        };
        let v = nums("v ");
        let vt = nums("vt ");
        let vn = nums("vn ");
        for i in 0..4 {
            let p = m.positions[i];
            assert_eq!(v[i], vec![p.x as f32, p.y as f32, p.z as f32], "v {i}");
            let uv = m.uvs.as_ref().unwrap()[i];
            assert_eq!(vt[i], vec![uv[0], 1.0 - uv[1]], "vt {i}");
            let q = m.normals.as_ref().unwrap()[i];
            assert_eq!(vn[i], vec![q.x as f32, q.y as f32, q.z as f32], "vn {i}");
        }
        let first_face = |m: &TriMesh| {
            encode_obj(m, None).unwrap().lines().find(|l| l.starts_with("f ")).unwrap().to_string()
        };
        assert_eq!(first_face(&m), "f 1/1/1 3/3/3 2/2/2");
        let mut no_n = m.clone();
        no_n.normals = None;
        assert_eq!(first_face(&no_n), "f 1/1 3/3 2/2");
        let mut no_uv = m.clone();
        no_uv.uvs = None;
        assert_eq!(first_face(&no_uv), "f 1//1 3//3 2//2");
        no_uv.normals = None;
        assert_eq!(first_face(&no_uv), "f 1 3 2");
    }

    /// `lines` (chunks formatted in parallel) is the text of one serial loop, at the chunk
    /// boundaries too.
    #[test]
    fn parallel_lines_equal_the_serial_text() {
        let f = |i: usize, s: &mut String| {
            let _ = writeln!(s, "v {} {}", i, i as f64 / 7.0);
        };
        for count in [0, 1, 8191, 8192, 8193, 3 * 8192 + 5] {
            let mut serial = String::new();
            (0..count).for_each(|i| f(i, &mut serial));
            assert!(lines(count, f).concat() == serial, "{count} lines differ");
        }
    }

    /// Writing with a texture produces obj + mtl + png; the obj is encode_obj's text; the mtl names the png; the png decodes
    /// to the same image. Without UVs a texture is refused.
    #[test]
    fn obj_with_texture_files() {
        let dir = std::env::temp_dir().join(format!("uw-obj-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let img = RgbImage::from_fn(8, 4, |x, y| image::Rgb([x as u8 * 30, y as u8 * 60, 9]));
        let paths = write_obj(dir.join("scan.obj"), &quad(), Some(&img)).unwrap();
        assert_eq!(paths, vec![dir.join("scan.obj"), dir.join("scan.mtl"), dir.join("scan.png")]);
        let mtl = std::fs::read_to_string(dir.join("scan.mtl")).unwrap();
        assert!(mtl.contains("newmtl texture") && mtl.contains("map_Kd scan.png"));
        // The file, written part by part, is the text encode_obj joins.
        assert_eq!(
            std::fs::read_to_string(dir.join("scan.obj")).unwrap(),
            encode_obj(&quad(), Some(("scan.mtl", "texture"))).unwrap()
        );
        assert_eq!(image::open(dir.join("scan.png")).unwrap().to_rgb8(), img);
        let mut bare = quad();
        bare.uvs = None;
        assert!(write_obj(dir.join("bare.obj"), &bare, Some(&img)).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
