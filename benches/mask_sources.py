"""Where the target mask comes from (truth, the U-Net, none) and which texture the mesh carries, in
the reconstruct path, on the suite's kind of scenes (640x480, the `housing` rig).

Usage:
    python benches/mask_sources.py [--bin target/release/uw-recon] [--objects fish,head,board]
        [--seeds 20000] [--backend ort] [--out /tmp/uw-mask-sources]

For every object, seed (evaluation split: 10 000+) and bubble preset it renders `uw-recon synth
scene` (0.6 m, wave pattern), then runs `uw-recon reconstruct --scene-dir` three times: `--mask
truth --texture raw` (the behaviour before the networks), `--mask unet --texture recovered` (the
shipped networks) and `--mask none --texture raw`, and `--mask truth --match-on erased` (matching on the restored
views); and `uw-recon segment` / `uw-recon restore
--scene-dir` for the networks' own scores at this size. Prints one table per preset: RMSE (mm,
after ICP), bad-2 % (inside the true mask whatever the mask used), mask IoU, seconds of the
segment, texture and match stages and in total; PSNR of the input and the restored texture inside
the true mask against `clean_left.png`.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).parent))
from bubble_presets import PRESETS, run

RUNS = {
    "truth": ["--mask", "truth", "--texture", "raw"],
    "unet": ["--mask", "unet", "--texture", "recovered"],
    "none": ["--mask", "none", "--texture", "raw"],
    "truth, erased": ["--mask", "truth", "--texture", "raw", "--match-on", "erased"],
}


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--bin", default="target/release/uw-recon")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("/tmp/uw-mask-sources"))
    ap.add_argument("--objects", default="fish,head,board")
    ap.add_argument("--seeds", default="20000")
    ap.add_argument("--depth-m", type=float, default=0.6)
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--backend", default="auto", help="--net-backend of the U-Net and the restorer")
    args = ap.parse_args()
    rows: dict[str, dict[str, list[float]]] = {p: {} for p in PRESETS}

    def add(preset: str, key: str, v: float | None) -> None:
        rows[preset].setdefault(key, []).append(float("nan") if v is None else float(v))

    for obj in args.objects.split(","):
        for seed in args.seeds.split(","):
            for preset in PRESETS:
                d = args.out / f"{obj}-s{seed}-{preset}"
                run(
                    [
                        args.bin,
                        "synth",
                        "scene",
                        "--scene",
                        obj,
                        "--depth-m",
                        str(args.depth_m),
                        "--bubbles",
                        preset,
                        "--seed",
                        seed,
                        "--size",
                        args.size,
                        "--out",
                        str(d),
                    ]
                )
                for name, flags in RUNS.items():
                    s = json.loads(
                        run(
                            [
                                args.bin,
                                "reconstruct",
                                "--scene-dir",
                                str(d),
                                "--out",
                                str(d / f"recon-{name}"),
                                "--net-backend",
                                args.backend,
                                "--json",
                                *flags,
                            ]
                        )
                    )
                    st = dict(s.get("stage_seconds", {}))
                    add(preset, f"{name}:rmse_mm", s.get("rmse_mm"))
                    add(preset, f"{name}:bad_2", s.get("bad_2_percent"))
                    add(preset, f"{name}:density", s.get("density_percent"))
                    add(preset, f"{name}:mask_iou", s.get("mask_iou"))
                    add(preset, f"{name}:seconds", s.get("seconds"))
                    for stage in ("segment", "texture", "match"):
                        add(preset, f"{name}:{stage}_s", st.get(stage, 0.0))
                seg = json.loads(
                    run(
                        [
                            args.bin,
                            "segment",
                            "--scene-dir",
                            str(d),
                            "-o",
                            str(d / "unet_mask.png"),
                            "--backend",
                            args.backend,
                            "--json",
                        ]
                    )
                )
                res = json.loads(
                    run(
                        [
                            args.bin,
                            "restore",
                            "--scene-dir",
                            str(d),
                            "-o",
                            str(d / "restored.png"),
                            "--backend",
                            args.backend,
                            "--json",
                        ]
                    )
                )
                add(preset, "segment:mask_iou", seg.get("mask_iou"))
                add(preset, "segment:boundary_f", seg.get("boundary_f_score"))
                add(preset, "restore:psnr_input_db", res.get("psnr_input_db"))
                add(preset, "restore:psnr_db", res.get("psnr_db"))
                add(preset, "restore:ssim_input", res.get("ssim_input"))
                add(preset, "restore:ssim", res.get("ssim"))
                print(
                    obj,
                    seed,
                    preset,
                    {k: round(v[-1], 3) for k, v in rows[preset].items()},
                    file=sys.stderr,
                    flush=True,
                )
    mean = {
        p: {k: float(np.nanmean(v)) if not np.all(np.isnan(v)) else None for k, v in r.items()}
        for p, r in rows.items()
    }
    f = lambda v, n=2: "n/a" if v is None else f"{v:.{n}f}"  # noqa: E731
    print(
        "| bubbles | mask | RMSE mm | bad-2 % | density % | mask IoU | segment s | texture s | match s | total s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for p in PRESETS:
        for name in RUNS:
            m = mean[p]
            print(
                f"| {p} | {name} | {f(m[name + ':rmse_mm'])} | {f(m[name + ':bad_2'])} | {f(m[name + ':density'], 1)} | {f(m[name + ':mask_iou'], 3)} | {f(m[name + ':segment_s'])} | {f(m[name + ':texture_s'])} | {f(m[name + ':match_s'])} | {f(m[name + ':seconds'])} |"
            )
    print()
    print(
        "| bubbles | U-Net IoU | boundary F | PSNR input dB | PSNR restored dB | SSIM input | SSIM restored |"
    )
    print("|---|---|---|---|---|---|---|")
    for p in PRESETS:
        m = mean[p]
        print(
            f"| {p} | {f(m['segment:mask_iou'], 3)} | {f(m['segment:boundary_f'], 3)} | {f(m['restore:psnr_input_db'])} | {f(m['restore:psnr_db'])} | {f(m['restore:ssim_input'], 3)} | {f(m['restore:ssim'], 3)} |"
        )
    (args.out / "summary.json").write_text(json.dumps(mean, indent=2) + "\n")


if __name__ == "__main__":
    main()
