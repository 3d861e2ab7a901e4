//! Suite outputs: `results.csv`, `summary.md`, `summary.json` and the PNG plots.

use super::Row;
use crate::plot::{LinePlot, Marker, PALETTE, SeriesStyle};
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use uw_eval::Scores;

/// Run-wide facts written with the results.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Meta {
    /// Image size.
    pub size: (u32, u32),
    /// Rig name.
    pub rig: String,
    /// Number of cases.
    pub cases: usize,
    /// Variant names, in order.
    pub matchers: Vec<String>,
    /// `--quick`.
    pub quick: bool,
    /// `--jobs`.
    pub jobs: usize,
    /// `--depth-range-m`: the depths every matcher searched, metres.
    pub depth_range_m: (f64, f64),
    /// Wall time of the whole run, s.
    pub wall_seconds: f64,
    /// Cases rendered by this run (the others were reused).
    pub rendered: usize,
    /// Time spent rendering or checking scenes, s.
    pub render_seconds: f64,
    /// How the evaluation seeds are chosen.
    pub seed_rule: String,
    /// The eraser of the `+erased` variants (`--erase-model`, or the shipped restorer); `None`
    /// when no variant erases (and in summaries written before it was recorded).
    #[serde(default)]
    pub eraser: Option<String>,
}

/// The CSV columns before the scores.
const CSV_CASE: [&str; 5] = ["object", "depth_m", "pattern", "bubbles", "matcher"];

/// The CSV columns, in order: the case, the scores ([`Scores::FIELDS`]), the render seed.
pub fn csv_header() -> Vec<&'static str> {
    CSV_CASE.iter().chain(Scores::FIELDS.iter()).chain(["seed"].iter()).copied().collect()
}

fn opt(v: Option<f64>, decimals: usize) -> String {
    v.filter(|x| x.is_finite()).map_or(String::new(), |x| format!("{x:.decimals$}"))
}

/// `v` with `decimals` decimals, or `-` when missing.
pub fn fmt(v: Option<f64>, decimals: usize) -> String {
    v.filter(|x| x.is_finite()).map_or("-".into(), |x| format!("{x:.decimals$}"))
}

/// The CSV text (header and one line per row; a failed row has empty metric fields).
pub fn csv(rows: &[Row]) -> String {
    let mut s = csv_header().join(",") + "\n";
    for r in rows {
        let mut fields = vec![
            r.object.clone(),
            format!("{:.2}", r.depth_m),
            r.pattern.clone(),
            r.bubbles.clone(),
            r.matcher.clone(),
        ];
        for (name, v) in Scores::FIELDS.iter().zip(r.scores.values()) {
            fields.push(opt(v, if *name == "points" { 0 } else { 4 }));
        }
        fields.push(r.seed.to_string());
        s += &fields.join(",");
        s.push('\n');
    }
    s
}

/// Means of the metrics over a group of rows (failed rows count in `failed` only).
#[derive(Debug, Clone, Serialize)]
pub struct GroupMean {
    /// The group's key.
    pub key: String,
    /// Rows in the group.
    pub rows: usize,
    /// Rows whose matcher failed.
    pub failed: usize,
    /// The mean of each score over the rows that have it ([`Scores::mean`]).
    #[serde(flatten)]
    pub mean: Scores,
}

fn mean(it: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let (mut s, mut n) = (0.0, 0usize);
    for v in it.flatten().filter(|v| v.is_finite()) {
        s += v;
        n += 1;
    }
    (n > 0).then(|| s / n as f64)
}

/// Mean, sample standard deviation (`n − 1`; 0 for one value) and count of the finite values.
fn mean_sd(it: impl Iterator<Item = Option<f64>>) -> Option<(f64, f64, usize)> {
    let v: Vec<f64> = it.flatten().filter(|v| v.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    let n = v.len();
    let m = v.iter().sum::<f64>() / n as f64;
    let var =
        if n > 1 { v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1) as f64 } else { 0.0 };
    Some((m, var.sqrt(), n))
}

fn group_mean(key: String, rows: &[&Row]) -> GroupMean {
    GroupMean {
        key,
        rows: rows.len(),
        failed: rows.iter().filter(|r| r.error.is_some()).count(),
        mean: Scores::mean(rows.iter().map(|r| &r.scores)),
    }
}

/// Group means by `key`, groups in order of first appearance.
pub fn per_group(rows: &[Row], key: impl Fn(&Row) -> String) -> Vec<GroupMean> {
    per_group_refs(&rows.iter().collect::<Vec<_>>(), key)
}

fn per_group_refs(rows: &[&Row], key: impl Fn(&Row) -> String) -> Vec<GroupMean> {
    let mut order: Vec<String> = Vec::new();
    let mut groups: BTreeMap<String, Vec<&Row>> = BTreeMap::new();
    for r in rows {
        let k = key(r);
        if !groups.contains_key(&k) {
            order.push(k.clone());
        }
        groups.entry(k).or_default().push(r);
    }
    order.into_iter().map(|k| group_mean(k.clone(), &groups[&k])).collect()
}

/// Rows of the base matrix (no bubbles).
fn base(rows: &[Row]) -> Vec<&Row> {
    rows.iter().filter(|r| r.bubbles == "none").collect()
}

/// Rows of the bubble comparison: pattern on, 0.5-0.7 m (the "none" condition included).
fn bubble_set(rows: &[Row]) -> Vec<&Row> {
    rows.iter().filter(|r| r.pattern == "wave" && r.depth_m > 0.45 && r.depth_m < 0.75).collect()
}

/// The order bubble conditions are shown in.
const BUBBLE_ORDER: [&str; 5] = ["none", "little-near", "little-far", "much-near", "much-far"];

fn md_table(header: &[&str], body: &[Vec<String>]) -> String {
    let mut s = format!(
        "| {} |\n|{}|\n",
        header.join(" | "),
        header.iter().map(|_| "---").collect::<Vec<_>>().join("|")
    );
    for r in body {
        s += &format!("| {} |\n", r.join(" | "));
    }
    s
}

fn metric_cells(g: &GroupMean) -> Vec<String> {
    vec![
        fmt(g.mean.bad_2_percent, 2),
        fmt(g.mean.bad_1_percent, 2),
        fmt(g.mean.epe_px, 3),
        fmt(g.mean.density_percent, 1),
        fmt(g.mean.rmse_mm, 2),
        fmt(g.mean.points.map(|p| p as f64), 0),
        fmt(g.mean.seconds, 2),
    ]
}

const METRIC_HEADER: [&str; 7] =
    ["bad-2 %", "bad-1 %", "EPE px", "density %", "RMSE mm", "points", "s"];

/// Splits a `a\u{1}b` two-part key.
fn split2(k: &str) -> (&str, &str) {
    k.split_once('\u{1}').unwrap_or((k, ""))
}

fn two_key_table(first: &str, groups: &[GroupMean]) -> String {
    let mut h = vec![first, "matcher", "cases"];
    h.extend(METRIC_HEADER);
    let body: Vec<Vec<String>> = groups
        .iter()
        .map(|g| {
            let (a, b) = split2(&g.key);
            let mut r = vec![a.to_string(), b.to_string(), g.rows.to_string()];
            r.extend(metric_cells(g));
            r
        })
        .collect();
    md_table(&h, &body)
}

/// The markdown summary.
pub fn markdown(meta: &Meta, rows: &[Row]) -> String {
    let mut s = String::new();
    s += "# uw scene suite\n\n";
    s += &format!(
        "{} cases x {} matchers ({}) at {}x{} on rig `{}`{}, searching depths {}-{} m; wall time {:.0} s ({} scenes rendered by this run, the others reused), {} job(s).\n\n",
        meta.cases,
        meta.matchers.len(),
        meta.matchers.join(", "),
        meta.size.0,
        meta.size.1,
        meta.rig,
        if meta.quick { " (--quick)" } else { "" },
        meta.depth_range_m.0,
        meta.depth_range_m.1,
        meta.wall_seconds,
        meta.rendered,
        meta.jobs
    );
    s += &format!("Seeds: {}.\n\n", meta.seed_rule);
    if let Some(e) = &meta.eraser {
        s += &format!("`+erased` variants match on both views through {e}.\n\n");
    }
    s += "Disparity metrics (Middlebury definitions) are over ground-truth pixels of the target in the rectified left frame that the matcher estimated; \
          density is the share of those pixels with an estimate. RMSE: point-to-plane ICP of the reconstructed cloud to the ground-truth mesh, mm. \
          Means are over cases; `s` is the reconstruction time per case.\n\n";

    s += "## Per matcher (all cases)\n\n";
    let mut h = vec!["matcher", "cases", "failed"];
    h.extend(METRIC_HEADER);
    let body: Vec<Vec<String>> = per_group(rows, |r| r.matcher.clone())
        .iter()
        .map(|g| {
            let mut r = vec![g.key.clone(), g.rows.to_string(), g.failed.to_string()];
            r.extend(metric_cells(g));
            r
        })
        .collect();
    s += &md_table(&h, &body);

    let b = base(rows);
    if !b.is_empty() {
        s += "\n## Pattern on / off (no bubbles, every depth)\n\n";
        s += &two_key_table(
            "pattern",
            &per_group_refs(&b, |r| format!("{}\u{1}{}", r.pattern, r.matcher)),
        );
        s += "\n## Per depth (no bubbles, pattern on)\n\n";
        let on: Vec<&Row> = b.iter().copied().filter(|r| r.pattern == "wave").collect();
        s += &two_key_table(
            "depth m",
            &per_group_refs(&on, |r| format!("{:.1}\u{1}{}", r.depth_m, r.matcher)),
        );
        s += "\n## Per object (no bubbles, pattern on)\n\n";
        s += &two_key_table(
            "object",
            &per_group_refs(&on, |r| format!("{}\u{1}{}", r.object, r.matcher)),
        );
    }
    let bs = bubble_set(rows);
    if bs.iter().any(|r| r.bubbles != "none") {
        s += "\n## Per bubble condition (pattern on, 0.5-0.7 m)\n\n";
        let mut groups = per_group_refs(&bs, |r| format!("{}\u{1}{}", r.bubbles, r.matcher));
        groups.sort_by_key(|g| {
            BUBBLE_ORDER.iter().position(|b| *b == split2(&g.key).0).unwrap_or(99)
        });
        s += &two_key_table("bubbles", &groups);
    }

    s += "\n## Worst cases (highest bad-2)\n\n";
    let mut worst: Vec<&Row> = rows.iter().filter(|r| r.scores.bad_2_percent.is_some()).collect();
    worst.sort_by(|a, b| {
        b.scores
            .bad_2_percent
            .partial_cmp(&a.scores.bad_2_percent)
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    let body: Vec<Vec<String>> = worst
        .iter()
        .take(10)
        .map(|r| {
            vec![
                r.case.clone(),
                r.matcher.clone(),
                fmt(r.scores.bad_2_percent, 2),
                fmt(r.scores.epe_px, 3),
                fmt(r.scores.density_percent, 1),
                fmt(r.scores.rmse_mm, 2),
                r.scores.points.map_or("-".into(), |p| p.to_string()),
            ]
        })
        .collect();
    s += &md_table(
        &["case", "matcher", "bad-2 %", "EPE px", "density %", "RMSE mm", "points"],
        &body,
    );
    let failed: Vec<&Row> = rows.iter().filter(|r| r.error.is_some()).collect();
    if !failed.is_empty() {
        s += "\n## Failures\n\n";
        for r in failed {
            s += &format!(
                "- `{}` with {}: {}\n",
                r.case,
                r.matcher,
                r.error.as_deref().unwrap_or("?").replace('\n', " ")
            );
        }
    }
    if bs.iter().any(|r| r.bubbles != "none") {
        s += "\n![Shape RMSE per bubble condition, one bar per matcher](rmse_bars_per_bubbles.png)\n\n\
              ![Bad-2 per bubble condition, one bar per matcher](bad2_bars_per_bubbles.png)\n\n\
              Bars: the mean over the cases of a condition (objects x depths 0.5-0.7 m, pattern on); whiskers: +-1 standard deviation over those cases.\n";
    }
    s += "\nPlots: `points_vs_rmse.png`, `rmse_bars_per_bubbles.png` and `bad2_bars_per_bubbles.png` (grouped bars, the paper's bubble figure), `rmse_per_bubbles.png`, `bad2_per_bubbles.png` (the same means as lines), `bad2_vs_depth.png`; every row: `results.csv`.\n";
    s
}

/// The JSON summary: meta, the group tables and every row.
pub fn summary_json(meta: &Meta, rows: &[Row]) -> serde_json::Value {
    let b = base(rows);
    let on: Vec<&Row> = b.iter().copied().filter(|r| r.pattern == "wave").collect();
    let two = |g: Vec<GroupMean>, name: &str| -> serde_json::Value {
        g.into_iter()
            .map(|g| {
                let (a, m) = split2(&g.key);
                let mut v = serde_json::to_value(&g).expect("serialisable");
                v[name] = json!(a);
                v["matcher"] = json!(m);
                v.as_object_mut().expect("object").remove("key");
                v
            })
            .collect()
    };
    json!({
        "meta": meta,
        "per_matcher": per_group(rows, |r| r.matcher.clone()),
        "per_pattern": two(per_group_refs(&b, |r| format!("{}\u{1}{}", r.pattern, r.matcher)), "pattern"),
        "per_depth": two(per_group_refs(&on, |r| format!("{:.1}\u{1}{}", r.depth_m, r.matcher)), "depth_m"),
        "per_object": two(per_group_refs(&on, |r| format!("{}\u{1}{}", r.object, r.matcher)), "object"),
        "per_bubbles": two(per_group_refs(&bubble_set(rows), |r| format!("{}\u{1}{}", r.bubbles, r.matcher)), "bubbles"),
        "rows": rows,
    })
}

/// The top of a y axis from 0 that keeps the data below the legend box (top right, one row per
/// series, about 4 % of the plot height each at the suite's figure size). The legend's share is
/// capped at half the plot: past about 11 series its box reaches into the data instead of
/// squeezing the data out of the plot (with 24 series the uncapped share exceeded the plot and
/// gave a negative axis, failing the whole report).
fn y_top(ymax: f64, series: usize) -> f64 {
    let legend = (0.06 + 0.041 * series as f64).min(0.5);
    if ymax > 0.0 { ymax / (1.0 - legend) } else { 1.0 }
}

/// Writes the plots; returns the files written. A plot with no data (e.g. no bubble cases) is
/// skipped.
pub fn plots(dir: &Path, meta: &Meta, rows: &[Row]) -> Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    let index = |m: &str| meta.matchers.iter().position(|x| x == m).unwrap_or(0);
    let colour = |m: &str| PALETTE[index(m) % PALETTE.len()];
    // Past the palette's 7 colours the per-bubble lines keep apart by their marker.
    let cycle_marker =
        |m: &str| [Marker::Circle, Marker::Square, Marker::Cross][(index(m) / PALETTE.len()) % 3];
    let (w, h) = (960, 640);

    // The paper's figure: points (x) vs RMSE (y) per method; lower right is better.
    let mut p = LinePlot::new("Points vs shape RMSE (no bubbles)")
        .size(w, h)
        .x_label("reconstructed points")
        .y_label("RMSE after ICP (mm)");
    let (mut n, mut ymax) = (0usize, 0f64);
    for m in &meta.matchers {
        for (pat, marker, label) in
            [("wave", Marker::Circle, "pattern on"), ("none", Marker::Cross, "pattern off")]
        {
            let pts: Vec<(f64, f64)> = base(rows)
                .into_iter()
                .filter(|r| &r.matcher == m && r.pattern == pat)
                .filter_map(|r| {
                    Some((r.scores.points? as f64, r.scores.rmse_mm.filter(|v| v.is_finite())?))
                })
                .collect();
            if !pts.is_empty() {
                let (xs, ys): (Vec<f64>, Vec<f64>) = pts.into_iter().unzip();
                ymax = ys.iter().fold(ymax, |a, &b| a.max(b));
                p = p.series(
                    format!("{m}, {label}"),
                    &xs,
                    &ys,
                    SeriesStyle::markers().marker(marker).color(colour(m)),
                );
                n += 1;
            }
        }
    }
    if n > 0 {
        let f = dir.join("points_vs_rmse.png");
        p.y_range(0.0, y_top(ymax, n)).save_png(&f)?;
        files.push(f);
    }

    // Per bubble condition: mean over objects and depths 0.5-0.7 m, pattern on.
    let bs = bubble_set(rows);
    let present: Vec<&str> =
        BUBBLE_ORDER.iter().copied().filter(|b| bs.iter().any(|r| r.bubbles == *b)).collect();
    if present.len() > 1 {
        for (file, title, ylabel, get) in [
            (
                "rmse_per_bubbles.png",
                "Shape RMSE per bubble condition",
                "mean RMSE after ICP (mm)",
                (|r: &Row| r.scores.rmse_mm) as fn(&Row) -> Option<f64>,
            ),
            ("bad2_per_bubbles.png", "Bad-2 per bubble condition", "mean bad-2 (%)", |r: &Row| {
                r.scores.bad_2_percent
            }),
        ] {
            let mut p = LinePlot::new(title)
                .size(w, h)
                .x_categories(&present)
                .x_label("bubbles (pattern on, 0.5-0.7 m, mean over objects)")
                .y_label(ylabel);
            let (mut n, mut ymax) = (0usize, 0f64);
            for m in &meta.matchers {
                let pts: Vec<(f64, f64)> = present
                    .iter()
                    .enumerate()
                    .filter_map(|(i, b)| {
                        Some((
                            i as f64,
                            mean(
                                bs.iter()
                                    .filter(|r| &r.matcher == m && r.bubbles == *b)
                                    .map(|r| get(r)),
                            )?,
                        ))
                    })
                    .collect();
                if !pts.is_empty() {
                    let (xs, ys): (Vec<f64>, Vec<f64>) = pts.into_iter().unzip();
                    ymax = ys.iter().fold(ymax, |a, &b| a.max(b));
                    p = p.series(
                        m.clone(),
                        &xs,
                        &ys,
                        SeriesStyle::line_markers().marker(cycle_marker(m)).color(colour(m)),
                    );
                    n += 1;
                }
            }
            if n > 0 {
                let f = dir.join(file);
                p.y_range(0.0, y_top(ymax, n)).save_png(&f)?;
                files.push(f);
            }
        }
    }

    // The paper's bubble figure: grouped bars per bubble condition, one bar per matcher (mean
    // over the cases: objects x depths 0.5-0.7 m, pattern on), whiskers ±1 standard deviation
    // over those cases.
    if present.len() > 1 {
        for (file, title, ylabel, get) in [
            (
                "rmse_bars_per_bubbles.png",
                "Shape RMSE per bubble condition",
                "RMSE after ICP (mm)",
                (|r: &Row| r.scores.rmse_mm) as fn(&Row) -> Option<f64>,
            ),
            ("bad2_bars_per_bubbles.png", "Bad-2 per bubble condition", "bad-2 (%)", |r: &Row| {
                r.scores.bad_2_percent
            }),
        ] {
            let k = meta.matchers.len().max(1);
            let bw = 0.8 / k as f64;
            let mut p = LinePlot::new(title)
                .size(w, h)
                .x_categories(&present)
                .x_label("bubbles (pattern on, 0.5-0.7 m): bar = mean over the cases, whisker = +-1 s.d.")
                .y_label(ylabel);
            let (mut n, mut ymax) = (0usize, 0f64);
            for (j, m) in meta.matchers.iter().enumerate() {
                let off = -0.4 + (j as f64 + 0.5) * bw;
                let mut xs = Vec::new();
                let mut ys = Vec::new();
                let mut es = Vec::new();
                for (i, b) in present.iter().enumerate() {
                    let cases = bs.iter().filter(|r| &r.matcher == m && r.bubbles == *b);
                    if let Some((mu, sd, _)) = mean_sd(cases.map(|r| get(r))) {
                        xs.push(i as f64 + off);
                        ys.push(mu);
                        es.push(sd);
                        ymax = ymax.max(mu + sd);
                    }
                }
                if !xs.is_empty() {
                    p = p.series_with_errors(
                        m.clone(),
                        &xs,
                        &ys,
                        &es,
                        SeriesStyle::bars(bw * 0.92).color(colour(m)),
                    );
                    n += 1;
                }
            }
            if n > 0 {
                let f = dir.join(file);
                p.y_range(0.0, y_top(ymax, n)).save_png(&f)?;
                files.push(f);
            }
        }
    }

    // Bad-2 vs depth: mean over objects, no bubbles.
    let mut p = LinePlot::new("Bad-2 vs depth (no bubbles)")
        .size(w, h)
        .x_label("depth (m), mean over objects")
        .y_label("mean bad-2 (%)");
    let (mut n, mut ymax) = (0usize, 0f64);
    for m in &meta.matchers {
        for (pat, marker, label) in
            [("wave", Marker::Circle, "pattern on"), ("none", Marker::Cross, "pattern off")]
        {
            let sel: Vec<&Row> =
                base(rows).into_iter().filter(|r| &r.matcher == m && r.pattern == pat).collect();
            let mut depths: Vec<f64> = sel.iter().map(|r| r.depth_m).collect();
            depths.sort_by(f64::total_cmp);
            depths.dedup();
            let pts: Vec<(f64, f64)> = depths
                .iter()
                .filter_map(|&d| {
                    Some((
                        d,
                        mean(
                            sel.iter().filter(|r| r.depth_m == d).map(|r| r.scores.bad_2_percent),
                        )?,
                    ))
                })
                .collect();
            if !pts.is_empty() {
                let (xs, ys): (Vec<f64>, Vec<f64>) = pts.into_iter().unzip();
                ymax = ys.iter().fold(ymax, |a, &b| a.max(b));
                p = p.series(
                    format!("{m}, {label}"),
                    &xs,
                    &ys,
                    SeriesStyle::line_markers().marker(marker).color(colour(m)),
                );
                n += 1;
            }
        }
    }
    if n > 0 {
        let f = dir.join("bad2_vs_depth.png");
        p.y_range(0.0, y_top(ymax, n)).save_png(&f)?;
        files.push(f);
    }
    Ok(files)
}

/// Where a run writes the signed-error map of a case and matcher (`error.png` of
/// `uw_eval::error_map`), relative to the suite's folder.
pub fn error_png(case: &str, matcher: &str) -> PathBuf {
    Path::new("matches").join(case).join(format!("{matcher}_error.png"))
}

/// The `summary.md` section showing the error maps of the fish (or the first object) at the
/// depth nearest 0.6 m with the pattern on: one row per bubble condition, one column per
/// matcher; only maps that exist under `dir` are shown (an older run's folder may have none).
pub fn error_gallery(dir: &Path, meta: &Meta, rows: &[Row]) -> String {
    let Some(object) =
        rows.iter().find(|r| r.object == "fish").or_else(|| rows.first()).map(|r| r.object.clone())
    else {
        return String::new();
    };
    let sel: Vec<&Row> =
        rows.iter().filter(|r| r.object == object && r.pattern == "wave").collect();
    let Some(depth) =
        sel.iter().map(|r| r.depth_m).min_by(|a, b| (a - 0.6).abs().total_cmp(&(b - 0.6).abs()))
    else {
        return String::new();
    };
    let mut cases: Vec<(&str, &str)> = sel
        .iter()
        .filter(|r| r.depth_m == depth)
        .map(|r| (r.case.as_str(), r.bubbles.as_str()))
        .collect();
    cases.sort_by_key(|(_, b)| BUBBLE_ORDER.iter().position(|x| x == b).unwrap_or(99));
    cases.dedup();
    let cell = |case: &str, m: &str| {
        let p = error_png(case, m);
        if dir.join(&p).is_file() {
            format!("![{m} on {case}]({})", p.display())
        } else {
            "-".to_string()
        }
    };
    let body: Vec<Vec<String>> = cases
        .iter()
        .map(|(case, b)| {
            std::iter::once(format!("{b} (`{case}`)"))
                .chain(meta.matchers.iter().map(|m| cell(case, m)))
                .collect()
        })
        .collect();
    if body.iter().all(|r| r[1..].iter().all(|c| c == "-")) {
        return String::new();
    }
    let mut h = vec!["bubbles"];
    h.extend(meta.matchers.iter().map(String::as_str));
    format!(
        "\n## Where the error is: signed-error maps ({object}, {depth:.1} m, pattern on)\n\n\
         Each map: the signed distance of every reconstructed pixel to the true surface on the rectified left view, as \
         reconstructed (no ICP); red = behind the surface (farther from the camera), blue = in front, grey = not \
         reconstructed; beside it the histogram with mean, median and 95th percentile of |error|. Every case and \
         matcher has one: `matches/<case>/<matcher>_error.png`.\n\n{}",
        md_table(&h, &body)
    )
}

/// Writes `results.csv`, `summary.md` (with [`error_gallery`]), `summary.json` and the plots
/// into `dir`.
pub fn write_all(dir: &Path, meta: &Meta, rows: &[Row]) -> Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    for (name, text) in [
        ("results.csv", csv(rows)),
        ("summary.md", markdown(meta, rows) + &error_gallery(dir, meta, rows)),
        ("summary.json", serde_json::to_string_pretty(&summary_json(meta, rows))? + "\n"),
    ] {
        let p = dir.join(name);
        std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))?;
        files.push(p);
    }
    files.extend(plots(dir, meta, rows)?);
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(matcher: &str, bubbles: &str, b2: Option<f64>, rmse: Option<f64>) -> Row {
        Row {
            case: format!("board_0.60m_wave_{bubbles}"),
            object: "board".into(),
            depth_m: 0.6,
            pattern: "wave".into(),
            bubbles: bubbles.into(),
            matcher: matcher.into(),
            scores: Scores {
                bad_0_5_percent: b2,
                bad_1_percent: b2,
                bad_2_percent: b2,
                bad_4_percent: b2,
                epe_px: b2,
                density_percent: b2.map(|_| 90.0),
                rmse_mm: rmse,
                points: b2.map(|_| 100),
                seconds: b2.map(|_| 1.0),
                ..Default::default()
            },
            seed: 10_017,
            error: b2.is_none().then(|| "no points".to_string()),
        }
    }

    #[test]
    fn the_y_axis_holds_the_data_whatever_the_number_of_series() {
        // Property: the top is finite and above the data for 1 to 40 series (24, the suite with
        // 12 matchers and both patterns, once gave a negative top), and 1 without data.
        for n in 1..=40 {
            let t = y_top(2.5, n);
            assert!(t.is_finite() && t > 2.5 && t <= 5.0, "{n}: {t}");
        }
        assert_eq!(y_top(0.0, 3), 1.0);
    }

    /// A `summary.json` row written before the one metrics record (nine metric keys, a failed
    /// row's nulls) reads back into `Row` (`--report-only` on an old run): the keys it has are
    /// the scores, the ones it lacks are `None`.
    #[test]
    fn rows_of_earlier_summaries_read_back() {
        let old = r#"[
          {"case": "board_0.60m_wave_none", "object": "board", "depth_m": 0.6, "pattern": "wave",
           "bubbles": "none", "matcher": "sgm", "bad_0_5_percent": 9.0, "bad_1_percent": 3.0,
           "bad_2_percent": 1.5, "bad_4_percent": 0.5, "epe_px": 0.3, "density_percent": 91.0,
           "rmse_mm": 2.5, "points": 1234, "seconds": 0.8, "seed": 10017, "error": null},
          {"case": "board_0.60m_wave_none", "object": "board", "depth_m": 0.6, "pattern": "wave",
           "bubbles": "none", "matcher": "semi-dense", "bad_0_5_percent": null,
           "bad_1_percent": null, "bad_2_percent": null, "bad_4_percent": null, "epe_px": null,
           "density_percent": null, "rmse_mm": null, "points": null, "seconds": null,
           "seed": 10017, "error": "no points"}
        ]"#;
        let rows: Vec<Row> = serde_json::from_str(old).unwrap();
        let s = &rows[0].scores;
        assert_eq!((s.bad_2_percent, s.rmse_mm, s.points), (Some(1.5), Some(2.5), Some(1234)));
        assert_eq!((s.bad_2_all_percent, s.rmse_before_icp_mm), (None, None));
        assert_eq!(rows[1].scores, Scores::default());
        assert_eq!((rows[1].seed, rows[1].error.as_deref()), (10017, Some("no points")));
    }

    #[test]
    fn csv_has_the_header_and_empty_fields_for_a_failed_row() {
        // Property: the header is the case columns, every `Scores` field and the seed (19), and
        // every line has that many fields; a failed row keeps its identity and seed and leaves
        // the metrics empty; a missing RMSE is an empty field.
        let text =
            csv(&[row("sgm", "none", Some(1.5), None), row("semi-dense", "none", None, None)]);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(
            lines[0],
            "object,depth_m,pattern,bubbles,matcher,bad_0_5_percent,bad_1_percent,bad_2_percent,\
             bad_4_percent,bad_2_all_percent,epe_px,density_percent,rmse_mm,rmse_before_icp_mm,\
             rmse_approximate_mm,rmse_approximate_before_icp_mm,points,seconds,seed"
        );
        assert_eq!(lines.len(), 3);
        for l in &lines {
            assert_eq!(l.split(',').count(), 19, "{l}");
        }
        assert_eq!(
            lines[1],
            "board,0.60,wave,none,sgm,1.5000,1.5000,1.5000,1.5000,,1.5000,90.0000,,,,,100,1.0000,10017"
        );
        assert_eq!(lines[2], "board,0.60,wave,none,semi-dense,,,,,,,,,,,,,,10017");
    }

    #[test]
    fn group_means_skip_failed_rows_and_missing_values() {
        // Property: the mean over a group uses only the rows that have the value (exact), and
        // counts failures; groups keep the order of first appearance.
        let rows = [
            row("sgm", "none", Some(1.0), Some(2.0)),
            row("semi-dense", "none", None, None),
            row("sgm", "much-far", Some(3.0), None),
            row("semi-dense", "much-far", Some(5.0), Some(4.0)),
        ];
        let g = per_group(&rows, |r| r.matcher.clone());
        assert_eq!(g.iter().map(|g| g.key.as_str()).collect::<Vec<_>>(), ["sgm", "semi-dense"]);
        assert_eq!(
            (g[0].rows, g[0].failed, g[0].mean.bad_2_percent, g[0].mean.rmse_mm),
            (2, 0, Some(2.0), Some(2.0))
        );
        assert_eq!(
            (g[1].rows, g[1].failed, g[1].mean.bad_2_percent, g[1].mean.rmse_mm),
            (2, 1, Some(5.0), Some(4.0))
        );
        let md = markdown(
            &Meta {
                size: (64, 48),
                rig: "housing".into(),
                cases: 2,
                matchers: vec!["sgm".into(), "semi-dense".into()],
                quick: false,
                jobs: 1,
                depth_range_m: (0.25, 1.0),
                wall_seconds: 1.0,
                rendered: 2,
                render_seconds: 1.0,
                seed_rule: "test".into(),
                eraser: None,
            },
            &rows,
        );
        assert!(
            md.contains("## Per bubble condition")
                && md.contains("## Failures")
                && md.contains("no points"),
            "{md}"
        );
    }
}
