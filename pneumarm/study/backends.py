"""Where cases run: a local process pool (default) or Ray tasks on a local or remote cluster.

Both hand every finished case's rows back to the calling process, which commits them, so the
study folder need only exist where the study was started (``--keep-runs`` folders are written
by whichever machine ran the case).

Local workers are started with the ``forkserver`` method: MuJoCo's actuator callbacks are
process-global, and a fresh process installs its own when its first simulator opens (a forked
copy of a busy parent would inherit the parent's state). Workers ignore SIGINT: Ctrl-C reaches
the parent, which stops them; an interrupted case is never a result.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from pneumarm.errors import ParameterError, PneumarmError
from pneumarm.study.execute import run_case
from pneumarm.study.spec import Case

__all__ = ["BACKENDS", "LocalBackend", "RayBackend", "default_workers", "make_backend"]

BACKENDS = ("local", "ray")
OnResult = Callable[[Case, list[dict[str, Any]]], None]
_PRELOAD = ["pneumarm.study.execute", "pneumarm.simulation.simulator", "pneumarm.experiment.run", "pneumarm.experiment.scenarios", "pneumarm.cli",
            "pneumarm.study._preload"]


def default_workers() -> int:
    """Cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _init_worker() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class LocalBackend:
    """Cases on a pool of ``workers`` processes (1: in this process, one after the other).

    One pool serves a whole study (:meth:`start` to :meth:`close`): validating the cases,
    running them and drawing the plots. A worker that dies (killed, out of memory) breaks the
    pool: the cases it had not finished are run again on a new pool, at most ``restarts`` times.
    """

    def __init__(self, workers: int | None = None, restarts: int = 3, start_method: str = "forkserver") -> None:
        workers = default_workers() if workers is None else workers
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ParameterError(f"workers = {workers!r}: must be an integer >= 1")
        self.workers = workers
        self.restarts = restarts
        self.start_method = start_method
        self._pool: ProcessPoolExecutor | None = None

    def _new_pool(self) -> ProcessPoolExecutor:
        context = multiprocessing.get_context(self.start_method)
        if self.start_method == "forkserver":
            context.set_forkserver_preload(_PRELOAD)
        return ProcessPoolExecutor(max_workers=self.workers, mp_context=context, initializer=_init_worker)

    def start(self) -> None:
        """Start the worker pool (with more than one worker); its fork server loads and warms up at once."""
        if self.workers > 1 and self._pool is None:
            if self.start_method == "forkserver":
                from multiprocessing import forkserver

                multiprocessing.get_context("forkserver").set_forkserver_preload(_PRELOAD)
                forkserver.ensure_running()
            self._pool = self._new_pool()

    def close(self) -> None:
        """Shut the pool down (idempotent)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def _abort(self) -> None:
        if self._pool is not None:
            _stop(self._pool)
            self._pool = None

    def map(self, function: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]:
        """``[function(item) for item in items]`` on the pool (in order; the first error is raised)."""
        if self._pool is None or len(items) <= 1:
            return [function(item) for item in items]
        try:
            return list(self._pool.map(function, items))
        except BrokenProcessPool:
            self._abort()
            raise PneumarmError("a worker process died; rerun the study") from None
        except BaseException:
            self._abort()
            raise

    def run(self, cases: Sequence[Case], runs: str | None, on_result: OnResult) -> None:
        """Run ``cases``, calling ``on_result(case, rows)`` here as each one finishes."""
        if self._pool is None or len(cases) <= 1:
            for case in cases:
                on_result(case, run_case(case, runs))
            return
        pending = {case.key: case for case in cases}
        broken = 0
        while pending:
            if self._pool is None:
                self._pool = self._new_pool()
            try:
                futures: dict[Future[list[dict[str, Any]]], Case] = {
                    self._pool.submit(run_case, case, runs): case for case in pending.values()}
                while futures:
                    done, _ = wait(futures, return_when=FIRST_COMPLETED)
                    for future in done:
                        case = futures.pop(future)
                        rows = future.result()
                        on_result(case, rows)
                        del pending[case.key]
            except BrokenProcessPool:
                self._abort()
                broken += 1
                if broken > self.restarts:
                    raise PneumarmError(f"worker processes died {broken} times; {len(pending)} cases not run "
                                        "(the finished ones are kept: rerun to retry)") from None
            except BaseException:  # Ctrl-C, or an error committing a result: stop the workers now
                self._abort()
                raise


def _stop(pool: ProcessPoolExecutor) -> None:
    """Shut ``pool`` down at once: cancel queued cases and end the workers (unfinished ones are lost)."""
    # The executor has no public way to end running workers; its process table is the only handle.
    workers = dict(getattr(pool, "_processes", None) or {})
    pool.shutdown(wait=False, cancel_futures=True)
    for process in workers.values():
        if process.is_alive():
            process.terminate()
    for process in workers.values():
        process.join(timeout=5)


def _ray_case(case: Case, runs: str | None) -> list[dict[str, Any]]:
    return run_case(case, runs)


class RayBackend:
    """Cases as Ray tasks (one CPU each) on the cluster at ``address``.

    Args:
        address: A running cluster's address (``ray://host:10001``, ``host:6379`` or ``"auto"``),
            or None / ``"local"`` to start a local Ray instance (with ``workers`` CPUs if given).
            If Ray is already initialised in this process, that instance is used.
        workers: CPUs of a local instance started here.
    """

    def __init__(self, address: str | None = None, workers: int | None = None) -> None:
        try:
            import ray  # noqa: F401
        except ImportError:
            raise ParameterError("backend = 'ray': Ray is not installed (pip install 'pneumarm[ray]')") from None
        self.address = address
        self.workers = workers

    def start(self) -> None:
        """Nothing to start ahead (Ray starts in :meth:`run`)."""

    def close(self) -> None:
        """Nothing to close (Ray stops at the end of :meth:`run` if it was started there)."""

    def map(self, function: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]:
        """``[function(item) for item in items]`` here (validation and plots stay on this machine)."""
        return [function(item) for item in items]

    def run(self, cases: Sequence[Case], runs: str | None, on_result: OnResult) -> None:
        """Run ``cases`` as Ray tasks, calling ``on_result(case, rows)`` here as each one finishes."""
        import ray

        started = False
        if not ray.is_initialized():  # a cluster the caller connected to is used as it is
            local = self.address in (None, "local")
            options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if local and self.workers is not None:
                options["num_cpus"] = self.workers
            ray.init(address=None if local else self.address, **options)
            started = True
        remote = ray.remote(num_cpus=1, max_retries=3)(_ray_case)
        refs: dict[Any, Case] = {}
        try:
            refs = {remote.remote(case, runs): case for case in cases}
            while refs:
                done, _ = ray.wait(list(refs), num_returns=1)
                for ref in done:
                    case = refs.pop(ref)
                    on_result(case, ray.get(ref))
        finally:
            for ref in refs:
                ray.cancel(ref, force=True)
            if started:
                ray.shutdown()


def make_backend(name: str, workers: int | None = None, address: str | None = None) -> LocalBackend | RayBackend:
    """The backend called ``name`` (:data:`BACKENDS`).

    Raises:
        ParameterError: for an unknown backend, or ``address`` given to the local one.
    """
    if name == "local":
        if address is not None:
            raise ParameterError(f"address = {address!r}: only the ray backend takes an address")
        return LocalBackend(workers)
    if name == "ray":
        return RayBackend(address, workers)
    raise ParameterError(f"backend = {name!r}: must be one of {list(BACKENDS)}")
