"""Sampled sensors: first-order filters, A/D quantisation, seeded noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneumarm.control.protocol import Measurement
from pneumarm.errors import ParameterError
from pneumarm.simulation.sensors import SensorFrontEnd, SensorSettings, low_pass_coefficient


def measurement(n: int = 1) -> Measurement:
    return Measurement(*(np.zeros(n) for _ in range(7)))


def feed(front: SensorFrontEnd, out: Measurement, position: float, velocity: float, pressure: float) -> None:
    front.update(np.array([position]), np.array([velocity]), np.array([pressure]), np.array([0]),
                 np.array([0]), np.array([0]), out)


def test_filter_step_response_is_first_order_with_the_cutoff() -> None:
    period, cutoff = 1e-3, 40.0
    front = SensorFrontEnd(SensorSettings(), np.array([cutoff]), period)
    out = measurement()
    front.reset(np.zeros(1), np.zeros(1), np.zeros(1), out)
    tau = 1.0 / (2 * math.pi * cutoff)
    for k in range(1, 21):
        feed(front, out, 0.0, 1.0, 1e5)
        expected = 1.0 - math.exp(-k * period / tau)
        assert out.velocity[0] == pytest.approx(expected, rel=1e-12)
        assert out.pressure[0] == pytest.approx(1e5 * expected, rel=1e-12)
        assert out.velocity_raw[0] == 1.0
    assert low_pass_coefficient(cutoff, period) == pytest.approx(1 - math.exp(-period / tau))


def test_quantisation_rounds_to_the_resolution() -> None:
    settings = SensorSettings(position_resolution=1e-4, pressure_resolution=500.0)
    front = SensorFrontEnd(settings, np.array([1e9]), 1e-3)
    out = measurement()
    front.reset(np.zeros(1), np.zeros(1), np.zeros(1), out)
    feed(front, out, 0.01234, 0.0, 182_345.0)
    assert out.position[0] == pytest.approx(0.0123, abs=1e-15)
    assert out.pressure_raw[0] == 182_500.0


def test_noise_is_seeded_and_has_the_requested_spread() -> None:
    def samples(seed: int) -> np.ndarray:
        front = SensorFrontEnd(SensorSettings(position_noise=1e-5, seed=seed), np.array([40.0]), 1e-3)
        out = measurement()
        front.reset(np.zeros(1), np.zeros(1), np.zeros(1), out)
        values = []
        for _ in range(4000):
            feed(front, out, 0.1, 0.0, 1e5)
            values.append(out.position[0])
        return np.array(values)

    a, b, c = samples(3), samples(3), samples(4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.std(a) == pytest.approx(1e-5, rel=0.05)
    assert np.mean(a) == pytest.approx(0.1, abs=1e-6)


def test_negative_noise_is_refused() -> None:
    with pytest.raises(ParameterError, match=r"SensorSettings.pressure_noise = -1.0: must be >= 0"):
        SensorSettings(pressure_noise=-1.0)
