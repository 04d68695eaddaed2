"""An independent reference of the single-axis step protocols, straight from docs/physics.md.

It shares no code with pneumarm: the plant is docs/physics.md's single-axis model written out
again (polytropic chamber 1 with the reference state at the initial state, eq 4 orifices with
Cd = Ca - Cb p_down/p_up, Karnopp stick-slip with break-away at Fs, hard end stops with an
inelastic impact), integrated by scipy's ``solve_ivp`` between events (valve edges, stick, slip,
stop) at a tight tolerance; the controller is the paper's cascade as docs/physics.md states it,
sampled every control period, with the latched PWM. Only the parameter values are read from the
model's ``pneumatics.toml`` (with ``tomllib``), so both sides simulate the same axis.

    python scripts/reference_step.py --start end --step 0.025 --natural-frequency 30
    python scripts/reference_step.py --start end --natural-frequency 30 --compare
    python scripts/reference_step.py --start end --natural-frequency 30 40 --limit-command
    python scripts/reference_step.py --log steps.csv --natural-frequency 15 --duration 0.6 --axis av1=1.7e-6

``--log`` writes a measured log (``time_s, duty, position_m, p1_pa, command_m`` every control
period, exact values) of the ``--steps`` command schedule from rest at mid-stroke, for
``pneumarm compare`` and ``pneumarm identify`` (docs/calibration.md); ``--axis FIELD=VALUE``
changes a field of the axis (``av1``, ``av2``, ``v10``, ``fc``, ``fs``, ...) from the model's value.

``--compare`` also runs pneumarm's ``run_step`` on the same case (pneumarm must be importable) and
prints both metrics, the largest differences over the first ``--window`` seconds and the first
control period where the latched duties differ. ``--limit-command``, ``--filter``,
``--anti-windup``, ``--filter-start``, ``--integrate-first``, ``--latch-delay``,
``--reference-pressure``, ``--pulse-step`` and ``--pwm`` select other readings of the model and
the controller, to measure how much each one moves the result; docs/physics.md, "The high-gain
end step", has the numbers.
"""

from __future__ import annotations

import argparse
import math
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

MODEL = Path(__file__).resolve().parent.parent / "models" / "single_axis" / "pneumatics.toml"
GAS_CONSTANT = 287.05  # J/(kg K), air
MID_POSITION = 0.1     # m
MID_HOLD = 0.5         # s


@dataclass(frozen=True, kw_only=True)
class Axis:
    """The single axis of docs/physics.md "Parameters" (SI units)."""

    ap1: float
    ap2: float
    v10: float
    stroke: float
    ps1: float
    ps2: float
    p4: float
    ts: float
    n: float
    gamma: float
    av1: float
    ca1: float
    cb1: float
    av2: float
    ca2: float
    cb2: float
    fc: float
    fs: float
    mass: float
    pwm_period: float
    pwm_latched: bool
    natural_frequency: float
    damping: float
    ki: float
    band: float
    alpha: float
    delta: float
    cutoff: float

    @staticmethod
    def load(path: Path, **overrides: Any) -> Axis:
        data = tomllib.loads(path.read_text())
        a, c = data["actuators"]["extend"], data["controllers"]["extend"]
        valve = a["valve"]
        values = dict(
            ap1=a["controlled_displacement"], ap2=a["regulated_displacement"], v10=a["dead_volume"],
            stroke=0.2, ps1=a["supply_pressure"], ps2=a["regulated_pressure"], p4=a["atmospheric_pressure"],
            ts=a["supply_temperature"], n=a["polytropic_exponent"],
            gamma=a.get("heat_capacity_ratio", 1.4), av1=valve["fill_area"],
            ca1=valve["fill_discharge"][0], cb1=valve["fill_discharge"][1], av2=valve["exhaust_area"],
            ca2=valve["exhaust_discharge"][0], cb2=valve["exhaust_discharge"][1], fc=a["coulomb_friction"],
            fs=a["stiction_friction"], mass=6.5, pwm_period=a["pwm_period"],
            pwm_latched=a.get("pwm_sampling", "latched") == "latched", natural_frequency=c["natural_frequency"],
            damping=c["damping_ratio"], ki=c["integral_gain"], band=c["pwm_band"],
            alpha=c["friction_feedforward_scale"], delta=c["friction_feedforward_threshold"],
            cutoff=c["filter_cutoff"])
        values.update(overrides)
        return Axis(**values)

    @property
    def f0(self) -> float:
        """F0 = Ap1 p4 + Ap2 (ps2 - p4) [N] (eq 13 as corrected)."""
        return self.ap1 * self.p4 + self.ap2 * (self.ps2 - self.p4)

    @property
    def holding_pressure(self) -> float:
        """p1 with Fp = 0 [Pa] (eq 14 without friction)."""
        return self.f0 / self.ap1


# --- the plant (docs/physics.md "Model") ------------------------------------------------------

def _flow(cd_a: float, cd_b: float, area: float, pu: float, tu: float, pd: float, g: float) -> float:
    """Eq 4: Cd A pu K / sqrt(Tu) N(pd/pu), pu >= pd, for a gas of heat capacity ratio g [kg/s]."""
    k = math.sqrt(g / GAS_CONSTANT * (2.0 / (g + 1.0)) ** ((g + 1.0) / (g - 1.0)))
    rc = (2.0 / (g + 1.0)) ** (g / (g - 1.0))
    kn = math.sqrt(rc ** (2.0 / g) - rc ** ((g + 1.0) / g))
    r = pd / pu
    big_n = 1.0 if r <= rc else math.sqrt(max(r ** (2.0 / g) - r ** ((g + 1.0) / g), 0.0)) / kn
    return (cd_a - cd_b * r) * area * pu * k / math.sqrt(tu) * big_n


def chamber_inflow(axis: Axis, p1: float, t1: float, valve_open: bool) -> float:
    """Net mass flow into chamber 1 [kg/s] (open: from the supply; shut: to the exhaust; either way reversible)."""
    if valve_open:
        if axis.ps1 >= p1:
            return _flow(axis.ca1, axis.cb1, axis.av1, axis.ps1, axis.ts, p1, axis.gamma)
        return -_flow(axis.ca1, axis.cb1, axis.av1, p1, t1, axis.ps1, axis.gamma)
    if p1 >= axis.p4:
        return -_flow(axis.ca2, axis.cb2, axis.av2, p1, t1, axis.p4, axis.gamma)
    return _flow(axis.ca2, axis.cb2, axis.av2, axis.p4, axis.ts, p1, axis.gamma)


def piston_force(axis: Axis, p1: float) -> float:
    """Fp = Ap1 (p1 - p4) - Ap2 (ps2 - p4) [N] (eq 5)."""
    return axis.ap1 * (p1 - axis.p4) - axis.ap2 * (axis.ps2 - axis.p4)


STUCK = 0


class Plant:
    """State y = [x, v, p1, integrated mass flow] and the friction mode (STUCK, +1 or -1 sliding)."""

    def __init__(self, axis: Axis, x0: float, p0: float, reference_pressure: float | None = None) -> None:
        self.axis = axis
        # docs/physics.md: the reference state (p10, T10) of the polytrope is the initial state.
        self.p10, self.t10 = (p0 if reference_pressure is None else reference_pressure), axis.ts
        self.y = np.array([x0, 0.0, p0, 0.0])
        self.mode = STUCK
        self.m10 = self.mass(self.y)

    def temperature(self, p1: float) -> float:
        return self.t10 * (p1 / self.p10) ** ((self.axis.n - 1.0) / self.axis.n)

    def mass(self, y: np.ndarray) -> float:
        """m1 = p1 V1 / (R T1) (eq 1) [kg]."""
        return float(y[2] * (self.axis.v10 + self.axis.ap1 * y[0]) / (GAS_CONSTANT * self.temperature(y[2])))

    def rhs(self, t: float, y: np.ndarray, valve_open: bool) -> list[float]:
        a = self.axis
        x, v, p1 = y[0], y[1], max(y[2], 1.0)
        t1 = self.temperature(p1)
        mdot = chamber_inflow(a, p1, t1, valve_open)
        if self.mode == STUCK:
            v = 0.0
            dv = 0.0
        else:
            dv = (piston_force(a, p1) - a.fc * self.mode) / a.mass
        dp = a.n * (GAS_CONSTANT * t1 * mdot - p1 * a.ap1 * v) / (a.v10 + a.ap1 * x)
        return [v, dv, dp, mdot]

    def events(self) -> list[Any]:
        a = self.axis
        out: list[Any] = []
        if self.mode == STUCK:
            x = self.y[0]
            if x < a.stroke:  # not held by the far stop: can break away forwards
                out.append(_event(lambda t, y, *_: piston_force(a, y[2]) - a.fs, +1.0))
            if x > 0.0:
                out.append(_event(lambda t, y, *_: piston_force(a, y[2]) + a.fs, -1.0))
        else:
            s = self.mode
            out.append(_event(lambda t, y, *_: y[1], -s))  # velocity reaches zero
            out.append(_event(lambda t, y, *_: y[0] - (a.stroke if s > 0 else 0.0), s))  # end stop
        return out

    def transition(self, which: int) -> None:
        """Apply the friction or stop law at the event ``which`` of :meth:`events` (docs/physics.md eq 5)."""
        a = self.axis
        fp = piston_force(a, self.y[2])
        if self.mode == STUCK:
            self.mode = 1 if fp > 0.0 else -1
            return
        self.y[1] = 0.0
        if which == 1:  # end stop: inelastic impact, held there while Fp pushes into it
            self.y[0] = a.stroke if self.mode > 0 else 0.0
            self.mode = STUCK
            return
        self.mode = STUCK if abs(fp) <= a.fs else (1 if fp > 0.0 else -1)

    def advance(self, t0: float, t1: float, valve_open: bool, rtol: float, atol: np.ndarray) -> None:
        t = t0
        while t < t1 - 1e-15:
            events = self.events()
            sol = solve_ivp(self.rhs, (t, t1), self.y, method="DOP853", rtol=rtol, atol=atol, args=(valve_open,),
                            events=events, dense_output=False)
            if not sol.success:
                raise RuntimeError(sol.message)
            self.y = sol.y[:, -1].copy()
            if sol.status == 1:
                which = next(i for i, te in enumerate(sol.t_events) if te.size)
                t = float(sol.t_events[which][0])
                self.y = sol.y_events[which][0].copy()
                self.transition(which)
            else:
                t = t1


def _event(function: Any, direction: float) -> Any:
    function.terminal = True
    function.direction = direction
    return function


# --- the controller (docs/physics.md "Controller") ----------------------------------------------

@dataclass(frozen=True, kw_only=True)
class Reading:
    """How the controller reads the points docs/physics.md leaves open.

    filter: "current" (y += a (u_k - y), the sample taken now enters now; a = 1 - exp(-2 pi f_s T)),
        "delayed" (exact zero-order-hold discretisation, y_k from u_{k-1}), or "tustin".
    anti_windup: "conditional" (freeze while the duty is saturated and the error pushes further
        into it), "clamp" (freeze whenever the duty is saturated) or "none".
    filter_start: "state" (filters start at the measured state) or "zero".
    integrate_first: add e_p T to the integral before computing u (False: after).
    limit_command: clip p_c to the attainable [p4, ps1] (not in docs/physics.md's controller).
    """

    filter: str = "current"
    anti_windup: str = "conditional"
    filter_start: str = "state"
    integrate_first: bool = False
    limit_command: bool = False


class Cascade:
    def __init__(self, axis: Axis, period: float, reading: Reading, x: float, v: float, p: float,
                 preset_duty: float | None) -> None:
        self.axis, self.period, self.reading = axis, period, reading
        self.kx = axis.natural_frequency ** 2
        self.kv = 2.0 * axis.damping * axis.natural_frequency
        tau = 1.0 / (2.0 * math.pi * axis.cutoff)
        self.decay = math.exp(-period / tau)
        self.tustin = (2.0 * tau - period) / (2.0 * tau + period)
        start = reading.filter_start == "state"
        self.v_f, self.p_f = (v, p) if start else (0.0, 0.0)
        self.v_last, self.p_last = self.v_f, self.p_f
        self.integral = 0.0
        if preset_duty is not None:
            self.integral = (preset_duty - 0.5) * 2.0 * axis.band / axis.ki

    def _filter(self, y: float, u: float, u_last: float) -> float:
        kind = self.reading.filter
        if kind == "current":
            return y + (1.0 - self.decay) * (u - y)
        if kind == "delayed":
            return self.decay * y + (1.0 - self.decay) * u_last
        return self.tustin * y + (1.0 - self.tustin) * 0.5 * (u + u_last)

    def compute(self, x_d: float, x: float, v: float, p: float) -> tuple[float, dict[str, float]]:
        a = self.axis
        self.v_f = self._filter(self.v_f, v, self.v_last)
        self.p_f = self._filter(self.p_f, p, self.p_last)
        self.v_last, self.p_last = v, p
        e = x_d - x
        f_ff = a.alpha * a.fc * math.copysign(1.0, e) if abs(e) > a.delta else 0.0
        force = a.mass * (self.kv * (0.0 - self.v_f) + self.kx * e) + f_ff
        p_c = (force + a.f0) / a.ap1
        if self.reading.limit_command:
            p_c = min(max(p_c, a.p4), a.ps1)
        e_p = p_c - self.p_f
        if self.reading.integrate_first:
            trial = self.integral + e_p * self.period
            d_trial = 0.5 + (e_p + a.ki * trial) / (2.0 * a.band)
            if not self._frozen(d_trial, e_p):
                self.integral = trial
            d = 0.5 + (e_p + a.ki * self.integral) / (2.0 * a.band)
        else:
            d = 0.5 + (e_p + a.ki * self.integral) / (2.0 * a.band)
            if not self._frozen(d, e_p):
                self.integral += e_p * self.period
        duty = min(max(d, 0.0), 1.0)
        return duty, {"v_f": self.v_f, "p_f": self.p_f, "integral": self.integral, "p_c": p_c, "friction_ff": f_ff}

    def _frozen(self, d: float, e_p: float) -> bool:
        kind = self.reading.anti_windup
        if kind == "conditional":
            return (d >= 1.0 and e_p > 0.0) or (d <= 0.0 and e_p < 0.0)
        if kind == "clamp":
            return d >= 1.0 or d <= 0.0
        return False


def hold_duty(axis: Axis, p1: float) -> float:
    """Duty with zero mean mass flow at p1 and rest, the chamber at Ts [-]."""
    fill = chamber_inflow(axis, p1, axis.ts, True)
    out = chamber_inflow(axis, p1, axis.ts, False)
    return -out / (fill - out)


# --- the protocol (docs/physics.md "Scenario protocols") ----------------------------------------

def simulate(axis: Axis, start: str, step: float, *, duration: float = 2.5, control_period: float = 1e-3,
             reading: Reading = Reading(), rtol: float = 1e-10, reference_pressure: float | None = None,
             latch_delay: int = 0, pulse_step: float | None = None,
             schedule: tuple[tuple[float, float], ...] | None = None) -> dict[str, np.ndarray]:
    """Run one step; return per-control-period samples at the period starts (before the controller runs).

    Args:
        reference_pressure: p10 of the polytrope in [Pa] (None: the initial p1, as docs/physics.md says).
        latch_delay: Control periods between the controller's sample and the duty the valve latches
            (0: the duty computed from the samples at the carrier start).
        pulse_step: Round each pulse width up to a whole number of these steps in [s], as a
            simulator does whose valve is switched only at its physics steps (None: exact widths).
        schedule: (time [s], command [m]) pairs from the run's start, in order: the command is
            the last one whose time has come (None: the protocol's single step after the hold).
    """
    if start == "end":
        x0, p0, hold, preset = 0.0, axis.p4, 0.0, None
    else:
        x0, p0, hold = MID_POSITION, axis.holding_pressure, MID_HOLD
        preset = hold_duty(axis, p0)
    plant = Plant(axis, x0, p0, reference_pressure)
    cascade = Cascade(axis, control_period, reading, x0, 0.0, p0, preset)
    atol = np.array([1e-12, 1e-11, 1e-6, 1e-16])
    periods = round((hold + duration) / control_period)
    carrier = round(axis.pwm_period / control_period)
    names = ("t", "x", "v", "p1", "duty", "valve_duty", "v_f", "p_f", "integral", "p_c", "friction_ff",
             "friction", "mass_error")
    rows = []
    latched = 0.0
    duties = [0.0] * (latch_delay + 1)
    for k in range(periods):
        t = k * control_period
        x, v, p1 = (float(c) for c in plant.y[:3])
        x_d = x0 if t < hold - 1e-12 else x0 + step
        if schedule is not None:
            x_d = next((x for ts, x in reversed(schedule) if t >= ts - 1e-12), x0)
        duty, state = cascade.compute(x_d, x, v, p1)
        duties = [*duties[1:], duty]
        if not axis.pwm_latched or k % carrier == 0:
            latched = duties[0]
        fp = piston_force(axis, p1)
        friction = axis.fc * plant.mode if plant.mode != STUCK else (
            fp if abs(fp) <= axis.fs or (x <= 0.0 and fp < 0.0) or (x >= axis.stroke and fp > 0.0) else float("nan"))
        mass_error = plant.mass(plant.y) - plant.m10 - plant.y[3]
        rows.append((t, x, v, p1, duty, latched, state["v_f"], state["p_f"], state["integral"], state["p_c"],
                     state["friction_ff"], friction, mass_error))
        t_next = t + control_period
        if axis.pwm_latched:
            carrier_start = (k - k % carrier) * control_period
        else:
            carrier_start = math.floor(t / axis.pwm_period + 1e-9) * axis.pwm_period
        width = latched * axis.pwm_period
        if pulse_step is not None:
            width = math.ceil(width / pulse_step - 1e-9) * pulse_step
        edge = carrier_start + width
        if latched >= 1.0 or edge >= t_next:
            plant.advance(t, t_next, True, rtol, atol)
        elif edge <= t:
            plant.advance(t, t_next, False, rtol, atol)
        else:
            plant.advance(t, edge, True, rtol, atol)
            plant.advance(edge, t_next, False, rtol, atol)
    columns = np.array(rows)
    out = {name: columns[:, i] for i, name in enumerate(names)}
    out["step_time"] = np.array(hold)
    out["start"], out["target"] = np.array(x0), np.array(x0 + step)
    return out


def metrics(run: dict[str, np.ndarray]) -> dict[str, float]:
    """Delay, rise and overshoot as docs/physics.md defines them (from the step)."""
    t0, x0, target = float(run["step_time"]), float(run["start"]), float(run["target"])
    after = run["t"] >= t0 - 1e-12
    t, x = run["t"][after] - t0, run["x"][after]
    size = abs(target - x0)
    progress = math.copysign(1.0, target - x0) * (x - x0)

    def first(mask: np.ndarray) -> float:
        idx = np.flatnonzero(mask)
        return float(t[idx[0]]) if idx.size else math.nan

    peak = int(np.argmax(progress))
    return {"delay_s": first(progress >= 0.02 * size),
            "rise_s": first(progress >= 0.9 * size) - first(progress >= 0.1 * size),
            "overshoot_pct": max(0.0, float(progress[peak]) - size) / size * 100.0,
            "peak_time_s": float(t[peak]),
            "first_peak_pct": _first_peak(progress, size)}


def _first_peak(progress: np.ndarray, size: float) -> float:
    """Overshoot of the first maximum past the target [% of the step] (0 if it never passes it)."""
    past = np.flatnonzero(progress > size)
    if not past.size:
        return 0.0
    i = past[0]
    while i + 1 < progress.size and progress[i + 1] >= progress[i]:
        i += 1
    return (float(progress[i]) - size) / size * 100.0


def pneumarm_run(start: str, step: float, natural_frequency: float, duration: float,
                 timestep: float | None) -> dict[str, np.ndarray]:
    """The same case through pneumarm's run_step, in the same columns (true states at the period starts)."""
    import dataclasses

    from pneumarm_controllers import PwmCascadeController

    from pneumarm.experiment.scenarios import run_step
    from pneumarm.model.loader import load_model

    model = load_model("single_axis")
    settings = {"extend": dataclasses.replace(model.cascades["extend"], natural_frequency=natural_frequency)}
    result = run_step(PwmCascadeController(settings), start, step, duration=duration, model=model,
                      timestep=timestep)
    rec = result.recording
    return {"t": rec.times, "x": rec.signal("position", "extend"), "v": rec.signal("velocity", "extend"),
            "p1": rec.signal("pressure", "extend"), "valve_duty": rec.signal("duty", "extend"),
            "step_time": np.array(result.step_time), "start": np.array(rec.signal("position", "extend")[0]),
            "target": np.array(rec.signal("position", "extend")[0] + step)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--start", choices=("end", "mid"), default="end")
    parser.add_argument("--step", type=float, default=0.025, help="step size [m]")
    parser.add_argument("--natural-frequency", type=float, nargs="+", default=[30.0], help="omega_n [rad/s]")
    parser.add_argument("--duration", type=float, default=1.0, help="simulated time after the step [s]")
    parser.add_argument("--rtol", type=float, default=1e-10)
    parser.add_argument("--filter", choices=("current", "delayed", "tustin"), default="current")
    parser.add_argument("--anti-windup", choices=("conditional", "clamp", "none"), default="conditional")
    parser.add_argument("--filter-start", choices=("state", "zero"), default="state")
    parser.add_argument("--integrate-first", action="store_true")
    parser.add_argument("--limit-command", action="store_true", help="clip p_c to [p4, ps1]")
    parser.add_argument("--pwm", choices=("latched", "natural"), default="latched")
    parser.add_argument("--reference-pressure", type=float, default=None,
                        help="p10 of the polytrope [Pa] (default: the initial p1, docs/physics.md)")
    parser.add_argument("--polytropic-exponent", type=float, default=None, help="n (default: the model's)")
    parser.add_argument("--pulse-step", type=float, default=None,
                        help="round pulse widths up to whole steps of this length [s] (default: exact)")
    parser.add_argument("--latch-delay", type=int, default=0, help="control periods from sample to latched duty")
    parser.add_argument("--compare", action="store_true", help="run pneumarm's run_step on the same case")
    parser.add_argument("--timestep", type=float, default=None, help="pneumarm's physics step [s] (--compare)")
    parser.add_argument("--window", type=float, default=0.1, help="comparison window from the step [s]")
    parser.add_argument("--trace", type=Path, help="write the reference's samples to this .csv")
    parser.add_argument("--log", type=Path,
                        help="write a measured log (pneumarm compare/identify format: time_s, duty, position_m, "
                             "p1_pa, command_m) of a run from rest at mid-stroke to this .csv, --duration after "
                             "its last step")
    parser.add_argument("--steps", default="0:0.1,0.3:0.125,1.0:0.1", metavar="T:X,...",
                        help="--log: the command schedule, time [s] : position [m] pairs (default: %(default)s)")
    parser.add_argument("--axis", action="append", default=[], metavar="FIELD=VALUE",
                        help="override a field of the axis (SI), e.g. av1=1.7e-6 v10=2.4e-5 fc=23.1 fs=23.1")
    args = parser.parse_args(argv)
    reading = Reading(filter=args.filter, anti_windup=args.anti_windup, filter_start=args.filter_start,
                      integrate_first=args.integrate_first, limit_command=args.limit_command)
    fields: dict[str, Any] = {}
    for item in args.axis:
        name, _, value = item.partition("=")
        fields[name] = float(value)
    if args.log:
        return _write_log(args, reading, fields)
    for omega in args.natural_frequency:
        overrides: dict[str, Any] = {"natural_frequency": omega, "pwm_latched": args.pwm == "latched", **fields}
        if args.polytropic_exponent is not None:
            overrides["n"] = args.polytropic_exponent
        axis = Axis.load(MODEL, **overrides)
        run = simulate(axis, args.start, args.step, duration=args.duration, reading=reading, rtol=args.rtol,
                       reference_pressure=args.reference_pressure, latch_delay=args.latch_delay,
                       pulse_step=args.pulse_step)
        m = metrics(run)
        print(f"reference {args.start} {args.step * 1e3:+g} mm omega_n {omega:g}: "
              + ", ".join(f"{k} {v:.4g}" for k, v in m.items())
              + f"; |mass error| <= {np.max(np.abs(run['mass_error'])):.2e} kg")
        if args.trace:
            names = [k for k, v in run.items() if v.ndim == 1]
            np.savetxt(args.trace.with_stem(f"{args.trace.stem}_{omega:g}"), np.column_stack([run[k] for k in names]),
                       delimiter=",", header=",".join(names), comments="")
        if args.compare:
            other = pneumarm_run(args.start, args.step, omega, args.duration, args.timestep)
            mo = metrics(other)
            print(f"pneumarm  {args.start} {args.step * 1e3:+g} mm omega_n {omega:g}: "
                  + ", ".join(f"{k} {v:.4g}" for k, v in mo.items()))
            _compare(run, other, args.window)
    return 0


def _write_log(args: argparse.Namespace, reading: Reading, fields: dict[str, Any]) -> int:
    """``--log``: a 1 kHz log of the ``--steps`` schedule from rest at mid-stroke (exact values, no noise)."""
    schedule = tuple((float(t), float(x)) for t, x in (pair.split(":") for pair in args.steps.split(",")))
    overrides: dict[str, Any] = {"natural_frequency": args.natural_frequency[0], "pwm_latched": args.pwm == "latched",
                                 **fields}
    axis = Axis.load(MODEL, **overrides)
    duration = schedule[-1][0] + args.duration  # --duration: the time after the last step
    run = simulate(axis, "mid", 0.0, duration=duration - MID_HOLD, reading=reading, rtol=args.rtol,
                   schedule=schedule)
    command = [next((x for ts, x in reversed(schedule) if t >= ts - 1e-12), MID_POSITION) for t in run["t"]]
    np.savetxt(args.log, np.column_stack([run["t"], run["duty"], run["x"], run["p1"], command]), delimiter=",",
               header="time_s,duty,position_m,p1_pa,command_m", comments="", fmt="%.17g")
    print(f"wrote {args.log}: {run['t'].size} samples, {duration:g} s; axis "
          + ", ".join(f"{k} {getattr(axis, k):.6g}" for k in ("av1", "av2", "v10", "fc", "fs")))
    return 0


def _compare(run: dict[str, np.ndarray], other: dict[str, np.ndarray], window: float) -> None:
    t0 = float(run["step_time"])
    n = min(run["t"].size, other["t"].size)
    inside = (run["t"][:n] >= t0 - 1e-12) & (run["t"][:n] < t0 + window)
    for name, unit, scale in (("x", "mm", 1e3), ("v", "mm/s", 1e3), ("p1", "kPa", 1e-3)):
        diff = np.abs(run[name][:n] - other[name][:n])[inside] * scale
        print(f"  max |d{name}| over {window * 1e3:g} ms: {diff.max():.4g} {unit}")
    differs = np.flatnonzero(np.abs(run["valve_duty"][:n] - other["valve_duty"][:n]) > 0.01)
    if differs.size:
        i = differs[0]
        print(f"  latched duties first differ by > 0.01 at t = {run['t'][i] - t0:.3f} s: "
              f"{run['valve_duty'][i]:.4f} (reference) vs {other['valve_duty'][i]:.4f} (pneumarm)")
    else:
        print("  latched duties agree within 0.01 throughout")


if __name__ == "__main__":
    sys.exit(main())
