//! Where the precision goes (issue 19's error budget): the same rendered scenes reconstructed
//! with the true disparity (the floor of triangulation, meshing and trimming), with the truth
//! rounded to whole pixels, with the true vertical offset used in exact triangulation, and with
//! each matcher; every row scored by the same code (`uw_eval::score`: trimmed point-to-surface
//! RMSE before ICP, RMSE after ICP, disparity EPE and bad-2 inside the true mask, density).
//! Also the sub-pixel estimator's peak-locking: the histogram of the estimated disparities'
//! fractional parts (flat for an unbiased estimator) and the EPE on smooth pixels.
//!
//! ```sh
//! cargo run --release -p uw-eval --example error_budget -- [--size 640x480] [--json out.json]
//! ```

use std::sync::Arc;

use anyhow::Result;
use image::GrayImage;
use nalgebra::Vector2;
use uw_core::pfm::FloatImage;
use uw_core::rectify::Side;
use uw_core::stereo::DisparityResult;
use uw_eval::{GroundTruth, Scores, score};
use uw_pipeline::estimate::{DisparityEstimator, MatchPair};
use uw_pipeline::{Config, MaskSource, Pipeline, Reconstruction, StereoInput};
use uw_sim::scene::{BubblePreset, SceneKind, SceneRender, SceneSpec, render_scene};

/// The true disparity as a matcher (inside the pair's mask), optionally rounded.
#[derive(Debug)]
struct Truth {
    disparity: FloatImage,
    rounded: bool,
}

impl DisparityEstimator for Truth {
    fn name(&self) -> &str {
        if self.rounded { "truth-rounded" } else { "truth" }
    }
    fn estimate(&self, pair: &MatchPair<'_>) -> uw_pipeline::Result<DisparityResult> {
        let (w, h) = pair.left.dimensions();
        let mut d = FloatImage::from_pixel(w, h, image::Luma([f32::INFINITY]));
        let mut c = FloatImage::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let inside = pair.mask.is_none_or(|m| m.get_pixel(x, y).0[0] != 0);
                let t = self.disparity.get_pixel(x, y).0[0];
                if inside && t.is_finite() {
                    d.put_pixel(x, y, image::Luma([if self.rounded { t.round() } else { t }]));
                    c.put_pixel(x, y, image::Luma([1.0]));
                }
            }
        }
        Ok(DisparityResult { disparity: d, confidence: c, vertical: None })
    }
}

/// A row of the budget: its name, the configuration, and the matcher replacing the configured
/// one (the truth, a tuned SGM), if any.
type Variant = (&'static str, Config, Option<Arc<dyn DisparityEstimator>>);

struct Case {
    name: &'static str,
    render: SceneRender,
}

fn render(
    seed: u64,
    name: &'static str,
    kind: SceneKind,
    depth: f64,
    bubbles: BubblePreset,
    size: (u32, u32),
) -> Result<Case> {
    let rig = uw_core::presets::rig_from_name_or_path("housing")?;
    let mut spec = SceneSpec::new(kind, depth);
    spec.bubbles = bubbles;
    spec.seed = seed;
    spec.size = Some(size);
    Ok(Case { name, render: render_scene(&rig, &spec)? })
}

fn input(r: &SceneRender) -> StereoInput {
    StereoInput {
        left: r.left.clone(),
        right: r.right.clone(),
        left_mask: Some(r.mask.clone()),
        right_mask: Some(r.mask_right.clone()),
    }
}

fn truth(r: &SceneRender, depth: f64) -> GroundTruth {
    GroundTruth { disparity: r.disparity.clone(), mesh: Some(r.mesh.clone()), depth_m: Some(depth) }
}

/// The pipeline of a config, with its estimator replaced when `estimator` is given.
fn pipeline(cfg: &Config, estimator: Option<Arc<dyn DisparityEstimator>>) -> Result<Pipeline> {
    let mut p = cfg.build()?;
    if let Some(e) = estimator {
        p = p.with_estimator(e);
    }
    Ok(p)
}

/// The sweep with the parameters of `UW_BUDGET_SWEEP` (`min_score=0.7,consistency_px=2`:
/// experiments, on validation seeds); `None` (the default sweep) without it.
fn sweep_from_env() -> Option<Arc<dyn DisparityEstimator>> {
    let spec = std::env::var("UW_BUDGET_SWEEP").ok()?;
    let mut params = uw_core::stereo::sweep::SweepParams::default();
    for kv in spec.split(',').filter(|s| !s.is_empty()) {
        let (k, v) = kv.split_once('=').expect("KEY=VALUE");
        match k {
            "min_score" => params.min_score = v.parse().expect("a number"),
            "consistency_px" => params.consistency_px = v.parse().expect("a number"),
            "window_radius" => params.window_radius = v.parse().expect("an integer"),
            "step_px" => params.step_px = v.parse().expect("a number"),
            _ => panic!("unknown sweep setting {k:?}"),
        }
    }
    Some(Arc::new(uw_pipeline::Sweep { params, ..Default::default() }))
}

/// `cfg` with the refine stage on (and another matcher), its parameters from `UW_BUDGET_REFINE`
/// (`radius=6,iterations=8`: experiments).
fn with_refine(cfg: &Config, matcher: Option<&str>) -> Config {
    let mut c = cfg.clone();
    c.refine.enabled = true;
    if let Ok(spec) = std::env::var("UW_BUDGET_REFINE") {
        for kv in spec.split(',').filter(|s| !s.is_empty()) {
            let (k, v) = kv.split_once('=').expect("KEY=VALUE");
            let v: serde_json::Value = serde_json::from_str(v).expect("a JSON value");
            c.set(&format!("refine.{k}"), &v).expect("a refine setting");
        }
    }
    if let Some(m) = matcher {
        c.matcher.name = m.into();
    }
    c
}

#[derive(Debug, serde::Serialize)]
struct Row {
    case: String,
    variant: String,
    #[serde(flatten)]
    scores: Scores,
    smooth_epe_px: f64,
    /// Estimated disparities' fractional parts in 10 bins: max / min count.
    frac_unevenness: f64,
    match_seconds: f64,
    refine_seconds: f64,
}

/// Pixels inside the true rectified mask whose 5x5 true disparity neighbourhood spans < 1 px.
fn smooth_mask(gt: &FloatImage, mask: &GrayImage) -> Vec<bool> {
    let (w, h) = gt.dimensions();
    let mut out = vec![false; (w * h) as usize];
    for y in 2..h.saturating_sub(2) {
        for x in 2..w.saturating_sub(2) {
            if mask.get_pixel(x, y).0[0] == 0 {
                continue;
            }
            let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
            for dy in 0..5 {
                for dx in 0..5 {
                    let v = gt.get_pixel(x + dx - 2, y + dy - 2).0[0];
                    lo = lo.min(v);
                    hi = hi.max(v);
                }
            }
            out[(y * w + x) as usize] = hi.is_finite() && lo.is_finite() && hi - lo < 1.0;
        }
    }
    out
}

fn row(case: &Case, variant: &str, recon: &Reconstruction, t: &GroundTruth) -> Result<Row> {
    let s = score(recon, t)?;
    let gt = t.disparity.as_ref().expect("renders have truth");
    let mask = recon.truth_mask.as_ref().expect("truth masks given");
    let smooth = smooth_mask(gt, mask);
    let d = &recon.disparity.disparity;
    let (mut sum, mut n) = (0.0f64, 0usize);
    let mut bins = [0usize; 10];
    for (i, (&e, &g)) in d.as_raw().iter().zip(gt.as_raw()).enumerate() {
        if !e.is_finite() || !g.is_finite() || mask.as_raw()[i] == 0 {
            continue;
        }
        bins[((e - e.floor()) * 10.0).clamp(0.0, 9.0) as usize] += 1;
        if smooth[i] {
            sum += (e - g).abs() as f64;
            n += 1;
        }
    }
    let (bmax, bmin) = (*bins.iter().max().unwrap_or(&0), *bins.iter().min().unwrap_or(&0));
    let stage = |name: &str| recon.timings.iter().filter(|(k, _)| k == name).map(|(_, v)| v).sum();
    Ok(Row {
        case: case.name.into(),
        variant: variant.into(),
        scores: s,
        smooth_epe_px: if n > 0 { sum / n as f64 } else { f64::NAN },
        frac_unevenness: if bmin > 0 { bmax as f64 / bmin as f64 } else { f64::INFINITY },
        match_seconds: stage("match"),
        refine_seconds: stage("refine"),
    })
}

/// Exact triangulation of the true correspondences including their vertical offset
/// (`(x - d, y + dy)` in the rectified right view): the floor without the row assumption.
fn truth_with_offset_rmse(case: &Case, t: &GroundTruth) -> Result<Option<(f64, f64)>> {
    let r = &case.render;
    let (Some(rect), Some(phys), Some(gt), Some(dy)) = (
        r.rectifier.as_ref().map(|x| &x.rect),
        r.rig.physical.as_ref(),
        r.disparity.as_ref(),
        r.vertical_offset.as_ref(),
    ) else {
        return Ok(None);
    };
    let mask = r.mask_rect.as_ref().expect("rectified mask");
    let mut pts = Vec::new();
    let (w, h) = gt.dimensions();
    for y in 0..h {
        for x in 0..w {
            let d = gt.get_pixel(x, y).0[0] as f64;
            let v = dy.get_pixel(x, y).0[0] as f64;
            if mask.get_pixel(x, y).0[0] == 0 || !d.is_finite() || !v.is_finite() {
                continue;
            }
            let (xf, yf) = (x as f64, y as f64);
            let (Some(l), Some(rr)) = (
                rect.unrectify_point(Side::Left, Vector2::new(xf, yf)),
                rect.unrectify_point(Side::Right, Vector2::new(xf - d, yf + v)),
            ) else {
                continue;
            };
            if let Some(hit) = uw_core::triangulate::triangulate_refractive(phys, l, rr) {
                pts.push(hit.point);
            }
        }
    }
    let mesh = t.mesh.as_ref().expect("renders have a mesh");
    let (after, before) = uw_eval::shape_rmse_mm(&pts, mesh)?;
    Ok(Some((before, after)))
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let get =
        |flag: &str| args.iter().position(|a| a == flag).and_then(|i| args.get(i + 1)).cloned();
    let size = match get("--size") {
        Some(s) => uw_sim::scene::parse_size(&s)?,
        None => (640, 480),
    };
    let cases: [(&'static str, SceneKind, f64, BubblePreset); 3] = [
        ("fish 0.6 m", SceneKind::Fish, 0.6, BubblePreset::None),
        ("head 0.8 m", SceneKind::Head, 0.8, BubblePreset::None),
        ("fish 0.6 m much-near", SceneKind::Fish, 0.6, BubblePreset::MuchNear),
    ];
    let mut rows = Vec::new();
    let mut offsets = Vec::new();
    let seeds: Vec<u64> = match get("--seeds") {
        Some(s) => s.split(',').map(|v| v.trim().parse()).collect::<Result<_, _>>()?,
        None => vec![11],
    };
    for (seed, (name, kind, depth, bubbles)) in
        seeds.iter().flat_map(|&s| cases.iter().map(move |c| (s, c.clone())))
    {
        eprintln!("rendering {name} (seed {seed}) ...");
        let case = render(seed, name, kind, depth, bubbles, size)?;
        let t = truth(&case.render, depth);
        let inp = input(&case.render);
        let mut base = Config::default();
        base.refine.enabled = false;
        base.triangulation = uw_pipeline::config::Triangulation::Approximate;
        base.masks.source = MaskSource::Given;
        base.texture.source = uw_pipeline::config::TextureSource::Raw;
        base.depth.working_m = Some(depth);
        base.depth.range_m = [depth - 0.25, depth + 0.3];
        let exact = {
            let mut c = base.clone();
            c.triangulation = uw_pipeline::config::Triangulation::Exact;
            c
        };
        let gt = case.render.disparity.clone().expect("truth disparity");
        let truth_est = |rounded| -> Arc<dyn DisparityEstimator> {
            Arc::new(Truth { disparity: gt.clone(), rounded })
        };
        let variants: Vec<Variant> = vec![
            ("truth, approximate", base.clone(), Some(truth_est(false))),
            ("truth, exact", exact.clone(), Some(truth_est(false))),
            ("truth rounded, exact", exact.clone(), Some(truth_est(true))),
            ("sgm, approximate (default)", base.clone(), None),
            ("sgm, exact", exact.clone(), None),
            (
                "sgm, exact, no speckle filter",
                exact.clone(),
                Some(Arc::new(uw_pipeline::Sgm {
                    params: uw_core::stereo::sgm::SgmParams {
                        speckle_size: 0,
                        ..Default::default()
                    },
                    ..Default::default()
                })),
            ),
            (
                "semi-dense, exact",
                {
                    let mut c = exact.clone();
                    c.matcher.name = "semi-dense".into();
                    c
                },
                None,
            ),
            (
                "sgm, exact, no outlier removal",
                {
                    let mut c = exact.clone();
                    c.cloud.outlier_k = 0;
                    c
                },
                None,
            ),
            ("sgm + refine, approximate", with_refine(&base, None), None),
            ("sgm + refine, exact", with_refine(&exact, None), None),
            ("semi-dense + refine, exact", with_refine(&exact, Some("semi-dense")), None),
            (
                "sweep, exact",
                {
                    let mut c = exact.clone();
                    c.matcher.name = "sweep".into();
                    c
                },
                sweep_from_env(),
            ),
            ("sweep + refine, exact", with_refine(&exact, Some("sweep")), sweep_from_env()),
            ("truth rounded + refine, exact", with_refine(&exact, None), Some(truth_est(true))),
        ];
        let only = std::env::var("UW_BUDGET_ONLY").unwrap_or_default();
        for (variant, cfg, est) in variants {
            if !only.is_empty() && !variant.contains(only.as_str()) {
                continue;
            }
            eprintln!("  {variant}");
            let p = pipeline(&cfg, est)?;
            let recon = p.reconstruct_with_truth(
                &case.render.rig,
                &inp,
                Some(&case.render.mask),
                &mut |_, _| {},
            )?;
            rows.push(row(&case, variant, &recon, &t)?);
        }
        if let Some((before, after)) = truth_with_offset_rmse(&case, &t)? {
            rows.push(Row {
                case: name.into(),
                variant: "truth + vertical offset, exact (no pipeline)".into(),
                scores: Scores {
                    rmse_before_icp_mm: Some(before),
                    rmse_mm: Some(after),
                    epe_px: Some(0.0),
                    bad_2_percent: Some(0.0),
                    ..Default::default()
                },
                smooth_epe_px: 0.0,
                frac_unevenness: f64::NAN,
                match_seconds: 0.0,
                refine_seconds: 0.0,
            });
        }
        if let (Some(v), Some(m)) = (&case.render.vertical_offset, &case.render.mask_rect) {
            let vals: Vec<f32> = v
                .as_raw()
                .iter()
                .zip(m.as_raw())
                .filter(|(x, k)| **k != 0 && x.is_finite())
                .map(|(x, _)| x.abs())
                .collect();
            let mean = vals.iter().map(|&x| x as f64).sum::<f64>() / vals.len().max(1) as f64;
            let max = vals.iter().copied().fold(0.0f32, f32::max);
            offsets.push((format!("{name} seed {seed}"), mean, max));
        }
    }
    // The mean of every figure over the seeds, per case and variant.
    let mut keys: Vec<(String, String)> = Vec::new();
    for r in &rows {
        if !keys.contains(&(r.case.clone(), r.variant.clone())) {
            keys.push((r.case.clone(), r.variant.clone()));
        }
    }
    let all = std::mem::take(&mut rows);
    for (case, variant) in keys {
        let g: Vec<&Row> = all.iter().filter(|r| r.case == case && r.variant == variant).collect();
        let n = g.len() as f64;
        let mean = |f: &dyn Fn(&Row) -> f64| g.iter().map(|r| f(r)).sum::<f64>() / n;
        rows.push(Row {
            case,
            variant,
            scores: Scores::mean(g.iter().map(|r| &r.scores)),
            smooth_epe_px: mean(&|r| r.smooth_epe_px),
            frac_unevenness: mean(&|r| r.frac_unevenness),
            match_seconds: mean(&|r| r.match_seconds),
            refine_seconds: mean(&|r| r.refine_seconds),
        });
    }
    println!("seeds: {seeds:?} (means over them)\n");
    println!(
        "| case | variant | RMSE no ICP mm | RMSE ICP mm | EPE px | smooth EPE px | bad-2 % | density % | frac. max/min | points | match s | refine s |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    let f = |v: Option<f64>, d: usize| v.map_or("-".to_string(), |x| format!("{x:.d$}"));
    for r in &rows {
        let s = &r.scores;
        println!(
            "| {} | {} | {} | {} | {} | {:.3} | {} | {} | {:.2} | {} | {:.3} | {:.3} |",
            r.case,
            r.variant,
            f(s.rmse_before_icp_mm, 3),
            f(s.rmse_mm, 3),
            f(s.epe_px, 3),
            r.smooth_epe_px,
            f(s.bad_2_percent, 2),
            f(s.density_percent, 1),
            r.frac_unevenness,
            s.points.unwrap_or(0),
            r.match_seconds,
            r.refine_seconds
        );
    }
    println!();
    for (name, mean, max) in &offsets {
        println!("{name}: |vertical offset| inside the target: mean {mean:.3} px, max {max:.3} px");
    }
    if let Some(p) = get("--json") {
        std::fs::write(
            &p,
            serde_json::to_string_pretty(
                &serde_json::json!({ "rows": rows, "vertical_offset": offsets }),
            )?,
        )?;
    }
    Ok(())
}
