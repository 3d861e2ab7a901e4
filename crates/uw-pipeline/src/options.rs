//! Options of the pipeline's geometric stages (the estimator, segmenter and restorer carry their
//! own parameters).

use uw_core::error::{Error, Result, ensure_positive};
use uw_core::mesh::DisparityMeshOptions;
use uw_core::mesh::poisson::PoissonOptions;
use uw_core::rectify::RectifyOptions;

/// Options of [`crate::Pipeline`]; `Default` is what the command line uses.
#[derive(Debug, Clone, PartialEq)]
pub struct ReconstructOptions {
    /// Depth whose calibration is used; `None`: the middle of `[min_depth_m, max_depth_m]`.
    pub working_depth_m: Option<f64>,
    /// Nearest depth searched (z along the rectified left axis), metres.
    pub min_depth_m: f64,
    /// Farthest depth searched, metres.
    pub max_depth_m: f64,
    /// Narrow each pixel's disparity search with the target masks (needs masks; without them it
    /// has no effect).
    pub mask_ranges: bool,
    /// Triangulate every match exactly through the flat ports (needs the rig's `physical`
    /// section); the approximate cloud is kept in [`crate::Reconstruction::approximate_cloud`].
    pub exact_triangulation: bool,
    /// Build the 2.5-D Delaunay mesh.
    pub mesh: bool,
    /// Also run screened Poisson on the cleaned, oriented cloud.
    pub poisson: bool,
    /// Rectification options (the default is what the simulator's ground truth uses).
    pub rectify: RectifyOptions,
    /// Extra disparities searched on each side of the depth range, pixels.
    pub disparity_margin_px: f64,
    /// Pixels with a matcher confidence below this are not triangulated.
    pub min_confidence: f32,
    /// Statistical outlier removal: neighbours per point (0 disables the stage).
    pub outlier_k: usize,
    /// Statistical outlier removal: kept when the mean neighbour distance is at most
    /// `mean + outlier_std_ratio · std`.
    pub outlier_std_ratio: f64,
    /// Neighbours for the PCA normals.
    pub normals_k: usize,
    /// Options of the 2.5-D mesh.
    pub mesh_options: DisparityMeshOptions,
    /// Options of screened Poisson.
    pub poisson_options: PoissonOptions,
}

impl Default for ReconstructOptions {
    fn default() -> Self {
        ReconstructOptions {
            working_depth_m: None,
            min_depth_m: 0.3,
            max_depth_m: 1.0,
            mask_ranges: true,
            exact_triangulation: false,
            mesh: true,
            poisson: false,
            rectify: RectifyOptions::default(),
            disparity_margin_px: 2.0,
            min_confidence: 0.0,
            outlier_k: 16,
            outlier_std_ratio: 2.0,
            normals_k: 16,
            mesh_options: DisparityMeshOptions::default(),
            poisson_options: PoissonOptions::default(),
        }
    }
}

impl ReconstructOptions {
    /// Checks the depth range and the stage parameters; errors name the option and the fix.
    pub fn validate(&self) -> Result<()> {
        let (a, b) = (self.min_depth_m, self.max_depth_m);
        if !(a.is_finite() && b.is_finite() && a > 0.0 && b > a) {
            return Err(Error::invalid(
                "depth range",
                format!("[{a}, {b}] m is not a range of positive depths; give min < max, both > 0 (e.g. 0.3:1.0)"),
            ));
        }
        if b > 100.0 {
            return Err(Error::invalid("depth range", format!("max depth {b} m is absurd for an underwater stereo rig; give at most 100 m")));
        }
        if let Some(d) = self.working_depth_m {
            ensure_positive("working_depth_m", d)?;
        }
        if !(self.disparity_margin_px.is_finite() && self.disparity_margin_px >= 0.0) {
            return Err(Error::invalid("disparity_margin_px", format!("must be finite and >= 0, got {}", self.disparity_margin_px)));
        }
        if self.min_confidence.is_nan() {
            return Err(Error::invalid("min_confidence", "must be a number in [0, 1], got NaN"));
        }
        if !self.outlier_std_ratio.is_finite() {
            return Err(Error::invalid("outlier_std_ratio", "must be finite"));
        }
        if self.normals_k < 3 {
            return Err(Error::invalid("normals_k", format!("a plane needs at least 3 neighbours, got {}", self.normals_k)));
        }
        Ok(())
    }

    /// The working depth: [`Self::working_depth_m`] or the middle of the depth range.
    pub fn working_depth(&self) -> f64 {
        self.working_depth_m.unwrap_or(0.5 * (self.min_depth_m + self.max_depth_m))
    }
}
