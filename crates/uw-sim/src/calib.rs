//! Synthetic stereo calibration sets: checkerboard views rendered through the exact refractive
//! model of a rig, with the true board poses and corner pixels.
//!
//! # Output layout (stable; read by the detector and calibration tools)
//!
//! [`render_calibration_set`] writes into one directory:
//!
//! - `left_000.png`, `right_000.png`, `left_001.png`, ... : 8-bit grey PNGs, one pair per view,
//!   numbered from 0 with three digits (more digits beyond 999 views).
//! - `truth.json`: a [`CalibTruth`]:
//!
//! ```json
//! {
//!   "format": "uw-synth-calib", "version": 1,
//!   "board": { "cols": 9, "rows": 6, "square_m": 0.025, "margin_m": 0.025, "black": 0.05, "white": 0.9 },
//!   "corner_order": "row-major ...",
//!   "rig": { ...uw-rig file with the physical rig the images were rendered with... },
//!   "in_air": false, "calib_depth_m": 0.6, "seed": 0, "supersample": 4, "effects": { ... },
//!   "views": [
//!     { "index": 0, "left_image": "left_000.png", "right_image": "right_000.png",
//!       "left":  { "cam_from_board": {"rotation": [[...]], "translation_m": [...]},
//!                  "corners_px": [[u, v], null, ...] },
//!       "right": { ... } }
//!   ]
//! }
//! ```
//!
//! Corners are the board's inner corners in row-major order: entry `r * cols + c` is inner corner
//! `(c, r)` at board coordinates `(c · square_m, r · square_m, 0)`, starting at the board's first
//! corner (board frame: see [`Checkerboard`]). The black square touches the first corner from its
//! outer side. `corners_px[k]` is the exact projection ([`CameraModel::project`]) of corner `k`
//! into that camera, in pixels with the centre of the top-left pixel at `(0, 0)`, or `null` where
//! the corner lies outside `[0, W−1] × [0, H−1]` (or cannot be imaged). `cam_from_board` maps
//! board coordinates into the camera frame; the right camera's pose is
//! `left_from_right⁻¹ · left_cam_from_board`.
//!
//! # Board poses
//!
//! View `k` is drawn from its own random stream (`Rng::fork(seed, k)`), so it does not depend on
//! how many views are rendered. The board centre is placed at a random pixel of the left image at
//! a depth of `0.85 .. 1.2 × calib_depth_m`, tilted by `0.2 .. 1 × max_tilt_deg` about a random
//! in-plane axis and rotated by up to ±30° in its plane; a pose is kept when both cameras see
//! every corner at least 2 % of the image width inside the image. Every `partial_every`-th view
//! (`k % partial_every == partial_every − 1`) is instead placed near an edge of the left image so
//! that 35–90 % of the corners are in the left image and at least 30 % in the right one, as in
//! real sets.

use crate::render::{
    Bar, BoardScene, Glare, RayGrid, RenderEffects, SpotLight, Surroundings, Wall, render_board,
};
use image::GrayImage;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use std::path::Path;
use uw_core::calib::board::Checkerboard;
use uw_core::camera::CameraModel;
use uw_core::error::{Error, Result};
use uw_core::pose::serde_isometry;
use uw_core::refraction::Housing;
use uw_core::rig::{PhysicalRig, Rig};
use uw_core::rng::Rng;

/// Format tag of `truth.json`.
pub const TRUTH_FORMAT: &str = "uw-synth-calib";
/// Version of `truth.json` this build writes and reads.
pub const TRUTH_VERSION: u32 = 1;
/// The corner order, as written into `truth.json`.
pub const CORNER_ORDER: &str = "row-major over the inner-corner grid: index r*cols + c is inner corner (c, r) at \
     board (c*square_m, r*square_m, 0); starts at the board's first corner, the one touched from outside by the \
     black corner square; null = not in the image";

/// What to render.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibSetSpec {
    /// The target.
    pub board: Checkerboard,
    /// Number of stereo views.
    pub views: usize,
    /// Typical distance of the board along the left optical axis, metres.
    pub calib_depth_m: f64,
    /// Random seed (poses, jitter, noise).
    pub seed: u64,
    /// Remove the ports (render the cameras in air) instead of using the rig's housings.
    pub in_air: bool,
    /// Water and sensor effects.
    pub effects: RenderEffects,
    /// `S` of the S×S sub-pixel samples.
    pub supersample: u32,
    /// Scale of both cameras' images (e.g. 0.25 for quick tests); the port is unchanged.
    pub image_scale: f64,
    /// Largest tilt of the board out of the fronto-parallel pose, degrees.
    pub max_tilt_deg: f64,
    /// Every n-th view is partly out of view; 0 for none.
    pub partial_every: usize,
    /// Shadows, a wall, an occluding bar and glare for detector stress tests; the default adds
    /// none (and leaves renders unchanged).
    pub stress: StressSpec,
}

/// What [`plan_view`] puts around and on the board besides the board itself (see
/// [`Surroundings`] for the shading). Positions that change per view (where the bar crosses
/// the board, where the highlight sits) are drawn from a random stream of their own, so the
/// board poses are those of the same set without stress.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct StressSpec {
    /// A wall facing the left camera at this depth (metres along its axis), receiving the
    /// light and the board's shadow; 0 for none.
    pub wall_depth_m: f64,
    /// The wall's reflectance.
    pub wall_albedo: f64,
    /// Moves the light from the rig's (left camera frame, metres), e.g. sideways so that the
    /// board's shadow falls beside it onto the wall.
    pub light_offset_m: [f64; 3],
    /// Width of a bar crossing the board (through a random board point at a random angle,
    /// parallel to the board); 0 for none. It casts a shadow onto the board.
    pub bar_width_m: f64,
    /// The bar's distance in front of the board, metres.
    pub bar_gap_m: f64,
    /// Whether the camera sees the bar (it hides the board behind it; hidden corners are
    /// `null` in the truth) or only its shadow.
    pub bar_visible: bool,
    /// Peak of a specular highlight at a random board point (units of `exposure`); 0 for none.
    pub glare: f64,
    /// Size (standard deviation) of the highlight, in squares.
    pub glare_radius_squares: f64,
    /// Fill light in shadows (fraction of the reference direct light).
    pub ambient: f64,
}

impl StressSpec {
    /// Whether anything is added to the board.
    pub fn is_active(&self) -> bool {
        self.wall_depth_m > 0.0 || self.bar_width_m > 0.0 || self.glare > 0.0
    }
}

impl CalibSetSpec {
    /// 20 views at 0.6 m, underwater effects (in-air effects when `in_air`), 4×4 samples, tilts up
    /// to 40°, every 5th view partly out of view.
    pub fn new(board: Checkerboard, in_air: bool) -> Self {
        CalibSetSpec {
            board,
            views: 20,
            calib_depth_m: 0.6,
            seed: 0,
            in_air,
            effects: if in_air { RenderEffects::in_air() } else { RenderEffects::underwater() },
            supersample: 4,
            image_scale: 1.0,
            max_tilt_deg: 40.0,
            partial_every: 5,
            stress: StressSpec::default(),
        }
    }

    /// Checks every field; errors name it.
    pub fn validate(&self) -> Result<()> {
        self.board.validate()?;
        self.effects.validate()?;
        if self.views == 0 || self.views > 10_000 {
            return Err(Error::invalid(
                "views",
                format!("must be within 1..=10000, got {}", self.views),
            ));
        }
        uw_core::error::ensure_positive("calib_depth_m", self.calib_depth_m)?;
        uw_core::error::ensure_positive("image_scale", self.image_scale)?;
        if !(0.0..=80.0).contains(&self.max_tilt_deg) {
            return Err(Error::invalid(
                "max_tilt_deg",
                format!("must be within 0..=80, got {}", self.max_tilt_deg),
            ));
        }
        if !(1..=16).contains(&self.supersample) {
            return Err(Error::invalid(
                "supersample",
                format!("must be within 1..=16, got {}", self.supersample),
            ));
        }
        Ok(())
    }
}

/// Ground truth of one camera in one view.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraTruth {
    /// Board pose in this camera's frame.
    #[serde(with = "serde_isometry")]
    pub cam_from_board: Isometry3<f64>,
    /// Exact corner pixels in [`CORNER_ORDER`]; `None` (JSON `null`) where not in the image.
    pub corners_px: Vec<Option<[f64; 2]>>,
}

impl CameraTruth {
    /// Number of corners in the image.
    pub fn visible(&self) -> usize {
        self.corners_px.iter().filter(|c| c.is_some()).count()
    }
}

/// Ground truth of one stereo view.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewTruth {
    /// View number.
    pub index: usize,
    /// File name of the left image (in the set's directory).
    pub left_image: String,
    /// File name of the right image.
    pub right_image: String,
    /// Left camera.
    pub left: CameraTruth,
    /// Right camera.
    pub right: CameraTruth,
    /// What the view adds around the board (left camera frame), if the set is a stress set.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub surroundings: Option<Surroundings>,
}

/// `truth.json` of a calibration set (see the module documentation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibTruth {
    /// Always [`TRUTH_FORMAT`].
    pub format: String,
    /// [`TRUTH_VERSION`].
    pub version: u32,
    /// The board.
    pub board: Checkerboard,
    /// [`CORNER_ORDER`].
    pub corner_order: String,
    /// The rig the images were rendered with (scaled and without ports if so asked).
    pub rig: Rig,
    /// Whether the ports were removed.
    pub in_air: bool,
    /// Typical board distance, metres.
    pub calib_depth_m: f64,
    /// Random seed.
    pub seed: u64,
    /// Sub-pixel samples per side.
    pub supersample: u32,
    /// Water and sensor effects.
    pub effects: RenderEffects,
    /// The views.
    pub views: Vec<ViewTruth>,
}

impl CalibTruth {
    /// Reads a `truth.json`, checking its format tag, version and corner counts.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path)
            .map_err(|source| Error::Io { path: path.into(), source })?;
        let t: CalibTruth = serde_json::from_str(&text).map_err(|e| Error::Format {
            path: path.into(),
            reason: format!("not a uw calibration truth file: {e}"),
        })?;
        let bad = |reason: String| Error::Format { path: path.into(), reason };
        if t.format != TRUTH_FORMAT || t.version != TRUTH_VERSION {
            return Err(bad(format!(
                "format {:?} version {} (expected {TRUTH_FORMAT:?} version {TRUTH_VERSION})",
                t.format, t.version
            )));
        }
        let n = t.board.num_corners();
        for v in &t.views {
            if v.left.corners_px.len() != n || v.right.corners_px.len() != n {
                return Err(bad(format!("view {} does not have {n} corners per camera", v.index)));
            }
        }
        Ok(t)
    }

    /// Writes pretty JSON.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let text = serde_json::to_string_pretty(self).expect("truth serialises");
        std::fs::write(path, text + "\n").map_err(|source| Error::Io { path: path.into(), source })
    }
}

/// The physical rig as rendered: `rig.physical`, cameras scaled by `image_scale`, ports removed
/// when `in_air`. Fails if the rig has no physical description.
pub fn rendered_rig(rig: &Rig, spec: &CalibSetSpec) -> Result<PhysicalRig> {
    let mut p = rig.physical.ok_or_else(|| {
        Error::invalid(
            "rig.physical",
            format!("rig {:?} has no physical description; rendering needs the exact housings (use a built-in rig or add `physical`)", rig.name),
        )
    })?;
    let fix = |h: &mut Housing| {
        if spec.image_scale != 1.0 {
            h.camera = h.camera.scaled(spec.image_scale);
        }
        if spec.in_air {
            h.port = None;
        }
    };
    fix(&mut p.left);
    fix(&mut p.right);
    if let Some(pr) = p.projector.as_mut() {
        fix(&mut pr.housing);
    }
    p.left.validate("physical.left")?;
    p.right.validate("physical.right")?;
    Ok(p)
}

/// The rig's light: 5 cm above the middle of the baseline, along the left optical axis
/// (left camera frame).
pub fn rig_light(rig: &PhysicalRig) -> SpotLight {
    let mid = rig.left_from_right.translation.vector / 2.0;
    SpotLight { position: mid + Vector3::new(0.0, -0.05, 0.0), axis: Vector3::z() }
}

/// The light of a set: [`rig_light`] moved by the spec's `stress.light_offset_m`.
pub fn set_light(rig: &PhysicalRig, spec: &CalibSetSpec) -> SpotLight {
    let mut light = rig_light(rig);
    light.position += Vector3::from(spec.stress.light_offset_m);
    light
}

/// The surroundings of view `index` in the left camera frame (see [`StressSpec`]); `None` if
/// the spec adds none.
fn draw_surroundings(
    spec: &CalibSetSpec,
    index: usize,
    left_from_board: &Isometry3<f64>,
) -> Option<Surroundings> {
    let st = &spec.stress;
    if !st.is_active() {
        return None;
    }
    let board = &spec.board;
    let mut rng = Rng::fork(spec.seed ^ 0x3C6E_F372_FE94_F82B, index as u64);
    let (x0, y0, x1, y1) = board.extent();
    let inner = |rng: &mut Rng| {
        let s = board.square_m;
        let q = Vector3::new(
            rng.range(0.0, (board.cols - 1) as f64 * s),
            rng.range(0.0, (board.rows - 1) as f64 * s),
            0.0,
        );
        debug_assert!(q.x > x0 && q.x < x1 && q.y > y0 && q.y < y1);
        q
    };
    let wall = (st.wall_depth_m > 0.0).then_some(Wall {
        normal: Vector3::z(),
        offset_m: st.wall_depth_m,
        albedo: st.wall_albedo,
    });
    let bar = (st.bar_width_m > 0.0).then(|| {
        let q = inner(&mut rng);
        let a = rng.range(0.0, std::f64::consts::PI);
        // The board's normal (+z) points away from the camera: the bar sits on the camera side.
        let centre = left_from_board * Point3::from(q - Vector3::z() * st.bar_gap_m);
        Bar {
            centre_m: centre.coords,
            axis: left_from_board.rotation * Vector3::new(a.cos(), a.sin(), 0.0),
            normal: left_from_board.rotation * Vector3::z(),
            half_width_m: st.bar_width_m / 2.0,
            albedo: 0.3,
            visible: st.bar_visible,
        }
    });
    let glare = (st.glare > 0.0).then(|| {
        let q = inner(&mut rng);
        Glare {
            centre_board_m: [q.x, q.y],
            radius_m: st.glare_radius_squares * board.square_m,
            strength: st.glare,
        }
    });
    Some(Surroundings { wall, bar, glare, ambient: st.ambient })
}

/// Sets to `None` the corners that a visible bar hides from the camera (`sur` in its frame).
fn hide_occluded<M: CameraModel + ?Sized>(
    model: &M,
    cam_from_board: &Isometry3<f64>,
    sur: Option<&Surroundings>,
    corners: &mut [Option<[f64; 2]>],
) {
    let Some(bar) = sur.and_then(|s| s.bar).filter(|b| b.visible) else { return };
    let n = cam_from_board.rotation * Vector3::z();
    let d = n.dot(&cam_from_board.translation.vector);
    for c in corners.iter_mut() {
        let Some([u, v]) = *c else { continue };
        let Some(ray) = model.backproject(Vector2::new(u, v)) else { continue };
        let (Some(t_board), Some(t_bar)) =
            (ray.intersect_plane(&n, d), bar.hit(&ray.origin, &ray.dir))
        else {
            continue;
        };
        if t_bar < t_board {
            *c = None;
        }
    }
}

/// Exact corner pixels of `board` at `cam_from_board` in a camera (`None` outside the image or
/// where the camera sees the back of the board).
pub fn project_corners<M: CameraModel + ?Sized>(
    model: &M,
    board: &Checkerboard,
    cam_from_board: &Isometry3<f64>,
) -> Vec<Option<[f64; 2]>> {
    let (w, h) = model.image_size();
    let n = cam_from_board.rotation * Vector3::z();
    board
        .corners()
        .iter()
        .map(|c| {
            let p = cam_from_board * Point3::from(*c);
            // The printed side faces the camera when the normal (away from it) points away.
            if n.dot(&p.coords) <= 0.0 {
                return None;
            }
            let px = model.project(&p.coords)?;
            let inside =
                px.x >= 0.0 && px.y >= 0.0 && px.x <= (w - 1) as f64 && px.y <= (h - 1) as f64;
            inside.then_some([px.x, px.y])
        })
        .collect()
}

fn min_inside_margin<M: CameraModel + ?Sized>(
    model: &M,
    board: &Checkerboard,
    cam_from_board: &Isometry3<f64>,
) -> Option<f64> {
    let (w, h) = model.image_size();
    let n = cam_from_board.rotation * Vector3::z();
    let mut m = f64::INFINITY;
    for c in board.corners() {
        let p = cam_from_board * Point3::from(c);
        if n.dot(&p.coords) <= 0.0 {
            return None;
        }
        let px = model.project(&p.coords)?;
        m = m.min(px.x).min(px.y).min((w - 1) as f64 - px.x).min((h - 1) as f64 - px.y);
    }
    Some(m)
}

/// Draws the board pose of view `index` (see the module documentation) and its true corners.
pub fn plan_view(rig: &PhysicalRig, spec: &CalibSetSpec, index: usize) -> Result<ViewTruth> {
    spec.validate()?;
    let board = &spec.board;
    let right_from_left = rig.left_from_right.inverse();
    let (w, h) = rig.left.image_size();
    let (w, h) = (w as f64, h as f64);
    let partial = spec.partial_every > 0 && index % spec.partial_every == spec.partial_every - 1;
    let mut rng = Rng::fork(spec.seed, index as u64);
    let max_tilt = spec.max_tilt_deg.to_radians();
    let centre = board.centre();
    for _attempt in 0..20_000 {
        let z = spec.calib_depth_m * rng.range(0.85, 1.2);
        let (u, v) = if partial {
            // Near one of the four edges of the left image.
            let along = rng.range(0.2, 0.8);
            let across = rng.range(-0.05, 0.12);
            match rng.below(4) {
                0 => (across * w, along * h),
                1 => ((1.0 - across) * w, along * h),
                2 => (along * w, across * h),
                _ => (along * w, (1.0 - across) * h),
            }
        } else {
            (rng.range(0.15, 0.85) * w, rng.range(0.15, 0.85) * h)
        };
        let tilt = max_tilt * rng.range(0.2, 1.0);
        let phi = rng.range(0.0, std::f64::consts::TAU);
        let spin = rng.range(-30f64, 30.0).to_radians();
        let Some(ray) = rig.left.backproject(Vector2::new(u, v)) else { continue };
        let Some(t) = ray.intersect_plane(&Vector3::z(), z) else { continue };
        let c_cam = ray.at(t);
        let rot = UnitQuaternion::from_scaled_axis(Vector3::new(phi.cos(), phi.sin(), 0.0) * tilt)
            * UnitQuaternion::from_scaled_axis(Vector3::z() * spin);
        let left_from_board = Isometry3::from_parts(Translation3::from(c_cam - rot * centre), rot);
        let right_from_board = right_from_left * left_from_board;
        let ok = if partial {
            let fl = project_corners(&rig.left, board, &left_from_board);
            let fr = project_corners(&rig.right, board, &right_from_board);
            let frac = |v: &[Option<[f64; 2]>]| {
                v.iter().filter(|c| c.is_some()).count() as f64 / v.len() as f64
            };
            (0.35..=0.9).contains(&frac(&fl)) && frac(&fr) >= 0.3
        } else {
            let need = 0.02 * w;
            min_inside_margin(&rig.left, board, &left_from_board).is_some_and(|m| m >= need)
                && min_inside_margin(&rig.right, board, &right_from_board)
                    .is_some_and(|m| m >= need)
        };
        if ok {
            let surroundings = draw_surroundings(spec, index, &left_from_board);
            let mut left = project_corners(&rig.left, board, &left_from_board);
            let mut right = project_corners(&rig.right, board, &right_from_board);
            hide_occluded(&rig.left, &left_from_board, surroundings.as_ref(), &mut left);
            let in_right = surroundings.map(|s| s.transformed(&right_from_left));
            hide_occluded(&rig.right, &right_from_board, in_right.as_ref(), &mut right);
            return Ok(ViewTruth {
                index,
                left_image: format!("left_{index:03}.png"),
                right_image: format!("right_{index:03}.png"),
                left: CameraTruth { cam_from_board: left_from_board, corners_px: left },
                right: CameraTruth { cam_from_board: right_from_board, corners_px: right },
                surroundings,
            });
        }
    }
    Err(Error::invalid(
        "board",
        format!(
            "could not place a {}x{} board of {:.1} mm squares at {:.2} m so that both cameras see it (view {index}); \
             use smaller squares (--square-mm), fewer corners, or a larger --calib-depth-m",
            board.cols,
            board.rows,
            board.square_m * 1e3,
            spec.calib_depth_m
        ),
    ))
}

/// Renders one camera's image of a planned view. `rays` must be built from the same housing;
/// the light and the surroundings are in this camera's frame.
pub fn render_camera_view(
    housing: &Housing,
    rays: &RayGrid,
    truth: &CameraTruth,
    light_in_cam: SpotLight,
    surroundings_in_cam: Option<&Surroundings>,
    spec: &CalibSetSpec,
    stream: u64,
) -> Result<GrayImage> {
    let scene = BoardScene {
        board: &spec.board,
        cam_from_board: truth.cam_from_board,
        light: light_in_cam,
        reference_distance_m: spec.calib_depth_m,
        surroundings: surroundings_in_cam,
    };
    render_board(housing, rays, &scene, &spec.effects, spec.supersample, spec.seed, stream)
}

/// Summary of a rendered set.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibSetReport {
    /// The ground truth written to `truth.json`.
    pub truth: CalibTruth,
    /// Wall time spent rendering images (excluding planning and PNG encoding), seconds.
    pub render_secs: f64,
    /// Total wall time, seconds.
    pub total_secs: f64,
}

/// Renders a calibration set of `rig` into `out_dir` (created if needed); see the module
/// documentation for the files.
pub fn render_calibration_set(
    rig: &Rig,
    spec: &CalibSetSpec,
    out_dir: impl AsRef<Path>,
) -> Result<CalibSetReport> {
    let start = std::time::Instant::now();
    spec.validate()?;
    let out_dir = out_dir.as_ref();
    let phys = rendered_rig(rig, spec)?;
    let views: Vec<ViewTruth> =
        (0..spec.views).map(|k| plan_view(&phys, spec, k)).collect::<Result<_>>()?;
    std::fs::create_dir_all(out_dir)
        .map_err(|source| Error::Io { path: out_dir.into(), source })?;
    let light_left = set_light(&phys, spec);
    let right_from_left = phys.left_from_right.inverse();
    let light_right = light_left.transformed(&right_from_left);
    let mut render_secs = 0.0;
    for (side, housing, light) in [(0u64, &phys.left, light_left), (1, &phys.right, light_right)] {
        let t0 = std::time::Instant::now();
        let rays = RayGrid::new(housing);
        render_secs += t0.elapsed().as_secs_f64();
        for v in &views {
            let (truth, name) =
                if side == 0 { (&v.left, &v.left_image) } else { (&v.right, &v.right_image) };
            let sur =
                v.surroundings.map(|s| if side == 0 { s } else { s.transformed(&right_from_left) });
            let t0 = std::time::Instant::now();
            let img = render_camera_view(
                housing,
                &rays,
                truth,
                light,
                sur.as_ref(),
                spec,
                2 * v.index as u64 + side,
            )?;
            render_secs += t0.elapsed().as_secs_f64();
            let path = out_dir.join(name);
            img.save_with_format(&path, image::ImageFormat::Png)
                .map_err(|source| Error::Image { path, source })?;
        }
    }
    let mut rendered = Rig::new(rig.name.clone());
    rendered.physical = Some(phys);
    let truth = CalibTruth {
        format: TRUTH_FORMAT.into(),
        version: TRUTH_VERSION,
        board: spec.board,
        corner_order: CORNER_ORDER.into(),
        rig: rendered,
        in_air: spec.in_air,
        calib_depth_m: spec.calib_depth_m,
        seed: spec.seed,
        supersample: spec.supersample,
        effects: spec.effects,
        views,
    };
    truth.save(out_dir.join("truth.json"))?;
    Ok(CalibSetReport { truth, render_secs, total_secs: start.elapsed().as_secs_f64() })
}

/// Renders view `index` of a set for one camera (`right = false`: left) without writing files:
/// the image and its truth. Deterministic and independent of the other views; used by the Python
/// binding and for quick looks.
pub fn render_single_view(
    rig: &Rig,
    spec: &CalibSetSpec,
    index: usize,
    right: bool,
) -> Result<(GrayImage, CameraTruth)> {
    let phys = rendered_rig(rig, spec)?;
    let view = plan_view(&phys, spec, index)?;
    let light_left = set_light(&phys, spec);
    let right_from_left = phys.left_from_right.inverse();
    let (housing, truth, light, sur) = if right {
        (
            &phys.right,
            view.right,
            light_left.transformed(&right_from_left),
            view.surroundings.map(|s| s.transformed(&right_from_left)),
        )
    } else {
        (&phys.left, view.left, light_left, view.surroundings)
    };
    let rays = RayGrid::new(housing);
    let img = render_camera_view(
        housing,
        &rays,
        &truth,
        light,
        sur.as_ref(),
        spec,
        2 * index as u64 + right as u64,
    )?;
    Ok((img, truth))
}

#[cfg(test)]
mod tests {
    use super::*;
    use uw_core::presets::builtin_rig;

    fn small_spec(in_air: bool) -> CalibSetSpec {
        let mut s = CalibSetSpec::new(Checkerboard::new(9, 6, 0.025), in_air);
        s.image_scale = 0.25; // 320x256
        s.supersample = 2;
        s.views = 3;
        s
    }

    fn tmpdir(tag: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("uw-synth-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn same_seed_gives_same_bytes_and_another_seed_differs() {
        // Property: determinism of the whole set (images and truth), byte for byte.
        let rig = builtin_rig("housing").unwrap();
        let spec = small_spec(false);
        let (a, b) = (tmpdir("det-a"), tmpdir("det-b"));
        render_calibration_set(&rig, &spec, &a).unwrap();
        render_calibration_set(&rig, &spec, &b).unwrap();
        for name in ["left_000.png", "right_002.png", "truth.json"] {
            assert_eq!(
                std::fs::read(a.join(name)).unwrap(),
                std::fs::read(b.join(name)).unwrap(),
                "{name}"
            );
        }
        let t = CalibTruth::load(a.join("truth.json")).unwrap();
        assert_eq!(t.views.len(), 3);
        let (img0, _) =
            render_single_view(&rig, &CalibSetSpec { seed: 1, ..spec }, 0, false).unwrap();
        assert_ne!(img0.as_raw(), image::open(a.join("left_000.png")).unwrap().to_luma8().as_raw());
        // A single view renders the same as inside the set.
        let (img, truth) = render_single_view(&rig, &spec, 2, true).unwrap();
        assert_eq!(img.as_raw(), image::open(a.join("right_002.png")).unwrap().to_luma8().as_raw());
        // JSON keeps the corners to ~1 ulp (serde_json's fast float parser) and the pose to 1e-12.
        let back = &t.views[2].right;
        assert!(
            (truth.cam_from_board.to_homogeneous() - back.cam_from_board.to_homogeneous())
                .abs()
                .max()
                < 1e-12
        );
        for (p, q) in truth.corners_px.iter().zip(&back.corners_px) {
            let (p, q) = (p.unwrap(), q.unwrap());
            assert!((p[0] - q[0]).abs() < 1e-9 && (p[1] - q[1]).abs() < 1e-9);
        }
        std::fs::remove_dir_all(&a).ok();
        std::fs::remove_dir_all(&b).ok();
    }

    /// Intensities of the four pixels diagonally `d` px from `(u, v)`: TL, TR, BL, BR.
    fn quadrants(img: &GrayImage, u: f64, v: f64, d: f64) -> [f64; 4] {
        let at = |x: f64, y: f64| {
            let (x, y) = (x.round() as u32, y.round() as u32);
            img.get_pixel(x, y).0[0] as f64
        };
        [at(u - d, v - d), at(u + d, v - d), at(u - d, v + d), at(u + d, v + d)]
    }

    #[test]
    fn clean_render_flips_around_every_true_corner() {
        // Property: in a clean in-air render, 2.5 px diagonally around every true corner the
        // intensity is dark/bright in a checker arrangement (diagonal pairs agree within 40 grey
        // levels, neighbours differ by > 120), so the truth matches the image to ~1 px; and the
        // board-plane orientation is right (the dark pair is where the pattern says).
        let rig = builtin_rig("housing").unwrap();
        let mut spec = small_spec(true);
        spec.effects = RenderEffects::clean();
        spec.max_tilt_deg = 30.0;
        for right in [false, true] {
            let (img, truth) = render_single_view(&rig, &spec, 0, right).unwrap();
            assert_eq!(truth.visible(), 54, "view 0 is a full view");
            for (k, c) in truth.corners_px.iter().enumerate() {
                let [u, v] = c.unwrap();
                let q = quadrants(&img, u, v, 2.5);
                assert!(
                    (q[0] - q[3]).abs() < 40.0 && (q[1] - q[2]).abs() < 40.0,
                    "corner {k} {q:?}"
                );
                assert!((q[0] - q[1]).abs() > 120.0, "corner {k} {q:?}");
            }
        }
    }

    #[test]
    fn clean_render_edges_cross_mid_grey_at_the_true_edges() {
        // Property: in a clean underwater render, the square edge between two adjacent true
        // corners of a row is where the box-filtered image crosses the mid grey: probing
        // perpendicular to the chord (bilinear samples every 0.05 px, averaged over 11 probes
        // along the middle 40 % of the edge), the crossing lies within 0.05 px of the chord for
        // every edge of a full view. A half-pixel convention error would show as 0.5 px.
        let rig = builtin_rig("housing").unwrap();
        let mut spec = small_spec(false);
        spec.effects = RenderEffects::clean();
        spec.supersample = 8;
        let (img, truth) = render_single_view(&rig, &spec, 1, false).unwrap();
        let mid = (spec.board.black + spec.board.white) / 2.0 * 255.0;
        let bil = |u: f64, v: f64| {
            let (x0, y0) = (u.floor(), v.floor());
            let (fx, fy) = (u - x0, v - y0);
            let p = |x: f64, y: f64| img.get_pixel(x as u32, y as u32).0[0] as f64;
            (1.0 - fx) * (1.0 - fy) * p(x0, y0)
                + fx * (1.0 - fy) * p(x0 + 1.0, y0)
                + (1.0 - fx) * fy * p(x0, y0 + 1.0)
                + fx * fy * p(x0 + 1.0, y0 + 1.0)
        };
        let cols = spec.board.cols as usize;
        let mut worst: f64 = 0.0;
        let mut edges = 0;
        for r in 0..spec.board.rows as usize {
            for c in 0..cols - 1 {
                let a = truth.corners_px[r * cols + c].unwrap();
                let b = truth.corners_px[r * cols + c + 1].unwrap();
                let (a, b) = (Vector2::new(a[0], a[1]), Vector2::new(b[0], b[1]));
                let perp = Vector2::new(a.y - b.y, b.x - a.x).normalize();
                // Averaging probes along the middle of the edge cancels the sub-pixel-phase error
                // of bilinear interpolation (about ±0.1 px for a single probe).
                let probes: Vec<f64> = (0..=10)
                    .map(|k| {
                        let m = a + (b - a) * (0.3 + 0.04 * k as f64);
                        let profile: Vec<(f64, f64)> = (-50..=50)
                            .map(|i| {
                                let t = i as f64 * 0.05;
                                let p = m + perp * t;
                                (t, bil(p.x, p.y) - mid)
                            })
                            .collect();
                        profile
                            .windows(2)
                            .find(|w| w[0].1.signum() != w[1].1.signum())
                            .map(|w| w[0].0 + (w[1].0 - w[0].0) * w[0].1 / (w[0].1 - w[1].1))
                            .expect("profile crosses mid grey")
                    })
                    .collect();
                let crossing = probes.iter().sum::<f64>() / probes.len() as f64;
                worst = worst.max(crossing.abs());
                edges += 1;
            }
        }
        assert_eq!(edges, 48);
        assert!(worst < 0.05, "worst edge offset {worst} px");
    }

    #[test]
    fn partial_views_have_null_corners_and_nulls_are_outside_the_image() {
        // Property: view 4 (partial_every = 5) has some corners out of view, reported as null,
        // and every such corner projects outside the image (or to the board's back).
        let rig = builtin_rig("housing").unwrap();
        let spec = small_spec(false);
        let phys = rendered_rig(&rig, &spec).unwrap();
        let v = plan_view(&phys, &spec, 4).unwrap();
        let n = spec.board.num_corners();
        assert!(
            v.left.visible() < n && v.left.visible() as f64 >= 0.35 * n as f64,
            "{}",
            v.left.visible()
        );
        for (k, c) in v.left.corners_px.iter().enumerate() {
            if c.is_none() {
                let p = v.left.cam_from_board * Point3::from(spec.board.corners()[k]);
                if let Some(px) = phys.left.project(&p.coords) {
                    assert!(px.x < 0.0 || px.y < 0.0 || px.x > 319.0 || px.y > 255.0, "{px:?}");
                }
            }
        }
        // Full views see all corners in both cameras.
        for k in [0, 1, 2, 3] {
            let v = plan_view(&phys, &spec, k).unwrap();
            assert_eq!((v.left.visible(), v.right.visible()), (n, n));
        }
    }

    #[test]
    fn truth_corners_agree_with_poses_and_stereo_geometry() {
        // Property: right pose = left_from_right⁻¹ · left pose (1e-12), and the right corners are
        // the exact projection of the corners through the right housing (1e-9 px).
        let rig = builtin_rig("tank").unwrap();
        let spec = small_spec(false);
        let phys = rendered_rig(&rig, &spec).unwrap();
        let v = plan_view(&phys, &spec, 0).unwrap();
        let r = phys.left_from_right.inverse() * v.left.cam_from_board;
        assert!((r.to_homogeneous() - v.right.cam_from_board.to_homogeneous()).abs().max() < 1e-12);
        for (c, px) in spec.board.corners().iter().zip(&v.right.corners_px) {
            let p = phys.right.project(&(r * Point3::from(*c)).coords).unwrap();
            let px = px.unwrap();
            assert!((p.x - px[0]).abs() < 1e-9 && (p.y - px[1]).abs() < 1e-9);
        }
    }

    #[test]
    fn bad_inputs_give_clear_errors() {
        let spec = small_spec(false);
        let no_phys = Rig::new("empty");
        let e = render_calibration_set(&no_phys, &spec, tmpdir("bad")).unwrap_err().to_string();
        assert!(e.contains("physical"), "{e}");
        let dir = tmpdir("badrig");
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("rig.json");
        std::fs::write(&path, "{\"format\": \"uw-rig\", \"version\": 1, \"physical\": 3}").unwrap();
        let e = Rig::load(&path).unwrap_err().to_string().to_lowercase();
        assert!(e.contains("rig.json") && e.contains("physical"), "{e}");
        // A board far larger than the field of view cannot be placed.
        let rig = builtin_rig("housing").unwrap();
        let big = CalibSetSpec { board: Checkerboard::new(9, 6, 0.2), ..spec };
        let e = render_calibration_set(&rig, &big, &dir).unwrap_err().to_string();
        assert!(e.contains("could not place") && e.contains("--square-mm"), "{e}");
        let e = render_calibration_set(&rig, &CalibSetSpec { views: 0, ..spec }, &dir)
            .unwrap_err()
            .to_string();
        assert!(e.contains("views"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
