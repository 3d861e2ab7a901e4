//! `uw-recon`: the uw command line.
//!
//! # Room
//!
//! The top of the stack: one module per subcommand in `commands/`, plots (`uw_core::plot`), and the
//! ingest server (`server`, `uw-recon serve`). Every subcommand that reconstructs builds a `uw_pipeline::Pipeline`;
//! none keeps its own copy of a stage. Its end-to-end tests are in the workspace's `tests/cli/`.

mod commands;
mod server;
// The plotting library lives in uw-core, where the write stage and the scoring pictures draw
// with it too.
use uw_core::plot;

use clap::{Parser, Subcommand};

/// Underwater active stereo: calibration, refraction analysis, simulation and reconstruction.
#[derive(Debug, Parser)]
#[command(name = "uw-recon", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// The main job on a built-in default: analysis, calibration, rectification and reconstruction of a simulated rig and scene.
    Demo(commands::demo::Args),
    /// Print version and build information.
    Info(commands::info::Args),
    /// Find the inner corners of a checkerboard in an image.
    Detect(commands::detect::Args),
    /// Calibrate a stereo rig from checkerboard image pairs (left_*.png / right_*.png).
    Calibrate(commands::calibrate::Args),
    /// Rig file utilities (import an OpenCV calibration).
    Rig(commands::rig::Args),
    /// Refraction analysis: error of the depth-dependent central approximation.
    Refraction(commands::refraction::Args),
    /// Render synthetic data (calibration sets) through the exact refractive model.
    Synth(commands::synth::Args),
    /// Rectify a raw stereo pair with the rig's calibration for a working depth.
    Rectify(commands::rectify::Args),
    /// Time the learned matching path (features, cost volumes, WTA) on random weights.
    Bench(commands::bench::Args),
    /// Reconstruct a raw stereo pair (or a synth scene folder, scored) into a cloud and textured mesh.
    Reconstruct(commands::reconstruct::Args),
    /// Segment the target of an image with the U-Net (scored against a synth scene's mask with --scene-dir).
    Segment(commands::segment::SegmentArgs),
    /// Remove the pattern and bubbles from an image with the restoration CNN (scored against a synth scene's clean texture).
    Restore(commands::segment::RestoreArgs),
    /// The paper's experiment matrix on the simulator, every matcher: CSV, summary and plots.
    Suite(commands::suite::Args),
    /// Reconstruct every pair of a recording (MCAP or PNG folder) into an MCAP recording.
    Process(commands::process::Args),
    /// The ingest server: frame pairs over HTTP (or a replayed recording) into rolling MCAP recordings and a live view.
    Serve(commands::serve::Args),
    /// Draw one frame of a result recording: rectified image, disparity and point cloud.
    View(commands::view::Args),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(args) => commands::demo::run(args),
        Command::Info(args) => commands::info::run(args),
        Command::Detect(args) => commands::detect::run(args),
        Command::Calibrate(args) => commands::calibrate::run(args),
        Command::Rig(args) => commands::rig::run(args),
        Command::Refraction(args) => commands::refraction::run(args),
        Command::Synth(args) => commands::synth::run(args),
        Command::Rectify(args) => commands::rectify::run(args),
        Command::Bench(args) => commands::bench::run(args),
        Command::Reconstruct(args) => commands::reconstruct::run(args),
        Command::Segment(args) => commands::segment::run_segment(args),
        Command::Restore(args) => commands::segment::run_restore(args),
        Command::Suite(args) => commands::suite::run(args),
        Command::Process(args) => commands::process::run(args),
        Command::Serve(args) => commands::serve::run(args),
        Command::View(args) => commands::view::run(args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The same intent through every subcommand that reconstructs gives the same
    /// `uw_pipeline::Config` (the flags are one struct; the Python side checks its own path
    /// against `--print-config` in tests/python/test_config.py).
    #[test]
    fn every_reconstructing_subcommand_makes_the_same_config() {
        let flags = [
            "--preset",
            "fast",
            "--matcher",
            "semi-dense",
            "--mask",
            "unet",
            "--texture",
            "raw",
            "--depth-range-m",
            "0.4:0.9",
            "--exact",
            "--match-on",
            "erased",
        ];
        let parse = |head: &[&str]| {
            let argv: Vec<&str> =
                ["uw-recon"].iter().chain(head).chain(flags.iter()).copied().collect();
            match Cli::try_parse_from(argv).unwrap().command {
                Command::Reconstruct(a) => a.pipeline.config().unwrap(),
                Command::Process(a) => a.pipeline.config().unwrap(),
                Command::Serve(a) => a.pipeline.config().unwrap(),
                _ => unreachable!(),
            }
        };
        let r = parse(&["reconstruct", "--scene-dir", "s", "--out", "o"]);
        let p = parse(&["process", "in.mcap", "--out", "o.mcap"]);
        let s = parse(&["serve", "--out", "o", "--rig", "r.json"]);
        assert_eq!(r, p);
        assert_eq!(r, s);
        assert_eq!(r.matcher.name, "semi-dense");
        assert!(r.erase.enabled);
        assert_eq!(r.masks.source, uw_pipeline::MaskSource::Unet);
    }
}
