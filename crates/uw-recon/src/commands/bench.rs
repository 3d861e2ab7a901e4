//! `uw-recon bench`: times the learned matching path end to end on random weights: features of
//! the left and right image, cost volume in both directions (read back, as SGM needs it),
//! winner-take-all in both directions (`uw_gpu::CostVolume::wta`). On `wgpu` the volumes are
//! computed on the device (features are read back between the stages so that each stage is
//! timed on its own); on `ort` and `cpu` the volumes run on the CPU reference.

use std::time::Instant;

use anyhow::Context;
use uw_gpu::{
    Backend, BackendOptions, CostVolumeSpec, Direction, DisparityRange, FeatureExtractor, Matcher,
    StereoNet, Tensor, Wta,
};

/// Arguments of `uw-recon bench`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Inference backend: auto, wgpu, ort or cpu.
    #[arg(long, default_value = "auto")]
    pub backend: String,
    /// Image size `WIDTHxHEIGHT`.
    #[arg(long, default_value = "640x480")]
    pub size: String,
    /// Number of disparities searched (0..N).
    #[arg(long, default_value_t = 128)]
    pub disparities: usize,
    /// Matcher: mc-cnn-fast, ms-cnn-lin or ms-cnn-fcn.
    #[arg(long, default_value = "mc-cnn-fast")]
    pub net: String,
    /// CPU threads for ONNX Runtime (0: its default, all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Seed of the random weights and images.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print as JSON.
    #[arg(long)]
    pub json: bool,
}

fn parse_size(s: &str) -> anyhow::Result<(usize, usize)> {
    let (w, h) = s
        .split_once('x')
        .with_context(|| format!("--size {s}: expected WIDTHxHEIGHT, e.g. 640x480"))?;
    let (w, h): (usize, usize) =
        (w.parse().context("--size width")?, h.parse().context("--size height")?);
    anyhow::ensure!(w >= 8 && h >= 8, "--size {s}: at least 8x8");
    Ok((w, h))
}

/// A random textured left image and the right image seeing it `shift` pixels to the left
/// (left pixel `x` is right pixel `x - shift`), as `[1, 1, h, w]` tensors.
fn stereo_pair(w: usize, h: usize, shift: usize, seed: u64) -> (Tensor, Tensor) {
    let mut rng = uw_core::rng::Rng::new(seed);
    let ww = w + shift;
    let scene: Vec<f32> = (0..ww * h).map(|_| rng.uniform() as f32).collect();
    let left = Tensor::from_chw(1, h, w, |_, y, x| scene[y * ww + x]);
    let right = Tensor::from_chw(1, h, w, |_, y, x| scene[y * ww + x + shift]);
    (left, right)
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let backend: Backend = args.backend.parse()?;
    let kind: Matcher = args.net.parse()?;
    let (w, h) = parse_size(&args.size)?;
    anyhow::ensure!(args.disparities >= 1, "--disparities must be at least 1");
    let shift = (args.disparities / 3).min(w / 2);
    let (left, right) = stereo_pair(w, h, shift, args.seed);
    let net = StereoNet::random(kind, args.seed);
    let flops = net.features.conv_flops(h, w);

    let mut stages: Vec<(&str, f64)> = Vec::new();
    let time = |name: &'static str, stages: &mut Vec<(&str, f64)>, t: Instant| {
        stages.push((name, t.elapsed().as_secs_f64()))
    };
    let t = Instant::now();
    let opts = BackendOptions { ort_threads: args.threads, ..Default::default() };
    let mut ex = FeatureExtractor::with_options(net.features.clone(), backend, &opts)?;
    let setup = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let fl = ex.extract(&left)?;
    time("features_left", &mut stages, t);
    let t = Instant::now();
    let fr = ex.extract(&right)?;
    time("features_right", &mut stages, t);
    let spec = |direction| CostVolumeSpec {
        similarity: net.similarity.clone(),
        range: DisparityRange::zero_to(args.disparities),
        direction,
    };
    let t = Instant::now();
    let vl = ex.cost_volume(&fl, &fr, &spec(Direction::LeftToRight))?;
    time("cost_volume_left", &mut stages, t);
    let t = Instant::now();
    let vr = ex.cost_volume(&fl, &fr, &spec(Direction::RightToLeft))?;
    time("cost_volume_right", &mut stages, t);
    let t = Instant::now();
    let dl = vl.wta();
    let dr = vr.wta();
    time("wta", &mut stages, t);
    let total: f64 = stages.iter().map(|(_, s)| s).sum();
    // Sanity, not accuracy: random weights still match a pure shift of random texture mostly.
    let inside = |d: &Wta, lo: usize, hi: usize| {
        let mut n = (0, 0);
        for y in 0..h {
            for x in lo..hi {
                n.1 += 1;
                n.0 += usize::from((d.disparity[y * w + x] - shift as f32).abs() <= 0.5);
            }
        }
        n.0 as f64 / n.1.max(1) as f64
    };
    let frac_left = inside(&dl, args.disparities.min(w), w);
    let frac_right = inside(&dr, 0, w.saturating_sub(args.disparities));
    let feature_s = stages[0].1 + stages[1].1;

    let report = serde_json::json!({
        "net": kind.name(),
        "backend": ex.backend().name(),
        "width": w,
        "height": h,
        "disparities": args.disparities,
        "threads": args.threads,
        "setup_seconds": setup,
        "stages": stages.iter().map(|(n, s)| (n.to_string(), serde_json::json!(s))).collect::<serde_json::Map<_, _>>(),
        "total_seconds": total,
        "feature_gflops_per_s": 2.0 * flops / feature_s / 1e9,
        "true_shift_px": shift,
        "fraction_at_true_shift": { "left": frac_left, "right": frac_right },
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "{} on {} at {w}x{h}, {} disparities (setup {setup:.3} s)",
            kind.name(),
            ex.backend().name(),
            args.disparities
        );
        for (n, s) in &stages {
            println!("  {n:<20} {s:>9.4} s");
        }
        println!("  {:<20} {total:>9.4} s", "total");
        println!(
            "  features: {:.1} GFLOP/s; WTA at the true shift: {:.1}% / {:.1}%",
            2.0 * flops / feature_s / 1e9,
            100.0 * frac_left,
            100.0 * frac_right
        );
    }
    Ok(())
}
