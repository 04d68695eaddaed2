"""Sliding-mode position control on the pressure dynamics, with model-based PWM (beyond the paper).

Sources:
    E. Richer and Y. Hurmuzlu, "A High Performance Pneumatic Force Actuator System: Part II -
    Nonlinear Controller Design", ASME Journal of Dynamic Systems, Measurement, and Control
    122(3), 426-434, 2000: sliding-mode control of a pneumatic actuator in which the chamber
    pressure dynamics (energy balance of the chamber, valve flow model) are inverted to obtain
    the valve command that makes the pressure follow the force demand.
    R. B. van Varseveld and G. M. Bone, "Accurate Position Control of a Pneumatic Actuator Using
    On/Off Solenoid Valves", IEEE/ASME Transactions on Mechatronics 2(3), 195-204, 1997: on/off
    valves driven by PWM for accurate pneumatic positioning.

What is implemented here, per joint (not a transcription of either paper; the combination and
the gain choices are this package's)::

    e = x_d - x,  s = (v_d - v) + lambda e                          (sliding surface)
    F = m' (a_d + lambda (v_d - v) + lambda s) + F_bias + K sat(s / phi),  K = 1.25 Fs
    p_d = clip((gear F + F0) / D1, p4, ps1)                          (attainable pressures only)
    mdot = [V1 (w dp_d/dt - k_p (p1 - p_d)) / n + p1 D1 gear v] / (R T1)   (eq 3 inverted; w below)
    duty = clip((mdot - mdot_exh(p1)) / (mdot_fill(p1) - mdot_exh(p1)), 0, 1)  (eq 4 inverted)

The last line is the model-based PWM: the duty whose mean valve flow over a carrier period is
the commanded flow. Gains come from the model and the spec, not from tuning:

- lambda = the joint's omega_n (the cascade's bandwidth, so the two are compared fairly);
- the linear term m' lambda s (Slotine and Li's ``-k s``) gives the error dynamics of the
  cascade's outer loop (k_x = lambda^2, k_v = 2 lambda) outside the boundary layer;
- the switching gain K is the friction bound Fs with a 25 % margin: outside the boundary
  layer a load at rest breaks away and, once sliding (friction Fc <= Fs), still accelerates
  (with K = Fs exactly and Fc = Fs it only creeps: measured on the wrist, 0.8 deg short after
  2.5 s);
- phi = lambda tol / 2 with tol the positioning spec (0.5 mm / 0.2 deg): at rest the
  switching term exceeds Fs beyond an error of 0.4 tol;
- k_p = 1 / (2 T_c): the fastest pressure tracking a PWM carrier of period T_c supports;
- with a latched PWM (the default) the duty read at a carrier start acts for the whole period,
  so it aims at the pressure at the end of that period, p1 + T_c (dp/dt): the pressure error
  k_p (p_d - p1) already contains every past change of p_d, and the term dp_d/dt (which would
  count the same change a second time, held for T_c) is left out; with natural sampling it
  is kept (the running modulator follows it within the control period);
- m' and F_bias from MuJoCo's mass matrix and bias forces (as the cascade's model feedforward).

Force mode (gripper) holds p_d = (gear F_cmd + F0) / D1 through the same pressure law; vent mode
exhausts.
"""

from __future__ import annotations

import math
from typing import TypeAlias

import numpy as np
from numba import njit

from pneumarm.actuator.activation import (
    BIAS_K,
    BIAS_KN,
    BIAS_P4,
    BIAS_RC,
    DYN_D1,
    DYN_GAMMA,
    DYN_LREF,
    DYN_N,
    DYN_R,
    DYN_V0,
    GAIN_PS1,
    GAIN_TS,
    GAIN_VALVE,
    GAIN_VALVE_FIRST,
)
from pneumarm.actuator.bridge import VALVE_MASS_FLOWS_MODELS, pack_parameters, valve_mass_flows
from pneumarm.control.protocol import MODE_FORCE, MODE_VENT, Measurement, Plant, Reference
from pneumarm.errors import ParameterError
from pneumarm.model.joint_kind import JointKind
from pneumarm.motion.script import DEFAULT_TOLERANCE
from pneumarm.physics import pneumatics as phys
from pneumarm.simulation.native_loop import NativeKernel

__all__ = ["SlidingModeController"]

SPEC: dict[str, float] = {kind: DEFAULT_TOLERANCE[kind] for kind in JointKind}
"""Positioning spec by joint kind [m] or [rad] that sets the boundary layer: a move's default tolerance."""

LAMBDA, PHI, K_P, FS, GEAR, F0, RATE_FILTER, RATE_WEIGHT = range(8)


@njit(cache=True)
def _sliding(x_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray, mode: np.ndarray, force: np.ndarray,
             x: np.ndarray, v: np.ndarray, p: np.ndarray, inertia: np.ndarray, bias: np.ndarray,
             c: np.ndarray, dyn: np.ndarray, gain: np.ndarray, bias_rows: np.ndarray, period: float,
             previous: np.ndarray, rate: np.ndarray, duty: np.ndarray) -> None:
    for j in range(x.shape[0]):
        if mode[j] == MODE_VENT:
            duty[j] = 0.0
            previous[j] = math.nan
            continue
        d1, gear = dyn[j, DYN_D1], c[GEAR, j]
        p4, ps1 = bias_rows[j, BIAS_P4], gain[j, GAIN_PS1]
        if mode[j] == MODE_FORCE:
            joint_force = force[j]
        else:
            e = x_d[j] - x[j]
            de = v_d[j] - v[j]
            s = de + c[LAMBDA, j] * e
            sat = min(max(s / c[PHI, j], -1.0), 1.0)
            joint_force = (inertia[j] * (a_d[j] + c[LAMBDA, j] * (de + s)) + bias[j] + c[FS, j] * sat)
        p_d = min(max((gear * joint_force + c[F0, j]) / d1, p4), ps1)
        if math.isnan(previous[j]):
            rate[j] = 0.0
        else:
            rate[j] += c[RATE_FILTER, j] * ((p_d - previous[j]) / period - rate[j])
        previous[j] = p_d
        p1 = max(p[j], 1.0)
        n, r, ts, gamma = dyn[j, DYN_N], dyn[j, DYN_R], gain[j, GAIN_TS], dyn[j, DYN_GAMMA]
        t1 = phys.polytropic_temperature(p1, p4, ts, n)
        volume = max(phys.chamber_volume(gear * x[j], dyn[j, DYN_LREF], d1, dyn[j, DYN_V0]), 1e-3 * dyn[j, DYN_V0])
        mdot = (volume * (c[RATE_WEIGHT, j] * rate[j] - c[K_P, j] * (p1 - p_d)) / n + p1 * d1 * gear * v[j]) / (r * t1)
        # Mean flow over a carrier at duty d: d fill + (1 - d) exhaust (the valve model's flows fully open / shut).
        first, code = GAIN_VALVE_FIRST, gain[j, GAIN_VALVE]
        valve = (gain[j, first], gain[j, first + 1], gain[j, first + 2], gain[j, first + 3], gain[j, first + 4],
                 gain[j, first + 5])
        gas = (gamma, bias_rows[j, BIAS_RC], bias_rows[j, BIAS_KN], bias_rows[j, BIAS_K])
        fill = valve_mass_flows(code, 1.0, True, valve, ps1, ts, p1, t1, p4, ts, gas)[0]
        exhaust = -valve_mass_flows(code, 0.0, False, valve, ps1, ts, p1, t1, p4, ts, gas)[1]
        span = fill - exhaust
        d = (mdot - exhaust) / span if span > 0.0 else 0.5
        duty[j] = min(max(d, 0.0), 1.0)


class SlidingModeController:
    """Sliding-mode position control with an inverted valve-flow model driving the PWM duty."""

    name = "sliding_mode"

    def __init__(self, *, spec: dict[str, float] | None = None) -> None:
        """Create the controller.

        Args:
            spec: Positioning spec by joint kind (:class:`~pneumarm.model.joint_kind.JointKind` or its
                text: slide [m], hinge [rad]) setting the boundary layer (default: :data:`SPEC`).
        """
        self.spec = dict(SPEC if spec is None else spec)
        for kind in JointKind:
            value = self.spec.get(kind)
            if value is None or not value > 0.0 or not math.isfinite(value):
                raise ParameterError(f"SlidingModeController.spec[{kind!r}] = {value!r}: must be a finite "
                                     "number > 0")

    def filter_cutoffs(self, plant: Plant) -> dict[str, float]:
        """Velocity and pressure filter cut-offs in [Hz]: the model's shipped ones (its rate filter uses them too)."""
        return {j: c.filter_cutoff for j, c in plant.cascades.items()}

    def reset(self, plant: Plant, measurement: Measurement, reference: Reference, hold_preset: bool) -> None:
        n = len(plant.joints)
        for joint in plant.joints:
            model = type(plant.parameters[joint].valve)
            if model not in VALVE_MASS_FLOWS_MODELS:
                served = [m.kind for m in VALVE_MASS_FLOWS_MODELS]
                raise ParameterError(f"SlidingModeController: joint {joint!r} has valve model {model.kind!r}: its "
                                     f"compiled flow inversion serves {served} (those defined before "
                                     "pneumarm.actuator.bridge was imported)")
        rows = [pack_parameters(plant.parameters[j], float(g), plant.parameters[j].atmospheric_pressure,
                                plant.parameters[j].supply_temperature)
                for j, g in zip(plant.joints, plant.gears)]
        self.dyn = np.array([r[0] for r in rows])
        self.gain = np.array([r[1] for r in rows])
        self.bias_rows = np.array([r[2] for r in rows])
        c = np.zeros((8, n))
        for j, joint in enumerate(plant.joints):
            prm = plant.parameters[joint]
            omega = plant.cascades[joint].natural_frequency if joint in plant.cascades else 15.0
            tolerance = self.spec[plant.joint_kinds[j]]
            c[LAMBDA, j] = omega
            c[PHI, j] = omega * tolerance / 2.0
            c[K_P, j] = 0.5 / prm.pwm_period
            c[FS, j] = 1.25 * prm.stiction_friction
            c[GEAR, j] = plant.gears[j]
            c[F0, j] = prm.holding_force_offset()
            cutoff = plant.cascades[joint].filter_cutoff if joint in plant.cascades else 40.0
            # First-order filter of the pressure-demand rate at the sensors' cut-off.
            c[RATE_FILTER, j] = 1.0 - math.exp(-2.0 * math.pi * cutoff * plant.control_period)
            # A latched PWM reads the duty once per carrier period and holds it for T_c: the
            # demand-rate term would then add a change of p_d that the pressure error p1 - p_d
            # already carries once more (a 2K switching flip held for a whole period: a full fill
            # or exhaust pulse, stick-slip and 9.9 % overshoot measured). Only the running
            # (natural) modulator, which follows the duty within the control period, uses it.
            c[RATE_WEIGHT, j] = 0.0 if prm.pwm_sampling == "latched" else 1.0
        self.constants = c
        self.period = plant.control_period
        self.previous = np.full(n, math.nan)
        self.rate = np.zeros(n)

    def compute(self, time: float, reference: Reference, measurement: Measurement, duty: np.ndarray) -> None:
        _sliding(reference.position, reference.velocity, reference.acceleration, reference.mode, reference.force,
                 measurement.position, measurement.velocity, measurement.pressure, measurement.inertia,
                 measurement.bias_force, self.constants, self.dyn, self.gain, self.bias_rows, self.period,
                 self.previous, self.rate, duty)

    def native_kernel(self) -> NativeKernel:
        """The compiled form of :meth:`compute` for the native loop (``docs/native-loop.md``)."""
        return NativeKernel(_sliding_native, (self.constants, self.dyn, self.gain, self.bias_rows, self.period,
                                              self.previous, self.rate))


SlidingState: TypeAlias = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, np.ndarray, np.ndarray]
"""The native kernel's state: constants, dynamics rows, gains, bias rows, control period [s], the
previous sample and the rate estimate (see :meth:`SlidingModeController.native_kernel`)."""


@njit(cache=True)
def _sliding_native(time: float, x_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray, mode: np.ndarray,
                    force: np.ndarray, position: np.ndarray, velocity: np.ndarray, pressure: np.ndarray,
                    velocity_raw: np.ndarray, pressure_raw: np.ndarray, inertia: np.ndarray, bias_force: np.ndarray,
                    duty: np.ndarray, state: SlidingState) -> None:
    """:meth:`SlidingModeController.compute` over arrays (the native loop's kernel)."""
    constants, dyn, gain, bias_rows, period, previous, rate = state
    _sliding(x_d, v_d, a_d, mode, force, position, velocity, pressure, inertia, bias_force, constants, dyn, gain,
             bias_rows, period, previous, rate, duty)
