"""Studies: sweeps and Monte Carlo into one table, in parallel, resumable, identical across backends."""

from __future__ import annotations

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

from pneumarm.cli import main
from pneumarm.errors import ControllerError, ParameterError
from pneumarm.study import Study, expand, load, load_study, parse_target, run_study
from pneumarm.study.studyfile import StudyFileError

SIXTEEN = ["step:mid:0.025", "--grid", "extend.supply_pressure=3e5,3.5e5,4e5,4.5e5",
           "--grid", "controller.extend.natural_frequency=10,15,20,30"]
STEP_METRICS = ["delay_s", "rise_s", "overshoot_pct", "settle_s", "e_ss_m", "ripple_x_m", "ripple_p_Pa", "rest_s",
                "moved_m"]


def results(out: Path) -> pd.DataFrame:
    """The table without the wall times (the only column that may differ between identical runs)."""
    return pd.read_parquet(out / "results.parquet").drop(columns=["wall_time_s"])


def test_the_sixteen_case_command_parallel_equals_serial_and_reruns_without_simulating(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    parallel, serial = tmp_path / "parallel", tmp_path / "serial"
    assert main(["sweep", *SIXTEEN, "--workers", "2", "--out", str(parallel)]) == 0
    table = pd.read_parquet(parallel / "results.parquet")
    assert len(table) == 16 and table["case_id"].is_unique
    assert set(table["status"]) == {"ok"}
    for column in ["extend.supply_pressure", "controller.extend.natural_frequency", "controller", "seed",
                   "air_consumed_kg", "valve_switches", "peak_switch_rate_per_s", "valve_life_h", "settled",
                   "wall_time_s", "pneumarm_version",
                   *STEP_METRICS]:
        assert column in table, column
    assert sorted(table["extend.supply_pressure"].unique()) == [3e5, 3.5e5, 4e5, 4.5e5]
    # Fig 8's trend inside the sweep: a higher omega_n rises faster at every supply pressure.
    rise = table.pivot_table(index="extend.supply_pressure", columns="controller.extend.natural_frequency",
                             values="rise_s")
    assert (rise[30.0] < rise[10.0]).all()
    assert (parallel / "plots" / "rise_s_heatmap_pwm_cascade.png").is_file()

    assert main(["sweep", *SIXTEEN, "--workers", "1", "--out", str(serial), "--no-plots"]) == 0
    pd.testing.assert_frame_equal(results(parallel), results(serial))

    stamps = {p.name: p.stat().st_mtime_ns for p in (parallel / "cases").iterdir()}
    capsys.readouterr()
    assert main(["sweep", *SIXTEEN, "--out", str(parallel), "--no-plots"]) == 0
    out = capsys.readouterr()
    assert "16 cases: 0 run now, 16 already finished" in out.out
    assert "validating 0" in out.err
    assert {p.name: p.stat().st_mtime_ns for p in (parallel / "cases").iterdir()} == stamps
    pd.testing.assert_frame_equal(load(parallel), table)


class PlantDependent:
    """Test controller (by import path): refuses, diverges or holds depending on the supply pressure."""

    name = "plant_dependent"

    def reset(self, plant, measurement, reference, hold_preset):  # type: ignore[no-untyped-def]
        self.supply = plant.parameters["extend"].supply_pressure
        self.calls = 0

    def compute(self, time, reference, measurement, duty):  # type: ignore[no-untyped-def]
        self.calls += 1
        if self.calls == 100 and self.supply < 3.2e5:
            raise ParameterError("PlantDependent: refuses supplies below 3.2e5 Pa")
        if self.calls == 100 and self.supply > 4.2e5:
            raise ControllerError("PlantDependent: duty = nan")
        duty[:] = 0.5


def test_failed_cases_are_rows_with_their_message_and_the_study_goes_on(tmp_path: Path) -> None:
    study = Study(targets=["step:end:0.01"], controllers=["test_study:PlantDependent"],
                  grid={"extend.supply_pressure": [3e5, 4e5, 5e5]})
    run = run_study(study, tmp_path, workers=1, plots=False)
    table = run.table.set_index("extend.supply_pressure")
    assert table.loc[3e5, "status"] == "refused"
    assert "refuses supplies below" in table.loc[3e5, "failure"]
    assert table.loc[4e5, "status"] == "ok" and pd.isna(table.loc[4e5, "failure"])
    assert table.loc[5e5, "status"] == "diverged"
    assert "duty = nan" in table.loc[5e5, "failure"]
    assert run.failures == 2 and run.ran == 3


def test_every_key_and_value_is_checked_before_the_first_case(tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    # The last case's value is invalid: nothing runs.
    assert main(["sweep", "step:end:0.01", "--grid", "extend.supply_pressure=4e5,5e4", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "case 2" in err and "supply_pressure" in err
    assert not (tmp_path / "cases").exists()
    for args, message in [
        (["--grid", "extend.suply_pressure=4e5"], "extend.suply_pressure"),
        (["--grid", "controller.extend.natural_frequency=-3"], "natural_frequency"),
        (["--set", "control_period=1.5e-4"], "control_period"),
        (["--random", "extend.supply_pressure=4e5:3e5", "--samples", "3"], "LOW < HIGH"),
        (["--random", "extend.supply_pressure=3e5:4e5"], "samples"),
        (["--controller", "pwm_cascade,nope"], "'nope'"),
        (["--controller", "on_off", "--grid", "controller.extend.natural_frequency=10"], "per-joint settings"),
    ]:
        assert main(["sweep", "step:end:0.01", *args, "--out", str(tmp_path)]) == 2, args
        assert message in capsys.readouterr().err, args
    assert main(["sweep", "step:side:0.01", "--out", str(tmp_path)]) == 2
    assert "START in ['end', 'mid']" in capsys.readouterr().err
    assert main(["sweep", "step:end:0.3", "--out", str(tmp_path)]) == 2
    assert "outside the joint range" in capsys.readouterr().err
    from pneumarm.experiment.run import find_motion

    motion = tmp_path / "far.toml"
    motion.write_text(find_motion("step_25mm").read_text().replace("extend_mm = 125.0", "extend_mm = 925.0"))
    assert main(["sweep", str(motion), "--grid", "extend.supply_pressure=4e5,5e5", "--out", str(tmp_path)]) == 2
    assert "far.toml: step 3 (move): targets.extend_mm = 925.0" in capsys.readouterr().err
    assert not (tmp_path / "cases").exists()


def test_random_draws_are_seeded_latin_hypercube_and_repeats_need_noise() -> None:
    study = Study(targets=["step:end:0.01"], random={"extend.supply_pressure": (3e5, 5e5),
                                                     "controller.extend.natural_frequency": (10.0, 30.0)},
                  samples=8, seed=3)
    cases = expand(study)
    again = expand(study)
    assert [c.key for c in cases] == [c.key for c in again]
    assert len({c.key for c in cases}) == 8
    pressure = np.array([dict(c.parameters)["extend.supply_pressure"] for c in cases])
    omega = np.array([dict(c.parameters)["controller.extend.natural_frequency"] for c in cases])
    # A Latin hypercube puts exactly one draw in each of the 8 strata of each key.
    assert sorted(np.floor((pressure - 3e5) / 2e5 * 8).astype(int)) == list(range(8))
    assert sorted(np.floor((omega - 10.0) / 20.0 * 8).astype(int)) == list(range(8))
    assert [c.key for c in expand(Study(targets=["step:end:0.01"], random={"extend.supply_pressure": (3e5, 5e5)},
                                        samples=8, seed=4))] != [c.key for c in cases]

    numpy_grid = Study(targets=["step:end:0.01"], grid={"extend.supply_pressure": np.array([3e5, 4e5])})
    python_grid = Study(targets=["step:end:0.01"], grid={"extend.supply_pressure": [3e5, 4e5]})
    assert [c.key for c in expand(numpy_grid)] == [c.key for c in expand(python_grid)]

    repeated = expand(Study(targets=["step:end:0.01"], repeat=3, seed=10, set=["sensors.position_noise=1e-5"]))
    assert [c.seed for c in repeated] == [10, 11, 12]
    assert len({c.key for c in repeated}) == 3
    with pytest.raises(ParameterError, match="repeats would be identical"):
        run_study(Study(targets=["step:end:0.01"], repeat=2), "unused-folder", workers=1)
    assert not Path("unused-folder").exists()


def test_monte_carlo_repeats_differ_by_noise_and_plot_distributions(tmp_path: Path) -> None:
    study = Study(targets=["step:end:0.01"], repeat=3, set=["sensors.position_noise=2e-5"],
                  controllers=["pwm_cascade", "on_off"])
    run = run_study(study, tmp_path, workers=1)
    table = run.table
    assert len(table) == 6 and list(table["seed"]) == [0, 1, 2, 0, 1, 2]
    cascade = table[table["controller"] == "pwm_cascade"]
    assert cascade["e_ss_m"].nunique() == 3  # different noise, different results
    assert (tmp_path / "plots" / "e_ss_m_distribution.png").is_file()


def test_a_motion_study_file_gives_one_row_per_move_and_joint_equal_to_run_motion(tmp_path: Path) -> None:
    from pneumarm_controllers import PwmCascadeController

    from pneumarm.experiment.assignments import parse_assignments
    from pneumarm.experiment.run import run_motion
    from pneumarm.model.loader import load_model

    path = tmp_path / "study.toml"
    path.write_text('format = "pneumarm-study"\nversion = 1\ntarget = "step_25mm"\n'
                    'controllers = ["pwm_cascade", "on_off"]\n'
                    '[grid]\n"extend.supply_pressure" = [3.5e5, 4.5e5]\n'
                    '[set]\nsettle_time = 0.2\n')
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--keep-runs", "--workers", "2"]) == 0
    table = load(out)
    model, run, _, _ = parse_assignments(["settle_time=0.2", "extend.supply_pressure=4.5e5"],
                                         load_model("single_axis"))
    from pneumarm.experiment.run import RunSettings

    direct = run_motion("step_25mm", controller=PwmCascadeController(), model=model, settings=RunSettings(**run),
                        progress=None, plots=False)
    moves = direct.summary["moves"]
    rows = table[(table["controller"] == "pwm_cascade") & (table["extend.supply_pressure"] == 4.5e5)]
    assert len(rows) == sum(len(m["joints"]) for m in moves)
    for (_, row), move in zip(rows.iterrows(), moves):
        for key, value in move["joints"]["extend"].items():
            assert row[key] == value or (value is None and pd.isna(row[key])), key
    assert rows["air_consumed_kg"].iloc[0] == direct.summary["air_consumed_total_kg"]
    valve = direct.summary["valves"]["extend"]["valve"]  # the single axis's one valve
    assert valve["switches"] > 0 and rows["valve_switches"].iloc[0] == valve["switches"]
    assert rows["peak_switch_rate_per_s"].iloc[0] == valve["peak_switch_rate_per_s"] > 0
    assert rows["valve_life_h"].iloc[0] == valve["life_h"]
    check = direct.summary["check"]  # `pneumarm run --check`'s verdict, per case
    assert (rows["check_passed"] == check["passed"]).all() and (rows["check_failures"] == len(check["failures"])).all()
    assert len(table) == 4 * len(rows)
    assert table["case_id"].nunique() == 4
    for key in table["case_id"].unique():
        assert (out / "runs" / key / "summary.json").is_file()
    assert (out / "plots" / "worst_error_extend_vs_extend.supply_pressure.png").is_file()


def test_study_files_are_validated_with_file_field_and_allowed_values(tmp_path: Path) -> None:
    def write(text: str) -> Path:
        path = tmp_path / "s.toml"
        path.write_text('format = "pneumarm-study"\nversion = 1\n' + text)
        return path

    for text, message in [
        ('target = "step:mid:0.025"\ngird = {}\n', "s.toml: unknown keys ['gird']"),
        ('targets = []\n', "targets = []"),
        ('target = "step:mid:0.025"\ntargets = ["x"]\n', "exactly one of"),
        ('target = "step:mid:0.025"\n[grid]\n"extend.supply_pressure" = []\n', "must list at least one value"),
        ('target = "step:mid:0.025"\n[random]\n"extend.supply_pressure" = [1]\n', "must be [LOW, HIGH]"),
        ('target = "step:mid:0.025"\nrepeat = 0\n', "repeat = 0"),
        ('target = "step:mid:0.025"\ncontrollers = [1]\n', "controllers = [1]"),
    ]:
        with pytest.raises(StudyFileError, match="s.toml") as error:
            load_study(write(text))
        assert message in str(error.value), text
    path = tmp_path / "v.toml"
    path.write_text('format = "pneumarm-study"\nversion = 2\ntarget = "step:mid:0.025"\n')
    with pytest.raises(StudyFileError, match="version = 2: must be 1"):
        load_study(path)


def test_a_study_file_with_an_unknown_key_names_the_file_and_the_case(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "typo.toml"
    path.write_text('format = "pneumarm-study"\nversion = 1\ntarget = "step:mid:0.025"\n'
                    '[grid]\n"extend.suply_pressure" = [3e5]\n')
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "typo.toml: case 1" in err and "'extend.suply_pressure'" in err
    assert main(["sweep", str(path), "--grid", "timestep=1e-4", "--out", str(tmp_path / "out")]) == 2
    assert "cannot be added to it" in capsys.readouterr().err


def test_shipped_studies_are_valid() -> None:
    from pneumarm.model.loader import models_root
    from pneumarm.study.execute import validate
    from pneumarm.study.studyfile import find_study

    files = sorted(models_root().glob("*/studies/*.toml"))
    assert {p.stem for p in files} >= {"fig8", "pick_and_place_payload"}
    assert find_study("fig8") == models_root() / "single_axis" / "studies" / "fig8.toml"
    assert find_study("step_25mm") is None  # a motion, not a study
    for path in files:
        cases = expand(load_study(path))
        assert len(cases) > 1
        validate(cases[0])
        validate(cases[-1])


def test_a_python_motion_is_a_target() -> None:
    from pneumarm.motion.script import Motion, MoveStep

    motion = Motion(model="single_axis", steps=(MoveStep(duration=0.5, targets={"extend": 0.05}),), source="mine")
    target = parse_target(motion)
    assert target.kind == "motion" and target.model == "single_axis" and target.runnable is motion
    other = parse_target(Motion(model="single_axis", steps=(MoveStep(duration=0.5, targets={"extend": 0.06}),)))
    assert target.fingerprint != other.fingerprint


def _sweep_process(out: Path, target: str = "step:end:0.01", *extra: str) -> subprocess.Popen[str]:
    command = [sys.executable, "-c", "import sys; from pneumarm.cli import main; sys.exit(main())", "sweep",
               target, "--grid", "extend.supply_pressure=3e5,3.5e5,4e5,4.5e5,5e5,5.5e5",
               "--set", "settle_time=20", "--workers", "2", "--out", str(out), "--no-plots", *extra]
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _wait_for_cases(out: Path, count: int, process: subprocess.Popen[str]) -> int:
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and process.poll() is None:
        done = len(list((out / "cases").glob("*.parquet"))) if (out / "cases").is_dir() else 0
        if done >= count:
            return done
        time.sleep(0.02)
    raise AssertionError(f"the study ended or stalled before {count} cases: {process.communicate()}")


@pytest.mark.parametrize("signal_number", [signal.SIGKILL, signal.SIGINT, signal.SIGTERM],
                         ids=["SIGKILL", "SIGINT", "SIGTERM"])
def test_a_study_killed_half_way_completes_on_rerun_with_every_case_once(tmp_path: Path, signal_number: int) -> None:
    out = tmp_path / "study"
    process = _sweep_process(out)
    _wait_for_cases(out, 2, process)
    os.killpg(process.pid, signal_number)  # the whole command, workers included, as a terminal would
    _, err = process.communicate(timeout=60)
    finished = {p.stem for p in (out / "cases").glob("*.parquet")}
    assert 2 <= len(finished) < 6, "the kill came too late to test resuming"
    if signal_number != signal.SIGKILL:  # Ctrl-C; systemd or a batch scheduler stopping the whole group
        assert process.returncode == 128 + signal_number, err
        assert "finished cases are kept" in err
        assert set(pd.read_parquet(out / "results.parquet")["case_id"]) == finished
        assert not list((out / "cases").glob(".*")), "a temporary file was left behind"
    else:
        assert process.returncode == -signal.SIGKILL
    assert set(load(out)["case_id"]) == finished  # the table of a killed study: its finished cases
    rerun = _sweep_process(out)
    stdout, err = rerun.communicate(timeout=300)
    assert rerun.returncode == 0, err
    # A commit cut short by SIGKILL leaves only a temporary file, which the rerun removes.
    assert not list((out / "cases").glob(".*")) and not list(out.glob(".*"))
    assert f"6 cases: {6 - len(finished)} run now, {len(finished)} already finished" in stdout
    table = pd.read_parquet(out / "results.parquet")
    assert len(table) == 6 and table["case_id"].is_unique
    assert sorted(table["extend.supply_pressure"]) == [3e5, 3.5e5, 4e5, 4.5e5, 5e5, 5.5e5]
    assert set(table["status"]) == {"ok"}
    assert json.loads((out / "study.json").read_text())["cases"] == list(table["case_id"])


def _alive(pid: int) -> bool:
    """Whether process ``pid`` still runs (a zombie has ended)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError):
        return False


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="reads the worker processes from /proc")
def test_sigterm_to_the_sweep_alone_ends_its_workers_and_kept_runs_finish_on_rerun(tmp_path: Path) -> None:
    """As docker stop does: only the parent is told; it ends the workers, whose cases run again."""
    out = tmp_path / "study"
    process = _sweep_process(out, "step_25mm", "--keep-runs")
    _wait_for_cases(out, 1, process)
    workers = [int(pid) for task in Path(f"/proc/{process.pid}/task").iterdir()
               for pid in (task / "children").read_text().split()]
    assert workers, "no worker processes found"
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 143, err
    assert "finished cases are kept" in err
    deadline = time.monotonic() + 10
    while any(_alive(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(pid) for pid in workers), "a worker outlived the sweep"
    finished = {p.stem for p in (out / "cases").glob("*.parquet")}
    assert 1 <= len(finished) < 6, "the signal came too late to test resuming"
    # A case cut short leaves its run folder unfinished (a temporary file, no summary): the
    # rerun replaces it instead of refusing the case.
    assert any(not (folder / "summary.json").is_file() for folder in (out / "runs").iterdir()
               if folder.name not in finished), "no case was cut short"
    rerun = _sweep_process(out, "step_25mm", "--keep-runs")
    stdout, err = rerun.communicate(timeout=600)
    assert rerun.returncode == 0, err
    assert f"6 cases: {6 - len(finished)} run now, {len(finished)} already finished, 0 not ok" in stdout
    table = pd.read_parquet(out / "results.parquet")
    assert set(table["status"]) == {"ok"} and table["case_id"].nunique() == 6
    for key in set(table["case_id"]):
        assert json.loads((out / "runs" / key / "summary.json").read_text())["status"] == "ok"
        assert not list((out / "runs" / key).glob(".pneumarm*"))


def test_sweep_out_that_is_a_file_or_not_writable_is_refused_before_any_case(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sweep = ["sweep", "step:end:0.01", "--grid", "extend.supply_pressure=3e5,4e5", "--no-plots", "--out"]
    a_file = tmp_path / "results.txt"
    a_file.write_text("not a folder\n")
    assert main([*sweep, str(a_file)]) == 2
    assert f"study folder {str(a_file)!r}: exists and is not a folder" in capsys.readouterr().err
    assert main([*sweep, str(a_file / "study")]) == 2  # under a file: cannot be created, even as root
    assert f"cannot be created: {str(a_file)!r} is not a folder" in capsys.readouterr().err
    assert a_file.read_text() == "not a folder\n"
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        try:  # root writes through the permission bits: make it immutable instead, if this file system can
            (locked / "probe").touch()
        except PermissionError:
            pass
        else:
            (locked / "probe").unlink()
            if subprocess.run(["chattr", "+i", str(locked)], capture_output=True).returncode != 0:
                pytest.skip("cannot make a folder unwritable here (root, and no chattr +i)")
        assert main([*sweep, str(locked)]) == 2
        err = capsys.readouterr().err
        assert f"study folder {str(locked)!r}: is not writable" in err and "validating" not in err
        assert list(locked.iterdir()) == []
        assert main([*sweep, str(locked / "study")]) == 2
        assert f"cannot be created: {str(locked)!r} is not writable" in capsys.readouterr().err
    finally:
        subprocess.run(["chattr", "-i", str(locked)], capture_output=True)
        locked.chmod(0o755)


def test_an_unreachable_ray_address_fails_at_once_naming_it(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("ray")
    started = time.monotonic()
    assert main(["sweep", "step:end:0.01", "--grid", "extend.supply_pressure=3e5,4e5", "--backend", "ray",
                 "--address", "127.0.0.1:1", "--out", str(tmp_path / "study"), "--no-plots"]) == 2
    assert time.monotonic() - started < 30.0
    err = capsys.readouterr().err
    assert "address = '127.0.0.1:1': no Ray cluster answers there" in err and "Connection refused" in err
    assert not (tmp_path / "study" / "cases").exists()


@pytest.mark.slow
def test_a_ray_address_that_does_not_answer_as_a_cluster_fails_within_30_s(tmp_path: Path) -> None:
    """A port that accepts connections and says nothing: Ray alone would retry for minutes."""
    pytest.importorskip("ray")
    import socket

    listener = socket.create_server(("127.0.0.1", 0))
    port = listener.getsockname()[1]
    try:
        started = time.monotonic()
        # In a process of its own: the hung ray.init stays behind in it, not in this one.
        process = subprocess.run([sys.executable, "-m", "pneumarm.cli", "sweep", "step:end:0.01", "--grid",
                                  "extend.supply_pressure=3e5,4e5", "--backend", "ray", "--address",
                                  f"127.0.0.1:{port}", "--out", str(tmp_path / "study"), "--no-plots"],
                                 capture_output=True, text=True, timeout=120,
                                 env={**os.environ, "RAY_AUTH_MODE": "disabled"})
        elapsed = time.monotonic() - started
    finally:
        listener.close()
    assert process.returncode == 3, process.stderr
    assert f"the Ray cluster at '127.0.0.1:{port}'" in process.stderr and elapsed < 30.0


def test_ray_backend_gives_the_same_table(tmp_path: Path) -> None:
    ray = pytest.importorskip("ray")
    study = Study(targets=["step:end:0.01"], grid={"extend.supply_pressure": [3.5e5, 4.5e5],
                                                   "controller.extend.natural_frequency": [10, 20]})
    local = run_study(study, tmp_path / "local", workers=1, plots=False).table
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        remote = run_study(study, tmp_path / "ray", backend="ray", plots=False).table
    finally:
        ray.shutdown()
    pd.testing.assert_frame_equal(local.drop(columns=["wall_time_s"]), remote.drop(columns=["wall_time_s"]))
    assert len(remote) == 4 and set(remote["status"]) == {"ok"}


class DiesOnce:
    """Test controller: the first process to run it is killed (SIGKILL) mid-run, later ones hold."""

    name = "dies_once"

    def __init__(self, *, marker: str) -> None:
        self.marker = Path(marker)

    def reset(self, plant, measurement, reference, hold_preset):  # type: ignore[no-untyped-def]
        self.calls = 0

    def compute(self, time, reference, measurement, duty):  # type: ignore[no-untyped-def]
        self.calls += 1
        if self.calls == 200 and os.environ.get("PNEUMARM_TEST_PARENT") != str(os.getpid()):
            try:
                self.marker.touch(exist_ok=False)
            except FileExistsError:
                pass
            else:
                os.kill(os.getpid(), signal.SIGKILL)
        duty[:] = 0.5


def test_a_killed_worker_loses_no_finished_case_and_its_case_runs_again(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PNEUMARM_TEST_PARENT", str(os.getpid()))  # validation in this process must not die
    marker = tmp_path / "killed"
    study = Study(targets=["step:end:0.01"], controllers=["test_study:DiesOnce"],
                  controller_options={"marker": str(marker)},
                  grid={"extend.supply_pressure": [3e5, 3.5e5, 4e5, 4.5e5, 5e5]})
    run = run_study(study, tmp_path / "out", workers=2, plots=False)
    assert marker.exists(), "no worker was killed"
    assert len(run.table) == 5 and run.table["case_id"].is_unique
    assert set(run.table["status"]) == {"ok"}


class AlwaysDies:
    """Test controller: every worker process that runs it is killed (SIGKILL) mid-run."""

    name = "always_dies"

    def reset(self, plant, measurement, reference, hold_preset):  # type: ignore[no-untyped-def]
        self.calls = 0

    def compute(self, time, reference, measurement, duty):  # type: ignore[no-untyped-def]
        self.calls += 1
        if self.calls == 200 and os.environ.get("PNEUMARM_TEST_PARENT") != str(os.getpid()):
            os.kill(os.getpid(), signal.SIGKILL)
        duty[:] = 0.5


def test_workers_that_keep_dying_end_the_sweep_with_exit_code_3_not_1(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("PNEUMARM_TEST_PARENT", str(os.getpid()))
    code = main(["sweep", "step:end:0.01", "--controller", "test_study:AlwaysDies", "--grid",
                 "extend.supply_pressure=3e5,4e5", "--workers", "2", "--no-plots", "--out", str(tmp_path)])
    assert code == 3  # 1 means only "--check failed"
    err = capsys.readouterr().err
    assert "run failed" in err and "worker processes died 4 times" in err


def test_workers_are_forked_only_while_no_simulator_is_open_else_come_from_a_fork_server(tmp_path: Path) -> None:
    from pneumarm.control.registry import make_controller
    from pneumarm.model.loader import load_model
    from pneumarm.simulation.simulator import Simulator
    from pneumarm.study.backends import _can_fork

    study = Study(targets=["step:end:0.01"], grid={"extend.supply_pressure": [3.5e5, 4.5e5]})
    forked = run_study(study, tmp_path / "forked", workers=2, plots=False).table
    assert _can_fork()
    with Simulator(load_model("single_axis"), make_controller("pwm_cascade")):
        assert not _can_fork()  # a forked worker would inherit this process's installed callbacks
        served = run_study(study, tmp_path / "served", workers=2, plots=False).table
    assert _can_fork()
    pd.testing.assert_frame_equal(forked.drop(columns=["wall_time_s"]), served.drop(columns=["wall_time_s"]))


def test_progress_bar_on_a_terminal_and_lines_otherwise() -> None:
    import io

    from pneumarm.study.progress import Progress

    lines = io.StringIO()
    plain = Progress(3, skipped=1, stream=lines, bar=False)
    assert plain.eta() is None
    plain.update("ok", "case a")
    plain.update("diverged", "case b")
    text = lines.getvalue().splitlines()
    assert text[0].startswith("[2/3] ok") and "case a" in text[0] and "0 failed" in text[0]
    assert text[1].startswith("[3/3] diverged") and "1 failed" in text[1] and "ETA 0 s" in text[1]
    terminal = io.StringIO()
    bar = Progress(2, stream=terminal, bar=True)
    bar.update("ok", "x")
    bar.update("ok", "y")
    assert terminal.getvalue().count("\r") == 2 and terminal.getvalue().endswith("\n")
    assert "[" + "#" * 30 + "] 2/2 cases, 0 failed" in terminal.getvalue()
