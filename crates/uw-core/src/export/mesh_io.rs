//! Triangle meshes from files for the scene simulator: OBJ (`v` and `f` records, polygons
//! fan-triangulated, negative indices relative) and PLY (ASCII or binary, through
//! [`crate::export::read_ply`]).

use crate::error::{Error, Result};
use crate::mesh::TriMesh;
use nalgebra::Vector3;
use std::path::Path;

/// Largest OBJ file read (bytes): 1 GiB, tens of millions of triangles.
pub const MAX_OBJ_FILE_BYTES: usize = 1 << 30;

/// Loads a triangle mesh from an `.obj` or `.ply` file (by extension, case-insensitive).
pub fn load_mesh(path: impl AsRef<Path>) -> Result<TriMesh> {
    let path = path.as_ref();
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    let mesh = match ext.as_str() {
        "ply" => crate::export::read_ply(path)?.into_mesh(),
        "obj" => {
            let bytes =
                crate::rig::read_capped(path, MAX_OBJ_FILE_BYTES, "split the mesh or decimate it")?;
            // Comments and names may be in any encoding; the geometry records are ASCII.
            parse_obj(&String::from_utf8_lossy(&bytes), path)?
        }
        _ => {
            return Err(Error::invalid(
                "mesh",
                format!(
                    "{}: unknown mesh extension {ext:?}; give an .obj or .ply file",
                    path.display()
                ),
            ));
        }
    };
    if mesh.triangles.is_empty() {
        return Err(Error::Format {
            path: path.into(),
            reason: "the mesh has no triangles (a point cloud?)".into(),
        });
    }
    mesh.validate().map_err(|e| Error::Format { path: path.into(), reason: e.to_string() })?;
    Ok(mesh)
}

/// Parses the geometry of a Wavefront OBJ: vertex positions and faces (`f a b c ...`, each
/// corner `v`, `v/vt`, `v//vn` or `v/vt/vn`; 1-based, negative = relative to the end). Other
/// records are ignored.
pub fn parse_obj(text: &str, path: &Path) -> Result<TriMesh> {
    let err = |line: usize, reason: String| Error::Format {
        path: path.into(),
        reason: format!("line {line}: {reason}"),
    };
    let mut mesh = TriMesh::default();
    for (i, line) in text.lines().enumerate() {
        let ln = i + 1;
        let mut it = line.split_whitespace();
        match it.next() {
            Some("v") => {
                let c: Vec<f64> = it
                    .take(3)
                    .map(|s| s.parse::<f64>())
                    .collect::<std::result::Result<_, _>>()
                    .map_err(|e| err(ln, format!("bad vertex: {e}")))?;
                if c.len() != 3 {
                    return Err(err(ln, "a vertex needs 3 coordinates".into()));
                }
                if let Some(x) = c.iter().find(|x| !x.is_finite()) {
                    return Err(err(ln, format!("vertex coordinate {x} is not finite")));
                }
                mesh.positions.push(Vector3::new(c[0], c[1], c[2]));
            }
            Some("f") => {
                let n = mesh.positions.len() as i64;
                let mut idx = Vec::new();
                for corner in it {
                    let v: i64 = corner
                        .split('/')
                        .next()
                        .unwrap_or("")
                        .parse()
                        .map_err(|_| err(ln, format!("bad face corner {corner:?}")))?;
                    let k = if v < 0 { n + v } else { v - 1 };
                    if v == 0 {
                        return Err(err(ln, "face index 0: OBJ indices start at 1 (negative ones count from the last vertex)".into()));
                    }
                    if k < 0 || k >= n {
                        return Err(err(
                            ln,
                            format!("face index {v} outside the {n} vertices defined so far"),
                        ));
                    }
                    idx.push(u32::try_from(k).map_err(|_| {
                        err(ln, format!("vertex index {k} above 2^32; split the mesh"))
                    })?);
                }
                if idx.len() < 3 {
                    return Err(err(ln, "a face needs at least 3 corners".into()));
                }
                for k in 1..idx.len() - 1 {
                    mesh.triangles.push([idx[0], idx[k], idx[k + 1]]);
                }
            }
            _ => {}
        }
    }
    Ok(mesh)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn obj_quads_are_fan_split_and_relative_indices_resolve() {
        // Property: a quad becomes two triangles sharing the first corner; `-1` is the last vertex.
        let text = "# q\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1/1 2/2 3/3 4/4\nf -4 -3 -1\n";
        let m = parse_obj(text, Path::new("q.obj")).unwrap();
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3], [0, 1, 3]]);
    }

    #[test]
    fn obj_non_finite_vertices_and_index_zero_are_refused_with_the_line() {
        for (text, want) in [
            ("v nan 0 0\n", "not finite"),
            ("v 1e400 0 0\n", "not finite"),
            ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", "start at 1"),
        ] {
            let e = parse_obj(text, Path::new("h.obj")).unwrap_err().to_string();
            assert!(e.contains("h.obj") && e.contains("line") && e.contains(want), "{e}");
        }
    }

    #[test]
    fn obj_bad_index_names_the_line() {
        let e = parse_obj("v 0 0 0\nf 1 2 3\n", Path::new("bad.obj")).unwrap_err().to_string();
        assert!(e.contains("bad.obj") && e.contains("line 2"), "{e}");
    }
}
