"""Controllers and options beyond the paper: the sliding-mode controller and saturation handling."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from pneumarm_controllers import CONTROLLERS, PwmCascadeController, SlidingModeController, make_controller

from pneumarm.errors import ParameterError
from pneumarm.experiment.run import cascade_options, run_motion
from pneumarm.experiment.scenarios import run_step
from pneumarm.model.loader import load_model
from pneumarm.testing import assert_check_passed, simulate

DATA = Path(__file__).parents[1] / "data" / "arm"


def test_sliding_mode_is_registered() -> None:
    assert CONTROLLERS["sliding_mode"] is SlidingModeController
    assert isinstance(make_controller("sliding_mode"), SlidingModeController)
    with pytest.raises(ParameterError, match="spec"):
        SlidingModeController(spec={"slide": 0.0, "hinge": 1e-3})


@pytest.mark.parametrize(("start", "step"), [
    ("end", 0.025), ("mid", 0.025),
    pytest.param("mid", -0.025, marks=pytest.mark.xfail(strict=True, reason=(
        "latched 20 ms PWM: the retraction stops short in stick-slip three times (5.1, 1.4, 0.6 mm "
        "short, each restart waits ~0.12 s for the chamber to exhaust): settles in 0.78 s > 0.7 s "
        "(e_ss 0.18 mm, overshoot 0 %); 0.65 s with natural sampling"))),
    ("end", 0.05)])
def test_sliding_mode_meets_the_paper_steps(start: str, step: float) -> None:
    metrics = run_step(SlidingModeController(), start, step).metrics
    assert abs(metrics.e_ss_m) <= 0.25e-3
    assert metrics.settle_s <= 0.7
    assert metrics.overshoot_pct <= 1.0


def test_sliding_mode_positions_the_arm() -> None:
    assert_check_passed(simulate("step_extend", controller=SlidingModeController()))


def test_saturation_handling_is_off_in_the_paper_cascade_and_on_for_the_arm() -> None:
    assert PwmCascadeController().saturation_handling is False
    assert cascade_options(load_model("single_axis")) == {}
    assert cascade_options(load_model("mm2_arm")) == {"saturation_handling": True, "load_compensation": ["lift"]}
    assert PwmCascadeController().load_compensation is False


def test_saturation_handling_changes_nothing_on_a_feasible_motion() -> None:
    plain = simulate("step_lift", controller=PwmCascadeController()).recording
    handled = simulate("step_lift", controller=PwmCascadeController(saturation_handling=True)).recording
    np.testing.assert_allclose(handled.qpos[: handled.size], plain.qpos[: plain.size], atol=1e-6)


def test_saturation_handling_ends_the_yaw_cycle_after_an_infeasible_swing() -> None:
    """The issue's fast wide moves simulated as written (capability check off): after the 125 deg
    swing in 0.8 s the paper's cascade is still swinging at the end of the hold."""
    errors = {}
    for handled in (False, True):
        result = simulate(DATA / "fast_wide.toml", controller=PwmCascadeController(saturation_handling=handled),
                          check_capability=False)
        move = next(m for m in result.summary["moves"] if m["step"] == 5)
        errors[handled] = abs(move["joints"]["base_yaw"]["error"])
    assert errors[False] > math.radians(5.0)
    assert errors[True] < 0.25 * errors[False]


@pytest.mark.parametrize("mass", [1.0])
def test_load_compensation_carries_a_heavy_payload_in_spec(mass: float) -> None:
    """pick_and_place with a 1 kg block: the arm's cascade (load compensation on) passes --check;
    the paper's cascade sags 3.4 mm while holding the block."""
    def run(controller: PwmCascadeController | None) -> dict:
        model = load_model("mm2_arm")
        body = model.model.body("object").id
        model.model.body_inertia[body] *= mass / model.model.body_mass[body]
        model.model.body_mass[body] = mass
        return run_motion("pick_and_place", None, model=model, controller=controller, progress=None,
                          plots=False, time_scale=True).summary

    assert run(None)["check"]["passed"]
    paper = run(PwmCascadeController())
    assert not paper["check"]["passed"]
    carried = next(m for m in paper["moves"] if m["label"] == "swing to the place target")
    assert abs(carried["disturbance"]["lift"]["error"]) > 1e-3
