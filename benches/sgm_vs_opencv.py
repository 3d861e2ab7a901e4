"""Census+SGM (uwcore) against OpenCV StereoSGBM on the same rectified pairs, in one process.

Usage (release build matters for timing):
    python -m venv .venv-bench && .venv-bench/bin/pip install -r python/requirements.txt -r python/requirements-bench.txt
    VIRTUAL_ENV=$PWD/.venv-bench .venv-bench/bin/maturin develop --release
    .venv-bench/bin/python benches/sgm_vs_opencv.py [--size 640x480] [--disparities 128] [--repeats 5]

The pair is a synthetic random-dot scene (a slanted plane plus a box in front of it, each with its
own texture, as a projected dot pattern gives), so the ground truth is exact. Prints times (best of
--repeats, after a warm-up call), the ratios (OpenCV time / ours: > 1 means we are faster) and
accuracy for both. Like for like: OpenCV MODE_HH (8 paths, full volume) vs our 8 paths; MODE_SGBM
(5 directions, one sweep) vs our 5-direction sweep (`five_paths=True`) and our 4 paths; and
MODE_SGBM_3WAY (OpenCV's multi-threaded 3-direction variant, its fastest) vs our 3-direction sweep
(`three_way=True`, the same directions) and our 5 directions. Also prints the 1-minute load
average before and after (timings on a shared machine need it).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import cv2
import numpy as np

import uwcore


def scene(w: int, h: int, d_max: int, seed: int = 5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    pad = d_max + 8
    tex_bg = rng.choice([40, 210], size=(h, w + pad)).astype(np.float32)
    tex_fg = rng.choice([30, 220], size=(h, w + pad)).astype(np.float32)
    tex_bg = cv2.GaussianBlur(tex_bg, (0, 0), 0.7)
    tex_fg = cv2.GaussianBlur(tex_fg, (0, 0), 0.7)
    xs = np.arange(w)
    # Slanted background: disparity from 0.25 to 0.55 of the range across the image.
    d_bg = (0.25 + 0.3 * xs / w) * d_max
    d_bg = np.broadcast_to(d_bg, (h, w)).astype(np.float32)
    fg = np.zeros((h, w), bool)
    fg[h // 4 : 3 * h // 4, w // 3 : 2 * w // 3] = True
    d_fg = 0.8 * d_max
    truth = np.where(fg, d_fg, d_bg).astype(np.float32)
    left = np.where(fg, tex_fg[:, :w], tex_bg[:, :w])
    # Right pixel xr shows the left pixel xl with xl - d(xl) = xr; nearest surface wins.
    right = np.zeros((h, w), np.float32)
    right_depth = np.full((h, w), -1.0, np.float32)
    for y in range(h):
        for x in range(w):
            d = truth[y, x]
            xr = x - d
            xi = int(round(xr))
            if 0 <= xi < w and d > right_depth[y, xi]:
                right_depth[y, xi] = d
                right[y, xi] = left[y, x]
    # Fill pixels nothing mapped to (disoccluded background) with background texture.
    hole = right_depth < 0
    xr_idx = np.broadcast_to(xs, (h, w))
    bg_src = np.clip(xr_idx + d_bg.astype(int), 0, w + pad - 1)
    right[hole] = tex_bg[np.nonzero(hole)[0], bg_src[hole]]
    return left.astype(np.uint8), right.astype(np.uint8), truth


def metrics(d: np.ndarray, truth: np.ndarray, valid_eval: np.ndarray) -> dict:
    ok = np.isfinite(d) & valid_eval
    err = np.abs(d[ok] - truth[ok])
    n_gt = int(valid_eval.sum())
    return {
        "bad_1_percent": float(100 * np.mean(err > 1)) if err.size else float("nan"),
        "bad_2_percent": float(100 * np.mean(err > 2)) if err.size else float("nan"),
        "epe_px": float(err.mean()) if err.size else float("nan"),
        "density_percent": float(100 * ok.sum() / n_gt),
    }


def timed(f, repeats: int) -> tuple[float, float, object]:
    """Best wall time over `repeats` calls after a warm-up, and the least process CPU time (all
    threads) of a call: on a loaded machine the CPU time says more about the work done."""
    out = f()  # warm-up
    best, best_cpu = float("inf"), float("inf")
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        out = f()
        best = min(best, time.perf_counter() - t)
        best_cpu = min(best_cpu, time.process_time() - c)
    return best, best_cpu, out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--disparities", type=int, default=128)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    # uwcore's rayon pool starts on its first call and reads this then: 2 threads as OpenCV's
    # below, whatever the machine's core count (an explicit RAYON_NUM_THREADS wins).
    os.environ.setdefault("RAYON_NUM_THREADS", "2")
    load_before = os.getloadavg()[0]
    w, h = map(int, a.size.split("x"))
    nd = a.disparities
    left, right, truth = scene(w, h, nd)
    valid = np.zeros((h, w), bool)
    valid[:, nd:] = True  # columns where every disparity has a right pixel

    cv2.setNumThreads(2)
    results = {
        "opencv_version": cv2.__version__,
        "opencv_num_threads": cv2.getNumThreads(),
        "uw_threads": int(os.environ["RAYON_NUM_THREADS"]),
    }
    # MODE_SGBM_3WAY is OpenCV's parallel variant (3 directions per row band, multi-threaded):
    # the fastest SGBM a user would pick.
    modes = [
        ("opencv_sgbm_hh8", cv2.STEREO_SGBM_MODE_HH),
        ("opencv_sgbm_5path", cv2.STEREO_SGBM_MODE_SGBM),
        ("opencv_sgbm_3way", cv2.STEREO_SGBM_MODE_SGBM_3WAY),
    ]
    for name, mode in modes:
        sgbm = cv2.StereoSGBM_create(
            minDisparity=0,
            numDisparities=nd,
            blockSize=5,
            P1=8 * 25,
            P2=32 * 25,
            uniquenessRatio=5,
            disp12MaxDiff=1,
            speckleWindowSize=100,
            speckleRange=2,
            mode=mode,
        )
        t, cpu, raw = timed(lambda: sgbm.compute(left, right), a.repeats)
        d = raw.astype(np.float32) / 16.0
        d[raw < 0] = np.inf
        results[name] = {"seconds": t, "cpu_seconds": cpu, **metrics(d, truth, valid)}
    results["load_average_1min_before"] = load_before
    uw_modes = [
        ("uw_sgm_8path", dict(eight_paths=True)),
        ("uw_sgm_4path", dict(eight_paths=False)),
        ("uw_sgm_5path", dict(five_paths=True)),
    ]
    if "three_way" in (uwcore.sgm.__text_signature__ or ""):
        uw_modes.append(("uw_sgm_3way", dict(three_way=True)))
    for name, kw in uw_modes:
        t, cpu, r = timed(lambda: uwcore.sgm(left, right, num_disparities=nd, **kw), a.repeats)
        d = r.disparity
        results[name] = {"seconds": t, "cpu_seconds": cpu, **metrics(d, truth, valid)}
    results["ratio_opencv_hh8_over_uw_8path"] = (
        results["opencv_sgbm_hh8"]["seconds"] / results["uw_sgm_8path"]["seconds"]
    )
    results["ratio_opencv_5path_over_uw_4path"] = (
        results["opencv_sgbm_5path"]["seconds"] / results["uw_sgm_4path"]["seconds"]
    )
    results["ratio_opencv_5path_over_uw_5path"] = (
        results["opencv_sgbm_5path"]["seconds"] / results["uw_sgm_5path"]["seconds"]
    )
    results["ratio_opencv_3way_over_uw_5path"] = (
        results["opencv_sgbm_3way"]["seconds"] / results["uw_sgm_5path"]["seconds"]
    )
    if "uw_sgm_3way" in results:
        results["ratio_opencv_3way_over_uw_3way"] = (
            results["opencv_sgbm_3way"]["seconds"] / results["uw_sgm_3way"]["seconds"]
        )
        results["cpu_ratio_opencv_3way_over_uw_3way"] = (
            results["opencv_sgbm_3way"]["cpu_seconds"] / results["uw_sgm_3way"]["cpu_seconds"]
        )
    results["load_average_1min_after"] = os.getloadavg()[0]
    results["cpu_ratio_opencv_hh8_over_uw_8path"] = (
        results["opencv_sgbm_hh8"]["cpu_seconds"] / results["uw_sgm_8path"]["cpu_seconds"]
    )
    results["cpu_ratio_opencv_5path_over_uw_5path"] = (
        results["opencv_sgbm_5path"]["cpu_seconds"] / results["uw_sgm_5path"]["cpu_seconds"]
    )
    results["size"] = a.size
    results["disparities"] = nd
    if a.json:
        print(json.dumps(results, indent=2))
    else:
        for k, v in results.items():
            print(k, v)


if __name__ == "__main__":
    main()
