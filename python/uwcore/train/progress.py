"""A progress bar on plain stderr (no dependency): done/total, percent, rate, elapsed and ETA,
plus the latest metrics. On a terminal it redraws one line (at most every 0.2 s); otherwise
(logs, CI) it prints a full line at most every ``log_every_s`` seconds and at the end.
"""

from __future__ import annotations

import sys
import time
from types import TracebackType
from typing import TextIO


def _hms(s: float) -> str:
    s = int(max(0, s))
    return (
        f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"
        if s >= 3600
        else f"{s // 60:02d}:{s % 60:02d}"
    )


class Progress:
    """``with Progress(total, "train") as bar: ... bar.update(1, loss=0.3)``."""

    def __init__(
        self,
        total: int,
        desc: str = "",
        start: int = 0,
        file: TextIO | None = None,
        width: int = 24,
        log_every_s: float = 10.0,
    ) -> None:
        if total <= 0:
            raise ValueError(f"total must be positive, got {total}")
        self.total, self.desc, self.n, self.width = total, desc, start, width
        self.file = sys.stderr if file is None else file
        self.tty = bool(getattr(self.file, "isatty", lambda: False)())
        self.interval = 0.2 if self.tty else log_every_s
        self.t0 = time.monotonic()
        self.start = start
        self.last = -1e9
        self.metrics: dict[str, float] = {}

    def line(self) -> str:
        """The current status line."""
        el = time.monotonic() - self.t0
        done = self.n - self.start
        rate = done / el if el > 0 else 0.0
        eta = (self.total - self.n) / rate if rate > 0 else float("nan")
        frac = min(1.0, self.n / self.total)
        fill = int(round(frac * self.width))
        bar = "#" * fill + "-" * (self.width - fill)
        m = " ".join(f"{k}={v:.4g}" for k, v in self.metrics.items())
        eta_s = _hms(eta) if eta == eta else "?"
        return f"{self.desc} {100 * frac:3.0f}% [{bar}] {self.n}/{self.total} [{_hms(el)}<{eta_s}, {rate:.3g} it/s] {m}".strip()

    def update(self, n: int = 1, **metrics: float) -> None:
        """Advances by ``n`` and records ``metrics``."""
        self.n += n
        self.metrics.update({k: float(v) for k, v in metrics.items()})
        now = time.monotonic()
        if now - self.last >= self.interval or self.n >= self.total:
            self.last = now
            self._draw()

    def _draw(self) -> None:
        if self.tty:
            print("\r" + self.line(), end="", file=self.file, flush=True)
        else:
            print(self.line(), file=self.file, flush=True)

    def close(self) -> None:
        """Draws the final state (and ends the terminal line)."""
        self._draw()
        if self.tty:
            print(file=self.file, flush=True)

    def __enter__(self) -> Progress:
        return self

    def __exit__(
        self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
