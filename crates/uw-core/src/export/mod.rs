//! Writing point clouds and meshes for other tools: PLY (read back too), OBJ + MTL + PNG
//! texture, and binary glTF (`.glb`).

pub mod glb;
pub mod obj;
pub mod ply;

pub use glb::{GlbOptions, encode_glb, write_glb};
pub use obj::write_obj;
pub use ply::{PlyData, PlyFormat, PlyOptions, read_ply, write_ply_cloud, write_ply_mesh};
