//! `uw-recon`: the uw command line.

mod commands;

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
    /// Print version and build information.
    Info(commands::info::Args),
    /// Refraction analysis: error of the depth-dependent central approximation.
    Refraction(commands::refraction::Args),
    /// Render synthetic data (calibration sets) through the exact refractive model.
    Synth(commands::synth::Args),
    /// Rectify a raw stereo pair with the rig's calibration for a working depth.
    Rectify(commands::rectify::Args),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Info(args) => commands::info::run(args),
        Command::Refraction(args) => commands::refraction::run(args),
        Command::Synth(args) => commands::synth::run(args),
        Command::Rectify(args) => commands::rectify::run(args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
