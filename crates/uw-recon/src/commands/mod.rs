//! One module per subcommand.

pub mod bench;
pub mod calibrate;
pub mod demo;
pub mod detect;
pub mod info;
pub mod look;
pub mod nets;
pub mod process;
pub mod reconstruct;
pub mod rectify;
pub mod refraction;
pub mod rig;
pub mod segment;
pub mod sequence;
pub mod serve;
pub mod suite;
pub mod synth;
pub mod view;

/// Parses a `--board COLSxROWS` value (inner corners, at least 2x2) for clap.
pub fn parse_board(s: &str) -> Result<(usize, usize), String> {
    let (c, r) = uw_core::calib::board::Checkerboard::parse_size(s).map_err(|e| e.to_string())?;
    if c < 2 || r < 2 {
        return Err(format!("`{s}`: need at least 2x2 inner corners"));
    }
    Ok((c as usize, r as usize))
}
