//! Writing point clouds and meshes for other tools: PLY (read back too), OBJ + MTL + PNG
//! texture, and binary glTF (`.glb`); meshes from OBJ or PLY files ([`mesh_io`]).

pub mod glb;
pub mod mesh_io;
pub mod obj;
pub mod ply;

pub use glb::{GlbOptions, encode_glb, encode_png, write_glb};
pub use mesh_io::load_mesh;
pub use obj::{write_obj, write_obj_with_png};
pub use ply::{PlyData, PlyFormat, PlyOptions, read_ply, write_ply_cloud, write_ply_mesh};

/// Records per parallel chunk of [`fill_records`].
const RECORD_CHUNK: usize = 8192;

/// Fills `buf`, consecutive fixed-size records of `rec` bytes, by `fill(i, record)` for each
/// record `i`: chunks of [`RECORD_CHUNK`] records in parallel on [`crate::par`], no allocation
/// per record (the binary PLY and GLB encoders).
fn fill_records(buf: &mut [u8], rec: usize, fill: impl Fn(usize, &mut [u8]) + Sync + Send) {
    crate::par::par_rows(buf, RECORD_CHUNK * rec, |chunk, part| {
        for (k, r) in part.chunks_exact_mut(rec).enumerate() {
            fill(chunk * RECORD_CHUNK + k, r);
        }
    });
}
