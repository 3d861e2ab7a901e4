//! Geometry shared by the simulator, evaluation and meshing: ray casting and closest-point
//! queries on triangle meshes through a bounding-volume hierarchy ([`bvh`]).

pub mod bvh;

pub use bvh::{Bvh, Closest, Hit, sphere_hit};
