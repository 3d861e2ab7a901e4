//! Tunes a learned matcher's decision on validation renders of the suite's bubble matrix
//! (`uw_eval::tune`; never on evaluation seeds): SGM's penalties and the cost quantisation,
//! then (with `--fit`) a confidence model fitted on training renders whose threshold is the
//! densest one as clean as census SGM on the validation renders. Prints one JSON document.
//!
//! ```sh
//! cargo run --release -p uw-eval --example tune_cnn -- --matcher ms-cnn-fcn \
//!     [--model NAME|DIR] [--out DIR] [--objects board,fish,head] [--depths 0.5,0.6,0.7] \
//!     [--size 640x480] [--grid 7:100,4:60,...] [--quant 0.99,0.95] [--fit] [--backend auto]
//! ```
//!
//! `--model`: a shipped model's name or a folder holding `features.onnx` (and `head.onnx`);
//! scenes are rendered once into `DIR/scenes/` (default `DIR` = `out/tune`).
//!
//! The grid takes hours on a CPU, so each finished setting is appended to
//! `DIR/grid-<matcher>-<model>.jsonl` (one JSON line: the setting, its table and the arguments
//! that change results: the model files' FNV-1a digest, objects, depths, size, supersampling,
//! backend); a rerun reads the settings found there with the same arguments instead of running
//! them again, so a stopped run resumes (lines of other runs are ignored; delete the file to start
//! over).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, Result, bail};
use serde_json::json;
use uw_core::stereo::decide::{ConfidenceModel, Quantisation};
use uw_eval::tune::{self, LoadedCase, Replay, Samples};
use uw_eval::{GroundTruth, Scores, score};
use uw_pipeline::estimate::cnn::{Aggregate, Decision, estimator_named};
use uw_pipeline::{DisparityEstimator, Pipeline, ReconstructOptions, Reconstruction, Sgm};
use uw_sim::datagen::Split;
use uw_sim::scene::{BubblePreset, SceneKind};

struct Args {
    matcher: String,
    model: Option<String>,
    out: PathBuf,
    objects: Vec<SceneKind>,
    depths: Vec<f64>,
    size: (u32, u32),
    supersample: u32,
    grid: Vec<(u16, u16)>,
    quant: Vec<f64>,
    fit: bool,
    backend: String,
}

fn parse() -> Result<Args> {
    let mut a = Args {
        matcher: "ms-cnn-fcn".into(),
        model: None,
        out: PathBuf::from("out/tune"),
        objects: vec![SceneKind::Board, SceneKind::Fish, SceneKind::Head],
        depths: vec![0.5, 0.6, 0.7],
        size: (640, 480),
        supersample: 2,
        grid: vec![(7, 100), (4, 60), (4, 100), (10, 100), (7, 60), (7, 150), (10, 200), (15, 250)],
        quant: vec![0.99, 0.95],
        fit: false,
        backend: "auto".into(),
    };
    let mut it = std::env::args().skip(1);
    while let Some(k) = it.next() {
        let mut val = || it.next().with_context(|| format!("{k} needs a value"));
        match k.as_str() {
            "--matcher" => a.matcher = val()?,
            "--model" => a.model = Some(val()?),
            "--out" => a.out = PathBuf::from(val()?),
            "--objects" => {
                a.objects =
                    val()?.split(',').map(SceneKind::parse).collect::<uw_core::Result<_>>()?
            }
            "--depths" => {
                a.depths = val()?.split(',').map(|s| s.trim().parse()).collect::<Result<_, _>>()?
            }
            "--size" => a.size = uw_sim::scene::parse_size(&val()?)?,
            "--supersample" => a.supersample = val()?.parse()?,
            "--grid" => {
                a.grid = val()?
                    .split(',')
                    .map(|p| {
                        let (x, y) = p.split_once(':').context("--grid takes P1:P2,P1:P2,...")?;
                        Ok((x.trim().parse()?, y.trim().parse()?))
                    })
                    .collect::<Result<_>>()?
            }
            "--quant" => {
                a.quant = val()?.split(',').map(|s| s.trim().parse()).collect::<Result<_, _>>()?
            }
            "--fit" => a.fit = true,
            "--backend" => a.backend = val()?,
            _ => bail!("unknown argument {k}; see the example's documentation"),
        }
    }
    Ok(a)
}

fn options(case: &LoadedCase) -> ReconstructOptions {
    ReconstructOptions {
        min_depth_m: 0.25,
        max_depth_m: 1.0,
        working_depth_m: case.truth.depth_m,
        mesh: false,
        poisson: false,
        ..Default::default()
    }
}

fn run(case: &LoadedCase, est: Arc<dyn DisparityEstimator>) -> Result<(Reconstruction, Scores)> {
    let recon = Pipeline::new(options(case)).with_estimator(est).reconstruct(
        &case.rig,
        &case.input,
        &mut |_, _| {},
    )?;
    // A case with too few points for ICP keeps its disparity scores (RMSE none), as in the suite.
    let s = match score(&recon, &case.truth) {
        Ok(s) => s,
        Err(_) => {
            let t = GroundTruth { mesh: None, ..case.truth.clone() };
            score(&recon, &t)?
        }
    };
    Ok((recon, s))
}

/// Pooled share of wrong pixels (off by > 2 px or hidden behind a bubble) among the decided
/// target pixels of a reconstruction: `(wrong, decided)`.
fn wrong_pixels(recon: &Reconstruction, case: &LoadedCase) -> (usize, usize) {
    let gt = case.truth.disparity.as_ref().expect("scenes have a true disparity");
    let mask = recon.truth_mask.as_ref().or(recon.rectified_mask.as_ref());
    let (mut wrong, mut n) = (0, 0);
    for (j, &d) in recon.disparity.disparity.as_raw().iter().enumerate() {
        let t = gt.as_raw()[j];
        if d.is_finite() && t.is_finite() && mask.is_none_or(|m| m.as_raw()[j] != 0) {
            n += 1;
            wrong += usize::from((d - t).abs() > 2.0 || case.hidden.as_raw()[j] >= 128);
        }
    }
    (wrong, n)
}

/// The mean scores of `rows` ([`Scores::mean`]) with the number of cases and of cases with an
/// RMSE.
fn mean_json(rows: &[&Scores]) -> serde_json::Value {
    let mut v = serde_json::to_value(Scores::mean(rows.iter().copied())).unwrap_or_default();
    v["cases"] = json!(rows.len());
    v["cases_with_rmse"] = json!(rows.iter().filter(|s| s.rmse_mm.is_some()).count());
    v
}

/// Means per condition and over the four bubble conditions.
fn table(rows: &[(BubblePreset, Scores)]) -> serde_json::Value {
    let mut per: BTreeMap<&str, Vec<&Scores>> = BTreeMap::new();
    let mut bubbles = Vec::new();
    for (b, s) in rows {
        per.entry(b.name()).or_default().push(s);
        if *b != BubblePreset::None {
            bubbles.push(s);
        }
    }
    let mut out: serde_json::Map<String, serde_json::Value> =
        per.iter().map(|(k, m)| (k.to_string(), mean_json(m))).collect();
    out.insert("mean_of_bubbles".into(), mean_json(&bubbles));
    serde_json::Value::Object(out)
}

fn load(split: Split, a: &Args, root: &Path) -> Result<Vec<LoadedCase>> {
    let rig = uw_core::presets::builtin_rig("housing")?;
    let cases = tune::matrix(split, &a.objects, &a.depths, a.size, a.supersample)?;
    cases
        .iter()
        .map(|c| {
            eprintln!("scene {}", c.name);
            tune::load_or_render(c, root, &rig).with_context(|| c.name.clone())
        })
        .collect()
}

fn main() -> Result<()> {
    let a = parse()?;
    let scenes = a.out.join("scenes");
    std::fs::create_dir_all(&scenes)?;
    let (model, head) = match &a.model {
        Some(m) if Path::new(m).is_dir() => {
            let h = Path::new(m).join("head.onnx");
            (
                Some(Path::new(m).join("features.onnx").display().to_string()),
                h.is_file().then(|| h.display().to_string()),
            )
        }
        Some(m) => (Some(m.clone()), None),
        None => (None, None),
    };
    let net =
        Arc::new(estimator_named(&a.matcher, model.as_deref(), head.as_deref(), &a.backend, None)?);
    let label = net.model().to_string();
    eprintln!("tuning {} ({label}) on {}", a.matcher, net.backend());
    let val = load(Split::Validation, &a, &scenes)?;

    // Census SGM on the same cases: the reference of the goals and of the threshold.
    let mut sgm_rows = Vec::new();
    let (mut sgm_wrong, mut sgm_n) = (0, 0);
    for c in &val {
        let (recon, s) = run(c, Arc::new(Sgm::default()))?;
        let (w, n) = wrong_pixels(&recon, c);
        (sgm_wrong, sgm_n) = (sgm_wrong + w, sgm_n + n);
        sgm_rows.push((c.case.bubbles, s));
    }
    let sgm_wrong_share = sgm_wrong as f64 / sgm_n.max(1) as f64;

    // The grid: winner-take-all, then SGM per (P1, P2) and quantisation.
    let mut settings: Vec<(String, Decision)> =
        vec![("wta".into(), Decision::new(Aggregate::None))];
    for &(p1, p2) in &a.grid {
        for &q in &a.quant {
            let mut d = Decision::new(Aggregate::Sgm);
            d.sgm.p1 = p1;
            d.sgm.p2 = p2;
            d.quantisation = Quantisation { high: q, ..Quantisation::default() };
            settings.push((format!("sgm p1={p1} p2={p2} q={q}"), d));
        }
    }
    let replays: Vec<Arc<Replay>> =
        val.iter().map(|_| Arc::new(Replay::new(Arc::clone(&net)))).collect();
    // Settings finished by an earlier run with these arguments: what changes the results (the
    // model's bytes, the scenes, the backend) is written into every line and must match.
    let model_digest = [model.as_deref(), head.as_deref()]
        .into_iter()
        .flatten()
        .filter_map(|p| std::fs::read(p).ok())
        .fold(uw_core::digest::Fnv1a::default(), |d, b| d.bytes(&b))
        .finish();
    let run_args = json!({
        "matcher": a.matcher, "model": label, "model_fnv1a": format!("{model_digest:016x}"),
        "objects": a.objects.iter().map(|o| o.name()).collect::<Vec<_>>(), "depths": a.depths,
        "size": a.size, "supersample": a.supersample, "backend": a.backend,
    });
    let safe: String = label
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() || c == '-' { c } else { '_' })
        .collect();
    let log_path = a.out.join(format!("grid-{}-{safe}.jsonl", a.matcher));
    let mut done: BTreeMap<String, serde_json::Value> = BTreeMap::new();
    if let Ok(text) = std::fs::read_to_string(&log_path) {
        let mut other = 0;
        for line in text.lines().filter(|l| !l.trim().is_empty()) {
            // A line cut by a kill is not a result: that setting runs again.
            let Ok(mut v) = serde_json::from_str::<serde_json::Value>(line) else { continue };
            if v["args"] != run_args {
                other += 1;
                continue;
            }
            if let Some(name) = v["setting"].as_str().map(str::to_string) {
                if let Some(o) = v.as_object_mut() {
                    o.remove("args");
                }
                done.insert(name, v);
            }
        }
        eprintln!(
            "{}: {} settings done before with these arguments ({other} lines of other runs ignored)",
            log_path.display(),
            done.len()
        );
    }
    let mut log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .with_context(|| format!("cannot append to {}", log_path.display()))?;
    let mut grid = Vec::new();
    let mut best: Option<(f64, usize)> = None;
    for (i, (name, d)) in settings.iter().enumerate() {
        if let Some(v) = done.get(name) {
            let mean_all = v["mean_bad_2_all_percent"].as_f64().unwrap_or(f64::INFINITY);
            eprintln!("{name}: mean bad-2 (missing counted) {mean_all:.2} % (from the log)");
            if best.is_none_or(|(b, _)| mean_all < b) {
                best = Some((mean_all, i));
            }
            grid.push(v.clone());
            continue;
        }
        let mut rows = Vec::new();
        for (c, r) in val.iter().zip(&replays) {
            r.set_decision(d.clone());
            let (_, s) = run(c, Arc::clone(r) as Arc<dyn DisparityEstimator>)?;
            rows.push((c.case.bubbles, s));
        }
        // A case without a value (no ground-truth pixel) counts as all bad.
        let mean_all = rows.iter().map(|(_, s)| s.bad_2_all_percent.unwrap_or(100.0)).sum::<f64>()
            / rows.len().max(1) as f64;
        eprintln!("{name}: mean bad-2 (missing counted) {mean_all:.2} %");
        if best.is_none_or(|(b, _)| mean_all < b) {
            best = Some((mean_all, i));
        }
        let entry =
            json!({"setting": name, "mean_bad_2_all_percent": mean_all, "table": table(&rows)});
        let mut line = entry.clone();
        line["args"] = run_args.clone();
        writeln!(log, "{line}")
            .and_then(|_| log.sync_data())
            .with_context(|| format!("cannot append to {}", log_path.display()))?;
        grid.push(entry);
    }
    let (_, bi) = best.expect("at least one setting");
    let chosen = settings[bi].1.clone();
    let mut report = json!({
        "matcher": a.matcher, "model": label, "backend": net.backend().name(),
        "validation_seeds": [val.first().map(|c| c.case.spec.seed), val.last().map(|c| c.case.spec.seed)],
        "cases": val.len(), "size": a.size,
        "sgm": table(&sgm_rows), "sgm_wrong_share": sgm_wrong_share,
        "grid": grid, "chosen": settings[bi].0,
    });

    if a.fit {
        let train = load(Split::Train, &a, &scenes)?;
        let mut fit_set = Samples::default();
        for c in &train {
            let r = Arc::new(Replay::new(Arc::clone(&net)));
            r.set_decision(chosen.clone());
            let (recon, _) = run(c, Arc::clone(&r) as Arc<dyn DisparityEstimator>)?;
            if let Some(d) = r.last() {
                fit_set.extend(tune::samples(&d, &recon, &c.truth, &c.hidden, 20_000)?);
            }
        }
        let (bias, weights) = tune::fit_logistic(&fit_set, 1e-3, 30)?;
        let probe = ConfidenceModel { bias, weights, threshold: 0.0 };
        let mut val_set = Samples::default();
        for (c, r) in val.iter().zip(&replays) {
            r.set_decision(chosen.clone());
            let (recon, _) = run(c, Arc::clone(r) as Arc<dyn DisparityEstimator>)?;
            if let Some(d) = r.last() {
                val_set.extend(tune::samples(&d, &recon, &c.truth, &c.hidden, 20_000)?);
            }
        }
        let p: Vec<f32> = val_set.cues.iter().map(|c| probe.probability(c)).collect();
        let curve = tune::threshold_curve(&p, &val_set.good);
        let pick = tune::choose_threshold(&p, &val_set.good, sgm_wrong_share);
        let threshold = pick.map_or(0.5, |q| q.threshold);
        let model = ConfidenceModel { threshold, ..probe };
        let with = Decision { confidence: Some(model), ..chosen.clone() };
        let mut rows = Vec::new();
        for (c, r) in val.iter().zip(&replays) {
            r.set_decision(with.clone());
            let (_, s) = run(c, Arc::clone(r) as Arc<dyn DisparityEstimator>)?;
            rows.push((c.case.bubbles, s));
        }
        report["confidence"] = json!({
            "model": model, "cues": uw_core::stereo::decide::Cues::NAMES,
            "fit_samples": fit_set.cues.len(),
            "fit_right_share": fit_set.good.iter().filter(|&&g| g).count() as f64 / fit_set.good.len().max(1) as f64,
            "training_seeds": [train.first().map(|c| c.case.spec.seed), train.last().map(|c| c.case.spec.seed)],
            "threshold_rule": "lowest threshold whose pooled share of wrong kept pixels (off by > 2 px or hidden behind a bubble) is at most census SGM's on the same validation cases",
            "picked": pick, "curve": curve, "table": table(&rows),
        });
    }
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(())
}
