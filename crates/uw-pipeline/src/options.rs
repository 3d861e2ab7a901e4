//! Options of the pipeline's geometric stages (the estimator, segmenter and restorer carry their
//! own parameters).

pub use crate::config::{MaskSource, Triangulation};
use uw_core::cloud::organised::DEFAULT_MAX_DEPTH_CHANGE;
use uw_core::error::{Error, Result, ensure_positive};
use uw_core::mesh::DisparityMeshOptions;
use uw_core::mesh::poisson::PoissonOptions;
use uw_core::rectify::RectifyOptions;
use uw_core::stereo::RefineParams;

/// How the outliers and normals stages find each point's neighbours.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NeighbourSearch {
    /// The image window of the point's pixel in the disparity grid
    /// ([`uw_core::cloud::organised`]): for the outliers of radius
    /// [`uw_core::cloud::organised::window_radius_for_k`]`(outlier_k)` (k = 16 → a 5x5
    /// window, 24 neighbours); the normals leave out the neighbours beyond
    /// [`ReconstructOptions::normals_max_depth_change`], in a window of radius
    /// [`ReconstructOptions::normals_window_radius_px`]. No k-d tree: several times faster.
    #[default]
    Organised,
    /// The `k` nearest neighbours in 3-D by k-d tree ([`uw_core::cloud::statistical_outlier_indices`],
    /// [`uw_core::cloud::estimate_normals`]): the behaviour before the organised path.
    KdTree,
}

/// How the mesh stage triangulates the cleaned points (both give the same vertices, colours and
/// UVs; they differ in the triangles).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MeshMethod {
    /// Straight from the disparity grid ([`uw_core::mesh::mesh_from_grid`]): two triangles per
    /// 2x2 quad of valid pixels, none across a depth discontinuity. O(pixels), several times
    /// faster than Delaunay; leaves the holes of missing pixels open.
    #[default]
    Grid,
    /// The Delaunay triangulation of the valid pixels ([`uw_core::mesh::mesh_from_disparity`]):
    /// also bridges holes up to [`uw_core::mesh::DisparityMeshOptions::max_edge_px`] wide.
    Delaunay,
}

/// Options of [`crate::Pipeline`]; `Default` is what the command line uses.
#[derive(Debug, Clone, PartialEq)]
pub struct ReconstructOptions {
    /// Depth whose calibration is used; `None`: the middle of `[min_depth_m, max_depth_m]`.
    pub working_depth_m: Option<f64>,
    /// Nearest depth searched (z along the rectified left axis), metres.
    pub min_depth_m: f64,
    /// Farthest depth searched, metres.
    pub max_depth_m: f64,
    /// Where the target masks come from ([`MaskSource`]: by default the masks that come with the
    /// input, else the segmenter's when the pipeline has one, else none). Whatever the source,
    /// the input's left mask still serves as the truth of [`crate::Reconstruction::mask_iou`]
    /// and of scoring.
    pub masks: MaskSource,
    /// Narrow each pixel's disparity search with the target masks (needs masks; without them it
    /// has no effect).
    pub mask_ranges: bool,
    /// Which model triangulates the matches ([`Triangulation`]; `auto`, the default: exactly
    /// through the flat ports where the rig has its `physical` section for the images' size,
    /// else the central approximation). With exact triangulation the approximate cloud is kept
    /// in [`crate::Reconstruction::approximate_cloud`].
    pub triangulation: Triangulation,
    /// The refine stage after the match stage ([`uw_core::stereo::refine`]: a slanted-window
    /// Lucas-Kanade fit on the matched images); `None`: the matcher's disparities as they are.
    pub refine: Option<RefineParams>,
    /// Build the 2.5-D mesh ([`Self::mesh_method`]).
    pub mesh: bool,
    /// Also run screened Poisson on the cleaned, oriented cloud.
    pub poisson: bool,
    /// Rectification options (the default is what the simulator's ground truth uses).
    pub rectify: RectifyOptions,
    /// Extra disparities searched on each side of the depth range, pixels.
    pub disparity_margin_px: f64,
    /// Pixels with a matcher confidence below this are not triangulated.
    pub min_confidence: f32,
    /// Statistical outlier removal: neighbours per point (0 disables the stage). With
    /// [`NeighbourSearch::Organised`] the image window of radius
    /// [`uw_core::cloud::organised::window_radius_for_k`]`(outlier_k)` (16 → 5x5).
    pub outlier_k: usize,
    /// Statistical outlier removal: kept when the mean neighbour distance is at most
    /// `mean + outlier_std_ratio · std`.
    pub outlier_std_ratio: f64,
    /// Neighbours for the PCA normals of the k-d tree path.
    pub normals_k: usize,
    /// Window radius of the organised normals, pixels (4: a 9x9 window). Wider than the k = 16
    /// of the k-d tree (a 5x5 window would match it in count) because stereo depth noise
    /// dominates a small window: on SGM clouds of simulator renders the median angle to the true
    /// normals was 27.1° (seabed, 640x480) and 52.7° (fish, 320x240) with r = 2, 13.2° and 29.5°
    /// with r = 4, against 24.0° and 36.4° for the k-d tree with k = 16.
    pub normals_window_radius_px: usize,
    /// Neighbour search of the outliers and normals stages ([`NeighbourSearch::Organised`] by
    /// default; [`NeighbourSearch::KdTree`] for the k-nearest behaviour).
    pub neighbours: NeighbourSearch,
    /// Organised normals: a window neighbour is used when its range from the camera differs from
    /// the centre's by at most this fraction of the centre's range (a depth-discontinuity bound).
    pub normals_max_depth_change: f64,
    /// Triangulation of the 2.5-D mesh.
    pub mesh_method: MeshMethod,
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
            masks: MaskSource::Auto,
            mask_ranges: true,
            triangulation: Triangulation::Auto,
            refine: Some(RefineParams::default()),
            mesh: true,
            poisson: false,
            rectify: RectifyOptions::default(),
            disparity_margin_px: 2.0,
            min_confidence: 0.0,
            outlier_k: 16,
            outlier_std_ratio: 2.0,
            normals_k: 16,
            normals_window_radius_px: 4,
            neighbours: NeighbourSearch::Organised,
            normals_max_depth_change: DEFAULT_MAX_DEPTH_CHANGE,
            mesh_method: MeshMethod::Grid,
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
                format!(
                    "[{a}, {b}] m is not a range of positive depths; give min < max, both > 0 (e.g. 0.3:1.0)"
                ),
            ));
        }
        if b > 100.0 {
            return Err(Error::invalid(
                "depth range",
                format!(
                    "max depth {b} m is absurd for an underwater stereo rig; give at most 100 m"
                ),
            ));
        }
        if let Some(d) = self.working_depth_m {
            ensure_positive("working_depth_m", d)?;
        }
        if !(self.disparity_margin_px.is_finite() && self.disparity_margin_px >= 0.0) {
            return Err(Error::invalid(
                "disparity_margin_px",
                format!("must be finite and >= 0, got {}", self.disparity_margin_px),
            ));
        }
        if self.min_confidence.is_nan() {
            return Err(Error::invalid("min_confidence", "must be a number in [0, 1], got NaN"));
        }
        if !self.outlier_std_ratio.is_finite() {
            return Err(Error::invalid("outlier_std_ratio", "must be finite"));
        }
        if !(self.normals_max_depth_change.is_finite() && self.normals_max_depth_change > 0.0) {
            return Err(Error::invalid(
                "normals_max_depth_change",
                format!(
                    "must be a finite fraction > 0 (e.g. 0.02), got {}",
                    self.normals_max_depth_change
                ),
            ));
        }
        if !(1..=64).contains(&self.normals_window_radius_px) {
            return Err(Error::invalid(
                "normals_window_radius_px",
                format!(
                    "must be 1 to 64 pixels (4 is a 9x9 window), got {}",
                    self.normals_window_radius_px
                ),
            ));
        }
        if let Some(r) = &self.refine {
            r.validate()?;
        }
        if self.normals_k < 3 {
            return Err(Error::invalid(
                "normals_k",
                format!("a plane needs at least 3 neighbours, got {}", self.normals_k),
            ));
        }
        Ok(())
    }

    /// The working depth: [`Self::working_depth_m`] or the middle of the depth range.
    pub fn working_depth(&self) -> f64 {
        self.working_depth_m.unwrap_or(0.5 * (self.min_depth_m + self.max_depth_m))
    }
}
