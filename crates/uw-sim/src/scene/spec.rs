//! The scene specification: everything that defines a render and is written to `scene.json`
//! (target, projector pattern, water, bubbles, sensor, outputs), its defaults and its checks.

use crate::bubbles::{Bubble, BubblePreset};
use crate::objects::{ClutterObject, ObjectPose, SceneKind, TextureSpec};
use crate::render::RenderEffects;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use uw_core::error::{Error, Result, ensure_finite, ensure_positive};

/// Format tag of `scene.json`.
pub const SCENE_FORMAT: &str = "uw-synth-scene";
/// Version of `scene.json`.
pub const SCENE_VERSION: u32 = 1;

/// The static pattern of the projector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PatternKind {
    /// Projector off.
    None,
    /// Wave grid: wavy vertical and horizontal lines with different periods (Sagawa et al.).
    Wave,
    /// Random dots on a jittered grid (half the cells lit).
    Dots,
}

impl PatternKind {
    /// Parses `none|wave|dots`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "none" | "off" => Ok(PatternKind::None),
            "wave" => Ok(PatternKind::Wave),
            "dots" => Ok(PatternKind::Dots),
            _ => Err(Error::invalid(
                "pattern",
                format!("unknown pattern {s:?}; use wave, dots or none"),
            )),
        }
    }
}

/// Colour of the water (channels R, G, B).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Water {
    /// Beer-Lambert attenuation `c_k`, 1/m.
    pub attenuation_rgb_per_m: [f64; 3],
    /// Backscatter veil at infinity `B∞_k`, fraction of full scale.
    pub backscatter_rgb: [f64; 3],
    /// Forward-scatter fraction `f` (0..1).
    pub forward_scatter: f64,
    /// Forward-scatter blur `σ`, pixels at 640 px image width (scaled with the image).
    pub forward_scatter_sigma_px: f64,
    /// Strength of the caustic modulation of the ambient light (0 = none).
    pub caustics: f64,
}

impl Default for Water {
    /// Greenish coastal water: red is lost fastest.
    fn default() -> Self {
        Water {
            attenuation_rgb_per_m: [0.60, 0.20, 0.30],
            backscatter_rgb: [0.02, 0.09, 0.08],
            forward_scatter: 0.25,
            forward_scatter_sigma_px: 2.5,
            caustics: 0.8,
        }
    }
}

/// Everything that defines a rendered scene (written to `scene.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneSpec {
    /// The target.
    pub scene: SceneKind,
    /// Distance of the target centre along the left optical axis, metres.
    pub depth_m: f64,
    /// Depth at which the simulated calibration is fitted; `None`: `depth_m`.
    pub calib_depth_m: Option<f64>,
    /// Projector pattern.
    pub pattern: PatternKind,
    /// Bubble preset.
    pub bubbles: BubblePreset,
    /// Seed of everything random (texture, caustics, bubbles, sampling, noise).
    pub seed: u64,
    /// Output image size `(width, height)`; `None`: the rig's. The cameras are scaled by
    /// `width / rig width` and the height is cropped (or extended) around the centre.
    pub size: Option<(u32, u32)>,
    /// Image texture for the target instead of the procedural one.
    pub texture: Option<PathBuf>,
    /// Sub-pixel samples per side.
    pub supersample: u32,
    /// Water colour.
    pub water: Water,
    /// Lighting and sensor (`attenuation_per_m` and `backscatter` are replaced by [`Water`]).
    pub effects: RenderEffects,
    /// Also render rectified images and the disparity ground truth.
    pub rectify: bool,
    /// Pose and scale of the target; `None`: centred between the cameras at `depth_m` with the
    /// kind's own yaw.
    #[serde(default)]
    pub pose: Option<ObjectPose>,
    /// Procedural texture of the target (ignored when `texture` gives an image); `None`: the
    /// kind's own texture.
    #[serde(default)]
    pub target_texture: Option<TextureSpec>,
    /// Objects besides the target (not in the target mask).
    #[serde(default)]
    pub clutter: Vec<ClutterObject>,
    /// Multiplies the preset's number of bubbles (0..20).
    #[serde(default = "one")]
    pub bubble_amount: f64,
    /// Bubbles in addition to the preset's (e.g. placed by hand), at mid-exposure.
    #[serde(default)]
    pub extra_bubbles: Vec<Bubble>,
    /// Exposure time, milliseconds (how far bubbles move while the shutter is open).
    #[serde(default = "default_exposure_ms")]
    pub exposure_ms: f64,
    /// Also render the pair with the pattern but without bubbles ([`SceneRender::no_bubbles`](super::SceneRender::no_bubbles)).
    #[serde(default)]
    pub also_without_bubbles: bool,
}

fn one() -> f64 {
    1.0
}

fn default_exposure_ms() -> f64 {
    4.0
}

impl SceneSpec {
    /// Defaults: underwater sensor, wave pattern, no bubbles, 2x2 samples.
    pub fn new(scene: SceneKind, depth_m: f64) -> Self {
        SceneSpec {
            scene,
            depth_m,
            calib_depth_m: None,
            pattern: PatternKind::Wave,
            bubbles: BubblePreset::None,
            seed: 0,
            size: None,
            texture: None,
            supersample: 2,
            water: Water::default(),
            effects: RenderEffects::underwater(),
            rectify: true,
            pose: None,
            target_texture: None,
            clutter: Vec::new(),
            bubble_amount: 1.0,
            extra_bubbles: Vec::new(),
            exposure_ms: default_exposure_ms(),
            also_without_bubbles: false,
        }
    }

    /// Checks every field; errors name it.
    pub fn validate(&self) -> Result<()> {
        ensure_positive("depth_m", self.depth_m)?;
        if !(0.15..=5.0).contains(&self.depth_m) {
            return Err(Error::invalid(
                "depth_m",
                format!("{} m is outside 0.15..5 m", self.depth_m),
            ));
        }
        if let Some(d) = self.calib_depth_m {
            ensure_positive("calib_depth_m", d)?;
        }
        if let Some((w, h)) = self.size
            && (!(16..=8192).contains(&w) || !(16..=8192).contains(&h))
        {
            return Err(Error::invalid(
                "size",
                format!("{w}x{h}: each side must be within 16..8192"),
            ));
        }
        if !(1..=8).contains(&self.supersample) {
            return Err(Error::invalid(
                "supersample",
                format!("must be within 1..=8, got {}", self.supersample),
            ));
        }
        for k in 0..3 {
            for (name, v) in [
                ("water.attenuation_rgb_per_m", self.water.attenuation_rgb_per_m[k]),
                ("water.backscatter_rgb", self.water.backscatter_rgb[k]),
            ] {
                ensure_finite(name, v)?;
                if v < 0.0 {
                    return Err(Error::invalid(name, format!("must be >= 0, got {v}")));
                }
            }
        }
        if !(0.0..=1.0).contains(&self.water.forward_scatter) {
            return Err(Error::invalid(
                "water.forward_scatter",
                format!("must be within 0..1, got {}", self.water.forward_scatter),
            ));
        }
        for (name, v) in [
            ("water.forward_scatter_sigma_px", self.water.forward_scatter_sigma_px),
            ("water.caustics", self.water.caustics),
        ] {
            ensure_finite(name, v)?;
            if v < 0.0 {
                return Err(Error::invalid(name, format!("must be >= 0, got {v}")));
            }
        }
        if !(0.0..=20.0).contains(&self.bubble_amount) {
            return Err(Error::invalid(
                "bubble_amount",
                format!("must be within 0..20, got {}", self.bubble_amount),
            ));
        }
        if !(0.0..=100.0).contains(&self.exposure_ms) {
            return Err(Error::invalid(
                "exposure_ms",
                format!("must be within 0..100 ms, got {}", self.exposure_ms),
            ));
        }
        if let Some(p) = &self.pose {
            p.validate("pose")?;
        }
        if let Some(t) = &self.target_texture {
            t.validate("target_texture")?;
        }
        if self.clutter.len() > 64 {
            return Err(Error::invalid(
                "clutter",
                format!("{} objects; at most 64", self.clutter.len()),
            ));
        }
        for (i, c) in self.clutter.iter().enumerate() {
            c.pose.validate(&format!("clutter[{i}].pose"))?;
            c.texture.validate(&format!("clutter[{i}].texture"))?;
        }
        if self.extra_bubbles.len() > 200_000 {
            return Err(Error::invalid(
                "extra_bubbles",
                format!("{} bubbles; at most 200000", self.extra_bubbles.len()),
            ));
        }
        for (i, b) in self.extra_bubbles.iter().enumerate() {
            let ok = b.centre_m.iter().chain(&b.velocity_m_s).all(|v| v.is_finite())
                && b.radius_m > 0.0
                && b.radius_m < 0.05;
            if !ok {
                return Err(Error::invalid(
                    format!("extra_bubbles[{i}]"),
                    format!(
                        "needs a finite centre and velocity and a radius within 0..0.05 m, got {b:?}"
                    ),
                ));
            }
        }
        self.effects.validate()
    }
}

/// Parses `WIDTHxHEIGHT`.
pub fn parse_size(s: &str) -> Result<(u32, u32)> {
    let bad = || Error::invalid("size", format!("{s:?} is not WIDTHxHEIGHT (e.g. 640x480)"));
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    Ok((w.trim().parse().map_err(|_| bad())?, h.trim().parse().map_err(|_| bad())?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::render_scene;
    use crate::scene::test_support::{rig, spec};

    #[test]
    fn bad_arguments_give_clear_errors() {
        // Property: each bad input fails with an error naming the input and the accepted values.
        let e = SceneKind::parse("cube").unwrap_err().to_string();
        assert!(e.contains("scene") && e.contains("mesh:PATH"), "{e}");
        assert!(
            PatternKind::parse("stripes").unwrap_err().to_string().contains("wave, dots or none")
        );
        assert!(BubblePreset::parse("lots").unwrap_err().to_string().contains("much-near"));
        assert!(parse_size("640").unwrap_err().to_string().contains("WIDTHxHEIGHT"));
        assert_eq!(parse_size("640x480").unwrap(), (640, 480));
        let mut s = spec(SceneKind::Board, PatternKind::Wave, BubblePreset::None, (96, 80));
        s.depth_m = -1.0;
        assert!(render_scene(&rig(), &s).unwrap_err().to_string().contains("depth_m"));
        s.depth_m = 0.6;
        s.size = Some((4, 4));
        assert!(render_scene(&rig(), &s).unwrap_err().to_string().contains("size"));
        s.size = Some((96, 80));
        let mut bare = rig();
        bare.physical = None;
        assert!(render_scene(&bare, &s).unwrap_err().to_string().contains("physical"));
        let missing =
            SceneSpec { scene: SceneKind::Mesh("/nonexistent/fish.ply".into()), ..s.clone() };
        assert!(
            render_scene(&rig(), &missing)
                .unwrap_err()
                .to_string()
                .contains("/nonexistent/fish.ply")
        );
        let wrong = SceneSpec { scene: SceneKind::Mesh("model.stl".into()), ..s };
        assert!(render_scene(&rig(), &wrong).unwrap_err().to_string().contains(".obj or .ply"));
    }
}
