"""Measured logs: reading (CSV, Parquet, run folders, other names and units, gaps), refusing bad
logs with the row, and ``pneumarm compare`` (replays that reproduce a run exactly, and a log of
altered parameters told apart from the shipped ones)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pneumarm.cli import main
from pneumarm.control.gains import operating_pressure
from pneumarm.control.registry import make_controller
from pneumarm.errors import ParameterError
from pneumarm.experiment.comparison import compare_log, comparison
from pneumarm.experiment.log_replay import replay_log
from pneumarm.experiment.measured_log import parse_columns, read_log
from pneumarm.model.loader import PneumaticModel, load_model
from pneumarm.simulation.native_loop import TimeReference
from pneumarm.simulation.simulator import Simulator

STEPS = ((0.0, 0.1), (0.3, 0.125), (1.0, 0.1))
"""(time [s], command [m]) of the step sequence the logs are made of (from rest at mid-stroke)."""
DURATION = 1.6
P_NOISE = 400.0
"""Pressure noise of the simulated logger in [Pa] (the issue's 0.4 kPa)."""


def make_log(model: PneumaticModel, *, noise: bool, seed: int = 1) -> pd.DataFrame:
    """A 1 kHz log of the step sequence made by ``model`` under the PWM cascade (noise optional)."""
    def fill(t: float, ref: object) -> None:
        ref.position[0] = [x for ts, x in STEPS if t >= ts - 1e-12][-1]  # type: ignore[attr-defined]

    with Simulator(model, make_controller("pwm_cascade")) as sim:
        sim.reset({"extend": 0.1}, {"extend": operating_pressure(model.parameters["extend"])}, hold_preset=True)
        rec = sim.run(DURATION, TimeReference(fill))
    rng = np.random.default_rng(seed)
    n = rec.times.size
    return pd.DataFrame({"time_s": rec.times, "duty": rec.signal("duty", "extend"),
                         "position_m": rec.signal("position", "extend") + (rng.normal(0, 10e-6, n) if noise else 0),
                         "p1_pa": rec.signal("pressure", "extend") + (rng.normal(0, P_NOISE, n) if noise else 0),
                         "command_m": rec.signal("command", "extend"), "valve": rec.signal("valve", "extend")})


@pytest.fixture(scope="module")
def shipped() -> PneumaticModel:
    return load_model("single_axis")


@pytest.fixture(scope="module")
def clean_log(shipped: PneumaticModel) -> pd.DataFrame:
    return make_log(shipped, noise=False)


@pytest.fixture
def write(tmp_path: Path):  # type: ignore[no-untyped-def]
    def _write(frame: pd.DataFrame, name: str = "log.csv") -> Path:
        path = tmp_path / name
        if name.endswith(".parquet"):
            frame.to_parquet(path)
        else:
            frame.to_csv(path, index=False)
        return path
    return _write


# --- reading -----------------------------------------------------------------------------------

def test_csv_and_parquet_read_alike_in_si(shipped, clean_log, write) -> None:  # type: ignore[no-untyped-def]
    from_csv = read_log(write(clean_log), shipped)
    from_parquet = read_log(write(clean_log, "log.parquet"), shipped)
    np.testing.assert_array_equal(from_csv.time, clean_log["time_s"].to_numpy())
    for signal, column in (("duty", "duty"), ("position", "position_m"), ("p1", "p1_pa"), ("command", "command_m")):
        np.testing.assert_array_equal(from_parquet.signal(signal, "extend"), clean_log[column].to_numpy())
        np.testing.assert_allclose(from_csv.signal(signal, "extend"), clean_log[column].to_numpy(), rtol=1e-15)
    assert not from_csv.has("p2", "extend")
    with pytest.raises(ParameterError, match="no p2 of joint 'extend'"):
        from_csv.signal("p2", "extend")


def test_other_column_names_and_units_are_mapped_to_si(shipped, write) -> None:  # type: ignore[no-untyped-def]
    p_atm = shipped.parameters["extend"].atmospheric_pressure
    frame = pd.DataFrame({"t [ms]": [0.0, 1.0, 2.5], "x": [100.0, 101.0, 102.0], "P1": [1.0, 1.5, 2.0],
                          "Ps": [50.0, 50.0, 50.0], "PWM": [0.0, 50.0, 100.0], "P2 abs": [200.0, 201.0, 202.0]})
    mapping = parse_columns(["time_s=t [ms]:ms", "position_m=x:mm", "p1_pa=P1:bar_gauge", "supply_pa=Ps:psi_gauge",
                             "duty=PWM:%", "extend.p2_pa=P2 abs:kPa"])
    log = read_log(write(frame), shipped, mapping)
    np.testing.assert_allclose(log.time, [0.0, 1e-3, 2.5e-3])
    np.testing.assert_allclose(log.signal("position", "extend"), [0.1, 0.101, 0.102])
    np.testing.assert_allclose(log.signal("p1", "extend"), [1e5 + p_atm, 1.5e5 + p_atm, 2e5 + p_atm])
    np.testing.assert_allclose(log.signal("supply", "extend"), [50 * 6894.757293168361 + p_atm] * 3)
    np.testing.assert_allclose(log.signal("duty", "extend"), [0.0, 0.5, 1.0])
    np.testing.assert_allclose(log.signal("p2", "extend"), [200e3, 201e3, 202e3])
    assert log.columns["p1"]["extend"] == "P1"
    # A column whose name holds a colon is not split at it unless what follows is a unit.
    assert parse_columns(["p1_pa=ch:1:kPa"]) == {"p1_pa": ("ch:1", "kPa")}
    assert parse_columns(["p1_pa=ch:A"]) == {"p1_pa": ("ch:A", None)}


def test_prefixed_names_and_pneumarm_names_are_read_for_one_joint(shipped, clean_log, write) -> None:  # type: ignore[no-untyped-def]
    prefixed = clean_log.rename(columns={c: f"extend.{c}" for c in clean_log.columns if c != "time_s"})
    log = read_log(write(prefixed), shipped)
    np.testing.assert_allclose(log.signal("p1", "extend"), clean_log["p1_pa"].to_numpy(), rtol=1e-15)
    timeseries = clean_log.rename(columns={"time_s": "time", "position_m": "extend.position",
                                           "p1_pa": "extend.pressure", "duty": "extend.duty",
                                           "command_m": "extend.command"})
    log = read_log(write(timeseries, "timeseries.parquet"), shipped)
    assert {s for s in log.signals} == {"duty", "position", "p1", "command", "valve"}
    log = read_log(write(timeseries.assign(**{"extend.command": math.nan}), "timeseries.parquet"), shipped)
    assert not log.has("command", "extend")  # never position-controlled: no command, not an error


# --- bad logs ----------------------------------------------------------------------------------

def _bad(frame: pd.DataFrame, row: int, column: str, value: float) -> pd.DataFrame:
    frame = frame.iloc[:400].copy()
    frame.loc[row, column] = value
    return frame


@pytest.mark.parametrize(("change", "columns", "message"), [
    (lambda f: f.drop(columns=["position_m"]), [], r"missing column\(s\) \['position_m'\]"),
    (lambda f: f.drop(columns=["time_s"]), [], r"missing column\(s\) \['time_s'\]"),
    (lambda f: _bad(f, 99, "time_s", 0.05), [], r"must increase strictly: row 100 has 0.05 s after 0.098 s in row 99"),
    (lambda f: _bad(f, 10, "time_s", math.nan), [], r"not a number in row\(s\) 11"),
    (lambda f: f.iloc[:400].assign(p1_pa=lambda g: g.p1_pa.where((g.index < 200) | (g.index >= 330))), [],
     r"'p1_pa' \(p1 of joint 'extend'\): a run of NaN .* of 0.131 s in row\(s\) 201-330"),
    (lambda f: _bad(f, 7, "p1_pa", -2e3), [], r"= -2000 Pa in row\(s\) 8: below 0 Pa absolute"),
    (lambda f: f.iloc[:400].assign(p1_pa=lambda g: g.p1_pa / 1e3), [], r"every value is below half the atmospheric"),
    (lambda f: f.iloc[:400].assign(p1_pa=lambda g: g.p1_pa * 1e3), [], r"above 3.72e\+06 Pa \(10x the supply\)"),
    (lambda f: f.iloc[:400].assign(position_m=lambda g: g.position_m * 1e3), [],
     r"'position_m' \(position of joint 'extend'\) = 100 in row\(s\) 1-400: far outside the joint's range"),
    (lambda f: f.iloc[:400].assign(duty=lambda g: g.duty * 100 + 1), [],
     r"a duty must be in \[0, 1\] \(a duty in percent"),
    (lambda f: f.iloc[:400], ["p1_pa=p1_pa:mm"], r"'mm' is a unit of length; p1_pa is a pressure"),
    (lambda f: f.iloc[:400], ["p3_pa=p1_pa"], r"'p3_pa' is not a log name"),
    (lambda f: f.iloc[:400], ["p2_pa=P2"], r"has no column 'P2'"),
    (lambda f: f.drop(index=range(100, 260)).reset_index(drop=True), [],
     r"a gap of 0.161 s between rows 100 and 101 .*must be <= max_gap = 0.1 s"),
])
def test_bad_logs_are_refused_naming_the_column_and_rows(shipped, clean_log, write, change, columns,  # type: ignore[no-untyped-def]
                                                         message) -> None:
    with pytest.raises(ParameterError, match=message):
        read_log(write(change(clean_log)), shipped, parse_columns(columns))


def test_a_log_without_duties_cannot_be_replayed_open_loop(shipped, clean_log, write) -> None:  # type: ignore[no-untyped-def]
    log = read_log(write(clean_log.drop(columns=["duty", "valve"])), shipped)
    with pytest.raises(ParameterError, match=r"has no duty of joint 'extend' \(column 'duty'"):
        replay_log(shipped, log)


def test_cli_exits_2_on_a_bad_log(shipped, clean_log, write, tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    path = write(_bad(clean_log, 99, "time_s", 0.05))
    assert main(["compare", str(path), "--model", "single_axis", "--out", str(tmp_path / "cmp")]) == 2
    assert "row 100 has 0.05 s" in capsys.readouterr().err


# --- replay and compare ------------------------------------------------------------------------

def test_open_loop_replay_reproduces_the_log_exactly_despite_gaps(shipped, clean_log, write) -> None:  # type: ignore[no-untyped-def]
    """Dropped samples inside a PWM period change nothing: the latched valve reads the duty only at
    carrier starts, and the replay holds each logged duty until the next sample."""
    t = clean_log["time_s"].to_numpy()
    period = shipped.parameters["extend"].pwm_period
    carrier_start = np.abs(t / period - np.round(t / period)) < 1e-6
    rng = np.random.default_rng(3)
    keep = carrier_start | (rng.random(t.size) < 0.6)  # uneven sampling
    keep[(t > 0.402) & (t < 0.418)] = False  # and a gap of 17 samples
    keep[[0, -1]] = True
    gappy = read_log(write(clean_log[keep]), shipped)
    assert gappy.time.size < 0.7 * t.size
    replay = replay_log(shipped, gappy)
    for signal in ("position", "p1"):
        np.testing.assert_array_equal(replay.at(signal, "extend", gappy.time), gappy.signal(signal, "extend"))
    # NaN cells are missing values too: held (the duty) or skipped (the residuals).
    holed = clean_log.copy()
    holed.loc[~carrier_start & (rng.random(t.size) < 0.2), ["duty", "p1_pa"]] = math.nan
    log = read_log(write(holed), shipped)
    result = comparison(log, replay_log(shipped, log), shipped)
    assert result["position_rms_m"] == 0.0 and result["pressure_rms_pa"] == 0.0


def test_compare_of_a_run_folder_against_itself_gives_zero_residuals(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    motion = tmp_path / "short.toml"
    motion.write_text('format = "pneumarm-motion"\nversion = 1\nmodel = "single_axis"\ndescription = "short"\n'
                      '[[step]]\nkind = "move"\nduration_s = 0.4\ntargets = { extend_mm = 40.0 }\n'
                      '[[step]]\nkind = "hold"\nduration_s = 0.3\n')
    run = tmp_path / "run"
    noisy = ["--set", "sensors.position_noise=2e-5", "--set", "sensors.pressure_noise=500"]
    assert main(["-q", "run", str(motion), "--out", str(run), *noisy]) == 0
    assert main(["compare", str(run), "--out", str(tmp_path / "cmp")]) == 0  # the run names its model
    result = json.loads((tmp_path / "cmp" / "comparison.json").read_text())
    assert result["position_rms_m"] == 0.0 and result["pressure_rms_pa"] == 0.0
    assert result["joints"]["extend"]["pressure_max_abs_pa"] == 0.0
    assert {"overlay.png", "residuals.png"} <= set(result["files"])
    assert all((tmp_path / "cmp" / f).is_file() for f in result["files"])
    assert "position RMS 0.000 mm" in capsys.readouterr().out
    assert main(["compare", str(run), "--out", str(tmp_path / "cmp")]) == 2  # not over an earlier comparison
    assert "holds an earlier comparison.json" in capsys.readouterr().err
    assert main(["compare", str(run), "--out", str(tmp_path / "cmp"), "--overwrite", "--no-plots"]) == 0
    # Another parameter set does not reproduce it.
    assert main(["compare", str(run), "--set", "extend.dead_volume=3e-5", "--out", str(tmp_path / "other")]) == 0
    assert json.loads((tmp_path / "other" / "comparison.json").read_text())["pressure_rms_pa"] > 1e3


def test_the_shipped_step_motion_replays_its_own_run_exactly(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """10.5 s of 0.1 ms steps: a run's accumulated times drift from k*dt (1e-12 s by 2.6 s), which
    must not move a logged duty onto the wrong side of a carrier start."""
    run = tmp_path / "run"
    assert main(["-q", "run", "step_25mm", "--out", str(run)]) == 0
    log = read_log(run, load_model("single_axis"))
    grid = np.arange(log.time.size) * 1e-3
    assert np.max(log.time - log.time[0] - grid) > 1e-12  # the drift this guards against is there
    assert main(["-q", "compare", str(run), "--out", str(tmp_path / "cmp"), "--no-plots"]) == 0
    result = json.loads((tmp_path / "cmp" / "comparison.json").read_text())
    assert result["position_rms_m"] == 0.0 and result["pressure_rms_pa"] == 0.0


@pytest.mark.slow
def test_the_arm_replays_its_own_pick_and_place_exactly(tmp_path) -> None:  # type: ignore[no-untyped-def]
    run = tmp_path / "run"
    assert main(["-q", "run", "pick_and_place", "--out", str(run)]) == 0
    assert main(["-q", "compare", str(run), "--out", str(tmp_path / "cmp"), "--no-plots"]) == 0
    result = json.loads((tmp_path / "cmp" / "comparison.json").read_text())
    assert result["position_rms_m"] == 0.0 and result["position_rms_rad"] == 0.0
    assert result["pressure_rms_pa"] == 0.0


@pytest.fixture(scope="module")
def altered(shipped: PneumaticModel) -> PneumaticModel:
    """The single axis with dead volume +20 %, friction +30 %, fill area -15 %, exhaust area +15 %."""
    p = shipped.parameters["extend"]
    valve = dataclasses.replace(p.valve, fill_area=0.85 * p.valve.fill_area,  # type: ignore[call-arg]
                                exhaust_area=1.15 * p.valve.exhaust_area)
    return shipped.with_parameters(extend=dataclasses.replace(
        p, dead_volume=1.2 * p.dead_volume, coulomb_friction=1.3 * p.coulomb_friction,
        stiction_friction=1.3 * p.stiction_friction, valve=valve))


def test_compare_tells_the_true_parameters_from_the_shipped_ones(shipped, altered, write, tmp_path) -> None:  # type: ignore[no-untyped-def]
    path = write(make_log(altered, noise=True))
    results = {}
    for label, model in (("true", altered), ("shipped", shipped)):
        log = read_log(path, model)
        for mode in ("open", "pressure"):
            results[label, mode] = compare_log(log, model, tmp_path / f"{label}-{mode}", mode=mode,
                                               plots=mode == "open")
    for mode in ("open", "pressure"):
        # The target: chamber-1 pressure within 5 kPa RMS with the true values (the
        # logger's own noise is 0.4 kPa); the shipped values miss by far more.
        assert results["true", mode]["pressure_rms_pa"] < 5e3
        assert results["shipped", mode]["pressure_rms_pa"] > 5e3
    true_steps = results["true", "open"]["joints"]["extend"]["steps"]
    assert [(s["start"], s["target"]) for s in true_steps] == [(0.1, 0.125), (0.125, 0.1)]
    for step in true_steps:
        assert step["simulated"]["rise_s"] == pytest.approx(step["measured"]["rise_s"], abs=3e-3)
    shipped_first = results["shipped", "open"]["joints"]["extend"]["steps"][0]
    assert abs(shipped_first["simulated"]["e_ss_m"]) > 10 * abs(shipped_first["measured"]["e_ss_m"])
    assert (tmp_path / "true-open" / "steps_dimensionless.png").is_file()


def test_closed_loop_replay_runs_the_logged_steps_through_the_controller(shipped, clean_log, write) -> None:  # type: ignore[no-untyped-def]
    log = read_log(write(clean_log), shipped)
    replay = replay_log(shipped, log, mode="closed", controller=make_controller("pwm_cascade"))
    np.testing.assert_array_equal(replay.signals["command"]["extend"], clean_log["command_m"].to_numpy())
    result = comparison(log, replay, shipped)
    # The same model and controller from the same state (at rest, the integrator preset to hold
    # it) under a reference of steps, whose velocity and acceleration are zero: bit for bit.
    assert result["position_rms_m"] == 0.0 and result["pressure_rms_pa"] == 0.0
    with pytest.raises(ParameterError, match="needs a controller"):
        replay_log(shipped, log, mode="closed")


def test_a_logged_supply_pressure_drives_the_valve(shipped, clean_log, write) -> None:  # type: ignore[no-untyped-def]
    supply = shipped.parameters["extend"].supply_pressure
    same = read_log(write(clean_log.assign(supply_pa=supply)), shipped)
    assert comparison(same, replay_log(shipped, same), shipped)["pressure_rms_pa"] == 0.0
    lower = read_log(write(clean_log.assign(supply_pa=np.where(clean_log.time_s >= 0.3, 0.8 * supply, supply))),
                     shipped)
    replay = replay_log(shipped, lower)
    before = lower.time < 0.3
    np.testing.assert_array_equal(replay.at("p1", "extend", lower.time[before]), clean_log.p1_pa[before])
    assert comparison(lower, replay, shipped)["pressure_rms_pa"] > 5e3


def test_cli_compares_closed_loop_with_the_controller_and_settings(clean_log, write, tmp_path) -> None:  # type: ignore[no-untyped-def]
    path = write(clean_log)
    args = ["compare", str(path), "--model", "single_axis", "--mode", "closed", "--no-plots"]
    assert main([*args, "--out", str(tmp_path / "same")]) == 0
    same = json.loads((tmp_path / "same" / "comparison.json").read_text())
    assert same["pressure_rms_pa"] == 0.0 and same["files"] == ["comparison.json"]
    assert main([*args, "--set", "controller.extend.natural_frequency=25", "--out", str(tmp_path / "other")]) == 0
    other = json.loads((tmp_path / "other" / "comparison.json").read_text())
    measured, simulated = (other["joints"]["extend"]["steps"][0][k]["rise_s"] for k in ("measured", "simulated"))
    assert simulated < 0.8 * measured  # a stiffer position loop rises faster


def test_a_log_of_valve_states_is_replayed_from_its_carrier_duties(shipped, clean_log, write) -> None:  # type: ignore[no-untyped-def]
    """Without the duty, each carrier period's duty is estimated from the 1 kHz valve states: to
    within half a sample (0.5 ms of a 20 ms period), so the replay is close, not exact."""
    log = read_log(write(clean_log.drop(columns=["duty"])), shipped)
    replay = replay_log(shipped, log)
    assert np.max(np.abs(replay.signals["duty"]["extend"] - clean_log["duty"].to_numpy())) <= 0.5e-3 / 20e-3 + 1e-9
    assert comparison(log, replay, shipped)["pressure_rms_pa"] < 5e3
    with pytest.raises(ParameterError, match=r"row\(s\) 5: a valve state must be 0 \(exhaust\) or 1 \(supply\)"):
        read_log(write(_bad(clean_log.drop(columns=["duty"]), 4, "valve", 0.5)), shipped)


def test_steps_are_jumps_between_held_commands() -> None:
    from pneumarm.experiment.comparison import find_steps

    t = np.arange(200) * 0.01
    smooth = 0.1 + 0.05 * np.clip(t - 0.5, 0.0, 0.5)  # 0.5 mm per sample: no step
    stepped = np.where(t >= 1.2, 0.125, 0.1)
    assert find_steps(t, smooth * 4, 1e-3) == []  # 2 mm per 10 ms sample, yet smooth
    assert find_steps(t, stepped, 1e-3) == [(120, 0.1, 0.125)]
    assert find_steps(t, np.where(t >= 0.5, np.nan, stepped), 1e-3) == []


def test_a_log_of_several_joints_names_them_and_converts_angles(write) -> None:  # type: ignore[no-untyped-def]
    arm = load_model("mm2_arm")
    frame = pd.DataFrame({"time_s": [0.0, 0.001, 0.002]})
    for joint, kind in zip(arm.joints, arm.joint_kinds):
        frame[f"{joint}.position_{'m' if str(kind) == 'slide' else 'rad'}"] = [0.01, 0.011, 0.012]
    frame["yaw_deg"] = [0.0, 45.0, 90.0]
    log = read_log(write(frame), arm, parse_columns(["base_yaw.position_rad=yaw_deg:deg"]))
    np.testing.assert_allclose(log.signal("position", "base_yaw"), [0.0, math.pi / 4, math.pi / 2])
    np.testing.assert_array_equal(log.signal("position", "lift"), [0.01, 0.011, 0.012])
    with pytest.raises(ParameterError, match=r"missing column\(s\) \['lift.position_m'\]"):
        read_log(write(frame.rename(columns={"lift.position_m": "position_m"})), arm)
    with pytest.raises(ParameterError, match=r"'deg' is a unit of angle; lift.position_m is a length"):
        read_log(write(frame), arm, parse_columns(["lift.position_m=yaw_deg:deg"]))
