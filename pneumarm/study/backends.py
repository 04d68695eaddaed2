"""Where cases run: a local process pool (default) or Ray tasks on a local or remote cluster.

Both hand every finished case's rows back to the calling process, which commits them, so the
study folder need only exist where the study was started (``--keep-runs`` folders are written
by whichever machine ran the case).

Local workers are forked from the calling process once it has validated the cases (so they
start with pneumarm imported, the models loaded and the compiled kernels run, at no cost).
MuJoCo's actuator callbacks are process-global: a fork is taken only while no simulator is
open in the caller (none installed), and each worker installs its own when its first simulator
opens. Where forking is not available or not safe (not Linux; a simulator open in the caller),
workers come from a ``forkserver`` that loads and warms up the same (:mod:`._preload`).
Workers ignore SIGINT: Ctrl-C reaches the parent, which stops them; an interrupted case is
never a result. SIGTERM and SIGHUP, which the parent turns into the same interrupt
(:mod:`pneumarm.simulation.interrupts`), end a worker at once (their default action): sent to
the whole process group (systemd, a batch scheduler, a closed terminal), the workers end
without writing anything and the parent commits what had finished; sent to the parent alone
(``docker stop``), the parent ends them.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from pneumarm.errors import ParameterError, PneumarmError
from pneumarm.simulation.interrupts import held
from pneumarm.study.execute import run_case, warm_up
from pneumarm.study.spec import Case

__all__ = ["BACKENDS", "LocalBackend", "RayBackend", "default_workers", "make_backend"]

BACKENDS = ("local", "ray")
OnResult = Callable[[Case, list[dict[str, Any]]], None]
_PRELOAD = ["pneumarm.study.execute", "pneumarm.simulation.simulator", "pneumarm.experiment.run",
            "pneumarm.experiment.scenarios", "pneumarm.cli", "pneumarm.study._preload"]


def default_workers() -> int:
    """Cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _init_worker() -> None:
    # A forked worker inherits the parent's handlers, which would turn SIGTERM into an
    # interrupt and let the worker write its half-run case: it simply ends instead.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for number in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(number, signal.SIG_DFL)


def _nothing() -> None:
    """A task that makes the pool start its workers."""


def _prepare_plotting() -> None:
    """Import matplotlib (non-interactive) ahead of the plots, in a worker that has run out of cases."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot  # noqa: F401


def _can_fork() -> bool:
    """Whether forking this process gives clean workers: Linux, one thread, no MuJoCo callback installed."""
    # A fork copies only the calling thread: another thread's held locks would stay held.
    if (sys.platform != "linux" or "fork" not in multiprocessing.get_all_start_methods()
            or threading.active_count() > 1):
        return False
    import mujoco

    return all(get() is None for get in (mujoco.get_mjcb_act_dyn, mujoco.get_mjcb_act_gain,
                                         mujoco.get_mjcb_act_bias, mujoco.get_mjcb_control))


class LocalBackend:
    """Cases on a pool of ``workers`` processes (1: in this process, one after the other).

    One pool serves a whole study (:meth:`start` to :meth:`close`): running the cases and
    drawing the plots. A worker that dies (killed, out of memory) breaks the pool: the cases it
    had not finished are run again on a new pool, at most ``restarts`` times.

    Args:
        workers: Processes (default: every core).
        restarts: New pools after workers died, at most.
        start_method: ``"fork"``, ``"forkserver"`` or None: fork when :func:`_can_fork` says
            it is safe at the time the pool starts, else a fork server.
    """

    def __init__(self, workers: int | None = None, restarts: int = 3, start_method: str | None = None) -> None:
        workers = default_workers() if workers is None else workers
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ParameterError(f"workers = {workers!r}: must be an integer >= 1")
        self.workers = workers
        self.restarts = restarts
        self.start_method = start_method
        self.prepare_plots = False
        self._pool: ProcessPoolExecutor | None = None

    def _new_pool(self) -> ProcessPoolExecutor:
        method = self.start_method or ("fork" if _can_fork() else "forkserver")
        context = multiprocessing.get_context(method)
        if method == "forkserver":
            context.set_forkserver_preload(_PRELOAD)
        pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=context, initializer=_init_worker)
        pool.submit(_nothing)  # start the workers now (they are forked when the first task comes)
        return pool

    def start(self, models: Sequence[str] = (), plots: bool = False) -> None:
        """Start the worker pool (with more than one worker).

        Args:
            models: Models the cases run on: loaded and run for two control periods here first,
                so that forked workers start with the compiled kernels ready (a fork server
                warms up the single axis itself).
            plots: The workers will draw plots: each imports matplotlib once it has no case left.
        """
        self.prepare_plots = plots
        if self.workers > 1 and self._pool is None:
            if (self.start_method or ("fork" if _can_fork() else "forkserver")) == "fork":
                if plots:  # the workers' plots need it: imported once, before the fork
                    import pandas  # noqa: F401
                # Without plots only this process writes tables: it imports pandas and pyarrow
                # while the workers run their first cases, off the study's serial part.
                for model in models:
                    try:
                        warm_up(model)
                    except PneumarmError:  # only a head start: a case that cannot run says so itself
                        pass
            self._pool = self._new_pool()

    def close(self) -> None:
        """Shut the pool down (idempotent)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def _abort(self) -> None:
        if self._pool is not None:
            # Already on the way out: a second Ctrl-C or SIGTERM must not leave workers running.
            with held(received=[]):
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
                if self.prepare_plots:  # queued after the cases: taken by workers that have none left
                    for _ in range(self.workers):
                        self._pool.submit(_prepare_plotting)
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
    manager = getattr(pool, "_executor_manager_thread", None)
    if manager is not None:  # it ends once its workers have; then this process may fork again
        manager.join(timeout=5)


CONNECT_TIMEOUT = 10.0
"""Longest wait in [s] for a Ray cluster's address to accept a connection (before any case runs)."""


def _probe(address: str) -> None:
    """Refuse a Ray address at which nothing accepts a TCP connection within :data:`CONNECT_TIMEOUT`."""
    import socket
    from urllib.parse import urlsplit

    where = urlsplit(address if "://" in address else f"tcp://{address}")
    try:
        host, port = where.hostname, where.port
    except ValueError:  # a port that is not a number
        host = port = None
    if not host or port is None:
        raise ParameterError(f"address = {address!r}: must be HOST:PORT, ray://HOST:PORT, 'auto' or 'local'")
    hosts = [host]
    try:  # Ray connects to this machine's address for a loopback one: either will do
        from ray._private.services import resolve_ip_for_localhost

        hosts.append(resolve_ip_for_localhost(host))
    except Exception:  # a private helper of Ray's: only a second chance
        pass
    reasons = []
    for candidate in dict.fromkeys(hosts):
        try:
            socket.create_connection((candidate, port), timeout=CONNECT_TIMEOUT).close()
            return
        except OSError as error:
            reasons.append(f"{candidate}:{port}: {error.strerror or error}")
    raise ParameterError(f"address = {address!r}: no Ray cluster answers there ({'; '.join(reasons)}); start one "
                         "(ray start --head) or omit --address to start a local Ray")


INIT_TIMEOUT = 15.0
"""Longest wait in [s] for ``ray.init`` to join a cluster that accepted the connection."""


def _init_ray(address: str | None, options: dict[str, Any]) -> None:
    """``ray.init``: a local instance here; a cluster's address under :data:`INIT_TIMEOUT`.

    Joining a cluster runs in a thread of its own, as Ray would otherwise retry for minutes
    at an address that accepts connections but does not answer as a Ray cluster.

    Raises:
        PneumarmError: naming the address, if Ray fails or does not connect in time.
    """
    import ray

    where = "a local Ray instance" if address is None else f"the Ray cluster at {address!r}"
    if address is None:
        # Ray replaces the SIGTERM handler (by one that exits): keep the caller's interrupt.
        previous = signal.getsignal(signal.SIGTERM) if threading.current_thread() is threading.main_thread() else None
        try:
            ray.init(address=None, **options)
        except Exception as error:  # Ray's errors have no common base
            raise PneumarmError(f"cannot start {where}: {error}") from None
        finally:
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)
        return
    failure: list[BaseException] = []

    def join() -> None:
        try:
            ray.init(address=address, **options)
        except BaseException as error:  # handed to the caller
            failure.append(error)

    quiet = _Without("SIGTERM handler is not set")  # Ray's warning about the thread: the caller keeps its own
    logger = logging.getLogger("ray._private.worker")
    logger.addFilter(quiet)
    try:
        joiner = threading.Thread(target=join, name="ray-init", daemon=True)
        joiner.start()
        joiner.join(INIT_TIMEOUT)
    finally:
        logger.removeFilter(quiet)
    if joiner.is_alive():
        raise PneumarmError(f"cannot connect to {where}: no answer as a Ray cluster within {INIT_TIMEOUT:g} s "
                            "(is it a Ray cluster's address, of the same Ray version?)")
    if failure:
        raise PneumarmError(f"cannot connect to {where}: {failure[0]}") from None


class _Without(logging.Filter):
    """Drops log records whose message starts with ``prefix``."""

    def __init__(self, prefix: str) -> None:
        super().__init__()
        self.prefix = prefix

    def filter(self, record: logging.LogRecord) -> bool:
        return not record.getMessage().startswith(self.prefix)


def _ray_case(case: Case, runs: str | None) -> tuple[list[dict[str, Any]], str]:
    """The case's rows and the ID of the Ray node that ran it (a Ray worker process stays warm between cases)."""
    import ray

    return run_case(case, runs), ray.get_runtime_context().get_node_id()


class RayBackend:
    """Cases as Ray tasks (one CPU each) on the cluster at ``address``.

    Args:
        address: A running cluster's address (``ray://host:10001``, ``host:6379`` or ``"auto"``),
            or None / ``"local"`` to start a local Ray instance (with ``workers`` CPUs if given).
            If Ray is already initialised in this process, that instance is used.
        workers: CPUs of a local instance started here.

    Raises:
        ParameterError: if Ray is not installed, or nothing answers at ``address`` within
            :data:`CONNECT_TIMEOUT` (Ray itself would keep trying for minutes).
    """

    def __init__(self, address: str | None = None, workers: int | None = None) -> None:
        try:
            import ray  # noqa: F401
        except ImportError:
            raise ParameterError("backend = 'ray': Ray is not installed (pip install 'pneumarm[ray]')") from None
        if address not in (None, "local", "auto"):
            _probe(address)
        self.address = address
        self.workers = workers
        self.nodes: dict[str, int] = {}
        """Cases run by each Ray node (by node ID) in the last :meth:`run`."""

    def start(self, models: Sequence[str] = (), plots: bool = False) -> None:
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
            _init_ray(None if local else self.address, options)
            started = True
        remote = ray.remote(num_cpus=1, max_retries=3)(_ray_case)
        refs: dict[Any, Case] = {}
        self.nodes = {}
        try:
            refs = {remote.remote(case, runs): case for case in cases}
            while refs:
                done, _ = ray.wait(list(refs), num_returns=1)
                for ref in done:
                    case = refs.pop(ref)
                    rows, node = ray.get(ref)
                    self.nodes[node] = self.nodes.get(node, 0) + 1
                    on_result(case, rows)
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
