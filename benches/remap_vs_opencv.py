"""Benchmark: uwcore.remap against OpenCV's cv2.remap (INTER_LINEAR, constant 0 border).

All in this process, on the same images and the same maps: the rectification maps of the
built-in `housing` rig (central fit at 0.6 m, strong pincushion from the water), 1280x1024, and
the same maps resized to 640x480 (positions scaled to a 640x480 source) for the size the pipeline
runs at. Cases: a 1280x1024 RGB pair, 640x480 grey and RGB pairs (uint8). Against each:
`cv2.remap` on the float32 maps, and on the maps converted once by `cv2.convertMaps` to
CV_16SC2 + CV_16UC1 (OpenCV's fastest bilinear mode, 1/32 px). uwcore.remap takes the float maps
and converts them row by row on every call (the pipeline's rectifier precomputes them instead;
`cargo bench -p uw-core --bench remap` times both). Reports medians over interleaved
repetitions (wall and process CPU time), the ratios (above 1: uwcore faster) and how far the outputs differ (OpenCV
quantises positions to 1/32 px, uwcore to 1/256 px, so 8-bit results may differ by a level or two
where the image has strong gradients). The load average is printed before and after.

Usage (after `maturin develop --release` in the venv, and
`pip install -r python/requirements-bench.txt`):

    .venv/bin/python benches/remap_vs_opencv.py [--reps 30] [--threads 2] [--json]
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


def _pair(h: int, w: int, grey: bool) -> list[np.ndarray]:
    """A textured pair: smooth gradients plus fine random texture (like a projected pattern)."""
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    base = 120 + 60 * np.sin(xx / 37.0) * np.cos(yy / 29.0)
    out = []
    for _ in range(2):
        tex = rng.normal(0, 35, (h // 4, w // 4)).astype(np.float32)
        tex = cv2.resize(tex, (w, h), interpolation=cv2.INTER_CUBIC)
        img = (
            base + tex
            if grey
            else np.dstack([base + tex, base * 0.8 + tex, 255 - base + 0.5 * tex])
        )
        out.append(np.clip(img, 0, 255).astype(np.uint8))
    return out


def _scaled(mx: np.ndarray, my: np.ndarray, w: int, h: int) -> tuple[np.ndarray, np.ndarray]:
    """The maps resized to an output of w x h, positions scaled to a w x h source."""
    sh, sw = mx.shape
    rx = cv2.resize(mx, (w, h), interpolation=cv2.INTER_LINEAR) * (w / sw)
    ry = cv2.resize(my, (w, h), interpolation=cv2.INTER_LINEAR) * (h / sh)
    return np.ascontiguousarray(rx, np.float32), np.ascontiguousarray(ry, np.float32)


def _case(
    name: str, imgs: list[np.ndarray], maps: list[tuple[np.ndarray, np.ndarray]], reps: int
) -> dict:
    fixed = [cv2.convertMaps(mx, my, cv2.CV_16SC2) for mx, my in maps]
    flags = dict(interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)

    def ours() -> list[np.ndarray]:
        return [uwcore.remap(img, mx, my) for img, (mx, my) in zip(imgs, maps)]

    def opencv() -> list[np.ndarray]:
        return [cv2.remap(img, mx, my, **flags) for img, (mx, my) in zip(imgs, maps)]

    def opencv_fixed() -> list[np.ndarray]:
        return [cv2.remap(img, m1, m2, **flags) for img, (m1, m2) in zip(imgs, fixed)]

    fns = {"uwcore": ours, "cv2_float": opencv, "cv2_fixed": opencv_fixed}
    for f in fns.values():  # warm up (thread pools, page faults)
        f()
    times: dict[str, list[float]] = {k: [] for k in fns}
    cpu: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(reps):  # interleaved so that machine load affects all alike
        for k, f in fns.items():
            t0, c0 = time.perf_counter(), time.process_time()
            f()
            times[k].append(time.perf_counter() - t0)
            cpu[k].append(time.process_time() - c0)
    med = {k: statistics.median(v) for k, v in times.items()}
    # CPU time of the whole process (all threads, spinning pool threads included): less
    # sensitive than wall time to other processes taking the cores.
    cmed = {k: statistics.median(v) for k, v in cpu.items()}
    diffs = [np.abs(x.astype(np.int16) - y.astype(np.int16)) for x, y in zip(ours(), opencv())]
    return {
        "case": name,
        "uwcore_ms_per_pair": med["uwcore"] * 1e3,
        "opencv_float_maps_ms_per_pair": med["cv2_float"] * 1e3,
        "opencv_fixed_maps_ms_per_pair": med["cv2_fixed"] * 1e3,
        "ratio_opencv_float_over_uwcore": med["cv2_float"] / med["uwcore"],
        "ratio_opencv_fixed_over_uwcore": med["cv2_fixed"] / med["uwcore"],
        "uwcore_cpu_ms_per_pair": cmed["uwcore"] * 1e3,
        "opencv_float_maps_cpu_ms_per_pair": cmed["cv2_float"] * 1e3,
        "opencv_fixed_maps_cpu_ms_per_pair": cmed["cv2_fixed"] * 1e3,
        "cpu_ratio_opencv_float_over_uwcore": cmed["cv2_float"] / cmed["uwcore"],
        "cpu_ratio_opencv_fixed_over_uwcore": cmed["cv2_fixed"] / cmed["uwcore"],
        "max_abs_diff": int(max(d.max() for d in diffs)),
        "mean_abs_diff": float(np.mean([d.mean() for d in diffs])),
        "fraction_diff_gt_1": float(np.mean([(d > 1).mean() for d in diffs])),
    }


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--reps", type=int, default=30)
    ap.add_argument(
        "--threads",
        type=int,
        default=2,
        help="threads of both: cv2.setNumThreads and uwcore's pool (RAYON_NUM_THREADS)",
    )
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    cv2.setNumThreads(args.threads)
    # uwcore's rayon pool starts on its first call and reads this then: the same thread count
    # for both, whatever the machine's core count (an explicit RAYON_NUM_THREADS wins).
    os.environ.setdefault("RAYON_NUM_THREADS", str(args.threads))

    load_before = os.getloadavg()
    r = uwcore.stereo_rectify("housing", depth_m=0.6)
    big = [(r.left_map_x, r.left_map_y), (r.right_map_x, r.right_map_y)]
    h, w = big[0][0].shape
    small = [_scaled(mx, my, 640, 480) for mx, my in big]
    cases = [
        _case(f"{w}x{h} RGB", _pair(h, w, grey=False), big, args.reps),
        _case("640x480 grey", _pair(480, 640, grey=True), small, args.reps),
        _case("640x480 RGB", _pair(480, 640, grey=False), small, args.reps),
    ]
    report = {
        "maps": "rectification of built-in rig 'housing' at 0.6 m (float32); 640x480: the same, resized",
        "reps": args.reps,
        "cpu_count": os.cpu_count(),
        "uwcore_threads": int(os.environ["RAYON_NUM_THREADS"]),
        "opencv_version": cv2.__version__,
        "opencv_threads": cv2.getNumThreads(),
        "load_average_before": load_before,
        "load_average_after": os.getloadavg(),
        "cases": cases,
    }
    if args.json:
        print(json.dumps(report, indent=2))
        return
    print(
        f"maps: {report['maps']}; {args.reps} reps, OpenCV {cv2.__version__} with {cv2.getNumThreads()} threads, "
        f"{os.cpu_count()} CPUs; load average (1/5/15 min) before {load_before[0]:.2f}/{load_before[1]:.2f}/"
        f"{load_before[2]:.2f}, after {report['load_average_after'][0]:.2f}/{report['load_average_after'][1]:.2f}/"
        f"{report['load_average_after'][2]:.2f}"
    )
    for c in cases:
        print(f"{c['case']} uint8 pair:")
        print(
            f"  uwcore.remap (float maps)      {c['uwcore_ms_per_pair']:8.2f} ms/pair   "
            f"CPU {c['uwcore_cpu_ms_per_pair']:8.2f} ms"
        )
        print(
            f"  cv2.remap    (float maps)      {c['opencv_float_maps_ms_per_pair']:8.2f} ms/pair   "
            f"CPU {c['opencv_float_maps_cpu_ms_per_pair']:8.2f} ms   ratio cv2/uwcore = "
            f"{c['ratio_opencv_float_over_uwcore']:.2f} (CPU {c['cpu_ratio_opencv_float_over_uwcore']:.2f})"
        )
        print(
            f"  cv2.remap    (CV_16SC2 maps)   {c['opencv_fixed_maps_ms_per_pair']:8.2f} ms/pair   "
            f"CPU {c['opencv_fixed_maps_cpu_ms_per_pair']:8.2f} ms   ratio cv2/uwcore = "
            f"{c['ratio_opencv_fixed_over_uwcore']:.2f} (CPU {c['cpu_ratio_opencv_fixed_over_uwcore']:.2f})"
        )
        print(
            f"  outputs vs cv2 float: max |diff| = {c['max_abs_diff']}, mean |diff| = {c['mean_abs_diff']:.4f}, "
            f"{100 * c['fraction_diff_gt_1']:.3f}% of samples differ by more than 1"
        )


if __name__ == "__main__":
    main()
