//! What the refine stage costs beside the match stage it follows (issue 19's goal: SGM +
//! refinement within 1.3x SGM's match time at 640x480 on 2 cores): the pipeline's own stage
//! times (`match`, `refine`), measured in the same process on the same renders.
//!
//! For each scene (fish 0.6 m and head 0.8 m, without bubbles and under `much-near`, the true
//! mask given as the default pipeline's masks would be) the pipeline runs `--repeat` times; the
//! medians of each stage's seconds and their ratio `(match + refine) / match` are printed, and
//! their overall median. The refined disparities' digest is printed too, so that a faster
//! version can be checked to give the same result.
//!
//! With `--sweep`, the same scenes also run `--matcher sweep` (issue 19's goal: within 1 s at
//! 640x480 on 2 cores) and its match stage's median is printed beside SGM's, with the ratio.
//!
//! `cargo run --release -p uw-pipeline --example refine_cost -- [WIDTH] [--repeat N] [--sweep]`
//! (default 640 px wide, 480 high, 7 repeats).

use uw_pipeline::{Pipeline, ReconstructOptions, StereoInput};
use uw_sim::scene::{BubblePreset, PatternKind, SceneKind, SceneSpec, render_scene};

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let width: u32 = args.get(1).filter(|a| !a.starts_with("--")).map_or(Ok(640), |s| s.parse())?;
    let repeat: usize = args
        .iter()
        .position(|a| a == "--repeat")
        .and_then(|i| args.get(i + 1))
        .map_or(Ok(7), |s| s.parse())?;
    let sweep = args.iter().any(|a| a == "--sweep");
    let rig = uw_core::presets::builtin_rig("housing")?;
    let threads = std::thread::available_parallelism().map_or(1, usize::from);
    println!("{width}x{}, {repeat} repeats, {threads} cores", width * 3 / 4);
    println!(
        "{:<28} {:>9} {:>9} {:>7} {:>9} {:>18}",
        "scene", "match s", "refine s", "ratio", "refined", "disparity digest"
    );
    let mut ratios = Vec::new();
    for (name, kind, depth, bubbles, seed) in [
        ("fish-0.6m-none", SceneKind::Fish, 0.6, BubblePreset::None, 10100),
        ("fish-0.6m-much-near", SceneKind::Fish, 0.6, BubblePreset::MuchNear, 10101),
        ("head-0.8m-none", SceneKind::Head, 0.8, BubblePreset::None, 10102),
        ("head-0.8m-much-near", SceneKind::Head, 0.8, BubblePreset::MuchNear, 10103),
    ] {
        let mut spec = SceneSpec::new(kind, depth);
        spec.pattern = PatternKind::Wave;
        spec.bubbles = bubbles;
        spec.size = Some((width, width * 3 / 4));
        spec.seed = seed;
        let r = render_scene(&rig, &spec)?;
        let input = StereoInput {
            left: r.left.clone(),
            right: r.right.clone(),
            left_mask: Some(r.mask.clone()),
            right_mask: None,
        };
        let pipe = Pipeline::new(ReconstructOptions {
            working_depth_m: Some(depth),
            mesh: false,
            ..Default::default()
        });
        let (mut m, mut f) = (Vec::new(), Vec::new());
        let mut last = None;
        for _ in 0..repeat {
            let rec = pipe.reconstruct(&r.rig, &input, &mut |_, _| {})?;
            let t = |k: &str| rec.timings.iter().find(|(s, _)| s == k).map_or(0.0, |x| x.1);
            m.push(t("match"));
            f.push(t("refine"));
            last = Some(rec);
        }
        let rec = last.expect("at least one repeat");
        let (mm, fm) = (median(&mut m), median(&mut f));
        if sweep {
            let pipe = pipe.clone().with_estimator(uw_pipeline::estimate::by_name("sweep")?);
            let mut s = Vec::new();
            for _ in 0..repeat {
                let rec = pipe.reconstruct(&r.rig, &input, &mut |_, _| {})?;
                s.push(rec.timings.iter().find(|(k, _)| k == "match").map_or(0.0, |x| x.1));
            }
            let sm = median(&mut s);
            println!("{name:<28} sweep match {sm:.4} s, {:.1}x SGM's", sm / mm);
        }
        let ratio = (mm + fm) / mm;
        ratios.push(ratio);
        println!(
            "{name:<28} {mm:>9.4} {fm:>9.4} {ratio:>7.2} {:>9} {:>18}",
            rec.refine.map_or(0, |s| s.refined),
            uw_core::digest::f32_digest_hex(rec.disparity.disparity.as_raw())
        );
    }
    println!("median ratio (match + refine) / match: {:.2}", median(&mut ratios));
    Ok(())
}
