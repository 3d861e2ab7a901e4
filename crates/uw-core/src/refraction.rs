//! Flat-port refraction: a camera (or projector) behind a planar glass port, modelled exactly.
//!
//! This module owns the data types of a housing; their geometry is implemented below.

use crate::camera::PinholeCamera;
use serde::{Deserialize, Serialize};

/// A planar port: air gap, glass slab, water, each with its refractive index.
///
/// All lengths are in metres, in the frame of the camera behind the port.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FlatPort {
    /// Distance from the lens centre (projection centre) to the inner glass surface, measured
    /// along the port normal.
    pub lens_to_glass_m: f64,
    /// Glass thickness along the normal.
    pub glass_thickness_m: f64,
    /// Refractive index inside the housing (air, ~1.0003).
    pub n_air: f64,
    /// Refractive index of the port (acrylic ~1.49, BK7 glass ~1.517).
    pub n_glass: f64,
    /// Refractive index of the water (fresh ~1.333, sea ~1.339; depends on temperature too).
    pub n_water: f64,
    /// Unit normal of the port in the camera frame, pointing from the camera into the water.
    /// `[0, 0, 1]` when the port is perpendicular to the optical axis.
    pub normal: [f64; 3],
}

/// A camera in a housing: the central camera inside, and the port it looks through. `port: None`
/// means the camera looks straight into the scene medium (in air).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Housing {
    /// The camera (or projector optics) inside the housing, as calibrated in air.
    pub camera: PinholeCamera,
    /// The flat port, if any.
    pub port: Option<FlatPort>,
}
