"""A study's folder: one Parquet file per finished case, the consolidated table, the definition.

Layout of ``DIR``:

- ``cases/<case key>.parquet``: the rows of one finished case, written to a temporary name,
  flushed to disk and renamed, so a case is either wholly there or not at all (a killed study
  loses no finished case and never leaves half a case);
- ``results.parquet``: every case of the current study in case order, rebuilt from ``cases/``
  (also atomically) whenever a study run ends or is interrupted;
- ``study.json``: the definition and the list of case keys (what :func:`load` reads);
- ``runs/<case key>/`` with ``--keep-runs``; ``plots/``.
"""

from __future__ import annotations

import io
import json
import os
import shutil
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from pneumarm.errors import ParameterError

__all__ = ["RESULTS", "StudyFolder", "load"]

RESULTS = "results.parquet"


def _atomic_write(path: Path, write: Any) -> None:
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with temporary.open("wb") as stream:
            write(stream)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)


class StudyFolder:
    """Reads and writes the files of one study folder."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.cases = self.root / "cases"
        self.runs = self.root / "runs"
        self.plots = self.root / "plots"
        # The rows committed through this object as their files give them back: the table at
        # the end of a study then reads only the files of cases finished before.
        self._committed: dict[str, Any] = {}

    def check(self) -> None:
        """Refuse a folder that is a file, cannot be created or is not writable (nothing is created).

        Raises:
            ParameterError: naming the folder and what is wrong.
        """
        if self.root.exists() and not self.root.is_dir():
            raise ParameterError(f"study folder {str(self.root)!r}: exists and is not a folder")
        existing = self.root
        while not existing.exists():  # the folder, or the ancestor it would be created in
            existing = existing.parent
        # os.access, unlike a permission check of our own, also sees a read-only file system and
        # an immutable folder, which stop even root.
        if existing != self.root and not existing.is_dir():
            raise ParameterError(f"study folder {str(self.root)!r}: cannot be created: {str(existing)!r} is not a "
                                 "folder")
        if not os.access(existing, os.W_OK | os.X_OK):
            raise ParameterError(f"study folder {str(self.root)!r}: " + (
                "is not writable" if existing == self.root else f"cannot be created: {str(existing)!r} is not "
                                                                 "writable"))

    def clear(self) -> None:
        """Delete everything a study writes (``--overwrite``), nothing else."""
        for folder in (self.cases, self.runs, self.plots):
            shutil.rmtree(folder, ignore_errors=True)
        self._committed.clear()
        for name in (RESULTS, "study.json"):
            (self.root / name).unlink(missing_ok=True)

    def remove_partial_files(self) -> None:
        """Delete temporary files a killed writer left (never a committed case)."""
        for folder in (self.root, self.cases):
            if folder.is_dir():
                for path in folder.glob(".*.tmp"):
                    path.unlink(missing_ok=True)

    def finished(self) -> set[str]:
        """Keys of the cases committed so far."""
        if not self.cases.is_dir():
            return set()
        return {p.stem for p in self.cases.glob("*.parquet")}

    def commit(self, key: str, rows: list[dict[str, Any]]) -> None:
        """Write one finished case's rows atomically."""
        import pandas as pd

        self.cases.mkdir(parents=True, exist_ok=True)
        data = pd.DataFrame(rows).to_parquet(None, index=False)
        _atomic_write(self.cases / f"{key}.parquet", lambda stream: stream.write(data))
        # Read back from the same bytes (the dtypes a file gives), now while the workers run,
        # not all at once when the study ends.
        self._committed[key] = pd.read_parquet(io.BytesIO(data))

    def write_definition(self, definition: dict[str, Any], keys: list[str]) -> None:
        self.root.mkdir(parents=True, exist_ok=True)
        text = json.dumps({"format": "pneumarm-study-folder", "version": 1, "study": definition, "cases": keys},
                          indent=2, default=str) + "\n"
        _atomic_write(self.root / "study.json", lambda stream: stream.write(text.encode()))

    def keys(self) -> list[str]:
        """Case keys of the study last written here, in case order."""
        path = self.root / "study.json"
        if not path.is_file():
            raise FileNotFoundError(f"{self.root}: not a study folder (no study.json)")
        return list(json.loads(path.read_text())["cases"])

    def table(self, keys: Iterable[str]) -> Any:
        """The rows of the finished cases among ``keys``, in that order, as a DataFrame."""
        import pandas as pd

        frames = [self._committed[k] if k in self._committed else pd.read_parquet(self.cases / f"{k}.parquet")
                  for k in keys if k in self._committed or (self.cases / f"{k}.parquet").is_file()]
        if not frames:
            return pd.DataFrame()
        columns = list(dict.fromkeys(c for f in frames for c in f.columns))
        # All-null columns are dropped before concatenating (pandas would guess their type from
        # them) and restored after, so every column of every case is in the table.
        table = pd.concat([f.dropna(axis=1, how="all") for f in frames], ignore_index=True)
        return table.reindex(columns=columns)

    def consolidate(self, keys: list[str]) -> Any:
        """Rebuild ``results.parquet`` from the finished cases among ``keys``; return the table."""
        table = self.table(keys)
        _atomic_write(self.root / RESULTS, lambda stream: table.to_parquet(stream, index=False))
        return table


def load(root: str | Path) -> Any:
    """The results of the study in folder ``root`` as a pandas DataFrame.

    Reads ``results.parquet``, or, if cases finished after it was written (a study that was
    killed), the finished cases themselves.
    """
    import pandas as pd

    folder = StudyFolder(root)
    results = folder.root / RESULTS
    keys = folder.keys()
    if results.is_file():
        newest = max((p.stat().st_mtime_ns for p in folder.cases.glob("*.parquet")), default=0)
        if results.stat().st_mtime_ns >= newest:
            return pd.read_parquet(results)
    return folder.table(keys)
