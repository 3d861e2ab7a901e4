//! Vertical disparity left by rectifying with a central calibration under water.
//!
//! For each built-in rig (`housing`, `tank`), fits the central approximation at a calibration
//! depth (`uw_core::analysis`, default 0.6 m), rectifies with it, and measures the vertical
//! disparity of true correspondences (exact refraction) over a 33x27 left-image grid at depths
//! 0.3..1.3 m. Usage: `cargo run --release -p uw-core --example vertical_disparity [calib_depth_m]`.

use uw_core::analysis::{AnalysisOptions, analyze};
use uw_core::presets::{BUILTIN_RIGS, builtin_rig};
use uw_core::rectify::{RectifyOptions, vertical_disparity_vs_depth};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let calib_depth_m: f64 = std::env::args().nth(1).map(|s| s.parse()).transpose()?.unwrap_or(0.6);
    let depths: Vec<f64> = (3..=13).map(|i| i as f64 / 10.0).collect();
    for name in BUILTIN_RIGS {
        let phys = builtin_rig(name)?.physical.expect("built-in rigs have a physical description");
        let opts = AnalysisOptions {
            calib_depth_m,
            range_m: (calib_depth_m, calib_depth_m),
            ..Default::default()
        };
        let approx = analyze(&phys, &opts)?.calibration;
        let rows = vertical_disparity_vs_depth(
            &phys,
            &approx,
            &RectifyOptions::default(),
            &depths,
            (33, 27),
        )?;
        println!(
            "rig {name}: calibration at {calib_depth_m} m (fit RMS {:.3} px)",
            approx.rms_px.unwrap_or(f64::NAN)
        );
        println!("  depth_m  points  vdisp_rms_px  vdisp_max_px");
        for r in &rows {
            println!("  {:7.2}  {:6}  {:12.4}  {:12.4}", r.depth_m, r.points, r.rms_px, r.max_px);
        }
    }
    Ok(())
}
