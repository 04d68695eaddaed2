"""The viewer finds a model folder's files as the loader does: a copied folder draws as is."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from pneumarm.adapters.viewer._models import model_files
from pneumarm.adapters.viewer.scene import ArmScene
from pneumarm.errors import ParameterError
from pneumarm.model.loader import models_root
from pneumarm.model.mjcf import mjcf_path


class _NoVisualizer:
    """Takes every meshcat call and draws nothing (the scene is built, not shown)."""

    def __getitem__(self, _: str) -> _NoVisualizer:
        return self

    def __getattr__(self, _: str) -> object:
        return lambda *args, **kwargs: None


@pytest.mark.parametrize("name", ["single_axis", "mm2_arm"])
def test_a_copied_folder_has_the_files_of_the_shipped_one(tmp_path: Path, name: str) -> None:
    copy = tmp_path / f"my_{name}"
    shutil.copytree(models_root() / name, copy)
    files, shipped = model_files(copy), model_files(name)
    assert files.name == copy.name
    assert (files.urdf.name, files.mjcf and files.mjcf.name) == (shipped.urdf.name, shipped.mjcf and shipped.mjcf.name)
    assert files.mjcf == mjcf_path(copy) and files.pneumatics == copy / "pneumatics.toml"
    scene = ArmScene(_NoVisualizer(), files.urdf, mjcf=files.mjcf)
    assert scene.model is not None and scene.model.nq == ArmScene(_NoVisualizer(), shipped.urdf,
                                                                   mjcf=shipped.mjcf).model.nq


def test_a_model_folder_whose_mjcf_cannot_be_told_is_refused_as_by_the_loader(tmp_path: Path) -> None:
    copy = tmp_path / "my_axis"
    shutil.copytree(models_root() / "single_axis", copy)
    (copy / "other.xml").write_text("<mujoco/>")
    with pytest.raises(ParameterError, match=r"several MJCF files \['other.xml', 'single_axis.xml'\]"):
        model_files(copy)


def test_a_folder_of_urdfs_only_takes_the_urdfs_twin(tmp_path: Path) -> None:
    shutil.copy(models_root() / "single_axis" / "single_axis.urdf", tmp_path / "axis.urdf")
    shutil.copy(models_root() / "single_axis" / "single_axis.xml", tmp_path / "axis.xml")
    (tmp_path / "notes.xml").write_text("<notes/>")
    files = model_files(tmp_path / "axis.urdf")
    assert files.mjcf == tmp_path / "axis.xml" and files.pneumatics is None


def test_a_broken_mjcf_in_the_viewer_is_a_clean_error(tmp_path: Path) -> None:
    copy = tmp_path / "my_axis"
    shutil.copytree(models_root() / "single_axis", copy)
    mjcf = copy / "single_axis.xml"
    mjcf.write_text(mjcf.read_text().replace('type="cylinder" size="', 'type="cylinder" size="-1 ', 1))
    files = model_files(copy)
    with pytest.raises(ParameterError, match=r"single_axis.xml: line \d+: <geom name='\w+'>: MuJoCo: size 0"):
        ArmScene(_NoVisualizer(), files.urdf, mjcf=files.mjcf)


def test_a_variant_draws_with_its_bases_files_and_its_merged_parameters(tmp_path: Path) -> None:
    from pneumarm.adapters.viewer._models import pressure_ranges

    files, base = model_files("mm2_arm_hold"), model_files("mm2_arm")
    assert files.name == "mm2_arm_hold" and files.pneumatics == models_root() / "mm2_arm_hold" / "pneumatics.toml"
    assert (files.urdf, files.mjcf) == (base.urdf, base.mjcf)
    assert files.pneumatics is not None and base.pneumatics is not None
    assert pressure_ranges(files.pneumatics) == pressure_ranges(base.pneumatics)  # the variant sets no pressure
    variant = tmp_path / "my_hold"
    variant.mkdir()
    (variant / "pneumatics.toml").write_text('schema = 1\nbase = "mm2_arm"\n\n[actuators.lift]\n'
                                             "supply_pressure = 450.0e3\n")
    assert model_files(variant).urdf == base.urdf
    assert pressure_ranges(variant / "pneumatics.toml")["lift"] == (101.3e3, 450.0e3)


def test_a_run_of_the_shipped_variant_replays_with_a_lamp_per_spool(tmp_path: Path) -> None:
    from pneumarm.adapters.viewer import decode_static_html, export_html
    from pneumarm.experiment.run import run_motion
    from pneumarm.motion.script import Motion, hold

    motion = Motion(model="mm2_arm_hold", steps=(hold(0.3),))
    run_motion(motion, tmp_path / "run", progress=None, plots=False)
    export_html(tmp_path / "run", tmp_path / "replay.html", fps=10)
    commands = decode_static_html((tmp_path / "replay.html").read_text(encoding="utf-8"))
    paths = {c["path"] for c in commands if c["type"] == "set_object"}
    for joint in ("base_yaw", "lift", "extend", "wrist_roll", "gripper"):
        assert any(path.endswith(f"/valve_{joint}_spool") for path in paths), joint
