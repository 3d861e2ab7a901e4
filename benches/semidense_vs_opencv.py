"""Semi-dense (ELAS-like, uwcore.semi_dense) against uwcore.sgm and OpenCV StereoSGBM on the
random-dot pair of sgm_vs_opencv.py, in one process.

Usage (release build matters for timing; same set-up as sgm_vs_opencv.py):
    VIRTUAL_ENV=$PWD/.venv-bench .venv-bench/bin/maturin develop --release
    .venv-bench/bin/python benches/semidense_vs_opencv.py [--size 640x480] [--disparities 128] [--repeats 5] [--json]

Prints, per matcher, the best wall time and the CPU time (all threads) of that call, accuracy
(bad-1/bad-2 over the pixels it claims, end-point error, density), and each matcher's time over
semi_dense's (> 1: semi_dense is faster).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

import uwcore

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sgm_vs_opencv import metrics, scene


def best_of(f, repeats: int) -> tuple[float, float, object]:
    """(best wall seconds, CPU seconds of that run, output) after one warm-up call."""
    out = f()
    best, best_cpu = float("inf"), float("nan")
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        out = f()
        wall, cpu = time.perf_counter() - t, time.process_time() - c
        if wall < best:
            best, best_cpu = wall, cpu
    return best, best_cpu, out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--disparities", type=int, default=128)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    w, h = map(int, a.size.split("x"))
    nd = a.disparities
    left, right, truth = scene(w, h, nd)
    valid = np.zeros((h, w), bool)
    valid[:, nd:] = True

    cv2.setNumThreads(2)
    runs = {
        "uw_semi_dense": lambda: uwcore.semi_dense(left, right, num_disparities=nd).disparity,
        "uw_sgm_8path": lambda: (
            uwcore.sgm(left, right, num_disparities=nd, eight_paths=True).disparity
        ),
        "uw_sgm_4path": lambda: (
            uwcore.sgm(left, right, num_disparities=nd, eight_paths=False).disparity
        ),
    }
    for name, mode in [
        ("opencv_sgbm_hh8", cv2.STEREO_SGBM_MODE_HH),
        ("opencv_sgbm_5path", cv2.STEREO_SGBM_MODE_SGBM),
    ]:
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

        def opencv(sgbm=sgbm) -> np.ndarray:
            raw = sgbm.compute(left, right)
            d = raw.astype(np.float32) / 16.0
            d[raw < 0] = np.inf
            return d

        runs[name] = opencv
    results: dict = {"size": a.size, "disparities": nd, "opencv_version": cv2.__version__}
    for name, f in runs.items():
        t, cpu, d = best_of(f, a.repeats)
        results[name] = {"seconds": t, "cpu_seconds": cpu, **metrics(d, truth, valid)}
    t_sd = results["uw_semi_dense"]["seconds"]
    for name in runs:
        results[name]["time_over_semi_dense"] = results[name]["seconds"] / t_sd
    if a.json:
        print(json.dumps(results, indent=2))
    else:
        for k, v in results.items():
            print(k, v)


if __name__ == "__main__":
    main()
