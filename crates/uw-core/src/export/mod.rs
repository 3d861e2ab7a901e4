//! Writing point clouds and meshes for other tools: PLY (read back too), OBJ + MTL + PNG
//! texture, and binary glTF (`.glb`).

pub mod ply;

pub use ply::{PlyData, PlyFormat, PlyOptions, read_ply, write_ply_cloud, write_ply_mesh};
