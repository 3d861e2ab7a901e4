//! `uw-recon info`: version and build information.

/// Arguments of `uw-recon info`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Print as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let info = serde_json::json!({
        "name": "uw-recon",
        "version": env!("CARGO_PKG_VERSION"),
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&info)?);
    } else {
        println!("uw-recon {}", env!("CARGO_PKG_VERSION"));
    }
    Ok(())
}
