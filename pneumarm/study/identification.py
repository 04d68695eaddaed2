"""Grey-box identification: fit a model's parameters to a measured log by least squares.

:func:`identify` replays the log (:func:`pneumarm.experiment.log_replay.replay_log`) with trial
values of the fitted ``--set`` keys and minimises, with :func:`scipy.optimize.least_squares`
(trust-region reflective, inside the bounds), the sum of squares of the weighted residuals

    r = [(x_sim - x_meas) / sigma_x ;  (p1_sim - p1_meas) / sigma_p]

taken at the log's valid samples, for every joint: position ``x`` (not in ``pressure`` mode,
where the measured position is imposed) and chamber-1 pressure ``p1`` (where logged), each
divided by its noise level ``sigma`` (given, or estimated from the log by
:func:`noise_level`), so that each sample counts by what it tells.

The fitted values are scaled to O(1) by their nominal values (the model's, or the middle of the
bounds for a nominal 0). The search starts from a seeded spread inside the bounds (the nominal
point and a Latin hypercube), evaluated at once; the best few are refined. Every simulation
(the starts, the finite-difference columns of each Jacobian) is an independent case run on the
study engine's worker pool (:class:`pneumarm.study.backends.LocalBackend`), with a progress bar.

At the optimum the 95 % intervals come from the central-difference Jacobian ``J`` there:
``cov = s^2 (J^T J)^-1`` with ``s^2 = |r|^2 / (N - k)`` (N residuals, k fitted values), so a
misfit beyond the noise widens them; ``value +- t(0.975, N - k) sqrt(cov_ii)``. Warnings name
what the log does not determine: a singular ``J^T J`` (keys that act only together), an
interval wider than :data:`WIDE_INTERVAL` of the value, a correlation beyond
:data:`STRONG_CORRELATION`, a value at a bound.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np

from pneumarm import _validate as v
from pneumarm.errors import ParameterError, SimulationError
from pneumarm.experiment.log_replay import MODES, Replay, replay_log
from pneumarm.experiment.measured_log import MeasuredLog

if TYPE_CHECKING:
    from pneumarm.model.loader import PneumaticModel

__all__ = ["DEFAULT_SPAN", "IDENTIFICATION_FILE", "IDENTIFIED_FILE", "STRONG_CORRELATION", "WIDE_INTERVAL",
           "FitKey", "Identification", "fragment_text", "identification_json", "identify", "noise_level",
           "parse_fit", "write_identification"]

IDENTIFICATION_FILE = "identification.json"
IDENTIFIED_FILE = "identified.toml"
DEFAULT_SPAN = 2.0
"""Default bounds of a fitted key: its nominal value divided and multiplied by this factor
(within the key's allowed range)."""
WIDE_INTERVAL = 0.10
"""A 95 % interval whose half-width exceeds this fraction of the value is flagged."""
STRONG_CORRELATION = 0.95
"""A correlation of two fitted values beyond this (in magnitude) is flagged."""
SINGULAR = 1e-10
"""J^T J counts as singular where a singular value of the scaled J falls below this fraction
of the largest (a direction the log does not see)."""
NOISE_FLOOR = {"position": 1e-7, "p1": 10.0}
"""Smallest noise level an estimate gives, in [m] (or [rad]) and [Pa]: a log without noise
would otherwise weigh its samples without bound."""
PENALTY = 1e3
"""Residual (in noise levels) of every sample of a trial whose replay fails (diverges, or values
the model refuses together, such as a stiction below the Coulomb friction)."""
_STEP = 1e-3
"""Finite-difference step of the Jacobian in scaled units (a 0.1 % change of a nominal value)."""


@dataclass(frozen=True, kw_only=True)
class FitKey:
    """One fitted value and the ``--set`` keys it sets (several: one value shared, e.g. Fc = Fs).

    Attributes:
        keys: The ``--set`` keys it sets, e.g. ``("extend.valve.fill_area",)``.
        low, high: Bounds of the search, in the key's unit.
        initial: Nominal value (the model's) in the key's unit.
        unit: The key's SI unit.
    """

    keys: tuple[str, ...]
    low: float
    high: float
    initial: float
    unit: str

    @property
    def name(self) -> str:
        """The keys joined by ``+``: the value's name in ``identification.json``."""
        return "+".join(self.keys)

    @property
    def scale(self) -> float:
        """Scaling to O(1) [unit]: the nominal value, else the bounds' width."""
        return abs(self.initial) if self.initial != 0.0 else self.high - self.low


def parse_fit(items: Sequence[str], model: PneumaticModel, controller: str | None = None) -> list[FitKey]:
    """``--fit`` items: ``KEY[+KEY...][=LO:HI]``, several per item separated by commas.

    A key is a number-valued ``--set`` key of an actuator, valve, controller setting or body
    mass (``pneumarm list --parameters MODEL``), or one element of a pair
    (``extend.valve.fill_discharge.0``). Keys joined by ``+`` share one fitted value. Without
    bounds a key is searched in [nominal / :data:`DEFAULT_SPAN`, nominal * DEFAULT_SPAN], within
    its allowed range.

    Raises:
        ParameterError: naming the item, for an unknown or non-numeric key, a key fitted twice,
            bounds that are no numbers, empty, outside the key's allowed range, or missing for a
            key whose nominal value is 0.
    """
    from pneumarm.experiment.parameters import parameters, suggest

    known = parameters(model, controller)
    fitted: list[FitKey] = []
    seen: set[str] = set()
    for item in (part.strip() for entry in items for part in entry.split(",")):
        if not item:
            continue
        names, sep, bounds = item.partition("=")
        group: list[tuple[str, float, float | None, float | None, str]] = []
        for key in (k.strip() for k in names.split("+")):
            target = known.get(key)
            value: Any = None
            if target is None and key.rsplit(".", 1)[-1].isdigit():  # an element of a pair
                parent = known.get(key.rsplit(".", 1)[0])
                index = int(key.rsplit(".", 1)[-1])
                if parent is not None and isinstance(parent.value, tuple) and index < len(parent.value):
                    target, value = parent, parent.value[index]
            elif target is not None:
                value = target.value
            if target is None:
                near = suggest(key, list(known))
                raise ParameterError(f"--fit {item!r}: {key!r} is no parameter of model {model.name!r}"
                                     + (f"; did you mean {' or '.join(near)}?" if near else "")
                                     + " (pneumarm list --parameters MODEL lists them)")
            if target.section not in ("actuator", "controller", "scene") or isinstance(value, bool) \
                    or not isinstance(value, (int, float)):
                raise ParameterError(f"--fit {item!r}: {key!r} is not a number of an actuator, valve, controller "
                                     "setting or body mass; only those can be fitted")
            if key in seen:
                raise ParameterError(f"--fit {item!r}: {key!r} is fitted twice")
            seen.add(key)
            low_bound, high_bound = _own_bounds(target, model)
            group.append((key, float(value), low_bound, high_bound, target.unit))
        initial = group[0][1]
        allowed_low = max((g[2] for g in group if g[2] is not None), default=-math.inf)
        allowed_high = min((g[3] for g in group if g[3] is not None), default=math.inf)
        if sep:
            low_text, colon, high_text = bounds.partition(":")
            try:
                low, high = float(low_text), float(high_text)
            except ValueError:
                low = high = math.nan
            if not colon or not (math.isfinite(low) and math.isfinite(high)) or low >= high:
                raise ParameterError(f"--fit {item!r}: bounds must be LO:HI, two finite numbers with LO < HI")
            if low < allowed_low or high > allowed_high:
                raise ParameterError(f"--fit {item!r}: bounds [{low:g}, {high:g}] leave the allowed range "
                                     f"[{allowed_low:g}, {allowed_high:g}] of {names}")
        else:
            if initial <= 0.0:
                raise ParameterError(f"--fit {item!r}: {group[0][0]} is {initial:g}: give bounds KEY=LO:HI "
                                     f"(the default [value / {DEFAULT_SPAN:g}, value * {DEFAULT_SPAN:g}] needs a "
                                     "positive value)")
            low = max(initial / DEFAULT_SPAN, allowed_low)
            high = min(initial * DEFAULT_SPAN, allowed_high)
        if not low <= initial <= high:
            initial = 0.5 * (low + high)
        fitted.append(FitKey(keys=tuple(g[0] for g in group), low=low, high=high, initial=initial, unit=group[0][4]))
    if not fitted:
        raise ParameterError("--fit: name at least one key to fit")
    return fitted


def _own_bounds(target: Any, model: PneumaticModel) -> tuple[float | None, float | None]:
    """The key's allowed range without bounds set by another field (Fs >= Fc: Fc moves in a fit too)."""
    from pneumarm.actuator.parameter_paths import field_paths

    if target.section != "actuator" or target.joint not in model.parameters:
        return target.low, target.high
    found = next((f for f in field_paths(model.parameters[target.joint]) if f.path == target.field), None)
    if found is None or found.spec is None:
        return target.low, target.high
    return (None if isinstance(found.spec.low, v.Ref) else target.low,
            None if isinstance(found.spec.high, v.Ref) else target.high)


def noise_level(values: np.ndarray) -> float:
    """The white-noise level of a sampled signal from its second differences (robust), in its unit.

    For white noise of level sigma, ``x[i+1] - 2 x[i] + x[i-1]`` has the standard deviation
    ``sqrt(6) sigma``; its median absolute deviation (times 1.4826) ignores the few samples
    where the signal itself bends sharply (a valve switching). Samples next to a missing one
    are skipped; 0 if fewer than 3 samples remain.
    """
    x = np.asarray(values, dtype=float)
    d2 = x[2:] - 2.0 * x[1:-1] + x[:-2]
    d2 = d2[np.isfinite(d2)]
    if d2.size == 0:
        return 0.0
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / math.sqrt(6.0))


@dataclass(frozen=True, kw_only=True)
class _Job:
    """What a worker needs to evaluate a trial (pickled to it with each trial)."""

    log: MeasuredLog
    model: str
    assignments: tuple[str, ...]
    fit: tuple[FitKey, ...]
    mode: str
    controller: str
    controller_options: tuple[tuple[str, Any], ...]
    noise: Mapping[str, Mapping[str, float]]  # signal -> joint -> level


INITIAL = "initial."
"""Prefix of the nuisance values of a fit: the offsets of the replay's initial state from the
log's first sample, ``initial.<joint>.position`` and ``initial.<joint>.p1``."""


def _offset_bounds(log: MeasuredLog, model: PneumaticModel, joint: str, signal: str, spread: float
                   ) -> tuple[float, float]:
    """Bounds of an initial-state offset: +-``spread``, kept where the replay's start stays in the joint's range.

    A log that starts at an end stop (the single axis's retracted end) would otherwise put half
    the trials' start outside the joint, which the simulator refuses.
    """
    if signal != "position":
        return -spread, spread
    values = log.signal(signal, joint)
    first = float(values[np.flatnonzero(np.isfinite(values))[0]])
    low, high = next((s.lower, s.upper) for s in model.joint_specs() if s.name == joint)  # +-inf if unlimited
    if not low <= first <= high:  # outside the joint: the nominal replay refuses it with the reason
        return -spread, spread
    return max(-spread, low - first), min(spread, high - first)


def _trial_assignments(job: _Job, values: Sequence[float]) -> list[str]:
    out = list(job.assignments)
    for key, value in zip(job.fit, values):
        out.extend(f"{k}={float(value)!r}" for k in key.keys if not k.startswith(INITIAL))
    return out


def _started(job: _Job, values: Sequence[float]) -> MeasuredLog:
    """The log with its first valid position and p1 moved by the trial's initial-state offsets."""
    offsets = {key.keys[0]: float(value) for key, value in zip(job.fit, values) if key.keys[0].startswith(INITIAL)}
    if not offsets:
        return job.log
    signals = {name: dict(by_joint) for name, by_joint in job.log.signals.items()}
    for name, offset in offsets.items():
        _, joint, signal = name.split(".")
        moved = np.array(signals[signal][joint], dtype=float)
        first = int(np.flatnonzero(np.isfinite(moved))[0])
        moved[first] += offset
        signals[signal][joint] = moved
    return dataclasses.replace(job.log, signals=signals)


def _setup(job: _Job, values: Sequence[float]) -> tuple[Any, dict[str, Any]]:
    """The trial's model and replay options (with its controller for a closed loop)."""
    import copy

    from pneumarm.experiment.assignments import parse_assignments
    from pneumarm.study.execute import base_model

    base = base_model(job.model)
    fresh = dataclasses.replace(base, model=copy.copy(base.model))
    model, run, cascades, options = parse_assignments(_trial_assignments(job, values), fresh, job.controller)
    replay: dict[str, Any] = {k: run[k] for k in ("control_period", "timestep", "integrator", "sensors") if k in run}
    if job.mode == "closed":
        from pneumarm.control.registry import make_configured_controller
        from pneumarm.experiment.run import cascade_options

        options.update(dict(job.controller_options))
        if job.controller == "pwm_cascade":
            options = {**cascade_options(model), **options}
        replay["controller"] = make_configured_controller(job.controller, options, cascades, model.cascades)
    return model, replay


def _replay(job: _Job, values: Sequence[float]) -> tuple[Any, Replay]:
    model, options = _setup(job, values)
    return model, replay_log(model, _started(job, values), mode=job.mode, **options)


def _blocks(job: _Job) -> list[tuple[str, str]]:
    """The residual blocks (signal, joint) of the job, in order."""
    blocks = []
    for joint in job.log.joints:
        if job.mode != "pressure":
            blocks.append(("position", joint))
        if job.log.has("p1", joint):
            blocks.append(("p1", joint))
    return blocks


def _residuals_of(job: _Job, replay: Replay) -> np.ndarray:
    parts = []
    for signal, joint in _blocks(job):
        measured = job.log.signal(signal, joint)
        ok = np.isfinite(measured)
        parts.append((replay.at(signal, joint, job.log.time[ok]) - measured[ok]) / job.noise[signal][joint])
    return np.concatenate(parts)


def _evaluate(task: tuple[_Job, tuple[float, ...]]) -> np.ndarray | None:
    """The weighted residuals of one trial (None: its replay failed). Runs in a worker."""
    job, values = task
    try:
        _, replay = _replay(job, values)
    except (SimulationError, ParameterError):  # diverged, or values the model refuses together (Fs < Fc)
        return None
    return _residuals_of(job, replay)


@dataclass(frozen=True, kw_only=True)
class Identification:
    """The result of :func:`identify`.

    Attributes:
        fit: The fitted values' keys and bounds.
        values: Fitted values, one per :attr:`fit` entry, in the keys' units.
        ci95: 95 % intervals (lo, hi) per value; (nan, nan) where the log does not determine it.
        correlation: Correlation matrix of the fitted values (nan where undetermined).
        warnings: What the log does not determine, in words.
        mode: The replay mode of the fit.
        noise: Noise levels used as weights: ``noise[signal][joint]`` (signal ``position`` in
            [m] or [rad], ``p1`` in [Pa]) and whether they were estimated from the log.
        noise_estimated: Whether the noise levels were estimated from the log.
        before, after: ``{"position_rms_m", "position_rms_rad", "pressure_rms_pa"}`` of the
            replay with the nominal and the fitted values (the worst joint's; None: no signal).
        evaluations: Replays run.
        starts: (start values, weighted residual norm^2) of each start point, screened.
        cost: Final sum of squared weighted residuals / 2.
        residuals: Number of residuals N.
        log: The log's source; model: the model's name; assignments: the fixed ``--set`` items.
        stages: Per stage (mode): its mode, values at its end, cost and evaluations.
        initial_offsets: Fitted offsets of the replay's initial state from the log's first
            sample, ``{"<joint>.position": [m or rad], "<joint>.p1": [Pa]}``.
        replays: The replays with the nominal and fitted values (for plots; not in the JSON).
    """

    fit: tuple[FitKey, ...]
    values: tuple[float, ...]
    ci95: tuple[tuple[float, float], ...]
    correlation: np.ndarray
    warnings: tuple[str, ...]
    mode: str
    noise: Mapping[str, Mapping[str, float]]
    noise_estimated: bool
    before: Mapping[str, float | None]
    after: Mapping[str, float | None]
    evaluations: int
    starts: tuple[tuple[tuple[float, ...], float], ...]
    cost: float
    residuals: int
    log: str
    model: str
    assignments: tuple[str, ...]
    stages: tuple[Mapping[str, Any], ...] = ()
    initial_offsets: Mapping[str, float] = field(default_factory=dict)
    replays: Mapping[str, Replay] = field(default_factory=dict, repr=False)

    def value(self, key: str) -> float:
        """The fitted value of ``key`` (a ``--set`` key or a value's ``+``-joined name)."""
        for entry, value in zip(self.fit, self.values):
            if key == entry.name or key in entry.keys:
                return value
        raise ParameterError(f"{key!r} was not fitted; fitted: {[e.name for e in self.fit]}")

    def interval(self, key: str) -> tuple[float, float]:
        """The 95 % interval of ``key``."""
        for entry, ci in zip(self.fit, self.ci95):
            if key == entry.name or key in entry.keys:
                return ci
        raise ParameterError(f"{key!r} was not fitted; fitted: {[e.name for e in self.fit]}")


class _Evaluator:
    """Runs trials on the backend, counts them on the progress bar, keeps the last few results."""

    def __init__(self, job: _Job, backend: Any, progress: Any, size: int) -> None:
        self.job, self.backend, self.progress = job, backend, progress
        self.size = size  # residuals per trial
        self.count = 0
        self._cache: dict[bytes, np.ndarray] = {}

    def physical(self, z: np.ndarray) -> tuple[float, ...]:
        return tuple(float(zi * key.scale) for zi, key in zip(z, self.job.fit))

    def many(self, points: Sequence[np.ndarray]) -> list[np.ndarray]:
        """The weighted residuals at scaled ``points`` (a failed replay: :data:`PENALTY` everywhere)."""
        points = [np.asarray(p, dtype=float) for p in points]
        known = {p.tobytes(): self._cache[p.tobytes()] for p in points if p.tobytes() in self._cache}
        todo = list({p.tobytes(): p for p in points if p.tobytes() not in known}.values())
        if todo:
            self.progress.total += len(todo)
            found = self.backend.map(_evaluate, [(self.job, self.physical(p)) for p in todo])
            for p, r in zip(todo, found):
                self.count += 1
                self.progress.update("ok" if r is not None else "diverged",
                                     ", ".join(f"{k.name}={x:.4g}" for k, x in zip(self.job.fit, self.physical(p))))
                known[p.tobytes()] = np.full(self.size, PENALTY) if r is None else r
        if len(self._cache) > 256:
            self._cache.clear()
        self._cache.update(known)
        return [known[p.tobytes()] for p in points]

    def one(self, z: np.ndarray) -> np.ndarray:
        return self.many([np.asarray(z, dtype=float)])[0]

    def jacobian(self, z: np.ndarray, low: np.ndarray, high: np.ndarray, central: bool = False) -> np.ndarray:
        """Finite-difference Jacobian at scaled ``z``, its columns run at once (steps kept inside the bounds)."""
        z = np.asarray(z, dtype=float)
        steps = []
        for i in range(z.size):
            h = _STEP * max(1.0, abs(z[i]))
            forward = z[i] + h <= high[i]
            plus, minus = z.copy(), z.copy()
            if central and z[i] - h >= low[i] and forward:
                plus[i] += h
                minus[i] -= h
                steps.append((plus, minus, 2.0 * h))
            elif forward:
                plus[i] += h
                steps.append((plus, z, h))
            else:
                minus[i] -= h
                steps.append((z, minus, h))
        values = self.many([z] + [p for s in steps for p in s[:2]])
        found = dict(zip((p.tobytes() for p in [z] + [p for s in steps for p in s[:2]]), values))
        return np.column_stack([(found[a.tobytes()] - found[b.tobytes()]) / h for a, b, h in steps])


def _figures(job: _Job, replay: Replay, model: Any) -> dict[str, float | None]:
    from pneumarm.experiment.comparison import comparison

    result = comparison(job.log, replay, model)
    return {k: result[k] for k in ("position_rms_m", "position_rms_rad", "pressure_rms_pa")}


def identify(log: MeasuredLog, model: str, fit: Sequence[FitKey], *, assignments: Sequence[str] = (),
             mode: str | Sequence[str] = "pressure,open", controller: str | None = None,
             controller_options: Mapping[str, Any] | None = None,
             noise: Mapping[str, float] | None = None, starts: int = 6, refine: int = 1, seed: int = 0,
             max_evaluations: int = 60, initial_state: bool = True, workers: int | None = None,
             stream: TextIO | None = None) -> Identification:
    """Fit ``fit`` to ``log`` (see the module's docstring).

    Args:
        log: The measured log (read for the model).
        model: The model's name or folder.
        fit: The values to fit (:func:`parse_fit`).
        assignments: Fixed ``--set`` items applied before the fitted ones (``--params`` files'
            items, then ``--set``).
        mode: Replay mode: ``pressure`` (the measured position imposed; residuals of p1 only),
            ``open`` or ``closed`` (residuals of position and p1); or stages, a comma-separated
            text or a sequence, each started from the last one's result (the first from the
            spread of start points). Default ``pressure,open``: the valve and volume
            parameters without the open loop's drift, then everything against position too.
        controller: Controller of a closed-loop replay (name or import path; None: the model's
            default, :func:`pneumarm.control.registry.default_controller`).
        controller_options: Its keyword options.
        noise: Noise levels ``{"position": [m or rad], "pressure": [Pa]}`` weighting the
            residuals (a missing one is estimated per joint from the log, :func:`noise_level`).
        starts: Start points screened: the nominal values and ``starts - 1`` Latin-hypercube
            points inside the bounds (seeded by ``seed``).
        refine: Best start points refined by least squares.
        seed: Seed of the start points.
        max_evaluations: Most residual evaluations of each refinement (least_squares' max_nfev).
        workers: Worker processes (default: every core; 1: in this process).
        stream: Where the progress bar goes (default stderr).

    Raises:
        ParameterError: for an unknown mode, a log without the signals the mode needs, or a fit
            the nominal replay cannot run.
        SimulationError: if the replay with the nominal values fails.
    """
    from scipy.optimize import least_squares
    from scipy.stats import qmc
    from scipy.stats import t as student

    from pneumarm.control.registry import default_controller
    from pneumarm.study.backends import LocalBackend
    from pneumarm.study.progress import Progress

    modes = tuple(m.strip() for m in mode.split(",")) if isinstance(mode, str) else tuple(mode)
    for m in modes:
        v.one_of("identify", "mode", m, MODES)
    if not modes:
        raise ParameterError("identify: mode = '': name one of " f"{list(MODES)}")
    for name, count in (("starts", starts), ("refine", refine), ("max_evaluations", max_evaluations)):
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise ParameterError(f"identify: {name} = {count!r}: must be an integer >= 1")
    fit = tuple(fit)
    levels: dict[str, dict[str, float]] = {"position": {}, "p1": {}}
    estimated = False
    for joint in log.joints:
        for signal, name in (("position", "position"), ("p1", "pressure")):
            if not log.has(signal, joint):
                continue
            given = (noise or {}).get(name)
            if given is not None:
                v.positive("identify", f"noise {name}", given)
                levels[signal][joint] = float(given)
            else:
                estimated = True
                levels[signal][joint] = max(noise_level(log.signal(signal, joint)), NOISE_FLOOR[signal])
    user = len(fit)
    if initial_state:  # the replay starts from the first sample: its noise would drift an open loop
        from pneumarm.study.execute import base_model

        loaded = base_model(model)
        for joint in log.joints:
            for signal in ("position", "p1"):
                if log.has(signal, joint) and (signal == "p1" or any(m != "pressure" for m in modes)):
                    spread = 10.0 * levels[signal][joint]
                    low, high = _offset_bounds(log, loaded, joint, signal, spread)
                    fit += (FitKey(keys=(f"{INITIAL}{joint}.{signal}",), low=low, high=high, initial=0.0,
                                   unit="Pa" if signal == "p1" else "m or rad"),)
    controller = controller or default_controller(model)
    jobs = [_Job(log=log, model=model, assignments=tuple(assignments), fit=fit, mode=m, controller=controller,
                 controller_options=tuple(sorted((controller_options or {}).items())), noise=levels) for m in modes]
    for job in jobs:
        if not _blocks(job):
            raise ParameterError(f"log {log.source!r}: mode {job.mode!r} fits the chamber-1 pressure; the log has "
                                 "no p1_pa (--mode open fits the position alone)")
    job = jobs[-1]
    nominal_model, nominal = _replay(job, tuple(k.initial for k in fit))  # refuses bad input before the pool starts
    scale = np.array([k.scale for k in fit])
    low = np.array([k.low for k in fit]) / scale
    high = np.array([k.high for k in fit]) / scale
    z0 = np.array([k.initial for k in fit]) / scale
    points = [z0]
    if starts > 1:
        sample = qmc.LatinHypercube(d=len(fit), seed=seed).random(starts - 1)
        points += [np.concatenate([(low + s * (high - low))[:user], z0[user:]]) for s in sample]
    backend = LocalBackend(workers)
    progress = Progress(0, stream=stream)
    count = 0
    stages: list[dict[str, Any]] = []
    try:
        backend.start(models=(model,))
        z = z0
        screened: list[np.ndarray] = []
        for number, stage in enumerate(jobs):
            size = _residuals_of(stage, _replay(stage, tuple(k.initial for k in fit))[1]).size
            evaluator = _Evaluator(stage, backend, progress, size)
            if number == 0:  # the spread of start points, screened at once
                screened = evaluator.many(points)
                order = [points[i] for i in np.argsort([float(r @ r) for r in screened])[:refine]]
            else:  # a later stage starts where the one before ended
                order = [z]
            best: Any = None
            for start in order:
                solution = least_squares(evaluator.one, start, jac=lambda x, e=evaluator: e.jacobian(x, low, high),
                                         bounds=(low, high), method="trf", x_scale=1.0, xtol=1e-8, ftol=1e-10,
                                         gtol=1e-10, max_nfev=max_evaluations)
                if best is None or solution.cost < best.cost:
                    best = solution
            z = np.clip(best.x, low, high)
            stages.append({"mode": stage.mode, "values": [float(x) for x in (z * scale)[:user]],
                           "cost": float(best.cost), "evaluations": evaluator.count})
            count += evaluator.count
        r = evaluator.one(z)
        jacobian = evaluator.jacobian(z, low, high, central=True)
        count = count - stages[-1]["evaluations"] + evaluator.count
    finally:
        backend.close()
        progress.close()
    every = tuple(float(x) for x in z * scale)
    values = every[:user]
    k = len(fit)
    dof = max(r.size - k, 1)
    s2 = float(r @ r) / dof
    J = jacobian / scale  # per unit of each key
    ci, corr, warnings = _intervals(fit, np.array(every), J, s2, dof, student, jacobian)
    ci, corr = ci[:user], corr[:user, :user]
    warnings = [w for w in warnings if INITIAL not in w]
    start = {f"{key.keys[0][len(INITIAL):]}": value for key, value in zip(fit[user:], every[user:])}
    fit = fit[:user]
    for key, value in zip(fit, values):
        span = key.high - key.low
        if min(value - key.low, key.high - value) < 1e-3 * span:
            warnings.append(f"{key.name} = {value:.6g} {key.unit} is at a bound of [{key.low:.6g}, {key.high:.6g}]: "
                            "the best fit may lie beyond it (widen the bounds KEY=LO:HI)")
    fitted_model, fitted = _replay(job, every)
    return Identification(
        fit=fit, values=values, ci95=ci, correlation=corr, warnings=tuple(warnings), mode=",".join(modes), noise=levels,
        noise_estimated=estimated, before=_figures(job, nominal, nominal_model),
        after=_figures(job, fitted, fitted_model), evaluations=count + 2, stages=tuple(stages),
        starts=tuple((tuple(float(x) for x in (p * scale)[:user]), float(s @ s)) for p, s in zip(points, screened)),
        initial_offsets=start,
        cost=0.5 * float(r @ r), residuals=int(r.size), log=log.source, model=model,
        assignments=tuple(assignments), replays={"before": nominal, "after": fitted})


def _intervals(fit: tuple[FitKey, ...], values: np.ndarray, J: np.ndarray, s2: float, dof: int, student: Any,
               scaled: np.ndarray) -> tuple[tuple[tuple[float, float], ...], np.ndarray, list[str]]:
    """95 % intervals, correlations and warnings from the Jacobian ``J`` (per unit) at the optimum."""
    k = len(fit)
    warnings: list[str] = []
    names = [key.name for key in fit]
    # Singular directions from the scaled Jacobian (its columns O(1)), normalised per column so
    # that a key the log hardly sees is not mistaken for a combination of keys.
    norms = np.linalg.norm(scaled, axis=0)
    undetermined = set()
    for i in np.flatnonzero(norms == 0.0):
        undetermined.add(int(i))
        warnings.append(f"{names[i]}: the log does not depend on it at all (J^T J is singular): not determined")
    columns = scaled / np.where(norms > 0.0, norms, 1.0)
    _, sv, vt = np.linalg.svd(columns, full_matrices=False)
    for s, direction in zip(sv, vt):
        if s < SINGULAR * sv[0]:
            involved = [names[i] for i in np.flatnonzero(np.abs(direction) > 0.1) if i not in undetermined]
            if len(involved) > 1:
                undetermined.update(names.index(n) for n in involved)
                warnings.append(f"{', '.join(involved)}: J^T J is singular: the log determines only a combination "
                                "of them (e.g. a product), not each one")
    t95 = float(student.ppf(0.975, dof))
    ci: list[tuple[float, float]] = []
    corr = np.full((k, k), math.nan)
    try:
        cov = s2 * np.linalg.inv(J.T @ J) if not undetermined else None
    except np.linalg.LinAlgError:
        cov = None
    if cov is None or not np.all(np.isfinite(cov)) or np.any(np.diag(cov) <= 0.0):
        if not undetermined:
            warnings.append(f"{', '.join(names)}: J^T J cannot be inverted: no intervals")
        return tuple((math.nan, math.nan) for _ in fit), corr, warnings
    sd = np.sqrt(np.diag(cov))
    corr = cov / np.outer(sd, sd)
    for n, key in enumerate(fit):
        half = t95 * float(sd[n])
        ci.append((float(values[n] - half), float(values[n] + half)))
        if half > WIDE_INTERVAL * abs(values[n]):
            warnings.append(f"{key.name}: the 95 % interval is +-{half / abs(values[n]) * 100:.0f} % of the value: "
                            "the log hardly determines it")
    for a in range(k):
        for b in range(a + 1, k):
            if abs(corr[a, b]) > STRONG_CORRELATION:
                warnings.append(f"{names[a]} and {names[b]} are correlated {corr[a, b]:+.3f}: the log determines "
                                "mainly a combination of them")
    return tuple(ci), corr, warnings


def _number(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def identification_json(result: Identification, files: Sequence[str] = ()) -> dict[str, Any]:
    """The content of ``identification.json`` (JSON-ready: no NaN, undetermined values are null)."""
    parameters = {}
    for key, value, ci in zip(result.fit, result.values, result.ci95):
        parameters[key.name] = {"value": value, "ci95": [_number(ci[0]), _number(ci[1])], "unit": key.unit,
                                "initial": key.initial, "bounds": [key.low, key.high], "keys": list(key.keys)}
    matrix = [[_number(float(x)) for x in row] for row in result.correlation]
    return {"format": "pneumarm-identification", "version": 1, "log": result.log, "model": result.model,
            "mode": result.mode, "set": list(result.assignments),
            "parameters": parameters,
            "correlation": {"keys": [k.name for k in result.fit], "matrix": matrix},
            "fit": dict(result.after), "before": dict(result.before),
            "initial_state": dict(result.initial_offsets),
            "weighting": {"position": {j: x for j, x in result.noise["position"].items()},
                          "pressure": {j: x for j, x in result.noise["p1"].items()},
                          "estimated": result.noise_estimated,
                          "rule": "residual / noise level at each valid sample; position not in pressure mode"},
            "stages": [dict(stage) for stage in result.stages],
            "residuals": result.residuals, "cost": result.cost, "evaluations": result.evaluations,
            "starts": [{"values": list(p), "sum_of_squares": s} for p, s in result.starts],
            "warnings": list(result.warnings), "files": [IDENTIFICATION_FILE, IDENTIFIED_FILE, *files]}


def fragment_text(result: Identification, model: PneumaticModel) -> str:
    """``identified.toml``: a ``pneumatics.toml`` fragment of the fitted values (``--params`` reads it).

    Keys of actuators and valves go into ``[actuators.<joint>...]`` tables, controller settings
    into ``[controllers.<joint>]``; a fitted element of a pair writes the whole pair (the other
    element as the model has it); body masses have no place in a fragment and are listed in a
    comment (apply them with ``--set``).
    """
    tables: dict[str, dict[str, Any]] = {}
    elsewhere = []
    for key, value in zip(result.fit, result.values):
        for name in key.keys:
            parts = name.split(".")
            if parts[0] == "scene":
                elsewhere.append(f"{name}={value!r}")
                continue
            prefix = "controllers" if parts[0] == "controller" else "actuators"
            path = parts[1:] if parts[0] == "controller" else parts
            if path[-1].isdigit():  # one element of a pair: the whole pair
                index = int(path[-1])
                path = path[:-1]
                current = list(_current(model, prefix, path))
                table = tables.setdefault(".".join([prefix, *path[:-1]]), {})
                pair = table.get(path[-1], current)
                pair[index] = value
                table[path[-1]] = pair
                continue
            tables.setdefault(".".join([prefix, *path[:-1]]), {})[path[-1]] = value
    lines = ["# Fitted by pneumarm identify: apply with --params identified.toml (docs/calibration.md).",
             f"# log: {Path(result.log).name}; model: {result.model}; mode: {result.mode}"]
    if result.assignments:
        lines.append(f"# fitted with these fixed: {' '.join(result.assignments)}")
    if elsewhere:
        lines.append(f"# not in a fragment, apply with --set: {' '.join(elsewhere)}")
    lines.append("schema = 1")
    for heading, entries in sorted(tables.items()):  # a table before its nested ones
        lines.append("")
        lines.append(f"[{heading}]")
        for name, value in entries.items():
            lines.append(f"{name} = {_toml(value)}")
    return "\n".join(lines) + "\n"


def _current(model: PneumaticModel, prefix: str, path: list[str]) -> tuple[float, ...]:
    from pneumarm.experiment.parameters import parameters

    key = ".".join(path) if prefix == "actuators" else "controller." + ".".join(path)
    return tuple(parameters(model)[key].value)


def _toml(value: Any) -> str:
    if isinstance(value, list):
        return "[" + ", ".join(_toml(x) for x in value) + "]"
    return repr(float(value))


def write_identification(result: Identification, model: PneumaticModel, out: str | Path, *,
                         files: Sequence[str] = ()) -> dict[str, Any]:
    """Write ``identification.json`` and ``identified.toml`` into ``out``; return the JSON's content.

    Raises:
        ParameterError: if a file cannot be written.
    """
    folder = Path(out)
    content = identification_json(result, files)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        (folder / IDENTIFIED_FILE).write_text(fragment_text(result, model), encoding="utf-8")
        temporary = folder / f".{IDENTIFICATION_FILE}.tmp"
        temporary.write_text(json.dumps(content, indent=2) + "\n", encoding="utf-8")
        temporary.replace(folder / IDENTIFICATION_FILE)
    except OSError as error:
        raise ParameterError(f"output folder {str(folder)!r}: cannot be written: {error.strerror or error}") from None
    return content
