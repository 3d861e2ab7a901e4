"""The loss/metric log of a run (``log.csv`` and ``log.jsonl`` in the run folder) and a PNG of
its curves (``curves.png``, matplotlib).

Rows are ``{"step": int, <metric>: float, ...}``; different rows may carry different metrics
(training loss every few steps, validation accuracy every epoch). A resumed run opens the same
log and drops rows after the checkpoint's step (:meth:`MetricsLog.truncate`), so the log has no
duplicates.
"""

from __future__ import annotations

import csv
import json
import math
import pathlib
from collections.abc import Iterable, Sequence
from typing import Any

CSV_FILE = "log.csv"
JSONL_FILE = "log.jsonl"
CURVES_FILE = "curves.png"


class MetricsLog:
    """Append-only metric rows, mirrored to CSV and JSON lines."""

    def __init__(self, out_dir: str | pathlib.Path) -> None:
        self.dir = pathlib.Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.rows: list[dict[str, Any]] = []
        p = self.dir / JSONL_FILE
        if p.is_file():
            for i, line in enumerate(p.read_text().splitlines()):
                if line.strip():
                    try:
                        self.rows.append(json.loads(line))
                    except json.JSONDecodeError as e:
                        raise ValueError(
                            f"{p}:{i + 1}: not a JSON row ({e}); the log is damaged"
                        ) from e

    def append(self, step: int, **metrics: float) -> None:
        """Adds a row and writes it to both files."""
        row: dict[str, Any] = {"step": int(step), **{k: float(v) for k, v in metrics.items()}}
        self.rows.append(row)
        with open(self.dir / JSONL_FILE, "a") as f:
            f.write(json.dumps(row) + "\n")
        self._write_csv()

    def truncate(self, step: int) -> None:
        """Drops the rows after ``step`` (resuming from a checkpoint at ``step``)."""
        self.rows = [r for r in self.rows if r["step"] <= step]
        with open(self.dir / JSONL_FILE, "w") as f:
            for r in self.rows:
                f.write(json.dumps(r) + "\n")
        self._write_csv()

    def keys(self) -> list[str]:
        """Metric names in order of first appearance (without ``step``)."""
        seen: dict[str, None] = {}
        for r in self.rows:
            for k in r:
                if k != "step":
                    seen.setdefault(k)
        return list(seen)

    def series(self, key: str) -> tuple[list[int], list[float]]:
        """``(steps, values)`` of one metric."""
        pts = [(r["step"], r[key]) for r in self.rows if key in r]
        return [p[0] for p in pts], [p[1] for p in pts]

    def _write_csv(self) -> None:
        cols = ["step", *self.keys()]
        tmp = self.dir / (CSV_FILE + ".tmp")
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=cols, restval="")
            w.writeheader()
            w.writerows(self.rows)
        tmp.replace(self.dir / CSV_FILE)


def plot_curves(
    log: MetricsLog,
    path: str | pathlib.Path | None = None,
    title: str = "",
    groups: Sequence[Iterable[str]] | None = None,
) -> pathlib.Path:
    """Draws the log's metrics against the step into a PNG (default ``curves.png`` in the run
    folder): one panel per group (default: losses on a log scale, then everything else), and
    returns its path. Needs matplotlib (in ``python/requirements-train.txt``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = log.keys()
    if groups is None:
        losses = [k for k in keys if "loss" in k]
        others = [k for k in keys if "loss" not in k]
        groups = [g for g in (losses, others) if g]
    groups = [list(g) for g in groups]
    out = pathlib.Path(path) if path is not None else log.dir / CURVES_FILE
    fig, axes = plt.subplots(
        len(groups) or 1, 1, figsize=(7, 3 * max(1, len(groups))), squeeze=False
    )
    for ax, g in zip(axes[:, 0], groups or [[]]):
        for k in g:
            xs, ys = log.series(k)
            ax.plot(xs, ys, label=k, marker="." if len(xs) < 30 else None)
        if g and all("loss" in k for k in g):
            vals = [v for k in g for v in log.series(k)[1]]
            if vals and min(vals) > 0 and all(math.isfinite(v) for v in vals):
                ax.set_yscale("log")
        ax.set_xlabel("step")
        ax.grid(True, alpha=0.3)
        if g:
            ax.legend()
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
