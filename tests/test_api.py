"""The public API: every name in __all__ imports; the core does not import the viewer or plots."""

from __future__ import annotations

import subprocess
import sys

import pneumarm


def test_every_public_name_exists() -> None:
    for name in pneumarm.__all__:
        assert getattr(pneumarm, name) is not None, name
    assert sorted(pneumarm.__all__) == sorted(set(pneumarm.__all__))


def test_core_runs_without_viewer_or_plotting() -> None:
    code = ("import sys, pneumarm; from pneumarm_controllers import PwmCascadeController; "
            "pneumarm.run_step(PwmCascadeController(), 'mid', 0.01, duration=0.2); "
            "bad = [m for m in ('meshcat', 'matplotlib', 'pneumarm.adapters.viewer', 'yourdfpy') if m in sys.modules]; "
            "print(bad); sys.exit(1 if bad else 0)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr


def test_study_and_registry_public_names_exist() -> None:
    import pneumarm.control.registry as registry
    import pneumarm.study as study

    for module in (study, registry):
        for name in module.__all__:
            assert getattr(module, name) is not None, (module.__name__, name)
