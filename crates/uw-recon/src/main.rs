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
    /// Rectify a raw stereo pair with the rig's calibration for a working depth.
    Rectify(commands::rectify::Args),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Info(args) => commands::info::run(args),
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
