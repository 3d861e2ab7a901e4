#!/usr/bin/env python3
"""Benchmark (not a test): uw's stereo calibration against OpenCV's on the same images.

For a directory of `left_NNN.png` / `right_NNN.png` pairs (as written by
`uw-recon synth calib ... --out DIR`, with `truth.json`), this runs

- OpenCV: `findChessboardCorners` + `cornerSubPix` (11x11 window) per image, `calibrateCamera`
  per camera (OpenCV's 5-coefficient model, the same as uw's) and `stereoCalibrate` with
  `CALIB_USE_INTRINSIC_GUESS` (intrinsics refined jointly, as uw does by default);
- uw: `uw-recon calibrate DIR --board ... --square-mm ... --json` (detection + calibration);

and prints both RMS reprojection errors, the time each took (same machine, same run, ratio), and,
when `truth.json` is there, the corner errors of both detectors against the exact corners and the
calibration errors against the true rig (intrinsics only for in-air sets, where a pinhole model is
exact; baseline always).

`--demo-render DIR` first writes a small in-air set (pinhole cameras with distortion, anti-aliased,
no noise) with a `truth.json` of the same layout, for when the uw renderer is not at hand.

Usage:
  .venv/bin/pip install -r python/requirements-bench.txt
  cargo build --release -p uw-recon
  python benches/calibration_vs_opencv.py DIR --board 9x6 --square-mm 25 [--demo-render]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np


def board_points(cols: int, rows: int, square_m: float) -> np.ndarray:
    return np.array(
        [[c * square_m, r * square_m, 0.0] for r in range(rows) for c in range(cols)], np.float32
    )


# --------------------------------------------------------------------------------------------
# Optional demo set (in air, pinhole + OpenCV distortion).


def demo_render(
    out: Path, cols: int, rows: int, square_m: float, views: int = 15, seed: int = 0
) -> None:
    out.mkdir(parents=True, exist_ok=True)
    w, h = 640, 480
    cams = [
        dict(
            width=w,
            height=h,
            fx=520.0,
            fy=521.5,
            cx=321.0,
            cy=238.5,
            distortion=dict(k1=-0.16, k2=0.05, p1=0.0006, p2=-0.0004, k3=0.0),
        ),
        dict(
            width=w,
            height=h,
            fx=517.0,
            fy=518.0,
            cx=317.5,
            cy=242.0,
            distortion=dict(k1=-0.15, k2=0.045, p1=-0.0005, p2=0.0003, k3=0.0),
        ),
    ]
    rvec_lr = np.array([0.004, -0.03, 0.002])
    r_lr, _ = cv2.Rodrigues(rvec_lr)  # left_from_right rotation
    t_lr = np.array([0.10, 0.001, -0.002])
    r_rl, t_rl = r_lr.T, -r_lr.T @ t_lr  # right_from_left

    def kd(c):
        k = np.array([[c["fx"], 0, c["cx"]], [0, c["fy"], c["cy"]], [0, 0, 1.0]])
        d = c["distortion"]
        return k, np.array([d["k1"], d["k2"], d["p1"], d["p2"], d["k3"]])

    # Normalised rays of 3x3 subpixels per pixel, once per camera.
    rays = []
    for c in cams:
        k, d = kd(c)
        ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
        sx = np.array([-1, 0, 1, -1, 0, 1, -1, 0, 1]) / 3.0
        sy = np.array([-1, -1, -1, 0, 0, 0, 1, 1, 1]) / 3.0
        pts = np.stack([xs[..., None] + sx, ys[..., None] + sy], -1).reshape(-1, 1, 2)
        n = cv2.undistortPoints(
            pts,
            k,
            d,
            R=None,
            P=None,
            criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12),
        )
        rays.append(n.reshape(h, w, 9, 2))

    def shade(x, y):
        i = np.floor(x / square_m).astype(int) + 1
        j = np.floor(y / square_m).astype(int) + 1
        on_margin = (i >= -1) & (i <= cols + 1) & (j >= -1) & (j <= rows + 1)
        on_squares = (i >= 0) & (j >= 0) & (i <= cols) & (j <= rows)
        v = np.full(x.shape, 120.0)
        v[on_margin] = 225.0
        black = on_squares & ((i + j) % 2 == 0)
        v[black] = 25.0
        return v

    rng = np.random.default_rng(seed)
    obj = board_points(cols, rows, square_m).astype(np.float64)
    centre = np.array([(cols - 1) / 2 * square_m, (rows - 1) / 2 * square_m, 0.0])
    truth_views = []
    k_l, d_l = kd(cams[0])
    k_r, d_r = kd(cams[1])
    while len(truth_views) < views:
        rv = rng.uniform([-0.7, -0.7, -0.4], [0.7, 0.7, 0.4])
        rot, _ = cv2.Rodrigues(rv)
        z = rng.uniform(0.4, 0.7)
        pos = np.array([rng.uniform(-0.35, 0.35) * z + 0.05, rng.uniform(-0.28, 0.28) * z, z])
        t = pos - rot @ centre
        poses = [(rot, t), (r_rl @ rot, r_rl @ t + t_rl)]
        pxs = []
        ok = True
        for (r, tt), (k, d) in zip(poses, [(k_l, d_l), (k_r, d_r)]):
            px, _ = cv2.projectPoints(obj, cv2.Rodrigues(r)[0], tt, k, d)
            px = px.reshape(-1, 2)
            ok &= bool(
                np.all(
                    (px[:, 0] > 15) & (px[:, 0] < w - 16) & (px[:, 1] > 15) & (px[:, 1] < h - 16)
                )
            )
            pxs.append(px)
        if not ok:
            continue
        idx = len(truth_views)
        rec = {
            "index": idx,
            "left_image": f"left_{idx:03d}.png",
            "right_image": f"right_{idx:03d}.png",
        }
        for side, (r, tt), ray, px in zip(["left", "right"], poses, rays, pxs):
            # Board from camera: X_b = Rᵀ (X_c - t); ray X_c = s (n, 1).
            d = np.concatenate([ray, np.ones(ray.shape[:-1] + (1,))], -1) @ r  # Rᵀ applied to rows
            o = -r.T @ tt
            s = -o[2] / d[..., 2]
            img = shade(o[0] + s * d[..., 0], o[1] + s * d[..., 1])
            img[s <= 0] = 120.0
            cv2.imwrite(str(out / rec[f"{side}_image"]), np.round(img.mean(-1)).astype(np.uint8))
            rec[side] = {
                "cam_from_board": {"rotation": r.tolist(), "translation_m": tt.tolist()},
                "corners_px": px.tolist(),
            }
        truth_views.append(rec)
    truth = {
        "format": "uw-synth-calib",
        "version": 1,
        "note": "demo set from benches/calibration_vs_opencv.py",
        "board": {"cols": cols, "rows": rows, "square_m": square_m},
        "in_air": True,
        "rig": {
            "physical": {
                "left": {"camera": cams[0]},
                "right": {"camera": cams[1]},
                "left_from_right": {"rotation": r_lr.tolist(), "translation_m": t_lr.tolist()},
            }
        },
        "views": truth_views,
    }
    (out / "truth.json").write_text(json.dumps(truth, indent=1))


# --------------------------------------------------------------------------------------------


def pairs(d: Path) -> list[str]:
    ids = sorted(p.stem[len("left_") :] for p in d.glob("left_*.png"))
    return [i for i in ids if (d / f"right_{i}.png").exists()]


def opencv_detect(path: Path, pattern: tuple[int, int]):
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    ok, c = cv2.findChessboardCorners(
        img, pattern, cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    )
    if not ok:
        return None, img.shape[::-1]
    c = cv2.cornerSubPix(
        img, c, (5, 5), (-1, -1), (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4)
    )
    return c.reshape(-1, 2).astype(np.float64), img.shape[::-1]


def align_to(c: np.ndarray, truth: list) -> tuple[np.ndarray, float, float]:
    """Picks the corner order (as is or reversed; OpenCV may start at either end) closest to the
    truth; returns it with its mean and max error over the corners the truth has."""
    t = np.array([p if p is not None else [np.nan, np.nan] for p in truth], np.float64)
    best = None
    for cand in (c, c[::-1]):
        e = np.linalg.norm(cand - t, axis=1)
        e = e[np.isfinite(e)]
        if best is None or e.mean() < best[1]:
            best = (cand, e.mean(), e.max())
    return best


def find_uw_recon(arg: str | None) -> str:
    if arg:
        return arg
    root = Path(__file__).resolve().parent.parent
    for p in (root / "target/release/uw-recon", root / "target/debug/uw-recon"):
        if p.exists():
            return str(p)
    found = shutil.which("uw-recon")
    if not found:
        sys.exit("uw-recon not found: cargo build --release -p uw-recon, or pass --uw-recon PATH")
    return found


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("dir", type=Path)
    ap.add_argument("--board", default="9x6")
    ap.add_argument("--square-mm", type=float, default=25.0)
    ap.add_argument("--uw-recon", default=None)
    ap.add_argument(
        "--demo-render", action="store_true", help="write a demo in-air set into DIR first"
    )
    ap.add_argument("--views", type=int, default=15, help="views of the demo set")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    cols, rows = (int(v) for v in a.board.lower().split("x"))
    sq = a.square_mm / 1000.0
    if a.demo_render:
        demo_render(a.dir, cols, rows, sq, a.views)
    truth = (
        json.loads((a.dir / "truth.json").read_text()) if (a.dir / "truth.json").exists() else None
    )
    tviews = {f"{v['index']:03d}": v for v in truth["views"]} if truth else {}
    ids = pairs(a.dir)
    obj = board_points(cols, rows, sq)

    # OpenCV.
    t0 = time.perf_counter()
    det = {"left": {}, "right": {}}
    size = None
    for i in ids:
        for side in ("left", "right"):
            c, size = opencv_detect(a.dir / f"{side}_{i}.png", (cols, rows))
            if c is not None:
                det[side][i] = c
    t_cv_detect = time.perf_counter() - t0
    cv_corner_err = {"left": [], "right": []}
    for side in ("left", "right"):
        for i, c in det[side].items():
            if i in tviews:
                # OpenCV's start corner is not tied to the board; align to the truth so the stereo
                # fit gets consistent orders (this favours OpenCV slightly).
                c, mean, mx = align_to(c, tviews[i][side]["corners_px"])
                det[side][i] = c
                cv_corner_err[side].append((mean, mx))
    t1 = time.perf_counter()
    cv_res = {}
    mono = {}
    for side in ("left", "right"):
        keys = sorted(det[side])
        rms, k, d, _, _ = cv2.calibrateCamera(
            [obj] * len(keys), [det[side][i].astype(np.float32) for i in keys], size, None, None
        )
        mono[side] = (k, d)
        cv_res[side] = {"rms_px": rms, "views": len(keys), "K": k, "D": d.ravel()}
    both = [i for i in ids if i in det["left"] and i in det["right"]]
    rms_s, k1, d1, k2, d2, r, t, _, _ = cv2.stereoCalibrate(
        [obj] * len(both),
        [det["left"][i].astype(np.float32) for i in both],
        [det["right"][i].astype(np.float32) for i in both],
        mono["left"][0],
        mono["left"][1],
        mono["right"][0],
        mono["right"][1],
        size,
        flags=cv2.CALIB_USE_INTRINSIC_GUESS,
        criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12),
    )
    t_cv_calib = time.perf_counter() - t1
    cv_res["stereo"] = {"rms_px": rms_s, "views": len(both)}
    cv_res["left"].update(K=k1, D=d1.ravel())
    cv_res["right"].update(K=k2, D=d2.ravel())
    cv_baseline = float(np.linalg.norm(t))

    # uw.
    with tempfile.TemporaryDirectory() as tmp:
        exe = find_uw_recon(a.uw_recon)
        t2 = time.perf_counter()
        p = subprocess.run(
            [
                exe,
                "calibrate",
                str(a.dir),
                "--board",
                a.board,
                "--square-mm",
                str(a.square_mm),
                "--out",
                str(Path(tmp) / "rig.json"),
                "--json",
            ],
            capture_output=True,
            text=True,
        )
        t_uw = time.perf_counter() - t2
    if p.returncode != 0:
        sys.exit(f"uw-recon calibrate failed: {p.stderr}")
    uw = json.loads(p.stdout)

    uw_corner_err = {"left": [], "right": []}
    try:
        import uwcore._uwcore

        for i in ids:
            if i not in tviews:
                continue
            for side in ("left", "right"):
                img = cv2.imread(str(a.dir / f"{side}_{i}.png"), cv2.IMREAD_GRAYSCALE)
                try:
                    c = uwcore._uwcore.detect_checkerboard(img, cols, rows)
                except ValueError:
                    continue
                t_px = np.array(
                    [
                        q if q is not None else [np.nan, np.nan]
                        for q in tviews[i][side]["corners_px"]
                    ]
                )
                e = np.linalg.norm(c - t_px, axis=1)
                e = e[np.isfinite(e)]
                uw_corner_err[side].append((e.mean(), e.max()))
    except ImportError:
        pass

    report = {
        "views": len(ids),
        "rms_px": {
            "opencv": {k: cv_res[k]["rms_px"] for k in ("left", "right", "stereo")},
            "uw": uw["rms_px"],
        },
        "views_used": {
            "opencv": {k: cv_res[k]["views"] for k in ("left", "right", "stereo")},
            "uw": {"stereo": len(uw["views_used"]), "rejected": len(uw["views_rejected"])},
        },
        "seconds": {
            "opencv_detect_and_calibrate": t_cv_detect + t_cv_calib,
            "opencv_calibrate_only": t_cv_calib,
            "uw_detect_and_calibrate": t_uw,
            "uw_over_opencv": t_uw / (t_cv_detect + t_cv_calib),
        },
        "baseline_mm": {"opencv": cv_baseline * 1000, "uw": uw["baseline_m"] * 1000},
    }
    for name, errs in (("opencv", cv_corner_err), ("uw", uw_corner_err)):
        allm = [m for s in errs.values() for m, _ in s]
        allx = [x for s in errs.values() for _, x in s]
        if allm:
            report.setdefault("corner_error_vs_truth_px", {})[name] = {
                "mean": float(np.mean(allm)),
                "max": float(np.max(allx)),
                "images": len(allm),
            }
    if truth:
        phys = truth["rig"].get("physical", {})
        lfr = phys.get("left_from_right")
        if lfr:
            tb = float(np.linalg.norm(lfr["translation_m"])) * 1000
            report["baseline_mm"]["truth"] = tb
            report["baseline_error_pct"] = {
                "opencv": (cv_baseline * 1000 / tb - 1) * 100,
                "uw": (uw["baseline_m"] * 1000 / tb - 1) * 100,
            }
        if truth.get("in_air"):
            errs = {}
            for side in ("left", "right"):
                cam = phys[side]["camera"]
                row = {}
                for key, (ki, kj) in {
                    "fx": (0, 0),
                    "fy": (1, 1),
                    "cx": (0, 2),
                    "cy": (1, 2),
                }.items():
                    row[key] = {
                        "truth": cam[key],
                        "opencv_err_pct": (cv_res[side]["K"][ki, kj] / cam[key] - 1) * 100,
                        "uw_err_pct": (uw[side][key] / cam[key] - 1) * 100,
                    }
                errs[side] = row
            report["intrinsics_error"] = errs
    if truth:
        # Reference: the central (pinhole) fit to the exact corners, i.e. the best any calibrator
        # can do from these views; under water it is the only "true" pinhole model there is.
        try:
            import uwcore

            full = lambda c: np.array(c) if all(p is not None for p in c) else None  # noqa: E731
            tl = [full(v["left"]["corners_px"]) for v in truth["views"]]
            tr = [full(v["right"]["corners_px"]) for v in truth["views"]]
            ref = uwcore.calibrate_stereo(obj.astype(np.float64), tl, tr, size)
            rows_ = {}
            for side in ("left", "right"):
                cam = getattr(ref.calibration, side)
                rows_[side] = {
                    key: {
                        "reference": getattr(cam, key),
                        "opencv_err_pct": (cv_res[side]["K"][ki, kj] / getattr(cam, key) - 1) * 100,
                        "uw_err_pct": (uw[side][key] / getattr(cam, key) - 1) * 100,
                    }
                    for key, (ki, kj) in {
                        "fx": (0, 0),
                        "fy": (1, 1),
                        "cx": (0, 2),
                        "cy": (1, 2),
                    }.items()
                }
            report["vs_fit_to_true_corners"] = {
                "rms_px": ref.rms_px,
                "baseline_mm": ref.baseline_m * 1000,
                **rows_,
            }
        except ImportError:
            pass
    if a.json:
        print(json.dumps(report, indent=1, default=float))
        return
    print(f"{len(ids)} pairs in {a.dir}")
    for k in ("left", "right", "stereo"):
        print(f"RMS {k:6s}: OpenCV {cv_res[k]['rms_px']:.4f} px   uw {uw['rms_px'][k]:.4f} px")
    s = report["seconds"]
    print(
        f"time (detect + calibrate): OpenCV {s['opencv_detect_and_calibrate']:.2f} s, uw {s['uw_detect_and_calibrate']:.2f} s "
        f"(uw / OpenCV = {s['uw_over_opencv']:.2f}; uw includes process start and PNG decoding)"
    )
    for name, e in report.get("corner_error_vs_truth_px", {}).items():
        print(
            f"corner error vs truth ({name}): mean {e['mean']:.4f} px, max {e['max']:.4f} px over {e['images']} images"
        )
    b = report["baseline_mm"]
    print(
        f"baseline: OpenCV {b['opencv']:.3f} mm, uw {b['uw']:.3f} mm"
        + (f", truth {b['truth']:.3f} mm" if "truth" in b else "")
    )
    for side, row in report.get("intrinsics_error", {}).items():
        print(
            "vs true camera, "
            + side
            + ": "
            + ", ".join(
                f"{k} OpenCV {v['opencv_err_pct']:+.3f} % uw {v['uw_err_pct']:+.3f} %"
                for k, v in row.items()
            )
        )
    ref = report.get("vs_fit_to_true_corners")
    if ref:
        print(
            f"reference = pinhole fit to the exact corners: RMS {ref['rms_px']:.4f} px, baseline {ref['baseline_mm']:.3f} mm"
        )
        for side in ("left", "right"):
            print(
                "vs reference, "
                + side
                + ": "
                + ", ".join(
                    f"{k} OpenCV {v['opencv_err_pct']:+.3f} % uw {v['uw_err_pct']:+.3f} %"
                    for k, v in ref[side].items()
                )
            )


if __name__ == "__main__":
    main()
