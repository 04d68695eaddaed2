"""PNG plots of a run (matplotlib, Agg backend); never imported by the simulation core."""

from __future__ import annotations

import math
from pathlib import Path

from pneumarm.recording import Recording

__all__ = ["PLOT_SAMPLES", "plot_run"]

PLOT_SAMPLES = 10000
"""Most samples drawn per line: a longer recording is thinned out (every k-th sample), which
keeps memory and drawing time flat (drawing 20,000 samples per line took 20 MB more); a figure
1200 pixels wide shows no more anyway."""


def _scale(kind: str) -> tuple[float, str]:
    return (1e3, "mm") if kind == "slide" else (180.0 / math.pi, "deg")


def plot_run(rec: Recording, kinds: tuple[str, ...], out: Path, title: str = "") -> list[Path]:
    """Write positions.png (position and error per joint), pressures.png and duties.png.

    ``rec`` may be in memory or file-backed (:func:`pneumarm.load_run`); at most
    :data:`PLOT_SAMPLES` of its samples are read and drawn.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rec = rec.thinned(PLOT_SAMPLES)
    t = rec.times
    n = len(rec.joints)
    paths = []
    fig, axes = plt.subplots(n, 2, figsize=(12, 2.2 * n + 0.8), sharex=True, squeeze=False)
    for j, joint in enumerate(rec.joints):
        scale, unit = _scale(kinds[j])
        x, xd = rec.signal("position", joint) * scale, rec.signal("command", joint) * scale
        axes[j, 0].plot(t, xd, "k--", lw=0.8, label="command")
        axes[j, 0].plot(t, x, lw=1.1, label="position")
        axes[j, 0].set_ylabel(f"{joint} [{unit}]")
        axes[j, 1].plot(t, xd - x, lw=0.9, color="tab:red")
        axes[j, 1].set_ylabel(f"error [{unit}]")
        for ax in axes[j]:
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    axes[-1, 0].set_xlabel("time [s]")
    axes[-1, 1].set_xlabel("time [s]")
    fig.suptitle(f"{title} - positions and errors")
    fig.tight_layout()
    paths.append(out / "positions.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)
    for name, signal, label, scale in (("pressures", "pressure", "p1 [kPa abs]", 1e-3),
                                       ("duties", "duty", "PWM duty [-]", 1.0)):
        fig, axes = plt.subplots(n, 1, figsize=(12, 1.8 * n + 0.8), sharex=True, squeeze=False)
        for j, joint in enumerate(rec.joints):
            ax = axes[j, 0]
            ax.plot(t, rec.signal(signal, joint) * scale, lw=0.7)
            if signal == "duty":
                valve = rec.signal("valve", joint)
                ax.fill_between(t, 0, 1, where=valve > 0.5, color="tab:green", alpha=0.12, step="post",
                                label="valve open (sampled)")
                ax.set_ylim(-0.05, 1.05)
            ax.set_ylabel(f"{joint}\n{label}")
            ax.grid(alpha=0.3)
        axes[-1, 0].set_xlabel("time [s]")
        fig.suptitle(f"{title} - {name}")
        fig.tight_layout()
        paths.append(out / f"{name}.png")
        fig.savefig(paths[-1], dpi=100)
        plt.close(fig)
    return paths
