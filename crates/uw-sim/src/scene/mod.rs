//! The scene simulator: a stereo pair of a textured object in water, seen through the rig's flat
//! ports with every camera and projector ray refracted exactly, plus ground truth.
//!
//! # Scene
//!
//! Everything lives in the left camera frame (OpenCV axes, metres). The target is one object,
//! centred at `(b/2, 0, depth_m)` (midway between the cameras, `b` the baseline):
//!
//! - `board`: a 0.30 × 0.24 m plane yawed by 15°, procedural (multi-scale noise) or image texture;
//! - `fish`: a procedural triangle mesh, a laterally flattened ellipsoid (0.30 m long) with a
//!   forked tail fin, yawed by 20°;
//! - `head`: an ellipsoid deformed by a nose (towards the camera), a chin and two ears;
//! - `seabed`: a heightfield (rocks: fractal noise; sand ripples) on a plane that recedes upwards,
//!   30° from facing the camera; it fills the view;
//! - `mesh:PATH`: any OBJ/PLY triangle mesh, centred and scaled to a largest extent of 0.30 m
//!   (the scale is recorded in `scene.json`);
//! - `blob`, `terrain`, `screen`: a random body, a relief patch and a plane facing the camera
//!   ([`crate::objects`]).
//!
//! [`SceneSpec::pose`] places the target anywhere (default: the centre above, the kind's yaw),
//! [`SceneSpec::target_texture`] gives it a procedural texture family, and
//! [`SceneSpec::clutter`] adds objects around it (floors, tank walls, other bodies), lit by the
//! same lamp and pattern but outside the target mask.
//!
//! Triangles are ray-cast through a [`Bvh`]; bubbles are analytic spheres. Textures are solid
//! (a function of the point in the object's frame), so both views see the same texture; an image
//! texture is projected along the object's z axis onto its bounding box.
//!
//! # Light and water (per colour channel `k`)
//!
//! For the first surface point `P` (normal `n`, albedo `ρ_k`) at ray length `t` from the port:
//!
//! ```text
//! E_k   = k_s · S(P) · max(0, n·l_s) / d_s² · exp(−c_k d_s)          spotlight (rig-mounted lamp)
//!       + k_p · π(q) · V(P) · max(0, n·l_p) / d_p² · exp(−c_k d_p)   pattern projector
//!       + k_a · C(P) · (½ + ½ max(0, n·up))                          ambient daylight with caustics
//! I_k   = ρ_k E_k exp(−c_k t) + B∞_k (1 − exp(−β t))                 Beer-Lambert + backscatter
//! ```
//!
//! `q = ProjectorMount::pattern_pixel(P)` is the exact pattern pixel lighting `P` through the
//! projector's port, `π(q)` the pattern there, `V(P)` the projector's visibility: the exact water
//! ray of `q` ([`ProjectorMount::ray_in_left`]) is cast into the scene and `P` is lit only if
//! nothing is hit before it (cast shadows). `d_p` is measured from the projector's port. `C(P)` is
//! a seeded procedural caustic pattern over the horizontal coordinates `(x, z)` (light focused
//! by surface waves: bright lines where two noise fields cross). The spotlight casts no shadow.
//!
//! Bubbles (3-D spheres of air rising from air stones, the same in both views; placement, optics,
//! defocus, motion and shadows in [`crate::bubbles`]) are composited over the surface far to
//! near: a bubble in focus replaces what is behind it by its exact optics (Fresnel reflection and
//! two refractions, traced into the scene), one out of focus covers a disc with the fraction of
//! the lens aperture it blocks. Each sub-pixel sample has its own time within the exposure, so
//! bubbles and their shadows are motion-blurred. In the full render the lamp and projector light
//! reaching a surface point is reduced by the bubbles in its way, and the projector light a
//! bubble bends lands around its shadow, carrying the pattern.
//!
//! The linear image then gets vignetting, forward scatter (`(1 − f) I + f G_σ * I`), and the
//! sensor of [`finish_sensor`] per channel (optical blur, shot/read noise, gamma, 8 bits).
//! The clean pair is the same render without pattern and bubbles (and their shadows; same
//! geometry, light and noise), so a render with `pattern: none, bubbles: none` equals it byte for
//! byte.
//!
//! # Ground truth
//!
//! Depth (`z` of the first surface point, target or clutter, metres) and the target mask are
//! taken at the raw left pixel centres with the exact back-projection; the right mask
//! (`mask_right.png`) likewise at the raw right pixel centres. Disparity lives in the rectified left frame of the
//! central calibration that [`uw_core::analysis::analyze`] fits at `calib_depth_m`: rectified left
//! pixel `(x, y)` → raw left pixel (the remap) → exact ray → surface point `P` → exact projection
//! into the raw right image → rectified right pixel `(x', y')`; disparity `x − x'`, vertical
//! offset `y' − y` (non-zero because the central model is only an approximation of refraction),
//! for the first surface (target or clutter); `mask_rect` marks the target there.
//! Bubbles are not part of the ground truth; their coverage per pixel (the fraction of a pixel's
//! samples that see a bubble, before optics and sensor) is (`bubble_alpha_*`). Invalid pixels are
//! `inf`.

pub use crate::bubbles::Bubble;
use crate::bubbles::{self, Tiles};
use crate::objects::{
    ClutterObject, ObjectPose, TextureFamily, TextureSpec, fbm, grid_mesh, hash, smoothstep,
};
use crate::render::{RayGrid, RenderEffects, finish_sensor, gaussian_blur};
use image::{GrayImage, ImageBuffer, Luma, RgbImage};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use uw_core::analysis::{AnalysisOptions, analyze};
use uw_core::camera::{CameraModel, Ray};
use uw_core::error::{Error, Result, ensure_finite, ensure_positive};
use uw_core::geometry::bvh::{Bvh, sphere_hit};
use uw_core::mesh::TriMesh;
use uw_core::par::par_rows;
use uw_core::pfm::FloatImage;
use uw_core::rectify::{RectifyOptions, Side, StereoRectifier};
use uw_core::refraction::Housing;
use uw_core::rig::{PhysicalRig, ProjectorMount, Rig};
use uw_core::rng::Rng;

// Defined beside the code that draws them (bubbles, objects), named here as before.
pub use crate::bubbles::BubblePreset;
pub use crate::objects::SceneKind;

mod spec;
pub use spec::{PatternKind, SCENE_FORMAT, SCENE_VERSION, SceneSpec, Water, parse_size};
mod pattern;
use pattern::caustic;
pub use pattern::pattern_value;
mod world;
use world::World;
pub(crate) use world::fish_mesh;
mod lights;
use lights::Lights;
mod view;
use view::{coverage_u8, render_view, resize_housing};

/// A rendered scene.
#[derive(Debug, Clone)]
pub struct SceneRender {
    /// Raw left image (as the camera sees it).
    pub left: RgbImage,
    /// Raw right image.
    pub right: RgbImage,
    /// Left image without pattern and bubbles.
    pub clean_left: RgbImage,
    /// Right image without pattern and bubbles.
    pub clean_right: RgbImage,
    /// Rectified left and right images (with `rectify`).
    pub rectified: Option<(RgbImage, RgbImage)>,
    /// Rectified clean left and right images (with `rectify`).
    pub clean_rectified: Option<(RgbImage, RgbImage)>,
    /// Raw left and right images with the pattern but without bubbles (and their shadows), same
    /// noise (with [`SceneSpec::also_without_bubbles`]).
    pub no_bubbles: Option<(RgbImage, RgbImage)>,
    /// Ground-truth disparity, rectified left frame (`inf` where invalid).
    pub disparity: Option<FloatImage>,
    /// Residual vertical offset `y' − y`, rectified left frame.
    pub vertical_offset: Option<FloatImage>,
    /// Depth along the left optical axis at raw left pixels, metres (`inf` off the target).
    pub depth: FloatImage,
    /// 255 where a raw left pixel sees the target.
    pub mask: GrayImage,
    /// 255 where a raw right pixel sees the target (raw right frame).
    pub mask_right: GrayImage,
    /// 255 where a rectified left pixel sees the target (with `rectify`).
    pub mask_rect: Option<GrayImage>,
    /// 255 where the surface point of a rectified left pixel is also visible to the right camera
    /// (not occluded), 0 elsewhere (with `rectify`).
    pub nonocc_rect: Option<GrayImage>,
    /// Bubble coverage of the raw left pixels, 0..255 (fraction of the samples that see a bubble).
    pub bubble_alpha: GrayImage,
    /// Bubble coverage of the raw right pixels.
    pub bubble_alpha_right: GrayImage,
    /// Bubble coverage in the rectified left frame (with `rectify`).
    pub bubble_alpha_rect: Option<GrayImage>,
    /// The projector pattern at the projector's pixel centres.
    pub pattern: GrayImage,
    /// The target mesh in the left camera frame (metres); clutter is not part of it.
    pub mesh: TriMesh,
    /// The rig (scaled cameras) with the central calibration fitted at the calibration depth.
    pub rig: Rig,
    /// The rectifier of that calibration (with `rectify`).
    pub rectifier: Option<StereoRectifier>,
    /// The bubbles.
    pub bubbles: Vec<Bubble>,
    /// `scene.json` content (spec, seed, object pose, bubble count; no timings, for determinism).
    pub scene_json: serde_json::Value,
    /// Seconds spent rendering the two views (both variants).
    pub render_secs: f64,
    /// Seconds spent on ground truth (depth, mask, disparity) and rectification.
    pub truth_secs: f64,
}

/// The calibration the simulator fits for a rig at a depth (memoised: the fit depends only on
/// the housings and the depth, and takes longer than a small render).
fn fit_calibration(
    phys: &PhysicalRig,
    calib_depth_m: f64,
) -> Result<uw_core::rig::StereoCalibration> {
    use std::sync::{Mutex, OnceLock};
    type Key = (String, u64);
    static CACHE: OnceLock<Mutex<Vec<(Key, uw_core::rig::StereoCalibration)>>> = OnceLock::new();
    let key = (serde_json::to_string(phys).unwrap_or_default(), calib_depth_m.to_bits());
    let cache = CACHE.get_or_init(|| Mutex::new(Vec::new()));
    if let Some((_, c)) = cache
        .lock()
        .map_err(|_| Error::Numerical("calibration cache poisoned".into()))?
        .iter()
        .find(|(k, _)| *k == key)
    {
        return Ok(c.clone());
    }
    // Only the fit is needed: evaluate the approximation at the calibration depth alone.
    let opts = AnalysisOptions {
        calib_depth_m,
        range_m: (calib_depth_m, calib_depth_m),
        eval_grid: (3, 3),
        ..Default::default()
    };
    let calib = analyze(phys, &opts)?.calibration;
    let mut c = cache.lock().map_err(|_| Error::Numerical("calibration cache poisoned".into()))?;
    if c.len() >= 64 {
        c.remove(0);
    }
    c.push((key, calib.clone()));
    Ok(calib)
}

/// The target of one frame of a sequence ([`crate::sequence`]), replacing the built-in object
/// of [`SceneSpec::scene`] and its placement: a mesh in its own frame (not rescaled) at a pose,
/// and optionally the bubbles of that frame.
#[derive(Debug, Clone)]
pub struct ObjectOverride {
    /// The target mesh in its own frame, metres.
    pub mesh: TriMesh,
    /// Pose of the object in the left camera frame.
    pub left_from_object: Isometry3<f64>,
    /// The bubbles of this frame (`None`: placed from [`SceneSpec::bubbles`] as usual).
    pub bubbles: Option<Vec<Bubble>>,
}

/// Renders a scene with the rig's exact model. The rig needs a `physical` section with a
/// projector (unless `pattern` is `none`).
pub fn render_scene(rig: &Rig, spec: &SceneSpec) -> Result<SceneRender> {
    render_scene_with(rig, spec, None)
}

/// [`render_scene`] with the target (and bubbles) given by `object` instead of the spec's
/// built-in placement; the texture, lights, water and sensor still come from `spec`.
pub fn render_scene_with(
    rig: &Rig,
    spec: &SceneSpec,
    object: Option<&ObjectOverride>,
) -> Result<SceneRender> {
    spec.validate()?;
    let phys0 = rig.physical.as_ref().ok_or_else(|| {
        Error::invalid(
            "rig",
            format!(
                "rig {:?} has no `physical` section; the simulator needs the exact housing model",
                rig.name
            ),
        )
    })?;
    if spec.pattern != PatternKind::None && phys0.projector.is_none() {
        return Err(Error::invalid(
            "pattern",
            format!("rig {:?} has no projector; use --pattern none", rig.name),
        ));
    }
    let phys = PhysicalRig {
        left: resize_housing(&phys0.left, spec.size),
        right: resize_housing(&phys0.right, spec.size),
        left_from_right: phys0.left_from_right,
        projector: phys0.projector,
    };
    let t0 = std::time::Instant::now();
    let baseline = phys.left_from_right.translation.vector.norm();
    let world = World::build(spec, baseline, object)?;
    let mut bubble_list = match object.and_then(|o| o.bubbles.clone()) {
        Some(b) => b,
        None => {
            let site = bubbles::PlumeSite::new(&phys.left, world.target_front_z, world.target_x);
            bubbles::place_plumes(spec.bubbles, spec.bubble_amount, spec.seed, &site)
        }
    };
    bubble_list.extend_from_slice(&spec.extra_bubbles);
    let lights = Lights::new(spec, &phys, &world, &bubble_list, baseline);
    let lv = render_view(&phys.left, &Isometry3::identity(), &world, &lights, spec, 0);
    let rv = render_view(&phys.right, &phys.left_from_right, &world, &lights, spec, 1);
    let render_secs = t0.elapsed().as_secs_f64();

    let t1 = std::time::Instant::now();
    let (w, h) = phys.left.image_size();
    let mut gt = vec![[f32::INFINITY; 2]; (w * h) as usize];
    par_rows(&mut gt, w as usize, |y, row| {
        for (x, o) in row.iter_mut().enumerate() {
            if let Some(r) = phys.left.backproject(Vector2::new(x as f64, y as f64))
                && let Some(hit) = world.intersect(&r, f64::INFINITY)
            {
                *o = [hit.p.z as f32, if hit.target { 1.0 } else { 0.0 }];
            }
        }
    });
    let depth = FloatImage::from_raw(w, h, gt.iter().map(|v| v[0]).collect()).expect("w*h");
    let mask =
        GrayImage::from_raw(w, h, gt.iter().map(|v| if v[1] == 1.0 { 255 } else { 0 }).collect())
            .expect("w*h");
    // The right camera's mask, the same test through the right housing (rays into the left frame).
    let (wr, hr) = phys.right.image_size();
    let mut seen_right = vec![0u8; (wr * hr) as usize];
    par_rows(&mut seen_right, wr as usize, |y, row| {
        for (x, o) in row.iter_mut().enumerate() {
            if let Some(rc) = phys.right.backproject(Vector2::new(x as f64, y as f64)) {
                let r = Ray {
                    origin: phys.left_from_right.transform_point(&rc.origin.into()).coords,
                    dir: phys.left_from_right.transform_vector(&rc.dir),
                };
                if world.intersect(&r, f64::INFINITY).is_some_and(|h| h.target) {
                    *o = 255;
                }
            }
        }
    });
    let mask_right = GrayImage::from_raw(wr, hr, seen_right).expect("w*h");

    let calib_depth = spec.calib_depth_m.unwrap_or(spec.depth_m);
    let calibration = fit_calibration(&phys, calib_depth)?;
    let mut out_rig = Rig::new(format!("{}-{}x{}", rig.name, w, h));
    out_rig.physical = Some(phys);
    out_rig.calibrations = vec![calibration.clone()];

    let (
        mut rectified,
        mut clean_rectified,
        mut disparity,
        mut vertical_offset,
        mut mask_rect,
        mut nonocc_rect,
        mut bubble_alpha_rect,
        mut rectifier,
    ) = (None, None, None, None, None, None, None, None);
    if spec.rectify {
        let rect = StereoRectifier::new(&calibration, &RectifyOptions::default())?;
        rectified = Some(rect.rectify_pair(&lv.full, &rv.full)?);
        clean_rectified = Some(rect.rectify_pair(&lv.clean, &rv.clean)?);
        bubble_alpha_rect =
            Some(rect.rectify(Side::Left, &coverage_u8(&lv.coverage), "bubble coverage")?);
        let rr = &rect.rect;
        let (rw, rh) = (rr.left.width, rr.left.height);
        let right_from_left = phys.left_from_right.inverse();
        let mut dv = vec![[f32::INFINITY, f32::INFINITY, 0.0, 0.0]; (rw * rh) as usize];
        par_rows(&mut dv, rw as usize, |y, row| {
            for (x, o) in row.iter_mut().enumerate() {
                let Some(raw) = rr.unrectify_point(Side::Left, Vector2::new(x as f64, y as f64))
                else {
                    continue;
                };
                let Some(r) = phys.left.backproject(raw) else { continue };
                let Some(hit) = world.intersect(&r, f64::INFINITY) else { continue };
                o[2] = if hit.target { 1.0 } else { 0.0 };
                let pr = right_from_left.transform_point(&hit.p.into()).coords;
                let Some(q) = phys.right.project(&pr) else { continue };
                let Some(qr) = rr.rectify_point(Side::Right, q) else { continue };
                o[0] = (x as f64 - qr.x) as f32;
                o[1] = (qr.y - y as f64) as f32;
                // Visible to the right camera: its exact ray to the point meets nothing before.
                if let Some(rc) = phys.right.backproject(q) {
                    let ray = Ray {
                        origin: phys.left_from_right.transform_point(&rc.origin.into()).coords,
                        dir: phys.left_from_right.transform_vector(&rc.dir),
                    };
                    let dist = (hit.p - ray.origin).norm();
                    if world.bvh.intersect(&ray, 1e-9, dist - 1e-4).is_none() {
                        o[3] = 1.0;
                    }
                }
            }
        });
        disparity =
            Some(FloatImage::from_raw(rw, rh, dv.iter().map(|v| v[0]).collect()).expect("w*h"));
        vertical_offset =
            Some(FloatImage::from_raw(rw, rh, dv.iter().map(|v| v[1]).collect()).expect("w*h"));
        mask_rect = Some(
            GrayImage::from_raw(
                rw,
                rh,
                dv.iter().map(|v| if v[2] == 1.0 { 255 } else { 0 }).collect(),
            )
            .expect("w*h"),
        );
        nonocc_rect = Some(
            GrayImage::from_raw(
                rw,
                rh,
                dv.iter().map(|v| if v[3] == 1.0 { 255 } else { 0 }).collect(),
            )
            .expect("w*h"),
        );
        rectifier = Some(rect);
    }
    let pattern = match &phys.projector {
        Some(pm) => {
            let (pw, ph) = pm.housing.image_size();
            GrayImage::from_fn(pw, ph, |x, y| {
                Luma([(255.0
                    * pattern_value(
                        spec.pattern,
                        Vector2::new(x as f64, y as f64),
                        pw,
                        ph,
                        spec.seed,
                    ))
                .round() as u8])
            })
        }
        None => GrayImage::new(1, 1),
    };
    let truth_secs = t1.elapsed().as_secs_f64();
    let mesh = world.target_mesh.clone();
    let coverage_of_target = {
        let (mut on, mut n) = (0usize, 0usize);
        for (m, c) in mask.as_raw().iter().zip(lv.coverage.as_raw()) {
            if *m == 255 {
                n += 1;
                on += usize::from(*c >= 0.5);
            }
        }
        if n > 0 { on as f64 / n as f64 } else { 0.0 }
    };
    let scene_json = serde_json::json!({
        "format": SCENE_FORMAT,
        "version": SCENE_VERSION,
        "spec": spec,
        "seed": spec.seed,
        "rig": rig.name,
        "image_size": [w, h],
        "calib_depth_m": calib_depth,
        "left_from_object": uw_core::pose::PoseRecord::from_isometry(&world.objects[0].object_from_left.inverse()),
        "mesh_scale": world.mesh_scale,
        "bubble_count": bubble_list.len(),
        "bubble_coverage_of_target": coverage_of_target,
        "ground_truth": "disparity.pfm/vertical_offset.pfm: rectified left frame (x - x', y' - y), first surface (target or clutter); depth.pfm: raw left frame, first surface; mask.png, mask_rect.png: the target, raw / rectified left frame; mask_right.png: raw right frame; bubbles excluded (bubbles.json, bubble_alpha_*.png: their coverage)",
    });
    Ok(SceneRender {
        left: lv.full,
        right: rv.full,
        clean_left: lv.clean,
        clean_right: rv.clean,
        rectified,
        clean_rectified,
        no_bubbles: lv.no_bubbles.zip(rv.no_bubbles),
        disparity,
        vertical_offset,
        depth,
        mask,
        mask_right,
        mask_rect,
        nonocc_rect,
        bubble_alpha: coverage_u8(&lv.coverage),
        bubble_alpha_right: coverage_u8(&rv.coverage),
        bubble_alpha_rect,
        pattern,
        mesh,
        rig: out_rig,
        rectifier,
        bubbles: bubble_list,
        scene_json,
        render_secs,
        truth_secs,
    })
}

/// Writes a render into `dir` (created if needed); returns the written files.
///
/// Layout: `left.png`, `right.png` (raw RGB), `left_rect.png`, `right_rect.png`, `clean_left.png`,
/// `clean_right.png`, `disparity.pfm`, `vertical_offset.pfm`, `depth.pfm`, `mask.png`, `mask_right.png`,
/// `mask_rect.png` (the target in the rectified left frame), `nonocc_rect.png` (rectified left
/// pixels whose surface point the right camera sees), `bubble_alpha_left.png`,
/// `bubble_alpha_right.png` (raw frames) and `bubble_alpha_rect.png` (rectified left): the
/// fraction of each pixel's samples that see a bubble, 0..255; `bubbles.json` (every bubble),
/// `pattern.png`, `mesh.ply` (binary, left camera frame), `rig.json`, `scene.json`; with
/// [`SceneSpec::also_without_bubbles`] also `no_bubbles_left.png`, `no_bubbles_right.png`.
pub fn write_scene(r: &SceneRender, dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|source| Error::Io { path: dir.into(), source })?;
    let mut files = Vec::new();
    let mut png = |name: &str, img: &dyn Fn(&Path) -> image::ImageResult<()>| -> Result<()> {
        let p = dir.join(name);
        img(&p).map_err(|source| Error::Image { path: p.clone(), source })?;
        files.push(p);
        Ok(())
    };
    png("left.png", &|p| r.left.save(p))?;
    png("right.png", &|p| r.right.save(p))?;
    png("clean_left.png", &|p| r.clean_left.save(p))?;
    png("clean_right.png", &|p| r.clean_right.save(p))?;
    png("mask.png", &|p| r.mask.save(p))?;
    png("mask_right.png", &|p| r.mask_right.save(p))?;
    png("pattern.png", &|p| r.pattern.save(p))?;
    png("bubble_alpha_left.png", &|p| r.bubble_alpha.save(p))?;
    png("bubble_alpha_right.png", &|p| r.bubble_alpha_right.save(p))?;
    if let Some((l, rr)) = &r.rectified {
        png("left_rect.png", &|p| l.save(p))?;
        png("right_rect.png", &|p| rr.save(p))?;
    }
    if let Some(m) = &r.mask_rect {
        png("mask_rect.png", &|p| m.save(p))?;
    }
    if let Some(m) = &r.nonocc_rect {
        png("nonocc_rect.png", &|p| m.save(p))?;
    }
    if let Some((l, rr)) = &r.no_bubbles {
        png("no_bubbles_left.png", &|p| l.save(p))?;
        png("no_bubbles_right.png", &|p| rr.save(p))?;
    }
    if let Some(a) = &r.bubble_alpha_rect {
        png("bubble_alpha_rect.png", &|p| a.save(p))?;
    }
    let mut pfm = |name: &str, img: &FloatImage| -> Result<()> {
        let p = dir.join(name);
        uw_core::pfm::write_pfm(&p, img)?;
        files.push(p);
        Ok(())
    };
    pfm("depth.pfm", &r.depth)?;
    if let Some(d) = &r.disparity {
        pfm("disparity.pfm", d)?;
    }
    if let Some(v) = &r.vertical_offset {
        pfm("vertical_offset.pfm", v)?;
    }
    let p = dir.join("mesh.ply");
    uw_core::export::write_ply_mesh(&p, &r.mesh, &uw_core::export::PlyOptions::default())?;
    files.push(p);
    let p = dir.join("rig.json");
    r.rig.save(&p)?;
    files.push(p);
    let mut json = |name: &str, v: &serde_json::Value, pretty: bool| -> Result<()> {
        let p = dir.join(name);
        let text = if pretty { serde_json::to_string_pretty(v) } else { serde_json::to_string(v) }
            .map_err(|e| Error::Format { path: p.clone(), reason: e.to_string() })?;
        std::fs::write(&p, text + "\n").map_err(|source| Error::Io { path: p.clone(), source })?;
        files.push(p);
        Ok(())
    };
    json("bubbles.json", &serde_json::json!({ "bubbles": r.bubbles }), false)?;
    json("scene.json", &r.scene_json, true)?;
    Ok(files)
}

/// Shared by the tests of the scene's modules.
#[cfg(test)]
mod test_support {
    use super::{BubblePreset, PatternKind, SceneKind, SceneRender, SceneSpec};
    use nalgebra::{Isometry3, Vector3};
    use std::path::PathBuf;
    use uw_core::presets::builtin_rig;
    use uw_core::rig::Rig;

    pub(super) fn spec(
        kind: SceneKind,
        pattern: PatternKind,
        bubbles: BubblePreset,
        size: (u32, u32),
    ) -> SceneSpec {
        let mut s = SceneSpec::new(kind, 0.6);
        s.pattern = pattern;
        s.bubbles = bubbles;
        s.size = Some(size);
        s.supersample = 1;
        s.seed = 7;
        s
    }

    pub(super) fn rig() -> Rig {
        builtin_rig("housing").unwrap()
    }

    pub(super) fn tmpdir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("uw-scene-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    /// The board plane in the left frame: `(normal, d)` with `n·p = d`, and the board frame.
    pub(super) fn board_plane(r: &SceneRender) -> (Vector3<f64>, f64, Isometry3<f64>) {
        let pose: uw_core::pose::PoseRecord =
            serde_json::from_value(r.scene_json["left_from_object"].clone()).unwrap();
        let left_from_object = pose.to_isometry("left_from_object").unwrap();
        let n = left_from_object.rotation * Vector3::z();
        (n, n.dot(&left_from_object.translation.vector), left_from_object)
    }
}

#[cfg(test)]
mod tests {
    use super::test_support::{board_plane, rig, spec, tmpdir};
    use super::*;

    #[test]
    fn same_seed_same_bytes_and_other_seed_differs() {
        // Property: two renders with the same spec write byte-identical files (every output);
        // another seed changes the images.
        let s = spec(SceneKind::Board, PatternKind::Dots, BubblePreset::LittleFar, (96, 80));
        let (a, b) = (tmpdir("det-a"), tmpdir("det-b"));
        let fa = write_scene(&render_scene(&rig(), &s).unwrap(), &a).unwrap();
        let fb = write_scene(&render_scene(&rig(), &s).unwrap(), &b).unwrap();
        assert_eq!(fa.len(), fb.len());
        assert!(fa.len() >= 14, "{fa:?}");
        for (x, y) in fa.iter().zip(&fb) {
            assert_eq!(
                std::fs::read(x).unwrap(),
                std::fs::read(y).unwrap(),
                "{} differs",
                x.display()
            );
        }
        let other = render_scene(&rig(), &SceneSpec { seed: 8, ..s }).unwrap();
        assert_ne!(
            other.left.as_raw(),
            &image::open(a.join("left.png")).unwrap().to_rgb8().into_raw()
        );
        let _ = std::fs::remove_dir_all(&a);
        let _ = std::fs::remove_dir_all(&b);
    }

    #[test]
    fn disparity_triangulates_to_the_board_plane_with_the_exact_model() {
        // Property: for rectified pixels with ground truth, the exact left ray of (x, y) and the
        // exact right ray of the rectified right pixel (x − d, y + v) both meet the analytic
        // board plane at the same point (within 1e-5 m); the vertical offset is not zero
        // everywhere (refraction vs the central calibration) but stays below 2 px.
        let r = render_scene(
            &rig(),
            &spec(SceneKind::Board, PatternKind::None, BubblePreset::None, (160, 120)),
        )
        .unwrap();
        let (n, d, _) = board_plane(&r);
        let rect = &r.rectifier.as_ref().unwrap().rect;
        let phys = r.rig.physical.unwrap();
        let (disp, vert) = (r.disparity.as_ref().unwrap(), r.vertical_offset.as_ref().unwrap());
        let (mut checked, mut max_v) = (0, 0f64);
        for y in (0..120).step_by(7) {
            for x in (0..160).step_by(7) {
                let dv = disp.get_pixel(x, y).0[0];
                if !dv.is_finite() {
                    continue;
                }
                let vv = vert.get_pixel(x, y).0[0] as f64;
                max_v = max_v.max(vv.abs());
                let raw_l =
                    rect.unrectify_point(Side::Left, Vector2::new(x as f64, y as f64)).unwrap();
                let rl = phys.left.backproject(raw_l).unwrap();
                let pl = rl.at(rl.intersect_plane(&n, d).unwrap());
                let raw_r = rect
                    .unrectify_point(Side::Right, Vector2::new(x as f64 - dv as f64, y as f64 + vv))
                    .unwrap();
                let rr = phys.right.backproject(raw_r).unwrap();
                let rr = Ray {
                    origin: phys.left_from_right.transform_point(&rr.origin.into()).coords,
                    dir: phys.left_from_right.transform_vector(&rr.dir),
                };
                let pr = rr.at(rr.intersect_plane(&n, d).unwrap());
                assert!((pl - pr).norm() < 1e-5, "({x}, {y}): {pl:?} vs {pr:?}");
                checked += 1;
            }
        }
        assert!(checked > 60, "only {checked} pixels with ground truth");
        assert!(max_v > 1e-4 && max_v < 2.0, "max vertical offset {max_v}");
    }

    #[test]
    fn mask_and_depth_match_the_analytic_board() {
        // Property: the mask is exactly the set of raw left pixels whose exact ray meets the
        // 0.30 x 0.24 m board rectangle (at most 0.5 % disagreement, at the edges), and depth
        // there is the z of that intersection (1e-5 m).
        let r = render_scene(
            &rig(),
            &spec(SceneKind::Board, PatternKind::Wave, BubblePreset::None, (160, 120)),
        )
        .unwrap();
        let (n, d, left_from_object) = board_plane(&r);
        let phys = r.rig.physical.unwrap();
        let mut disagree = 0;
        for y in 0..120u32 {
            for x in 0..160u32 {
                let ray = phys.left.backproject(Vector2::new(x as f64, y as f64)).unwrap();
                let hit = ray.intersect_plane(&n, d).map(|t| ray.at(t)).filter(|p| {
                    let q = left_from_object.inverse_transform_point(&(*p).into());
                    q.x.abs() <= 0.15 && q.y.abs() <= 0.12
                });
                let m = r.mask.get_pixel(x, y).0[0] == 255;
                if m != hit.is_some() {
                    disagree += 1;
                } else if let Some(p) = hit {
                    assert!((r.depth.get_pixel(x, y).0[0] as f64 - p.z).abs() < 1e-5);
                }
            }
        }
        assert!(disagree <= 96, "{disagree} pixels disagree");
        let frac = r.mask.pixels().filter(|p| p.0[0] == 255).count() as f64 / (160.0 * 120.0);
        assert!(frac > 0.2 && frac < 0.95, "board covers {frac}");
        // The right mask: the same property for raw right pixels (rays moved into the left frame).
        let mut disagree_r = 0;
        for y in 0..120u32 {
            for x in 0..160u32 {
                let rc = phys.right.backproject(Vector2::new(x as f64, y as f64)).unwrap();
                let ray = Ray {
                    origin: phys.left_from_right.transform_point(&rc.origin.into()).coords,
                    dir: phys.left_from_right.transform_vector(&rc.dir),
                };
                let hit = ray.intersect_plane(&n, d).map(|t| ray.at(t)).is_some_and(|p| {
                    let q = left_from_object.inverse_transform_point(&p.into());
                    q.x.abs() <= 0.15 && q.y.abs() <= 0.12
                });
                disagree_r += usize::from((r.mask_right.get_pixel(x, y).0[0] == 255) != hit);
            }
        }
        assert!(disagree_r <= 96, "{disagree_r} right pixels disagree");
        // The board is centred between the cameras, so it sits further left in the right view.
        let mean_x = |m: &GrayImage| {
            let on: Vec<f64> =
                m.enumerate_pixels().filter(|p| p.2.0[0] == 255).map(|p| p.0 as f64).collect();
            on.iter().sum::<f64>() / on.len() as f64
        };
        assert!(mean_x(&r.mask_right) < mean_x(&r.mask) - 2.0);
    }
}
