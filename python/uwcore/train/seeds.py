"""Fixed, recorded seeds: one seed for every random number generator of a run, and the data
seeds of the simulator's splits.

The simulator's seed splits (``uwcore.split_range``) are disjoint: ``train`` 1 000 000 -
1 999 999, ``validation`` 2 000 000 - 2 999 999, ``evaluation`` 10 000 - 999 999 (the suite),
``test`` 0 - 99 (unit tests, tuning), ``demo`` 100 - 9 999. Training uses ``train`` and
``validation`` only; the generators refuse seeds of another split.
"""

from __future__ import annotations

import os
import random
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np


def seed_everything(seed: int, deterministic: bool = True) -> dict[str, Any]:
    """Seeds Python's ``random``, numpy and (if installed) torch with ``seed``; with
    ``deterministic``, asks torch for deterministic kernels. Returns what was set, for the run's
    record."""
    if not 0 <= seed < 2**32:
        raise ValueError(f"seed {seed} must be within 0..2**32-1")
    random.seed(seed)
    np.random.seed(seed)
    record: dict[str, Any] = {"seed": seed, "python_hash_seed": os.environ.get("PYTHONHASHSEED")}
    try:
        import torch
    except ImportError:
        return record
    torch.manual_seed(seed)
    if deterministic:
        torch.use_deterministic_algorithms(True, warn_only=True)
    record["torch"] = torch.__version__
    record["torch_threads"] = torch.get_num_threads()
    return record


@dataclass(frozen=True)
class DataSeeds:
    """``count`` consecutive seeds of a split, from its ``start``-th: the data of a run."""

    split: str
    start: int
    count: int

    def seeds(self) -> list[int]:
        """The seeds (checked against the split by the native module)."""
        import uwcore

        return list(uwcore.split_seeds(self.split, self.start, self.count))

    def describe(self) -> str:
        """E.g. ``train seeds 1000000..1000199 (200)``."""
        s = self.seeds()
        return f"{self.split} seeds {s[0]}..{s[-1]} ({len(s)})" if s else f"{self.split}: no seeds"

    def to_dict(self) -> dict[str, Any]:
        s = self.seeds()
        return {**asdict(self), "first": s[0] if s else None, "last": s[-1] if s else None}
