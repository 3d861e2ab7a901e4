//! [`Pipeline`]: the stages in order, from a raw (or rectified) pair to a cleaned, textured 3-D
//! reconstruction.

use crate::config::{Config, MaskSource, Triangulation};
use crate::error::Result;
use crate::estimate::{DisparityEstimator, MatchGeometry, MatchPair, Sgm};
use crate::options::{MeshMethod, NeighbourSearch, ReconstructOptions};
use crate::segment::{Segmenter, TargetMasks};
use crate::stage::{Progress, StageTimer};
use crate::texture::TextureRestorer;
use image::{GrayImage, RgbImage};
use nalgebra::{Vector2, Vector3};
use serde::Serialize;
use std::sync::Arc;
use std::time::Instant;
use uw_core::cloud::organised::{OrganisedCloud, window_radius_for_k};
use uw_core::cloud::{PointCloud, estimate_normals, statistical_outlier_indices};
use uw_core::error::Error as CoreError;
use uw_core::mesh::poisson::screened_poisson;
use uw_core::mesh::{TriMesh, mesh_from_disparity, mesh_from_grid};
use uw_core::pfm::FloatImage;
use uw_core::rectify::{Side, StereoRectification, StereoRectifier};
use uw_core::rig::{PhysicalRig, Rig};
use uw_core::stereo::{DisparityBounds, DisparityResult, RefineStats, refine_disparity};
use uw_core::triangulate::{
    DisparityCloud, DisparityOptions, PointFrame, triangulate_disparity, triangulate_refractive,
};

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

/// A pair that is already rectified (e.g. a Middlebury folder), with optional target masks in
/// the rectified frames.
#[derive(Debug, Clone)]
pub struct RectifiedInput {
    /// Rectified left image.
    pub left: RgbImage,
    /// Rectified right image (same size).
    pub right: RgbImage,
    /// Target mask of the rectified left image (non-zero = target).
    pub left_mask: Option<GrayImage>,
    /// Target mask of the rectified right image.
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

/// Everything the pipeline produces.
#[derive(Debug, Clone)]
pub struct Reconstruction {
    /// Rectified left image.
    pub rectified_left: RgbImage,
    /// Rectified right image.
    pub rectified_right: RgbImage,
    /// Rectified left target mask: the one used (the segmenter's, or the input's).
    pub rectified_mask: Option<GrayImage>,
    /// Rectified right target mask used.
    pub rectified_right_mask: Option<GrayImage>,
    /// The rectified true left target mask when one was given
    /// ([`Pipeline::reconstruct_with_truth`]); scoring counts the pixels inside it.
    pub truth_mask: Option<GrayImage>,
    /// Intersection over union of [`Self::rectified_mask`] and [`Self::truth_mask`] (rectified
    /// left frame; `None` without either).
    pub mask_iou: Option<f64>,
    /// The texture of the mesh and the colours of the cloud: the rectified left image, restored
    /// by the texture stage when the pipeline has one.
    pub texture: RgbImage,
    /// Disparity and confidence, rectified left frame.
    pub disparity: DisparityResult,
    /// `(min_disparity, num_disparities)` of the depth range.
    pub disparity_range: (i32, u32),
    /// `(min_disparity, num_disparities)` actually searched (narrowed by the masks).
    pub searched_range: (i32, u32),
    /// The cleaned cloud with colours and normals, raw left camera frame, metres (exact points
    /// with exact triangulation).
    pub cloud: PointCloud,
    /// Rectified left pixel of each point of [`Self::cloud`].
    pub pixels: Vec<[u32; 2]>,
    /// With exact triangulation: the approximate-model points of the same matches, for
    /// comparison.
    pub approximate_cloud: Option<PointCloud>,
    /// Statistics of exact triangulation.
    pub exact: Option<ExactStats>,
    /// The 2.5-D mesh (UVs index [`Self::texture`]).
    pub mesh: Option<TriMesh>,
    /// The screened Poisson mesh.
    pub poisson_mesh: Option<TriMesh>,
    /// The rectification used.
    pub rectification: StereoRectification,
    /// Depth of the calibration used (`None`: an in-air calibration).
    pub calibration_depth_m: Option<f64>,
    /// Name of the disparity estimator.
    pub matcher: String,
    /// The estimator's [`DisparityEstimator::details`] (learned matchers: model, backend,
    /// aggregation; `null` for the classical ones).
    pub matcher_details: serde_json::Value,
    /// Name of the segmenter (`None`: the masks given with the input).
    pub segmenter: Option<String>,
    /// The segmenter's [`Segmenter::details`] (`null` without one).
    pub segmenter_details: serde_json::Value,
    /// Name of the texture restorer (`None`: the captured texture).
    pub restorer: Option<String>,
    /// The restorer's [`TextureRestorer::details`] (`null` without one).
    pub restorer_details: serde_json::Value,
    /// Name of the eraser the match stage saw images from (`None`: the images as captured).
    pub eraser: Option<String>,
    /// Where the masks used came from for this pair: `given` (with the input), `unet` (the
    /// segment stage) or `none`.
    pub masks_from: MaskSource,
    /// What the refine stage did (`None`: no refine stage).
    pub refine: Option<RefineStats>,
    /// The configuration of the pipeline that made it ([`Pipeline::config`]).
    pub config: Option<Arc<Config>>,
    /// Seconds per stage, in order.
    pub timings: Vec<(String, f64)>,
    /// Total seconds.
    pub seconds: f64,
}

/// The reconstruction pipeline: the stages in order (see the crate documentation), with a
/// pluggable match stage ([`DisparityEstimator`]), an optional segment stage ([`Segmenter`])
/// and an optional texture stage ([`TextureRestorer`]). Cheap to clone and safe to share
/// between threads: a server runs several pairs through one pipeline.
#[derive(Debug, Clone)]
pub struct Pipeline {
    /// Options of the geometric stages.
    pub options: ReconstructOptions,
    /// The match stage.
    pub estimator: Arc<dyn DisparityEstimator>,
    /// The segment stage; `None`: use the masks given with the input.
    pub segmenter: Option<Arc<dyn Segmenter>>,
    /// The texture stage; `None`: the texture is the rectified left image.
    pub restorer: Option<Arc<dyn TextureRestorer>>,
    /// The erase stage (the paper's matching on "erased" images): a restorer applied to both
    /// rectified views before the match stage; the texture stage still starts from the captured
    /// left view. `None`: match the images as captured.
    pub eraser: Option<Arc<dyn TextureRestorer>>,
    /// The configuration this pipeline was built from ([`Config::build`]; `None` for a pipeline
    /// assembled by hand); reports embed it.
    pub config: Option<Arc<Config>>,
}

impl Default for Pipeline {
    fn default() -> Self {
        Pipeline::new(ReconstructOptions::default())
    }
}

impl Pipeline {
    /// A pipeline with `options`, SGM as the estimator, the input's masks and the captured
    /// texture.
    pub fn new(options: ReconstructOptions) -> Self {
        Pipeline {
            options,
            estimator: Arc::new(Sgm::default()),
            segmenter: None,
            restorer: None,
            eraser: None,
            config: None,
        }
    }

    /// Uses the calibration for depth `depth_m` (e.g. a scene folder's depth, known only once
    /// the input is read), in the options and in the reported configuration.
    pub fn set_working_depth(&mut self, depth_m: f64) {
        self.options.working_depth_m = Some(depth_m);
        if let Some(c) = &self.config {
            let mut c = (**c).clone();
            c.depth.working_m = Some(depth_m);
            self.config = Some(Arc::new(c));
        }
    }

    /// The same pipeline with another match stage.
    pub fn with_estimator(mut self, estimator: Arc<dyn DisparityEstimator>) -> Self {
        self.estimator = estimator;
        self
    }

    /// The same pipeline with a segment stage.
    pub fn with_segmenter(mut self, segmenter: Arc<dyn Segmenter>) -> Self {
        self.segmenter = Some(segmenter);
        self
    }

    /// The same pipeline with a texture stage.
    pub fn with_restorer(mut self, restorer: Arc<dyn TextureRestorer>) -> Self {
        self.restorer = Some(restorer);
        self
    }

    /// The same pipeline matching on images restored by `eraser` (an erase stage before the
    /// match stage; masks, when known, limit its work as in the texture stage).
    pub fn with_eraser(mut self, eraser: Arc<dyn TextureRestorer>) -> Self {
        self.eraser = Some(eraser);
        self
    }

    /// The stages [`Self::reconstruct`] will run, in order (`rectified`: for
    /// [`Self::reconstruct_rectified`], without `rectify`; `input_has_masks`: the pair comes with
    /// a left mask, which the default mask rule uses instead of segmenting), for progress bars.
    /// `outliers` is
    /// skipped at run time when the cloud has no more points than `outlier_k`.
    pub fn planned_stages(&self, rectified: bool, input_has_masks: bool) -> Vec<&'static str> {
        let o = &self.options;
        let mut v = Vec::new();
        if !rectified {
            v.push("rectify");
        }
        let segments = match self.options.masks {
            MaskSource::Unet => true,
            MaskSource::Auto => !input_has_masks,
            MaskSource::Given | MaskSource::None => false,
        };
        if segments && self.segmenter.is_some() {
            v.push("segment");
        }
        if self.eraser.is_some() {
            v.push("erase");
        }
        v.push("match");
        if o.refine.is_some() {
            v.push("refine");
        }
        v.push("triangulate");
        if o.outlier_k > 0 {
            v.push("outliers");
        }
        v.push("normals");
        if o.mesh {
            v.push("mesh");
        }
        if o.poisson {
            v.push("poisson");
        }
        if self.restorer.is_some() {
            v.push("texture");
        }
        v
    }

    /// Runs every stage on a raw pair of `rig`: rectify (the calibration for the working depth,
    /// images and masks), segment, match, triangulate (approximate or exact), outliers, normals,
    /// mesh, poisson, texture (those that are configured). `progress` gets `(stage, 0.0)` and
    /// `(stage, 1.0)` around each.
    pub fn reconstruct(
        &self,
        rig: &Rig,
        input: &StereoInput,
        progress: &mut Progress<'_>,
    ) -> Result<Reconstruction> {
        self.reconstruct_with_truth(rig, input, input.left_mask.as_ref(), progress)
    }

    /// [`Self::reconstruct`] with the true target mask of the raw left image (e.g. a scene
    /// folder's `mask.png`), which need not be the mask used (`input.left_mask`, or the
    /// segmenter's): it is rectified with the images, kept in [`Reconstruction::truth_mask`]
    /// and compared with the mask used ([`Reconstruction::mask_iou`]). [`Self::reconstruct`]
    /// takes the input's left mask as the truth.
    pub fn reconstruct_with_truth(
        &self,
        rig: &Rig,
        input: &StereoInput,
        truth_mask: Option<&GrayImage>,
        progress: &mut Progress<'_>,
    ) -> Result<Reconstruction> {
        let t0 = Instant::now();
        let opts = &self.options;
        opts.validate()?;
        check_input(input)?;
        if let Some(m) = truth_mask
            && m.dimensions() != input.left.dimensions()
        {
            return Err(CoreError::Mismatch(format!(
                "the true left mask is {}x{} but the images are {}x{}; give the mask of the left image",
                m.width(),
                m.height(),
                input.left.width(),
                input.left.height()
            )).into());
        }
        let physical = physical_for(rig, input.left.dimensions());
        let geometry = physical.as_ref().ok().copied();
        let phys = match opts.triangulation {
            Triangulation::Exact => Some(physical?),
            Triangulation::Auto => geometry,
            Triangulation::Approximate => None,
        };
        let calib = rig.calibration_for_depth(opts.working_depth())?;
        let mut st = StageTimer::new(progress);

        st.begin("rectify");
        let rectifier = StereoRectifier::new(calib, &opts.rectify)?;
        let rect = rectifier.rect.clone();
        let rectified = RectifiedInput {
            left: rectifier.rectify(Side::Left, &input.left, "left image")?,
            right: rectifier.rectify(Side::Right, &input.right, "right image")?,
            left_mask: input
                .left_mask
                .as_ref()
                .map(|m| rectify_mask(&rectifier, Side::Left, m, "left mask"))
                .transpose()?,
            right_mask: input
                .right_mask
                .as_ref()
                .map(|m| rectify_mask(&rectifier, Side::Right, m, "right mask"))
                .transpose()?,
        };
        // The truth is often the mask used (`--mask truth`): rectified once.
        let truth = match (truth_mask, &input.left_mask) {
            (Some(t), Some(l)) if t == l => rectified.left_mask.clone(),
            (Some(t), _) => Some(rectify_mask(&rectifier, Side::Left, t, "true left mask")?),
            (None, _) => None,
        };
        self.run_rectified(rect, rectified, truth, phys, geometry, calib.depth_m, st, t0)
    }

    /// The stages after rectification, for a pair that is already rectified in `rect` (e.g.
    /// Middlebury data, whose `calib.txt` gives the rectified cameras); approximate
    /// triangulation only (the points are in the rectified left frame when `rect` has no
    /// rotation). `triangulation = exact` is refused (it needs the raw images' rig); `auto`
    /// triangulates approximately.
    pub fn reconstruct_rectified(
        &self,
        rect: &StereoRectification,
        input: &RectifiedInput,
        progress: &mut Progress<'_>,
    ) -> Result<Reconstruction> {
        let t0 = Instant::now();
        self.options.validate()?;
        if self.options.triangulation == Triangulation::Exact {
            return Err(CoreError::invalid(
                "exact triangulation",
                "a rectified pair has no raw images and ports to trace rays through; triangulate without --exact",
            ).into());
        }
        check_rectified_input(rect, input)?;
        self.run_rectified(
            rect.clone(),
            input.clone(),
            None,
            None,
            None,
            None,
            StageTimer::new(progress),
            t0,
        )
    }

    #[allow(clippy::too_many_arguments)]
    fn run_rectified(
        &self,
        rect: StereoRectification,
        input: RectifiedInput,
        truth_mask: Option<GrayImage>,
        phys: Option<&PhysicalRig>,
        geometry: Option<&PhysicalRig>,
        calibration_depth_m: Option<f64>,
        mut st: StageTimer<'_>,
        t0: Instant,
    ) -> Result<Reconstruction> {
        let opts = &self.options;
        let RectifiedInput { left: rectified_left, right: rectified_right, left_mask, right_mask } =
            input;
        let disparity_range = disparity_range_for_depths(
            &rect,
            opts.min_depth_m,
            opts.max_depth_m,
            opts.disparity_margin_px,
        )?;

        let (masks, masks_from) = match (opts.masks, &self.segmenter) {
            (MaskSource::None, _) => (TargetMasks::default(), MaskSource::None),
            (MaskSource::Given, _) | (MaskSource::Auto, _) if left_mask.is_some() => {
                (TargetMasks { left: left_mask, right: right_mask }, MaskSource::Given)
            }
            (MaskSource::Given, _) => {
                return Err(CoreError::invalid(
                    "masks",
                    "masks.source = given (--mask truth) but no masks came with this pair; give \
                     the pair's masks, or use masks.source = auto, unet or none",
                )
                .into());
            }
            (MaskSource::Unet | MaskSource::Auto, Some(seg)) => {
                st.begin("segment");
                let m = seg.segment(&rectified_left, &rectified_right)?;
                check_masks(seg.name(), &m, rectified_left.dimensions())?;
                if m.left.as_ref().is_some_and(|l| l.as_raw().iter().all(|&v| v == 0)) {
                    return Err(CoreError::Numerical(format!(
                        "segmenter {} found no target in the rectified left view, so there is nothing to match; check its model, \
                         or take the masks from elsewhere (--mask truth|none|PATH)",
                        seg.name()
                    )).into());
                }
                (m, MaskSource::Unet)
            }
            (MaskSource::Auto, None) => (TargetMasks::default(), MaskSource::None),
            (MaskSource::Unet, None) => {
                return Err(CoreError::invalid(
                    "masks",
                    "masks.source = unet but this pipeline has no segment stage; build it from a \
                     Config (Config::build) or add one (Pipeline::with_segmenter)",
                )
                .into());
            }
        };

        let erased = match &self.eraser {
            Some(er) => {
                st.begin("erase");
                let (l, r) = uw_core::par::join(
                    || er.restore(&rectified_left, masks.left.as_ref()),
                    || er.restore(&rectified_right, masks.right.as_ref()),
                );
                let (l, r) = (l?, r?);
                for (what, img) in [("left", &l), ("right", &r)] {
                    if img.dimensions() != rectified_left.dimensions() {
                        return Err(CoreError::Mismatch(format!(
                            "eraser {} returned a {}x{} {what} image for a {}x{} one",
                            er.name(),
                            img.width(),
                            img.height(),
                            rectified_left.width(),
                            rectified_left.height()
                        ))
                        .into());
                    }
                }
                Some((l, r))
            }
            None => None,
        };
        let (match_left, match_right) = match &erased {
            Some((l, r)) => (l, r),
            None => (&rectified_left, &rectified_right),
        };
        st.begin("match");
        let grey_left = image::imageops::grayscale(match_left);
        let grey_right = image::imageops::grayscale(match_right);
        // Per-pixel windows from the masks' row extents (the paper's mask-limited search).
        let bounds = match (&masks.left, opts.mask_ranges) {
            (Some(m), true) => {
                let (lo, n) = disparity_range;
                Some(DisparityBounds::from_masks(
                    m,
                    masks.right.as_ref(),
                    lo as f32,
                    (lo + n as i32 - 1) as f32,
                    opts.disparity_margin_px as f32,
                )?)
            }
            _ => None,
        };
        let pair = MatchPair {
            left: &grey_left,
            right: &grey_right,
            left_rgb: match_left,
            right_rgb: match_right,
            range: disparity_range,
            mask: masks.left.as_ref(),
            bounds: bounds.as_ref(),
            geometry: geometry.map(|physical| MatchGeometry { physical, rectification: &rect }),
        };
        let searched = pair.searched_range();
        let mut disparity = self.estimator.estimate(&pair)?;
        check_disparity(self.estimator.name(), &disparity, rectified_left.dimensions())?;
        let refine = match &opts.refine {
            Some(params) => {
                st.begin("refine");
                Some(refine_disparity(&grey_left, &grey_right, &mut disparity.disparity, params)?)
            }
            None => None,
        };

        st.begin("triangulate");
        let topts = DisparityOptions {
            frame: PointFrame::RawLeft,
            min_depth_m: opts.min_depth_m,
            max_depth_m: opts.max_depth_m,
            min_confidence: opts.min_confidence,
        };
        let mut dc = triangulate_disparity(
            &disparity.disparity,
            Some(&disparity.confidence),
            Some(&rectified_left),
            &rect,
            &topts,
        )?;
        let mut approximate_cloud = None;
        let mut exact = None;
        if let Some(phys) = phys {
            let (stats, approx) = exact_cloud(phys, &rect, &disparity, &mut dc);
            exact = Some(stats);
            approximate_cloud = Some(approx);
        }
        if dc.cloud.len() < 3 {
            return Err(CoreError::Numerical(format!(
                "only {} 3-D points: the {} matcher found almost no valid disparity within depths [{}, {}] m; check the depth range \
                 (--depth-range-m), the masks and that the images are a rectifiable pair of this rig",
                dc.cloud.len(),
                self.estimator.name(),
                opts.min_depth_m,
                opts.max_depth_m
            )).into());
        }

        // One organised view of the grid for the outliers, normals and mesh stages (remapped,
        // not rebuilt, after outlier removal).
        let size = rectified_left.dimensions();
        let organised = opts.neighbours == NeighbourSearch::Organised
            || (opts.mesh && opts.mesh_method == MeshMethod::Grid);
        let mut org = if organised {
            Some(OrganisedCloud::new(&dc.cloud.positions, &dc.pixels, size)?)
        } else {
            None
        };
        if opts.outlier_k > 0 && dc.cloud.len() > opts.outlier_k {
            st.begin("outliers");
            let keep = match (&org, opts.neighbours) {
                (Some(o), NeighbourSearch::Organised) => o.statistical_outlier_indices(
                    window_radius_for_k(opts.outlier_k),
                    opts.outlier_std_ratio,
                )?,
                _ => statistical_outlier_indices(
                    &dc.cloud.positions,
                    opts.outlier_k,
                    opts.outlier_std_ratio,
                )?,
            };
            // The view borrows the old arrays: remap its grid, select the arrays, view them again.
            let grid = org.take().map(|o| o.retain(&keep)).transpose()?;
            dc.cloud = dc.cloud.select(&keep);
            dc.pixels = keep.iter().map(|&i| dc.pixels[i]).collect();
            org = grid
                .map(|g| OrganisedCloud::with_grid(&dc.cloud.positions, &dc.pixels, g))
                .transpose()?;
            approximate_cloud = approximate_cloud.map(|c| c.select(&keep));
        }

        st.begin("normals");
        dc.cloud.normals = Some(match (&org, opts.neighbours) {
            (Some(o), NeighbourSearch::Organised) => o.normals(
                opts.normals_window_radius_px,
                opts.normals_max_depth_change,
                &Vector3::zeros(),
            )?,
            _ => {
                let k = opts.normals_k.min(dc.cloud.len());
                estimate_normals(&dc.cloud.positions, k.max(3), &Vector3::zeros())?
            }
        });

        let mut mesh = None;
        if opts.mesh {
            st.begin("mesh");
            mesh = Some(match (&org, opts.mesh_method) {
                (Some(o), MeshMethod::Grid) => mesh_from_grid(
                    o,
                    dc.cloud.colors.as_deref(),
                    masks.left.as_ref(),
                    &opts.mesh_options,
                )?,
                _ => mesh_from_disparity(&dc, size, masks.left.as_ref(), &opts.mesh_options)?,
            });
        }
        drop(org);
        let mut poisson_mesh = None;
        if opts.poisson {
            st.begin("poisson");
            let normals = dc
                .cloud
                .normals
                .as_ref()
                .ok_or_else(|| CoreError::Numerical("normals missing before Poisson".into()))?;
            let mut pm = screened_poisson(&dc.cloud.positions, normals, &opts.poisson_options)?;
            // Texture coordinates by projection into the rectified left camera, as the 2.5-D mesh has.
            let rect_from_left =
                nalgebra::Isometry3::from_parts(Default::default(), rect.rect_from_left.into());
            pm.set_uvs_by_projection(&rect.left, &rect_from_left);
            poisson_mesh = Some(pm);
        }

        let texture = match &self.restorer {
            Some(r) => {
                st.begin("texture");
                let t = r.restore(&rectified_left, masks.left.as_ref())?;
                if t.dimensions() != rectified_left.dimensions() {
                    return Err(CoreError::Mismatch(format!(
                        "texture restorer {} returned a {}x{} image for a {}x{} one",
                        r.name(),
                        t.width(),
                        t.height(),
                        rectified_left.width(),
                        rectified_left.height()
                    ))
                    .into());
                }
                recolor(&mut dc.cloud, &dc.pixels, &t);
                // The 2.5-D mesh's vertices are the cloud's points in order: the PLY's vertex
                // colours follow the restored texture too (OBJ and GLB sample it by UV).
                if let Some(m) = &mut mesh
                    && m.colors.is_some()
                    && m.positions.len() == dc.pixels.len()
                {
                    m.colors.clone_from(&dc.cloud.colors);
                }
                t
            }
            None => rectified_left.clone(),
        };
        let timings = st.finish();
        let mask_iou = match (&masks.left, &truth_mask) {
            (Some(m), Some(t)) => Some(crate::segment::mask_iou(m, t)?),
            _ => None,
        };
        Ok(Reconstruction {
            rectified_left,
            rectified_right,
            rectified_mask: masks.left,
            rectified_right_mask: masks.right,
            truth_mask,
            mask_iou,
            texture,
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
            calibration_depth_m,
            matcher: self.estimator.name().to_string(),
            matcher_details: self.estimator.details(),
            segmenter: self.segmenter.as_ref().map(|s| s.name().to_string()),
            segmenter_details: self
                .segmenter
                .as_ref()
                .map_or(serde_json::Value::Null, |s| s.details()),
            restorer: self.restorer.as_ref().map(|r| r.name().to_string()),
            eraser: self.eraser.as_ref().map(|r| r.name().to_string()),
            masks_from,
            refine,
            config: self.config.clone(),
            restorer_details: self
                .restorer
                .as_ref()
                .map_or(serde_json::Value::Null, |r| r.details()),
            timings,
            seconds: t0.elapsed().as_secs_f64(),
        })
    }
}

/// [`Pipeline::reconstruct`] with SGM and `opts`.
pub fn reconstruct(
    rig: &Rig,
    input: &StereoInput,
    opts: &ReconstructOptions,
    progress: &mut Progress<'_>,
) -> Result<Reconstruction> {
    Pipeline::new(opts.clone()).reconstruct(rig, input, progress)
}

/// The rig's `physical` section, checked against the image size (exact triangulation needs it).
pub(crate) fn physical_for(rig: &Rig, (w, h): (u32, u32)) -> Result<&PhysicalRig> {
    let p = rig.physical.as_ref().ok_or_else(|| {
        CoreError::invalid(
            "exact triangulation",
            format!("rig {:?} has no `physical` section (housing and port description); add it or triangulate without --exact", rig.name),
        )
    })?;
    if (p.left.camera.width, p.left.camera.height) != (w, h)
        || (p.right.camera.width, p.right.camera.height) != (w, h)
    {
        return Err(CoreError::Mismatch(format!(
            "the rig's physical cameras are {}x{} / {}x{} but the images are {w}x{h}; use the rig made for this resolution",
            p.left.camera.width, p.left.camera.height, p.right.camera.width, p.right.camera.height
        )).into());
    }
    Ok(p)
}

/// Rectifies a raw mask: bilinear remap, then `>= 128` is inside (255).
fn rectify_mask(
    rectifier: &StereoRectifier,
    side: Side,
    mask: &GrayImage,
    what: &str,
) -> Result<GrayImage> {
    let mut m = rectifier.rectify(side, mask, what)?;
    for v in m.iter_mut() {
        *v = if *v >= 128 { 255 } else { 0 };
    }
    Ok(m)
}

/// The disparity search range `(min_disparity, num_disparities)` for depths
/// `[min_depth_m, max_depth_m]` in rectification `rect`: `d = f·B / z + (cx1 − cx2)`, widened by
/// `margin_px`. Fails with a clear error when it does not fit the rectified image.
pub fn disparity_range_for_depths(
    rect: &StereoRectification,
    min_depth_m: f64,
    max_depth_m: f64,
    margin_px: f64,
) -> Result<(i32, u32)> {
    let (f, b) = (rect.focal_px(), rect.baseline_m);
    let offs = rect.left.cx - rect.right.cx;
    let d_of = |z: f64| f * b / z + offs;
    let lo = (d_of(max_depth_m) - margin_px).floor().max(0.0);
    let hi = (d_of(min_depth_m) + margin_px).ceil();
    let w = rect.left.width as f64;
    if !(hi.is_finite() && hi > lo) {
        return Err(CoreError::invalid(
            "depth range",
            format!(
                "[{min_depth_m}, {max_depth_m}] m gives no disparity range (f = {f:.1} px, B = {:.1} mm)",
                b * 1e3
            ),
        ).into());
    }
    if hi >= w || hi - lo + 1.0 > 1024.0 {
        // The nearest depth whose disparity (plus margin) still fits the image.
        let z_fit = f * b / ((w - 1.0).min(lo + 1023.0) - margin_px - offs);
        return Err(CoreError::invalid(
            "depth range",
            format!(
                "disparity range larger than the image: depths [{min_depth_m}, {max_depth_m}] m need disparities {lo:.0}..{hi:.0} px \
                 (f = {f:.1} px, B = {:.1} mm) but the rectified image is {w:.0} px wide; raise the minimum depth to at least {:.3} m \
                 (--depth-range-m MIN:MAX)",
                b * 1e3,
                if z_fit > 0.0 { z_fit } else { f64::INFINITY }
            ),
        ).into());
    }
    Ok((lo as i32, (hi - lo + 1.0) as u32))
}

fn check_input(input: &StereoInput) -> Result<()> {
    let (l, r) = (input.left.dimensions(), input.right.dimensions());
    if l != r {
        return Err(CoreError::Mismatch(format!(
            "left image is {}x{} but right image is {}x{}; give the two images of one stereo pair",
            l.0, l.1, r.0, r.1
        ))
        .into());
    }
    for (name, m) in [("left mask", &input.left_mask), ("right mask", &input.right_mask)] {
        if let Some(m) = m
            && m.dimensions() != l
        {
            return Err(CoreError::Mismatch(format!(
                "{name} is {}x{} but the images are {}x{}; give the mask of that image",
                m.width(),
                m.height(),
                l.0,
                l.1
            ))
            .into());
        }
    }
    Ok(())
}

fn check_rectified_input(rect: &StereoRectification, input: &RectifiedInput) -> Result<()> {
    let (w, h) = input.left.dimensions();
    let check = |img: (u32, u32), what: &str| -> Result<()> {
        if img != (w, h) {
            return Err(CoreError::Mismatch(format!(
                "{what} is {}x{} but the left image is {w}x{h}; give the rectified images and masks of one pair",
                img.0, img.1
            )).into());
        }
        Ok(())
    };
    check(input.right.dimensions(), "right image")?;
    if let Some(m) = &input.left_mask {
        check(m.dimensions(), "left mask")?;
    }
    if let Some(m) = &input.right_mask {
        check(m.dimensions(), "right mask")?;
    }
    if (rect.left.width, rect.left.height) != (w, h) {
        return Err(CoreError::Mismatch(format!(
            "the images are {w}x{h} but the rectified cameras are {}x{}; use the calibration of these images",
            rect.left.width, rect.left.height
        )).into());
    }
    Ok(())
}

/// A segmenter's masks must have the image's size.
fn check_masks(name: &str, m: &TargetMasks, size: (u32, u32)) -> Result<()> {
    for (side, mask) in [("left", &m.left), ("right", &m.right)] {
        if let Some(mask) = mask
            && mask.dimensions() != size
        {
            return Err(CoreError::Mismatch(format!(
                "segmenter {name} returned a {}x{} {side} mask for {}x{} images",
                mask.width(),
                mask.height(),
                size.0,
                size.1
            ))
            .into());
        }
    }
    Ok(())
}

/// An estimator's maps must have the image's size.
fn check_disparity(name: &str, d: &DisparityResult, size: (u32, u32)) -> Result<()> {
    if d.disparity.dimensions() != size || d.confidence.dimensions() != size {
        return Err(CoreError::Mismatch(format!(
            "matcher {name} returned a {}x{} disparity and a {}x{} confidence for {}x{} images",
            d.disparity.width(),
            d.disparity.height(),
            d.confidence.width(),
            d.confidence.height(),
            size.0,
            size.1
        ))
        .into());
    }
    if let Some(v) = &d.vertical
        && v.dimensions() != size
    {
        return Err(CoreError::Mismatch(format!(
            "matcher {name} returned a {}x{} vertical offset for {}x{} images",
            v.width(),
            v.height(),
            size.0,
            size.1
        ))
        .into());
    }
    Ok(())
}

/// Replaces the cloud's colours by the texture at each point's pixel.
fn recolor(cloud: &mut PointCloud, pixels: &[[u32; 2]], texture: &RgbImage) {
    cloud.colors = Some(pixels.iter().map(|&[x, y]| texture.get_pixel(x, y).0).collect());
}

/// Exact refractive triangulation of the matches of `dc` (rectified left pixel and its
/// disparity): replaces its points by the exact ones, drops the matches whose rays fail, and
/// returns the statistics and the approximate-model cloud of the kept matches.
fn exact_cloud(
    phys: &PhysicalRig,
    rect: &StereoRectification,
    disparity: &DisparityResult,
    dc: &mut DisparityCloud,
) -> (ExactStats, PointCloud) {
    let ex =
        exact_matches(phys, rect, &disparity.disparity, disparity.vertical.as_ref(), &dc.pixels);
    let keep: Vec<usize> = (0..ex.len()).filter(|&i| ex[i].is_some()).collect();
    let n = keep.len();
    let (mut gap, mut shift) = (0.0, 0.0);
    let mut approx = dc.cloud.select(&keep);
    let mut exact_cloud = approx.clone();
    for (j, &i) in keep.iter().enumerate() {
        let Some((p, g)) = ex[i] else { continue };
        gap += g;
        shift += (p - approx.positions[j]).norm();
        exact_cloud.positions[j] = p;
    }
    let stats = ExactStats {
        points: n,
        failed: ex.len() - n,
        mean_gap_mm: if n > 0 { 1e3 * gap / n as f64 } else { f64::NAN },
        mean_shift_mm: if n > 0 { 1e3 * shift / n as f64 } else { f64::NAN },
    };
    dc.pixels = keep.iter().map(|&i| dc.pixels[i]).collect();
    approx.normals = None;
    dc.cloud = exact_cloud;
    (stats, approx)
}

/// Per pixel of `pixels` (rectified left, with its disparity), the exact position and ray gap,
/// `None` where the rays fail.
pub fn exact_points(
    phys: &PhysicalRig,
    rect: &StereoRectification,
    disparity: &FloatImage,
    pixels: &[[u32; 2]],
) -> Vec<Option<(Vector3<f64>, f64)>> {
    exact_matches(phys, rect, disparity, None, pixels)
}

/// [`exact_points`] with each match's row offset in the rectified right image where the
/// matcher gives it ([`DisparityResult::vertical`]): the right ray is the one through
/// `(x − d, y + vertical)`.
pub fn exact_matches(
    phys: &PhysicalRig,
    rect: &StereoRectification,
    disparity: &FloatImage,
    vertical: Option<&FloatImage>,
    pixels: &[[u32; 2]],
) -> Vec<Option<(Vector3<f64>, f64)>> {
    uw_core::par::par_map(pixels, |&[x, y]| {
        let d = disparity.get_pixel(x, y).0[0] as f64;
        let v = vertical.map_or(0.0, |v| v.get_pixel(x, y).0[0] as f64);
        let (xf, yf) = (x as f64, y as f64);
        let l = rect.unrectify_point(Side::Left, Vector2::new(xf, yf))?;
        let r = rect.unrectify_point(Side::Right, Vector2::new(xf - d, yf + v))?;
        triangulate_refractive(phys, l, r).map(|hit| (hit.point, hit.gap_m))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::options::ReconstructOptions;
    use nalgebra::Isometry3;
    use uw_core::camera::PinholeCamera;
    use uw_core::rectify::RectifyOptions;
    use uw_core::rig::StereoCalibration;

    /// A matcher's output of the wrong size (disparity, or the vertical offset the sweep adds)
    /// is an error naming the matcher, not a panic in the stages after it.
    #[test]
    fn a_matcher_output_of_the_wrong_size_is_refused() {
        let ok = FloatImage::new(8, 6);
        let mut d =
            DisparityResult { disparity: ok.clone(), confidence: ok.clone(), vertical: None };
        assert!(check_disparity("m", &d, (8, 6)).is_ok());
        d.vertical = Some(FloatImage::new(8, 5));
        let e = check_disparity("m", &d, (8, 6)).unwrap_err().to_string();
        assert!(e.contains("matcher m") && e.contains("8x5 vertical offset"), "{e}");
        d.vertical = None;
        d.disparity = FloatImage::new(7, 6);
        assert!(check_disparity("m", &d, (8, 6)).is_err());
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
            uncertainty: None,
        };
        let rect = uw_core::rectify::stereo_rectify(&calib, &RectifyOptions::default()).unwrap();
        let f = rect.focal_px();
        let (lo, n) = disparity_range_for_depths(&rect, 0.4, 0.9, 2.0).unwrap();
        let hi = lo + n as i32 - 1;
        let (d_far, d_near) = (f * 0.1 / 0.9, f * 0.1 / 0.4);
        assert!((lo as f64) <= d_far - 2.0 && (lo as f64) > d_far - 3.0, "{lo} vs {d_far}");
        assert!((hi as f64) >= d_near + 2.0 && (hi as f64) < d_near + 3.0, "{hi} vs {d_near}");
        let e = disparity_range_for_depths(&rect, 0.05, 0.9, 2.0).unwrap_err().to_string();
        assert!(
            e.contains("disparity range larger than the image")
                && e.contains("raise the minimum depth"),
            "{e}"
        );
        let bad = ReconstructOptions { min_depth_m: 1.0, max_depth_m: 0.5, ..Default::default() };
        assert!(bad.validate().unwrap_err().to_string().contains("depth range"));
    }
}
