//! `uw-recon synth sequence`: a fish swimming through the view (`uw_sim::sequence`), written as
//! an MCAP recording of two free-running cameras, with per-frame ground truth.
//!
//! `uw-recon synth sequence --scene fish --frames 360 --fps 30 --size 640x480 --out seq.mcap`
//!
//! The topics are those of `uw_capture::record_sequence`.

use anyhow::{Context, Result};
use std::path::PathBuf;
use uw_sim::scene::parse_size;
use uw_sim::sequence::SequenceSpec;

/// Arguments of `uw-recon synth sequence`.
#[derive(Debug, clap::Args)]
pub struct SequenceArgs {
    /// Target (only `fish` swims).
    #[arg(long, default_value = "fish")]
    pub scene: String,
    /// Frames.
    #[arg(long, default_value_t = 360)]
    pub frames: usize,
    /// Frames per second.
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
    /// Image size WIDTHxHEIGHT.
    #[arg(long, default_value = "640x480")]
    pub size: String,
    /// Where the fish swims, how it is lit, the rig and the seed.
    #[command(flatten)]
    pub look: super::look::LookArgs,
    /// Standard deviation of each camera's timestamp error, milliseconds.
    #[arg(long, default_value_t = 1.0)]
    pub jitter_ms: f64,
    /// Probability that one camera drops a frame.
    #[arg(long, default_value_t = 0.02)]
    pub drop_probability: f64,
    /// Output recording (.mcap).
    #[arg(long)]
    pub out: PathBuf,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `synth sequence`.
pub fn run(a: SequenceArgs) -> Result<()> {
    let (rig, mut scene) = a.look.build(&a.scene)?;
    scene.size = Some(parse_size(&a.size)?);
    // The sequence places its own rising bubbles frame by frame (`SequenceSpec::bubbles`).
    let bubbles = std::mem::replace(&mut scene.bubbles, uw_sim::scene::BubblePreset::None);
    let mut spec = SequenceSpec::fish(scene, a.frames);
    spec.fps = a.fps;
    spec.bubbles = bubbles;
    spec.jitter_s = a.jitter_ms * 1e-3;
    spec.drop_probability = a.drop_probability;
    let t0 = std::time::Instant::now();
    let quiet = a.json;
    let s = uw_capture::record_sequence::write_sequence(&spec, &rig, &a.out, &mut |i| {
        if !quiet {
            eprint!("\rrendered {i}/{} frames ({:.1} s)", a.frames, t0.elapsed().as_secs_f64());
        }
    })
    .with_context(|| format!("--out {}", a.out.display()))?;
    if !quiet {
        eprintln!();
    }
    let summary = serde_json::json!({
        "out": s.path,
        "frames": s.frames,
        "fps": a.fps,
        "image_size": a.size,
        "dropped_left": s.dropped_left,
        "dropped_right": s.dropped_right,
        "messages": s.messages,
        "bytes": s.bytes,
        "render_seconds": s.render_seconds,
        "seconds": s.seconds,
    });
    if a.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        println!(
            "wrote {} frames ({} left and {} right dropped) to {} ({:.1} MB) in {:.1} s",
            s.frames,
            s.dropped_left,
            s.dropped_right,
            s.path.display(),
            s.bytes as f64 / 1e6,
            s.seconds
        );
    }
    Ok(())
}
