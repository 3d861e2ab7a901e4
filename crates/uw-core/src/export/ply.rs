//! PLY (Stanford polygon format) writer and reader for point clouds and triangle meshes.
//!
//! Written: `element vertex` with `x y z` (`float`, or `double` on request), optional
//! `nx ny nz` (`float`), `red green blue` (`uchar`) and `confidence` (`float`), then for meshes
//! `element face` with `list uchar int vertex_indices`; ASCII or binary little-endian.
//!
//! Read: ASCII, binary little- and big-endian; any scalar property type; the vertex properties
//! above (also `r g b` / `diffuse_*` for colour, `quality` for confidence), faces from
//! `vertex_indices` or `vertex_index` lists (polygons fan-triangulated); other elements and
//! properties are parsed and skipped.

use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::mesh::TriMesh;
use nalgebra::Vector3;
use std::path::Path;

/// Encoding of a PLY file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PlyFormat {
    /// Text, one vertex / face per line.
    Ascii,
    /// Binary, little-endian (compact; what most tools write).
    #[default]
    BinaryLittleEndian,
}

/// Options of the PLY writers.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlyOptions {
    /// Encoding.
    pub format: PlyFormat,
    /// Write positions as `double` instead of `float` (exact `f64` round trip).
    pub double_positions: bool,
}

/// What a PLY file holds, as read back.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PlyData {
    /// Vertex positions.
    pub positions: Vec<Vector3<f64>>,
    /// Vertex normals, if the file has `nx ny nz`.
    pub normals: Option<Vec<Vector3<f64>>>,
    /// Vertex colours, if the file has them.
    pub colors: Option<Vec<[u8; 3]>>,
    /// Per-vertex confidence, if the file has `confidence` or `quality`.
    pub confidence: Option<Vec<f32>>,
    /// Triangles (polygons fan-triangulated); empty for a point cloud.
    pub triangles: Vec<[u32; 3]>,
}

impl PlyData {
    /// The vertices as a point cloud (faces ignored).
    pub fn into_cloud(self) -> PointCloud {
        PointCloud {
            positions: self.positions,
            colors: self.colors,
            normals: self.normals,
            confidence: self.confidence,
        }
    }

    /// The content as a mesh (confidence dropped).
    pub fn into_mesh(self) -> TriMesh {
        TriMesh {
            positions: self.positions,
            normals: self.normals,
            colors: self.colors,
            uvs: None,
            triangles: self.triangles,
        }
    }
}

struct VertexData<'a> {
    positions: &'a [Vector3<f64>],
    normals: Option<&'a [Vector3<f64>]>,
    colors: Option<&'a [[u8; 3]]>,
    confidence: Option<&'a [f32]>,
    triangles: Option<&'a [[u32; 3]]>,
}

/// Encodes a point cloud as PLY.
pub fn encode_ply_cloud(cloud: &PointCloud, opts: &PlyOptions) -> Result<Vec<u8>> {
    cloud.validate()?;
    Ok(encode(
        &VertexData {
            positions: &cloud.positions,
            normals: cloud.normals.as_deref(),
            colors: cloud.colors.as_deref(),
            confidence: cloud.confidence.as_deref(),
            triangles: None,
        },
        opts,
    ))
}

/// Encodes a mesh as PLY (texture coordinates are not written).
pub fn encode_ply_mesh(mesh: &TriMesh, opts: &PlyOptions) -> Result<Vec<u8>> {
    mesh.validate()?;
    Ok(encode(
        &VertexData {
            positions: &mesh.positions,
            normals: mesh.normals.as_deref(),
            colors: mesh.colors.as_deref(),
            confidence: None,
            triangles: Some(&mesh.triangles),
        },
        opts,
    ))
}

fn encode(v: &VertexData, opts: &PlyOptions) -> Vec<u8> {
    use std::fmt::Write as _;
    let mut h = String::from("ply\n");
    h += match opts.format {
        PlyFormat::Ascii => "format ascii 1.0\n",
        PlyFormat::BinaryLittleEndian => "format binary_little_endian 1.0\n",
    };
    h += "comment written by uw\n";
    let _ = writeln!(h, "element vertex {}", v.positions.len());
    let pt = if opts.double_positions { "double" } else { "float" };
    for c in ["x", "y", "z"] {
        let _ = writeln!(h, "property {pt} {c}");
    }
    if v.normals.is_some() {
        h += "property float nx\nproperty float ny\nproperty float nz\n";
    }
    if v.colors.is_some() {
        h += "property uchar red\nproperty uchar green\nproperty uchar blue\n";
    }
    if v.confidence.is_some() {
        h += "property float confidence\n";
    }
    if let Some(t) = v.triangles {
        let _ = writeln!(h, "element face {}", t.len());
        h += "property list uchar int vertex_indices\n";
    }
    h += "end_header\n";
    let mut out = h.into_bytes();
    let n = v.positions.len();
    match opts.format {
        PlyFormat::Ascii => {
            let mut s = String::new();
            for i in 0..n {
                let p = v.positions[i];
                if opts.double_positions {
                    let _ = write!(s, "{} {} {}", p.x, p.y, p.z);
                } else {
                    let _ = write!(s, "{} {} {}", p.x as f32, p.y as f32, p.z as f32);
                }
                if let Some(nn) = v.normals {
                    let q = nn[i];
                    let _ = write!(s, " {} {} {}", q.x as f32, q.y as f32, q.z as f32);
                }
                if let Some(c) = v.colors {
                    let _ = write!(s, " {} {} {}", c[i][0], c[i][1], c[i][2]);
                }
                if let Some(c) = v.confidence {
                    let _ = write!(s, " {}", c[i]);
                }
                s.push('\n');
            }
            for t in v.triangles.unwrap_or(&[]) {
                let _ = writeln!(s, "3 {} {} {}", t[0], t[1], t[2]);
            }
            out.extend_from_slice(s.as_bytes());
        }
        PlyFormat::BinaryLittleEndian => encode_binary(v, opts.double_positions, &mut out),
    }
    out
}

/// Appends the binary little-endian body to `out` (which holds the header): grows it once to
/// the exact size, then fills the fixed-size vertex and face records in place
/// ([`super::fill_records`]). No allocation per record.
fn encode_binary(v: &VertexData, double_positions: bool, out: &mut Vec<u8>) {
    let coord = if double_positions { 8 } else { 4 };
    let rec = 3 * coord
        + v.normals.map_or(0, |_| 12)
        + v.colors.map_or(0, |_| 3)
        + v.confidence.map_or(0, |_| 4);
    let tris = v.triangles.unwrap_or(&[]);
    let (start, n) = (out.len(), v.positions.len());
    out.resize(start + n * rec + tris.len() * 13, 0);
    let (verts, faces) = out[start..].split_at_mut(n * rec);
    super::fill_records(verts, rec, |i, r| {
        let mut put = |at: &mut usize, bytes: &[u8]| {
            r[*at..*at + bytes.len()].copy_from_slice(bytes);
            *at += bytes.len();
        };
        let mut at = 0;
        for &c in v.positions[i].iter() {
            if double_positions {
                put(&mut at, &c.to_le_bytes());
            } else {
                put(&mut at, &(c as f32).to_le_bytes());
            }
        }
        if let Some(nn) = v.normals {
            for &c in nn[i].iter() {
                put(&mut at, &(c as f32).to_le_bytes());
            }
        }
        if let Some(c) = v.colors {
            put(&mut at, &c[i]);
        }
        if let Some(c) = v.confidence {
            put(&mut at, &c[i].to_le_bytes());
        }
    });
    super::fill_records(faces, 13, |i, r| {
        r[0] = 3;
        for (j, &idx) in tris[i].iter().enumerate() {
            r[1 + 4 * j..5 + 4 * j].copy_from_slice(&(idx as i32).to_le_bytes());
        }
    });
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    std::fs::write(path, bytes).map_err(|source| Error::Io { path: path.into(), source })
}

/// Writes a point cloud as PLY.
pub fn write_ply_cloud(
    path: impl AsRef<Path>,
    cloud: &PointCloud,
    opts: &PlyOptions,
) -> Result<()> {
    write_file(path.as_ref(), &encode_ply_cloud(cloud, opts)?)
}

/// Writes a mesh as PLY.
pub fn write_ply_mesh(path: impl AsRef<Path>, mesh: &TriMesh, opts: &PlyOptions) -> Result<()> {
    write_file(path.as_ref(), &encode_ply_mesh(mesh, opts)?)
}

/// Reads a PLY file (see the module documentation for what is understood, and
/// [`decode_ply`] for the limits that keep hostile files from exhausting memory).
pub fn read_ply(path: impl AsRef<Path>) -> Result<PlyData> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|source| Error::Io { path: path.into(), source })?;
    decode_ply(&bytes, path)
}

/// Bound on the decoded size: [`decode_ply`]'s output holds at most this many bytes per byte of
/// input (a list of one-byte vertex indices is the worst case: each index byte yields one
/// 12-byte triangle), plus the growth slack of the triangle list (at most as much again).
pub const PLY_MAX_EXPANSION: usize = 12;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Scalar> {
        Some(match s {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }
    fn is_float(self) -> bool {
        matches!(self, Scalar::F32 | Scalar::F64)
    }
    /// The range of an integer type, with its PLY name; `None` for a float type.
    fn int_range(self) -> Option<(f64, f64, &'static str)> {
        Some(match self {
            Scalar::I8 => (i8::MIN as f64, i8::MAX as f64, "char"),
            Scalar::U8 => (0.0, u8::MAX as f64, "uchar"),
            Scalar::I16 => (i16::MIN as f64, i16::MAX as f64, "short"),
            Scalar::U16 => (0.0, u16::MAX as f64, "ushort"),
            Scalar::I32 => (i32::MIN as f64, i32::MAX as f64, "int"),
            Scalar::U32 => (0.0, u32::MAX as f64, "uint"),
            Scalar::F32 | Scalar::F64 => return None,
        })
    }
}

#[derive(Debug)]
struct Property {
    name: String,
    /// `Some(count type)` for a list property (always an integer type).
    list: Option<Scalar>,
    ty: Scalar,
}

#[derive(Debug)]
struct Element {
    name: String,
    count: usize,
    props: Vec<Property>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Encoding {
    Ascii,
    Le,
    Be,
}

impl Encoding {
    /// The fewest bytes one value of type `ty` takes (an ASCII value is at least one character).
    fn min_bytes(self, ty: Scalar) -> usize {
        if self == Encoding::Ascii { 1 } else { ty.size() }
    }
}

impl Element {
    /// The fewest bytes one entry takes (a list at least its length field).
    fn min_entry_bytes(&self, enc: Encoding) -> usize {
        self.props.iter().map(|p| enc.min_bytes(p.list.unwrap_or(p.ty))).sum()
    }
}

/// Sequential reader of property values in any of the three encodings.
struct Values<'a> {
    data: &'a [u8],
    pos: usize,
    enc: Encoding,
    name: &'a Path,
    /// Offset of `data` in the file, for error messages.
    base: usize,
}

impl Values<'_> {
    fn bad(&self, reason: String) -> Error {
        Error::Format { path: self.name.into(), reason }
    }

    fn remaining(&self) -> usize {
        self.data.len().saturating_sub(self.pos)
    }

    /// Fails unless `el`'s declared count can fit in the bytes that are left, so that a header
    /// such as `element vertex 18446744073709551615` is refused before anything is allocated.
    fn check_count(&self, el: &Element) -> Result<()> {
        let min = el.min_entry_bytes(self.enc);
        let left = self.remaining();
        if el.count.checked_mul(min).is_none_or(|need| need > left) {
            return Err(self.bad(format!(
                "element {} declares {} entries of at least {min} bytes each, but only {left} bytes of \
                 data are left: the count in the header is wrong or the file is truncated",
                el.name, el.count
            )));
        }
        Ok(())
    }

    /// Reads a list length (type `ct`) and checks that `ty` values of that many fit in the rest.
    fn list_len(&mut self, ct: Scalar, ty: Scalar, prop: &str) -> Result<usize> {
        let at = self.base + self.pos;
        let v = self.next(ct)?;
        if v < 0.0 {
            return Err(self.bad(format!("byte {at}: list `{prop}` has negative length {v}")));
        }
        let k = v as usize;
        let left = self.remaining();
        if k.checked_mul(self.enc.min_bytes(ty)).is_none_or(|need| need > left) {
            return Err(self.bad(format!(
                "byte {at}: list `{prop}` declares {k} items but only {left} bytes of data are left: \
                 the file is truncated or corrupt"
            )));
        }
        Ok(k)
    }

    fn next(&mut self, ty: Scalar) -> Result<f64> {
        if self.enc == Encoding::Ascii {
            while self.pos < self.data.len() && self.data[self.pos].is_ascii_whitespace() {
                self.pos += 1;
            }
            let start = self.pos;
            while self.pos < self.data.len() && !self.data[self.pos].is_ascii_whitespace() {
                self.pos += 1;
            }
            if start == self.pos {
                return Err(self
                    .bad("unexpected end of data: fewer values than the header declares".into()));
            }
            let raw = &self.data[start..self.pos];
            let at = self.base + start;
            let not_a = |what: &str| {
                self.bad(format!("byte {at}: {:?} is not {what}", String::from_utf8_lossy(raw)))
            };
            let tok = std::str::from_utf8(raw).map_err(|_| not_a("a number"))?;
            // A `float` written in shortest round-trip form reads back exactly only as f32.
            let v = if ty == Scalar::F32 {
                tok.parse::<f32>().map(f64::from)
            } else {
                tok.parse::<f64>()
            };
            let v = v.map_err(|_| not_a("a number"))?;
            if let Some((lo, hi, name)) = ty.int_range()
                && !(v.fract() == 0.0 && (lo..=hi).contains(&v))
            {
                return Err(not_a(&format!("a `{name}` (an integer in {lo}..={hi})")));
            }
            return Ok(v);
        }
        let n = ty.size();
        if n > self.remaining() {
            return Err(
                self.bad("unexpected end of data: file is shorter than the header declares".into())
            );
        }
        let b = &self.data[self.pos..self.pos + n];
        self.pos += n;
        let le = self.enc == Encoding::Le;
        macro_rules! num {
            ($t:ty) => {{
                let mut a = [0u8; std::mem::size_of::<$t>()];
                a.copy_from_slice(b);
                (if le { <$t>::from_le_bytes(a) } else { <$t>::from_be_bytes(a) }) as f64
            }};
        }
        Ok(match ty {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 => b[0] as f64,
            Scalar::I16 => num!(i16),
            Scalar::U16 => num!(u16),
            Scalar::I32 => num!(i32),
            Scalar::U32 => num!(u32),
            Scalar::F32 => num!(f32),
            Scalar::F64 => num!(f64),
        })
    }
}

/// Parses the header up to `end_header`; returns the encoding, the elements and the offset of
/// the first data byte.
fn parse_header(bytes: &[u8], name: &Path) -> Result<(Encoding, Vec<Element>, usize)> {
    let bad = |reason: String| Error::Format { path: name.into(), reason };
    let mut enc = None;
    let mut elements: Vec<Element> = Vec::new();
    let mut pos = 0;
    let mut line_no = 0;
    loop {
        if pos >= bytes.len() {
            return Err(bad("no `end_header` line: not a PLY file or truncated header".into()));
        }
        let end = bytes[pos..].iter().position(|&b| b == b'\n').map_or(bytes.len(), |i| pos + i);
        let raw = &bytes[pos..end];
        pos = end + 1;
        line_no += 1;
        let line = std::str::from_utf8(raw)
            .map_err(|_| bad(format!("header line {line_no} is not text")))?
            .trim();
        if line_no == 1 {
            if line != "ply" {
                return Err(bad("missing `ply` magic on the first line".into()));
            }
            continue;
        }
        if line == "end_header" {
            break;
        }
        let t: Vec<&str> = line.split_whitespace().collect();
        let at = |reason: String| bad(format!("header line {line_no}: {reason}"));
        match t.as_slice() {
            [] | ["comment", ..] | ["obj_info", ..] => {}
            ["format", f, _] => {
                enc = Some(match *f {
                    "ascii" => Encoding::Ascii,
                    "binary_little_endian" => Encoding::Le,
                    "binary_big_endian" => Encoding::Be,
                    _ => {
                        return Err(at(format!(
                            "unknown format {f:?} (expected ascii, binary_little_endian or binary_big_endian)"
                        )));
                    }
                })
            }
            ["element", n, c] => {
                let count = c.parse().map_err(|_| {
                    at(format!("element {n}: count {c:?} is not a non-negative integer"))
                })?;
                if elements.iter().any(|e| e.name == *n && (*n == "vertex" || *n == "face")) {
                    return Err(at(format!("a second `{n}` element; a file holds one")));
                }
                elements.push(Element { name: n.to_string(), count, props: Vec::new() });
            }
            ["property", "list", ct_name, ty, n] => {
                let el =
                    elements.last_mut().ok_or_else(|| at("property before any element".into()))?;
                let (Some(ct), Some(ty)) = (Scalar::parse(ct_name), Scalar::parse(ty)) else {
                    return Err(at(format!("property {n}: unknown list types {ct_name:?} {ty:?}")));
                };
                if ct.is_float() {
                    return Err(at(format!(
                        "property {n}: a list length must have an integer type (uchar, ushort, uint), not {ct_name}"
                    )));
                }
                el.props.push(Property { name: n.to_string(), list: Some(ct), ty });
            }
            ["property", ty, n] => {
                let el =
                    elements.last_mut().ok_or_else(|| at("property before any element".into()))?;
                let ty = Scalar::parse(ty)
                    .ok_or_else(|| at(format!("property {n}: unknown type {ty:?}")))?;
                el.props.push(Property { name: n.to_string(), list: None, ty });
            }
            _ => return Err(at(format!("cannot parse {line:?}"))),
        }
    }
    let enc = enc.ok_or_else(|| bad("missing `format` line".into()))?;
    Ok((enc, elements, pos.min(bytes.len())))
}

/// Decodes PLY bytes; `name` labels the input in errors.
///
/// # Limits
///
/// Broken or hostile input gives an [`Error::Format`] naming `name` (and the header line or
/// byte offset), never a panic, a hang or an allocation beyond the input's size: before an
/// element is read, its declared count times the fewest bytes one entry can take (binary: the
/// sizes of its scalars, a list counting its length field; ASCII: one byte per value) must fit in
/// the data left, and so must every list's declared length. Elements without properties take no
/// bytes and are skipped whatever their count. The decoded [`PlyData`] therefore takes at most
/// [`PLY_MAX_EXPANSION`] bytes per input byte (twice that while the triangle list grows).
///
/// Also refused: positions that are not finite (the writers refuse them too), integer
/// properties whose ASCII value is not an integer of that type, negative list lengths, list
/// lengths of a float type, a second `vertex` or `face` element, and faces that index past the
/// vertices.
pub fn decode_ply(bytes: &[u8], name: &Path) -> Result<PlyData> {
    let bad = |reason: String| Error::Format { path: name.into(), reason };
    let (enc, elements, body) = parse_header(bytes, name)?;
    let mut vals = Values { data: &bytes[body..], pos: 0, enc, name, base: body };
    let mut out = PlyData::default();
    let mut seen_vertex = false;
    for el in &elements {
        match el.name.as_str() {
            "vertex" => {
                seen_vertex = true;
                read_vertices(el, &mut vals, &mut out)?;
            }
            "face" => read_faces(el, &mut vals, &mut out)?,
            _ if el.props.is_empty() => {}
            _ => {
                vals.check_count(el)?;
                for _ in 0..el.count {
                    for p in &el.props {
                        skip_property(p, &mut vals)?;
                    }
                }
            }
        }
    }
    if !seen_vertex {
        return Err(bad("no `vertex` element".into()));
    }
    let n = out.positions.len();
    if let Some(t) = out.triangles.iter().find(|t| t.iter().any(|&i| i as usize >= n)) {
        return Err(bad(format!(
            "face {t:?} indexes past the {n} vertices; the face list does not belong to these vertices"
        )));
    }
    Ok(out)
}

fn skip_property(p: &Property, vals: &mut Values) -> Result<()> {
    match p.list {
        None => {
            vals.next(p.ty)?;
        }
        Some(ct) => {
            let k = vals.list_len(ct, p.ty, &p.name)?;
            for _ in 0..k {
                vals.next(p.ty)?;
            }
        }
    }
    Ok(())
}

fn read_vertices(el: &Element, vals: &mut Values, out: &mut PlyData) -> Result<()> {
    let find = |names: &[&str]| {
        el.props.iter().position(|p| p.list.is_none() && names.contains(&p.name.as_str()))
    };
    let (Some(ix), Some(iy), Some(iz)) = (find(&["x"]), find(&["y"]), find(&["z"])) else {
        return Err(vals.bad("vertex element lacks x, y or z".into()));
    };
    vals.check_count(el)?;
    let normal = match (find(&["nx"]), find(&["ny"]), find(&["nz"])) {
        (Some(a), Some(b), Some(c)) => Some([a, b, c]),
        _ => None,
    };
    let color = match (
        find(&["red", "r", "diffuse_red"]),
        find(&["green", "g", "diffuse_green"]),
        find(&["blue", "b", "diffuse_blue"]),
    ) {
        (Some(a), Some(b), Some(c)) => Some([a, b, c]),
        _ => None,
    };
    let conf = find(&["confidence", "quality"]);
    let mut row = vec![0.0; el.props.len()];
    // The count was checked against the data left, so these are bounded by the input size.
    let n = el.count;
    let mut normals = Vec::with_capacity(if normal.is_some() { n } else { 0 });
    let mut colors = Vec::with_capacity(if color.is_some() { n } else { 0 });
    let mut confs = Vec::with_capacity(if conf.is_some() { n } else { 0 });
    out.positions.reserve(n);
    for i in 0..n {
        for (k, p) in el.props.iter().enumerate() {
            if p.list.is_some() {
                skip_property(p, vals)?;
            } else {
                row[k] = vals.next(p.ty)?;
            }
        }
        let pos = Vector3::new(row[ix], row[iy], row[iz]);
        if !pos.iter().all(|v| v.is_finite()) {
            return Err(vals.bad(format!(
                "vertex {i} has a non-finite position ({}, {}, {}); remove the point or fix the program that wrote the file",
                pos.x, pos.y, pos.z
            )));
        }
        out.positions.push(pos);
        if let Some([a, b, c]) = normal {
            normals.push(Vector3::new(row[a], row[b], row[c]));
        }
        if let Some(ch) = color {
            // Float colours (0..1) are scaled; integer ones taken as 0..255.
            let float = el.props[ch[0]].ty.is_float();
            colors.push(ch.map(|i| {
                if float {
                    (row[i] * 255.0).round().clamp(0.0, 255.0) as u8
                } else {
                    row[i].clamp(0.0, 255.0) as u8
                }
            }));
        }
        if let Some(i) = conf {
            confs.push(row[i] as f32);
        }
    }
    out.normals = normal.map(|_| normals);
    out.colors = color.map(|_| colors);
    out.confidence = conf.map(|_| confs);
    Ok(())
}

fn read_faces(el: &Element, vals: &mut Values, out: &mut PlyData) -> Result<()> {
    if el.props.is_empty() {
        return Ok(());
    }
    vals.check_count(el)?;
    let fi = el
        .props
        .iter()
        .position(|p| p.list.is_some() && (p.name == "vertex_indices" || p.name == "vertex_index"));
    let mut poly = Vec::new();
    for _ in 0..el.count {
        for (k, p) in el.props.iter().enumerate() {
            let (Some(ct), true) = (p.list, Some(k) == fi) else {
                skip_property(p, vals)?;
                continue;
            };
            let n = vals.list_len(ct, p.ty, &p.name)?;
            poly.clear();
            for _ in 0..n {
                let at = vals.base + vals.pos;
                let v = vals.next(p.ty)?;
                if !(v >= 0.0 && v <= u32::MAX as f64) {
                    return Err(
                        vals.bad(format!("byte {at}: face vertex index {v} is out of range"))
                    );
                }
                poly.push(v as u32);
            }
            for j in 1..poly.len().saturating_sub(1) {
                out.triangles.push([poly[0], poly[j], poly[j + 1]]);
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn sample_cloud(n: usize) -> PointCloud {
        let mut rng = Rng::new(11);
        let positions: Vec<_> = (0..n)
            .map(|_| Vector3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(0.3, 2.0)))
            .collect();
        let normals = (0..n)
            .map(|_| Vector3::new(rng.normal(), rng.normal(), rng.normal()).normalize())
            .collect();
        let colors =
            (0..n).map(|i| [(i % 256) as u8, (i * 7 % 256) as u8, (i * 13 % 256) as u8]).collect();
        let confidence = (0..n).map(|_| rng.uniform() as f32).collect();
        PointCloud {
            positions,
            colors: Some(colors),
            normals: Some(normals),
            confidence: Some(confidence),
        }
    }

    /// What survives a trip through `float` properties.
    fn as_f32(v: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
        v.iter().map(|p| p.map(|x| x as f32 as f64)).collect()
    }

    /// Cloud round trip, all four variants: equal exactly (positions at f32 precision unless
    /// written as double, normals at f32 precision; colours and confidence exact).
    #[test]
    fn cloud_round_trip() {
        let c = sample_cloud(500);
        for format in [PlyFormat::Ascii, PlyFormat::BinaryLittleEndian] {
            for double_positions in [false, true] {
                let opts = PlyOptions { format, double_positions };
                let bytes = encode_ply_cloud(&c, &opts).unwrap();
                let back = decode_ply(&bytes, Path::new("t.ply")).unwrap();
                let expect =
                    if double_positions { c.positions.clone() } else { as_f32(&c.positions) };
                assert!(back.positions == expect, "{opts:?}: positions differ");
                assert!(
                    back.normals.as_deref() == Some(&as_f32(c.normals.as_ref().unwrap())[..]),
                    "{opts:?}: normals differ"
                );
                assert_eq!(back.colors, c.colors);
                assert_eq!(back.confidence, c.confidence);
                assert!(back.triangles.is_empty());
            }
        }
    }

    /// The binary body of [`encode_binary`] (presized, parallel chunks) is byte for byte what
    /// appending each field in order gives, for every combination of attributes, with meshes and
    /// sizes across several chunks.
    #[test]
    fn binary_encoding_is_the_plain_field_order() {
        let c = sample_cloud(2 * crate::export::RECORD_CHUNK + 37);
        let tris: Vec<[u32; 3]> =
            (0..(crate::export::RECORD_CHUNK + 5) as u32).map(|i| [i, i + 1, i + 2]).collect();
        for mask in 0..16u32 {
            let v = VertexData {
                positions: &c.positions,
                normals: (mask & 1 != 0).then(|| c.normals.as_deref().unwrap()),
                colors: (mask & 2 != 0).then(|| c.colors.as_deref().unwrap()),
                confidence: (mask & 4 != 0).then(|| c.confidence.as_deref().unwrap()),
                triangles: (mask & 8 != 0).then_some(&tris[..]),
            };
            for double_positions in [false, true] {
                let mut plain = Vec::new();
                for i in 0..v.positions.len() {
                    for k in 0..3 {
                        if double_positions {
                            plain.extend_from_slice(&v.positions[i][k].to_le_bytes());
                        } else {
                            plain.extend_from_slice(&(v.positions[i][k] as f32).to_le_bytes());
                        }
                    }
                    if let Some(nn) = v.normals {
                        nn[i]
                            .iter()
                            .for_each(|c| plain.extend_from_slice(&(*c as f32).to_le_bytes()));
                    }
                    if let Some(cc) = v.colors {
                        plain.extend_from_slice(&cc[i]);
                    }
                    if let Some(cc) = v.confidence {
                        plain.extend_from_slice(&cc[i].to_le_bytes());
                    }
                }
                for t in v.triangles.unwrap_or(&[]) {
                    plain.push(3);
                    t.iter().for_each(|&k| plain.extend_from_slice(&(k as i32).to_le_bytes()));
                }
                let mut fast = Vec::new();
                encode_binary(&v, double_positions, &mut fast);
                assert!(
                    fast == plain,
                    "attributes {mask:#06b}, double {double_positions}: bytes differ"
                );
            }
        }
    }

    /// Mesh round trip through a file (binary) and ASCII: vertices, colours and triangles equal.
    #[test]
    fn mesh_round_trip_via_file() {
        let c = sample_cloud(50);
        let mesh = TriMesh {
            positions: c.positions.clone(),
            normals: None,
            colors: c.colors.clone(),
            uvs: None,
            triangles: (0..48).map(|i| [i, i + 1, i + 2]).collect(),
        };
        let dir = std::env::temp_dir().join(format!("uw-ply-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for format in [PlyFormat::Ascii, PlyFormat::BinaryLittleEndian] {
            let path = dir.join("mesh.ply");
            write_ply_mesh(&path, &mesh, &PlyOptions { format, double_positions: true }).unwrap();
            let back = read_ply(&path).unwrap().into_mesh();
            assert_eq!(back.positions, mesh.positions);
            assert_eq!(back.colors, mesh.colors);
            assert_eq!(back.triangles, mesh.triangles);
            assert_eq!(back.normals, None);
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A foreign file: big-endian, extra element and properties, a quad (fan-split), float colours.
    #[test]
    fn reads_foreign_layouts() {
        let mut b = b"ply\r\nformat binary_big_endian 1.0\r\nelement vertex 4\r\nproperty double x\r\nproperty double y\r\nproperty double z\r\nproperty short extra\r\nproperty float r\r\nproperty float g\r\nproperty float b\r\nelement face 1\r\nproperty uchar flags\r\nproperty list uchar uint vertex_index\r\nelement edge 1\r\nproperty int v1\r\nproperty int v2\r\nend_header\r\n".to_vec();
        for i in 0..4 {
            for k in 0..3 {
                b.extend_from_slice(&((i * 3 + k) as f64).to_be_bytes());
            }
            b.extend_from_slice(&(-5i16).to_be_bytes());
            for _ in 0..3 {
                b.extend_from_slice(&0.5f32.to_be_bytes());
            }
        }
        b.push(9);
        b.push(4);
        for i in [0u32, 1, 2, 3] {
            b.extend_from_slice(&i.to_be_bytes());
        }
        b.extend_from_slice(&[0, 0, 0, 1, 0, 0, 0, 2]);
        let d = decode_ply(&b, Path::new("foreign.ply")).unwrap();
        assert_eq!(d.positions[3], Vector3::new(9.0, 10.0, 11.0));
        assert_eq!(d.colors.unwrap()[0], [128, 128, 128]);
        assert_eq!(d.triangles, vec![[0, 1, 2], [0, 2, 3]]);
    }

    /// Broken input gives a Format error, never a panic: truncation, bad magic, bad index.
    #[test]
    fn rejects_broken_files() {
        let c = sample_cloud(10);
        let bytes = encode_ply_cloud(&c, &PlyOptions::default()).unwrap();
        let p = Path::new("bad.ply");
        assert!(matches!(decode_ply(&bytes[..bytes.len() - 3], p), Err(Error::Format { .. })));
        assert!(matches!(
            decode_ply(b"plx\nformat ascii 1.0\nend_header\n", p),
            Err(Error::Format { .. })
        ));
        let bad_face = b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n3 0 0 5\n";
        assert!(matches!(decode_ply(bad_face, p), Err(Error::Format { .. })));
        assert!(matches!(decode_ply(b"", p), Err(Error::Format { .. })));
    }
}
