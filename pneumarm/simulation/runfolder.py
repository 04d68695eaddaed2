"""Run folders: written so that nothing is lost (:class:`RunFolder`), read back by :func:`load_run`.

The folder's files and their format are defined in ``docs/run-format.md``. Writing a run:

- the folder is created and proven writable before the simulation starts;
- a lock (``fcntl.flock`` on :data:`LOCK_NAME`, holding the writer's pid) makes a second run
  into the same folder refuse, naming the other process;
- a folder that holds an earlier run is refused unless ``overwrite``, which first removes the
  files a run writes (never other files);
- every file is written under a temporary name in the folder and renamed into place when
  complete, so a crash or a full disk never leaves a truncated file under its final name;
  ``summary.json`` comes last and lists every file of the run.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pneumarm.errors import ParameterError
from pneumarm.simulation.recording import STATUSES, Recording

__all__ = ["RUN_FILES", "RUN_FORMAT", "RUN_VERSION", "SUMMARY", "TIMESERIES", "RunFolder", "SavedRun", "load_run"]

RUN_FORMAT = "pneumarm-run"
RUN_VERSION = 2
"""Version of the run folder: 2 (Parquet time series); version 1 held ``timeseries.npz``."""

TIMESERIES = "timeseries.parquet"
SUMMARY = "summary.json"
RUN_FILES = (TIMESERIES, "timeseries.csv", SUMMARY, "positions.png", "pressures.png", "duties.png")
"""Files a run writes under fixed names (a run may add others; ``summary.json`` lists them all)."""
_LEGACY_FILES = ("timeseries.npz",)
LOCK_NAME = ".pneumarm.lock"
TEMP_PREFIX = ".pneumarm-tmp."


class RunFolder:
    """An output folder opened for one run: locked, emptied of an earlier run, written atomically.

    Use :meth:`open` (as a context manager, or call :meth:`close`).

    Attributes:
        path: The folder.
        written: Names of the files this run has put in place, in order.
    """

    def __init__(self, path: Path, lock_fd: int) -> None:
        self.path = path
        self.written: list[str] = []
        self._lock_fd: int | None = lock_fd
        self._temporaries: set[Path] = set()
        self._created: list[Path] = []

    @classmethod
    def check(cls, path: str | Path, *, overwrite: bool = False) -> None:
        """Everything :meth:`open` checks, without keeping the lock or removing an earlier run.

        For a quick refusal before slow preparations (the CLI calls it before loading the model).

        Raises:
            ParameterError: as :meth:`open`.
        """
        cls.open(path, overwrite=overwrite, remove_earlier=False).close()

    @classmethod
    def open(cls, path: str | Path, *, overwrite: bool = False, remove_earlier: bool = True) -> RunFolder:
        """Create (if need be), lock and check the output folder ``path``.

        Args:
            path: The folder.
            overwrite: Accept a folder that holds an earlier run (removing its files).
            remove_earlier: With ``overwrite``, remove the earlier run's files now.

        Raises:
            ParameterError: naming the folder if it cannot be created or written, another run
                holds it (naming that process), or it holds an earlier run and not ``overwrite``.
        """
        folder = Path(path)
        if folder.exists() and not folder.is_dir():
            raise ParameterError(f"output folder {str(folder)!r}: exists and is not a folder")
        created = [p for p in (folder, *folder.parents) if not p.exists()]
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise ParameterError(f"output folder {str(folder)!r}: cannot be created: "
                                 f"{error.strerror or error}") from None
        self = cls(folder, _lock(folder))
        self._created = created
        try:
            self._probe()
            earlier = self.earlier_run_files()
            if earlier and not overwrite:
                shown = ", ".join(earlier[:4]) + (", ..." if len(earlier) > 4 else "")
                raise ParameterError(f"output folder {str(folder)!r}: holds an earlier run ({shown}); pass "
                                     "--overwrite (overwrite=True) to replace it, or choose another folder")
            for name in earlier if remove_earlier else ():
                try:
                    if (folder / name).is_dir():  # a killed run's scratch folder of plots
                        shutil.rmtree(folder / name)
                    else:
                        (folder / name).unlink(missing_ok=True)
                except OSError as error:
                    raise ParameterError(f"output folder {str(folder)!r}: cannot remove the earlier run's "
                                         f"{name}: {error.strerror or error}") from None
        except BaseException:
            self.close()
            raise
        return self

    def _probe(self) -> None:
        """Prove that files can be created, written and renamed in the folder."""
        probe = self.temporary(".probe")
        try:
            probe.write_bytes(b"pneumarm\n")
            probe.replace(probe.with_name(probe.name + ".renamed"))
            probe.with_name(probe.name + ".renamed").unlink()
        except OSError as error:
            raise ParameterError(f"output folder {str(self.path)!r}: is not writable: "
                                 f"{error.strerror or error}") from None
        finally:
            self._temporaries.discard(probe)

    def earlier_run_files(self) -> list[str]:
        """Files of an earlier run in the folder: fixed names, those its summary lists, leftovers."""
        names = {name for name in (*RUN_FILES, *_LEGACY_FILES) if (self.path / name).is_file()}
        with contextlib.suppress(OSError, ValueError, AttributeError, TypeError):
            listed = json.loads((self.path / SUMMARY).read_text(encoding="utf-8")).get("files", [])
            names.update(name for name in listed if isinstance(name, str) and _plain_name(name)
                         and (self.path / name).is_file())
        names.update(p.name for p in self.path.glob(TEMP_PREFIX + "*"))  # left by a killed run
        return sorted(names)

    # --- writing -------------------------------------------------------------------------------
    def temporary(self, name: str) -> Path:
        """The temporary path for the file ``name`` (same extension, removed by :meth:`close`)."""
        if not _plain_name(name):
            raise ParameterError(f"file name {name!r}: must be a plain file name inside the output folder")
        path = self.path / f"{TEMP_PREFIX}{name}"
        self._temporaries.add(path)
        return path

    def commit(self, name: str) -> Path:
        """Put the completed temporary file of ``name`` in place (flushed to disk, then renamed)."""
        temporary, final = self.path / f"{TEMP_PREFIX}{name}", self.path / name
        try:
            with temporary.open("rb+") as stream:
                os.fsync(stream.fileno())
            temporary.replace(final)
            _fsync_folder(self.path)
        except OSError as error:
            raise ParameterError(f"{final}: cannot be written: {error.strerror or error}") from None
        self._temporaries.discard(temporary)
        if name not in self.written:
            self.written.append(name)
        return final

    def write_with(self, name: str, write: Callable[[Path], Any]) -> Path:
        """Call ``write(temporary_path)``, then put the file in place as ``name``.

        Raises:
            ParameterError: naming the file if writing fails for lack of space or permission.
        """
        temporary = self.temporary(name)
        try:
            write(temporary)
        except OSError as error:
            temporary.unlink(missing_ok=True)
            raise ParameterError(f"{self.path / name}: cannot be written: {error.strerror or error}") from None
        return self.commit(name)

    def write_text(self, name: str, text: str) -> Path:
        """Write ``text`` (UTF-8) as the file ``name``, atomically."""
        return self.write_with(name, lambda path: path.write_text(text, encoding="utf-8"))

    # --- lifecycle -----------------------------------------------------------------------------
    def close(self) -> None:
        """Remove leftover temporary files and release the lock (idempotent).

        If no file was written, the folders :meth:`open` created go too.
        """
        for path in list(self._temporaries):
            with contextlib.suppress(OSError):
                path.unlink(missing_ok=True)
        self._temporaries.clear()
        if self._lock_fd is not None:
            fd, self._lock_fd = self._lock_fd, None
            # Unlinked while still held, so that no other run can lock the old file meanwhile.
            with contextlib.suppress(OSError):
                (self.path / LOCK_NAME).unlink()
            os.close(fd)
        # A run refused or stopped before it wrote a file (a bad parameter, a failed pre-flight
        # check) leaves none of the folders it created behind.
        for made in self._created if not self.written else ():
            with contextlib.suppress(OSError):  # deepest first; rmdir refuses a folder that holds anything
                made.rmdir()
        self._created = []

    def __enter__(self) -> RunFolder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _plain_name(name: str) -> bool:
    return bool(name) and name not in (".", "..") and Path(name).name == name and "\\" not in name


def _fsync_folder(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _lock(folder: Path) -> int:
    """Lock ``folder`` for this process (the lock file holds our pid); the open lock file's fd."""
    path = folder / LOCK_NAME
    for _ in range(100):
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as error:
            raise ParameterError(f"output folder {str(folder)!r}: is not writable: "
                                 f"{error.strerror or error}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as error:
            holder = os.read(fd, 64).decode("ascii", "replace").strip() or "unknown"
            os.close(fd)
            if error.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise ParameterError(f"output folder {str(folder)!r}: in use by another pneumarm run (pid "
                                     f"{holder}); wait for it to end or choose another folder") from None
            raise ParameterError(f"output folder {str(folder)!r}: cannot be locked: "
                                 f"{error.strerror or error}") from None
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if not same:  # the holder removed the file as we opened it: lock the new one instead
            os.close(fd)
            continue
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode("ascii"))
        return fd
    raise ParameterError(f"output folder {str(folder)!r}: cannot be locked (its lock file keeps changing)")


@dataclass(frozen=True, kw_only=True)
class SavedRun:
    """A run read back from its folder.

    Attributes:
        folder: The run folder.
        summary: ``summary.json`` as a dict (see ``docs/run-format.md``).
        recording: The time series, file-backed: columns are read when asked for.
    """

    folder: Path
    summary: dict[str, Any]
    recording: Recording

    @property
    def model(self) -> str:
        """Name of the model the run simulated."""
        return str(self.summary["model"])

    @property
    def status(self) -> str:
        """How the run ended: one of ``"ok"``, ``"interrupted"``, ``"diverged"``."""
        return str(self.summary["status"])


def load_run(run_dir: str | Path) -> SavedRun:
    """Read a run folder written by ``pneumarm run`` or :func:`pneumarm.run_motion`.

    Raises:
        ParameterError: naming the file and the problem if the folder is not a complete run
            (no or invalid ``summary.json``, a missing, truncated or foreign time series).
    """
    folder = Path(run_dir)
    summary_path = folder / SUMMARY
    if not folder.is_dir():
        raise ParameterError(f"run_dir = {str(run_dir)!r}: no such folder")
    if not summary_path.is_file():
        raise ParameterError(f"run_dir = {str(run_dir)!r}: no {SUMMARY} (not a complete recorded run)")
    try:
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as error:
        raise ParameterError(f"{summary_path}: not valid JSON: {error}") from None
    if not isinstance(summary, dict) or summary.get("format") != RUN_FORMAT:
        raise ParameterError(f"{summary_path}: not a pneumarm run summary (must be a JSON object with "
                             f"format = {RUN_FORMAT!r})")
    version = summary.get("version")
    if version != RUN_VERSION:
        older = " (written by an older pneumarm, with timeseries.npz: run it again)" if version == 1 else ""
        raise ParameterError(f"{summary_path}: version = {version!r}: this pneumarm reads version "
                             f"{RUN_VERSION}{older}")
    for key, kind in (("model", str), ("joints", list), ("status", str)):
        if not isinstance(summary.get(key), kind):
            raise ParameterError(f"{summary_path}: {key} = {summary.get(key)!r}: must be a {kind.__name__}")
    if summary["status"] not in STATUSES:
        raise ParameterError(f"{summary_path}: status = {summary['status']!r}: must be one of {list(STATUSES)}")
    series = folder / str(summary.get("timeseries", TIMESERIES))
    recording = Recording.open(series)
    if list(recording.joints) != summary["joints"]:
        raise ParameterError(f"{series}: joints {list(recording.joints)} differ from {summary_path}'s "
                             f"{summary['joints']}")
    recording.status = summary["status"]
    failure = summary.get("failure")
    recording.failure = failure if isinstance(failure, str) else None
    return SavedRun(folder=folder, summary=summary, recording=recording)
