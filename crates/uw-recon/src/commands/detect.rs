//! `uw-recon detect`: find the inner corners of a checkerboard in an image.

use anyhow::{Context, bail};
use std::path::PathBuf;
use uw_core::calib::checkerboard::{DetectOptions, detect_checkerboard};

/// Arguments of `uw-recon detect`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Image file (PNG, 8 or 16 bit, grey or colour; colour is converted to grey).
    pub image: PathBuf,
    /// Inner corners per row and column, `COLSxROWS` (squares minus one), e.g. `9x6`.
    #[arg(long, value_parser = super::parse_board)]
    pub board: (usize, usize),
    /// Print as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let img = uw_pipeline::load::read_image(&args.image)
        .with_context(|| format!("cannot read image {}", args.image.display()))?
        .into_luma8();
    let (cols, rows) = args.board;
    match detect_checkerboard(&img, args.board, &DetectOptions::default()) {
        Ok(c) => {
            if args.json {
                let pts: Vec<[f64; 2]> = c.points.iter().map(|p| [p.x, p.y]).collect();
                let out = serde_json::json!({
                    "image": args.image.display().to_string(),
                    "board": [cols, rows],
                    "found": true,
                    "corners_px": pts,
                });
                println!("{}", serde_json::to_string_pretty(&out)?);
            } else {
                println!(
                    "{}: {cols}x{rows} board found; corners (col row x_px y_px, pixel centre (0,0)):",
                    args.image.display()
                );
                for r in 0..rows {
                    for col in 0..cols {
                        let p = c.at(col, r);
                        println!("{col} {r} {:.4} {:.4}", p.x, p.y);
                    }
                }
            }
            Ok(())
        }
        Err(reason) => {
            if args.json {
                let out = serde_json::json!({
                    "image": args.image.display().to_string(),
                    "board": [cols, rows],
                    "found": false,
                    "reason": reason.to_string(),
                });
                println!("{}", serde_json::to_string_pretty(&out)?);
            }
            bail!("{}: {reason}", args.image.display())
        }
    }
}
