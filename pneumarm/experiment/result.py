"""A run's outcome in memory: the motion, model, trajectory, recording and summary."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pneumarm.model.loader import PneumaticModel
from pneumarm.motion.script import Motion
from pneumarm.motion.trajectory import Trajectory
from pneumarm.simulation.recording import Recording

__all__ = ["RunResult"]


@dataclass
class RunResult:
    """A finished, interrupted or diverged run (see ``recording.status``)."""

    motion: Motion
    model: PneumaticModel
    trajectory: Trajectory
    recording: Recording
    summary: dict[str, Any]
    out: Path | None
    faults: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    """The scripted faults as applied (``Simulator.fault_events``)."""
    warnings: list[str] = dataclasses.field(default_factory=list)
    """MuJoCo's warning messages during the run (``Simulator.warnings``)."""
    supply_air: dict[str, dict[str, float]] = dataclasses.field(default_factory=dict)
    """Per shared supply with members: ``delivered_kg`` by its regulator and ``drawn_kg`` by its
    members since the run's start (``Simulator.air_delivered``, ``Simulator.air_drawn``)."""

    def _repr_html_(self) -> str:
        """The run's replay as an embedded self-contained 3-D scene (Jupyter shows it inline)."""
        from pneumarm.adapters.viewer import RecordedRun

        return RecordedRun.from_recording(self.recording, self.summary, self.out)._repr_html_()
