"""Packaging: the lower bounds CI tests are the ones declared."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ci_pins_every_dependency_at_its_lower_bound() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    declared = project["dependencies"] + project["optional-dependencies"]["test"]
    bounds = dict(re.fullmatch(r"([A-Za-z0-9_.-]+)>=([0-9.]+)", d).groups() for d in declared)
    pins = dict(line.split("==") for line in (ROOT / ".ci" / "lower-bounds.txt").read_text().splitlines()
                if line and not line.startswith("#"))
    assert pins == bounds


def test_the_readme_test_command_is_the_one_ci_runs() -> None:
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    commands = re.findall(r"```bash\n# .*\n(.*)\n```", readme)
    assert len(commands) >= 2 and "pneumarm demo" in commands[0]
    assert commands[1] in ci.splitlines()


def test_lint_and_types_are_clean() -> None:
    """ruff (style, docstrings) on everything and mypy --strict on the typed modules, as configured."""
    import subprocess
    import sys

    ruff = subprocess.run([sys.executable, "-m", "ruff", "check", "pneumarm", "controllers", "scripts", "tests"],
                          cwd=ROOT, capture_output=True, text=True)
    assert ruff.returncode == 0, ruff.stdout + ruff.stderr
    mypy = subprocess.run([sys.executable, "-m", "mypy"], cwd=ROOT, capture_output=True, text=True)
    assert mypy.returncode == 0, mypy.stdout + mypy.stderr
