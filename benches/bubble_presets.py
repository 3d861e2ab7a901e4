"""How much of the target each bubble preset covers, and how much it hurts SGM.

For every object, seed and preset it renders `uw-recon synth scene` (640x480 by default) and
reconstructs it with `uw-recon reconstruct --scene-dir DIR --json` (SGM), then reports per preset:

- ``changed_in %`` / ``changed_out %``: pixels of the raw left image inside / outside the target
  mask whose grey value (mean of R, G, B) differs by more than 10 levels from the same scene
  rendered with ``--bubbles none`` (the measure of issue 9);
- ``covered %``: target pixels whose bubble coverage (``bubble_alpha_left.png``, the fraction of the
  pixel's samples that see a bubble) is at least 0.5 (renders that do not write this file: n/a);
- SGM's ``bad_2_percent`` and ``rmse_mm`` (means over the scenes).

Needs only numpy (PNG decoding with zlib).

    python benches/bubble_presets.py --bin target/release/uw-recon --out /tmp/bubbles
"""

from __future__ import annotations

import argparse
import json
import pathlib
import subprocess
import sys
import zlib

import numpy as np

PRESETS = ["none", "little-near", "little-far", "much-near", "much-far"]


def read_png(path: pathlib.Path) -> np.ndarray:
    """8-bit grey or RGB, non-interlaced PNG (what uw writes) as (H, W) or (H, W, 3) uint8."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", path
    pos, idat, w = 8, b"", 0
    while pos < len(data):
        n = int.from_bytes(data[pos : pos + 4], "big")
        kind = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + n]
        if kind == b"IHDR":
            w, h = int.from_bytes(body[:4], "big"), int.from_bytes(body[4:8], "big")
            depth, ctype, interlace = body[8], body[9], body[12]
            assert depth == 8 and ctype in (0, 2) and interlace == 0, (path, depth, ctype)
            ch = 3 if ctype == 2 else 1
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    raw = zlib.decompress(idat)
    stride = w * ch
    out = np.zeros((h, stride), np.uint8)
    prev = np.zeros(stride, np.int32)
    for y in range(h):
        f = raw[y * (stride + 1)]
        line = np.frombuffer(raw, np.uint8, stride, y * (stride + 1) + 1).astype(np.int32)
        cur = np.zeros(stride, np.int32)
        if f == 0:
            cur = line
        elif f == 2:
            cur = (line + prev) & 255
        else:
            for x in range(stride):
                a = cur[x - ch] if x >= ch else 0
                b = prev[x]
                c = prev[x - ch] if x >= ch else 0
                if f == 1:
                    p = a
                elif f == 3:
                    p = (a + b) // 2
                else:
                    pa, pb, pc = abs(b - c), abs(a - c), abs(a + b - 2 * c)
                    p = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
                cur[x] = (line[x] + p) & 255
        out[y] = cur
        prev = cur
    return out.reshape(h, w, ch) if ch == 3 else out


def run(cmd: list[str]) -> str:
    r = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if r.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed:\n{r.stderr}")
    return r.stdout


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--bin", default="target/release/uw-recon")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("/tmp/uw-bubble-presets"))
    ap.add_argument("--objects", default="fish,board,head")
    ap.add_argument("--seeds", default="0,1,2,3")
    ap.add_argument("--depth-m", type=float, default=0.6)
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--no-sgm", action="store_true", help="coverage only")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows: dict[str, list[dict[str, float]]] = {p: [] for p in PRESETS}
    for obj in args.objects.split(","):
        for seed in args.seeds.split(","):
            base = None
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
                img = read_png(d / "left.png").astype(np.float64).mean(axis=2)
                mask = read_png(d / "mask.png") == 255
                row: dict[str, float] = {}
                if base is None:
                    base = img
                diff = np.abs(img - base) > 10
                row["changed_in"] = 100 * diff[mask].mean()
                row["changed_out"] = 100 * diff[~mask].mean() if (~mask).any() else float("nan")
                alpha = d / "bubble_alpha_left.png"
                row["covered"] = (
                    100 * (read_png(alpha)[mask] >= 128).mean() if alpha.exists() else float("nan")
                )
                if not args.no_sgm:
                    s = json.loads(
                        run(
                            [
                                args.bin,
                                "reconstruct",
                                "--scene-dir",
                                str(d),
                                "--out",
                                str(d / "recon"),
                                "--json",
                            ]
                        )
                    )
                    row["bad_2"] = s["bad_2_percent"]
                    row["rmse_mm"] = s["rmse_mm"] if s["rmse_mm"] is not None else float("nan")
                rows[preset].append(row)
                print(obj, seed, preset, {k: round(v, 3) for k, v in row.items()}, file=sys.stderr)
    summary = {
        p: {
            k: float(np.nanmean([r[k] for r in rs]))
            if not all(np.isnan(r[k]) for r in rs)
            else None
            for k in rs[0]
        }
        for p, rs in rows.items()
    }
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        keys = list(summary["none"])
        print("| preset | " + " | ".join(keys) + " |")
        print("|---" * (len(keys) + 1) + "|")
        for p, s in summary.items():
            print(
                f"| {p} | "
                + " | ".join("n/a" if s[k] is None else f"{s[k]:.2f}" for k in keys)
                + " |"
            )


if __name__ == "__main__":
    main()
