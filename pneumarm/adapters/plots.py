"""PNG plots of a run (matplotlib, Agg backend); never imported by the simulation core.

:func:`plot_run` takes the run in memory (a :class:`~pneumarm.simulation.recording.Recording`, the joint
kinds, optionally the moves and the actuator parameters), so it works with any run-file format.
It writes:

- ``positions.png``: per joint the command x_d and the position x, and the error e = x_d - x with
  the tolerance band; the moves' boundaries and labels on every panel;
- ``pressures.png``: chamber-1 pressure per joint, averaged over each PWM period with the ripple
  (minimum to maximum within the period) as a band, and the supply, regulated (chamber 2) and
  exhaust pressures as reference lines; a joint on a shared supply also gets its reservoir's
  pressure (the recorded ``supply`` signal) with its minimum marked; a joint whose valve circuit
  gives chamber 2 its own pressure also gets chamber 2's (``pressure2``), drawn the same way;
- ``duties.png``: the commanded PWM duty and the fraction of each PWM period the valve connected
  chamber 1 to the supply (both per PWM period: a per-sample trace of an on-off valve aliases
  into moire at any plot resolution); a joint with a valve circuit beyond the paper's shows its
  signed commands and each of its valves (``valve_<valve>``: a 3-way or 2/2 valve's open share of
  each period, a 5/3 spool's mean signed position, a servo spool's position);
- ``air.png``: cumulative air drawn from the supplies and cumulative valve switches over time,
  and the totals per joint.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pneumarm.errors import ParameterError
from pneumarm.model.joint_kind import JointKind, display_unit
from pneumarm.motion import script as motion
from pneumarm.simulation.memory import release_freed_memory
from pneumarm.simulation.recording import Recording

if TYPE_CHECKING:  # matplotlib is imported when a plot is drawn
    from matplotlib.artist import Artist
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["DEFAULT_TOLERANCE", "PLOT_SAMPLES", "MoveMark", "move_marks", "period_average", "plot_run",
           "sampled_switches"]

PLOT_SAMPLES = 10000
"""Most samples drawn per line: a longer recording is thinned out (every k-th sample), which
keeps memory and drawing time flat (drawing 20,000 samples per line took 20 MB more); a figure
1200 pixels wide shows no more anyway."""

DEFAULT_TOLERANCE = motion.DEFAULT_TOLERANCE
"""Error-panel tolerance band per joint kind: the motion format's default, 0.5 mm [m] (prismatic), 0.2 deg [rad]
(revolute)."""

_MOVE_COLOR = "0.55"
_BAND_COLOR = "tab:green"
_SUPPLY_COLOR = "tab:red"
_EXHAUST_COLOR = "tab:blue"
_REGULATED_COLOR = "tab:purple"
_CHAMBER2_COLOR = "tab:cyan"
_LEGEND_COLUMNS = 6
_VALVE_COLORS = {"valve_chamber1": "tab:green", "valve_chamber2": "tab:brown", "valve_spool": "tab:purple",
                 "valve_chamber1_fill": "tab:green", "valve_chamber1_vent": "tab:olive",
                 "valve_chamber2_fill": "tab:brown", "valve_chamber2_vent": "tab:pink", "valve_servo": "tab:blue"}
"""Line colour of each valve of a circuit (the same valve has the same colour on every joint)."""


@dataclass(frozen=True, kw_only=True)
class MoveMark:
    """A move drawn on the time axis of the plots.

    Attributes:
        number: 1-based step number of the move in its motion.
        label: The move's label ("" if none).
        t_start: Start of the move in [s].
        t_end: End of the move (the trajectory reaches its target) in [s].
    """

    number: int
    label: str
    t_start: float
    t_end: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.t_start) and math.isfinite(self.t_end) and self.t_end >= self.t_start):
            raise ParameterError(f"MoveMark.t_end = {self.t_end!r} s: must be finite and >= t_start "
                                 f"({self.t_start!r} s)")


def move_marks(moves: Sequence[Any]) -> list[MoveMark]:
    """Moves from a run summary's ``"moves"`` list or from a trajectory's segments.

    Args:
        moves: Dicts with ``t_start_s``, ``t_end_s``, ``label`` and ``step`` (as in
            ``summary["moves"]``), or objects with ``t_start``, ``t_end``, ``label``, ``number``
            and ``kind`` (:class:`pneumarm.motion.trajectory.Segment`; only ``kind == "move"`` is kept),
            or :class:`MoveMark` objects.

    Raises:
        ParameterError: if an entry is neither.
    """
    marks = []
    for index, move in enumerate(moves):
        if isinstance(move, MoveMark):
            marks.append(move)
        elif isinstance(move, Mapping):
            try:
                marks.append(MoveMark(number=int(move.get("step", index + 1)), label=str(move.get("label") or ""),
                                      t_start=float(move["t_start_s"]), t_end=float(move["t_end_s"])))
            except KeyError as error:
                raise ParameterError(f"moves[{index}]: no {error.args[0]!r} entry (a summary move has "
                                     "'t_start_s' and 't_end_s')") from None
        elif hasattr(move, "t_start") and hasattr(move, "kind"):
            if move.kind == "move":
                marks.append(MoveMark(number=int(move.number), label=str(move.label),
                                      t_start=float(move.t_start), t_end=float(move.t_end)))
        else:
            raise ParameterError(f"moves[{index}] = {move!r}: must be a summary move dict, a trajectory "
                                 "Segment or a MoveMark")
    return marks


def period_average(times: np.ndarray, values: np.ndarray, period: float
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Mean, minimum and maximum of ``values`` over each whole PWM period covered by ``times``.

    Periods are aligned to t = 0 (the PWM carrier starts each period at a multiple of ``period``);
    a sample at time t belongs to period ``floor(t / period)``. Only periods with every sample
    present count as whole: the first and last period are dropped if the samples start or end
    inside them.

    Args:
        times: Sample times in [s], shape (N,), increasing and equally spaced.
        values: Samples, shape (N,).
        period: PWM carrier period T_c in [s].

    Returns:
        ``(edges, mean, low, high)``: period boundaries in [s], shape (M + 1,), and per period
        the mean, minimum and maximum of the samples, shape (M,) each (M = 0 if no whole period).

    Raises:
        ParameterError: for a non-positive period or arrays of different shapes.
    """
    if not (math.isfinite(period) and period > 0.0):
        raise ParameterError(f"period = {period!r} s: must be finite and > 0")
    times = np.asarray(times, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    if times.ndim != 1 or values.shape != times.shape:
        raise ParameterError(f"values: shape {values.shape} must equal times' shape {times.shape}, (N,)")
    empty = np.zeros(0)
    if len(times) < 2:
        return empty, empty, empty, empty
    # Samples per period; with a period that is not a whole number of samples, whole periods
    # hold floor() or ceil() of it.
    expected = math.floor(period / float(np.median(np.diff(times))) + 1e-9)
    if expected < 1:
        return empty, empty, empty, empty
    # A sample time equal to a period boundary, up to rounding, starts that period.
    bins = np.floor(times / period + 1e-9).astype(np.int64)
    first = int(bins[0])
    index = bins - first
    count = np.bincount(index)
    keep = np.flatnonzero(count >= expected)
    if len(keep) == 0:
        return empty, empty, empty, empty
    total = np.bincount(index, weights=values)
    low = np.full(len(count), np.inf)
    high = np.full(len(count), -np.inf)
    np.minimum.at(low, index, values)
    np.maximum.at(high, index, values)
    # Only the end periods can be partial, so the kept periods are consecutive.
    edges = (first + np.append(keep, keep[-1] + 1)) * period
    return edges, total[keep] / count[keep], low[keep], high[keep]


def sampled_switches(valve: np.ndarray) -> np.ndarray:
    """Cumulative count of valve state changes between consecutive samples, shape (N,).

    The samples show the valve state once per control period, so a pulse shorter than a control
    period is missed: the total can be lower than the simulator's exact count
    (``Recording.switches``).
    """
    state = np.asarray(valve, dtype=np.float64) > 0.5
    changes = np.concatenate([[0], (state[1:] != state[:-1]).astype(np.int64)])
    return np.cumsum(changes)


def _mark_moves(axes: Iterable[Axes], marks: Sequence[MoveMark], label_axes: Iterable[Axes]) -> None:
    """Shade each move's duration (alternating tones) and number it at the top of ``label_axes``."""
    for ax in axes:
        for k, mark in enumerate(marks):
            ax.axvspan(mark.t_start, mark.t_end, color=_MOVE_COLOR, alpha=0.09 if k % 2 else 0.18, lw=0,
                       zorder=0)
            ax.axvline(mark.t_start, color=_MOVE_COLOR, lw=0.6, ls=":", zorder=0.5)
    for ax in label_axes:
        for mark in marks:
            ax.annotate(f"{mark.number}", xy=((mark.t_start + mark.t_end) / 2.0, 1.0),
                        xycoords=("data", "axes fraction"), xytext=(0, 2), textcoords="offset points",
                        fontsize=7, color="0.2", ha="center", va="bottom", annotation_clip=False)


def _move_key(fig: Figure, marks: Sequence[MoveMark]) -> None:
    """The moves' numbers and labels as one wrapped line under the title."""
    if not marks:
        return
    text = "moves:  " + "   ".join(f"{m.number} {m.label}".strip() for m in marks)
    fig.text(0.5, 1.0 - 0.62 / fig.get_figheight(), textwrap.fill(text, 190), ha="center", va="top",
             fontsize=7.5, color="0.25")


def _tolerances(joints: Sequence[str], kinds: Sequence[JointKind], marks_source: Sequence[Any] | None,
                tolerances: Mapping[str, float] | None) -> dict[str, float]:
    found: dict[str, float] = {}
    for move in marks_source or ():
        if isinstance(move, Mapping):
            for joint, entry in (move.get("joints") or {}).items():
                if isinstance(entry, Mapping) and isinstance(entry.get("tolerance"), int | float):
                    found.setdefault(joint, float(entry["tolerance"]))
    out = {}
    for joint, kind in zip(joints, kinds):
        value = (tolerances or {}).get(joint, found.get(joint, DEFAULT_TOLERANCE[kind]))
        if not (math.isfinite(value) and value > 0.0):
            raise ParameterError(f"tolerances[{joint!r}] = {value!r}: must be finite and > 0 (SI units)")
        out[joint] = value
    return out


def _pwm_period(parameters: Mapping[str, Any] | None, joint: str) -> float | None:
    if parameters is not None and joint in parameters:
        return float(parameters[joint].pwm_period)
    return None


def _top(fig: Figure, marks: Sequence[MoveMark]) -> float:
    """Top of the panels' area (figure fraction): room for the title and the move key."""
    return 1.0 - (0.8 if marks else 0.5) / float(fig.get_figheight())


def _savefig(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    return path


def _valve_signals(rec: Recording, joint: str) -> list[str]:
    """The per-valve signals (``valve_<valve>``) recorded for ``joint`` (none for the paper's circuit)."""
    return [name for name in rec.circuit_signals(joint) if name.startswith("valve_")]


def _sampled_joint_switches(rec: Recording, joint: str) -> np.ndarray:
    """Cumulative sampled state changes of every valve of ``joint`` (the ``valve`` signal for the paper's).

    A 5/3 spool counts a change of its signed position; a servo spool never switches.
    """
    valves = [name for name in _valve_signals(rec, joint) if name != "valve_servo"]
    if not _valve_signals(rec, joint):
        return sampled_switches(rec.signal("valve", joint))
    total = np.zeros(rec.size, dtype=np.int64)
    for name in valves:
        state = rec.signal(name, joint)
        total[1:] += np.cumsum(state[1:] != state[:-1])
    return total


def _finish(fig: Figure, title: str, marks: Sequence[MoveMark], path: Path, handles: Sequence[Artist] = ()) -> Path:
    """Move key, legend (if any handles) under the panels, title, layout below the move key; save and close."""
    import matplotlib.pyplot as plt

    _move_key(fig, marks)
    # One row of entries; the many valves of a circuit take more rows of at most six.
    rows = 1 if len(handles) <= _LEGEND_COLUMNS else math.ceil(len(handles) / _LEGEND_COLUMNS)
    if handles:
        fig.legend(handles=handles, loc="lower center", ncol=math.ceil(len(handles) / rows), fontsize=8,
                   frameon=False)
    fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.04 * rows if handles else 0.0, 1, _top(fig, marks)))
    _savefig(fig, path)
    plt.close(fig)
    return path


@dataclass(frozen=True, kw_only=True)
class _Page:
    """What every figure of :func:`plot_run` draws from: the thinned run and the marks."""

    rec: Recording
    t: np.ndarray
    span: tuple[float, float]
    heading: str
    kinds: tuple[JointKind, ...]
    bands: dict[str, float]
    marks: list[MoveMark]
    out: Path
    parameters: Mapping[str, Any] | None
    raw_pwm: bool


def plot_run(rec: Recording, kinds: Sequence[JointKind | str], out: Path, title: str = "",
             moves: Sequence[Any] | None = None, *, parameters: Mapping[str, Any] | None = None,
             tolerances: Mapping[str, float] | None = None, raw_pwm: bool = False) -> list[Path]:
    """Write ``positions.png``, ``pressures.png``, ``duties.png`` and ``air.png`` into ``out``.

    Args:
        rec: The recorded run.
        kinds: The :class:`~pneumarm.model.joint_kind.JointKind` (or its text) of each joint of ``rec.joints``.
        out: Output folder (must exist).
        title: Figure title prefix (e.g. ``"mm2_arm: pick_and_place"``).
        moves: The moves to mark: ``summary["moves"]``, a trajectory's segments, or
            :class:`MoveMark` objects (see :func:`move_marks`); None: no marks.
        parameters: Actuator parameters by joint (``PneumaticModel.parameters``): give the
            supply, regulated and exhaust pressure lines [Pa] and the PWM period [s] used for
            the period averages. None: no reference lines, per-sample traces.
        tolerances: Error-panel tolerance band per joint in [m] or [rad]; default: the moves'
            ``tolerance`` entries if any, else :data:`DEFAULT_TOLERANCE` by kind.
        raw_pwm: Also draw the per-sample pressure, duty and valve state (thin, faint).

    ``rec`` may be in memory or file-backed (:func:`pneumarm.load_run`); at most
    :data:`PLOT_SAMPLES` of its samples are read and drawn (a longer run is thinned, so its
    PWM period averages may be missing where the samples are sparser than a period).

    Returns:
        The paths written.
    """
    import matplotlib

    matplotlib.use("Agg")
    if len(kinds) != len(rec.joints) or any(k not in tuple(JointKind) for k in kinds):
        raise ParameterError(f"kinds = {kinds!r}: must give 'slide' or 'hinge' for each of {rec.joints}")
    joint_kinds = tuple(JointKind(k) for k in kinds)
    marks = move_marks(moves or ())
    bands = _tolerances(rec.joints, joint_kinds, moves, tolerances)
    rec = rec.thinned(PLOT_SAMPLES)
    t = rec.times
    page = _Page(rec=rec, t=t, span=(float(t[0]), float(t[-1])) if len(t) else (0.0, 1.0),
                 heading=f"{title} - " if title else "", kinds=joint_kinds, bands=bands, marks=marks, out=out,
                 parameters=parameters, raw_pwm=raw_pwm)
    paths = []
    for draw in (_positions, _pressures, _duties, _air):
        paths.append(draw(page))
        # A closed figure lives on in reference cycles until the collector runs, and the heap
        # keeps what it freed: hand both back before the next figure (pneumarm.simulation.memory).
        release_freed_memory()
    return paths


def _positions(page: _Page) -> Path:
    """``positions.png``: per joint the command and the position, and the error with the tolerance band."""
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    rec, t, span, n, heading, marks = page.rec, page.t, page.span, len(page.rec.joints), page.heading, page.marks
    joint_kinds, bands, out = page.kinds, page.bands, page.out
    fig, axes = plt.subplots(n, 2, figsize=(13, 2.1 * n + 1.4), sharex=True, squeeze=False)
    for j, joint in enumerate(rec.joints):
        scale, unit = display_unit(joint_kinds[j])
        x, xd = rec.signal("position", joint) * scale, rec.signal("command", joint) * scale
        ax, ax_e = axes[j]
        ax.plot(t, xd, color="k", ls="--", lw=0.9, label="command $x_d$")
        ax.plot(t, x, color="tab:blue", lw=1.2, label="position $x$")
        ax.set_ylabel(f"{joint}\n$x$ [{unit}]")
        band = bands[joint] * scale
        ax_e.axhspan(-band, band, color=_BAND_COLOR, alpha=0.18, lw=0,
                     label=f"tolerance $\\pm${band:g} {unit}")
        ax_e.axhline(0.0, color="k", lw=0.5)
        ax_e.plot(t, xd - x, lw=0.9, color="tab:red", label="error $e = x_d - x$")
        ax_e.set_ylabel(f"$e$ [{unit}]")
        # Keep the band readable: the error panel shows at least three band widths.
        low, high = ax_e.get_ylim()
        ax_e.set_ylim(min(low, -3 * band), max(high, 3 * band))
        for a in (ax, ax_e):
            a.grid(alpha=0.3)
            a.set_xlim(*span)
    _mark_moves(axes.ravel(), marks, axes[0])
    handles = [Line2D([], [], color="k", ls="--", lw=0.9, label="command $x_d$"),
               Line2D([], [], color="tab:blue", lw=1.2, label="position $x$"),
               Line2D([], [], color="tab:red", lw=0.9, label="error $e = x_d - x$"),
               Patch(color=_BAND_COLOR, alpha=0.3, label="tolerance band $|e| \\leq$ tol")]
    if marks:
        handles.append(Patch(color=_MOVE_COLOR, alpha=0.25, label="move (number, label)"))
    axes[-1, 0].set_xlabel("time $t$ [s]")
    axes[-1, 1].set_xlabel("time $t$ [s]")
    return _finish(fig, f"{heading}positions and errors", marks, out / "positions.png", handles)


def _pressures(page: _Page) -> Path:
    """``pressures.png``: chamber-1 pressure per joint (period means and ripple) and the reference pressures."""
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    rec, t, span, n, heading, marks = page.rec, page.t, page.span, len(page.rec.joints), page.heading, page.marks
    out, parameters, raw_pwm = page.out, page.parameters, page.raw_pwm
    fig, axes = plt.subplots(n, 1, figsize=(13, 1.9 * n + 1.4), sharex=True, squeeze=False)
    any_average = any_supply = any_chamber2 = False
    for j, joint in enumerate(rec.joints):
        ax = axes[j, 0]
        p = rec.signal("pressure", joint) / 1e3
        period = _pwm_period(parameters, joint)
        edges, mean, low, high = period_average(t, p, period) if period is not None else (np.zeros(0),) * 4
        averaged = len(edges) > 0
        if raw_pwm or not averaged:
            ax.plot(t, p, lw=0.4 if averaged else 0.8, color="tab:orange", alpha=0.5 if averaged else 1.0)
        if averaged:
            any_average = True
            ax.stairs(high, edges, baseline=low, fill=True, color="tab:orange", alpha=0.25, lw=0)
            ax.stairs(mean, edges, baseline=None, color="tab:orange", lw=1.1)
        if rec.has_signal("pressure2", joint):  # chamber 2 with its own pressure state
            any_chamber2 = True
            p2 = rec.signal("pressure2", joint) / 1e3
            edges2, mean2, low2, high2 = period_average(t, p2, period) if period is not None else (np.zeros(0),) * 4
            if raw_pwm or not len(edges2):
                ax.plot(t, p2, lw=0.4 if len(edges2) else 0.8, color=_CHAMBER2_COLOR, alpha=0.5 if len(edges2) else 1.0)
            if len(edges2):
                ax.stairs(high2, edges2, baseline=low2, fill=True, color=_CHAMBER2_COLOR, alpha=0.25, lw=0)
                ax.stairs(mean2, edges2, baseline=None, color=_CHAMBER2_COLOR, lw=1.1)
        if parameters is not None and joint in parameters:
            q = parameters[joint]
            ax.axhline(q.supply_pressure / 1e3, color=_SUPPLY_COLOR, ls="--", lw=0.9)
            if not rec.has_signal("pressure2", joint):
                ax.axhline(q.regulated_pressure / 1e3, color=_REGULATED_COLOR, ls="-.", lw=0.8)
            ax.axhline(q.atmospheric_pressure / 1e3, color=_EXHAUST_COLOR, ls="--", lw=0.9)
            top = q.supply_pressure / 1e3
            upstream = rec.signal("supply", joint) / 1e3
            if len(upstream) and np.any(upstream != q.supply_pressure / 1e3):
                # A shared supply's reservoir (or a supply fault): the pressure upstream of the valve.
                any_supply = True
                ax.plot(t, upstream, color=_SUPPLY_COLOR, lw=1.0)
                lowest = int(np.argmin(upstream))
                ax.annotate(f"min {upstream[lowest]:.0f}", (t[lowest], upstream[lowest]), fontsize=7,
                            color=_SUPPLY_COLOR, xytext=(2, -9), textcoords="offset points")
                top = max(top, float(np.max(upstream)))
            ax.set_ylim(q.atmospheric_pressure / 1e3 - 25.0, top + 25.0)
        two = rec.has_signal("pressure2", joint)
        ax.set_ylabel(f"{joint}\n$p_1${', $p_2$' if two else ''} [kPa abs]")
        ax.grid(alpha=0.3)
        ax.set_xlim(*span)
    _mark_moves(axes.ravel(), marks, axes[0])
    handles: list[Artist] = [Line2D([], [], color="tab:orange", lw=1.1,
                                    label="$p_1$, mean per PWM period" if any_average else "$p_1$")]
    if any_average:
        handles.append(Patch(color="tab:orange", alpha=0.35, label="ripple (min-max per period)"))
    if any_chamber2:
        label = "chamber 2 $p_2$ (its own state)" + (", mean per PWM period" if any_average else "")
        handles.append(Line2D([], [], color=_CHAMBER2_COLOR, lw=1.1, label=label))
    if parameters is not None:
        if any_supply:
            handles.append(Line2D([], [], color=_SUPPLY_COLOR, lw=1.0,
                                  label="upstream supply: reservoir $p_r$ (or a fault); valve sees min($p_{s1}$, it)"))
        regulated = any(not rec.has_signal("pressure2", joint) for joint in rec.joints)
        handles += [Line2D([], [], color=_SUPPLY_COLOR, ls="--", lw=0.9, label="supply $p_{s1}$"),
                    *([Line2D([], [], color=_REGULATED_COLOR, ls="-.", lw=0.8, label="chamber 2 $p_{s2}$")]
                      if regulated else []),
                    Line2D([], [], color=_EXHAUST_COLOR, ls="--", lw=0.9, label="exhaust $p_4$")]
    axes[-1, 0].set_xlabel("time $t$ [s]")
    return _finish(fig, f"{heading}chamber pressures", marks, out / "pressures.png", handles)


def _duties(page: _Page) -> Path:
    """``duties.png``: the commanded duty and the valve's open share of each PWM period, per joint."""
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    rec, t, span, n, heading, marks = page.rec, page.t, page.span, len(page.rec.joints), page.heading, page.marks
    out, parameters, raw_pwm = page.out, page.parameters, page.raw_pwm
    fig, axes = plt.subplots(n, 1, figsize=(13, 1.7 * n + 1.4), sharex=True, squeeze=False)
    circuit_handles: dict[str, Artist] = {}
    for j, joint in enumerate(rec.joints):
        ax = axes[j, 0]
        if _valve_signals(rec, joint):
            _circuit_duties(ax, rec, joint, _pwm_period(parameters, joint), circuit_handles)
            ax.grid(alpha=0.3)
            ax.set_xlim(*span)
            continue
        duty, valve = rec.signal("duty", joint), rec.signal("valve", joint)
        period = _pwm_period(parameters, joint)
        edges, open_fraction, _, _ = period_average(t, valve, period) if period is not None else (np.zeros(0),) * 4
        if len(edges):
            assert period is not None
            _, duty_mean, _, _ = period_average(t, duty, period)
            ax.stairs(open_fraction, edges, fill=True, color=_BAND_COLOR, alpha=0.30, lw=0)
            ax.stairs(duty_mean, edges, baseline=None, color="k", lw=0.9)
        else:
            # No PWM period known: shade the sampled valve state itself.
            ax.fill_between(t, 0, 1, where=valve > 0.5, color=_BAND_COLOR, alpha=0.30, step="post", lw=0)
            ax.plot(t, duty, color="k", lw=0.8)
        if raw_pwm and len(edges):
            ax.plot(t, duty, color="0.3", lw=0.4, alpha=0.6)
            ax.plot(t, valve, color="tab:green", lw=0.3, alpha=0.5, drawstyle="steps-post")
        ax.set_ylim(-0.05, 1.05)
        ax.set_ylabel(f"{joint}\nduty $u$ [-]")
        ax.grid(alpha=0.3)
        ax.set_xlim(*span)
    _mark_moves(axes.ravel(), marks, axes[0])
    per_period = parameters is not None
    handles = [Line2D([], [], color="k", lw=0.9,
                      label="commanded duty $u$" + (", mean per PWM period" if per_period else "")),
               Patch(color=_BAND_COLOR, alpha=0.4,
                     label=("share of each PWM period with chamber 1 on supply" if per_period
                            else "valve: chamber 1 on supply (sampled)"))]
    if circuit_handles:  # every valve of the circuits, after the paper valve's entries if there are such joints
        paper_joints = any(not _valve_signals(rec, joint) for joint in rec.joints)
        handles = (handles if paper_joints else []) + list(circuit_handles.values())
    axes[-1, 0].set_xlabel("time $t$ [s]")
    return _finish(fig, f"{heading}PWM duty and valve state", marks, out / "duties.png", handles)


def _circuit_duties(ax: Axes, rec: Recording, joint: str, period: float | None, handles: dict[str, Artist]) -> None:
    """One ``duties.png`` panel of a joint with a valve circuit beyond the paper's: its commands and every valve.

    Per PWM period (when the period is known): the mean command of chamber 1 (``duty``) and of
    chamber 2 (``duty2``, if commanded apart) and the mean state of each valve (a 3-way or 2/2
    valve: the share of the period it is open; a 5/3 spool: its mean signed position; a servo
    spool: its mean position); else the sampled signals.
    """
    from matplotlib.lines import Line2D

    t = rec.times

    def trace(values: np.ndarray, **style: Any) -> None:
        edges, mean, _, _ = period_average(t, values, period) if period is not None else (np.zeros(0),) * 4
        if len(edges):
            ax.stairs(mean, edges, baseline=None, **style)
        else:
            ax.plot(t, values, drawstyle="steps-post", **style)

    ax.axhline(0.0, color="0.6", lw=0.5)
    trace(rec.signal("duty", joint), color="k", lw=0.9)
    handles.setdefault("duty", Line2D([], [], color="k", lw=0.9, label="command $u_1$ (signed)"))
    if rec.has_signal("duty2", joint):
        trace(rec.signal("duty2", joint), color="0.45", lw=0.9, ls="--")
        handles.setdefault("duty2", Line2D([], [], color="0.45", lw=0.9, ls="--", label="command $u_2$"))
    for name in _valve_signals(rec, joint):
        color = _VALVE_COLORS.get(name, "tab:gray")
        trace(rec.signal(name, joint), color=color, lw=1.0, alpha=0.85)
        label = name.removeprefix("valve_")
        handles.setdefault(name, Line2D([], [], color=color, lw=1.0, label=f"valve {label}"))
    ax.set_ylim(-1.05, 1.05)
    ax.set_ylabel(f"{joint} ({rec.circuits[joint]})\ncommand, valve [-]", fontsize=8)


def _air(page: _Page) -> Path:
    """``air.png``: cumulative air drawn and valve switches over time, and the totals per joint."""
    import matplotlib.pyplot as plt

    rec, t, span, n, heading, marks = page.rec, page.t, page.span, len(page.rec.joints), page.heading, page.marks
    out = page.out
    fig, axes = plt.subplots(2, 2, figsize=(13, 6.4), gridspec_kw={"width_ratios": (3.2, 1)}, squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    air_total = np.zeros(len(t))
    air_by_joint, switches_by_joint = [], []
    for j, joint in enumerate(rec.joints):
        color = colors[j % len(colors)]
        air = rec.signal("air_mass", joint)
        air = (air - air[0]) * 1e3 if len(air) else air
        air_total = air_total + air
        air_by_joint.append(float(air[-1]) if len(air) else 0.0)
        axes[0, 0].plot(t, air, color=color, lw=1.1, label=joint)
        axes[1, 0].plot(t, _sampled_joint_switches(rec, joint), color=color, lw=1.1, label=joint)
        switches_by_joint.append(int(rec.switches[j]))
    axes[0, 0].plot(t, air_total, color="k", lw=1.4, label="all joints")
    axes[0, 0].set_ylabel("air drawn from the supplies\n$m_{air}$ [g]")
    axes[1, 0].set_ylabel("valve switches\n(sampled, cumulative)")
    axes[1, 0].set_xlabel("time $t$ [s]")
    axes[0, 0].legend(fontsize=8, ncol=2, loc="upper left")
    for ax in axes[:, 0]:
        ax.grid(alpha=0.3)
        ax.set_xlim(*span)
    _mark_moves(axes[:, 0], marks, axes[:1, 0])
    positions = np.arange(n)
    axes[0, 1].barh(positions, air_by_joint, color=[colors[j % len(colors)] for j in range(n)])
    axes[0, 1].set_title(f"air per joint [g] (total {sum(air_by_joint):.2f} g)", fontsize=9)
    axes[1, 1].barh(positions, switches_by_joint, color=[colors[j % len(colors)] for j in range(n)])
    axes[1, 1].set_title(f"valve switches per joint (total {sum(switches_by_joint)})", fontsize=9)
    for ax, values in ((axes[0, 1], air_by_joint), (axes[1, 1], switches_by_joint)):
        ax.set_yticks(positions, rec.joints, fontsize=8)
        ax.invert_yaxis()
        ax.grid(alpha=0.3, axis="x")
        for k, value in enumerate(values):
            ax.annotate(f"{value:.3g}" if isinstance(value, float) else f"{value}", xy=(value, k),
                        xytext=(2, 0), textcoords="offset points", va="center", fontsize=7)
        ax.set_xlim(0, max(max(values, default=0) * 1.25, 1e-9))
    return _finish(fig, f"{heading}air use and valve switching", marks, out / "air.png")
