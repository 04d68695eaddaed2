"""Progress of a study: cases done / total, failures and the estimated time left.

On a terminal it redraws one bar line; otherwise (a log file, CI) it prints one plain line per
finished case.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

__all__ = ["Progress"]


class Progress:
    """Counts finished cases and reports them to ``stream``.

    Args:
        total: Cases in the study.
        skipped: Cases already finished by an earlier run (counted as done, not timed).
        stream: Where to write (default stderr).
        bar: Redraw a bar in place (default: if ``stream`` is a terminal).
    """

    def __init__(self, total: int, skipped: int = 0, stream: TextIO | None = None, bar: bool | None = None) -> None:
        self.total = total
        self.done = skipped
        self.skipped = skipped
        self.failures = 0
        self.stream = stream or sys.stderr
        self.bar = self.stream.isatty() if bar is None else bar
        self.started = time.monotonic()

    def eta(self) -> float | None:
        """Estimated seconds left [s] from the mean wall time per case this run (None before any)."""
        ran = self.done - self.skipped
        if ran <= 0:
            return None
        return (time.monotonic() - self.started) / ran * (self.total - self.done)

    def _line(self) -> str:
        eta = self.eta()
        left = "--" if eta is None else f"{eta:.0f} s"
        return f"{self.done}/{self.total} cases, {self.failures} failed, ETA {left}"

    def update(self, status: str, label: str) -> None:
        """Count one finished case with run status ``status`` (``"ok"`` or a failure)."""
        self.done += 1
        if status != "ok":
            self.failures += 1
        if self.bar:
            width = 30
            filled = int(width * self.done / max(self.total, 1))
            self.stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {self._line()}  ")
            if self.done == self.total:
                self.stream.write("\n")
        else:
            self.stream.write(f"[{self.done}/{self.total}] {status:<8} {label}  ({self._line()})\n")
        self.stream.flush()

    def close(self) -> None:
        """End the bar line if it was left unfinished."""
        if self.bar and self.done != self.total:
            self.stream.write("\n")
            self.stream.flush()
