"""The overlay of the viewer pages: title, pressure colour bar, per-joint readout and time.

meshcat 0.3.2 has no overlay command, so the viewer pages (the live page the bridge serves and
the exported HTML) include ``hud.js``, which takes commands of type ``pneumarm_hud`` out of
meshcat's command stream and draws them as HTML. The bridge keeps the latest command per path
(``/pneumarm_hud/<kind>``) and replays it to browsers that connect later and in ``static_html``.

Kinds: ``layout`` (title, joints and units, pressure ranges, colour map), ``state`` (one frame:
time and per-joint values, for the live view) and ``timeline`` (every animation frame's values,
for replays: the page shows the frame the animation is at). Values are display units: mm or
deg, kPa (absolute).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from pneumarm.adapters.viewer.scene import PRESSURE_STOPS
from pneumarm.model.joint_kind import JointKind, display_unit

__all__ = ["HUD_COMMAND", "HudCommand", "joint_rows", "send_layout", "send_state", "send_timeline", "valve_text"]

HUD_COMMAND = "pneumarm_hud"
HELP = "drag: orbit · right-drag: pan · wheel: zoom · controls (top right): play, pause, scrub, show/hide"


class HudCommand:
    """A meshcat-style command (``lower()`` gives the message) carrying overlay data."""

    def __init__(self, kind: str, data: Mapping[str, Any]) -> None:
        self.kind = kind
        self.data = data

    def lower(self) -> dict[str, Any]:
        return {"type": HUD_COMMAND, "path": f"/{HUD_COMMAND}/{self.kind}", "kind": self.kind,
                "data": _finite(self.data)}


def _finite(value: Any) -> Any:
    """``value`` with NaN and infinities as None (JSON-like null: shown as a dash)."""
    if isinstance(value, Mapping):
        return {str(k): _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, np.ndarray):
        return _finite(value.tolist())
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    return value


def send_layout(visualizer: Any, *, title: str, subtitle: str, joints: Sequence[tuple[str, JointKind]],
                pressure_ranges: Mapping[str, tuple[float, float]]) -> None:
    """Send the page title, the readout's rows and the colour bars.

    Args:
        visualizer: The ``meshcat.Visualizer``.
        title: Page title (also the browser tab's).
        subtitle: A second line under the title.
        joints: (joint name, joint kind) per readout row (the kind sets the unit).
        pressure_ranges: (atmospheric, supply) pressure in [Pa] per pneumatic joint: one colour bar
            per distinct range.
    """
    ranges: dict[tuple[float, float], list[str]] = {}
    for joint, (low, high) in pressure_ranges.items():
        ranges.setdefault((round(low / 1e3, 1), round(high / 1e3, 1)), []).append(joint)
    data = {
        "title": title, "subtitle": subtitle, "help": HELP,
        "joints": [{"name": name, "unit": display_unit(kind)[1]} for name, kind in joints],
        "ranges": [{"joints": names, "low_kpa": low, "high_kpa": high} for (low, high), names in ranges.items()],
        "stops": [list(stop) for stop in PRESSURE_STOPS],
    }
    visualizer.window.send(HudCommand("layout", data))


def joint_rows(kinds: Mapping[str, JointKind], positions: Mapping[str, float], targets: Mapping[str, float],
               pressures: Mapping[str, float], valve_open: Mapping[str, bool]) -> dict[str, dict[str, Any]]:
    """Readout rows in display units: position, error (target - position), pressure [kPa], valve.

    Args:
        kinds: Joint kind per readout joint (sets the unit).
        positions: Joint positions in [m] or [rad].
        targets: Commanded targets in [m] or [rad] (a joint without one has no error).
        pressures: Chamber-1 pressures in [Pa].
        valve_open: True while the valve connects chamber 1 to the supply.
    """
    rows = {}
    for joint, kind in kinds.items():
        scale, _ = display_unit(kind)
        position = positions.get(joint)
        target = targets.get(joint)
        rows[joint] = {
            "position": None if position is None else scale * float(position),
            "error": None if position is None or target is None else scale * (float(target) - float(position)),
            "pressure_kpa": None if joint not in pressures else float(pressures[joint]) / 1e3,
            "valve": None if joint not in valve_open else bool(valve_open[joint]),
        }
    return rows


def valve_text(states: Mapping[str, float]) -> str:
    """The readout's valve cell for a joint with several valves: where each chamber is connected.

    ``states``: each valve's recorded state by valve name (docs/run-format.md). Chamber 1 then
    chamber 2, e.g. ``"supply / exhaust"``, ``"closed"`` (both closed), ``"spool +0.42"`` (a servo).
    """
    if "servo" in states:
        return f"spool {states['servo']:+.2f}"
    if "spool" in states:
        return {1.0: "supply / exhaust", -1.0: "exhaust / supply"}.get(float(states["spool"]), "closed")
    ports = []
    for chamber in ("chamber1", "chamber2"):
        if chamber in states:  # a 3-way valve
            ports.append("supply" if states[chamber] > 0.5 else "exhaust")
        else:  # a fill and a vent 2/2 valve
            fill, vent = states.get(f"{chamber}_fill", 0.0) > 0.5, states.get(f"{chamber}_vent", 0.0) > 0.5
            ports.append("supply" if fill else "exhaust" if vent else "closed")
    return "closed" if ports == ["closed", "closed"] else " / ".join(ports)


def send_state(visualizer: Any, time: float, rows: Mapping[str, Mapping[str, Any]]) -> None:
    """Send one frame of the readout: simulated time [s] and :func:`joint_rows`."""
    visualizer.window.send(HudCommand("state", {"time": float(time), "rows": rows}))


def send_timeline(visualizer: Any, fps: float, times: np.ndarray,
                  series: Mapping[str, Mapping[str, np.ndarray]]) -> None:
    """Send the readout of every animation frame of a replay.

    Args:
        visualizer: The ``meshcat.Visualizer``.
        fps: Animation frame rate in [1/s].
        times: Simulated time of each frame in [s], shape (F,).
        series: Per joint, arrays of shape (F,) named ``position``, ``error`` (display units),
            ``pressure_kpa`` and ``valve`` (bool).
    """
    rows = {joint: {name: np.asarray(values).tolist() for name, values in columns.items()}
            for joint, columns in series.items()}
    visualizer.window.send(HudCommand("timeline", {"fps": float(fps), "time": np.asarray(times).tolist(),
                                                   "rows": rows}))
