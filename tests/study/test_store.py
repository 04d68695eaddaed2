"""The table a study builds at its end from the rows it committed equals the one read back from the case files."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
from test_warm_worker import SHORT

from pneumarm.study import Study, run_study
from pneumarm.study.store import StudyFolder


def read_back(folder: Path) -> pd.DataFrame:
    """The table as a fresh process builds it: from every case file."""
    store = StudyFolder(folder)
    return store.table(store.keys())


def test_a_table_with_failed_cases_equals_the_one_read_from_the_files(tmp_path: Path) -> None:
    study = Study(targets=["step:end:0.01"], controllers=["test_study:PlantDependent"],
                  grid={"extend.supply_pressure": [3e5, 4e5, 5e5]})
    run = run_study(study, tmp_path, workers=1, plots=False)
    assert sorted(run.table["status"]) == ["diverged", "ok", "refused"]  # rows of different columns
    pd.testing.assert_frame_equal(run.table, read_back(tmp_path))


def test_a_resumed_motion_study_table_equals_the_one_read_from_the_files(tmp_path: Path) -> None:
    motion = tmp_path / "short.toml"
    motion.write_text(SHORT)
    first = Study(targets=[str(motion)], grid={"extend.supply_pressure": [4.5e5]})
    both = Study(targets=[str(motion)], grid={"extend.supply_pressure": [4.5e5, 3.5e5]})
    run_study(first, tmp_path / "study", workers=1, plots=False)
    run = run_study(both, tmp_path / "study", workers=1, plots=False)  # one case from its file, one just run
    assert run.skipped == 1 and run.ran == 1 and len(run.table) > 2
    pd.testing.assert_frame_equal(run.table, read_back(tmp_path / "study"))
