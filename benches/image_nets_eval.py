"""The segmentation U-Net and the texture restoration network on evaluation seeds, against truth
and against the classical baselines a user would try, in one run.

Usage (after `scripts/setup.sh`; the baselines need OpenCV: `pip install -r
python/requirements-bench.txt` in the environment you run this with):
    python benches/image_nets_eval.py [--seeds 6] [--out out/image_nets] [--backend ort]
        [--unet models/unet/model.onnx] [--restore models/restore/model.onnx]

Data: left rectified views of random scenes rendered by `uwcore.render_images` from the
`evaluation` split (indices 500 000+; never used by any training), 320x240, supersample 2.

Segmentation: for each scene set (`plain`: the target alone before the water; `clutter`: the
training config, other bodies of every kind, a floor and a wall behind the target lit by the same
pattern), each target (fish, head, blob) and each bubble preset (none, little-near, little-far,
much-near, much-far), `--seeds` scenes (turbidity, caustics, pattern on 70 %). Metrics per frame: IoU of the
predicted target mask and the boundary F-score (boundary pixels matched within 2 px), averaged
per target and condition. Time: `uwcore.segment` per 320x240 frame (both views in the pipeline).

Restoration: for each bubble preset, `--seeds` x 2 scenes of the restoration config (pattern on in
85 %). PSNR (peak 255) and SSIM (Gaussian window sigma 1.5, K1 0.01, K2 0.03, mean over RGB) inside
the true target mask against the clean texture (pattern off, no bubbles; same geometry, light and
noise), for the input, a median filter (3x3 and 5x5), OpenCV inpainting (`cv2.inpaint`, Telea,
radius 3) of the true bubble mask (coverage > 0.25, dilated 1 px: an oracle mask, better than a
user would have), a frequency notch of the projected pattern (peaks of the luma spectrum away
from DC, zeroed with Gaussian notches), notch + inpaint, and the network.

Writes `OUT/summary.json`, `OUT/segment.md`, `OUT/restore.md` and pictures:
`OUT/segment_examples.png` (each row: the view, and the true (green) and predicted (magenta)
boundaries) and `OUT/restore_examples.png` (each row: input, notch + inpaint, network, clean).
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import time
from typing import Any

import numpy as np

import uwcore
from uwcore.train.restore import psnr
from uwcore.train.segment import iou

KINDS = ("fish", "head", "blob")
#: Scene sets of the segmentation table: `plain` (the target before the water, no other
#: objects: the suite's and the demo's kind of scene) and `clutter` (the training config: in
#: 90 % of the scenes a screen, a floor and up to three other bodies (fish, heads, blobs, boards,
#: terrain) 15-45 cm behind the target, lit by the same pattern).
CLUTTER = {"plain": 0.0, "clutter": 0.9}
PRESETS = ("none", "little-near", "little-far", "much-near", "much-far")


# ------------------------------------------------------------------------------------ metrics


def _gauss(x: np.ndarray, sigma: float = 1.5) -> np.ndarray:
    """Separable Gaussian blur (11 taps, edge-replicated borders), numpy only."""
    r = 5
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    h, w = x.shape
    p = np.pad(x, r, mode="edge")
    y = sum(k[i] * p[:, i : i + w] for i in range(2 * r + 1))
    return sum(k[i] * y[i : i + h] for i in range(2 * r + 1))


def ssim_map(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """SSIM map of two uint8 images (mean over channels)."""
    c1, c2 = (0.01 * 255) ** 2, (0.03 * 255) ** 2
    out = []
    for ch in range(a.shape[2]):
        x, y = a[..., ch].astype(np.float64), b[..., ch].astype(np.float64)
        mx, my = _gauss(x), _gauss(y)
        sxx, syy, sxy = _gauss(x * x) - mx * mx, _gauss(y * y) - my * my, _gauss(x * y) - mx * my
        out.append(
            ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx * mx + my * my + c1) * (sxx + syy + c2))
        )
    return np.mean(out, axis=0)


def ssim(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float:
    return float(ssim_map(a, b)[mask].mean())


def _boundary(m: np.ndarray) -> np.ndarray:
    e = m.copy()
    e[1:] &= m[:-1]
    e[:-1] &= m[1:]
    e[:, 1:] &= m[:, :-1]
    e[:, :-1] &= m[:, 1:]
    return m & ~e


def _dilate(m: np.ndarray, r: int) -> np.ndarray:
    out = m.copy()
    h, w = m.shape
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            if dy * dy + dx * dx > r * r:
                continue
            src = m[max(0, -dy) : h - max(0, dy), max(0, -dx) : w - max(0, dx)]
            out[max(0, dy) : h - max(0, -dy), max(0, dx) : w - max(0, -dx)] |= src
    return out


def boundary_f(p: np.ndarray, t: np.ndarray, tol: int = 2) -> float:
    """Boundary F-score: precision = predicted boundary pixels within ``tol`` px of the true
    boundary, recall the other way round."""
    bp, bt = _boundary(p), _boundary(t)
    if not bp.any() and not bt.any():
        return 1.0
    if not bp.any() or not bt.any():
        return 0.0
    prec = float((bp & _dilate(bt, tol)).sum() / bp.sum())
    rec = float((bt & _dilate(bp, tol)).sum() / bt.sum())
    return 0.0 if prec + rec == 0 else 2 * prec * rec / (prec + rec)


# ---------------------------------------------------------------------------------- baselines


def notch(img: np.ndarray, r_dc: float = 0.06, k: float = 8.0, sigma: float = 2.0) -> np.ndarray:
    """Removes the projected pattern's periodic components: peaks of the luma's magnitude
    spectrum farther than ``r_dc`` (cycles/pixel) from DC that exceed ``k`` x the median
    magnitude at their radius are zeroed, with Gaussian notches (``sigma`` bins), in every
    channel."""
    h, w = img.shape[:2]
    luma = img.astype(np.float64) @ np.array([0.2126, 0.7152, 0.0722])
    f = np.fft.fftshift(np.fft.fft2(luma - luma.mean()))
    mag = np.abs(f)
    fy = (np.arange(h) - h // 2)[:, None] / h
    fx = (np.arange(w) - w // 2)[None, :] / w
    rad = np.hypot(fy, fx)
    rbin = np.minimum((rad * 100).astype(int), 70)
    med = np.array([np.median(mag[rbin == i]) if np.any(rbin == i) else 0 for i in range(71)])
    peaks = (mag > k * (med[rbin] + 1e-9)) & (rad > r_dc)
    # keep local maxima only
    loc = np.ones_like(peaks)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy or dx:
                loc &= mag >= np.roll(np.roll(mag, dy, 0), dx, 1)
    ys, xs = np.nonzero(peaks & loc)
    gain = np.ones((h, w))
    yy, xx = np.mgrid[0:h, 0:w]
    for y, x in zip(ys[:200], xs[:200]):
        gain *= 1 - np.exp(-((yy - y) ** 2 + (xx - x) ** 2) / (2 * sigma**2))
    out = np.empty(img.shape, np.float64)
    for c in range(3):
        ch = img[..., c].astype(np.float64)
        fc = np.fft.fftshift(np.fft.fft2(ch))
        out[..., c] = np.real(np.fft.ifft2(np.fft.ifftshift(fc * gain)))
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def baselines(img: np.ndarray, alpha: np.ndarray) -> dict[str, np.ndarray]:
    import cv2

    bmask = (_dilate(alpha > 0.25, 1)).astype(np.uint8) * 255
    inp = cv2.inpaint(np.ascontiguousarray(img), bmask, 3, cv2.INPAINT_TELEA)
    nt = notch(img)
    return {
        "median 3x3": cv2.medianBlur(np.ascontiguousarray(img), 3),
        "median 5x5": cv2.medianBlur(np.ascontiguousarray(img), 5),
        "inpaint (oracle bubble mask)": inp,
        "notch": nt,
        "notch + inpaint": cv2.inpaint(nt, bmask, 3, cv2.INPAINT_TELEA),
    }


# ------------------------------------------------------------------------------------- runs


def scene_config(base: str, kind: str | None, preset: str, clutter: float | None = None) -> Any:
    c = json.loads(getattr(uwcore.SceneConfig, base)().to_json())
    names = ("board", "fish", "head", "seabed", "blob", "terrain", "screen")
    kw = dict(zip(names, c["kind_weights"])) if kind is None else {kind: 1.0}
    return uwcore.SceneConfig(
        size=tuple(c["size"]),
        supersample=c["supersample"],
        kind_weights=kw,
        pattern_on=c["pattern_on"],
        bubble_weights={preset: 1.0},
        clutter=c["clutter"] if clutter is None else clutter,
        image_texture=c["image_texture"],
    )


def run_segment(args: argparse.Namespace, out: pathlib.Path) -> dict[str, Any]:
    rows: dict[str, Any] = {}
    examples = []
    times = []
    start = 500000
    cells = [(c, k, p) for c in CLUTTER for k in KINDS for p in PRESETS]
    for clutter, kind, preset in cells:
        seeds = list(uwcore.split_seeds("evaluation", start, args.seeds))
        start += args.seeds
        b = uwcore.render_images(
            "evaluation", seeds, config=scene_config("segmentation", kind, preset, CLUTTER[clutter])
        )
        ious, fs = [], []
        for i in range(len(b)):
            t0 = time.perf_counter()
            pred = np.asarray(uwcore.segment(b.images[i], model=args.unet, backend=args.backend))
            times.append(time.perf_counter() - t0)
            ious.append(iou(pred, b.masks[i]))
            fs.append(boundary_f(pred, b.masks[i]))
            if i == 0 and preset in ("none", "much-far"):
                examples.append((f"{kind}, {preset}", b.images[i], b.masks[i], pred))
        key = f"{clutter}/{kind}/{preset}"
        rows[key] = {
            "iou": float(np.mean(ious)),
            "iou_min": float(np.min(ious)),
            "boundary_f": float(np.mean(fs)),
            "seeds": [seeds[0], seeds[-1]],
        }
        print(
            f"segment {clutter:7s} {kind:5s} {preset:12s} IoU {rows[key]['iou']:.3f} (min {min(ious):.3f}) F {np.mean(fs):.3f}",
            flush=True,
        )
    md = ["| scenes | target | " + " | ".join(PRESETS) + " |", "|---|---|" + "---|" * len(PRESETS)]
    for clutter in CLUTTER:
        for kind in KINDS:
            md.append(
                f"| {clutter} | {kind} | "
                + " | ".join(
                    f"{rows[f'{clutter}/{kind}/{p}']['iou']:.3f} / {rows[f'{clutter}/{kind}/{p}']['boundary_f']:.3f}"
                    for p in PRESETS
                )
                + " |"
            )
    (out / "segment.md").write_text(
        f"IoU / boundary F-score (2 px), mean of {args.seeds} evaluation frames per cell\n\n"
        + "\n".join(md)
        + "\n"
    )
    _save_segment_examples(examples, out / "segment_examples.png")
    return {
        "cells": rows,
        "time_s_per_frame": {"median": float(np.median(times)), "backend": args.backend},
    }


def run_restore(args: argparse.Namespace, out: pathlib.Path) -> dict[str, Any]:
    methods = [
        "input",
        "median 3x3",
        "median 5x5",
        "inpaint (oracle bubble mask)",
        "notch",
        "notch + inpaint",
        "network",
    ]
    per: dict[str, dict[str, list[float]]] = {p: {m: [] for m in methods} for p in PRESETS}
    per_ssim: dict[str, dict[str, list[float]]] = {p: {m: [] for m in methods} for p in PRESETS}
    examples = []
    times = []
    start = 600000
    n = 2 * args.seeds
    skipped = 0
    for preset in PRESETS:
        seeds = list(uwcore.split_seeds("evaluation", start, n))
        start += n
        b = uwcore.render_images(
            "evaluation", seeds, config=scene_config("restoration", None, preset)
        )
        for i in range(len(b)):
            m = b.masks[i]
            # Too small a target, or nothing to restore (input == clean inside the mask: no
            # pattern and no bubble on it; its PSNR is infinite): left out, counted.
            if m.sum() < 200 or not np.isfinite(psnr(b.images[i], b.clean[i], m)):
                skipped += 1
                continue
            t0 = time.perf_counter()
            net = np.asarray(uwcore.restore(b.images[i], model=args.restore, backend=args.backend))
            times.append(time.perf_counter() - t0)
            outs = {
                "input": b.images[i],
                **baselines(b.images[i], b.bubble_alpha[i]),
                "network": net,
            }
            for k, v in outs.items():
                per[preset][k].append(psnr(v, b.clean[i], m))
                per_ssim[preset][k].append(ssim(v, b.clean[i], m))
            if (
                len(examples) < 4
                and (preset in ("much-near", "much-far", "none"))
                and json.loads(b.specs[i])["pattern"] != "none"
            ):
                examples.append((preset, b.images[i], outs["notch + inpaint"], net, b.clean[i]))
        print(
            f"restore {preset:12s} "
            + ", ".join(f"{k} {np.mean(v):.2f}" for k, v in per[preset].items()),
            flush=True,
        )
    table = {
        p: {
            k: {
                "psnr_db": float(np.mean(per[p][k])),
                "ssim": float(np.mean(per_ssim[p][k])),
                "frames": len(per[p][k]),
            }
            for k in methods
        }
        for p in PRESETS
    }
    allm = {
        k: {
            "psnr_db": float(np.mean([x for p in PRESETS for x in per[p][k]])),
            "ssim": float(np.mean([x for p in PRESETS for x in per_ssim[p][k]])),
        }
        for k in methods
    }
    md = ["| method | " + " | ".join(PRESETS) + " | all |", "|---|" + "---|" * (len(PRESETS) + 1)]
    for k in methods:
        md.append(
            f"| {k} | "
            + " | ".join(
                f"{table[p][k]['psnr_db']:.2f} / {table[p][k]['ssim']:.3f}" for p in PRESETS
            )
            + f" | {allm[k]['psnr_db']:.2f} / {allm[k]['ssim']:.3f} |"
        )
    best_base = max(
        (k for k in methods if k not in ("input", "network")), key=lambda k: allm[k]["psnr_db"]
    )
    gain_in = allm["network"]["psnr_db"] - allm["input"]["psnr_db"]
    gain_base = allm["network"]["psnr_db"] - allm[best_base]["psnr_db"]
    head = f"PSNR dB / SSIM inside the target mask against the clean texture, {n} evaluation frames per condition\n\nnetwork - input: {gain_in:+.2f} dB; network - best baseline ({best_base}): {gain_base:+.2f} dB\n\n"
    (out / "restore.md").write_text(head + "\n".join(md) + "\n")
    _save_restore_examples(examples, out / "restore_examples.png")
    return {
        "skipped_frames": skipped,
        "table": table,
        "all": allm,
        "best_baseline": best_base,
        "gain_over_input_db": gain_in,
        "gain_over_best_baseline_db": gain_base,
        "time_s_per_frame": {"median": float(np.median(times)), "backend": args.backend},
    }


def _save_png(rgb: np.ndarray, path: pathlib.Path) -> None:
    import cv2

    cv2.imwrite(str(path), np.ascontiguousarray(rgb[..., ::-1]))


def _save_segment_examples(ex: list[Any], path: pathlib.Path) -> None:
    rows = []
    for _, img, truth, pred in ex:
        over = img.copy()
        tb, pb = _boundary(truth), _boundary(pred)
        over[_dilate(tb, 1)] = (0, 255, 0)
        over[_dilate(pb, 1) & ~_dilate(tb, 1)] = (255, 0, 255)
        rows.append(np.concatenate([img, over], 1))
    if rows:
        _save_png(np.concatenate(rows[:6], 0), path)


def _save_restore_examples(ex: list[Any], path: pathlib.Path) -> None:
    rows = [np.concatenate([img, base, net, clean], 1) for _, img, base, net, clean in ex]
    if rows:
        _save_png(np.concatenate(rows, 0), path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--seeds",
        type=int,
        default=6,
        help="frames per cell (segmentation); restoration uses twice as many per condition",
    )
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("out/image_nets"))
    ap.add_argument(
        "--backend", default="ort", help="uw-gpu backend of the networks (auto, wgpu, ort, cpu)"
    )
    ap.add_argument("--unet", default=None, help="U-Net ONNX (default: the shipped model)")
    ap.add_argument("--restore", default=None, help="restoration ONNX (default: the shipped model)")
    ap.add_argument("--only", choices=("segment", "restore"), default=None)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    summary: dict[str, Any] = {"load_before": os.getloadavg()[0]}
    if args.only in (None, "segment"):
        summary["segment"] = run_segment(args, args.out)
    if args.only in (None, "restore"):
        summary["restore"] = run_restore(args, args.out)
    summary["load_after"] = os.getloadavg()[0]
    summary["wall_s"] = time.time() - t0
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    for f in ("segment.md", "restore.md"):
        if (args.out / f).is_file():
            print((args.out / f).read_text())


if __name__ == "__main__":
    main()
