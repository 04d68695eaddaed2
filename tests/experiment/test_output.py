"""Run folders: nothing lost (prepared first, locked, atomic, no silent reuse), streamed time
series equal to in-memory ones, divergence reported with partial results, clean errors."""

from __future__ import annotations

import errno
import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from pneumarm import load_run
from pneumarm.cli import main
from pneumarm.errors import ParameterError, SimulationError
from pneumarm.experiment.run import run_motion
from pneumarm.simulation.recording import CHUNK_ROWS, Recording, TimeseriesWriter
from pneumarm.simulation.runfolder import RunFolder
from pneumarm.simulation.simulator import MAX_CONTROL_PERIODS, Simulator

MOTION_HEADER = 'format = "pneumarm-motion"\nversion = 1\nmodel = "single_axis"\n'


def write_motion(folder: Path, steps: str, name: str = "motion.toml") -> Path:
    path = folder / name
    path.write_text(MOTION_HEADER + textwrap.dedent(steps))
    return path


SHORT_MOTION = """
[[step]]
kind = "move"
duration_s = 0.6
targets = { extend_mm = 110 }
"""


@pytest.fixture
def no_simulation(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail the test if a simulation starts (errors must come before it)."""
    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("the simulation started")

    monkeypatch.setattr(Simulator, "__init__", refuse)


@pytest.fixture
def no_model_load(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail the test if the model is loaded (the output folder is checked before, being quicker)."""
    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("the model was loaded")

    monkeypatch.setattr("pneumarm.model.loader.load_model", refuse)


# --- the output folder is checked before the simulation -----------------------------------------
def test_output_under_a_file_fails_before_loading_the_model(tmp_path: Path, no_model_load: None,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    assert main(["run", "step_25mm", "--out", str(blocker / "run")]) == 2
    err = capsys.readouterr().err
    assert str(blocker / "run") in err and "cannot be created" in err
    assert main(["run", "step_25mm", "--out", str(blocker)]) == 2
    assert "exists and is not a folder" in capsys.readouterr().err


def test_a_refused_run_leaves_no_output_folder_behind(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "new" / "run"
    assert main(["run", "step_25mm", "--out", str(out), "--set", "extend.dead_volume=-1"]) == 2
    assert "dead_volume" in capsys.readouterr().err
    assert not (tmp_path / "new").exists()  # neither the folder nor the parent the check made
    existing = tmp_path / "mine"
    existing.mkdir()
    assert main(["run", "step_25mm", "--out", str(existing), "--set", "extend.dead_volume=-1"]) == 2
    assert existing.is_dir()  # a folder the user made stays


def test_a_run_refused_by_the_simulator_leaves_no_output_folder_behind(tmp_path: Path,
                                                                       capsys: pytest.CaptureFixture[str]) -> None:
    # The pre-flight stiffness check runs when the simulator is built, after the folder is open.
    out = tmp_path / "new" / "run"
    assert main(["run", "step_25mm", "--out", str(out), "--set", "extend.dead_volume=1e-8"]) == 2
    assert "largest stable timestep" in capsys.readouterr().err
    assert not (tmp_path / "new").exists()
    existing = tmp_path / "mine"
    existing.mkdir()
    assert main(["run", "step_25mm", "--out", str(existing), "--set", "extend.dead_volume=1e-8"]) == 2
    assert existing.is_dir() and not any(existing.iterdir())  # the user's folder stays, with no lock left


def test_used_folder_is_refused_and_overwrite_removes_only_run_files(tmp_path: Path, no_simulation: None,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    out.mkdir()
    for name in ("summary.json", "positions.png", "timeseries.npz", "my_notes.txt", "end.png"):
        (out / name).write_text("{}" if name == "summary.json" else "x")
    (out / "summary.json").write_text(json.dumps({"files": ["end.png", "../outside.txt", "summary.json"]}))
    (tmp_path / "outside.txt").write_text("keep")
    assert main(["run", "step_25mm", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(out) in err and "holds an earlier run" in err and "--overwrite" in err
    assert (out / "positions.png").exists()
    # Bad input with --overwrite is refused before the earlier run is removed.
    assert main(["run", "step_25mm", "--out", str(out), "--overwrite", "--set", "nonsense=1"]) == 2
    assert "--set 'nonsense'" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["end.png", "my_notes.txt", "positions.png", "summary.json",
                                                     "timeseries.npz"]
    folder = RunFolder.open(out, overwrite=True)
    try:
        # The earlier run's files (fixed names, the old NPZ, what its summary lists) are gone;
        # a foreign file and anything outside the folder stay.
        assert sorted(p.name for p in out.iterdir()) == [".pneumarm.lock", "my_notes.txt"]
        assert (tmp_path / "outside.txt").exists()
    finally:
        folder.close()
    assert sorted(p.name for p in out.iterdir()) == ["my_notes.txt"]


def test_rerun_with_overwrite_replaces_the_earlier_run(tmp_path: Path) -> None:
    run_motion("step_25mm", tmp_path, progress=None)
    assert (tmp_path / "positions.png").exists()
    with pytest.raises(ParameterError, match="holds an earlier run"):
        run_motion("step_25mm", tmp_path, progress=None)
    result = run_motion(write_motion(tmp_path.parent, SHORT_MOTION, f"{tmp_path.name}.toml"), tmp_path,
                        progress=None, plots=False, overwrite=True)
    # No PNG of the earlier run is left beside the new summary.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json", "timeseries.parquet"]
    assert result.summary["files"] == ["timeseries.parquet", "summary.json"]
    assert load_run(tmp_path).recording.size == 600  # the 0.6 s motion at 1 ms


HOLD_LOCK = """
import sys, time
from pneumarm.simulation.runfolder import RunFolder
folder = RunFolder.open(sys.argv[1])
print("locked", flush=True)
sys.stdin.readline()
folder.close()
"""


def test_a_second_run_into_a_locked_folder_is_refused_naming_the_other_process(
        tmp_path: Path, no_model_load: None, capsys: pytest.CaptureFixture[str]) -> None:
    holder = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, str(tmp_path)], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        assert main(["run", "step_25mm", "--out", str(tmp_path)]) == 2
        err = capsys.readouterr().err
        assert str(tmp_path) in err and f"in use by another pneumarm run (pid {holder.pid})" in err
    finally:
        holder.communicate("\n", timeout=30)
    assert holder.returncode == 0
    with RunFolder.open(tmp_path):  # free again once the other run has ended
        pass
    assert list(tmp_path.iterdir()) == []


def test_a_full_disk_leaves_no_truncated_file_and_a_clean_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    original = TimeseriesWriter.write
    chunks = 0

    def fill_up(self: TimeseriesWriter, *args: np.ndarray) -> None:
        nonlocal chunks
        chunks += 1
        if chunks > 1:
            raise OSError(errno.ENOSPC, "No space left on device")
        original(self, *args)

    monkeypatch.setattr(TimeseriesWriter, "write", fill_up)
    monkeypatch.setattr("pneumarm.simulation.recording.CHUNK_ROWS", 1000)
    assert main(["run", "step_25mm", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "No space left on device" in err and str(tmp_path / ".pneumarm-tmp.timeseries.parquet") in err
    assert chunks == 2
    assert list(tmp_path.iterdir()) == []  # no partial file under any name, no lock left


# --- streaming ------------------------------------------------------------------------------------
def test_streamed_run_equals_the_in_memory_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("pneumarm.simulation.recording.CHUNK_ROWS", 1000)  # many row groups
    memory = run_motion("step_25mm", None, progress=None)
    streamed = run_motion("step_25mm", tmp_path, progress=None, plots=False)
    for key in ("moves", "air_consumed_kg", "valve_switches", "valves", "simulated_time_s", "status", "samples"):
        assert streamed.summary[key] == memory.summary[key], key
    saved = load_run(tmp_path).recording
    assert saved.path == tmp_path / "timeseries.parquet" and saved.size == memory.recording.size == 10500
    np.testing.assert_array_equal(saved.times, memory.recording.times)
    np.testing.assert_array_equal(saved.data, memory.recording.data)
    np.testing.assert_array_equal(saved.qpos, memory.recording.qpos)
    np.testing.assert_array_equal(saved.signal("pressure", "extend"), memory.recording.signal("pressure", "extend"))
    np.testing.assert_array_equal(saved.signal_at("air_mass", -1), memory.recording.signal_at("air_mass", -1))
    thin_file, thin_memory = saved.thinned(777), memory.recording.thinned(777)
    assert thin_file.size == thin_memory.size <= 777
    np.testing.assert_array_equal(thin_file.data, thin_memory.data)
    np.testing.assert_array_equal(thin_file.times, memory.recording.times[:: -(-10500 // 777)])


def test_windowed_columns_read_the_same_values(tmp_path: Path) -> None:
    run_motion("step_25mm", tmp_path, progress=None, plots=False)
    rec = load_run(tmp_path).recording
    view, full = rec.windowed(), rec.signal("position", "extend")
    column = view.signal("position", "extend")
    mask = (rec.times > 2.0) & (rec.times < 3.5)
    np.testing.assert_array_equal(column[mask], full[mask])
    np.testing.assert_array_equal(column[np.zeros(rec.size, dtype=bool)], full[:0])
    assert column[-1] == full[-1] and column[17] == full[17]
    np.testing.assert_array_equal(column[100:200:3], full[100:200:3])
    np.testing.assert_array_equal(np.asarray(column), full)


def test_record_period_thins_the_recording(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "step_25mm", "--out", str(tmp_path), "--record-period", "0.01"]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["samples"] == 1050 and summary["record_period_s"] == pytest.approx(0.01)
    assert summary["simulated_time_s"] == pytest.approx(10.5, abs=2e-3)
    times = load_run(tmp_path).recording.times
    np.testing.assert_allclose(np.diff(times), 0.01, atol=1e-9)
    assert "expected output: 1,050 samples" in capsys.readouterr().err
    assert main(["run", "step_25mm", "--out", str(tmp_path / "b"), "--record-period", "0.0015"]) == 2
    err = capsys.readouterr().err
    assert "record_period = 0.0015 s" in err and "integer multiple (>= 1) of control_period = 0.001 s" in err


def test_in_memory_recordings_too_large_are_refused(single_axis: object) -> None:
    from pneumarm_controllers import PwmCascadeController

    with Simulator(single_axis, PwmCascadeController()) as sim:
        with pytest.raises(ParameterError, match=r"needs \d+\.\d GiB, more than 2 GiB.*record_to"):
            sim.run(1e6)  # 1e9 samples would be 30 GiB in memory
        with pytest.raises(ParameterError, match=re.escape(f"must be <= 1e+06 s ({MAX_CONTROL_PERIODS:.0e} control")):
            sim.run(2e6)


# --- divergence -----------------------------------------------------------------------------------
def poison_after(monkeypatch: pytest.MonkeyPatch, t_poison: float, cwd: Path) -> None:
    """Make MuJoCo diverge for real: a NaN velocity from the first physics step at ``t_poison`` [s] on.

    MuJoCo's control callback writes it inside ``mj_step``, so it acts in the compiled closed loop
    as in the Python loop; each simulator installs the callback while it is open. The state, not a
    force, is poisoned: the integrator carries the NaN into qpos and the next step's position check
    (``mj_checkPos``) raises BADQPOS and resets the data, alike in every supported MuJoCo (a NaN
    force is not: MuJoCo 4.1's solver keeps its warm start; ``tests/simulation/test_health.py``).
    """
    import mujoco

    monkeypatch.chdir(cwd)  # MuJoCo would write its warning to MUJOCO_LOG.TXT in the current folder
    opened, closed = Simulator.__init__, Simulator.close

    def poison(model: mujoco.MjModel, data: mujoco.MjData) -> None:
        if data.time >= t_poison:
            data.qvel[0] = np.nan

    def init(self: Simulator, *args: object, **kwargs: object) -> None:
        opened(self, *args, **kwargs)  # type: ignore[arg-type]
        mujoco.set_mjcb_control(poison)

    def close(self: Simulator) -> None:
        mujoco.set_mjcb_control(None)
        closed(self)

    monkeypatch.setattr(Simulator, "__init__", init)
    monkeypatch.setattr(Simulator, "close", close)


def test_diverged_run_writes_partial_results_then_raises(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                         tmp_path_factory: pytest.TempPathFactory) -> None:
    poison_after(monkeypatch, 2.001 - 1e-7, tmp_path_factory.mktemp("cwd"))  # the period from 2.001 s fails
    expected = rf"health check 'MuJoCo warning' failed .*BADQPOS.*; partial results in {tmp_path}$"
    with pytest.raises(SimulationError, match=expected):
        run_motion("step_25mm", tmp_path, progress=None)
    saved = load_run(tmp_path)
    assert saved.status == "diverged" and "BADQPOS" in saved.summary["failure"]
    assert saved.recording.status == "diverged" and saved.recording.failure == saved.summary["failure"]
    assert saved.summary["samples"] == saved.recording.size == 2001  # the samples before the failed step
    assert np.isfinite(saved.recording.data).all()
    assert saved.recording.times[-1] == pytest.approx(2.0, abs=1e-9)
    assert sorted(saved.summary["files"]) == sorted(p.name for p in tmp_path.iterdir())


def test_diverged_run_in_memory_carries_its_result(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    poison_after(monkeypatch, 1.001 - 1e-7, tmp_path)
    with pytest.raises(SimulationError, match="BADQPOS") as caught:
        run_motion("step_25mm", None, progress=None)
    result = caught.value.result  # type: ignore[attr-defined]
    assert result.recording.status == "diverged" and result.recording.size == 1001
    assert result.summary["status"] == "diverged"


def test_cli_exits_3_on_divergence(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    """A parameter set that really diverges: a 10 mg carriage makes the first steps blow up."""
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "run"
    assert main(["run", "step_25mm", "--out", str(out), "--set", "scene.carriage.mass=1e-5"]) == 3
    captured = capsys.readouterr()
    assert "[DIVERGED: partial results]" in captured.out
    assert "pneumarm: diverged: health check 'MuJoCo warning' failed" in captured.err
    assert "mjWARN_BADQACC" in captured.err and f"partial results in {out}" in captured.err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "diverged" and "BADQACC" in summary["failure"]
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


# --- clean errors ---------------------------------------------------------------------------------
def test_non_utf8_motion_file_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "latin1.toml"
    path.write_bytes((MOTION_HEADER + 'description = "Bewegung f\u00fcr den Arm"\n').encode("latin-1"))
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    assert f"{path}: not a UTF-8 text file" in capsys.readouterr().err
    from pneumarm.model.loader import load_model
    from pneumarm.motion.script import MotionError

    with pytest.raises(MotionError, match="not a UTF-8 text file"):
        run_motion(path, None, model=load_model("single_axis"), progress=None)


@pytest.mark.parametrize("duration", ["1e300", "2e6"])
def test_absurd_durations_are_refused_with_the_maximum(tmp_path: Path, duration: str, no_simulation: None,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    path = write_motion(tmp_path, f"""
        [[step]]
        kind = "hold"
        duration_s = {duration}
        """)
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    assert f"duration = {float(duration)!r} s: must be <= 1e+06 s (1e+09 control periods of 0.001 s)" in \
        capsys.readouterr().err
    assert not (tmp_path / "out").exists()  # refused before anything is written
    assert main(["run", "step_25mm", "--out", str(tmp_path / "out"), "--set", f"settle_time={duration}"]) == 2
    assert "must be <= 1e+06 s" in capsys.readouterr().err


def test_a_step_shorter_than_the_control_period_is_refused(tmp_path: Path, no_simulation: None,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    path = write_motion(tmp_path, SHORT_MOTION + """
        [[step]]
        kind = "move"
        duration_ms = 0.5
        targets = { extend_mm = 111 }
        """)
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    assert f"{path}: step 2 (move): duration = 0.0005 s: must be >= the control period (0.001 s)" in \
        capsys.readouterr().err


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("recorded")
    run_motion(write_motion(out.parent, SHORT_MOTION, "recorded.toml"), out, progress=None, plots=False)
    return out


def copy_run(run_dir: Path, target: Path) -> Path:
    target.mkdir()
    for path in run_dir.iterdir():
        (target / path.name).write_bytes(path.read_bytes())
    return target


def test_replay_of_a_truncated_time_series_is_refused(recorded_run: Path, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    run = copy_run(recorded_run, tmp_path / "run")
    series = run / "timeseries.parquet"
    series.write_bytes(series.read_bytes()[: series.stat().st_size // 2])
    assert main(["replay", str(run)]) == 2
    err = capsys.readouterr().err
    assert f"{series}: not a readable Parquet time series (truncated or damaged?)" in err


@pytest.mark.parametrize(("content", "message"), [
    ("{not json", "not valid JSON"),
    ("[1, 2]", "not a pneumarm run summary"),
    ('{"format": "pneumarm-run", "version": 1, "model": "single_axis"}', "version = 1"),
    ('{"format": "pneumarm-run", "version": 2, "model": 3, "joints": [], "status": "ok"}', "model = 3"),
    ('{"format": "pneumarm-run", "version": 2, "model": "single_axis", "joints": ["extend"], "status": "odd"}',
     "status = 'odd': must be one of"),
])
def test_replay_of_an_invalid_summary_is_refused(recorded_run: Path, tmp_path: Path, content: str, message: str,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    run = copy_run(recorded_run, tmp_path / "run")
    (run / "summary.json").write_text(content)
    assert main(["replay", str(run)]) == 2
    err = capsys.readouterr().err
    assert f"{run / 'summary.json'}: " in err and message in err


def test_foreign_parquet_is_refused(tmp_path: Path) -> None:
    import pandas as pd

    pd.DataFrame({"time": [0.0, 1.0]}).to_parquet(tmp_path / "x.parquet")
    with pytest.raises(ParameterError, match="not a pneumarm time series"):
        Recording.open(tmp_path / "x.parquet")


def test_html_to_an_unwritable_path_is_refused_before_the_replay(recorded_run: Path, tmp_path: Path,
                                                                 monkeypatch: pytest.MonkeyPatch,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    replay_module = sys.modules["pneumarm.adapters.viewer.replay"]

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("the replay was built")

    monkeypatch.setattr(replay_module, "replay", refuse)
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    for target in (blocker / "replay.html", tmp_path):
        assert main(["replay", str(recorded_run), "--html", str(target)]) == 2
        err = capsys.readouterr().err
        assert f"html_path = {str(target)!r}: cannot be written" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


def test_chunk_size_is_the_row_group_size(tmp_path: Path) -> None:
    import pyarrow.parquet as pq
    from pneumarm_controllers import PwmCascadeController

    from pneumarm.model.loader import load_model

    with Simulator(load_model("single_axis"), PwmCascadeController()) as sim:
        rec = sim.run((CHUNK_ROWS + 10) * 1e-3, record_to=tmp_path / "x.parquet")
    assert rec.path == tmp_path / "x.parquet" and rec.size == CHUNK_ROWS + 10
    meta = pq.ParquetFile(rec.path).metadata
    assert [meta.row_group(i).num_rows for i in range(meta.num_row_groups)] == [CHUNK_ROWS, 10]


def test_expected_output_size_is_close_to_the_size_written(tmp_path: Path) -> None:
    from pneumarm.experiment.run import expected_output_bytes

    result = run_motion("step_25mm", tmp_path, progress=None, plots=False, csv=True)
    expected = expected_output_bytes(result.summary["samples"], 1, result.model.model.nq, csv=True)
    for name, size in expected.items():
        written = (tmp_path / name).stat().st_size
        assert 0.5 < size / written < 2.0, (name, size, written)


def test_two_cli_runs_into_one_folder_the_second_refuses(tmp_path: Path) -> None:
    import signal
    import time

    command = [sys.executable, "-m", "pneumarm.cli", "run", "step_25mm", "--out", str(tmp_path)]
    first = subprocess.Popen(command + ["--set", "settle_time=600"], stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT)
    try:
        deadline, output = time.monotonic() + 120, b""
        while b"running" not in output and time.monotonic() < deadline:
            output += first.stdout.readline()
        second = subprocess.run(command, capture_output=True, text=True, timeout=300)
        assert second.returncode == 2, second.stderr
        assert f"output folder {str(tmp_path)!r}: in use by another pneumarm run (pid {first.pid})" in second.stderr
        first.send_signal(signal.SIGINT)
        first.communicate(timeout=120)
    finally:
        first.kill()
        first.wait()
    assert first.returncode == 130
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "interrupted" and load_run(tmp_path).recording.size == summary["samples"] > 0


def test_a_killed_runs_leftovers_count_as_an_earlier_run(tmp_path: Path) -> None:
    (tmp_path / ".pneumarm-tmp.plots").mkdir()
    (tmp_path / ".pneumarm-tmp.plots" / "positions.png").write_text("x")
    (tmp_path / ".pneumarm-tmp.timeseries.parquet").write_text("half a file")
    (tmp_path / ".pneumarm.lock").write_text("12345\n")  # the kernel released its lock when it died
    with pytest.raises(ParameterError, match=r"holds an earlier run \(\.pneumarm-tmp\.plots, \.pneumarm-tmp\.time"):
        RunFolder.open(tmp_path)
    with RunFolder.open(tmp_path, overwrite=True):
        assert (tmp_path / ".pneumarm.lock").read_text() == f"{os.getpid()}\n"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("fps", [30.0, 7.3, 2000.0])
def test_replay_reads_only_the_shown_samples_and_shows_the_same_frames(recorded_run: Path, fps: float) -> None:
    from pneumarm.adapters.viewer import animation_frame_indices
    from pneumarm.adapters.viewer import load_run as load_replay

    full, shown = load_replay(recorded_run), load_replay(recorded_run, fps=fps)
    frames_full, frames_shown = animation_frame_indices(full.time, fps), animation_frame_indices(shown.time, fps)
    assert len(shown.time) <= len(frames_full) + 1
    if fps < 1000.0:  # below the recording's rate: fewer samples are read
        assert len(shown.time) < len(full.time)
    np.testing.assert_array_equal(shown.time[frames_shown], full.time[frames_full])
    np.testing.assert_array_equal(shown.qpos[frames_shown], full.qpos[frames_full])
    for joint in full.joints:
        np.testing.assert_array_equal(shown.pressure[joint][frames_shown], full.pressure[joint][frames_full])
        np.testing.assert_array_equal(shown.command[joint][frames_shown], full.command[joint][frames_full])
