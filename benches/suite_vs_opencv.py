"""OpenCV StereoSGBM against our matchers on every case of a `uw-recon suite` output, in one run.

Usage (release builds matter for timing):
    python3 -m venv .venv-bench && .venv-bench/bin/pip install -r python/requirements.txt -r python/requirements-bench.txt
    VIRTUAL_ENV=$PWD/.venv-bench .venv-bench/bin/maturin develop --release
    cargo run --release -p uw-recon -- suite --out out/suite
    .venv-bench/bin/python benches/suite_vs_opencv.py out/suite [--repeats 3] [--threads 2] [--json]

For every case of DIR/cases.json it loads the scene's rectified pair (scenes/<case>/left_rect.png,
right_rect.png), converts it to grey exactly as the pipeline does (Rec. 709 integer luma, the
`image` crate's `grayscale`), and runs on the same pair, with the disparity range the suite's SGM
row searched (cases.json `disparity_range`; OpenCV's count rounded up to a multiple of 16):

- OpenCV StereoSGBM, 8 paths (MODE_HH), 5 paths (MODE_SGBM) and its multi-threaded 3-direction
  MODE_SGBM_3WAY (OpenCV's fastest), the whole image (OpenCV has no target mask);
- uwcore.sgm (8 paths) on the whole image, and with the rectified target mask
  (matches/<case>/mask_rect.png) cropping the work, as the pipeline runs it; the same with
  `five_paths=True` (OpenCV MODE_SGBM's directions) and `three_way=True` (MODE_SGBM_3WAY's) when
  this build has them;
- uwcore.semi_dense, when this build of uwcore has it;
- and, for accuracy only, the suite's own maps of every matcher (rows `suite_<matcher>`).

Every map is scored against scenes/<case>/disparity.pfm within the rectified target mask with the
Middlebury definitions, re-implemented here in numpy (pixels with finite ground truth inside the
mask; errors over those the matcher estimated; density = estimated share). As a check of those
definitions, the maps the Rust suite scored (matches/<case>/<matcher>.pfm) are scored again here
and compared with results.csv (largest absolute difference printed; it must be ~1e-4, the CSV's
rounding).

Writes DIR/opencv_comparison.csv (one row per case x method) and DIR/opencv_comparison.md
(means per method, and the time ratio OpenCV / ours: > 1 means we are faster).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

import uwcore

THRESHOLDS = (0.5, 1.0, 2.0, 4.0)


def read_pfm(path: Path) -> np.ndarray:
    """A one-channel PFM (`Pf`) as float32, top row first (PFM stores the bottom row first)."""
    data = path.read_bytes()
    parts = []
    pos = 0
    while len(parts) < 4:  # "Pf", width, height, scale, separated by whitespace
        while data[pos : pos + 1].isspace():
            pos += 1
        end = pos
        while not data[end : end + 1].isspace():
            end += 1
        parts.append(data[pos:end].decode())
        pos = end
    pos += 1  # the single whitespace byte after the scale
    if parts[0] != "Pf":
        raise ValueError(f"{path}: not a one-channel PFM (header {parts[0]!r})")
    w, h, scale = int(parts[1]), int(parts[2]), float(parts[3])
    dtype = "<f4" if scale < 0 else ">f4"
    img = np.frombuffer(data, dtype=dtype, count=w * h, offset=pos).reshape(h, w)
    return np.flipud(img).astype(np.float32)


def grey(path: Path) -> np.ndarray:
    """Grey as `image::imageops::grayscale`: (2126 R + 7152 G + 722 B) // 10000."""
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise FileNotFoundError(
            f"{path}: cannot read the image; run `uw-recon suite --out DIR` first"
        )
    b, g, r = (bgr[..., k].astype(np.uint32) for k in range(3))
    return ((2126 * r + 7152 * g + 722 * b) // 10000).astype(np.uint8)


def metrics(est: np.ndarray, truth: np.ndarray, mask: np.ndarray | None) -> dict[str, float]:
    """Middlebury metrics as uw_core::metrics::disparity_metrics defines them."""
    valid = np.isfinite(truth)
    if mask is not None:
        valid &= mask > 0
    n_gt = int(valid.sum())
    ok = valid & np.isfinite(est)
    n = int(ok.sum())
    # f32 difference, then f64, as the Rust code does.
    err = np.abs(est[ok].astype(np.float32) - truth[ok].astype(np.float32)).astype(np.float64)
    out: dict[str, float] = {}
    for t, name in zip(
        THRESHOLDS, ("bad_0_5_percent", "bad_1_percent", "bad_2_percent", "bad_4_percent")
    ):
        out[name] = 100.0 * float((err > t).sum()) / n if n else float("nan")
    out["epe_px"] = float(err.sum()) / n if n else float("nan")
    out["density_percent"] = 100.0 * n / n_gt if n_gt else float("nan")
    return out


def timed(f, repeats: int):
    best, out = float("inf"), None
    for _ in range(repeats):
        t = time.perf_counter()
        out = f()
        best = min(best, time.perf_counter() - t)
    return best, out


def opencv_sgbm(left: np.ndarray, right: np.ndarray, min_d: int, num_d: int, mode: int):
    num16 = (num_d + 15) // 16 * 16
    # The parameters of benches/sgm_vs_opencv.py (OpenCV's documented P1 = 8·n·b², P2 = 32·n·b²
    # for one channel and block 5); uniqueness, LR check and speckle filter as ours.
    sgbm = cv2.StereoSGBM_create(
        minDisparity=min_d,
        numDisparities=num16,
        blockSize=5,
        P1=8 * 25,
        P2=32 * 25,
        uniquenessRatio=5,
        disp12MaxDiff=1,
        speckleWindowSize=100,
        speckleRange=2,
        mode=mode,
    )

    def run():
        raw = sgbm.compute(left, right)
        d = raw.astype(np.float32) / 16.0
        d[raw <= (min_d - 1) * 16] = np.inf  # OpenCV marks invalid as (minDisparity - 1) * 16
        return d

    return run


def mean(vals):
    v = [x for x in vals if x is not None and np.isfinite(x)]
    return sum(v) / len(v) if v else float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dir", type=Path, help="output folder of `uw-recon suite`")
    ap.add_argument(
        "--repeats", type=int, default=1, help="timing: best of N runs per method and case"
    )
    ap.add_argument("--threads", type=int, default=2, help="OpenCV threads (ours use up to 2)")
    ap.add_argument("--limit", type=int, default=0, help="only the first N cases (0: all)")
    ap.add_argument("--json", action="store_true", help="print the summary as JSON")
    a = ap.parse_args()
    cases_path = a.dir / "cases.json"
    if not cases_path.is_file():
        print(
            f"error: {cases_path} not found; give the --out folder of `uw-recon suite`",
            file=sys.stderr,
        )
        return 2
    cases = json.loads(cases_path.read_text())["cases"]
    if a.limit:
        cases = cases[: a.limit]
    suite_rows = {}
    with open(a.dir / "results.csv", newline="") as f:
        for r in csv.DictReader(f):
            key = (
                f"{r['object']}_{float(r['depth_m']):.2f}m_{r['pattern']}_{r['bubbles']}",
                r["matcher"],
            )
            suite_rows[key] = r
    cv2.setNumThreads(a.threads)
    has_semi = hasattr(uwcore, "semi_dense")
    has_five = "five_paths" in (uwcore.sgm.__text_signature__ or "")
    has_three = "three_way" in (uwcore.sgm.__text_signature__ or "")

    rows = []
    max_diff = 0.0
    checked = 0
    t_start = time.perf_counter()
    for i, c in enumerate(cases):
        name = c["name"]
        scene = a.dir / "scenes" / name
        match_dir = a.dir / "matches" / name
        ranges = {m: r for m, r in c["disparity_range"] if r is not None}
        if "sgm" not in ranges:
            print(
                f"[{i + 1}/{len(cases)}] {name}: the suite has no sgm row, skipped", file=sys.stderr
            )
            continue
        min_d, num_d = ranges["sgm"]
        left, right = grey(scene / "left_rect.png"), grey(scene / "right_rect.png")
        truth = read_pfm(scene / "disparity.pfm")
        mask_path = match_dir / "mask_rect.png"
        mask = cv2.imread(str(mask_path), cv2.IMREAD_GRAYSCALE) if mask_path.is_file() else None

        # Definitions check: our metrics on the maps the Rust suite scored vs results.csv. The
        # maps also give every suite matcher's accuracy on this pair (no time: they ran in the
        # suite's process, where `seconds` is the whole reconstruction).
        suite_maps = []
        for m in ranges:
            p = match_dir / f"{m}.pfm"
            r = suite_rows.get((name, m))
            if p.is_file() and r is not None and r["bad_2_percent"]:
                ours = metrics(read_pfm(p), truth, mask)
                for k, v in ours.items():
                    max_diff = max(max_diff, abs(v - float(r[k])))
                checked += 1
                suite_maps.append(
                    {
                        "case": name,
                        "object": c["object"],
                        "depth_m": c["depth_m"],
                        "pattern": c["pattern"],
                        "bubbles": c["bubbles"],
                        "method": f"suite_{m}",
                        "min_disparity": min_d,
                        "num_disparities": num_d,
                        "seconds": float("nan"),
                        **ours,
                    }
                )

        methods = {
            "opencv_sgbm_8path": opencv_sgbm(left, right, min_d, num_d, cv2.STEREO_SGBM_MODE_HH),
            "opencv_sgbm_5path": opencv_sgbm(left, right, min_d, num_d, cv2.STEREO_SGBM_MODE_SGBM),
            "opencv_sgbm_3way": opencv_sgbm(
                left, right, min_d, num_d, cv2.STEREO_SGBM_MODE_SGBM_3WAY
            ),
            "uw_sgm_full": lambda: (
                uwcore.sgm(left, right, num_disparities=num_d, min_disparity=min_d).disparity
            ),
        }
        if mask is not None:
            methods["uw_sgm_masked"] = lambda: (
                uwcore.sgm(
                    left, right, num_disparities=num_d, min_disparity=min_d, mask=mask
                ).disparity
            )
        if has_five:
            methods["uw_sgm5_full"] = lambda: (
                uwcore.sgm(
                    left, right, num_disparities=num_d, min_disparity=min_d, five_paths=True
                ).disparity
            )
            if mask is not None:
                methods["uw_sgm5_masked"] = lambda: (
                    uwcore.sgm(
                        left,
                        right,
                        num_disparities=num_d,
                        min_disparity=min_d,
                        mask=mask,
                        five_paths=True,
                    ).disparity
                )
        if has_three:
            methods["uw_sgm3_full"] = lambda: (
                uwcore.sgm(
                    left, right, num_disparities=num_d, min_disparity=min_d, three_way=True
                ).disparity
            )
            if mask is not None:
                methods["uw_sgm3_masked"] = lambda: (
                    uwcore.sgm(
                        left,
                        right,
                        num_disparities=num_d,
                        min_disparity=min_d,
                        mask=mask,
                        three_way=True,
                    ).disparity
                )
        if has_semi:
            if mask is not None:
                methods["uw_semi_dense_masked"] = lambda: (
                    uwcore.semi_dense(
                        left, right, num_disparities=num_d, min_disparity=min_d, mask=mask
                    ).disparity
                )
            else:
                methods["uw_semi_dense_full"] = lambda: (
                    uwcore.semi_dense(
                        left, right, num_disparities=num_d, min_disparity=min_d
                    ).disparity
                )
        for method, f in methods.items():
            secs, d = timed(f, a.repeats)
            rows.append(
                {
                    "case": name,
                    "object": c["object"],
                    "depth_m": c["depth_m"],
                    "pattern": c["pattern"],
                    "bubbles": c["bubbles"],
                    "method": method,
                    "min_disparity": min_d,
                    "num_disparities": num_d,
                    "seconds": secs,
                    **metrics(d, truth, mask),
                }
            )
        rows.extend(suite_maps)
        el = time.perf_counter() - t_start
        eta = el / (i + 1) * (len(cases) - i - 1)
        print(
            f"[{i + 1}/{len(cases)}] {name}: "
            + ", ".join(
                f"{r['method']} bad-2 {r['bad_2_percent']:.2f} % {r['seconds']:.3f} s"
                for r in rows[-len(methods) - len(suite_maps) : -len(suite_maps) or None]
            )
            + f" (ETA {eta:.0f} s)",
            file=sys.stderr,
        )

    if not rows:
        print("error: no case could be compared", file=sys.stderr)
        return 1
    keys = list(rows[0].keys())
    with open(a.dir / "opencv_comparison.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    methods = list(dict.fromkeys(r["method"] for r in rows))
    summary = {}
    for m in methods:
        sel = [r for r in rows if r["method"] == m]
        summary[m] = {
            k: mean(r[k] for r in sel)
            for k in (
                "bad_0_5_percent",
                "bad_1_percent",
                "bad_2_percent",
                "bad_4_percent",
                "epe_px",
                "density_percent",
                "seconds",
            )
        }
        summary[m]["cases"] = len(sel)
    ratios = {}
    for cvm, ours in [
        ("opencv_sgbm_8path", "uw_sgm_full"),
        ("opencv_sgbm_8path", "uw_sgm_masked"),
        ("opencv_sgbm_5path", "uw_sgm5_full"),
        ("opencv_sgbm_5path", "uw_sgm5_masked"),
        ("opencv_sgbm_5path", "uw_sgm_masked"),
        ("opencv_sgbm_3way", "uw_sgm5_full"),
        ("opencv_sgbm_3way", "uw_sgm5_masked"),
        ("opencv_sgbm_3way", "uw_sgm3_full"),
        ("opencv_sgbm_3way", "uw_sgm3_masked"),
    ]:
        if cvm in summary and ours in summary:
            # Ratio of total times over the same cases: > 1 means ours is faster.
            ratios[f"{cvm}/{ours}"] = summary[cvm]["seconds"] / summary[ours]["seconds"]
    size = json.loads(cases_path.read_text()).get("size")
    out = {
        "dir": str(a.dir),
        "size": size,
        "cases": len({r["case"] for r in rows}),
        "threads_opencv": a.threads,
        "repeats": a.repeats,
        "opencv": cv2.__version__,
        "per_method": summary,
        "time_ratio_opencv_over_ours": ratios,
        "metric_check": {"maps_checked": checked, "max_abs_diff_vs_results_csv": max_diff},
        "load_average_1min_end": os.getloadavg()[0],
    }
    md = [
        f"# OpenCV StereoSGBM vs uw on the scene suite ({out['cases']} cases, {size[0]}x{size[1]})",
        "",
        f"OpenCV {cv2.__version__} with {a.threads} threads; best of {a.repeats} run(s) per case; disparity range of the suite's SGM row; "
        f"1-minute load average at the end {out['load_average_1min_end']:.2f}. "
        "Metrics within the rectified target mask (OpenCV matches the whole image; `uw_sgm_masked` crops the work to the mask as the pipeline does). "
        "`suite_*` rows score the maps the Rust suite wrote (every matcher; timed only in the suite, as whole reconstructions).",
        "",
        "| method | cases | bad-2 % | bad-1 % | bad-4 % | EPE px | density % | s/case |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for m, s in summary.items():
        secs = "-" if not np.isfinite(s["seconds"]) else f"{s['seconds']:.3f}"
        md.append(
            f"| {m} | {s['cases']} | {s['bad_2_percent']:.2f} | {s['bad_1_percent']:.2f} | {s['bad_4_percent']:.2f} | {s['epe_px']:.3f} | {s['density_percent']:.1f} | {secs} |"
        )
    md += ["", "| time ratio (OpenCV / ours; > 1: ours faster) | |", "|---|---|"]
    md += [f"| {k} | {v:.2f} |" for k, v in ratios.items()]
    md += [
        "",
        f"Metric definitions checked on {checked} maps of the Rust suite: largest |numpy - results.csv| = {max_diff:.2e}.",
        "",
    ]
    (a.dir / "opencv_comparison.md").write_text("\n".join(md))
    if a.json:
        print(json.dumps(out, indent=2))
    else:
        print("\n".join(md))
    if checked and max_diff > 1e-3:
        print(f"error: the numpy metrics differ from results.csv by {max_diff}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
