"""PNG plots of a log compared with its replay (matplotlib, Agg backend).

- ``overlay.png``: measured and simulated position, chamber-1 pressure (and the logged duty) per joint;
- ``residuals.png``: simulated minus measured position and pressure at the log's samples;
- ``steps_dimensionless.png``: the paper's Fig 9 form of each step, (x - x_0) / (x_r - x_0)
  against (t - t_0) / t_r, measured and simulated, t_r the measured 10-90 % rise time (the time
  in [s] where the measured response has none);
- ``identification_overlay.png``, ``identification_residuals.png``: a fit's before and after
  (:func:`plot_identification`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pneumarm.experiment.log_replay import Replay
from pneumarm.experiment.measured_log import MeasuredLog
from pneumarm.model.joint_kind import display_unit

if TYPE_CHECKING:
    from pneumarm.model.loader import PneumaticModel

__all__ = ["plot_comparison", "plot_identification"]


_SIGNALS = (("position", "position"), ("p1", "chamber-1 pressure"))
"""The rows of the overlay and residual grids: signal name and label."""


def _signal_grid(log: MeasuredLog, replays: list[tuple[Replay, str, str]], model: PneumaticModel, path: Path,
                 title: str, *, residual: bool) -> Path:
    """One figure: a column per joint, position and chamber-1 pressure, measured against ``replays``.

    ``replays`` holds (replay, colour, label); with ``residual`` each is drawn as simulated minus
    measured at the log's samples, else over the measured signal (and the logged command).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    joints = model.joints
    fig, axes = plt.subplots(2, len(joints), figsize=(8 + 3 * (len(joints) - 1), 6), sharex=True, squeeze=False)
    for i, (joint, kind) in enumerate(zip(joints, (str(k) for k in model.joint_kinds))):
        scale, unit = display_unit("m" if kind == "slide" else "rad")
        for row, (signal, label) in enumerate(_SIGNALS):
            factor, shown = (scale, unit) if signal == "position" else (1e-3, "kPa")
            ax = axes[row][i]
            if row == 0:
                ax.set_title(joint, fontsize=9)
            if row == 1:
                ax.set_xlabel("time [s]")
            if not log.has(signal, joint):
                ax.text(0.5, 0.5, f"no measured {label}", ha="center", va="center", transform=ax.transAxes)
                continue
            measured = log.signal(signal, joint)
            ok = np.isfinite(measured)
            if residual:
                for replay, color, what in replays:
                    ax.plot(log.time[ok], (replay.at(signal, joint, log.time[ok]) - measured[ok]) * factor, lw=0.8,
                            color=color, label=what)
                ax.axhline(0.0, color="0.6", lw=0.6)
            else:
                ax.plot(log.time[ok], measured[ok] * factor, lw=0.8, color="C0", label="measured")
                for replay, color, what in replays:
                    ax.plot(replay.time, replay.signals[signal][joint] * factor, lw=0.8, color=color, ls="--",
                            label=what)
                if signal == "position" and log.has("command", joint):
                    ax.plot(log.time, log.signal("command", joint) * factor, lw=0.6, color="0.5", label="command")
            ax.legend(fontsize=7, loc="best")
            ax.set_ylabel(f"{'simulated - measured ' if residual else ''}{label} [{shown}]", fontsize=8)
    fig.suptitle(("residuals: " if residual else "") + title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_comparison(log: MeasuredLog, replay: Replay, result: dict[str, Any], model: PneumaticModel,
                    out: Path) -> list[Path]:
    """Write the comparison's plots into ``out``; return their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    joints = model.joints
    title = f"{Path(log.source).name} vs {model.name} ({replay.mode} loop replay)"
    if replay.mode == "pressure":
        title = f"{Path(log.source).name} vs {model.name} (pressure replay, measured position imposed)"
    simulated = [(replay, "C1", "simulated")]
    written = [_signal_grid(log, simulated, model, out / "overlay.png", title, residual=False),
               _signal_grid(log, [(replay, "C3", "simulated - measured")], model, out / "residuals.png", title,
                            residual=True)]
    steps = [(j, s) for j in joints for s in result["joints"][j]["steps"]]
    if steps:
        fig, ax = plt.subplots(figsize=(7, 5))
        for n, (joint, step) in enumerate(steps):
            t0, x0, xr = step["t_step_s"], step["start"], step["target"]
            rise = step["measured"]["rise_s"]
            t_scale = rise if rise is not None and rise > 0 else 1.0
            nxt = [s["t_step_s"] for s in result["joints"][joint]["steps"] if s["t_step_s"] > t0]
            t1 = min(nxt) if nxt else math.inf
            measured = log.signal("position", joint)
            ok = np.isfinite(measured) & (log.time >= t0) & (log.time < t1)
            sim = (replay.time >= t0) & (replay.time < t1)
            color = f"C{n % 10}"
            ax.plot((log.time[ok] - t0) / t_scale, (measured[ok] - x0) / (xr - x0), color=color, lw=1.0,
                    label=f"{joint} step {n + 1} measured")
            ax.plot((replay.time[sim] - t0) / t_scale, (replay.signals["position"][joint][sim] - x0) / (xr - x0),
                    color=color, lw=1.0, ls="--", label=f"{joint} step {n + 1} simulated")
        ax.axhline(1.0, color="0.6", lw=0.6)
        ax.set_xlabel("t / t_r (t_r: measured 10-90 % rise time)")
        ax.set_ylabel("(x - x_0) / (x_r - x_0)")
        ax.set_title("step responses, dimensionless (the paper's Fig 9)", fontsize=10)
        ax.legend(fontsize=7, ncol=2)
        fig.tight_layout()
        fig.savefig(out / "steps_dimensionless.png", dpi=110)
        plt.close(fig)
        written.append(out / "steps_dimensionless.png")
    return written


def plot_identification(log: MeasuredLog, before: Replay, after: Replay, model: PneumaticModel, out: Path
                        ) -> list[Path]:
    """Write the before/after plots of a fit into ``out``; return their paths.

    ``identification_overlay.png``: measured, nominal and fitted position and chamber-1 pressure
    per joint; ``identification_residuals.png``: their residuals, simulated minus measured.
    """
    title = f"{Path(log.source).name} vs {model.name}, nominal and fitted ({after.mode} replay)"
    fits = [(before, "C3", "nominal"), (after, "C2", "fitted")]
    return [_signal_grid(log, fits, model, out / f"identification_{kind}.png", title, residual=kind == "residuals")
            for kind in ("overlay", "residuals")]
