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


def plot_comparison(log: MeasuredLog, replay: Replay, result: dict[str, Any], model: PneumaticModel,
                    out: Path) -> list[Path]:
    """Write the comparison's plots into ``out``; return their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    joints = model.joints
    kinds = [str(k) for k in model.joint_kinds]
    written: list[Path] = []
    title = f"{Path(log.source).name} vs {model.name} ({replay.mode} loop replay)"
    if replay.mode == "pressure":
        title = f"{Path(log.source).name} vs {model.name} (pressure replay, measured position imposed)"
    for name, residual in (("overlay.png", False), ("residuals.png", True)):
        fig, axes = plt.subplots(2, len(joints), figsize=(8 + 3 * (len(joints) - 1), 6), sharex=True, squeeze=False)
        for i, (joint, kind) in enumerate(zip(joints, kinds)):
            scale, unit = display_unit("m" if kind == "slide" else "rad")
            for row, (signal, label, factor, shown) in enumerate((("position", "position", scale, unit),
                                                                  ("p1", "chamber-1 pressure", 1e-3, "kPa"))):
                ax = axes[row][i]
                if log.has(signal, joint):
                    measured = log.signal(signal, joint)
                    ok = np.isfinite(measured)
                    simulated = replay.at(signal, joint, log.time[ok])
                    if residual:
                        ax.plot(log.time[ok], (simulated - measured[ok]) * factor, lw=0.8, color="C3")
                        ax.axhline(0.0, color="0.6", lw=0.6)
                    else:
                        ax.plot(log.time[ok], measured[ok] * factor, lw=0.8, label="measured", color="C0")
                        ax.plot(replay.time, replay.signals[signal][joint] * factor, lw=0.8, label="simulated",
                                color="C1", ls="--")
                        if signal == "position" and log.has("command", joint):
                            ax.plot(log.time, log.signal("command", joint) * factor, lw=0.6, color="0.5",
                                    label="command")
                        ax.legend(fontsize=7, loc="best")
                else:
                    ax.text(0.5, 0.5, f"no measured {label}", ha="center", va="center", transform=ax.transAxes)
                what = "simulated - measured " if residual else ""
                ax.set_ylabel(f"{what}{label} [{shown}]", fontsize=8)
                if row == 0:
                    ax.set_title(joint, fontsize=9)
                if row == 1:
                    ax.set_xlabel("time [s]")
        fig.suptitle(("residuals: " if residual else "") + title, fontsize=10)
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        written.append(out / name)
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
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    joints = model.joints
    kinds = [str(k) for k in model.joint_kinds]
    written: list[Path] = []
    for name, residual in (("identification_overlay.png", False), ("identification_residuals.png", True)):
        fig, axes = plt.subplots(2, len(joints), figsize=(8 + 3 * (len(joints) - 1), 6), sharex=True, squeeze=False)
        for i, (joint, kind) in enumerate(zip(joints, kinds)):
            scale, unit = display_unit("m" if kind == "slide" else "rad")
            for row, (signal, label, factor, shown) in enumerate((("position", "position", scale, unit),
                                                                  ("p1", "chamber-1 pressure", 1e-3, "kPa"))):
                ax = axes[row][i]
                if not log.has(signal, joint):
                    ax.text(0.5, 0.5, f"no measured {label}", ha="center", va="center", transform=ax.transAxes)
                    continue
                measured = log.signal(signal, joint)
                ok = np.isfinite(measured)
                if not residual:
                    ax.plot(log.time[ok], measured[ok] * factor, lw=0.8, color="C0", label="measured")
                for replay, color, what in ((before, "C3", "nominal"), (after, "C2", "fitted")):
                    if residual:
                        ax.plot(log.time[ok], (replay.at(signal, joint, log.time[ok]) - measured[ok]) * factor, lw=0.8,
                                color=color, label=what)
                    else:
                        ax.plot(replay.time, replay.signals[signal][joint] * factor, lw=0.8, color=color, ls="--",
                                label=what)
                if residual:
                    ax.axhline(0.0, color="0.6", lw=0.6)
                ax.legend(fontsize=7, loc="best")
                ax.set_ylabel(f"{'simulated - measured ' if residual else ''}{label} [{shown}]", fontsize=8)
                if row == 0:
                    ax.set_title(joint, fontsize=9)
                if row == 1:
                    ax.set_xlabel("time [s]")
        fig.suptitle(f"{'residuals: ' if residual else ''}{Path(log.source).name} vs {model.name}, nominal and "
                     f"fitted ({after.mode} replay)", fontsize=10)
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        written.append(out / name)
    return written
