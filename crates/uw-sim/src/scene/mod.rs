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
use pattern::pattern_image;
pub use pattern::pattern_value;
mod world;
use world::World;
pub(crate) use world::fish_mesh;
mod lights;
use lights::Lights;
mod view;
use view::{coverage_u8, render_view, resize_housing};
mod truth;
use truth::{fit_calibration, raw_truth, rectified_truth};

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
    let (depth, mask, mask_right) = raw_truth(&phys, &world);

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
        let t = rectified_truth(&rect.rect, &phys, &world);
        disparity = Some(t.disparity);
        vertical_offset = Some(t.vertical_offset);
        mask_rect = Some(t.mask);
        nonocc_rect = Some(t.nonocc);
        rectifier = Some(rect);
    }
    let pattern = pattern_image(phys.projector.as_ref(), spec.pattern, spec.seed);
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
}
