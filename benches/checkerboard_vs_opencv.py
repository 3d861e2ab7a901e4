#!/usr/bin/env python3
"""Checkerboard detection: uw (uwcore.detect_checkerboard) against OpenCV on the same renders.

Renders a 9x6-inner-corner board (10x7 squares of 30 mm, one-square white margin, top-left square
black) under random poses through an ideal 640x480 pinhole (f = 600 px), anti-aliased by 8x8
supersampling, then degrades it (Gaussian blur, light falling off across the image, Gaussian
noise, 8-bit quantisation). For each condition it reports, per detector: detection rate, RMS and
max corner error against the exact projected corners (over the detected images), and time per
image. Partly visible boards (a quarter to a half out of view) measure false accepts.

OpenCV detectors: `findChessboardCorners` (adaptive threshold + normalise) followed by
`cornerSubPix` (11x11 window, i.e. winSize (5, 5), 30 iterations / 0.001 px), and `findChessboardCornersSB`
(sector-based, sub-pixel by itself). OpenCV's corner order may be reversed relative to ours, so
its error is the smaller of the two orders; ours must match the board-tied order exactly.

With `--synth-dir DIR` it instead evaluates every `DIR/*/truth.json` calibration set written by
`uw_core::synth` (e.g. by `cargo run --release -p uw-core --example checkerboard_accuracy -- DIR`):
exact refraction through a flat port, lens distortion, water and sensor effects. Views with
corners outside the image count as partial (false accepts), the others for rate and error.

Usage: python benches/checkerboard_vs_opencv.py [--views 12] [--synth-dir DIR] [--json out.json]
(needs python/requirements-bench.txt and `maturin develop --release` for fair timings).
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import time

import cv2
import numpy as np

import uwcore

COLS, ROWS, SQUARE = 9, 6, 0.03
W, H, F = 640, 480, 600.0
K = np.array([[F, 0, (W - 1) / 2], [0, F, (H - 1) / 2], [0, 0, 1.0]])


def rodrigues(v: np.ndarray) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(v, np.float64).reshape(3, 1))[0]


def random_pose(rng: np.random.Generator, partial: bool) -> tuple[np.ndarray, np.ndarray]:
    """cam_from_board (R, t) with the board (margin included) inside the image, or, if partial,
    with 25-50% of its width out of view."""
    centre_b = np.array([(COLS + 1) * SQUARE / 2, (ROWS + 1) * SQUARE / 2, 0.0])
    while True:
        tilt_axis = rng.normal(size=2)
        tilt_axis /= np.linalg.norm(tilt_axis)
        tilt = np.radians(rng.uniform(0, 35))
        spin = rng.uniform(0, 2 * math.pi)
        r = rodrigues([tilt_axis[0] * tilt, tilt_axis[1] * tilt, 0]) @ rodrigues([0, 0, spin])
        z = rng.uniform(0.55, 0.85)
        off = np.array([rng.uniform(-0.12, 0.12) * z, rng.uniform(-0.08, 0.08) * z, z])
        t = off - r @ centre_b
        m = np.array([[-1, -1], [COLS + 2, -1], [COLS + 2, ROWS + 2], [-1, ROWS + 2]]) * SQUARE
        px = project(r, t, m)
        inside = (px[:, 0] > 2) & (px[:, 0] < W - 3) & (px[:, 1] > 2) & (px[:, 1] < H - 3)
        if not partial and inside.all():
            return r, t
        if partial:
            # Slide the board sideways until 25-50% of the inner corners leave the image.
            t2 = t + r[:, 0] * rng.choice([-1, 1]) * rng.uniform(0.14, 0.2)
            c = project(r, t2, truth_board())
            vis = ((c[:, 0] >= 0) & (c[:, 0] < W) & (c[:, 1] >= 0) & (c[:, 1] < H)).mean()
            if 0.5 <= vis <= 0.75:
                return r, t2


def truth_board() -> np.ndarray:
    c, r = np.meshgrid(np.arange(COLS), np.arange(ROWS))
    return np.stack([(c.ravel() + 1) * SQUARE, (r.ravel() + 1) * SQUARE], axis=1)


def project(r: np.ndarray, t: np.ndarray, xy: np.ndarray) -> np.ndarray:
    p = (r[:, :2] @ xy.T).T + t
    uv = (K @ p.T).T
    return uv[:, :2] / uv[:, 2:]


def render(r: np.ndarray, t: np.ndarray, n: int = 8) -> np.ndarray:
    hm = K @ np.column_stack([r[:, 0], r[:, 1], t])
    inv = np.linalg.inv(hm)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    acc = np.zeros((H, W))
    nx, ny = COLS + 1, ROWS + 1
    for sy in range(n):
        for sx in range(n):
            u = xx - 0.5 + (sx + 0.5) / n
            v = yy - 0.5 + (sy + 0.5) / n
            b = inv @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)])
            bx = (b[0] / b[2] / SQUARE).reshape(H, W)
            by = (b[1] / b[2] / SQUARE).reshape(H, W)
            on = (bx >= 0) & (by >= 0) & (bx < nx) & (by < ny)
            dark = on & ((np.floor(bx) + np.floor(by)) % 2 == 0)
            margin = (bx >= -1) & (by >= -1) & (bx < nx + 1) & (by < ny + 1)
            acc += np.where(dark, 30.0, np.where(margin, 220.0, 90.0))
    return acc / (n * n)


def degrade(img: np.ndarray, blur: float, uneven: float, noise: float, seed: int) -> np.ndarray:
    out = cv2.GaussianBlur(img, (0, 0), blur, borderType=cv2.BORDER_REPLICATE) if blur > 0 else img
    yy, xx = np.mgrid[0:H, 0:W]
    out = out * (1 - uneven * np.hypot(xx, yy) / math.hypot(W, H))
    out = out + noise * np.random.default_rng(seed).normal(size=out.shape)
    return np.clip(np.round(out), 0, 255).astype(np.uint8)


def ours(img: np.ndarray) -> np.ndarray | None:
    try:
        return uwcore.detect_checkerboard(img, COLS, ROWS)
    except uwcore.CheckerboardNotFound:
        return None


def opencv_classic(img: np.ndarray) -> np.ndarray | None:
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    ok, c = cv2.findChessboardCorners(img, (COLS, ROWS), flags=flags)
    if not ok:
        return None
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)
    # winSize is the half side: (5, 5) is the 11x11 window (OpenCV's samples use it); a larger
    # one reaches the neighbouring corners on small squares and jumps to them.
    c = cv2.cornerSubPix(img, c, (5, 5), (-1, -1), crit)
    return c.reshape(-1, 2).astype(np.float64)


def opencv_sb(img: np.ndarray) -> np.ndarray | None:
    ok, c = cv2.findChessboardCornersSB(img, (COLS, ROWS), flags=cv2.CALIB_CB_NORMALIZE_IMAGE)
    return c.reshape(-1, 2).astype(np.float64) if ok else None


DETECTORS = {"uw": ours, "opencv": opencv_classic, "opencv_sb": opencv_sb}


def errors(found: np.ndarray, truth: np.ndarray, strict: bool) -> np.ndarray:
    """Per-corner errors. `strict`: in the given order (ours must match the board-tied order).
    Otherwise the best of the grid's four flips (identity, rows reversed, columns reversed,
    both), since OpenCV does not tie its order to the board."""
    e = np.linalg.norm(found - truth, axis=1)
    if strict:
        return e
    g = found.reshape(ROWS, COLS, 2)
    flips = [g, g[::-1], g[:, ::-1], g[::-1, ::-1]]
    cands = [np.linalg.norm(f.reshape(-1, 2) - truth, axis=1) for f in flips]
    return min(cands, key=lambda x: float(x.mean()))


def run_condition(name: str, views: list, blur: float, uneven: float, noise: float) -> dict:
    res = {}
    for det, fn in DETECTORS.items():
        errs, found, secs = [], 0, 0.0
        for k, (img0, truth) in enumerate(views):
            img = degrade(img0, blur, uneven, noise, seed=1000 + k)
            t0 = time.perf_counter()
            c = fn(img)
            secs += time.perf_counter() - t0
            if c is not None and len(c) == len(truth):
                found += 1
                errs.append(errors(c, truth, strict=(det == "uw")))
        e = np.concatenate(errs) if errs else np.array([np.nan])
        res[det] = {
            "rate": found / len(views),
            "rms_px": float(np.sqrt(np.mean(e**2))),
            "max_px": float(np.max(e)),
            "ms_per_image": 1000 * secs / len(views),
        }
    row = "  ".join(
        f"{d}: {r['rate'] * 100:5.1f}% rms {r['rms_px']:.3f} max {r['max_px']:.3f} {r['ms_per_image']:6.1f} ms"
        for d, r in res.items()
    )
    print(f"{name:<28} {row}", flush=True)
    return {"condition": name, "blur": blur, "uneven": uneven, "noise": noise, **res}


def run_synth_set(set_dir: pathlib.Path) -> dict:
    """Every image of one `truth.json` set through every detector; per image: full view or not,
    and per detector found or not and its corner errors."""
    truth = json.loads((set_dir / "truth.json").read_text())
    assert truth["board"]["cols"] == COLS and truth["board"]["rows"] == ROWS
    images = []
    for v in truth["views"]:
        for side in ("left", "right"):
            img = cv2.imread(str(set_dir / v[f"{side}_image"]), cv2.IMREAD_GRAYSCALE)
            corners = v[side]["corners_px"]
            full = all(c is not None for c in corners)
            name = f"{set_dir.name}/{v[f'{side}_image']}"
            images.append((name, img, np.array(corners, np.float64) if full else None))
    per_image = []
    secs = dict.fromkeys(DETECTORS, 0.0)
    for name, img, tr in images:
        row: dict = {"image": name, "full": tr is not None}
        for det, fn in DETECTORS.items():
            t0 = time.perf_counter()
            c = fn(img)
            secs[det] += time.perf_counter() - t0
            ok = c is not None and len(c) == COLS * ROWS
            row[det] = {"found": ok}
            if ok and tr is not None:
                row[det]["errors"] = errors(c, tr, strict=(det == "uw")).tolist()
        per_image.append(row)
    res = summarise(per_image)
    for det in DETECTORS:
        res[det]["ms_per_image"] = 1000 * secs[det] / len(images)
    row = "  ".join(
        f"{d}: {r['found']:>2}/{r['full']} rms {r['rms_px']:.3f} max {r['max_px']:.3f} "
        f"fa {r['false_accept']}/{r['partial']} {r['ms_per_image']:5.0f} ms"
        for d, r in res.items()
        if d in DETECTORS
    )
    print(f"{set_dir.name:<26} {row}", flush=True)
    return {"set": set_dir.name, "images": per_image, **res}


def summarise(per_image: list[dict]) -> dict:
    """Detection counts and corner errors per detector, and how uw's detections cover
    OpenCV's: `sb_missed` = full views findChessboardCornersSB found and uw did not,
    `union_missed` = full views either OpenCV detector found and uw did not. Corner errors
    (`rms_px`, `max_px`) are over all views the detector found; `common_rms_px` over the views
    that every detector found (the fair comparison)."""
    full = [r for r in per_image if r["full"]]
    partial = [r for r in per_image if not r["full"]]
    common = [r for r in full if all(r[d]["found"] for d in DETECTORS)]
    out: dict = {}
    for det in DETECTORS:
        e = np.concatenate([r[det]["errors"] for r in full if r[det]["found"]] or [[np.nan]])
        ec = np.concatenate([r[det]["errors"] for r in common] or [[np.nan]])
        out[det] = {
            "full": len(full),
            "found": sum(r[det]["found"] for r in full),
            "rms_px": float(np.sqrt(np.mean(e**2))),
            "max_px": float(np.max(e)),
            "common_rms_px": float(np.sqrt(np.mean(ec**2))),
            "partial": len(partial),
            "false_accept": sum(r[det]["found"] for r in partial),
        }
    sb = [r for r in full if r["opencv_sb"]["found"]]
    union = [r for r in full if r["opencv"]["found"] or r["opencv_sb"]["found"]]
    out["coverage"] = {
        "common": len(common),
        "sb_found": len(sb),
        "sb_missed": [r["image"] for r in sb if not r["uw"]["found"]],
        "union_found": len(union),
        "union_missed": [r["image"] for r in union if not r["uw"]["found"]],
        "uw_only": sum(r["uw"]["found"] and r not in union for r in full),
    }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--views", type=int, default=12)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", help="write all numbers to this file")
    ap.add_argument("--synth-dir", help="evaluate the uw_core::synth sets in DIR/*/ instead")
    a = ap.parse_args()
    if a.synth_dir:
        sets = sorted(p.parent for p in pathlib.Path(a.synth_dir).glob("*/truth.json"))
        if not sets:
            raise SystemExit(f"{a.synth_dir}: no */truth.json calibration sets found")
        rows = [run_synth_set(d) for d in sets]
        everything = summarise([im for r in rows for im in r["images"]])
        cov = everything["coverage"]
        print("all sets:")
        for det in DETECTORS:
            r = everything[det]
            print(
                f"  {det:<10} found {r['found']}/{r['full']} full views, rms {r['rms_px']:.3f} "
                f"max {r['max_px']:.3f} px; on the {cov['common']} views all found: rms "
                f"{r['common_rms_px']:.3f} px; partial views accepted {r['false_accept']}/{r['partial']}"
            )
        n_union = max(cov["union_found"], 1)
        print(
            f"  uw misses {len(cov['sb_missed'])} of the {cov['sb_found']} views findChessboardCornersSB "
            f"finds and {len(cov['union_missed'])} of the {cov['union_found']} either OpenCV detector finds "
            f"({100 * (1 - len(cov['union_missed']) / n_union):.1f} % covered); uw alone finds {cov['uw_only']}"
        )
        for im in cov["union_missed"]:
            print(f"    missed: {im}")
        if a.json:
            with open(a.json, "w") as f:
                json.dump({"synth_dir": a.synth_dir, "sets": rows, "all": everything}, f, indent=1)
        return
    rng = np.random.default_rng(a.seed)
    tb = truth_board()
    views = []
    for _ in range(a.views):
        r, t = random_pose(rng, partial=False)
        views.append((render(r, t), project(r, t, tb)))
    rows = []
    for blur in [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0]:
        rows.append(run_condition(f"blur {blur}", views, blur, 0.0, 0.0))
    for noise in [2.0, 5.0, 10.0, 15.0]:
        rows.append(run_condition(f"blur 1.0 noise {noise}", views, 1.0, 0.0, noise))
    rows.append(run_condition("uneven 0.6 (blur 1)", views, 1.0, 0.6, 0.0))
    rows.append(run_condition("underwater b2 n6 u0.6", views, 2.0, 0.6, 6.0))
    rows.append(run_condition("harsh b3 n10 u0.7", views, 3.0, 0.7, 10.0))

    partial = []
    for _ in range(a.views):
        r, t = random_pose(rng, partial=True)
        partial.append((render(r, t), project(r, t, tb)))
    fa = {}
    for det, fn in DETECTORS.items():
        fa[det] = sum(fn(degrade(img, 1.0, 0.0, 2.0, 7)) is not None for img, _ in partial) / len(
            partial
        )
    print(
        "partly visible, false accepts: " + "  ".join(f"{d}: {v * 100:.0f}%" for d, v in fa.items())
    )
    if a.json:
        with open(a.json, "w") as f:
            json.dump(
                {"views": a.views, "conditions": rows, "partial_false_accept": fa}, f, indent=1
            )


if __name__ == "__main__":
    main()
