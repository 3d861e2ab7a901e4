"""Speed of the learned matchers at 640x480 with 128 disparities: uw-gpu's WGSL kernels (wgpu:
lavapipe on a machine without a GPU) against ONNX Runtime (ort), in the same run.

For each matcher and backend it times, on the fish scene of the simulator (0.6 m, 640x480):

- ``features``: ``uw-recon bench`` (feature network on both images, cost volume over 0..127 and
  winner-take-all, whole image, random weights of the same size as the shipped ones);
- ``match whole``: ``uw-recon reconstruct`` on the raw pair without masks (the match stage's time
  from ``stage_seconds``: features, cost volume and SGM aggregation over the whole image);
- ``match masked``: the same with the target masks (the network runs on the mask's box only).

It prints one table with the times and the ratio ort / wgpu (> 1: wgpu is faster), and the
machine's load average before and after (the figures are only comparable within a run).

    VIRTUAL_ENV=$PWD/.venv python benches/cnn_speed.py --bin target/release/uw-recon
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys

from bubble_presets import (
    run,
)  # the same command runner (benches/ is on sys.path when run as a script)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--bin", default="target/release/uw-recon")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("/tmp/uw-cnn-speed"))
    ap.add_argument("--matchers", default="mc-cnn-fast,ms-cnn-lin,ms-cnn-fcn")
    ap.add_argument("--backends", default="ort,wgpu")
    ap.add_argument(
        "--skip-whole-wgpu",
        action="store_true",
        help="skip the whole-image wgpu runs (minutes on lavapipe)",
    )
    args = ap.parse_args()
    scene = args.out / "fish"
    if not (scene / "rig.json").exists():
        run(
            [
                args.bin,
                "synth",
                "scene",
                "--scene",
                "fish",
                "--depth-m",
                "0.6",
                "--seed",
                "3",
                "--size",
                "640x480",
                "--out",
                str(scene),
            ]
        )
    load0 = os.getloadavg()[0]
    rows = []
    for m in args.matchers.split(","):
        for b in args.backends.split(","):
            row: dict[str, object] = {"matcher": m, "backend": b}
            bj = json.loads(
                run(
                    [
                        args.bin,
                        "bench",
                        "--net",
                        m,
                        "--backend",
                        b,
                        "--size",
                        "640x480",
                        "--disparities",
                        "128",
                        "--json",
                    ]
                )
            )
            row["features_s"] = float(
                bj["stages"]["features_left"] + bj["stages"]["features_right"]
            )
            row["bench_total_s"] = float(bj["total_seconds"])
            row["bench"] = bj
            for kind in ("whole", "masked"):
                if kind == "whole" and b == "wgpu" and args.skip_whole_wgpu:
                    continue
                cmd = [
                    args.bin,
                    "reconstruct",
                    "--rig",
                    str(scene / "rig.json"),
                    "--left",
                    str(scene / "left.png"),
                    "--right",
                    str(scene / "right.png"),
                    "--out",
                    str(args.out / f"r-{m}-{b}-{kind}"),
                    "--matcher",
                    m,
                    "--backend",
                    b,
                    "--depth-range-m",
                    "0.45:0.9",
                    "--json",
                ]
                if kind == "masked":
                    cmd += [
                        "--mask-left",
                        str(scene / "mask.png"),
                        "--mask-right",
                        str(scene / "mask_right.png"),
                    ]
                s = json.loads(run(cmd))
                row[f"match_{kind}_s"] = s["stage_seconds"]["match"]
                row[f"disparities_{kind}"] = s.get("num_disparities")
            rows.append(row)
            print(json.dumps({k: v for k, v in row.items() if k != "bench"}), file=sys.stderr)
    load1 = os.getloadavg()[0]
    print(f"load average {load0:.1f} before, {load1:.1f} after\n")
    print(
        "| matcher | backend | features of both images, whole (s) | bench total: + cost volumes + WTA (s) | match whole (s) | match masked (s) |"
    )
    print("|---|---|---|---|---|---|")
    for r in rows:
        f = lambda k: f"{r[k]:.2f}" if k in r else "-"  # noqa: E731
        print(
            f"| {r['matcher']} | {r['backend']} | {f('features_s')} | {f('bench_total_s')} | {f('match_whole_s')} | {f('match_masked_s')} |"
        )
    by = {(r["matcher"], r["backend"]): r for r in rows}
    print("\nratio ort / wgpu (> 1: wgpu faster):")
    for m in args.matchers.split(","):
        o, w = by.get((m, "ort")), by.get((m, "wgpu"))
        if o and w:
            parts = [
                f"{k}: {o[k] / w[k]:.3f}"
                for k in ("features_s", "bench_total_s", "match_whole_s", "match_masked_s")
                if k in o and k in w
            ]
            print(f"- {m}: " + ", ".join(parts))
    (args.out / "cnn_speed.json").write_text(json.dumps(rows, indent=2, default=str))


if __name__ == "__main__":
    main()
