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
    /// Time the learned matching path (features, cost volumes, WTA) on random weights.
    Bench(commands::bench::Args),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Info(args) => commands::info::run(args),
        Command::Bench(args) => commands::bench::run(args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
