//! The reconstruction pipeline: a raw stereo pair of the rig -> rectified pair -> disparity ->
//! 3-D points (approximate or exact refractive triangulation) -> cleaned cloud with normals ->
//! textured mesh, plus scoring against ground truth and writing every output.
//!
//! # Stages
//!
//! 1. **Rectify.** The calibration for the working depth ([`Rig::calibration_for_depth`]; by
//!    default the middle of the depth range) is rectified with [`RectifyOptions`] (default:
//!    `alpha = 0`, zero disparity, the same rectification the simulator makes its ground truth
//!    in), both images and both masks are remapped (masks bilinearly, then thresholded at 128).
//! 2. **Match** on the grey rectified pair. The search range comes from the depth range: a point
//!    at depth `z` has disparity `d = f·B / z + (cx1 − cx2)`, so `[min_depth_m, max_depth_m]`
//!    maps to `[d(max_depth_m), d(min_depth_m)]`, widened by [`ReconstructOptions::disparity_margin_px`].
//! 3. **Triangulate.** Approximate model ([`triangulate_disparity`], the paper's) into the raw
//!    left camera frame, or exactly ([`ReconstructOptions::exact_triangulation`]): rectified left
//!    pixel `(x, y)` and rectified right pixel `(x − d, y)` are taken back to raw pixels
//!    ([`StereoRectification::unrectify_point`]) and their rays through the flat ports are
//!    intersected ([`triangulate_refractive`], the rig's `physical` section).
//! 4. **Clean**: statistical outlier removal; **normals** by PCA, facing the camera.
//! 5. **Mesh**: the 2.5-D Delaunay mesh of the disparity map ([`mesh_from_disparity`]; its UVs
//!    index the rectified left image, which is the texture), optionally screened Poisson.

use crate::cloud::{PointCloud, statistical_outlier_indices};
use crate::error::{Error, Result, ensure_positive};
use crate::export::{GlbOptions, PlyOptions, write_glb, write_obj, write_ply_cloud, write_ply_mesh};
use crate::mesh::poisson::{PoissonOptions, screened_poisson};
use crate::mesh::{DisparityMeshOptions, TriMesh, mesh_from_disparity};
use crate::metrics::disparity_metrics;
use crate::pfm::FloatImage;
use crate::rectify::{RectifyOptions, Side, StereoRectification, StereoRectifier};
use crate::rig::{PhysicalRig, Rig};
use crate::eval::{IcpOptions, shape_metrics};
use crate::stereo::semidense::{SemiDenseParams, semi_dense};
use crate::stereo::sgm::SgmParams;
use crate::stereo::{DisparityBounds, DisparityResult, sgm_bounded};
use crate::triangulate::{DisparityCloud, DisparityOptions, PointFrame, triangulate_disparity, triangulate_refractive};
use image::{GrayImage, Luma, Rgb, RgbImage};
use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The stereo matcher used by [`reconstruct`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Matcher {
    /// Census + semi-global matching ([`crate::stereo::sgm`]).
    Sgm,
    /// Semi-dense support-point matching (ELAS-like).
    SemiDense,
}

impl Matcher {
    /// Every matcher, in the order reports list them.
    pub const ALL: [Matcher; 2] = [Matcher::Sgm, Matcher::SemiDense];

    /// The name on the command line and in reports: `sgm`, `semi-dense`.
    pub fn name(self) -> &'static str {
        match self {
            Matcher::Sgm => "sgm",
            Matcher::SemiDense => "semi-dense",
        }
    }

    /// Parses a [`Matcher::name`] (also `semidense`, `semi_dense`).
    pub fn parse(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "sgm" => Ok(Matcher::Sgm),
            "semi-dense" | "semidense" | "semi_dense" => Ok(Matcher::SemiDense),
            _ => Err(Error::invalid("matcher", format!("unknown matcher {s:?}; use sgm or semi-dense"))),
        }
    }
}

impl std::fmt::Display for Matcher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Options of [`reconstruct`].
#[derive(Debug, Clone, PartialEq)]
pub struct ReconstructOptions {
    /// The matcher.
    pub matcher: Matcher,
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
    /// section); the approximate cloud is kept in [`Reconstruction::approximate_cloud`].
    pub exact_triangulation: bool,
    /// Build the 2.5-D Delaunay mesh.
    pub mesh: bool,
    /// Also run screened Poisson on the cleaned, oriented cloud.
    pub poisson: bool,
    /// Rectification options (the default is what the simulator's ground truth uses).
    pub rectify: RectifyOptions,
    /// SGM parameters; `min_disparity` and `num_disparities` are replaced by the depth range.
    pub sgm: SgmParams,
    /// Semi-dense parameters; `min_disparity` and `num_disparities` are replaced likewise.
    pub semidense: SemiDenseParams,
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
            matcher: Matcher::Sgm,
            working_depth_m: None,
            min_depth_m: 0.3,
            max_depth_m: 1.0,
            mask_ranges: true,
            exact_triangulation: false,
            mesh: true,
            poisson: false,
            rectify: RectifyOptions::default(),
            sgm: SgmParams::default(),
            semidense: SemiDenseParams::default(),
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

/// A raw (unrectified) stereo pair with optional target masks (non-zero = target), as the
/// cameras of the rig see them.
#[derive(Debug, Clone)]
pub struct StereoInput {
    /// Raw left image.
    pub left: RgbImage,
    /// Raw right image.
    pub right: RgbImage,
    /// Target mask of the raw left image.
    pub left_mask: Option<GrayImage>,
    /// Target mask of the raw right image.
    pub right_mask: Option<GrayImage>,
}

/// Extra figures of exact triangulation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ExactStats {
    /// Matches triangulated exactly.
    pub points: usize,
    /// Matches whose rays did not meet in water (dropped).
    pub failed: usize,
    /// Mean closest distance between the two rays, mm (0 for a perfect match and model).
    pub mean_gap_mm: f64,
    /// Mean distance between the exact and the approximate point of the same match, mm.
    pub mean_shift_mm: f64,
}

/// Everything [`reconstruct`] produces.
#[derive(Debug, Clone)]
pub struct Reconstruction {
    /// Rectified left image (the mesh texture).
    pub rectified_left: RgbImage,
    /// Rectified right image.
    pub rectified_right: RgbImage,
    /// Rectified left target mask.
    pub rectified_mask: Option<GrayImage>,
    /// Rectified right target mask.
    pub rectified_right_mask: Option<GrayImage>,
    /// Disparity and confidence, rectified left frame.
    pub disparity: DisparityResult,
    /// `(min_disparity, num_disparities)` of the depth range.
    pub disparity_range: (i32, u32),
    /// `(min_disparity, num_disparities)` actually searched (narrowed by the masks).
    pub searched_range: (i32, u32),
    /// The cleaned cloud with colours and normals, raw left camera frame, metres (exact points
    /// with `exact_triangulation`).
    pub cloud: PointCloud,
    /// Rectified left pixel of each point of [`Self::cloud`].
    pub pixels: Vec<[u32; 2]>,
    /// With `exact_triangulation`: the approximate-model points of the same matches, for
    /// comparison.
    pub approximate_cloud: Option<PointCloud>,
    /// Statistics of exact triangulation.
    pub exact: Option<ExactStats>,
    /// The 2.5-D mesh (UVs index [`Self::rectified_left`]).
    pub mesh: Option<TriMesh>,
    /// The screened Poisson mesh.
    pub poisson_mesh: Option<TriMesh>,
    /// The rectification used.
    pub rectification: StereoRectification,
    /// Depth of the calibration used (`None`: an in-air calibration).
    pub calibration_depth_m: Option<f64>,
    /// The matcher used.
    pub matcher: Matcher,
    /// Seconds per stage, in order.
    pub timings: Vec<(String, f64)>,
    /// Total seconds.
    pub seconds: f64,
}

/// Stage timer that reports to the progress callback: `(stage, 0.0)` when a stage starts and
/// `(stage, 1.0)` when it ends.
struct Stages<'a> {
    progress: &'a mut dyn FnMut(&str, f64),
    timings: Vec<(String, f64)>,
    current: Option<(&'static str, Instant)>,
}

impl Stages<'_> {
    fn begin(&mut self, name: &'static str) {
        self.end();
        (self.progress)(name, 0.0);
        self.current = Some((name, Instant::now()));
    }
    fn end(&mut self) {
        if let Some((name, t)) = self.current.take() {
            self.timings.push((name.to_string(), t.elapsed().as_secs_f64()));
            (self.progress)(name, 1.0);
        }
    }
}

/// Rectifies a raw mask: bilinear remap, then `>= 128` is inside (255).
fn rectify_mask(rectifier: &StereoRectifier, side: Side, mask: &GrayImage, what: &str) -> Result<GrayImage> {
    let mut m = rectifier.rectify(side, mask, what)?;
    for v in m.iter_mut() {
        *v = if *v >= 128 { 255 } else { 0 };
    }
    Ok(m)
}

/// The disparity search range `(min_disparity, num_disparities)` for depths
/// `[min_depth_m, max_depth_m]` in rectification `rect`: `d = f·B / z + (cx1 − cx2)`, widened by
/// `margin_px`. Fails with a clear error when it does not fit the rectified image.
pub fn disparity_range_for_depths(rect: &StereoRectification, min_depth_m: f64, max_depth_m: f64, margin_px: f64) -> Result<(i32, u32)> {
    let (f, b) = (rect.focal_px(), rect.baseline_m);
    let offs = rect.left.cx - rect.right.cx;
    let d_of = |z: f64| f * b / z + offs;
    let lo = (d_of(max_depth_m) - margin_px).floor().max(0.0);
    let hi = (d_of(min_depth_m) + margin_px).ceil();
    let w = rect.left.width as f64;
    if !(hi.is_finite() && hi > lo) {
        return Err(Error::invalid("depth range", format!("[{min_depth_m}, {max_depth_m}] m gives no disparity range (f = {f:.1} px, B = {:.1} mm)", b * 1e3)));
    }
    if hi >= w || hi - lo + 1.0 > 1024.0 {
        // The nearest depth whose disparity (plus margin) still fits the image.
        let z_fit = f * b / ((w - 1.0).min(lo + 1023.0) - margin_px - offs);
        return Err(Error::invalid(
            "depth range",
            format!(
                "disparity range larger than the image: depths [{min_depth_m}, {max_depth_m}] m need disparities {lo:.0}..{hi:.0} px \
                 (f = {f:.1} px, B = {:.1} mm) but the rectified image is {w:.0} px wide; raise the minimum depth to at least {:.3} m \
                 (--depth-range-m MIN:MAX)",
                b * 1e3,
                if z_fit > 0.0 { z_fit } else { f64::INFINITY }
            ),
        ));
    }
    Ok((lo as i32, (hi - lo + 1.0) as u32))
}

fn check_input(input: &StereoInput) -> Result<()> {
    let (l, r) = (input.left.dimensions(), input.right.dimensions());
    if l != r {
        return Err(Error::Mismatch(format!(
            "left image is {}x{} but right image is {}x{}; give the two images of one stereo pair",
            l.0, l.1, r.0, r.1
        )));
    }
    for (name, m) in [("left mask", &input.left_mask), ("right mask", &input.right_mask)] {
        if let Some(m) = m
            && m.dimensions() != l
        {
            return Err(Error::Mismatch(format!(
                "{name} is {}x{} but the images are {}x{}; give the mask of that image",
                m.width(),
                m.height(),
                l.0,
                l.1
            )));
        }
    }
    Ok(())
}

/// Exact refractive triangulation of the matches of `cloud` (rectified left pixel and its
/// disparity): returns per point the exact position and ray gap, `None` where the rays fail.
fn exact_points(phys: &PhysicalRig, rect: &StereoRectification, disparity: &FloatImage, pixels: &[[u32; 2]]) -> Vec<Option<(Vector3<f64>, f64)>> {
    let mut out: Vec<Option<(Vector3<f64>, f64)>> = vec![None; pixels.len()];
    // Small chunks: par_rows deals blocks of 8 chunks round-robin, so this balances ~10^4 points.
    const CHUNK: usize = 256;
    crate::synth::render::par_rows(&mut out, CHUNK, |ci, chunk| {
        for (k, o) in chunk.iter_mut().enumerate() {
            let [x, y] = pixels[ci * CHUNK + k];
            let d = disparity.get_pixel(x, y).0[0] as f64;
            let (xf, yf) = (x as f64, y as f64);
            let Some(l) = rect.unrectify_point(Side::Left, Vector2::new(xf, yf)) else { continue };
            let Some(r) = rect.unrectify_point(Side::Right, Vector2::new(xf - d, yf)) else { continue };
            if let Some(hit) = triangulate_refractive(phys, l, r) {
                *o = Some((hit.point, hit.gap_m));
            }
        }
    });
    out
}

/// Runs the pipeline (see the module documentation) on a raw pair of `rig`. `progress` is called
/// with `(stage, 0.0)` when a stage starts and `(stage, 1.0)` when it ends; stages are
/// `rectify`, `match`, `triangulate`, `outliers`, `normals`, `mesh`, `poisson` (those that run).
pub fn reconstruct(rig: &Rig, input: &StereoInput, opts: &ReconstructOptions, progress: &mut dyn FnMut(&str, f64)) -> Result<Reconstruction> {
    let t0 = Instant::now();
    opts.validate()?;
    check_input(input)?;
    let phys = if opts.exact_triangulation {
        let p = rig.physical.as_ref().ok_or_else(|| {
            Error::invalid(
                "exact triangulation",
                format!("rig {:?} has no `physical` section (housing and port description); add it or triangulate without --exact", rig.name),
            )
        })?;
        let (w, h) = input.left.dimensions();
        if (p.left.camera.width, p.left.camera.height) != (w, h) || (p.right.camera.width, p.right.camera.height) != (w, h) {
            return Err(Error::Mismatch(format!(
                "the rig's physical cameras are {}x{} / {}x{} but the images are {w}x{h}; use the rig made for this resolution",
                p.left.camera.width, p.left.camera.height, p.right.camera.width, p.right.camera.height
            )));
        }
        Some(p)
    } else {
        None
    };
    let calib = rig.calibration_for_depth(opts.working_depth())?;
    let mut st = Stages { progress, timings: Vec::new(), current: None };

    st.begin("rectify");
    let rectifier = StereoRectifier::new(calib, &opts.rectify)?;
    let rect = rectifier.rect.clone();
    let rectified_left = rectifier.rectify(Side::Left, &input.left, "left image")?;
    let rectified_right = rectifier.rectify(Side::Right, &input.right, "right image")?;
    let rectified_mask = input.left_mask.as_ref().map(|m| rectify_mask(&rectifier, Side::Left, m, "left mask")).transpose()?;
    let rectified_right_mask = input.right_mask.as_ref().map(|m| rectify_mask(&rectifier, Side::Right, m, "right mask")).transpose()?;
    let grey_left = image::imageops::grayscale(&rectified_left);
    let grey_right = image::imageops::grayscale(&rectified_right);
    let disparity_range = disparity_range_for_depths(&rect, opts.min_depth_m, opts.max_depth_m, opts.disparity_margin_px)?;

    st.begin("match");
    // Per-pixel bounds from the masks' row extents (the paper's mask-limited search); the
    // semi-dense matcher takes only their global range.
    let bounds = match (&rectified_mask, opts.mask_ranges) {
        (Some(m), true) => {
            let (lo, n) = disparity_range;
            Some(DisparityBounds::from_masks(m, rectified_right_mask.as_ref(), lo as f32, (lo + n as i32 - 1) as f32, opts.disparity_margin_px as f32)?)
        }
        _ => None,
    };
    let searched = match &bounds {
        Some(b) => b.global_range(rectified_mask.as_ref()).unwrap_or(disparity_range),
        None => disparity_range,
    };
    let disparity = match opts.matcher {
        Matcher::Sgm => {
            let params = SgmParams { min_disparity: disparity_range.0, num_disparities: disparity_range.1, ..opts.sgm };
            sgm_bounded(&grey_left, &grey_right, &params, rectified_mask.as_ref(), bounds.as_ref())?
        }
        Matcher::SemiDense => {
            let params = SemiDenseParams { min_disparity: searched.0, num_disparities: searched.1, ..opts.semidense };
            semi_dense(&grey_left, &grey_right, &params, rectified_mask.as_ref())?
        }
    };

    st.begin("triangulate");
    let topts = DisparityOptions {
        frame: PointFrame::RawLeft,
        min_depth_m: opts.min_depth_m,
        max_depth_m: opts.max_depth_m,
        min_confidence: opts.min_confidence,
    };
    let mut dc = triangulate_disparity(&disparity.disparity, Some(&disparity.confidence), Some(&rectified_left), &rect, &topts)?;
    let mut approximate_cloud = None;
    let mut exact = None;
    if let Some(phys) = phys {
        let ex = exact_points(phys, &rect, &disparity.disparity, &dc.pixels);
        let keep: Vec<usize> = (0..ex.len()).filter(|&i| ex[i].is_some()).collect();
        let n = keep.len();
        let (mut gap, mut shift) = (0.0, 0.0);
        let mut approx = dc.cloud.select(&keep);
        let mut exact_cloud = approx.clone();
        for (j, &i) in keep.iter().enumerate() {
            let (p, g) = ex[i].expect("kept");
            gap += g;
            shift += (p - approx.positions[j]).norm();
            exact_cloud.positions[j] = p;
        }
        exact = Some(ExactStats {
            points: n,
            failed: ex.len() - n,
            mean_gap_mm: if n > 0 { 1e3 * gap / n as f64 } else { f64::NAN },
            mean_shift_mm: if n > 0 { 1e3 * shift / n as f64 } else { f64::NAN },
        });
        dc.pixels = keep.iter().map(|&i| dc.pixels[i]).collect();
        approx.normals = None;
        approximate_cloud = Some(approx);
        dc.cloud = exact_cloud;
    }
    if dc.cloud.len() < 3 {
        return Err(Error::Numerical(format!(
            "only {} 3-D points: the {} matcher found almost no valid disparity within depths [{}, {}] m; check the depth range \
             (--depth-range-m), the masks and that the images are a rectifiable pair of this rig",
            dc.cloud.len(),
            opts.matcher,
            opts.min_depth_m,
            opts.max_depth_m
        )));
    }

    if opts.outlier_k > 0 && dc.cloud.len() > opts.outlier_k {
        st.begin("outliers");
        let keep = statistical_outlier_indices(&dc.cloud.positions, opts.outlier_k, opts.outlier_std_ratio)?;
        dc.cloud = dc.cloud.select(&keep);
        dc.pixels = keep.iter().map(|&i| dc.pixels[i]).collect();
        approximate_cloud = approximate_cloud.map(|c| c.select(&keep));
    }

    st.begin("normals");
    let k = opts.normals_k.min(dc.cloud.len());
    dc.cloud.estimate_normals(k.max(3), &Vector3::zeros())?;

    let mut mesh = None;
    if opts.mesh {
        st.begin("mesh");
        let dcm = DisparityCloud { cloud: dc.cloud.clone(), pixels: dc.pixels.clone() };
        mesh = Some(mesh_from_disparity(&dcm, rectified_left.dimensions(), rectified_mask.as_ref(), &opts.mesh_options)?);
    }
    let mut poisson_mesh = None;
    if opts.poisson {
        st.begin("poisson");
        let normals = dc.cloud.normals.as_ref().expect("normals were estimated");
        let mut pm = screened_poisson(&dc.cloud.positions, normals, &opts.poisson_options)?;
        // Texture coordinates by projection into the rectified left camera, as the 2.5-D mesh has.
        let rect_from_left = nalgebra::Isometry3::from_parts(Default::default(), rect.rect_from_left.into());
        pm.set_uvs_by_projection(&rect.left, &rect_from_left);
        poisson_mesh = Some(pm);
    }
    st.end();
    let timings = st.timings;
    Ok(Reconstruction {
        rectified_left,
        rectified_right,
        rectified_mask,
        rectified_right_mask,
        disparity,
        disparity_range,
        searched_range: searched,
        cloud: dc.cloud,
        pixels: dc.pixels,
        approximate_cloud,
        exact,
        mesh,
        poisson_mesh,
        rectification: rect,
        calibration_depth_m: calib.depth_m,
        matcher: opts.matcher,
        timings,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

/// Ground truth of a pair.
#[derive(Debug, Clone, Default)]
pub struct GroundTruth {
    /// Disparity in the rectified left frame of the rig's calibration (default
    /// [`RectifyOptions`]), `inf` where invalid.
    pub disparity: Option<FloatImage>,
    /// The target surface, raw left camera frame, metres.
    pub mesh: Option<TriMesh>,
    /// Depth of the target (the scene's `depth_m`), metres.
    pub depth_m: Option<f64>,
}

/// Scores of a reconstruction against ground truth. Field names are part of the JSON output that
/// scripts rely on; disparity scores are `NaN` (JSON `null`) without a ground-truth disparity.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Scores {
    /// % of evaluated pixels off by more than 0.5 px.
    pub bad_0_5_percent: f64,
    /// % off by more than 1 px.
    pub bad_1_percent: f64,
    /// % off by more than 2 px.
    pub bad_2_percent: f64,
    /// % off by more than 4 px.
    pub bad_4_percent: f64,
    /// % of ground-truth pixels missing or off by more than 2 px.
    pub bad_2_all_percent: f64,
    /// Mean absolute disparity error, px.
    pub epe_px: f64,
    /// % of ground-truth pixels (inside the mask) with an estimate.
    pub density_percent: f64,
    /// Shape RMSE after point-to-plane ICP to the ground-truth mesh, mm (`None` without a
    /// truth mesh).
    pub rmse_mm: Option<f64>,
    /// The same before ICP (the cloud where it was reconstructed), mm.
    pub rmse_before_icp_mm: Option<f64>,
    /// [`Self::rmse_mm`] of the approximate-model cloud when the reconstruction was exact.
    pub rmse_approximate_mm: Option<f64>,
    /// [`Self::rmse_before_icp_mm`] of the approximate-model cloud.
    pub rmse_approximate_before_icp_mm: Option<f64>,
    /// Points in the cloud.
    pub points: usize,
    /// Reconstruction seconds.
    pub seconds: f64,
}

/// Shape RMSE after ICP (mm) and before (mm) of `cloud` against `truth`
/// ([`shape_metrics`], default [`IcpOptions`]).
fn shape_rmse_mm(cloud: &[Vector3<f64>], truth: &TriMesh) -> Result<(f64, f64)> {
    let m = shape_metrics(cloud, truth, &IcpOptions::default())?;
    Ok((m.rmse_mm, m.rmse_before_icp_mm))
}

/// Scores `recon` against `truth`: disparity metrics within the rectified target mask (where the
/// reconstruction has one), shape RMSE against the truth mesh.
pub fn score(recon: &Reconstruction, truth: &GroundTruth) -> Result<Scores> {
    let approx = recon.approximate_cloud.as_ref().map(|c| c.positions.as_slice());
    score_parts(&recon.disparity.disparity, recon.rectified_mask.as_ref(), &recon.cloud.positions, approx, recon.seconds, truth)
}

/// [`score`] from the parts of a reconstruction: its disparity (rectified left frame), rectified
/// target mask, cloud (raw left frame), approximate-model cloud (with exact triangulation) and
/// seconds.
pub fn score_parts(
    disparity: &FloatImage,
    rectified_mask: Option<&GrayImage>,
    cloud: &[Vector3<f64>],
    approximate_cloud: Option<&[Vector3<f64>]>,
    seconds: f64,
    truth: &GroundTruth,
) -> Result<Scores> {
    let nan = f64::NAN;
    let mut s = Scores {
        bad_0_5_percent: nan,
        bad_1_percent: nan,
        bad_2_percent: nan,
        bad_4_percent: nan,
        bad_2_all_percent: nan,
        epe_px: nan,
        density_percent: nan,
        rmse_mm: None,
        rmse_before_icp_mm: None,
        rmse_approximate_mm: None,
        rmse_approximate_before_icp_mm: None,
        points: cloud.len(),
        seconds,
    };
    if let Some(gt) = &truth.disparity {
        let m = disparity_metrics(disparity, gt, rectified_mask)?;
        s.bad_0_5_percent = m.bad_0_5_percent;
        s.bad_1_percent = m.bad_1_percent;
        s.bad_2_percent = m.bad_2_percent;
        s.bad_4_percent = m.bad_4_percent;
        s.bad_2_all_percent = m.bad_2_all_percent;
        s.epe_px = m.epe_px;
        s.density_percent = m.density_percent;
    }
    if let Some(mesh) = &truth.mesh {
        let (after, before) = shape_rmse_mm(cloud, mesh)?;
        s.rmse_mm = Some(after);
        s.rmse_before_icp_mm = Some(before);
        if let Some(a) = approximate_cloud {
            let (after, before) = shape_rmse_mm(a, mesh)?;
            s.rmse_approximate_mm = Some(after);
            s.rmse_approximate_before_icp_mm = Some(before);
        }
    }
    Ok(s)
}

fn read_rgb(path: &Path) -> Result<RgbImage> {
    Ok(image::open(path).map_err(|source| Error::Image { path: path.into(), source })?.to_rgb8())
}

fn read_grey(path: &Path) -> Result<GrayImage> {
    Ok(image::open(path).map_err(|source| Error::Image { path: path.into(), source })?.to_luma8())
}

/// Reads a `uw-recon synth scene` folder: `left.png`, `right.png`, `rig.json` (required),
/// `mask.png` and `mask_right.png` (raw target masks), `disparity.pfm`, `mesh.ply` and
/// `scene.json` (its `spec.depth_m`), each if present. Errors name the missing or bad file.
pub fn load_scene_dir(dir: &Path) -> Result<(Rig, StereoInput, GroundTruth)> {
    if !dir.is_dir() {
        // `Format`, not `Io`: an `Io` error prints its message twice in a `{:#}` chain.
        return Err(Error::Format { path: dir.into(), reason: "not a folder; give a folder written by `uw-recon synth scene --out DIR`".into() });
    }
    let need = |name: &str| -> Result<PathBuf> {
        let p = dir.join(name);
        if p.is_file() {
            Ok(p)
        } else {
            Err(Error::Format { path: p, reason: format!("missing; a scene folder (from `uw-recon synth scene`) has {name}") })
        }
    };
    let rig = Rig::load(need("rig.json")?)?;
    let left = read_rgb(&need("left.png")?)?;
    let right = read_rgb(&need("right.png")?)?;
    let opt = |name: &str| Some(dir.join(name)).filter(|p| p.is_file());
    let left_mask = opt("mask.png").map(|p| read_grey(&p)).transpose()?;
    let right_mask = opt("mask_right.png").map(|p| read_grey(&p)).transpose()?;
    let disparity = opt("disparity.pfm").map(crate::pfm::read_pfm).transpose()?;
    let mesh = opt("mesh.ply").map(|p| crate::export::read_ply(p).map(|d| d.into_mesh())).transpose()?;
    let depth_m = match opt("scene.json") {
        Some(p) => {
            let text = std::fs::read_to_string(&p).map_err(|source| Error::Io { path: p.clone(), source })?;
            let v: serde_json::Value =
                serde_json::from_str(&text).map_err(|e| Error::Format { path: p.clone(), reason: format!("not JSON: {e}") })?;
            v.pointer("/spec/depth_m").and_then(|d| d.as_f64())
        }
        None => None,
    };
    Ok((rig, StereoInput { left, right, left_mask, right_mask }, GroundTruth { disparity, mesh, depth_m }))
}

/// Colour map for disparity images (Google's Turbo, polynomial approximation), `t` in `[0, 1]`.
fn turbo(t: f64) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0);
    let r = 0.13572138 + t * (4.61539260 + t * (-42.66032258 + t * (132.13108234 + t * (-152.94239396 + t * 59.28637943))));
    let g = 0.09140261 + t * (2.19418839 + t * (4.84296658 + t * (-14.18503333 + t * (4.27729857 + t * 2.82956604))));
    let b = 0.10667330 + t * (12.64194608 + t * (-60.58204836 + t * (110.36276771 + t * (-89.90310912 + t * 27.34824973))));
    [r, g, b].map(|c| (255.0 * c.clamp(0.0, 1.0)).round() as u8)
}

/// A colour-mapped disparity image: the 1st..99th percentile of valid disparities spread over
/// the Turbo map (near = red), invalid pixels black.
pub fn colorize_disparity(disparity: &FloatImage) -> RgbImage {
    let mut v: Vec<f32> = disparity.as_raw().iter().copied().filter(|d| d.is_finite()).collect();
    let (w, h) = disparity.dimensions();
    if v.is_empty() {
        return RgbImage::new(w, h);
    }
    v.sort_by(f32::total_cmp);
    let lo = v[v.len() / 100] as f64;
    let hi = v[(v.len() * 99 / 100).min(v.len() - 1)] as f64;
    let span = (hi - lo).max(1e-6);
    RgbImage::from_fn(w, h, |x, y| {
        let d = disparity.get_pixel(x, y).0[0];
        if d.is_finite() { Rgb(turbo((d as f64 - lo) / span)) } else { Rgb([0, 0, 0]) }
    })
}

/// Writes the outputs of a reconstruction into `dir` (created if needed) and returns the paths:
/// `cloud.ply` (binary, colours + normals), `mesh.ply`, `mesh.obj` + `mesh.mtl` + `mesh.png`
/// (texture: the rectified left image), `mesh.glb` (textured, glTF axes), `poisson.ply` /
/// `poisson.glb` (with Poisson), `disparity.pfm`, `disparity.png` (colour-mapped),
/// `confidence.png`, `rectified_left.png`, `rectified_right.png`, and `summary.json` when a
/// summary is given.
pub fn write_outputs(recon: &Reconstruction, dir: &Path, summary: Option<&serde_json::Value>) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|source| Error::Io { path: dir.into(), source })?;
    let mut files = Vec::new();
    let ply = PlyOptions::default();
    let p = dir.join("cloud.ply");
    write_ply_cloud(&p, &recon.cloud, &ply)?;
    files.push(p);
    if let Some(mesh) = &recon.mesh {
        let p = dir.join("mesh.ply");
        write_ply_mesh(&p, mesh, &ply)?;
        files.push(p);
        files.extend(write_obj(dir.join("mesh.obj"), mesh, Some(&recon.rectified_left))?);
        let p = dir.join("mesh.glb");
        write_glb(&p, mesh, &GlbOptions { texture: Some(&recon.rectified_left), ..Default::default() })?;
        files.push(p);
    }
    if let Some(mesh) = &recon.poisson_mesh {
        let p = dir.join("poisson.ply");
        write_ply_mesh(&p, mesh, &ply)?;
        files.push(p);
        if !mesh.positions.is_empty() {
            let p = dir.join("poisson.glb");
            write_glb(&p, mesh, &GlbOptions { texture: Some(&recon.rectified_left), ..Default::default() })?;
            files.push(p);
        }
    }
    let p = dir.join("disparity.pfm");
    crate::pfm::write_pfm(&p, &recon.disparity.disparity)?;
    files.push(p);
    let mut png = |name: &str, save: &dyn Fn(&Path) -> image::ImageResult<()>| -> Result<()> {
        let p = dir.join(name);
        save(&p).map_err(|source| Error::Image { path: p.clone(), source })?;
        files.push(p);
        Ok(())
    };
    png("disparity.png", &|p| colorize_disparity(&recon.disparity.disparity).save(p))?;
    let conf = &recon.disparity.confidence;
    png("confidence.png", &|p| {
        GrayImage::from_fn(conf.width(), conf.height(), |x, y| Luma([(255.0 * conf.get_pixel(x, y).0[0].clamp(0.0, 1.0)).round() as u8])).save(p)
    })?;
    png("rectified_left.png", &|p| recon.rectified_left.save(p))?;
    png("rectified_right.png", &|p| recon.rectified_right.save(p))?;
    if let Some(s) = summary {
        let p = dir.join("summary.json");
        let text = serde_json::to_string_pretty(s).map_err(|e| Error::Format { path: p.clone(), reason: e.to_string() })?;
        std::fs::write(&p, text + "\n").map_err(|source| Error::Io { path: p.clone(), source })?;
        files.push(p);
    }
    Ok(files)
}

/// A JSON record of a reconstruction (no arrays): matcher, range, sizes, stage timings, exact
/// triangulation figures.
pub fn summary_json(recon: &Reconstruction) -> serde_json::Value {
    let timings: serde_json::Map<String, serde_json::Value> = recon.timings.iter().map(|(k, v)| (k.clone(), serde_json::json!(v))).collect();
    serde_json::json!({
        "matcher": recon.matcher.name(),
        "min_disparity": recon.disparity_range.0,
        "num_disparities": recon.disparity_range.1,
        "searched_min_disparity": recon.searched_range.0,
        "searched_num_disparities": recon.searched_range.1,
        "image_size": [recon.rectified_left.width(), recon.rectified_left.height()],
        "points": recon.cloud.len(),
        "mesh_triangles": recon.mesh.as_ref().map(|m| m.triangles.len()),
        "poisson_triangles": recon.poisson_mesh.as_ref().map(|m| m.triangles.len()),
        "exact_triangulation": recon.exact,
        "focal_px": recon.rectification.focal_px(),
        "baseline_m": recon.rectification.baseline_m,
        "calibration_depth_m": recon.calibration_depth_m,
        "stage_seconds": timings,
        "seconds": recon.seconds,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::PinholeCamera;
    use crate::rig::StereoCalibration;
    use crate::synth::scene::{PatternKind, SceneKind, SceneRender, SceneSpec, render_scene};
    use nalgebra::Isometry3;

    /// A 320x240 fish at 0.6 m with the wave pattern, 1 sample per pixel (fast in debug).
    fn fish() -> SceneRender {
        let mut spec = SceneSpec::new(SceneKind::Fish, 0.6);
        spec.pattern = PatternKind::Wave;
        spec.size = Some((320, 240));
        spec.supersample = 1;
        spec.seed = 3;
        render_scene(&crate::presets::builtin_rig("housing").unwrap(), &spec).unwrap()
    }

    fn input(r: &SceneRender) -> StereoInput {
        StereoInput { left: r.left.clone(), right: r.right.clone(), left_mask: Some(r.mask.clone()), right_mask: None }
    }

    fn opts() -> ReconstructOptions {
        ReconstructOptions { min_depth_m: 0.4, max_depth_m: 0.9, ..Default::default() }
    }

    #[test]
    fn matcher_names_parse_back() {
        for m in Matcher::ALL {
            assert_eq!(Matcher::parse(m.name()).unwrap(), m);
            assert_eq!(serde_json::to_value(m).unwrap(), serde_json::json!(m.name()));
        }
        assert!(Matcher::parse("bm").unwrap_err().to_string().contains("sgm or semi-dense"));
    }

    /// The range holds d = f·B/z of both ends (within the 2 px margin + rounding) and a depth
    /// range nearer than the image allows is a clear error, as is an empty one.
    #[test]
    fn disparity_range_covers_the_depths_and_rejects_what_does_not_fit() {
        let cam = PinholeCamera::ideal(320, 240, 300.0);
        let calib = StereoCalibration {
            depth_m: Some(0.6),
            left: cam,
            right: cam,
            left_from_right: Isometry3::translation(0.1, 0.0, 0.0),
            rms_px: None,
        };
        let rect = crate::rectify::stereo_rectify(&calib, &RectifyOptions::default()).unwrap();
        let f = rect.focal_px();
        let (lo, n) = disparity_range_for_depths(&rect, 0.4, 0.9, 2.0).unwrap();
        let hi = lo + n as i32 - 1;
        let (d_far, d_near) = (f * 0.1 / 0.9, f * 0.1 / 0.4);
        assert!((lo as f64) <= d_far - 2.0 && (lo as f64) > d_far - 3.0, "{lo} vs {d_far}");
        assert!((hi as f64) >= d_near + 2.0 && (hi as f64) < d_near + 3.0, "{hi} vs {d_near}");
        let e = disparity_range_for_depths(&rect, 0.05, 0.9, 2.0).unwrap_err().to_string();
        assert!(e.contains("disparity range larger than the image") && e.contains("raise the minimum depth"), "{e}");
        let bad = ReconstructOptions { min_depth_m: 1.0, max_depth_m: 0.5, ..Default::default() };
        assert!(bad.validate().unwrap_err().to_string().contains("depth range"));
    }

    /// End to end on a rendered fish: the pipeline rectifies exactly as the simulator's ground
    /// truth does (identical rectified images), the truth disparity scores 0 and its cloud lies on the
    /// truth mesh (RMSE < 0.5 mm), SGM reaches EPE < 1 px with bad-2 < 5 % and density > 60 %
    /// inside the mask and RMSE < 6 mm, and every output exists.
    #[test]
    fn fish_scene_end_to_end() {
        let r = fish();
        let rig = &r.rig;
        let mut seen = Vec::new();
        let rec = reconstruct(rig, &input(&r), &opts(), &mut |s, f| seen.push((s.to_string(), f))).unwrap();
        let (sl, sr) = r.rectified.as_ref().unwrap();
        assert_eq!(rec.rectified_left.as_raw(), sl.as_raw(), "pipeline and ground truth must use the same rectification");
        assert_eq!(rec.rectified_right.as_raw(), sr.as_raw());
        let stages: Vec<&str> = rec.timings.iter().map(|(s, _)| s.as_str()).collect();
        assert_eq!(stages, ["rectify", "match", "triangulate", "outliers", "normals", "mesh"]);
        assert_eq!(seen.len(), 2 * stages.len());

        let truth = GroundTruth { disparity: r.disparity.clone(), mesh: Some(r.mesh.clone()), depth_m: Some(0.6) };
        let mut perfect = rec.clone();
        perfect.disparity.disparity = r.disparity.clone().unwrap();
        let s0 = score(&perfect, &truth).unwrap();
        assert_eq!((s0.bad_0_5_percent, s0.epe_px), (0.0, 0.0), "{s0:?}");
        assert!(s0.density_percent > 99.0, "{s0:?}");

        // The truth disparity triangulated with the approximate model lies on the truth mesh
        // (the central model fitted at the scene's depth): RMSE < 0.5 mm.
        let dc = triangulate_disparity(r.disparity.as_ref().unwrap(), None, None, &rec.rectification, &DisparityOptions::default()).unwrap();
        let (rmse_truth, _) = shape_rmse_mm(&dc.cloud.positions, &r.mesh).unwrap();
        eprintln!("truth-disparity cloud: {} points, RMSE {rmse_truth:.4} mm", dc.cloud.len());
        assert!(rmse_truth < 0.5, "{rmse_truth} mm");

        let s = score(&rec, &truth).unwrap();
        eprintln!("{s:?}");
        // 1 px of disparity is z²/(f·B) ≈ 10 mm here; EPE ~0.4 px: RMSE below 6 mm.
        assert!(s.rmse_mm.unwrap() < 6.0, "{s:?}");
        assert!(s.epe_px < 1.0 && s.bad_2_percent < 5.0 && s.density_percent > 60.0, "{s:?}");
        assert_eq!(s.points, rec.cloud.len());
        let mesh = rec.mesh.as_ref().unwrap();
        assert!(mesh.triangles.len() > rec.cloud.len(), "{} triangles", mesh.triangles.len());
        // Every point is in front of the camera, near the fish (0.6 m ± its size).
        assert!(rec.cloud.positions.iter().all(|p| (0.4..0.9).contains(&p.z)));

        let dir = std::env::temp_dir().join(format!("uw-pipeline-out-{}", std::process::id()));
        let files = write_outputs(&rec, &dir, Some(&summary_json(&rec))).unwrap();
        for name in ["cloud.ply", "mesh.ply", "mesh.obj", "mesh.mtl", "mesh.png", "mesh.glb", "disparity.pfm", "disparity.png", "summary.json"] {
            assert!(files.contains(&dir.join(name)) && dir.join(name).is_file(), "{name}");
        }
        let back = crate::export::read_ply(dir.join("cloud.ply")).unwrap();
        assert_eq!(back.positions.len(), rec.cloud.len());
        assert!(back.colors.is_some() && back.normals.is_some());
        std::fs::remove_dir_all(&dir).ok();
    }

    /// The semi-dense matcher through the same pipeline: EPE < 1 px, density > 50 % inside the
    /// mask, RMSE < 8 mm (1 px ≈ 10 mm here).
    #[test]
    fn semi_dense_matcher_runs_through_the_pipeline() {
        let r = fish();
        let o = ReconstructOptions { matcher: Matcher::SemiDense, ..opts() };
        let rec = reconstruct(&r.rig, &input(&r), &o, &mut |_, _| {}).unwrap();
        assert_eq!(rec.matcher, Matcher::SemiDense);
        let truth = GroundTruth { disparity: r.disparity.clone(), mesh: Some(r.mesh.clone()), depth_m: None };
        let s = score(&rec, &truth).unwrap();
        assert!(s.epe_px < 1.0 && s.density_percent > 50.0 && s.rmse_mm.unwrap() < 8.0, "{s:?}");
    }

    /// Exact triangulation of the ground-truth disparity: the two refracted rays of each match
    /// nearly meet (mean gap < 0.5 mm; the only model error left is the ignored vertical offset),
    /// and the approximate cloud of the same matches is kept for comparison.
    #[test]
    fn exact_triangulation_of_true_matches_closes_the_rays() {
        let r = fish();
        let o = ReconstructOptions { exact_triangulation: true, mesh: false, outlier_k: 0, ..opts() };
        // Run the pipeline, then re-triangulate the truth through the same rectification.
        let rec = reconstruct(&r.rig, &input(&r), &o, &mut |_, _| {}).unwrap();
        let ex = rec.exact.unwrap();
        assert!(ex.points > 1000 && ex.failed * 100 < ex.points, "{ex:?}");
        assert_eq!(rec.approximate_cloud.as_ref().unwrap().len(), rec.cloud.len());
        let gt = r.disparity.as_ref().unwrap();
        let pixels: Vec<[u32; 2]> = (0..gt.height())
            .flat_map(|y| (0..gt.width()).map(move |x| [x, y]))
            .filter(|&[x, y]| gt.get_pixel(x, y).0[0].is_finite())
            .collect();
        let pts = exact_points(r.rig.physical.as_ref().unwrap(), &rec.rectification, gt, &pixels);
        let gaps: Vec<f64> = pts.iter().flatten().map(|(_, g)| *g).collect();
        assert!(gaps.len() * 100 > pixels.len() * 99);
        let mean_gap = gaps.iter().sum::<f64>() / gaps.len() as f64;
        assert!(mean_gap < 5e-4, "mean gap {} mm", mean_gap * 1e3);
    }

    /// Bad input fails with errors that say what to fix: size mismatch between the images, a
    /// rig for another resolution, a mask of the wrong size, an unbuilt matcher... never a panic.
    #[test]
    fn bad_input_errors_name_the_problem() {
        let r = fish();
        let mut i = input(&r);
        i.right = RgbImage::new(160, 120);
        let e = reconstruct(&r.rig, &i, &opts(), &mut |_, _| {}).unwrap_err().to_string();
        assert!(e.contains("right image is 160x120"), "{e}");
        let small = StereoInput { left: RgbImage::new(160, 120), right: RgbImage::new(160, 120), left_mask: None, right_mask: None };
        let e = reconstruct(&r.rig, &small, &opts(), &mut |_, _| {}).unwrap_err().to_string();
        assert!(e.contains("left image is 160x120") && e.contains("calibration"), "{e}");
        let mut i = input(&r);
        i.left_mask = Some(GrayImage::new(10, 10));
        assert!(reconstruct(&r.rig, &i, &opts(), &mut |_, _| {}).unwrap_err().to_string().contains("left mask is 10x10"));
        let o = ReconstructOptions { min_depth_m: 0.01, ..opts() };
        let e = reconstruct(&r.rig, &input(&r), &o, &mut |_, _| {}).unwrap_err().to_string();
        assert!(e.contains("disparity range larger than the image"), "{e}");
    }

    /// `load_scene_dir` reads what `write_scene` writes (same pixels and rig) and names a missing
    /// file in its error.
    #[test]
    fn scene_dir_round_trip_and_missing_file() {
        let r = fish();
        let dir = std::env::temp_dir().join(format!("uw-pipeline-scene-{}", std::process::id()));
        crate::synth::scene::write_scene(&r, &dir).unwrap();
        let (rig, inp, gt) = load_scene_dir(&dir).unwrap();
        // serde_json (without `float_roundtrip`) may parse a float 1 ulp off: compare to 1e-12.
        fn close(a: &serde_json::Value, b: &serde_json::Value) -> bool {
            match (a, b) {
                (serde_json::Value::Number(x), serde_json::Value::Number(y)) => {
                    let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
                    (x - y).abs() <= 1e-12 * x.abs().max(1.0)
                }
                (serde_json::Value::Array(x), serde_json::Value::Array(y)) => x.len() == y.len() && x.iter().zip(y).all(|(a, b)| close(a, b)),
                (serde_json::Value::Object(x), serde_json::Value::Object(y)) => x.len() == y.len() && x.iter().all(|(k, v)| y.get(k).is_some_and(|w| close(v, w))),
                _ => a == b,
            }
        }
        let (a, b) = (serde_json::to_value(&rig.calibrations).unwrap(), serde_json::to_value(&r.rig.calibrations).unwrap());
        assert!(close(&a, &b), "{a} vs {b}");
        assert_eq!(inp.left.as_raw(), r.left.as_raw());
        assert_eq!(inp.left_mask.as_ref().unwrap().as_raw(), r.mask.as_raw());
        assert_eq!(gt.depth_m, Some(0.6));
        assert_eq!(gt.mesh.as_ref().unwrap().triangles.len(), r.mesh.triangles.len());
        let a = gt.disparity.unwrap();
        let b = r.disparity.as_ref().unwrap();
        assert!(a.as_raw().iter().zip(b.as_raw()).all(|(x, y)| x == y || (x.is_infinite() && y.is_infinite())));
        // The loaded rig.json with default options rectifies as the ground truth was made: the
        // pipeline's rectified images equal the scene's left_rect.png / right_rect.png (at most
        // 0.1 % of the values 1 grey level off, from the 1-ulp JSON parse).
        let rec = reconstruct(&rig, &inp, &opts(), &mut |_, _| {}).unwrap();
        for (mine, file) in [(&rec.rectified_left, "left_rect.png"), (&rec.rectified_right, "right_rect.png")] {
            let theirs = image::open(dir.join(file)).unwrap().to_rgb8();
            let diff: Vec<i16> = mine.as_raw().iter().zip(theirs.as_raw()).map(|(a, b)| *a as i16 - *b as i16).filter(|d| *d != 0).collect();
            assert!(diff.len() * 1000 <= mine.as_raw().len() && diff.iter().all(|d| d.abs() <= 1), "{file}: {} values differ", diff.len());
        }
        std::fs::remove_file(dir.join("right.png")).unwrap();
        let e = load_scene_dir(&dir).unwrap_err().to_string();
        assert!(e.contains("right.png") && e.contains("missing"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
