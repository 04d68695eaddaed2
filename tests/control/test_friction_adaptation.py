"""The cascade's friction adaptation: the eq-18 feedforward learns the joint's actual break-away friction."""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import numpy as np
import pytest
from pneumarm_controllers import PwmCascadeController

from pneumarm.errors import ParameterError
from pneumarm.model.loader import PneumaticModel, load_model
from pneumarm.simulation.simulator import Simulator

TARGET = 4e-3
"""A short step [m]: the position loop's own force (m' k_x e) is small against 30 % of Fc."""
TOLERANCE = 0.5e-3
"""The arm's linear tolerance [m] (pick_and_place's --check)."""


def sticky(scale: float) -> PneumaticModel:
    """The paper's single axis with every friction force of the piston scaled by ``scale``."""
    model = load_model("single_axis")
    params = model.parameters["extend"]
    return model.with_parameters(extend=dataclasses.replace(
        params, friction=dataclasses.replace(params.friction, scale=scale)))


def step_run(model: PneumaticModel, controller: PwmCascadeController, compiled: bool = True,
             duration: float = 1.2) -> dict[str, np.ndarray]:
    with Simulator(model, controller) as sim:
        sim.reset({"extend": 0.0}, reference={"extend": TARGET})
        return sim.run(duration, compiled=compiled).columns()


def final_error(run: dict[str, np.ndarray]) -> float:
    """|x_d - x| at the run's end [m]."""
    return abs(TARGET - float(run["extend.position"][-1]))


def test_thirty_percent_more_friction_sticks_without_and_settles_with_it() -> None:
    """Fs = 1.3 Fc: alpha Fc + m' k_x e stays below the break-away force until the adaptation ramps it."""
    model = sticky(1.3)
    plain = step_run(model, PwmCascadeController())
    adapted = step_run(model, PwmCascadeController(friction_adaptation=True))
    assert final_error(plain) > 2.0 * TOLERANCE
    assert final_error(adapted) < TOLERANCE


def test_it_keeps_the_nominal_friction_in_spec() -> None:
    model = sticky(1.0)
    assert final_error(step_run(model, PwmCascadeController(friction_adaptation=True))) < TOLERANCE


def end_hold_run(model: PneumaticModel, controller: PwmCascadeController, compiled: bool = True
                 ) -> dict[str, np.ndarray]:
    """A hold at the retracted end of travel (chamber 1 at its dead volume), from rest on the stop."""
    with Simulator(model, controller) as sim:
        sim.reset({"extend": 0.0}, reference={"extend": 0.0})
        return sim.run(0.5, compiled=compiled).columns()


def test_a_hold_on_the_end_stop_is_left_to_the_stop() -> None:
    """At the retracted end the smallest pressure step the valve makes outweighs 0.7 Fs: the pressure loop
    kicks the piston off its stop; with the adaptation chamber 1 exhausts and the stop holds it."""
    model = sticky(0.7)
    plain = end_hold_run(model, PwmCascadeController())
    adapted = end_hold_run(model, PwmCascadeController(friction_adaptation=True))
    assert float(np.max(plain["extend.position"])) > TOLERANCE
    assert float(np.max(np.abs(adapted["extend.position"]))) < 0.1 * TOLERANCE
    assert not np.any(adapted["extend.valve"] > 0.0)
    atmospheric = model.parameters["extend"].atmospheric_pressure
    assert abs(float(adapted["extend.pressure"][-1]) - atmospheric) < 1e3


def test_off_or_on_no_joint_is_bit_identical_to_the_paper_cascade() -> None:
    model = sticky(1.3)
    reference = step_run(model, PwmCascadeController())
    for option in (False, ()):
        run = step_run(model, PwmCascadeController(friction_adaptation=option))
        for key in reference:
            assert np.array_equal(reference[key], run[key], equal_nan=True), (option, key)


def test_compiled_and_python_loops_are_identical() -> None:
    model = sticky(1.3)
    compiled, python = (step_run(model, PwmCascadeController(friction_adaptation=["extend"]), compiled=c,
                                 duration=0.8) for c in (True, False))
    for key in compiled:
        assert np.array_equal(compiled[key], python[key], equal_nan=True), key
    compiled, python = (end_hold_run(sticky(0.7), PwmCascadeController(friction_adaptation=True), compiled=c)
                        for c in (True, False))
    for key in compiled:
        assert np.array_equal(compiled[key], python[key], equal_nan=True), key


def test_bad_values_are_refused() -> None:
    assert PwmCascadeController(friction_adaptation="extend").friction_adaptation == ("extend",)  # one joint
    with pytest.raises(ParameterError, match="friction_adaptation = ''"):
        PwmCascadeController(friction_adaptation="")
    with pytest.raises(ParameterError, match="friction_adaptation = 1"):
        PwmCascadeController(friction_adaptation=1)  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match=r"friction_adaptation: unknown joints \['elbow'\]"):
        step_run(sticky(1.0), PwmCascadeController(friction_adaptation=["elbow"]), duration=0.01)


@pytest.fixture(scope="module")
def imperfect_checks(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, bool], dict[str, Any]]:
    """pick_and_place with 5 ms + 3 ms valves, seal leaks and one shared line (docs/physics.md,
    "Control that copes with friction that varies") at friction x0.7, x1.0 and x1.3 with the
    dead-time and supply compensations, without and with the friction adaptation, and the shipped
    arm with the adaptation alone: {(scale, adapted): the summary's check}."""
    from pneumarm.cli import main

    folder = load_model("mm2_arm").folder / "params"
    compensations = ["--controller-option", "dead_time_compensation=true",
                     "--controller-option", "supply_compensation=true"]
    adaptation = ["--controller-option", "friction_adaptation=true"]
    checks = {}
    for scale, adapted in (("1_3", False), ("1_3", True), ("0_7", False), ("0_7", True), ("1_0", True),
                           ("shipped", True)):
        out = tmp_path_factory.mktemp(f"{scale}_{adapted}")
        imperfect = (["--params", str(folder / f"imperfect_friction_{scale}.toml"), *compensations]
                     if scale != "shipped" else [])
        main(["run", "pick_and_place", "--out", str(out), "--overwrite", "--check", "-q", *imperfect,
              *(adaptation if adapted else [])])
        checks[scale, adapted] = json.loads((out / "summary.json").read_text())["check"]
    return checks


@pytest.mark.slow
def test_friction_adaptation_cuts_the_misses_under_every_imperfection(imperfect_checks) -> None:
    """Nominal friction passes with it, and so does the shipped arm; with 30 % more or less friction
    the adaptation leaves fewer checks failed than the compensations alone (measured 7 -> 2 and 3 -> 1)."""
    assert imperfect_checks["shipped", True]["passed"]
    assert imperfect_checks["1_0", True]["passed"]
    for scale in ("1_3", "0_7"):
        alone, adapted = imperfect_checks[scale, False], imperfect_checks[scale, True]
        assert not alone["passed"]
        assert len(adapted["failures"]) < len(alone["failures"]), (scale, adapted["failures"])


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="with exact valve edges (the arm's default) x1.3 misses the extend's reach "
                   "(0.75 mm) and the last lift (0.56 mm), x0.7 the last lift (1.24 mm); the converged reference "
                   "(0.05 ms) misses both as well, and the former pass at 0.2 ms with 'step' edges came from their "
                   "rounded-up duty (docs/physics.md, \"Control that copes with friction that varies\")")
def test_pick_and_place_with_every_imperfection_passes_with_friction_adaptation(imperfect_checks) -> None:
    failures = {scale: imperfect_checks[scale, True]["failures"] for scale in ("1_3", "0_7")}
    assert not any(failures.values()), failures
