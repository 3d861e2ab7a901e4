"""Batch processing of many recordings, in one process or on a Ray cluster.

    python -m uwcore.batch recordings/ --out results/                              # one process
    python -m uwcore.batch --ray recordings/ --out results/                        # a local Ray instance
    python -m uwcore.batch --ray --ray-address auto recordings/ --out results/     # the running cluster (RAY_ADDRESS)
    python -m uwcore.batch --ray --ray-address ray://head:10001 recordings/ --out results/
    python -m uwcore.batch recordings/ --out results/ --preset fast --matcher ms-cnn-fcn --set cloud.outlier_k=8

Every recording (`*.mcap` in the folder, or files given one by one) is split into segments of
`--segment-pairs` pairs; each segment is one task that runs `uwcore.process_recording_json`
(the same processor and pipeline as `uw-recon process`) on its range of pair indices. The
pipeline is one configuration (`uwcore.pipeline_config`: `--preset`, `--config FILE.toml`, then
the flags, as `uw-recon process` layers them), resolved once here and handed to every task, so
`python -m uwcore.batch` and `uw-recon process` with the same flags run the same stages. Pairing
is deterministic, so the segments of a recording together hold exactly the pairs of a single
run over it, with the same results frame for frame. Outputs, in `--out`:

- `<recording>/segment_<first>.mcap`: the results of each segment (Foxglove schemas);
- `<recording>.json`: the merged per-pair records (index, stamps, points, disparity digest,
  scores) and counts;
- `summary.json`: every recording's counts.

Each task uses `--cpus-per-task` CPUs (it asks Ray for that many and limits its thread pool to
them with `RAYON_NUM_THREADS`). On a cluster, every node needs `uwcore` installed in the Python
environment its workers run (`pip install` the wheel, or a Ray `runtime_env`), and the
recordings and `--out` on a path every node sees (a shared file system).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import uwcore


def count_pairs(recording: str) -> int:
    """Pairs in a recording (reads it without reconstructing anything)."""
    s = json.loads(
        uwcore.process_recording_json(recording, None, first_pair=0, max_pairs=0, score=False)
    )
    return int(s["pairs"])


def process_segment(
    recording: str,
    output: str | None,
    first_pair: int,
    max_pairs: int,
    config: dict[str, Any],
    score: bool,
) -> dict[str, Any]:
    """Processes pairs first_pair .. first_pair + max_pairs of a recording through the pipeline
    `config` describes (a dict of `uwcore.pipeline_config`); returns its summary."""
    if output is not None:
        Path(output).parent.mkdir(parents=True, exist_ok=True)
    return json.loads(
        uwcore.process_recording_json(
            recording,
            output,
            first_pair=first_pair,
            max_pairs=max_pairs,
            score=score,
            config=config,
        )
    )


def plan(recordings: list[str], segment_pairs: int) -> list[tuple[str, int, int]]:
    """(recording, first pair, pairs) of every segment."""
    segments = []
    for r in recordings:
        n = count_pairs(r)
        for first in range(0, n, segment_pairs):
            segments.append((r, first, min(segment_pairs, n - first)))
    return segments


def merge(recording: str, parts: list[dict[str, Any]]) -> dict[str, Any]:
    """One recording's segment summaries as one: frames in pair order, counts summed."""
    frames = sorted((f for p in parts for f in p["frames"]), key=lambda f: f["index"])
    rmse = [f["rmse_mm"] for f in frames if f.get("rmse_mm") is not None]
    seconds = sum(p["seconds"] for p in parts)
    return {
        "recording": recording,
        "pairs": parts[0]["pairs"] if parts else 0,
        "processed": sum(p["processed"] for p in parts),
        "failed": sum(p["failed"] for p in parts),
        "failures": [x for p in parts for x in p["failures"]],
        # Segments cut short by a failed device (their later pairs were not tried).
        "stopped": [p["stopped"] for p in parts if p.get("stopped")],
        "segments": len(parts),
        "task_seconds": seconds,
        "rmse_mm": sum(rmse) / len(rmse) if rmse else None,
        "frames": frames,
    }


def run(
    recordings: list[str],
    out: Path,
    *,
    ray_address: str | None = None,
    segment_pairs: int = 30,
    config: dict[str, Any] | None = None,
    score: bool = True,
    cpus_per_task: int = 1,
) -> dict[str, Any]:
    """Runs the batch; `ray_address` None: in this process, "local": a new local Ray instance,
    else the address of an existing cluster ("auto", "ray://host:10001"). `config`: the
    pipeline (a dict of `uwcore.pipeline_config`; None: the defaults)."""
    out.mkdir(parents=True, exist_ok=True)
    cfg = uwcore.pipeline_config(config=config) if config is not None else uwcore.pipeline_config()
    segments = plan(recordings, segment_pairs)
    t0 = time.monotonic()

    def target(r: str, first: int) -> str:
        return str(out / Path(r).stem / f"segment_{first:06d}.mcap")

    if ray_address is None:
        results = [process_segment(r, target(r, f), f, n, cfg, score) for r, f, n in segments]
    else:
        import ray

        env = {"env_vars": {"RAYON_NUM_THREADS": str(cpus_per_task)}}
        if ray_address == "local":
            ray.init(
                num_cpus=os.cpu_count(),
                include_dashboard=False,
                runtime_env=env,
                log_to_driver=False,
            )
        else:
            ray.init(address=ray_address, runtime_env=env, log_to_driver=False)
        try:
            task = ray.remote(num_cpus=cpus_per_task)(process_segment)
            results = ray.get(
                [task.remote(r, target(r, f), f, n, cfg, score) for r, f, n in segments]
            )
        finally:
            ray.shutdown()
    by_rec: dict[str, list[dict[str, Any]]] = {r: [] for r in recordings}
    for (r, _, _), s in zip(segments, results):
        by_rec[r].append(s)
    merged = {}
    for r, parts in by_rec.items():
        m = merge(r, parts)
        (out / f"{Path(r).stem}.json").write_text(json.dumps(m, indent=1) + "\n")
        merged[r] = {k: v for k, v in m.items() if k != "frames"}
    summary = {
        "recordings": merged,
        "segments": len(segments),
        "seconds": time.monotonic() - t0,
        "ray": ray_address,
        "config": cfg,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    return summary


def pipeline_config_of(a: argparse.Namespace) -> dict[str, Any]:
    """The pipeline the flags describe: `--preset`, `--config`, then the flags and `--set`s."""
    settings: dict[str, Any] = {}
    for k in ("matcher", "mask", "texture", "match_on"):
        if getattr(a, k) is not None:
            settings[k] = getattr(a, k)
    if a.depth_range_m is not None:
        lo, sep, hi = a.depth_range_m.partition(":")
        if not sep:
            raise ValueError(
                f"--depth-range-m {a.depth_range_m}: expected MIN:MAX in metres, e.g. 0.3:1.0"
            )
        settings["depth_range_m"] = (float(lo), float(hi))
    nested: dict[str, Any] = {}
    for item in a.set:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--set {item}: expected KEY=VALUE, e.g. cloud.outlier_k=8")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        node = nested
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    base: dict[str, Any] = uwcore.pipeline_config(preset=a.preset, config=a.config)
    _merge(base, nested)
    return dict(uwcore.pipeline_config(config=base, **settings))


def _merge(base: dict[str, Any], over: dict[str, Any]) -> None:
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(base.get(k), dict):
            _merge(base[k], v)
        else:
            base[k] = v


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m uwcore.batch", description=__doc__.split("\n\n")[0])
    p.add_argument("inputs", nargs="+", help="a folder of .mcap recordings, or recordings")
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.add_argument(
        "--ray", action="store_true", help="run on Ray (a new local instance unless --ray-address)"
    )
    p.add_argument(
        "--ray-address",
        metavar="ADDRESS",
        help="with --ray: the cluster's address (auto, ray://host:10001)",
    )
    p.add_argument("--segment-pairs", type=int, default=30, help="pairs per task (default 30)")
    p.add_argument(
        "--preset", help="pipeline preset: " + ", ".join(n for n, _ in uwcore.pipeline_presets())
    )
    p.add_argument(
        "--config", type=Path, help="a TOML file of pipeline settings (as uw-recon --config)"
    )
    p.add_argument(
        "--matcher",
        help="sgm, sgm-5, sgm-3, semi-dense, sweep, mc-cnn-fast, ms-cnn-lin or ms-cnn-fcn (default sgm)",
    )
    p.add_argument(
        "--mask", help="auto (the recording's masks, else the U-Net), unet, truth or none"
    )
    p.add_argument("--texture", help="recovered or raw")
    p.add_argument(
        "--match-on", choices=["raw", "erased"], help="match the views as captured or erased"
    )
    p.add_argument("--depth-range-m", help="MIN:MAX, metres (default 0.3:1.0)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="any setting by its dotted key (cloud.outlier_k=8); VALUE is JSON or a string",
    )
    p.add_argument(
        "--no-score", action="store_true", help="do not score against the recordings' ground truth"
    )
    p.add_argument("--cpus-per-task", type=int, default=1, help="CPUs per task (default 1)")
    a = p.parse_args(argv)
    if a.segment_pairs < 1:
        p.error("--segment-pairs must be at least 1")
    recs: list[str] = []
    for i in a.inputs:
        path = Path(i)
        if path.is_dir():
            recs.extend(str(x) for x in sorted(path.glob("*.mcap")))
        elif path.is_file():
            recs.append(str(path))
        else:
            p.error(f"{i}: no such file or folder")
    if not recs:
        p.error("no .mcap recordings found")
    if a.ray_address and not a.ray:
        p.error("--ray-address is for --ray")
    try:
        cfg = pipeline_config_of(a)
    except (ValueError, uwcore.UwError, OSError) as e:
        p.error(str(e))
    ray_address = (a.ray_address or "local") if a.ray else None
    s = run(
        recs,
        a.out,
        ray_address=ray_address,
        segment_pairs=a.segment_pairs,
        config=cfg,
        score=not a.no_score,
        cpus_per_task=a.cpus_per_task,
    )
    print(json.dumps(s, indent=1))
    return 0 if all(r["failed"] == 0 for r in s["recordings"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
