"""Running a study: validate every case, skip the finished ones, run the rest, build the table.

``run_study(study, "runs/sweep")`` is what ``pneumarm sweep`` does. Every pending case is
validated (keys, values, controller options, periods) before the first one runs. Each finished
case is committed on its own (:mod:`pneumarm.study.store`), so rerunning the same study skips
what is done and finishes the rest; a case that diverges or is refused is a row with its status
and message, and the study goes on.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, TextIO

from pneumarm.errors import ParameterError
from pneumarm.study.backends import make_backend
from pneumarm.study.execute import base_model, prepare, validate, validate_target
from pneumarm.study.progress import Progress
from pneumarm.study.spec import Case, Study, expand
from pneumarm.study.store import StudyFolder

__all__ = ["StudyRun", "run_study"]


class StudyRun:
    """What a call of :func:`run_study` did.

    Attributes:
        table: The study's results (pandas DataFrame, the contents of ``results.parquet``).
        cases: Cases in the study.
        skipped: Cases already finished before this call.
        ran: Cases run by this call.
        failures: Cases of the study whose status is not ``ok``.
        folder: The study folder.
    """

    def __init__(self, table: Any, cases: int, skipped: int, ran: int, failures: int, folder: Path) -> None:
        self.table = table
        self.cases = cases
        self.skipped = skipped
        self.ran = ran
        self.failures = failures
        self.folder = folder


def _definition(study: Study) -> dict[str, Any]:
    return {"description": study.description,
            "targets": [t if isinstance(t, str) else repr(t) for t in study.targets],
            "controllers": list(study.controllers), "grid": {k: list(v) for k, v in study.grid.items()},
            "random": {k: list(v) for k, v in study.random.items()}, "samples": study.samples,
            "seed": study.seed, "repeat": study.repeat, "set": list(study.set),
            **({"params": _params_record(study)} if study.params else {}),
            "controller_options": dict(study.controller_options),
            **({"model": str(study.model)} if study.model is not None else {})}


def _params_record(study: Study) -> list[dict[str, Any]]:
    """Each parameter file and the assignments it gave (the cases' keys hold them too)."""
    from pneumarm.study.spec import params_assignments

    return [{"file": str(path), "set": items} for path, items in params_assignments(study)]


def _check_params(study: Study, cases: list[Case]) -> None:
    """The parameter files against every model and controller the cases use (errors name the file)."""
    if not study.params:
        return
    from pneumarm.experiment.parameter_file import fragment_assignments
    from pneumarm.study.spec import params_path

    files: list[str | Path] = [params_path(p, study.base) for p in study.params]
    for model, controller in sorted({(c.target.model, c.controller) for c in cases}):
        fragment_assignments(files, base_model(model), controller)


def _check_repeats(study: Study, cases: list[Case]) -> None:
    if study.repeat == 1:
        return
    for case in cases:
        if case.repeat == 0 and not prepare(case).settings.sensors.noisy:
            raise ParameterError(f"Study.repeat = {study.repeat}: case {case.number} has no sensor noise, so its "
                                 "repeats would be identical; set sensors.position_noise (or velocity_/pressure_noise)")


def run_study(study: Study, out: str | Path, *, workers: int | None = None, backend: str = "local",
              address: str | None = None, overwrite: bool = False, keep_runs: bool = False, plots: bool = True,
              stream: TextIO | None = None, bar: bool | None = None) -> StudyRun:
    """Run ``study`` into folder ``out`` (resuming whatever an earlier call finished there).

    Args:
        study: The study.
        out: Study folder (created).
        workers: Parallel cases (default: every core; local backend) or CPUs of a local Ray.
        backend: ``"local"`` (process pool) or ``"ray"``.
        address: Ray cluster address (ray backend only; None or ``"local"``: a local instance).
        overwrite: Delete the folder's earlier study results first and run every case.
        keep_runs: Keep each case's run folder under ``out/runs/<case key>/``.
        plots: Write ``out/plots/`` at the end.
        stream: Where progress goes (default stderr).
        bar: Force the progress bar on or off (default: on a terminal).

    Raises:
        ParameterError: for any invalid key, value, target or controller, an output folder that
            is a file or not writable, or a Ray address nobody answers at (before any case runs).
        KeyboardInterrupt: on Ctrl-C, after writing the table of the cases finished so far.
    """
    stream = stream or sys.stderr
    folder = StudyFolder(out)
    folder.check()  # a file or an unwritable folder is refused before anything else
    runner = make_backend(backend, workers, address)
    cases = expand(study)
    if overwrite:
        folder.clear()
    folder.remove_partial_files()
    finished = folder.finished()
    pending = [c for c in cases if c.key not in finished]
    try:
        return _run(study, runner, cases, pending, folder, keep_runs, plots, stream, bar)
    finally:
        runner.close()


def _run(study: Study, runner: Any, cases: list[Case], pending: list[Case], folder: StudyFolder, keep_runs: bool,
         plots: bool, stream: TextIO, bar: bool | None) -> StudyRun:
    stream.write(f"study: {len(cases)} cases, {len(cases) - len(pending)} already finished in {folder.root}; "
                 f"validating {len(pending)}\n")
    for target in {c.target.fingerprint: c.target for c in pending}.values():
        validate_target(target)
    _check_params(study, pending)
    validated: set[str] = set()
    for case in pending:
        # A repeat differs from its first run only by the seed the study drew (valid by
        # construction), which nothing checked here depends on: validated once.
        same = repr((case.target.fingerprint, case.controller, case.controller_options,
                     case.assignments[:-1] if case.seed is not None else case.assignments))
        if same not in validated:
            validate(case)
            validated.add(same)
    _check_repeats(study, pending)
    if len(pending) > 1:
        # Local workers are forked now, from this process with the models loaded and validated.
        runner.start(sorted({c.target.model for c in pending}), plots=plots)
    keys = [c.key for c in cases]
    folder.write_definition(_definition(study), keys)
    progress = Progress(len(cases), skipped=len(cases) - len(pending), stream=stream, bar=bar)

    def on_result(case: Case, rows: list[dict[str, Any]]) -> None:
        folder.commit(case.key, rows)
        status = str(rows[0]["status"])
        swept = " ".join(f"{k}={v}" for k, v in case.parameters)
        progress.update(status, f"{case.target.label} {case.controller} {swept}".strip())

    ran_before = progress.done
    try:
        runner.run(pending, str(folder.runs) if keep_runs else None, on_result)
    finally:
        progress.close()
        table = folder.consolidate(keys)
    # A rerun that ran nothing keeps the plots it finds (they show the same table).
    if plots and len(table) and (pending or not folder.plots.is_dir()):
        from pneumarm.study.plots import plot_study

        plot_study(table, study, folder.plots, map_function=runner.map)
    total_failures = int((table.drop_duplicates("case_id")["status"] != "ok").sum()) if len(table) else 0
    return StudyRun(table=table, cases=len(cases), skipped=ran_before, ran=progress.done - ran_before,
                    failures=total_failures, folder=folder.root)
