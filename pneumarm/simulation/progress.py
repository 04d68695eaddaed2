"""Progress and info messages through the standard :mod:`logging` module.

pneumarm logs through loggers under ``"pneumarm"`` and configures no handler itself, as a
library should: a program sees the messages once it configures logging (the ``pneumarm``
command does, with :func:`configure_logging`; ``-q`` and ``-v`` set the level). Results (the
accuracy table) are the command's output and go to stdout; errors go to stderr.

A run's progress is a bar redrawn in place when stderr is a terminal, else plain log lines
every 10 % of the simulated time; both reach 100 % when the run completes.
"""

from __future__ import annotations

import logging
import sys

__all__ = ["LOGGER", "ProgressReport", "configure_logging"]

LOGGER = logging.getLogger("pneumarm")
"""The package's logger; modules log through children of it (``pneumarm.experiment.run``, ...)."""


class _CurrentStderr(logging.StreamHandler):  # type: ignore[type-arg]
    """Writes to whatever ``sys.stderr`` is at the time of the message (tests swap it)."""

    def emit(self, record: logging.LogRecord) -> None:
        self.setStream(sys.stderr)
        super().emit(record)


class _Plain(logging.Formatter):
    """The message alone; a debug message is marked ``debug [module]:`` so -v output tells them apart."""

    def format(self, record: logging.LogRecord) -> str:
        message = super().format(record)
        if record.levelno <= logging.DEBUG:
            return f"debug [{record.name.removeprefix('pneumarm.')}]: {message}"
        return message


def configure_logging(verbosity: int = 0) -> None:
    """Send pneumarm's messages to stderr: level INFO, WARNING at ``verbosity`` < 0, DEBUG at > 0.

    Idempotent: calling it again replaces the handler it installed.
    """
    level = logging.WARNING if verbosity < 0 else logging.DEBUG if verbosity > 0 else logging.INFO
    for handler in [h for h in LOGGER.handlers if isinstance(h, _CurrentStderr)]:
        LOGGER.removeHandler(handler)
    handler = _CurrentStderr()
    handler.setFormatter(_Plain())
    LOGGER.addHandler(handler)
    LOGGER.setLevel(level)


class ProgressReport:
    """A run's progress: ``report(simulated, total)`` as the run goes, ``finish()`` at its end.

    Silent unless ``logger`` is enabled for INFO.
    """

    WIDTH = 30
    """Characters of the terminal bar."""

    def __init__(self, logger: logging.Logger = LOGGER) -> None:
        self.logger = logger
        self._tenths = -1
        self._drawn = False

    def __call__(self, simulated: float, total: float) -> None:
        """Report ``simulated`` of ``total`` seconds [s] done."""
        if not self.logger.isEnabledFor(logging.INFO) or total <= 0.0:
            return
        fraction = min(max(simulated / total, 0.0), 1.0)
        if sys.stderr.isatty():
            done = int(self.WIDTH * fraction)
            sys.stderr.write(f"\r  [{'#' * done}{'.' * (self.WIDTH - done)}] {simulated:6.2f} / {total:.2f} s "
                             "simulated")
            sys.stderr.flush()
            self._drawn = True
            return
        tenths = int(10 * fraction)
        if tenths > self._tenths:
            self._tenths = tenths
            self.logger.info("  %3d %%: %.2f / %.2f s simulated", 10 * tenths, simulated, total)

    def finish(self, simulated: float, total: float) -> None:
        """Report the end of the run (100 % if it ran to ``total``) and end the terminal bar's line."""
        self(simulated, total)
        if self._drawn:
            sys.stderr.write("\n")
            sys.stderr.flush()
        self._tenths = -1
        self._drawn = False
