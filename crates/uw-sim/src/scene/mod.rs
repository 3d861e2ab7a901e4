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
//! Triangles are ray-cast through a [`Bvh`](uw_core::geometry::bvh::Bvh); bubbles are analytic spheres. Textures are solid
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
//! ray of `q` ([`ProjectorMount::ray_in_left`](uw_core::rig::ProjectorMount::ray_in_left)) is cast into the scene and `P` is lit only if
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
//! sensor of [`finish_sensor`](crate::render::finish_sensor) per channel (optical blur, shot/read noise, gamma, 8 bits).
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
//!
//! # Code
//!
//! One concept per module: `spec` (what a render is asked for, `scene.json`), `world` (the
//! meshes, ray casting, solid textures), `pattern` (projector patterns, caustics), `lights`
//! (shading, bubble shadows and compositing), `view` (the per-view renderer), `truth` (ground
//! truth, the calibration fit) and `output` ([`SceneRender`], [`write_scene`]); this module
//! holds the entry points [`render_scene`] and [`render_scene_with`].

pub use crate::bubbles::Bubble;
// Defined beside the code that draws them (bubbles, objects), named here as before.
pub use crate::bubbles::BubblePreset;
pub use crate::objects::SceneKind;
pub use output::{SceneRender, write_scene};
pub use pattern::pattern_value;
pub use spec::{PatternKind, SCENE_FORMAT, SCENE_VERSION, SceneSpec, Water, parse_size};
pub(crate) use world::fish_mesh;

mod lights;
mod output;
mod pattern;
mod spec;
mod truth;
mod view;
mod world;

use crate::bubbles;
use lights::Lights;
use nalgebra::Isometry3;
use pattern::pattern_image;
use truth::{fit_calibration, raw_truth, rectified_truth};
use uw_core::camera::CameraModel;
use uw_core::error::{Error, Result};
use uw_core::mesh::TriMesh;
use uw_core::rectify::{RectifyOptions, Side, StereoRectifier};
use uw_core::rig::{PhysicalRig, Rig};
use view::{coverage_u8, render_view, resize_housing};
use world::World;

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
