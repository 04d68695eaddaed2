"""Step-response metrics, computed by one function for every study, test and summary.

Definitions (docs/physics.md "Scenario protocols"), all measured from the step time t0 for a step
of size s = x_target - x_start:

- delay: first time the response has moved 2 % of |s| towards the target;
- rise: time from 10 % to 90 % of the step;
- overshoot: largest excursion beyond the target, in % of |s|;
- settle: last entry into the band |x - x_target| <= max(2 % |s|, settle_floor) (0.5 mm);
- e_ss: x_target - mean(x) over the final ``window`` (0.3 s);
- ripple_x, ripple_p: peak-to-peak of position and pressure over the final window;
- rest: first time after which |x - x_end| stays below ``rest_band`` (the load has stopped).
NaN marks a metric whose event never happened (e.g. no rise because the load never moved).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["StepMetrics", "step_metrics"]


@dataclass(frozen=True)
class StepMetrics:
    """Metrics of one step response (SI units; NaN where undefined).

    Attributes:
        delay_s: Delay to 2 % of the step in [s].
        rise_s: 10-90 % rise time in [s].
        overshoot_pct: Overshoot in [% of the step].
        settle_s: Settling time in [s].
        e_ss_m: Steady-state error x_target - mean(x) in [m] (or [rad]).
        ripple_x_m: Peak-to-peak position over the final window in [m] (or [rad]).
        ripple_p_Pa: Peak-to-peak pressure over the final window in [Pa].
        rest_s: Time after which the load stays at rest in [s].
        moved_m: Largest |x - x_start| after the step in [m] (or [rad]).
    """

    delay_s: float
    rise_s: float
    overshoot_pct: float
    settle_s: float
    e_ss_m: float
    ripple_x_m: float
    ripple_p_Pa: float
    rest_s: float
    moved_m: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def _first(mask: np.ndarray, t: np.ndarray) -> float:
    idx = np.flatnonzero(mask)
    return float(t[idx[0]]) if idx.size else math.nan


def _stays_after(outside: np.ndarray, t: np.ndarray) -> float:
    """First time after which ``outside`` is never true again (NaN if it ends outside)."""
    if outside[-1]:
        return math.nan
    idx = np.flatnonzero(outside)
    return float(t[idx[-1] + 1]) if idx.size else float(t[0])


def step_metrics(time: np.ndarray, position: np.ndarray, step_time: float, start: float,
                 target: float, pressure: np.ndarray | None = None, *, window: float = 0.3,
                 settle_fraction: float = 0.02, settle_floor: float = 0.5e-3,
                 rest_band: float = 0.05e-3) -> StepMetrics:
    """Metrics of the response ``position(time)`` to a step from ``start`` to ``target``.

    Args:
        time: Sample times in [s].
        position: Positions in [m] (or [rad]).
        step_time: Time of the step t0 in [s].
        start: Position before the step in [m].
        target: Commanded position after the step in [m].
        pressure: Chamber-1 pressure in [Pa] (for the pressure ripple), optional.
        window: Length of the final averaging window in [s].
        settle_fraction: Settling band as a fraction of |step|.
        settle_floor: Smallest settling half-band in [m].
        rest_band: Half-band around the final position for "at rest" in [m].
    """
    time = np.asarray(time, dtype=float)
    position = np.asarray(position, dtype=float)
    after = time >= step_time - 1e-12
    t = time[after] - step_time
    x = position[after]
    step = target - start
    size = abs(step)
    direction = 1.0 if step >= 0 else -1.0
    progress = direction * (x - start)  # distance travelled towards the target
    final = t >= t[-1] - window
    delay = _first(progress >= 0.02 * size, t) if size > 0 else math.nan
    t10 = _first(progress >= 0.1 * size, t) if size > 0 else math.nan
    t90 = _first(progress >= 0.9 * size, t) if size > 0 else math.nan
    overshoot = (max(0.0, float(np.max(progress)) - size) / size * 100.0) if size > 0 else math.nan
    band = max(settle_fraction * size, settle_floor)
    settle = _stays_after(np.abs(x - target) > band, t)
    x_end = float(np.mean(x[final]))
    rest = _stays_after(np.abs(x - x_end) > rest_band, t)
    ripple_p = math.nan
    if pressure is not None:
        ripple_p = float(np.ptp(np.asarray(pressure, dtype=float)[after][final]))
    return StepMetrics(delay_s=delay, rise_s=t90 - t10, overshoot_pct=overshoot, settle_s=settle,
                       e_ss_m=target - x_end, ripple_x_m=float(np.ptp(x[final])), ripple_p_Pa=ripple_p,
                       rest_s=rest, moved_m=float(np.max(np.abs(x - start))))
