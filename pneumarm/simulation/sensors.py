"""Sampled sensors: A/D quantisation, seeded noise and first-order digital filters.

The paper's controller sees position, velocity and chamber pressure through an A/D converter
(2.44 mV resolution) and filters velocity and pressure with first-order digital filters of
cut-off f_s (section 4d) to remove the PWM ripple.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from pneumarm import _validate as v
from pneumarm.control.protocol import Measurement

__all__ = ["CHANNELS", "SensorFrontEnd", "SensorSettings", "gather", "low_pass_coefficient", "sense_supply"]

CHANNELS = ("position", "velocity", "pressure")
"""The sensor channels of each joint, as scripted sensor faults name them."""


@dataclass(frozen=True, kw_only=True)
class SensorSettings:
    """A/D and noise of the sensors (zero means ideal).

    Attributes:
        position_resolution: Quantisation step of position in [m] or [rad].
        velocity_resolution: Quantisation step of velocity in [m/s] or [rad/s].
        pressure_resolution: Quantisation step of pressure in [Pa].
        position_noise: Standard deviation of white noise on position in [m] or [rad].
        velocity_noise: Standard deviation on velocity in [m/s] or [rad/s].
        pressure_noise: Standard deviation on pressure in [Pa].
        seed: Seed of the noise generator.
    """

    position_resolution: float = field(default=0.0, metadata=v.spec(
        "m or rad", "quantisation step of position (0: ideal)", low=0.0))
    velocity_resolution: float = field(default=0.0, metadata=v.spec(
        "m/s or rad/s", "quantisation step of velocity (0: ideal)", low=0.0))
    pressure_resolution: float = field(default=0.0, metadata=v.spec(
        "Pa", "quantisation step of pressure (0: ideal)", low=0.0))
    position_noise: float = field(default=0.0, metadata=v.spec(
        "m or rad", "standard deviation of white noise on position", low=0.0))
    velocity_noise: float = field(default=0.0, metadata=v.spec(
        "m/s or rad/s", "standard deviation of white noise on velocity", low=0.0))
    pressure_noise: float = field(default=0.0, metadata=v.spec(
        "Pa", "standard deviation of white noise on pressure", low=0.0))
    seed: int = field(default=0, metadata=v.spec("-", "seed of the noise generator", integer=True, low=0))

    def __post_init__(self) -> None:
        v.check_declared(self, "SensorSettings")

    @property
    def noisy(self) -> bool:
        return max(self.position_noise, self.velocity_noise, self.pressure_noise) > 0.0


def low_pass_coefficient(cutoff: float, sample_period: float) -> float:
    """Smoothing factor a of y += a (u - y) for a first-order filter of ``cutoff`` [Hz].

    Exact discretisation of 1/(tau s + 1) with tau = 1/(2 pi f_s) for a piecewise-constant input.
    """
    return 1.0 - math.exp(-2.0 * math.pi * cutoff * sample_period)


@njit(cache=True)
def _quantise(values: np.ndarray, step: float) -> None:
    if step > 0.0:
        for i in range(values.shape[0]):
            values[i] = step * math.floor(values[i] / step + 0.5)


@njit(cache=True)
def _filter(state: np.ndarray, sample: np.ndarray, coefficient: np.ndarray) -> None:
    for i in range(state.shape[0]):
        state[i] += coefficient[i] * (sample[i] - state[i])


@njit(cache=True)
def gather(source: np.ndarray, index: np.ndarray, out: np.ndarray) -> None:
    """out[i] = source[index[i]] without allocating."""
    for i in range(index.shape[0]):
        out[i] = source[index[i]]


@njit(cache=True)
def sense_supply(act: np.ndarray, supply_index: np.ndarray, supply_fixed: np.ndarray, out: np.ndarray) -> None:
    """out[j] = the pressure feeding valve j [Pa]: min(ps1, p_r) on a shared supply, else ps1.

    Args:
        act: MuJoCo's activation (the reservoirs' p_r).
        supply_index: Per joint the act address of its reservoir's p_r, or -1 (a fixed supply).
        supply_fixed: Per joint its ps1 as the faults set it [Pa].
        out: Output per joint [Pa].
    """
    for j in range(supply_index.shape[0]):
        value = supply_fixed[j]
        if supply_index[j] >= 0:
            value = min(value, act[supply_index[j]])
        out[j] = value


@njit(cache=True)
def _quantise_and_filter(position: np.ndarray, velocity_raw: np.ndarray, pressure_raw: np.ndarray,
                         velocity: np.ndarray, pressure: np.ndarray, coefficient: np.ndarray,
                         position_step: float, velocity_step: float, pressure_step: float) -> None:
    _quantise(position, position_step)
    _quantise(velocity_raw, velocity_step)
    _quantise(pressure_raw, pressure_step)
    _filter(velocity, velocity_raw, coefficient)
    _filter(pressure, pressure_raw, coefficient)


@njit(cache=True)
def _faulty_channel(samples: np.ndarray, held: np.ndarray, deviation: np.ndarray, draws: np.ndarray) -> None:
    for j in range(samples.shape[0]):
        if not math.isnan(held[j]):
            samples[j] = held[j]
        samples[j] += deviation[j] * draws[j]


@njit(cache=True)
def _sensor_faults(position: np.ndarray, velocity: np.ndarray, pressure: np.ndarray, held: np.ndarray,
                   deviation: np.ndarray, draws: np.ndarray) -> None:
    """Replace frozen samples by their held values and add the scripted noise (rows: channels)."""
    _faulty_channel(position, held[0], deviation[0], draws[0])
    _faulty_channel(velocity, held[1], deviation[1], draws[1])
    _faulty_channel(pressure, held[2], deviation[2], draws[2])


class SensorFrontEnd:
    """Turns true joint states into what the controller sees, one control period at a time."""

    def __init__(self, settings: SensorSettings, cutoffs: np.ndarray, sample_period: float) -> None:
        """Create the front end.

        Args:
            settings: A/D and noise.
            cutoffs: Filter cut-off f_s per joint in [Hz].
            sample_period: Control period in [s].
        """
        self.settings = settings
        self.coefficient = np.array([low_pass_coefficient(float(f), sample_period) for f in cutoffs])
        self._rng = np.random.default_rng(settings.seed)
        n = len(cutoffs)
        # Scripted sensor faults, by channel (position, velocity, pressure) and joint: a held
        # value (NaN: not frozen) and the standard deviation of added noise (0: none).
        self._held = np.full((len(CHANNELS), n), np.nan)
        self._fault_noise = np.zeros((len(CHANNELS), n))
        self._faulty = False
        self._fault_noisy = False
        self._draws = np.zeros((len(CHANNELS), n))
        self._fault_rng = np.random.default_rng([settings.seed, 1])

    def reset(self, position: np.ndarray, velocity: np.ndarray, pressure: np.ndarray,
              out: Measurement) -> None:
        """Start the filters at the given state (arrays by joint) and fill ``out``."""
        self._rng = np.random.default_rng(self.settings.seed)
        self._fault_rng = np.random.default_rng([self.settings.seed, 1])
        self._held.fill(np.nan)
        self._fault_noise.fill(0.0)
        self._faulty = self._fault_noisy = False
        out.position[:] = position
        out.velocity_raw[:] = velocity
        out.pressure_raw[:] = pressure
        self._corrupt(out)
        out.velocity[:] = out.velocity_raw
        out.pressure[:] = out.pressure_raw

    def update(self, qpos: np.ndarray, qvel: np.ndarray, act: np.ndarray, qpos_index: np.ndarray,
               dof_index: np.ndarray, pressure_index: np.ndarray, out: Measurement) -> None:
        """Sample the joints' states from MuJoCo's arrays, quantise, add noise, filter into ``out``."""
        gather(qpos, qpos_index, out.position)
        gather(qvel, dof_index, out.velocity_raw)
        gather(act, pressure_index, out.pressure_raw)
        if self._faulty:
            self._apply_faults(out)
        s = self.settings
        if s.noisy:
            self._add_noise(out)
        _quantise_and_filter(out.position, out.velocity_raw, out.pressure_raw, out.velocity, out.pressure,
                             self.coefficient, s.position_resolution, s.velocity_resolution,
                             s.pressure_resolution)

    def set_fault(self, channel: str, joint: int, fault: str, out: Measurement, noise: float = 0.0) -> None:
        """Freeze a sensor at its last sample, add white noise to it, or restore it.

        Args:
            channel: "position", "velocity" or "pressure".
            joint: Joint index.
            fault: "sensor_freeze", "sensor_noise" or "sensor_restore".
            out: The measurement the front end fills (its last raw sample is the frozen value).
            noise: Standard deviation for "sensor_noise" in the channel's SI unit.
        """
        c = CHANNELS.index(channel)
        if fault == "sensor_freeze":
            self._held[c, joint] = (out.position, out.velocity_raw, out.pressure_raw)[c][joint]
        elif fault == "sensor_noise":
            self._fault_noise[c, joint] = noise
        else:
            self._held[c, joint] = np.nan
            self._fault_noise[c, joint] = 0.0
        self._fault_noisy = bool(np.any(self._fault_noise > 0.0))
        self._faulty = bool(np.any(~np.isnan(self._held))) or self._fault_noisy

    def _apply_faults(self, out: Measurement) -> None:
        if self._fault_noisy:
            self._draws[:] = self._fault_rng.standard_normal(self._draws.shape)
        _sensor_faults(out.position, out.velocity_raw, out.pressure_raw, self._held, self._fault_noise, self._draws)

    def _corrupt(self, out: Measurement) -> None:
        s = self.settings
        if s.noisy:
            self._add_noise(out)
        _quantise(out.position, s.position_resolution)
        _quantise(out.velocity_raw, s.velocity_resolution)
        _quantise(out.pressure_raw, s.pressure_resolution)

    def _add_noise(self, out: Measurement) -> None:
        s = self.settings
        n = len(out.position)
        out.position += s.position_noise * self._rng.standard_normal(n)
        out.velocity_raw += s.velocity_noise * self._rng.standard_normal(n)
        out.pressure_raw += s.pressure_noise * self._rng.standard_normal(n)
