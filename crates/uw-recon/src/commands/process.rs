//! `uw-recon process`: reconstruct every pair of a recording offline.
//!
//! `uw-recon process seq.mcap --out result.mcap [--matcher sgm] [--json]` reads an MCAP
//! recording (or a folder of `left_NNN.png` / `right_NNN.png` pairs), pairs the cameras by time,
//! reconstructs each pair through the shared pipeline with the reading, reconstruction and
//! writing stages overlapped across frames (`uw_capture::process`), scores pairs that carry
//! ground truth, and writes the results as an MCAP recording with Foxglove schemas
//! (`uw_capture::sink`). Progress goes to stderr. The summary (stdout, `--json` for JSON) has
//! `frames_read`, `pairs`, `processed`, `failed` (with `failures`: index and reason),
//! `pairs_per_second`, `rmse_mm` (mean over the pairs with truth), the pairing counts with
//! reasons and the mean seconds per stage.

use anyhow::{Context, Result, bail};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Instant;
use uw_capture::pairing::PairingOptions;
use uw_capture::{FolderSource, McapSink, ProcessOptions, SinkOptions, SourceOptions, process};

/// Arguments of `uw-recon process`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Input: an MCAP recording, or a folder of left_NNN.png / right_NNN.png pairs.
    pub input: PathBuf,
    /// Output recording (.mcap).
    #[arg(long)]
    pub out: PathBuf,
    /// Also write every pair in `reconstruct`'s folder layout under this folder.
    #[arg(long)]
    pub folders: Option<PathBuf>,
    /// Rig file (default: the recording's rig.json attachment or its calibration messages).
    #[arg(long)]
    pub rig: Option<PathBuf>,
    /// Largest left/right stamp difference paired, milliseconds.
    #[arg(long, default_value_t = 10.0)]
    pub tolerance_ms: f64,
    /// Topic of the left images (default: the image topic with `left` in its name).
    #[arg(long)]
    pub left_topic: Option<String>,
    /// Topic of the right images.
    #[arg(long)]
    pub right_topic: Option<String>,
    /// First pair index processed.
    #[arg(long, default_value_t = 0)]
    pub first_pair: u64,
    /// Pairs processed (default: all).
    #[arg(long)]
    pub max_pairs: Option<u64>,
    /// Do not score against the recording's ground truth.
    #[arg(long)]
    pub no_score: bool,
    /// Frames per second of a folder input (frame NNN is stamped NNN / fps).
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
    /// The recorded mesh keeps every n-th pixel (1: the full mesh).
    #[arg(long, default_value_t = 2)]
    pub mesh_step: u32,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// The pipeline: --preset, --config FILE.toml, --print-config and the stage flags (masks:
    /// the mask frames that come with the pairs are used; --mask unet|none overrides).
    #[command(flatten)]
    pub pipeline: super::nets::PipelineArgs,
}

/// Runs the subcommand.
pub fn run(a: Args) -> Result<()> {
    let config = a.pipeline.config()?;
    if a.pipeline.print(&config, a.json)? {
        return Ok(());
    }
    if !a.input.exists() {
        bail!(
            "{}: no such file or folder; give an MCAP recording or a folder of left_NNN.png / right_NNN.png pairs",
            a.input.display()
        );
    }
    if !(a.tolerance_ms.is_finite() && a.tolerance_ms >= 0.0) {
        bail!("--tolerance-ms must be a number >= 0, got {}", a.tolerance_ms);
    }
    let rig = a
        .rig
        .as_ref()
        .map(|p| uw_core::Rig::load(p).with_context(|| format!("--rig {}", p.display())))
        .transpose()?;
    if let Some(p) = a.pipeline.mask_file() {
        bail!(
            "--mask {}: a mask file is for one pair (uw-recon reconstruct); use auto, unet, truth \
             or none",
            p.display()
        );
    }
    let pipeline = config.build()?;
    let opts = ProcessOptions {
        pipeline,
        pairing: PairingOptions {
            tolerance_ns: (a.tolerance_ms * 1e6).round() as u64,
            ..Default::default()
        },
        source: SourceOptions {
            left_topic: a.left_topic.clone(),
            right_topic: a.right_topic.clone(),
            ..Default::default()
        },
        sink: SinkOptions { mesh_step: a.mesh_step.max(1), ..Default::default() },
        rig,
        score: !a.no_score,
        first_pair: a.first_pair,
        max_pairs: a.max_pairs,
        folder_out: a.folders.clone(),
        ..Default::default()
    };
    let t0 = Instant::now();
    let tty = std::io::stderr().is_terminal();
    let mut last_line = Instant::now();
    let mut progress = |p: &uw_capture::ProcessProgress, rec: Option<&uw_capture::FrameRecord>| {
        let rate = p.done as f64 / p.elapsed_s.max(1e-9);
        let err = rec
            .and_then(|r| r.error.as_deref().map(|e| format!(" (pair {} failed: {e})", r.index)))
            .unwrap_or_default();
        if let Some(n) = &p.notice {
            if tty {
                eprint!("\r\x1b[2K");
            }
            eprintln!("{n}");
        }
        if tty {
            eprint!(
                "\r\x1b[2K[{:>5} pairs] {:>2} failed  {rate:.2} pairs/s  {:.1} s{err}",
                p.done, p.failed, p.elapsed_s
            );
            if !err.is_empty() {
                eprintln!();
            }
        } else if !err.is_empty() || last_line.elapsed().as_secs_f64() > 5.0 {
            eprintln!(
                "[{} pairs] {} failed  {rate:.2} pairs/s  {:.1} s{err}",
                p.done, p.failed, p.elapsed_s
            );
            last_line = Instant::now();
        }
    };
    let mut sink = McapSink::create(&a.out, opts.sink)
        .with_context(|| format!("--out {}", a.out.display()))?;
    let summary = if a.input.is_dir() {
        let src = FolderSource::open(&a.input, a.fps)?;
        process(src, |_| None, Some(&mut sink), &opts, &mut progress)
    } else {
        let src = uw_capture::McapSource::open(&a.input, opts.source.clone())?;
        process(
            src,
            |s| s.reader().damage().map(|d| d.to_string()),
            Some(&mut sink),
            &opts,
            &mut progress,
        )
    }
    .with_context(|| format!("processing {}", a.input.display()))?;
    sink.finish().with_context(|| format!("--out {}", a.out.display()))?;
    if tty {
        eprintln!();
    }
    if let Some(d) = &summary.damage {
        if summary.frames_read == 0 {
            bail!("{d}; no frame could be read: is this an MCAP recording?");
        }
        eprintln!("warning: {d}");
    }
    for s in summary.skipped_examples.iter().take(5) {
        eprintln!("warning: skipped {s}");
    }
    let mut json = summary.to_json();
    json["input"] = serde_json::json!(a.input);
    json["total_seconds"] = serde_json::json!(t0.elapsed().as_secs_f64());
    if a.json {
        println!("{}", serde_json::to_string_pretty(&json)?);
    } else {
        let p = &summary.pairing;
        println!(
            "{} frames read, {} pairs ({} unpaired frames), {} processed, {} failed in {:.1} s: {:.2} pairs/s -> {}",
            summary.frames_read,
            p.pairs,
            p.unpaired_total(),
            summary.processed(),
            summary.failed(),
            summary.seconds,
            json["pairs_per_second"].as_f64().unwrap_or(0.0),
            a.out.display()
        );
        if let Some(r) = json["rmse_mm"].as_f64() {
            println!("shape RMSE {r:.3} mm (mean of {} scored pairs)", json["scored_pairs"]);
        }
        for ((side, reason), n) in &p.unpaired {
            println!("  unpaired {side} frames ({reason}): {n}");
        }
    }
    if let Some(why) = &summary.stopped {
        bail!("{why}");
    }
    if summary.processed() == 0 && summary.selected > 0 {
        bail!(
            "no pair could be reconstructed ({} failed); see the failures above",
            summary.failed()
        );
    }
    Ok(())
}
