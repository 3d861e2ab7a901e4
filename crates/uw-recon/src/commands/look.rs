//! The look of a rendered scene that `synth scene` and `synth sequence` share (its own module so
//! that both commands import it from below rather than one from the other).

use anyhow::Context;

/// The options `synth scene` and `synth sequence` share: the target's depth, the light on it,
/// the rig, the seed and the sampling.
#[derive(Debug, clap::Args)]
pub struct LookArgs {
    /// Distance of the target along the left optical axis, metres (for a sequence: the centre
    /// of the swimming loop).
    #[arg(long, default_value_t = 0.6)]
    pub depth_m: f64,
    /// Projector pattern: wave, dots or none.
    #[arg(long, default_value = "wave")]
    pub pattern: String,
    /// Bubbles: none, little-near, little-far, much-near, much-far (in a sequence they rise
    /// through the view).
    #[arg(long, default_value = "none")]
    pub bubbles: String,
    /// Multiplies the preset's bubble count (0-20; the plume's shape and sizes stay).
    #[arg(long, default_value_t = 1.0)]
    pub bubble_amount: f64,
    /// Exposure time, ms: bubbles move by their velocity within it (motion blur).
    #[arg(long)]
    pub exposure_ms: Option<f64>,
    /// Random seed (texture, bubbles, noise; in a sequence also jitter and drops); the same seed
    /// gives the same bytes.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Rig: a built-in name (`housing`, `tank`) or a rig JSON file with a `physical` section.
    #[arg(long, default_value = "housing")]
    pub rig: String,
    /// Sub-pixel samples per side (S x S per pixel).
    #[arg(long, default_value_t = 2)]
    pub supersample: u32,
}

impl LookArgs {
    /// The rig, and a scene of `scene` (a `--scene` value) with these options.
    pub fn build(&self, scene: &str) -> anyhow::Result<(uw_core::Rig, uw_sim::scene::SceneSpec)> {
        use uw_sim::scene::{BubblePreset, PatternKind, SceneKind, SceneSpec};
        let rig = uw_core::presets::rig_from_name_or_path(&self.rig)
            .with_context(|| format!("--rig {}", self.rig))?;
        let mut spec = SceneSpec::new(SceneKind::parse(scene)?, self.depth_m);
        spec.pattern = PatternKind::parse(&self.pattern)?;
        spec.bubbles = BubblePreset::parse(&self.bubbles)?;
        spec.bubble_amount = self.bubble_amount;
        if let Some(ms) = self.exposure_ms {
            spec.exposure_ms = ms;
        }
        spec.seed = self.seed;
        spec.supersample = self.supersample;
        Ok((rig, spec))
    }
}
