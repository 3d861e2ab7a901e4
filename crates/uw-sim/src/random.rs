//! Random training scenes: a complete [`SceneSpec`] from a seed, so that a scene is defined by
//! `(seed, config)` alone, can be re-rendered exactly with [`crate::render_scene`] and written
//! with its `scene.json`.
//!
//! # What varies (see [`RandomSceneConfig`] for the ranges)
//!
//! - the target: board, fish, head, seabed, a random blob, a relief patch (terrain) or a planar
//!   screen "behind the tank" (the paper's training set-up), at a random distance
//!   (default 0.35-1.0 m), lateral offset, rotation and scale;
//! - its texture: the kind's own, one of the procedural families ([`TextureFamily`]) at a random
//!   feature size, mean, contrast and tint, or one of the image files of the config;
//! - clutter behind the target, lit by the same lamp and pattern (the hard case for
//!   segmentation): a back wall (a screen), a floor (seabed), and up to three other bodies;
//! - the projector (wave grid, dots or off), the bubble preset and its amount, the water
//!   (attenuation, backscatter and forward scatter: turbidity), caustics, the sensor's exposure,
//!   noise and blur, and the depth at which the simulated calibration was made (within 5 cm of
//!   the target, on a 5 cm grid, so that calibrations are shared between scenes).
//!
//! The same seed and config give the same spec (and the same render) on every machine.

use crate::objects::{ClutterObject, ObjectPose, TextureFamily, TextureSpec};
use crate::scene::{BubblePreset, PatternKind, SceneKind, SceneSpec, Water};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use uw_core::error::{Error, Result};
use uw_core::rng::Rng;

/// Ranges and frequencies of the random scenes (see the module documentation). Weights need not
/// sum to one; a zero weight turns a choice off.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RandomSceneConfig {
    /// Image size `(width, height)`.
    pub size: (u32, u32),
    /// Sub-pixel samples per side.
    pub supersample: u32,
    /// Distance of the target centre, metres.
    pub depth_m: (f64, f64),
    /// Weights of the target kinds: board, fish, head, seabed, blob, terrain, screen.
    pub kind_weights: [f64; 7],
    /// Probability that the projector is on (then wave grid 80 %, dots 20 %).
    pub pattern_on: f64,
    /// Weights of the bubble presets: none, little-near, little-far, much-near, much-far.
    pub bubble_weights: [f64; 5],
    /// Range of the bubble amount multiplier.
    pub bubble_amount: (f64, f64),
    /// Probability of clutter behind the target.
    pub clutter: f64,
    /// Image textures (PNG) to choose from; empty: procedural only.
    pub texture_images: Vec<PathBuf>,
    /// Probability of an image texture (when there are images).
    pub image_texture: f64,
    /// Range of the turbidity factor (multiplies attenuation, backscatter and forward scatter
    /// of [`Water::default`], log-uniform).
    pub turbidity: (f64, f64),
    /// Range of the caustic strength.
    pub caustics: (f64, f64),
}

impl Default for RandomSceneConfig {
    fn default() -> Self {
        RandomSceneConfig {
            size: (320, 240),
            supersample: 2,
            depth_m: (0.35, 1.0),
            kind_weights: [1.0, 1.0, 1.0, 0.5, 1.5, 1.0, 1.0],
            pattern_on: 0.7,
            bubble_weights: [2.0, 1.0, 1.0, 1.0, 1.0],
            bubble_amount: (0.5, 1.5),
            clutter: 0.6,
            texture_images: Vec::new(),
            image_texture: 0.3,
            turbidity: (0.5, 2.5),
            caustics: (0.0, 1.2),
        }
    }
}

const KINDS: [SceneKind; 7] = [
    SceneKind::Board,
    SceneKind::Fish,
    SceneKind::Head,
    SceneKind::Seabed,
    SceneKind::Blob,
    SceneKind::Terrain,
    SceneKind::Screen,
];
const PRESETS: [BubblePreset; 5] = [
    BubblePreset::None,
    BubblePreset::LittleNear,
    BubblePreset::LittleFar,
    BubblePreset::MuchNear,
    BubblePreset::MuchFar,
];

impl RandomSceneConfig {
    /// For segmentation: bodies (fish, head, blob, board, terrain; no view-filling targets)
    /// before clutter lit by the same pattern in 90 % of the scenes.
    pub fn segmentation() -> Self {
        RandomSceneConfig {
            kind_weights: [0.5, 2.0, 2.0, 0.0, 1.5, 0.5, 0.0],
            clutter: 0.9,
            ..Default::default()
        }
    }

    /// For texture restoration: pattern on in 85 % of the scenes, bubbles in 80 %, screens and
    /// bodies, half of them with image textures when images are given.
    pub fn restoration() -> Self {
        RandomSceneConfig {
            kind_weights: [1.0, 1.5, 1.5, 0.5, 1.0, 0.5, 1.5],
            pattern_on: 0.85,
            bubble_weights: [1.0, 1.0, 1.0, 1.0, 1.0],
            clutter: 0.5,
            image_texture: 0.5,
            ..Default::default()
        }
    }

    /// Checks every field; errors name it.
    pub fn validate(&self) -> Result<()> {
        let (w, h) = self.size;
        if !(16..=4096).contains(&w) || !(16..=4096).contains(&h) {
            return Err(Error::invalid(
                "size",
                format!("{w}x{h}: each side must be within 16..4096"),
            ));
        }
        if !(1..=8).contains(&self.supersample) {
            return Err(Error::invalid(
                "supersample",
                format!("must be within 1..=8, got {}", self.supersample),
            ));
        }
        let range = |name: &str, (lo, hi): (f64, f64), min: f64, max: f64| -> Result<()> {
            if lo.is_finite() && hi.is_finite() && min <= lo && lo <= hi && hi <= max {
                Ok(())
            } else {
                Err(Error::invalid(
                    name,
                    format!("({lo}, {hi}) must be an ordered range within {min}..{max}"),
                ))
            }
        };
        range("depth_m", self.depth_m, 0.2, 3.0)?;
        range("bubble_amount", self.bubble_amount, 0.0, 20.0)?;
        range("turbidity", self.turbidity, 0.01, 20.0)?;
        range("caustics", self.caustics, 0.0, 5.0)?;
        let weights = |name: &str, w: &[f64]| -> Result<()> {
            if w.iter().all(|v| v.is_finite() && *v >= 0.0) && w.iter().sum::<f64>() > 0.0 {
                Ok(())
            } else {
                Err(Error::invalid(name, format!("{w:?}: weights must be >= 0 and not all zero")))
            }
        };
        weights("kind_weights", &self.kind_weights)?;
        weights("bubble_weights", &self.bubble_weights)?;
        for (name, p) in [
            ("pattern_on", self.pattern_on),
            ("clutter", self.clutter),
            ("image_texture", self.image_texture),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(Error::invalid(name, format!("a probability within 0..1, got {p}")));
            }
        }
        Ok(())
    }
}

fn pick(rng: &mut Rng, weights: &[f64]) -> usize {
    let total: f64 = weights.iter().sum();
    let mut u = rng.uniform() * total;
    for (i, w) in weights.iter().enumerate() {
        if u < *w {
            return i;
        }
        u -= w;
    }
    weights.iter().rposition(|w| *w > 0.0).unwrap_or(0)
}

fn log_uniform(rng: &mut Rng, lo: f64, hi: f64) -> f64 {
    (rng.range(lo.ln(), hi.ln())).exp()
}

/// A random texture: the kind's own (for bodies with one), a procedural family or an image.
fn random_texture(rng: &mut Rng, cfg: &RandomSceneConfig, allow_default: bool) -> TextureSpec {
    let seed = rng.next_u64();
    if !cfg.texture_images.is_empty() && rng.uniform() < cfg.image_texture {
        let path = cfg.texture_images[rng.below(cfg.texture_images.len() as u64) as usize].clone();
        return TextureSpec {
            family: TextureFamily::Image,
            image: Some(path),
            seed,
            ..TextureSpec::default_for_kind()
        };
    }
    if allow_default && rng.uniform() < 0.35 {
        return TextureSpec { seed, ..TextureSpec::default_for_kind() };
    }
    let family =
        TextureFamily::PROCEDURAL[rng.below(TextureFamily::PROCEDURAL.len() as u64) as usize];
    let tint = [rng.range(0.6, 1.2), rng.range(0.6, 1.2), rng.range(0.6, 1.2)];
    TextureSpec {
        family,
        scale_m: log_uniform(rng, 0.003, 0.04),
        mean: rng.range(0.25, 0.7),
        contrast: rng.range(0.3, 0.95),
        tint,
        seed,
        image: None,
    }
}

/// The random scene of `seed` (see the module documentation). `baseline_m` places the target
/// between the cameras (0.10 m for the built-in rigs).
pub fn random_scene(seed: u64, cfg: &RandomSceneConfig, baseline_m: f64) -> Result<SceneSpec> {
    cfg.validate()?;
    let mut rng = Rng::fork(seed, 0x5CE_AE5);
    let kind = KINDS[pick(&mut rng, &cfg.kind_weights)].clone();
    let depth = rng.range(cfg.depth_m.0, cfg.depth_m.1);
    let mut spec = SceneSpec::new(kind.clone(), depth);
    spec.seed = seed;
    spec.size = Some(cfg.size);
    spec.supersample = cfg.supersample;
    // Calibrated near the working distance, on a 5 cm grid (calibrations are cached).
    spec.calib_depth_m =
        Some(((depth + rng.range(-0.05, 0.05)) / 0.05).round().clamp(4.0, 40.0) * 0.05);

    // The view is about ±0.36 (x/z) by ±0.27 (y/z) in water for the built-in cameras.
    let (tx, ty) = (0.36 * depth, 0.27 * depth);
    let (off, rot, scale) = match kind {
        SceneKind::Board | SceneKind::Terrain => (
            [rng.range(-0.3, 0.3) * tx, rng.range(-0.3, 0.3) * ty],
            [rng.range(-40.0, 40.0), rng.range(-30.0, 30.0), rng.range(-30.0, 30.0)],
            rng.range(0.7, 1.5),
        ),
        SceneKind::Fish | SceneKind::Head | SceneKind::Blob => (
            [rng.range(-0.4, 0.4) * tx, rng.range(-0.4, 0.4) * ty],
            [rng.range(-60.0, 60.0), rng.range(-25.0, 25.0), rng.range(-30.0, 30.0)],
            rng.range(0.7, 1.3),
        ),
        SceneKind::Seabed => (
            [0.0, 0.0],
            [rng.range(-15.0, 15.0), rng.range(-45.0, -15.0), rng.range(-10.0, 10.0)],
            rng.range(1.0, 1.4),
        ),
        SceneKind::Screen => (
            [0.0, 0.0],
            [rng.range(-20.0, 20.0), rng.range(-15.0, 15.0), rng.range(-5.0, 5.0)],
            rng.range(1.0, 1.4).max(depth * 1.1),
        ),
        SceneKind::Mesh(_) => ([0.0, 0.0], [0.0; 3], 1.0),
    };
    // Keep the built-in default yaw of the body kinds as the centre of their yaw range.
    let base_yaw = match kind {
        SceneKind::Fish => 20.0,
        SceneKind::Head => -15.0,
        SceneKind::Board => 15.0,
        _ => 0.0,
    };
    let rotation =
        if kind == SceneKind::Seabed { rot } else { [rot[0] + base_yaw, rot[1], rot[2]] };
    spec.pose = Some(ObjectPose {
        centre_m: [baseline_m / 2.0 + off[0], off[1], depth],
        rotation_deg: rotation,
        scale,
    });
    let body =
        matches!(kind, SceneKind::Fish | SceneKind::Head | SceneKind::Seabed | SceneKind::Board);
    let tex = random_texture(&mut rng, cfg, body);
    match (&tex.family, &tex.image) {
        (TextureFamily::Image, Some(p)) => spec.texture = Some(p.clone()),
        (TextureFamily::Default, _) => {}
        _ => spec.target_texture = Some(tex),
    }

    // Clutter behind the target (not for targets that fill the view).
    if !matches!(kind, SceneKind::Seabed | SceneKind::Screen) && rng.uniform() < cfg.clutter {
        if rng.uniform() < 0.7 {
            let z = depth + rng.range(0.15, 0.5);
            spec.clutter.push(ClutterObject {
                kind: SceneKind::Screen,
                pose: ObjectPose {
                    centre_m: [
                        baseline_m / 2.0 + rng.range(-0.1, 0.1) * z,
                        rng.range(-0.1, 0.1) * z,
                        z,
                    ],
                    rotation_deg: [rng.range(-35.0, 35.0), rng.range(-20.0, 20.0), 0.0],
                    scale: (1.3 * z).max(1.0),
                },
                texture: random_texture(&mut rng, cfg, false),
                seed: rng.next_u64(),
            });
        }
        if rng.uniform() < 0.6 {
            // A floor below the target: the seabed turned so that it faces up (towards −y).
            let z = depth + rng.range(0.2, 0.4);
            spec.clutter.push(ClutterObject {
                kind: SceneKind::Seabed,
                pose: ObjectPose {
                    centre_m: [baseline_m / 2.0, ty * rng.range(0.8, 1.2) + 0.1, z],
                    rotation_deg: [rng.range(-20.0, 20.0), rng.range(-85.0, -60.0), 0.0],
                    scale: rng.range(0.9, 1.4),
                },
                texture: if rng.uniform() < 0.5 {
                    TextureSpec { seed: rng.next_u64(), ..TextureSpec::default_for_kind() }
                } else {
                    random_texture(&mut rng, cfg, false)
                },
                seed: rng.next_u64(),
            });
        }
        let others = rng.below(4) as usize;
        for _ in 0..others {
            let k = [
                SceneKind::Blob,
                SceneKind::Fish,
                SceneKind::Head,
                SceneKind::Terrain,
                SceneKind::Board,
            ][rng.below(5) as usize]
                .clone();
            let z = depth + rng.range(0.15, 0.45);
            spec.clutter.push(ClutterObject {
                kind: k,
                pose: ObjectPose {
                    centre_m: [
                        baseline_m / 2.0 + rng.range(-0.9, 0.9) * 0.36 * z,
                        rng.range(-0.8, 0.8) * 0.27 * z,
                        z,
                    ],
                    rotation_deg: [
                        rng.range(-90.0, 90.0),
                        rng.range(-30.0, 30.0),
                        rng.range(-30.0, 30.0),
                    ],
                    scale: rng.range(0.6, 1.3),
                },
                texture: random_texture(&mut rng, cfg, true),
                seed: rng.next_u64(),
            });
        }
    }

    spec.pattern = if rng.uniform() < cfg.pattern_on {
        if rng.uniform() < 0.8 { PatternKind::Wave } else { PatternKind::Dots }
    } else {
        PatternKind::None
    };
    spec.bubbles = PRESETS[pick(&mut rng, &cfg.bubble_weights)];
    spec.bubble_amount = rng.range(cfg.bubble_amount.0, cfg.bubble_amount.1);
    spec.exposure_ms = log_uniform(&mut rng, 1.0, 10.0);

    let turb = log_uniform(&mut rng, cfg.turbidity.0, cfg.turbidity.1);
    let base = Water::default();
    let jitter = |rng: &mut Rng| rng.range(0.8, 1.25);
    spec.water = Water {
        attenuation_rgb_per_m: base.attenuation_rgb_per_m.map(|c| c * turb * jitter(&mut rng)),
        backscatter_rgb: base
            .backscatter_rgb
            .map(|b| (b * turb.sqrt() * jitter(&mut rng)).min(0.4)),
        forward_scatter: (base.forward_scatter * turb.sqrt()).min(0.7),
        forward_scatter_sigma_px: base.forward_scatter_sigma_px * rng.range(0.7, 1.5),
        caustics: rng.range(cfg.caustics.0, cfg.caustics.1),
    };
    let fx = &mut spec.effects;
    fx.exposure = rng.range(0.6, 0.95);
    fx.read_noise = rng.range(0.004, 0.02);
    fx.blur_sigma_px = rng.range(0.5, 1.1);
    fx.vignetting = rng.range(0.1, 0.35);
    spec.validate()?;
    Ok(spec)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_spec_and_the_choices_follow_the_weights() {
        // Property: a seed gives the same spec twice; over 400 seeds every target kind, every
        // bubble preset, clutter and both projector states occur, depths stay within the
        // configured range, and a zero weight removes its choice.
        let cfg = RandomSceneConfig::default();
        assert_eq!(random_scene(7, &cfg, 0.1).unwrap(), random_scene(7, &cfg, 0.1).unwrap());
        let specs: Vec<SceneSpec> =
            (0..400).map(|s| random_scene(1_000_000 + s, &cfg, 0.1).unwrap()).collect();
        for k in KINDS {
            assert!(specs.iter().any(|s| s.scene == k), "{k:?}");
        }
        for p in PRESETS {
            assert!(specs.iter().any(|s| s.bubbles == p), "{p:?}");
        }
        assert!(specs.iter().any(|s| !s.clutter.is_empty()));
        assert!(
            specs.iter().any(|s| s.pattern == PatternKind::None)
                && specs.iter().any(|s| s.pattern == PatternKind::Wave)
        );
        assert!(specs.iter().all(|s| (0.35..=1.0).contains(&s.depth_m)));
        let fish_only =
            RandomSceneConfig { kind_weights: [0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0], ..cfg };
        assert!(
            (0..50).all(|s| random_scene(s, &fish_only, 0.1).unwrap().scene == SceneKind::Fish)
        );
    }

    #[test]
    fn bad_configs_name_the_field() {
        let mut cfg = RandomSceneConfig { depth_m: (1.0, 0.5), ..Default::default() };
        assert!(random_scene(0, &cfg, 0.1).unwrap_err().to_string().contains("depth_m"));
        cfg.depth_m = (0.4, 0.8);
        cfg.kind_weights = [0.0; 7];
        assert!(random_scene(0, &cfg, 0.1).unwrap_err().to_string().contains("kind_weights"));
        cfg.kind_weights[0] = f64::NAN;
        assert!(cfg.validate().unwrap_err().to_string().contains("kind_weights"));
    }
}
