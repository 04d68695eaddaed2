"""``pneumarm identify``: logs made by pneumarm with known parameters (sensor noise, quantisation,
a 1 kHz logger) are identified within tolerance with honest intervals; what a log does not
determine is flagged; the fitted fragment round-trips through ``--params``."""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pneumarm.cli import main
from pneumarm.errors import ParameterError
from pneumarm.experiment.assignments import parse_assignments
from pneumarm.experiment.measured_log import parse_columns, read_log
from pneumarm.experiment.parameter_file import fragment_assignments
from pneumarm.model.loader import PneumaticModel, load_model
from pneumarm.study.identification import (
    FitKey,
    Identification,
    fragment_text,
    identify,
    noise_level,
    parse_fit,
)
from tests.experiment.test_measured_logs import make_log

TRUTH = {"extend.valve.fill_area": 1.7e-6,        # -15 % from the shipped 2.0e-6
         "extend.valve.exhaust_area": 5.12e-6,     # +15 %
         "extend.dead_volume": 2.4e-5,             # +20 %
         "extend.coulomb_friction": 23.1,          # +30 %
         "extend.stiction_friction": 23.1}
FRICTION = "extend.coulomb_friction+extend.stiction_friction"
ALL = f"extend.valve.fill_area,extend.valve.exhaust_area,extend.dead_volume,{FRICTION}"
POSITION_NOISE, PRESSURE_NOISE = 10e-6, 400.0
POSITION_STEP, PRESSURE_STEP = 1e-6, 100.0
"""The logger: white noise of 10 um and 0.4 kPa, quantised to 1 um (an encoder) and 100 Pa (an ADC)."""


@pytest.fixture(scope="module")
def shipped() -> PneumaticModel:
    return load_model("single_axis")


@pytest.fixture(scope="module")
def clean(shipped: PneumaticModel) -> pd.DataFrame:
    """The exact 1 kHz log of the step sequence made by the true parameters."""
    truth = parse_assignments([f"{k}={v!r}" for k, v in TRUTH.items()], shipped)[0]
    return make_log(truth, noise=False)


def logged(clean: pd.DataFrame, seed: int) -> pd.DataFrame:
    """``clean`` as a logger records it: noise, then quantisation."""
    rng = np.random.default_rng(seed)
    n = len(clean)
    out = clean.drop(columns=["valve"]).copy()
    out["position_m"] = np.round((out.position_m + rng.normal(0, POSITION_NOISE, n)) / POSITION_STEP) * POSITION_STEP
    out["p1_pa"] = np.round((out.p1_pa + rng.normal(0, PRESSURE_NOISE, n)) / PRESSURE_STEP) * PRESSURE_STEP
    return out


def _key(result: Identification, name: str) -> tuple[float, tuple[float, float]]:
    return result.value(name), result.interval(name)


def test_the_cli_identifies_a_pneumarm_log_and_its_fragment_applies_with_params(clean, tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "steps.csv"
    logged(clean, seed=1).to_csv(path, index=False)
    out = tmp_path / "fit"
    assert main(["-q", "identify", str(path), "--model", "single_axis", "--fit", ALL, "--out", str(out),
                 "--workers", "2"]) == 0
    printed = capsys.readouterr()
    result = json.loads((out / "identification.json").read_text())
    assert result["mode"] == "pressure,open"
    for key, tolerance in (("extend.valve.fill_area", 0.05), ("extend.valve.exhaust_area", 0.05),
                           ("extend.dead_volume", 0.05), (FRICTION, 0.10)):
        entry = result["parameters"][key]
        truth = TRUTH[key.split("+")[0]]
        assert abs(entry["value"] / truth - 1.0) < tolerance, (key, entry)
        assert entry["ci95"][0] < entry["value"] < entry["ci95"][1]
        assert key in printed.out
    assert result["fit"]["pressure_rms_pa"] < 1.2 * PRESSURE_NOISE < result["before"]["pressure_rms_pa"]
    assert result["fit"]["position_rms_m"] < 1.5 * POSITION_NOISE
    assert len(result["correlation"]["matrix"]) == 4 and result["correlation"]["matrix"][0][0] == pytest.approx(1.0)
    assert set(result["files"]) == {"identification.json", "identified.toml", "identification_overlay.png",
                                    "identification_residuals.png"}
    assert all((out / f).is_file() for f in result["files"])
    # identified.toml is a fragment --params reads: compare with it replays as the fit did.
    assert main(["compare", str(path), "--model", "single_axis", "--params", str(out / "identified.toml"),
                 "--out", str(tmp_path / "cmp")]) == 0
    compared = json.loads((tmp_path / "cmp" / "comparison.json").read_text())
    assert compared["pressure_rms_pa"] < 1.5 * PRESSURE_NOISE
    assert main(["identify", str(path), "--model", "single_axis", "--fit", ALL, "--out", str(out)]) == 2
    assert "holds an earlier identification.json" in capsys.readouterr().err


def test_the_fragment_round_trips_through_params(shipped, tmp_path) -> None:  # type: ignore[no-untyped-def]
    fit = tuple(parse_fit(["extend.valve.fill_area,extend.valve.fill_discharge.0",
                           "controller.extend.natural_frequency", FRICTION], shipped))
    values = (1.7123456789e-6, 0.4567891234, 17.25, 21.123456789)
    result = Identification(fit=fit, values=values, ci95=((math.nan, math.nan),) * 4,
                            correlation=np.eye(4), warnings=(), mode="pressure", noise={"position": {}, "p1": {}},
                            noise_estimated=False, before={}, after={}, evaluations=0, starts=(), cost=0.0,
                            residuals=0, log="steps.csv", model="single_axis", assignments=())
    path = tmp_path / "identified.toml"
    path.write_text(fragment_text(result, shipped))
    items = fragment_assignments([path], shipped)
    model, _, cascades, _ = parse_assignments(items, shipped)
    p = model.parameters["extend"]
    assert p.valve.fill_area == values[0]  # bit for bit
    assert p.valve.fill_discharge == (values[1], shipped.parameters["extend"].valve.fill_discharge[1])
    assert cascades["extend"].natural_frequency == values[2]
    assert p.coulomb_friction == p.stiction_friction == values[3]


def test_logs_with_gaps_and_other_column_names_are_identified(shipped, clean, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Samples missing between the carrier starts (a latched valve reads the duty only there) change nothing."""
    frame = logged(clean, seed=2)
    t = frame.time_s.to_numpy()
    carrier_start = np.abs(t / 0.02 - np.round(t / 0.02)) < 1e-6
    keep = carrier_start | (np.random.default_rng(4).random(t.size) > 0.2)  # a fifth of the samples dropped
    keep[(t > 0.5405) & (t < 0.5595)] = carrier_start[(t > 0.5405) & (t < 0.5595)]  # and a gap of 18 ms
    frame = frame[keep]
    lab = pd.DataFrame({"t": frame.time_s * 1e3, "PWM": frame.duty * 100, "x": frame.position_m * 1e3,
                        "P1": frame.p1_pa / 1e3})
    path = tmp_path / "rig.csv"
    lab.to_csv(path, index=False)
    log = read_log(path, shipped, parse_columns(["time_s=t:ms", "duty=PWM:%", "position_m=x:mm", "p1_pa=P1:kPa"]))
    fit = parse_fit(["extend.valve.fill_area,extend.valve.exhaust_area,extend.dead_volume"], shipped)
    result = identify(log, "single_axis", fit, mode="pressure", workers=1, starts=1, stream=io.StringIO())
    for key in ("extend.valve.fill_area", "extend.valve.exhaust_area", "extend.dead_volume"):
        value, (lo, hi) = _key(result, key)
        assert abs(value / TRUTH[key] - 1.0) < 0.05, (key, value)
        assert lo < value < hi


def test_parameters_that_act_only_as_a_product_are_flagged(shipped, clean, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """The fill flow is Cd A with Cd = Ca - Cb p_down/p_up and Cb = 0.001: A and Ca act (almost) only as a product."""
    path = tmp_path / "steps.csv"
    logged(clean, seed=3).to_csv(path, index=False)
    log = read_log(path, shipped)
    fit = parse_fit(["extend.valve.fill_area,extend.valve.fill_discharge.0"], shipped)
    result = identify(log, "single_axis", fit, mode="pressure", workers=1, starts=1, stream=io.StringIO())
    flagged = [w for w in result.warnings if "fill_area" in w and "fill_discharge.0" in w]
    assert flagged, result.warnings
    assert any("combination" in w for w in flagged)


def test_a_parameter_the_replay_does_not_use_is_flagged_as_undetermined(shipped, clean, tmp_path) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "steps.csv"
    logged(clean, seed=3).iloc[:500].to_csv(path, index=False)
    log = read_log(path, shipped)
    fit = parse_fit(["extend.valve.exhaust_area,controller.extend.natural_frequency"], shipped)
    # The open and pressure replays run no controller.
    result = identify(log, "single_axis", fit, mode="pressure", workers=1, starts=1, stream=io.StringIO())
    assert any("natural_frequency" in w and "does not depend on it" in w for w in result.warnings), result.warnings
    assert all(math.isnan(x) for x in result.interval("controller.extend.natural_frequency"))


def test_a_closed_loop_fit_replays_the_command_through_the_controller(shipped, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """The plumbing of mode "closed": the log's command through the cascade, the best start kept.

    Its cost is no basis for a fit (docs/calibration.md): a log of the shipped axis with the exhaust
    area +15 % (5.12e-6 m^2) costs 2.8e3 there, 3.6e3 at 5.125e-6 and 1.1e5 at 5.1e-6 and 5.2e-6
    alike (a duty decision that flips changes the rest of the log): this checks the wiring only.
    """
    area = TRUTH["extend.valve.exhaust_area"]
    path = tmp_path / "steps.csv"
    made = make_log(parse_assignments([f"extend.valve.exhaust_area={area!r}"], shipped)[0], noise=False)
    logged(made, seed=6).iloc[:1000].to_csv(path, index=False)  # the step out
    log = read_log(path, shipped)
    fit = parse_fit(["extend.valve.exhaust_area=5.11e-6:5.13e-6"], shipped)
    result = identify(log, "single_axis", fit, mode="closed", workers=1, starts=3, stream=io.StringIO())
    assert result.mode == "closed" and "command" in result.replays["after"].signals  # a closed-loop replay
    assert abs(result.value("extend.valve.exhaust_area") / area - 1.0) < 2e-3
    assert result.after["pressure_rms_pa"] < 1.5 * PRESSURE_NOISE


@pytest.mark.parametrize(("items", "message"), [
    (["extend.valve.fill_aera"], r"'extend.valve.fill_aera' is no parameter .* did you mean extend.valve.fill_area"),
    (["extend.valve.fill_area=3e-6:1e-6"], r"bounds must be LO:HI, two finite numbers with LO < HI"),
    (["extend.valve.fill_area=a:b"], r"bounds must be LO:HI"),
    (["extend.dead_volume=-1e-5:3e-5"], r"leave the allowed range"),
    (["extend.dead_volume,extend.dead_volume"], r"fitted twice"),
    (["extend.thermal_model"], r"not a number"),
    (["extend.reference_position"], r"give bounds KEY=LO:HI"),
    ([""], r"name at least one key"),
])
def test_bad_fit_items_are_refused(shipped, items, message) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ParameterError, match=message):
        parse_fit(items, shipped)


def test_the_cli_exits_2_on_a_bad_fit_naming_the_key(clean, tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "steps.csv"
    logged(clean, seed=1).iloc[:300].to_csv(path, index=False)
    out = tmp_path / "fit"
    assert main(["identify", str(path), "--model", "single_axis", "--fit", "extend.valve.fill_aera",
                 "--out", str(out)]) == 2
    assert "did you mean extend.valve.fill_area" in capsys.readouterr().err
    assert main(["identify", str(path), "--model", "single_axis", "--fit", "extend.dead_volume", "--mode",
                 "pressure,sideways", "--out", str(out)]) == 2
    assert "sideways" in capsys.readouterr().err
    assert not (out / "identification.json").exists()


def test_params_and_set_are_held_fixed_and_named_in_the_fragment(clean, tmp_path) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "steps.csv"
    logged(clean, seed=7).to_csv(path, index=False)
    known = tmp_path / "known.toml"
    known.write_text(f"[actuators.extend]\ndead_volume = {TRUTH['extend.dead_volume']!r}\n")
    out = tmp_path / "fit"
    assert main(["-q", "identify", str(path), "--model", "single_axis", "--params", str(known),
                 "--set", "extend.coulomb_friction=23.1", "--set", "extend.stiction_friction=23.1",
                 "--fit", "extend.valve.fill_area,extend.valve.exhaust_area", "--mode", "pressure", "--starts", "1",
                 "--out", str(out), "--no-plots", "--workers", "1"]) == 0
    result = json.loads((out / "identification.json").read_text())
    assert result["set"] == ["extend.dead_volume=2.4e-05", "extend.coulomb_friction=23.1",
                             "extend.stiction_friction=23.1"]
    for key in ("extend.valve.fill_area", "extend.valve.exhaust_area"):
        assert abs(result["parameters"][key]["value"] / TRUTH[key] - 1.0) < 0.01
    fragment = (out / "identified.toml").read_text()
    assert "# fitted with these fixed: extend.dead_volume=2.4e-05" in fragment
    assert "dead_volume =" not in fragment  # only the fitted values


def test_default_bounds_and_shared_values(shipped) -> None:  # type: ignore[no-untyped-def]
    (area, friction) = parse_fit([f"extend.valve.fill_area,{FRICTION}=5:40"], shipped)
    assert area == FitKey(keys=("extend.valve.fill_area",), low=1e-6, high=4e-6, initial=2e-6, unit="m^2")
    assert friction.keys == ("extend.coulomb_friction", "extend.stiction_friction")
    assert (friction.low, friction.high, friction.initial) == (5.0, 40.0, 17.78)


def test_noise_level_of_white_noise_on_a_switching_signal() -> None:
    rng = np.random.default_rng(0)
    t = np.arange(4000) * 1e-3
    # A pressure's PWM ripple: continuous, its slope jumping at each valve edge (+2 kPa in 8 ms, back in 12 ms).
    ripple = np.cumsum(np.where(np.mod(t, 0.02) < 0.008, 2e3 / 8, -2e3 / 12))
    signal = 2e5 + 3e4 * np.sin(2 * np.pi * 1.5 * t) + ripple
    assert noise_level(signal + rng.normal(0, 400, t.size)) == pytest.approx(400, rel=0.1)
    assert noise_level(np.full(10, np.nan)) == 0.0


@pytest.mark.slow
def test_intervals_are_honest_over_seeded_repeats(clean, tmp_path, shipped) -> None:  # type: ignore[no-untyped-def]
    """The truth lies inside the 95 % interval in most of 20 logs that differ only in their noise."""
    fit = parse_fit([ALL], shipped)
    inside = {key.name: 0 for key in fit}
    errors = {key.name: [] for key in fit}  # type: dict[str, list[float]]
    for seed in range(20):
        path = tmp_path / f"log{seed}.csv"
        logged(clean, seed=100 + seed).to_csv(path, index=False)
        result = identify(read_log(path, shipped), "single_axis", fit, workers=2, starts=1, stream=io.StringIO())
        for key in fit:
            value, (lo, hi) = _key(result, key.name)
            inside[key.name] += lo <= TRUTH[key.keys[0]] <= hi
            errors[key.name].append(value / TRUTH[key.keys[0]] - 1.0)
    print("coverage of the 95 % intervals in 20 repeats:", inside)
    print("largest relative error:", {k: max(abs(e) for e in v) for k, v in errors.items()})
    assert all(count >= 16 for count in inside.values()), inside
    assert all(max(abs(e) for e in errors[k]) < (0.10 if k == FRICTION else 0.05) for k in errors)


SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "reference_step.py"


@pytest.mark.slow
def test_a_log_of_the_independent_reference_implementation_is_identified(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    """scripts/reference_step.py (the same physics written again with scipy's solve_ivp, no pneumarm
    code) makes the log: the fit recovers its parameters within the issue's tolerances."""
    import subprocess
    import sys

    clean = tmp_path / "reference.csv"
    fields = {"av1": TRUTH["extend.valve.fill_area"], "av2": TRUTH["extend.valve.exhaust_area"],
              "v10": TRUTH["extend.dead_volume"], "fc": TRUTH["extend.coulomb_friction"],
              "fs": TRUTH["extend.stiction_friction"]}
    subprocess.run([sys.executable, str(SCRIPT), "--log", str(clean), "--natural-frequency", "15", "--duration", "0.6",
                    *[f"--axis={k}={v!r}" for k, v in fields.items()]], check=True, capture_output=True)
    path = tmp_path / "reference_noisy.csv"
    logged(pd.read_csv(clean).assign(valve=0.0), seed=5).to_csv(path, index=False)
    truth = [f"--set={k}={v!r}" for k, v in TRUTH.items()]
    assert main(["compare", str(path), "--model", "single_axis", *truth, "--out", str(tmp_path / "cmp"),
                 "--no-plots"]) == 0
    compared = json.loads((tmp_path / "cmp" / "comparison.json").read_text())
    assert compared["pressure_rms_pa"] < 5e3
    out = tmp_path / "fit"
    assert main(["-q", "identify", str(path), "--model", "single_axis", "--fit", ALL, "--out", str(out),
                 "--no-plots", "--workers", "2"]) == 0
    result = json.loads((out / "identification.json").read_text())
    errors = {key: result["parameters"][key]["value"] / TRUTH[key.split("+")[0]] - 1.0 for key in result["parameters"]}
    print("reference log: compare with the true values", compared["pressure_rms_pa"], "Pa;", "errors", errors,
          "fit", result["fit"])
    for key, tolerance in (("extend.valve.fill_area", 0.10), ("extend.valve.exhaust_area", 0.10),
                           ("extend.dead_volume", 0.15), (FRICTION, 0.15)):
        assert abs(errors[key]) < tolerance, (key, errors)
    assert result["fit"]["pressure_rms_pa"] < 6e3


@pytest.mark.parametrize("first, expected", [(0.0, (0.0, 1e-4)), (0.2, (-1e-4, 0.0)), (0.1, (-1e-4, 1e-4)),
                                             (0.19995, (-1e-4, 5e-5))])
def test_initial_position_offsets_keep_the_start_inside_the_joint(shipped, clean, tmp_path, first,  # type: ignore[no-untyped-def]
                                                                  expected) -> None:
    """A log that starts at an end stop: no trial starts outside the joint (the simulator refuses those)."""
    from pneumarm.study.identification import _offset_bounds

    frame = clean.drop(columns=["valve"]).copy()
    frame["position_m"] = frame.position_m - frame.position_m.iloc[0] + first
    path = tmp_path / "log.csv"
    frame.to_csv(path, index=False)
    log = read_log(path, shipped)
    low, high = _offset_bounds(log, shipped, "extend", "position", 1e-4)
    assert low == pytest.approx(expected[0], abs=1e-12) and high == pytest.approx(expected[1], abs=1e-12)
    assert _offset_bounds(log, shipped, "extend", "p1", 400.0) == (-400.0, 400.0)
