"""Control studies at scale: sweeps and Monte Carlo over any parameter and controller.

A :class:`Study` names targets (motions or single-axis step protocols), controllers, and the
``--set`` keys to sweep (grid, random draws, repeats with different sensor-noise seeds);
:func:`run_study` runs its cases in parallel (a local process pool, or Ray), resumably, into
one tidy table ``DIR/results.parquet`` that :func:`load` reads as a pandas DataFrame.
``pneumarm sweep`` is the same from the command line; study files are documented in
``docs/study-format.md``.

Example:
    >>> from pneumarm import study
    >>> s = study.Study(targets=["step:mid:0.025"],
    ...                 grid={"controller.extend.natural_frequency": [10, 15, 20, 30]})
    >>> run = study.run_study(s, "runs/omega")          # doctest: +SKIP
    >>> study.load("runs/omega").groupby("controller.extend.natural_frequency")["rise_s"].mean()  # doctest: +SKIP
"""

from pneumarm.study.runner import StudyRun, run_study
from pneumarm.study.spec import Case, Study, expand
from pneumarm.study.store import load
from pneumarm.study.studyfile import StudyFileError, is_study_file, load_study
from pneumarm.study.target import Target, parse_target

__all__ = ["Case", "Study", "StudyFileError", "StudyRun", "Target", "expand", "is_study_file", "load",
           "load_study", "parse_target", "run_study"]
