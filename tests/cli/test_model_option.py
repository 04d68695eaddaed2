"""CLI habits: -q/-v before or after the subcommand; --model on run, view and sweep; model folders of one's own."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from pneumarm.cli import build_parser, main
from pneumarm.model.loader import models_root
from pneumarm.simulation.progress import configure_logging

SUBCOMMAND_ARGS = {"demo": [], "run": ["step_25mm"], "view": ["step_25mm"], "list": [], "reproduce": [],
                   "sweep": ["step:mid:0.025", "--out", "x"], "replay": ["runs/x"],
                   "compare": ["runs/x", "--out", "y"],
                   "identify": ["runs/x", "--fit", "extend.dead_volume", "--out", "y"]}


@pytest.fixture(autouse=True)
def _default_logging():
    yield
    configure_logging(0)


def copy_model(tmp_path: Path, name: str = "single_axis", as_name: str = "my_axis") -> Path:
    folder = tmp_path / as_name
    shutil.copytree(models_root() / name, folder)
    return folder


def renamed_joint_model(tmp_path: Path) -> Path:
    """A copy of the single axis whose joint is called ``slide`` (no ``extend``)."""
    folder = copy_model(tmp_path, as_name="slide_axis")
    for name in ("single_axis.xml", "pneumatics.toml"):
        path = folder / name
        path.write_text(path.read_text().replace("extend", "slide"))
    return folder


def test_the_table_covers_every_subcommand() -> None:
    commands = next(a for a in build_parser()._actions if a.dest == "command").choices
    assert set(commands) == set(SUBCOMMAND_ARGS)


@pytest.mark.parametrize("command", sorted(SUBCOMMAND_ARGS))
@pytest.mark.parametrize(("flags", "verbosity"), [([], 0), (["-q"], -1), (["--quiet"], -1), (["-v"], 1),
                                                  (["--verbose"], 1)])
def test_quiet_and_verbose_count_before_and_after_the_subcommand(command: str, flags: list[str],
                                                                 verbosity: int) -> None:
    parser = build_parser()
    rest = SUBCOMMAND_ARGS[command]
    before = parser.parse_args([*flags, command, *rest])
    after = parser.parse_args([command, *rest, *flags])
    assert before.verbosity == after.verbosity == verbosity
    assert "verbosity_after_command" not in vars(after)  # merged, nothing left over for the commands


def test_the_same_flag_on_both_sides_is_fine_and_opposite_ones_are_refused(capsys: pytest.CaptureFixture[str]
                                                                          ) -> None:
    parser = build_parser()
    assert parser.parse_args(["-q", "demo", "--quiet"]).verbosity == -1
    for argv in (["-q", "demo", "-v"], ["-v", "run", "step_25mm", "-q"], ["demo", "-q", "-v"]):
        with pytest.raises(SystemExit) as stop:
            parser.parse_args(argv)
        assert stop.value.code == 2
        assert "-q/--quiet" in capsys.readouterr().err


def test_quiet_after_the_subcommand_silences_the_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "step_25mm", "--out", str(tmp_path / "q"), "--set", "settle_time=0", "-q"]) == 0
    captured = capsys.readouterr()
    assert "worst |error|" in captured.out
    assert captured.err == ""


def test_quiet_silences_the_progress_of_a_sweep(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["sweep", "step:mid:0.01", "--set", "settle_time=0", "--workers", "1", "--no-plots"]
    assert main([*argv, "--out", str(tmp_path / "loud")]) == 0
    assert "[1/1] ok" in capsys.readouterr().err
    assert main([*argv, "--out", str(tmp_path / "quiet"), "-q"]) == 0
    captured = capsys.readouterr()
    assert captured.err == "" and "1 cases: 1 run now" in captured.out


def test_run_model_runs_a_motion_on_another_model_with_its_joints(tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert main(["run", "step_25mm", "--model", "mm2_arm", "--out", str(out), "--set", "settle_time=0", "-q"]) == 0
    assert "running step_25mm on mm2_arm" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["model"] == "mm2_arm" and summary["status"] == "ok"
    assert [list(m["joints"]) for m in summary["moves"]] == [["extend"]] * 3


def test_run_model_refuses_a_model_without_the_motions_joint(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert main(["run", "step_lift", "--model", "single_axis", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("pneumarm: error: --model single_axis: ") and "targets.lift_mm: unknown joint" in err
    assert "Traceback" not in err and not (out / "summary.json").exists()
    slide = renamed_joint_model(tmp_path)
    assert main(["run", "step_25mm", "--model", str(slide), "--out", str(out)]) == 2
    assert "targets.extend_mm: unknown joint; valid target keys: slide, slide_mm" in capsys.readouterr().err


def test_view_has_the_model_option() -> None:
    args = build_parser().parse_args(["view", "step_25mm", "--model", "mm2_arm"])
    assert args.model == "mm2_arm"


@pytest.mark.parametrize("model", ["nothere", "."])
def test_an_unknown_model_is_a_clean_error(tmp_path: Path, capsys: pytest.CaptureFixture[str], model: str,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["run", "step_25mm", "--model", model, "--out", "run"]) == 2
    err = capsys.readouterr().err
    assert f"model = {model!r}" in err and "Traceback" not in err


def test_a_broken_mjcf_is_exit_2_naming_file_line_and_element(tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    folder = copy_model(tmp_path)
    mjcf = folder / "single_axis.xml"
    lines = mjcf.read_text().splitlines()
    number = next(n for n, line in enumerate(lines, start=1) if 'name="barrel"' in line)
    lines[number - 1] = lines[number - 1].replace('size="', 'size="-1 ', 1)
    mjcf.write_text("\n".join(lines) + "\n")
    assert main(["run", str(folder / "motions" / "step_25mm.toml"), "--out", str(tmp_path / "run")]) == 2
    assert capsys.readouterr().err == (f"pneumarm: error: {mjcf}: line {number}: <geom name='barrel'>: MuJoCo: "
                                       "size 0 must be positive in geom\n")


def test_sweep_model_runs_every_target_on_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import pandas as pd

    folder = copy_model(tmp_path)
    argv = ["sweep", "step:mid:0.01", "--set", "settle_time=0", "--workers", "1", "--no-plots", "-q"]
    assert main([*argv, "--out", str(tmp_path / "own")]) == 0
    assert main([*argv, "--model", str(folder), "--out", str(tmp_path / "copy")]) == 0
    own, copy = (pd.read_parquet(tmp_path / name / "results.parquet") for name in ("own", "copy"))
    assert list(own["model"]) == ["single_axis"] and list(copy["model"]) == [str(folder.resolve())]
    assert list(own["status"]) == list(copy["status"]) == ["ok"]
    assert own["case_id"][0] != copy["case_id"][0]  # another model: another case
    definition = json.loads((tmp_path / "copy" / "study.json").read_text())["study"]
    assert definition["model"] == str(folder.resolve())


def test_sweep_model_same_as_the_targets_keeps_their_case_keys(tmp_path: Path) -> None:
    import pandas as pd

    argv = ["sweep", "step:mid:0.01", "--set", "settle_time=0", "--workers", "1", "--no-plots", "-q"]
    assert main([*argv, "--out", str(tmp_path / "own")]) == 0
    assert main([*argv, "--model", "single_axis", "--out", str(tmp_path / "named")]) == 0
    own, named = (pd.read_parquet(tmp_path / name / "results.parquet") for name in ("own", "named"))
    assert list(own["case_id"]) == list(named["case_id"])


def test_sweep_model_refuses_a_step_protocol_on_a_model_without_extend(tmp_path: Path,
                                                                       capsys: pytest.CaptureFixture[str]) -> None:
    slide = renamed_joint_model(tmp_path)
    assert main(["sweep", "step:mid:0.01", "--model", str(slide), "--workers", "1", "--out",
                 str(tmp_path / "s")]) == 2
    assert "a step protocol steps the pneumatic joint 'extend'" in capsys.readouterr().err


def test_sweep_model_refuses_a_motion_without_its_joints(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sweep", "step_lift", "--model", "single_axis", "--workers", "1", "--out", str(tmp_path / "s")]) == 2
    assert "step_lift.toml: step 1 (move): targets.lift_mm: unknown joint" in capsys.readouterr().err


def _study(path: Path, model: str | None) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text('format = "pneumarm-study"\nversion = 1\n' + (f'model = "{model}"\n' if model else "")
                    + 'targets = ["step:mid:0.01"]\n[set]\nsettle_time = 0\n')
    return path


def test_sweep_model_with_a_study_file(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                       monkeypatch: pytest.MonkeyPatch) -> None:
    import pandas as pd

    monkeypatch.chdir(tmp_path)
    copy_model(tmp_path)
    argv = ["--workers", "1", "--no-plots", "-q"]
    plain = _study(tmp_path / "studies" / "plain.toml", None)
    assert main(["sweep", str(plain), "--model", "my_axis", "--out", "a", *argv]) == 0  # the file names no model
    assert list(pd.read_parquet("a/results.parquet")["model"]) == [str((tmp_path / "my_axis").resolve())]
    named = _study(tmp_path / "studies" / "named.toml", "../my_axis")  # relative to the study file
    assert main(["sweep", str(named), "--out", "b", *argv]) == 0
    assert list(pd.read_parquet("b/results.parquet")["model"]) == [str((tmp_path / "my_axis").resolve())]
    assert main(["sweep", str(named), "--model", "my_axis", "--out", "c", *argv]) == 0  # the same model: fine
    capsys.readouterr()
    assert main(["sweep", str(named), "--model", "single_axis", "--out", "d", *argv]) == 2
    assert capsys.readouterr().err == ("pneumarm: error: named.toml: the study file says model = '../my_axis'; "
                                       "--model single_axis names another: drop --model, or edit (or copy) the "
                                       "study file\n")
    assert not (tmp_path / "d").exists()
