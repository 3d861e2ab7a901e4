"""Benchmark: uwcore.remap against OpenCV's cv2.remap (INTER_LINEAR, constant 0 border).

Both run in this process, on the same 1280x1024 RGB pair and the same float32 maps: the
rectification maps of the built-in `housing` rig (central fit at 0.6 m, strong pincushion from the
water). Reports the median time of each over interleaved repetitions, the ratio, and how far the
outputs differ (OpenCV quantises positions to 1/32 px, uwcore to 1/256 px, so 8-bit results may
differ by a level or two where the image has strong gradients).

Usage (after `maturin develop --release` in the venv, and
`pip install -r python/requirements-bench.txt`):

    .venv/bin/python benches/remap_vs_opencv.py [--reps 30] [--threads N] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import cv2
import numpy as np

import uwcore


def _pair(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """A textured RGB pair: smooth gradients plus fine random texture (like a projected pattern)."""
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    base = 120 + 60 * np.sin(xx / 37.0) * np.cos(yy / 29.0)
    out = []
    for _ in range(2):
        tex = rng.normal(0, 35, (h // 4, w // 4)).astype(np.float32)
        tex = cv2.resize(tex, (w, h), interpolation=cv2.INTER_CUBIC)
        img = np.dstack([base + tex, base * 0.8 + tex, 255 - base + 0.5 * tex])
        out.append(np.clip(img, 0, 255).astype(np.uint8))
    return out[0], out[1]


def _median_time(fn, reps: int) -> float:
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reps", type=int, default=30)
    ap.add_argument("--threads", type=int, default=None, help="cv2.setNumThreads (default: OpenCV's own)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.threads is not None:
        cv2.setNumThreads(args.threads)

    r = uwcore.stereo_rectify("housing", depth_m=0.6)
    maps = [(r.left_map_x, r.left_map_y), (r.right_map_x, r.right_map_y)]
    h, w = maps[0][0].shape
    left, right = _pair(h, w)
    imgs = [left, right]

    def ours() -> list[np.ndarray]:
        return [uwcore.remap(img, mx, my) for img, (mx, my) in zip(imgs, maps)]

    def opencv() -> list[np.ndarray]:
        return [
            cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            for img, (mx, my) in zip(imgs, maps)
        ]

    fixed = [cv2.convertMaps(mx, my, cv2.CV_16SC2) for mx, my in maps]

    def opencv_fixed() -> list[np.ndarray]:
        return [
            cv2.remap(img, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            for img, (m1, m2) in zip(imgs, fixed)
        ]

    for f in (ours, opencv, opencv_fixed):  # warm up (thread pools, page faults)
        f()
    t_ours, t_cv, t_cvf = [], [], []
    for _ in range(args.reps):  # interleaved so that machine load affects all alike
        t_ours.append(_median_time(ours, 1))
        t_cv.append(_median_time(opencv, 1))
        t_cvf.append(_median_time(opencv_fixed, 1))
    mo, mc, mcf = statistics.median(t_ours), statistics.median(t_cv), statistics.median(t_cvf)

    a, b = ours(), opencv()
    diffs = [np.abs(x.astype(np.int16) - y.astype(np.int16)) for x, y in zip(a, b)]
    max_diff = int(max(d.max() for d in diffs))
    mean_diff = float(np.mean([d.mean() for d in diffs]))
    frac_gt1 = float(np.mean([(d > 1).mean() for d in diffs]))

    report = {
        "image": f"{w}x{h} RGB uint8 pair",
        "maps": "rectification of built-in rig 'housing' at 0.6 m (float32)",
        "reps": args.reps,
        "cpu_count": os.cpu_count(),
        "opencv_version": cv2.__version__,
        "opencv_threads": cv2.getNumThreads(),
        "uwcore_ms_per_pair": mo * 1e3,
        "opencv_float_maps_ms_per_pair": mc * 1e3,
        "opencv_fixed_maps_ms_per_pair": mcf * 1e3,
        "ratio_opencv_over_uwcore": mc / mo,
        "ratio_opencv_fixed_over_uwcore": mcf / mo,
        "max_abs_diff": max_diff,
        "mean_abs_diff": mean_diff,
        "fraction_diff_gt_1": frac_gt1,
    }
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(f"{report['image']}, maps: {report['maps']}, {args.reps} reps, "
              f"OpenCV {cv2.__version__} with {cv2.getNumThreads()} threads, {os.cpu_count()} CPUs")
        print(f"  uwcore.remap (float maps)      {mo * 1e3:8.2f} ms/pair")
        print(f"  cv2.remap    (float maps)      {mc * 1e3:8.2f} ms/pair   ratio cv2/uwcore = {mc / mo:.2f}")
        print(f"  cv2.remap    (CV_16SC2 maps)   {mcf * 1e3:8.2f} ms/pair   ratio cv2/uwcore = {mcf / mo:.2f}")
        print(f"  outputs: max |diff| = {max_diff}, mean |diff| = {mean_diff:.4f}, "
              f"{100 * frac_gt1:.3f}% of samples differ by more than 1")


if __name__ == "__main__":
    main()
