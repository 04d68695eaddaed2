"""Preallocated time series of a run, written as NPZ and CSV.

One row per control period; arrays are allocated once for the whole run (no growing lists),
so a 60 s run at 1 kHz with five joints holds a few tens of MB.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["Recording", "SIGNALS"]

SIGNALS = ("command", "position", "velocity", "pressure", "duty", "valve", "air_mass")
"""Per-joint columns: command x_d [m|rad] (NaN while not position-controlled), position [m|rad],
velocity [m/s|rad/s], chamber-1 pressure [Pa], PWM duty [-], valve state at the sample
(1 supply, 0 exhaust), cumulative air drawn from the supplies [kg]."""

UNITS = {"command": "m|rad", "position": "m|rad", "velocity": "m/s|rad/s", "pressure": "Pa",
         "duty": "1", "valve": "1", "air_mass": "kg"}


class Recording:
    """Time series of ``joints`` with room for ``capacity`` control samples.

    Attributes:
        time: Sample times in [s], shape (n,).
        data: Per-joint signals, shape (n, len(SIGNALS), n_joints).
        qpos: Full MuJoCo qpos per sample (for replays), shape (n, nq).
        switches: Valve switch count per joint over the run.
    """

    def __init__(self, joints: tuple[str, ...], capacity: int, nq: int) -> None:
        self.joints = joints
        self.capacity = capacity
        self.time = np.zeros(capacity)
        self.data = np.zeros((capacity, len(SIGNALS), len(joints)))
        self.qpos = np.zeros((capacity, nq))
        self.switches = np.zeros(len(joints), dtype=np.int64)
        self.size = 0
        self.interrupted = False
        self.start_switches = np.zeros(len(joints), dtype=np.int64)

    def signal(self, name: str, joint: str | None = None) -> np.ndarray:
        """One column (view) of the recorded samples, all joints if ``joint`` is None."""
        column = self.data[: self.size, SIGNALS.index(name)]
        return column if joint is None else column[:, self.joints.index(joint)]

    @property
    def times(self) -> np.ndarray:
        return self.time[: self.size]

    def columns(self) -> dict[str, np.ndarray]:
        """Named columns ``time`` and ``<joint>.<signal>`` of the recorded samples."""
        out = {"time": self.times}
        for s, name in enumerate(SIGNALS):
            for j, joint in enumerate(self.joints):
                out[f"{joint}.{name}"] = self.data[: self.size, s, j]
        return out

    def save_npz(self, path: str | Path, **extra: np.ndarray | str) -> None:
        """Write all columns, ``qpos`` and ``extra`` arrays to a compressed NPZ file."""
        np.savez_compressed(path, **self.columns(), qpos=self.qpos[: self.size],
                            **{k: np.asarray(val) for k, val in extra.items()})

    def save_csv(self, path: str | Path) -> None:
        """Write all columns to CSV, one header line of column names (units: :data:`UNITS`)."""
        columns = self.columns()
        header = ",".join(columns)
        table = np.column_stack(list(columns.values())) if self.size else np.zeros((0, len(columns)))
        np.savetxt(path, table, delimiter=",", header=header, comments="", fmt="%.9g")
