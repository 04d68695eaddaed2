"""docs/own-model.md: its walk-through, run command by command as written, does what it says."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from pneumarm.model.loader import load_model, models_root

DOC = Path(__file__).resolve().parents[1] / "docs" / "own-model.md"
_BLOCK = re.compile(r"(?:<!-- (?P<how>edit|file): (?P<edit>\S+) -->\n)?```(?P<lang>\w+)\n(?P<body>.*?)```", re.S)


def walk_through() -> list[tuple[str, str, str]]:
    """The doc's code blocks in order: (language, file an edit applies to or "", text).

    A block marked ``<!-- file: PATH -->`` is a new file: its path is given as ``+PATH``.
    """
    return [(m["lang"], ("+" if m["how"] == "file" else "") + (m["edit"] or ""), m["body"])
            for m in _BLOCK.finditer(DOC.read_text())]


def _apply_edit(path: Path, lines: str) -> None:
    """Replace the line of each ``key = value`` shown with the shown line (the key is there once)."""
    text = path.read_text()
    for line in lines.splitlines():
        key = line.split("=")[0].strip()
        pattern = re.compile(rf"^{re.escape(key)}\s*=.*$", re.M)
        assert len(pattern.findall(text)) == 1, (path, key)
        text = pattern.sub(line, text)
    path.write_text(text)


def _run(command: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    if command.startswith("pneumarm "):  # the installed script, or this interpreter's package
        command = f"{sys.executable} -m pneumarm " + command.removeprefix("pneumarm ")
    return subprocess.run(["bash", "-c", command], cwd=cwd, capture_output=True, text=True, timeout=600)


def test_the_walk_through_runs_as_written(tmp_path: Path) -> None:
    (tmp_path / "models").symlink_to(models_root())  # a source checkout's models/
    blocks = walk_through()
    commands = 0
    for lang, edit, body in blocks:
        if lang == "bash":
            for command in (c.strip() for c in body.splitlines()):
                if command and not command.startswith("#"):
                    done = _run(command, tmp_path)
                    assert done.returncode == 0, (command, done.stderr[-2000:])
                    commands += 1
        elif edit.startswith("+"):
            (tmp_path / edit[1:]).parent.mkdir(parents=True)
            (tmp_path / edit[1:]).write_text(body)
        elif edit:
            _apply_edit(tmp_path / edit, body)
    assert commands == 5
    copy = (tmp_path / "my_axis").resolve()
    params = load_model(copy).parameters["extend"]
    assert (params.supply_pressure, params.valve.fill_area) == (450.0e3, 3.0e-6)  # type: ignore[attr-defined]
    for run in ("my_axis", "my_axis_extend"):
        summary = json.loads((tmp_path / "runs" / run / "summary.json").read_text())
        assert (summary["model"], summary["status"]) == (str(copy), "ok"), run
    variant = (tmp_path / "my_strong_axis").resolve()
    summary = json.loads((tmp_path / "runs" / "my_strong_axis" / "summary.json").read_text())
    assert (summary["model"], summary["status"]) == (str(variant), "ok")
    strong, shipped = load_model(variant).parameters["extend"], load_model("single_axis").parameters["extend"]
    assert strong.supply_pressure == 500.0e3
    assert strong.valve == shipped.valve and strong.dead_volume == shipped.dead_volume  # the base's
    import pandas as pd

    table = pd.read_parquet(tmp_path / "runs" / "my_axis_sweep" / "results.parquet")
    assert list(table["model"]) == [str(copy)] * 2 and list(table["status"]) == ["ok"] * 2


def test_the_error_shown_is_the_one_a_geom_of_size_minus_1_gives(tmp_path: Path) -> None:
    (shown,) = [body.strip() for lang, _, body in walk_through() if lang == "text"]
    (tmp_path / "models").symlink_to(models_root())
    assert _run("cp -r models/single_axis my_axis", tmp_path).returncode == 0
    mjcf = tmp_path / "my_axis" / "single_axis.xml"
    mjcf.write_text(re.sub(r'(name="barrel"[^>]*?size=")', r"\g<1>-1 ", mjcf.read_text(), count=1))
    done = _run("pneumarm run my_axis/motions/step_25mm.toml --out runs/broken", tmp_path)
    assert done.returncode == 2
    assert done.stderr.strip() == shown.replace("my_axis/", f"{mjcf.parent.resolve()}/", 1)


@pytest.mark.parametrize("name", ["models/README.md"])
def test_the_models_readme_points_to_the_walk_through(name: str) -> None:
    assert "docs/own-model.md" in (DOC.parents[1] / name).read_text()
