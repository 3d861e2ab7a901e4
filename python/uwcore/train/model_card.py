"""Model cards: what every shipped weight file carries beside it (``<name>.md`` and
``<name>.card.json``): the data (splits, seeds, scene config), the command, epochs and steps,
wall time, the metrics, the date, the versions and the files' SHA-256.
"""

from __future__ import annotations

import datetime
import json
import pathlib
import platform
import subprocess
from dataclasses import asdict, dataclass, field
from typing import Any


def _git_commit() -> str | None:
    try:
        r = subprocess.run(
            ["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=False, timeout=5
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    return (r.stdout.strip() or None) if r.returncode == 0 else None


@dataclass
class ModelCard:
    """One trained model; ``data`` maps a role (``train``, ``validation``, ``evaluation``) to a
    description of its seeds (e.g. ``DataSeeds.to_dict()``)."""

    name: str
    task: str
    command: str
    data: dict[str, Any]
    epochs: float
    steps: int
    wall_time_s: float
    metrics: dict[str, float]
    config: dict[str, Any] = field(default_factory=dict)
    files: dict[str, str] = field(default_factory=dict)
    notes: str = ""
    date: str = field(
        default_factory=lambda: datetime.datetime.now(datetime.timezone.utc).isoformat(
            timespec="seconds"
        )
    )
    versions: dict[str, str | None] = field(default_factory=dict)
    #: Process CPU time of the training (all sittings), where it was measured.
    cpu_time_s: float | None = None
    #: Figures shipped beside the card, ``{file name: caption}`` (e.g. the validation curve).
    figures: dict[str, str] = field(default_factory=dict)

    def markdown(self) -> str:
        """The card as Markdown."""
        lines = [
            f"# {self.name}",
            "",
            f"Task: {self.task}. Trained {self.date}.",
            "",
            "## Command",
            "",
            "```",
            self.command,
            "```",
            "",
            "## Data",
            "",
        ]
        for role, d in self.data.items():
            lines.append(f"- {role}: {json.dumps(d, sort_keys=True)}")
        lines += [
            "",
            "## Training",
            "",
            f"- epochs: {self.epochs:g}",
            f"- steps: {self.steps}",
            f"- wall time: {self.wall_time_s:.0f} s ({self.wall_time_s / 60:.1f} min)",
        ]
        if self.cpu_time_s is not None:
            lines.append(f"- CPU time: {self.cpu_time_s:.0f} s ({self.cpu_time_s / 3600:.2f} h)")
        lines += [f"- {caption}: ![{caption}]({name})" for name, caption in self.figures.items()]
        lines.append("")
        lines += ["## Metrics", "", "| metric | value |", "|---|---|"]
        lines += [f"| {k} | {v:.6g} |" for k, v in self.metrics.items()]
        if self.files:
            lines += ["", "## Files", ""] + [f"- `{k}`: sha256 {v}" for k, v in self.files.items()]
        lines += ["", "## Versions", ""] + [f"- {k}: {v}" for k, v in self.versions.items()]
        if self.config:
            lines += [
                "",
                "## Config",
                "",
                "```json",
                json.dumps(self.config, indent=2, sort_keys=True),
                "```",
            ]
        if self.notes:
            lines += ["", "## Notes", "", self.notes]
        return "\n".join(lines) + "\n"


def write_model_card(
    card: ModelCard, out_dir: str | pathlib.Path, stem: str | None = None
) -> tuple[pathlib.Path, pathlib.Path]:
    """Writes ``<stem>.md`` and ``<stem>.card.json`` (stem: the card's name) into ``out_dir``;
    fills in the versions (Python, torch, uwcore, git commit) where missing. Returns both paths."""
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = stem or card.name
    v = dict(card.versions)
    v.setdefault("python", platform.python_version())
    try:
        import torch

        v.setdefault("torch", torch.__version__)
    except ImportError:
        v.setdefault("torch", None)
    try:
        import uwcore

        v.setdefault("uwcore", uwcore.__version__)
    except ImportError:
        v.setdefault("uwcore", None)
    v.setdefault("git_commit", _git_commit())
    card.versions = v
    md = out / f"{stem}.md"
    js = out / f"{stem}.card.json"
    md.write_text(card.markdown())
    js.write_text(json.dumps(asdict(card), indent=2, sort_keys=True) + "\n")
    return md, js


def read_model_card(path: str | pathlib.Path) -> ModelCard:
    """Reads a ``.card.json`` back."""
    return ModelCard(**json.loads(pathlib.Path(path).read_text()))
