"""The command line and the files a run writes."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pneumarm import load_run
from pneumarm.cli import main
from pneumarm.experiment.run import run_motion
from pneumarm.simulation.interrupts import INTERRUPT_SIGNALS
from pneumarm.simulation.recording import SIGNALS

SUMMARY_KEYS = {"format", "version", "model", "motion", "joints", "units", "status", "failure", "interrupted",
                "samples", "record_period_s", "files", "timeseries", "simulated_time_s", "wall_time_s",
                "real_time_factor", "air_consumed_kg", "air_consumed_total_kg", "valve_switches", "valves", "moves",
                "faults", "mujoco_warnings", "contacts", "check", "time_scaled", "grips"}
MOVE_KEYS = {"target", "reached", "error", "unit", "tolerance", "settled", "settle_s", "rest_s", "overshoot",
             "overshoot_pct", "passed", "judged_at_s", "ripple"}
FILES = ("timeseries.parquet", "summary.json", "positions.png", "pressures.png", "duties.png", "air.png")


def check_run_folder(out: Path, joints: tuple[str, ...], csv_file: bool = False) -> dict:
    for name in FILES + (("timeseries.csv",) if csv_file else ()):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert not list(out.glob(".pneumarm*")), "temporary or lock files left behind"
    summary = json.loads((out / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(summary)
    assert tuple(summary["joints"]) == joints
    assert sorted(summary["files"]) == sorted(p.name for p in out.iterdir())
    for move in summary["moves"]:
        for result in move["joints"].values():
            assert MOVE_KEYS <= set(result)
    columns = ["time"] + [f"{j}.{s}" for s in SIGNALS for j in joints]
    table = pd.read_parquet(out / "timeseries.parquet")  # an ordinary Parquet file for any tool
    qpos = [c for c in table.columns if c.startswith("qpos[")]
    assert list(table.columns) == columns + qpos and len(qpos) > 0
    assert len(table) == summary["samples"] > 0
    if csv_file:
        with (out / "timeseries.csv").open() as stream:
            header = next(csv.reader(stream))
        assert header == columns
        np.testing.assert_array_equal(pd.read_csv(out / "timeseries.csv").to_numpy(), table[columns].to_numpy())
    else:
        assert not (out / "timeseries.csv").exists()
    return summary


def test_run_writes_every_promised_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "step_25mm", "--out", str(tmp_path), "--csv"]) == 0
    summary = check_run_folder(tmp_path, ("extend",), csv_file=True)
    assert summary["status"] == "ok" and summary["failure"] is None and not summary["interrupted"]
    assert summary["simulated_time_s"] == pytest.approx(10.5, abs=2e-3)
    captured = capsys.readouterr()
    assert "worst |error|" in captured.out
    valve = summary["valves"]["extend"]["valve"]
    assert valve["switches"] == summary["valve_switches"]["extend"] > 0 and valve["rated_cycles"] == 5e7
    assert f"(shortest life: extend.valve {valve['life_h']:.3g} h)" in captured.out
    assert "expected output: 10,500 samples" in captured.err and "timeseries.csv: 100%" in captured.err
    run = load_run(tmp_path)
    assert run.status == "ok" and run.recording.size == 10500
    assert run.summary == summary


def test_run_on_the_arm_writes_every_promised_file(tmp_path: Path) -> None:
    assert main(["run", "step_extend", "--out", str(tmp_path)]) == 0
    summary = check_run_folder(tmp_path, ("base_yaw", "lift", "extend", "wrist_roll", "gripper"))
    assert summary["model"] == "mm2_arm" and summary["air_consumed_total_kg"] > 0
    assert summary["valve_switches"]["extend"] > 0 and summary["valve_switches"]["gripper"] == 0  # vented open


def test_list_names_models_motions_controllers(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in ("single_axis", "mm2_arm", "pick_and_place", "step_25mm", "pwm_cascade", "on_off"):
        assert name in out


def test_set_applies_and_bad_set_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "step_25mm", "--out", str(tmp_path / "a"), "--set", "extend.supply_pressure=4.5e5",
                 "--set", "controller.extend.natural_frequency=10"]) == 0
    assert main(["run", "step_25mm", "--out", str(tmp_path / "b"), "--set", "extend.supply_pressure=9e4"]) == 2
    assert "supply_pressure = 90000.0" in capsys.readouterr().err
    assert main(["run", "step_25mm", "--out", str(tmp_path / "b"), "--set", "nonsense=1"]) == 2
    assert "--set 'nonsense'" in capsys.readouterr().err


def test_interrupted_run_leaves_a_valid_partial_result(tmp_path: Path) -> None:
    calls = 0

    def interrupt_soon(sim: object) -> None:
        nonlocal calls
        calls += 1
        if calls == 40:  # ~1.3 s simulated
            raise KeyboardInterrupt

    result = run_motion("step_25mm", tmp_path, observer=interrupt_soon, progress=None)
    summary = check_run_folder(tmp_path, ("extend",))
    assert summary["status"] == "interrupted" and summary["interrupted"] and result.recording.interrupted
    assert 1.0 < summary["simulated_time_s"] < 2.0
    assert summary["samples"] == round(summary["simulated_time_s"] / 1e-3)


def _default_signals() -> None:
    """The child's interrupt signals at their defaults, as a terminal starts a command: a test suite run under
    ``nohup`` would otherwise pass on its ignored SIGHUP, which the command rightly keeps ignoring."""
    for number in INTERRUPT_SIGNALS:
        signal.signal(number, signal.SIG_DFL)


def _start(arguments: list[str]) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-m", "pneumarm.cli", *arguments], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, preexec_fn=_default_signals)


def _wait_for(process: subprocess.Popen[bytes], text: bytes) -> bytes:
    """Read the output until ``text`` appears: not a fixed delay, as on a fresh install compiling
    the kernels may take longer than any delay."""
    deadline = time.monotonic() + 120
    output = b""
    while text not in output and time.monotonic() < deadline and process.poll() is None:
        output += process.stdout.readline()  # type: ignore[union-attr]
    assert text in output, output.decode(errors="replace")
    return output


@pytest.mark.parametrize(("command", "number"), [("run", signal.SIGINT), ("run", signal.SIGTERM),
                                                 ("run", signal.SIGHUP), ("demo", signal.SIGTERM)],
                         ids=["run-SIGINT", "run-SIGTERM", "run-SIGHUP", "demo-SIGTERM"])
def test_a_signal_to_the_cli_leaves_a_valid_partial_result_and_exits_128_plus_its_number(
        tmp_path: Path, command: str, number: int) -> None:
    """Ctrl-C, and what a scheduler, docker stop or a closed terminal send: the run so far is written."""
    motion = ["step_25mm"] if command == "run" else []
    process = _start([command, *motion, "--out", str(tmp_path), "--set", "settle_time=600"])
    _wait_for(process, b"s simulated")  # the closed loop is running
    time.sleep(1.0)
    process.send_signal(number)
    output, _ = process.communicate(timeout=60)
    assert process.returncode == 128 + number, output.decode(errors="replace")
    assert b"[INTERRUPTED: partial results]" in output
    joints = ("extend",) if command == "run" else ("base_yaw", "lift", "extend", "wrist_roll", "gripper")
    summary = check_run_folder(tmp_path, joints)  # also: the lock file is gone, no temporary file left
    assert summary["status"] == "interrupted" and 0.0 < summary["simulated_time_s"] < 600.0
    assert summary["samples"] == round(summary["simulated_time_s"] / 1e-3)


@pytest.mark.slow
def test_sigterm_to_reproduce_writes_the_cases_that_finished(tmp_path: Path) -> None:
    process = _start(["reproduce", "--out", str(tmp_path)])
    _wait_for(process, b"[ 3/")  # two cases have finished
    process.send_signal(signal.SIGTERM)
    output, _ = process.communicate(timeout=120)
    text = output.decode(errors="replace")
    assert process.returncode == 143, text
    with (tmp_path / "metrics.csv").open() as stream:
        rows = list(csv.DictReader(stream))
    assert 2 <= len(rows) < 30, "the signal came too late to test an interrupted reproduction"
    assert f"Interrupted: {len(rows)} of " in (tmp_path / "metrics.md").read_text()
    assert f"interrupted: wrote the {len(rows)} of" in text
    assert (tmp_path / "fig4.png").stat().st_size > 0


def test_installed_package_runs_from_another_directory(tmp_path: Path) -> None:
    """The wheel ships models/ and pneumarm_controllers: the main job runs outside the source tree."""
    probe = subprocess.run([sys.executable, "-c", "import pneumarm, pneumarm_controllers; print(pneumarm.__file__)"],
                           cwd=tmp_path, capture_output=True, text=True)
    repo = Path(__file__).resolve().parents[2]
    location = Path(probe.stdout.strip()).resolve().parent
    installed = probe.returncode == 0 and location != repo / "pneumarm" and "site-packages" in location.parts
    if not installed:
        if os.environ.get("PNEUMARM_REQUIRE_WHEEL"):
            pytest.fail(f"pneumarm is not installed as a wheel outside {repo}: {probe.stdout}{probe.stderr}")
        pytest.skip("pneumarm is not installed non-editable (CI checks this with PNEUMARM_REQUIRE_WHEEL=1)")
    # The shipped controllers install under their own name, not as a generic top-level package.
    generic = subprocess.run([sys.executable, "-c", "import controllers"], cwd=tmp_path, capture_output=True)
    assert generic.returncode != 0
    command = Path(sys.executable).with_name("pneumarm")
    run = subprocess.run([str(command), "run", "step_25mm", "--out", "result"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout + run.stderr
    check_run_folder(tmp_path / "result", ("extend",))
