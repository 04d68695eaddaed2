"""Command-line conventions: help on every option, --version, -q/-v, progress reaching 100 %."""

from __future__ import annotations

import argparse
import io
import logging
import re
from importlib import metadata
from pathlib import Path

import pytest

from pneumarm.cli import build_parser, main
from pneumarm.simulation.progress import LOGGER, ProgressReport, configure_logging


def _parsers(parser: argparse.ArgumentParser, name: str = "pneumarm"
             ) -> list[tuple[str, argparse.ArgumentParser]]:
    found = [(name, parser)]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub in action.choices.items():
                found += _parsers(sub, f"{name} {sub_name}")
    return found


def test_every_option_of_every_subcommand_has_help() -> None:
    missing = [f"{name}: {action.option_strings or action.dest}"
               for name, parser in _parsers(build_parser()) for action in parser._actions
               if not isinstance(action, (argparse._HelpAction, argparse._SubParsersAction))
               and not (action.help and action.help.strip())]
    assert len(_parsers(build_parser())) >= 8  # the walk reaches the subcommands
    assert missing == []


def test_version_prints_the_installed_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.strip() == f"pneumarm {metadata.version('pneumarm')}"


def test_reproduce_default_folder_is_the_readmes() -> None:
    readme = (Path(__file__).parents[2] / "README.md").read_text()
    documented = re.search(r"pneumarm reproduce --out (\S+)", readme)
    assert documented is not None
    assert build_parser().parse_args(["reproduce"]).out == documented.group(1)


def test_quiet_silences_progress_and_verbose_enables_debug(tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    try:
        assert main(["-q", "run", "step_25mm", "--out", str(tmp_path / "q"), "--set", "settle_time=0"]) == 0
        captured = capsys.readouterr()
        assert "worst |error|" in captured.out  # results still on stdout
        assert captured.err == ""  # no progress, no file list
        assert main(["run", "step_25mm", "--out", str(tmp_path / "n"), "--set", "settle_time=0"]) == 0
        assert "expected output:" in capsys.readouterr().err
        configure_logging(1)
        assert LOGGER.isEnabledFor(logging.DEBUG)
        configure_logging(0)
        assert LOGGER.isEnabledFor(logging.INFO) and not LOGGER.isEnabledFor(logging.DEBUG)
        assert sum(h.__class__.__name__ == "_CurrentStderr" for h in LOGGER.handlers) == 1
    finally:
        configure_logging(0)


def test_verbose_tells_the_model_the_changes_and_the_loop(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    try:
        assert main(["-v", "run", "step_25mm", "--out", str(tmp_path / "v"), "--set", "settle_time=0",
                     "--set", "extend.dead_volume=2.1e-5"]) == 0
        err = capsys.readouterr().err
        assert re.search(r"debug \[model.loader\]: model single_axis: compiled .*single_axis.xml", err)
        assert "debug [experiment.assignments]: --set extend.dead_volume = 2.1e-05 (was 2e-05)" in err
        assert "debug [simulation.native_loop]: closed loop: compiled (controller 'pwm_cascade')" in err
        assert main(["run", "step_25mm", "--out", str(tmp_path / "n"), "--set", "settle_time=0"]) == 0
        assert "debug" not in capsys.readouterr().err
    finally:
        configure_logging(0)


def test_progress_off_a_terminal_is_plain_lines_reaching_100_percent(monkeypatch: pytest.MonkeyPatch) -> None:
    stream = io.StringIO()  # not a terminal
    monkeypatch.setattr("sys.stderr", stream)
    configure_logging(0)
    report = ProgressReport(logging.getLogger("pneumarm.test"))
    for k in range(0, 95, 3):
        report(k / 10.0, 10.0)
    report.finish(10.0, 10.0)
    lines = stream.getvalue().splitlines()
    assert "\r" not in stream.getvalue()
    assert [int(line.split("%")[0]) for line in lines] == list(range(0, 101, 10))
    assert lines[-1].strip() == "100 %: 10.00 / 10.00 s simulated"


def test_progress_on_a_terminal_is_a_bar_ending_full(monkeypatch: pytest.MonkeyPatch) -> None:
    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    stream = Terminal()
    monkeypatch.setattr("sys.stderr", stream)
    configure_logging(0)
    report = ProgressReport(logging.getLogger("pneumarm.test"))
    report(2.5, 10.0)
    report.finish(10.0, 10.0)
    text = stream.getvalue()
    assert text.startswith("\r  [#######......") and text.endswith(f"[{'#' * 30}]  10.00 / 10.00 s simulated\n")


def test_reproduce_progress_is_logged(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
                                      tmp_path: Path) -> None:
    def fake(out: str, progress: object = print) -> list[object]:
        progress(f"case 1 of 1 -> {out}")  # type: ignore[operator]
        return []

    monkeypatch.setattr("pneumarm.experiment.reproduce.reproduce", fake)
    try:
        assert main(["reproduce", "--out", str(tmp_path)]) == 0
        captured = capsys.readouterr()
        assert captured.err == f"case 1 of 1 -> {tmp_path}\n" and captured.out == ""
        assert main(["-q", "reproduce", "--out", str(tmp_path)]) == 0
        assert capsys.readouterr() == ("", "")
    finally:
        configure_logging(0)


def test_output_into_a_closed_pipe_stops_quietly() -> None:
    # `pneumarm list --parameters mm2_arm | head -1`: the reader closes the pipe after one line.
    import subprocess
    import sys

    reader = subprocess.Popen(["head", "-c", "1"], stdin=subprocess.PIPE, stdout=subprocess.DEVNULL)
    writer = subprocess.run([sys.executable, "-m", "pneumarm", "list", "--parameters", "mm2_arm", "--json"],
                            stdout=reader.stdin, stderr=subprocess.PIPE, text=True, timeout=120)
    assert reader.stdin is not None
    reader.stdin.close()
    reader.wait(timeout=30)
    assert "Traceback" not in writer.stderr and "BrokenPipe" not in writer.stderr, writer.stderr
    assert writer.returncode in (0, 141)
