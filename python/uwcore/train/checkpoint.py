"""Resumable checkpoints: the model, the optimiser, the step, every RNG state and anything else
the run needs, written atomically (a crash while saving keeps the previous checkpoint).

    ck = Checkpointer(out_dir)
    state = ck.load()                  # None on a fresh run
    if state: model.load_state_dict(state["model"]); step = state["step"]; ck.restore_rng(state)
    ...
    ck.save({"step": step, "model": model.state_dict(), "optimizer": opt.state_dict()})

:meth:`Checkpointer.save` adds the RNG states of Python, numpy and torch under ``"rng"`` (as
plain lists, so the file loads with ``torch.load(weights_only=True)``); :meth:`restore_rng`
puts them back, so a resumed run draws the same numbers as an uninterrupted one.
"""

from __future__ import annotations

import os
import pathlib
import random
from typing import Any

import numpy as np

LAST = "last.pt"


def _torch() -> Any:
    import torch

    return torch


def rng_state() -> dict[str, Any]:
    """The states of Python's ``random``, numpy's global generator and torch's CPU generator."""
    torch = _torch()
    name, keys, pos, has_gauss, cached = np.random.get_state()  # type: ignore[misc]
    py = random.getstate()
    return {
        "python": [py[0], list(py[1]), py[2]],
        "numpy": [name, np.asarray(keys).tolist(), int(pos), int(has_gauss), float(cached)],
        "torch": torch.get_rng_state(),
    }


def set_rng_state(state: dict[str, Any]) -> None:
    """Restores what :func:`rng_state` returned."""
    torch = _torch()
    v, internal, gauss = state["python"]
    random.setstate((v, tuple(internal), gauss))
    name, keys, pos, has_gauss, cached = state["numpy"]
    np.random.set_state((name, np.array(keys, dtype=np.uint32), pos, has_gauss, cached))
    torch.set_rng_state(state["torch"])


class Checkpointer:
    """Saves and loads ``out_dir/last.pt``; with ``keep_every`` steps, also keeps
    ``step_<n>.pt`` copies (for picking the best model later)."""

    def __init__(self, out_dir: str | pathlib.Path, keep_every: int | None = None) -> None:
        self.dir = pathlib.Path(out_dir)
        self.keep_every = keep_every

    @property
    def path(self) -> pathlib.Path:
        return self.dir / LAST

    def exists(self) -> bool:
        return self.path.is_file()

    def save(self, state: dict[str, Any]) -> pathlib.Path:
        """Writes ``state`` (must have an int ``"step"``) plus the RNG states; returns the path."""
        if not isinstance(state.get("step"), int):
            raise ValueError("a checkpoint state needs an int 'step'")
        torch = _torch()
        self.dir.mkdir(parents=True, exist_ok=True)
        full = {**state, "rng": rng_state()}
        tmp = self.dir / (LAST + ".tmp")
        torch.save(full, tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        tmp.replace(self.path)
        if self.keep_every and state["step"] % self.keep_every == 0:
            keep = self.dir / f"step_{state['step']}.pt"
            torch.save(full, keep)
        return self.path

    def load(self, map_location: str = "cpu") -> dict[str, Any] | None:
        """The last checkpoint, or None when there is none. A file that does not load raises
        ``RuntimeError`` naming it (delete it or pick another ``--out`` to start afresh)."""
        if not self.exists():
            return None
        torch = _torch()
        try:
            return torch.load(self.path, map_location=map_location, weights_only=True)  # type: ignore[no-any-return]
        except Exception as e:
            raise RuntimeError(
                f"{self.path}: cannot load the checkpoint ({e}); remove it to start afresh"
            ) from e

    @staticmethod
    def restore_rng(state: dict[str, Any]) -> None:
        """Restores the RNG states saved with ``state``."""
        set_rng_state(state["rng"])
