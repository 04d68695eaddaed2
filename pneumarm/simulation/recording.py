"""Time series of a run: one sample per record period, kept in memory or streamed to Parquet.

A :class:`Recording` either holds its samples in arrays allocated once for the whole run (the
Python API's default) or streams them, a chunk of :data:`CHUNK_ROWS` samples at a time, into a
Parquet file through a :class:`TimeseriesWriter`, so that memory stays flat however long the
run. A streamed (or loaded) recording reads the columns it is asked for back from the file.
The file format is defined in ``docs/run-format.md``; :func:`column_names` and
:func:`timeseries_metadata` are its one implementation.
"""

from __future__ import annotations

import contextlib
import json
import math
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pneumarm.errors import ParameterError
from pneumarm.simulation.interrupts import held
from pneumarm.simulation.valve_life import SwitchLog

__all__ = ["CHUNK_ROWS", "CIRCUIT_UNITS", "FORMAT", "MAX_IN_MEMORY_BYTES", "READ_ROWS", "SIGNALS", "STATUSES", "UNITS",
           "VERSION", "Recording", "SampleTimes", "TimeseriesWriter", "circuit_signals", "column_names",
           "timeseries_metadata"]

SIGNALS = ("command", "position", "velocity", "pressure", "duty", "valve", "air_mass", "supply")
"""Per-joint columns: command x_d [m|rad] (NaN while not position-controlled), position [m|rad],
velocity [m/s|rad/s], chamber-1 pressure [Pa], PWM duty [-], valve state at the sample
(1 supply, 0 exhaust), cumulative air drawn from the supplies [kg], and the pressure upstream of
the joint's regulator [Pa]: its shared supply's reservoir pressure p_r, or its fixed supply ps1
(a supply fault included). The valve is fed with min(ps1, supply)."""

UNITS = {"command": "m|rad", "position": "m|rad", "velocity": "m/s|rad/s", "pressure": "Pa",
         "duty": "1", "valve": "1", "air_mass": "kg", "supply": "Pa"}

CIRCUIT_UNITS = {"pressure2": "Pa", "duty2": "1", "valve_": "1"}
"""Units of the columns a joint's valve circuit beyond the paper's adds (:func:`circuit_signals`;
``valve_`` stands for every ``valve_<valve>`` column)."""

_VALVE_NAMES = {"two_3way": ("chamber1", "chamber2"), "closed_center_53": ("spool",),
                "four_22": ("chamber1_fill", "chamber1_vent", "chamber2_fill", "chamber2_vent"),
                "proportional_53": ("servo",)}


def circuit_signals(circuit: str) -> tuple[str, ...]:
    """The signals a joint with valve circuit ``circuit`` records beyond :data:`SIGNALS` (docs/run-format.md).

    ``paper``: none. Every other circuit: ``pressure2`` (chamber 2's pressure state) [Pa];
    ``duty2`` (chamber 2's own valve command) where chamber 2 is commanded apart (``two_3way``,
    ``four_22``); and ``valve_<valve>`` per valve of the circuit, its state at the sample: a 3-way
    valve 1 supply / 0 exhaust, a 5/3 spool +1 (chamber 1 to supply, chamber 2 to exhaust) / 0
    (closed) / -1 (the reverse), a 2/2 valve 1 open / 0 closed, a proportional spool its position
    x in [-1, 1].
    """
    if circuit == "paper":
        return ()
    if circuit not in _VALVE_NAMES:
        raise ParameterError(f"circuit = {circuit!r}: must be one of {['paper', *_VALVE_NAMES]}")
    duty2 = ("duty2",) if circuit in ("two_3way", "four_22") else ()
    return ("pressure2", *duty2, *(f"valve_{name}" for name in _VALVE_NAMES[circuit]))


def _circuit_columns(joints: Sequence[str], circuits: Mapping[str, str]) -> list[str]:
    """Columns ``<joint>.<circuit signal>`` of the joints with a circuit beyond the paper's, joint-major."""
    return [f"{joint}.{name}" for joint in joints for name in circuit_signals(circuits.get(joint, "paper"))]


STATUSES = ("ok", "interrupted", "diverged")
"""How a run ended: it ran its whole duration, was stopped by Ctrl-C, or became invalid."""

FORMAT = "pneumarm-timeseries"
VERSION = 2
"""2: the ``supply`` signal (version 1 files, without it, are refused by name)."""
METADATA_KEY = b"pneumarm"
"""Key of the Parquet schema metadata entry that describes the file (a JSON object)."""

CHUNK_ROWS = 16384
"""Samples per Parquet row group: one chunk is buffered in memory while a run streams
(16384 samples of the five-joint arm are 6.4 MB)."""


READ_ROWS = 16384
"""Most samples :meth:`Recording.blocks` yields at a time (a file is read a row group at a time
and each row group is cut into blocks of at most this many samples)."""


MAX_IN_MEMORY_BYTES = 2**31
"""Largest in-memory recording (2 GiB); longer runs record to a file or thin out their samples."""


def column_names(joints: Sequence[str], nq: int, circuits: Mapping[str, str] | None = None) -> list[str]:
    """Columns of a time series: ``time``, ``<joint>.<signal>`` (signal-major), the circuit columns, ``qpos[i]``.

    ``circuits``: valve circuit by joint (missing: ``paper``); each joint with another circuit adds
    its :func:`circuit_signals` as ``<joint>.<signal>`` (joint-major), after the signals.
    """
    return (["time"] + [f"{joint}.{name}" for name in SIGNALS for joint in joints]
            + _circuit_columns(joints, circuits or {}) + [f"qpos[{i}]" for i in range(nq)])


def timeseries_metadata(joints: Sequence[str], nq: int, circuits: Mapping[str, str] | None = None,
                        **extra: Any) -> dict[str, Any]:
    """The JSON object stored under :data:`METADATA_KEY` in a time series file's schema.

    ``circuits`` (valve circuit by joint) enters as ``circuits`` only for the joints whose circuit
    is not the paper's, and only if there are any (a paper-circuit file is unchanged).
    """
    beyond = {joint: kind for joint, kind in (circuits or {}).items() if kind != "paper"}
    signals = dict.fromkeys(name for kind in beyond.values() for name in circuit_signals(kind))
    units = {name: CIRCUIT_UNITS["valve_" if name.startswith("valve_") else name] for name in signals}
    circuit = {"circuits": beyond, "circuit_units": units}
    return {"format": FORMAT, "version": VERSION, "joints": list(joints), "signals": list(SIGNALS),
            "units": UNITS, "nq": nq, **(circuit if beyond else {}), **extra}


class TimeseriesWriter:
    """Appends chunks of samples to a Parquet file, one row group per chunk.

    Floats are stored as float64 with byte-stream-split encoding and zstd compression: on the
    arm's pick-and-place about 190 bytes per sample of 49 columns, written at about a million
    samples per second (far faster than the simulation produces them).
    """

    def __init__(self, path: str | Path, joints: Sequence[str], nq: int, *,
                 circuits: Mapping[str, str] | None = None, **metadata: Any) -> None:
        """Create (truncate) ``path`` and write the schema.

        Args:
            path: The Parquet file.
            joints: Pneumatic joints, in recording order.
            nq: Length of MuJoCo's qpos.
            circuits: Valve circuit by joint (missing: ``paper``): adds the circuit columns.
            **metadata: Further entries of the file's metadata (``model``, ``control_period_s``,
                ``record_period_s``).
        """
        import pyarrow as pa
        import pyarrow.parquet as pq

        self.path = Path(path)
        self.joints = tuple(joints)
        self.nq = nq
        self.rows = 0
        self.circuits = {joint: kind for joint, kind in (circuits or {}).items() if kind != "paper"}
        self._names = column_names(self.joints, nq, self.circuits)
        self._extras = len(_circuit_columns(self.joints, self.circuits))
        meta = json.dumps(timeseries_metadata(self.joints, nq, self.circuits, **metadata), allow_nan=False)
        self._schema = pa.schema([(name, pa.float64()) for name in self._names], metadata={METADATA_KEY: meta})
        self._writer: Any = pq.ParquetWriter(self.path, self._schema, compression="zstd", compression_level=1,
                                             use_dictionary=False, use_byte_stream_split=True,
                                             write_statistics=["time"])

    def write(self, time: np.ndarray, data: np.ndarray, qpos: np.ndarray, extra: np.ndarray | None = None) -> None:
        """Append samples: ``time`` (n,) [s], ``data`` (n, len(SIGNALS), joints), ``qpos`` (n, nq), ``extra``.

        ``extra``: the circuit columns, (n, columns) (None: there are none).
        """
        import pyarrow as pa

        n = len(time)
        if n == 0:
            return
        signals_first = np.ascontiguousarray(np.moveaxis(data, 0, -1))  # (signal, joint, n): contiguous columns
        qpos_first = np.ascontiguousarray(qpos.T)
        columns = [np.ascontiguousarray(time, dtype=np.float64)]
        columns += [signals_first[s, j] for s in range(len(SIGNALS)) for j in range(len(self.joints))]
        if self._extras:
            assert extra is not None and extra.shape == (n, self._extras)
            extra_first = np.ascontiguousarray(extra.T)
            columns += [extra_first[c] for c in range(self._extras)]
        columns += [qpos_first[i] for i in range(self.nq)]
        # Arrays wrap the numpy buffers as they are: pa.array() would also cost a one-time 50 MB
        # of conversion machinery.
        arrays = [pa.Array.from_buffers(pa.float64(), n, [None, pa.py_buffer(column)]) for column in columns]
        self._writer.write_batch(pa.RecordBatch.from_arrays(arrays, schema=self._schema), row_group_size=n)
        self.rows += n

    def close(self) -> None:
        """Write the footer and close the file (idempotent)."""
        if self._writer is not None:
            writer, self._writer = self._writer, None
            writer.close()


class Recording:
    """Samples of ``joints``, one per record period, in memory or in a Parquet file.

    Attributes:
        joints: Pneumatic joints, in column order.
        size: Number of samples.
        path: The Parquet file holding the samples, or None for an in-memory recording.
        status: One of :data:`STATUSES`.
        failure: Why a diverged run stopped (None otherwise).
        switches: Valve switch count per joint over the run.
        peak_switch_rate: Most valve switches per joint in any 1 s window of the run, per
            second [1/s] (:mod:`pneumarm.simulation.valve_life`); zeros when unknown.
        start_time, end_time: Simulated time at the start and end of the run in [s].
        record_period: Time between samples in [s] (None: unknown).
    """

    def __init__(self, joints: tuple[str, ...], capacity: int, nq: int, *,
                 writer: TimeseriesWriter | None = None, circuits: Mapping[str, str] | None = None) -> None:
        """An empty recording with room for ``capacity`` samples (a chunk of them with ``writer``).

        ``circuits``: valve circuit by joint (missing: ``paper``; ``writer``'s if given): each joint
        with another circuit also records its :func:`circuit_signals`.

        Raises:
            ParameterError: if an in-memory recording of ``capacity`` samples would need more
                than :data:`MAX_IN_MEMORY_BYTES`.
        """
        self.joints = tuple(joints)
        self.nq = nq
        chosen = writer.circuits if writer is not None else (circuits or {})
        self.circuits: dict[str, str] = {joint: kind for joint, kind in chosen.items() if kind != "paper"}
        """Valve circuit of each joint whose circuit is not the paper's (empty: the paper's everywhere)."""
        self.extra_names: tuple[str, ...] = tuple(_circuit_columns(self.joints, self.circuits))
        """The circuit columns (``<joint>.<signal>``, :func:`circuit_signals`), in column order."""
        rows = min(capacity, CHUNK_ROWS) if writer is not None else capacity
        needed = rows * (1 + len(SIGNALS) * len(self.joints) + len(self.extra_names) + nq) * 8
        if needed > MAX_IN_MEMORY_BYTES:
            raise ParameterError(f"Recording(capacity = {capacity} samples): an in-memory recording of them needs "
                                 f"{needed / 2**30:.1f} GiB, more than {MAX_IN_MEMORY_BYTES / 2**30:.0f} GiB; record "
                                 "to a file (run_motion(out=...), Simulator.run(record_to=...)) or thin it out "
                                 "with record_period")
        self._time = np.zeros(rows)
        self._data = np.zeros((rows, len(SIGNALS), len(self.joints)))
        self._extra = np.zeros((rows, len(self.extra_names)))
        self._qpos = np.zeros((rows, nq))
        self._fill = 0
        self._writer = writer
        self.size = 0
        self.path: Path | None = None
        self.status = "ok"
        self.failure: str | None = None
        self.switches = np.zeros(len(self.joints), dtype=np.int64)
        self.start_switches = np.zeros(len(self.joints), dtype=np.int64)
        self.peak_switch_rate = np.zeros(len(self.joints))
        self.valve_switches: dict[str, tuple[int, float]] = {}
        """Per valve ("<joint>.<valve>") of a circuit beyond the paper's: (switches, peak rate [1/s]); empty
        when every joint has the paper's one valve (then ``switches`` is per valve)."""
        self.switch_log: SwitchLog | None = None
        self.start_time = 0.0
        self.end_time = 0.0
        self.record_period: float | None = None
        self._file: Any = None
        self._cache: dict[str, np.ndarray] = {}

    # --- filling (the simulator) ---------------------------------------------------------------
    def claim(self) -> int:
        """Index of the buffer row for the next sample (a full chunk is written out first)."""
        if self._fill == len(self._time):
            if self._writer is None:
                raise ParameterError(f"Recording(capacity = {len(self._time)} samples): the recording is full")
            self._flush()
        return self._fill

    def commit(self) -> None:
        """Count the claimed row as a sample."""
        self._fill += 1
        self.size += 1

    def _flush(self) -> None:
        assert self._writer is not None
        with held():
            n = self._fill
            self._writer.write(self._time[:n], self._data[:n], self._qpos[:n], self._extra[:n])
            self._fill = 0

    def finish(self) -> None:
        """Write the last chunk and close the file of a streamed recording (no-op in memory)."""
        if self._writer is None:
            return
        received: list[int] = []
        with held(received):
            n = self._fill
            self._writer.write(self._time[:n], self._data[:n], self._qpos[:n], self._extra[:n])
            self._writer.close()
            self.path = self._writer.path
            self._writer = None
            self._release_buffers()
        if received and self.status == "ok":
            # The samples are complete, but the user asked to stop: the caller treats it so.
            self.status = "interrupted"

    def abandon(self) -> None:
        """Close the file of a streamed recording after a failure, ignoring further errors."""
        if self._writer is not None:
            writer, self._writer = self._writer, None
            with contextlib.suppress(Exception):
                writer.close()
            self._release_buffers()

    def _release_buffers(self) -> None:
        self._time = np.zeros(0)
        self._data = np.zeros((0, len(SIGNALS), len(self.joints)))
        self._extra = np.zeros((0, len(self.extra_names)))
        self._qpos = np.zeros((0, self.nq))

    def moved_to(self, path: str | Path) -> None:
        """Tell a file-backed recording that its file was renamed to ``path``."""
        self.path = Path(path)
        self._file = None

    # --- reading -------------------------------------------------------------------------------
    @classmethod
    def open(cls, path: str | Path) -> Recording:
        """A recording backed by an existing time series file (columns are read on demand).

        Raises:
            ParameterError: naming the file if it is not a readable pneumarm time series.
        """
        path = Path(path)
        parquet = _open_parquet(path)
        raw = (parquet.schema_arrow.metadata or {}).get(METADATA_KEY)
        try:
            meta = json.loads(raw) if raw is not None else None
        except ValueError:
            meta = None
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise ParameterError(f"{path}: not a pneumarm time series (no {METADATA_KEY.decode()!r} metadata "
                                 f"with format {FORMAT!r})")
        if meta.get("version") != VERSION:
            raise ParameterError(f"{path}: time series version {meta.get('version')!r}: this pneumarm reads "
                                 f"version {VERSION}")
        joints, nq = meta.get("joints"), meta.get("nq")
        if (not isinstance(joints, list) or not all(isinstance(j, str) for j in joints)
                or not isinstance(nq, int) or nq < 0):
            raise ParameterError(f"{path}: metadata joints = {joints!r}, nq = {nq!r}: must be a list of joint "
                                 "names and an integer >= 0")
        circuits = meta.get("circuits", {})
        if (not isinstance(circuits, dict) or not all(j in joints for j in circuits)
                or not all(k in _VALVE_NAMES for k in circuits.values())):
            raise ParameterError(f"{path}: metadata circuits = {circuits!r}: must map joints of the file to "
                                 f"valve circuits {list(_VALVE_NAMES)}")
        names = column_names(joints, nq, circuits)
        missing = [name for name in names if name not in parquet.schema_arrow.names]
        if missing:
            raise ParameterError(f"{path}: missing columns {missing[:5]}{' ...' if len(missing) > 5 else ''}")
        rec = cls(tuple(joints), 0, nq, circuits=circuits)
        rec.size = int(parquet.metadata.num_rows)
        rec.path = path
        rec._file = parquet
        period = meta.get("record_period_s")
        rec.record_period = float(period) if isinstance(period, (int, float)) else None
        return rec

    def _parquet(self) -> Any:
        if self._file is None:
            assert self.path is not None
            self._file = _open_parquet(self.path)
        return self._file

    def _read(self, names: list[str], rows: slice | None = None) -> np.ndarray:
        """Columns ``names`` as a (samples, len(names)) array, read row group by row group."""
        parquet = self._parquet()
        meta = parquet.metadata
        start, stop = (0, self.size) if rows is None else (rows.start, rows.stop)
        out = np.empty((stop - start, len(names)))
        offset = 0
        for group in range(meta.num_row_groups):
            count = meta.row_group(group).num_rows
            lo, hi = max(start, offset), min(stop, offset + count)
            if lo < hi:
                table = self._row_group(group, names)
                for c, name in enumerate(names):
                    out[lo - start:hi - start, c] = table[name][lo - offset:hi - offset]
            offset += count
        return out

    def _row_group(self, group: int, names: list[str]) -> dict[str, np.ndarray]:
        """Columns ``names`` of one row group, as numpy arrays over Arrow's buffers."""
        try:
            table = self._parquet().read_row_group(group, columns=names, use_threads=False)
            out = {}
            for name in names:
                column = table.column(name)
                if column.null_count or str(column.type) != "double":
                    raise ValueError(f"column {name!r} must be float64 without nulls")
                # Read from the buffers directly: to_numpy() would cost a one-time 45 MB.
                parts = [np.frombuffer(chunk.buffers()[1], dtype=np.float64, count=len(chunk), offset=8 * chunk.offset)
                         for chunk in column.chunks]
                out[name] = parts[0] if len(parts) == 1 else np.concatenate(parts)
            return out
        except Exception as error:  # pyarrow raises several types for a damaged file
            raise ParameterError(f"{self.path}: row group {group} is unreadable: {error}") from None

    def _column(self, name: str) -> np.ndarray:
        if name not in self._cache:
            self._cache[name] = self._read([name])[:, 0]
        return self._cache[name]

    def clear_cache(self) -> None:
        """Forget the columns a file-backed recording has read (they are read again when asked for)."""
        self._cache.clear()

    @property
    def interrupted(self) -> bool:
        """Whether Ctrl-C stopped the run (kept for compatibility; see :attr:`status`)."""
        return self.status == "interrupted"

    @property
    def times(self) -> np.ndarray:
        """Sample times in [s], shape (size,)."""
        return self._time[: self.size] if self.path is None else self._column("time")

    @property
    def qpos(self) -> np.ndarray:
        """MuJoCo's full qpos per sample, shape (size, nq) (read whole from a file)."""
        if self.path is None:
            return self._qpos[: self.size]
        return self._read([f"qpos[{i}]" for i in range(self.nq)])

    @property
    def data(self) -> np.ndarray:
        """Per-joint signals, shape (size, len(SIGNALS), joints) (read whole from a file)."""
        if self.path is None:
            return self._data[: self.size]
        names = column_names(self.joints, 0)[1:]
        return self._read(names).reshape(self.size, len(SIGNALS), len(self.joints))

    def has_signal(self, name: str, joint: str) -> bool:
        """True if the recording holds signal ``name`` of ``joint`` (:data:`SIGNALS`, its circuit's signals)."""
        return name in SIGNALS or f"{joint}.{name}" in self.extra_names

    def circuit_signals(self, joint: str) -> tuple[str, ...]:
        """The circuit signals recorded for ``joint`` (none for the paper's circuit)."""
        return circuit_signals(self.circuits.get(joint, "paper"))

    def signal(self, name: str, joint: str | None = None) -> np.ndarray:
        """One signal of every sample: of ``joint``, shape (size,), or of all joints, (size, joints).

        A circuit signal (:func:`circuit_signals`) needs ``joint``, and a joint whose circuit records it.
        """
        if name not in SIGNALS and joint is not None and f"{joint}.{name}" in self.extra_names:
            if self.path is None:
                return self._extra[: self.size, self.extra_names.index(f"{joint}.{name}")]
            return self._column(f"{joint}.{name}")
        if name not in SIGNALS:
            recorded = sorted({n.split(".", 1)[1] for n in self.extra_names
                               if joint is None or n.startswith(f"{joint}.")})
            where = "" if joint is None else f" of joint {joint!r} (circuit {self.circuits.get(joint, 'paper')!r})"
            raise ParameterError(f"signal = {name!r}: must be one of {list(SIGNALS)}"
                                 + (f" or, given the joint, {recorded}" if recorded else "") + where)
        if joint is not None and joint not in self.joints:
            raise ParameterError(f"joint = {joint!r}: must be one of {list(self.joints)}")
        if self.path is None:
            column = self._data[: self.size, SIGNALS.index(name)]
            return column if joint is None else column[:, self.joints.index(joint)]
        if joint is not None:
            return self._column(f"{joint}.{name}")
        return np.column_stack([self._column(f"{j}.{name}") for j in self.joints])

    def signal_at(self, name: str, index: int) -> np.ndarray:
        """One signal of all joints at sample ``index`` (negative counts from the end), shape (joints,)."""
        if not -self.size <= index < self.size:
            raise IndexError(f"sample {index} of a recording of {self.size}")
        index %= self.size
        row: np.ndarray
        if self.path is None:
            row = self._data[index, SIGNALS.index(name)].copy()
        else:
            row = self._read([f"{j}.{name}" for j in self.joints], slice(index, index + 1))[0]
        return row

    def blocks(self, names: Sequence[str], start: int = 0, stop: int | None = None
               ) -> Iterator[tuple[int, dict[str, np.ndarray]]]:
        """Columns ``names`` of samples ``start:stop``, a block of at most :data:`READ_ROWS` at a time.

        Yields ``(first sample, {name: values})`` in sample order; the blocks cover the rows
        exactly once. A file-backed recording reads one row group at a time, so memory stays
        that of a block however long the run. Names are those of :func:`column_names`
        (``time``, ``<joint>.<signal>``, ``qpos[i]``); the arrays are read-only views.

        Raises:
            ParameterError: for an unknown column name.
        """
        known = column_names(self.joints, self.nq, self.circuits)
        unknown = [name for name in names if name not in known]
        if unknown:
            raise ParameterError(f"names = {unknown!r}: must be columns of the recording ({known[:3]} ...)")
        stop = self.size if stop is None else min(stop, self.size)
        start = max(0, start)
        step = max(1, READ_ROWS)
        if self.path is None:
            for lo in range(start, stop, step):
                hi = min(lo + step, stop)
                yield lo, {name: self._memory_column(name)[lo:hi] for name in names}
            return
        meta = self._parquet().metadata
        offset = 0
        for group in range(meta.num_row_groups):
            count = meta.row_group(group).num_rows
            lo, hi = max(start, offset), min(stop, offset + count)
            if lo < hi:
                table = self._row_group(group, list(names))
                for first in range(lo, hi, step):
                    last = min(first + step, hi)
                    yield first, {name: table[name][first - offset:last - offset] for name in names}
            offset += count
            if offset >= stop:
                break
        _release_arrow_memory()

    def time_index(self) -> SampleTimes:
        """Sample times for lookups (``searchsorted``, single samples) without the whole column.

        A file-backed recording keeps two numbers per row group (its first and last time) and
        reads the time column of one row group when asked, so memory does not grow with the
        run; an in-memory recording answers from its array.
        """
        return SampleTimes(self)

    def _memory_column(self, name: str) -> np.ndarray:
        """Column ``name`` of an in-memory recording (a view)."""
        if name == "time":
            return self._time[: self.size]
        if name.startswith("qpos["):
            return self._qpos[: self.size, int(name[5:-1])]
        if name in self.extra_names:
            return self._extra[: self.size, self.extra_names.index(name)]
        joint, signal = name.rsplit(".", 1)
        return self._data[: self.size, SIGNALS.index(signal), self.joints.index(joint)]

    def columns(self) -> dict[str, np.ndarray]:
        """Named columns ``time`` and ``<joint>.<signal>`` of the samples (read whole from a file)."""
        data = self.data
        out = {"time": self.times}
        for s, name in enumerate(SIGNALS):
            for j, joint in enumerate(self.joints):
                out[f"{joint}.{name}"] = data[:, s, j]
        for name in self.extra_names:
            out[name] = self._memory_column(name) if self.path is None else self._column(name)
        return out

    def thinned(self, max_samples: int, *, qpos: bool = False) -> Recording:
        """An in-memory recording of every k-th sample, k the smallest keeping <= ``max_samples``.

        A file-backed recording is read row group by row group, so memory stays that of the
        result. Without ``qpos``, the result's qpos has no columns.
        """
        if max_samples < 1:
            raise ParameterError(f"max_samples = {max_samples!r}: must be >= 1")
        every = max(1, math.ceil(self.size / max_samples))
        out = self.take(np.arange(0, self.size, every), qpos=qpos)
        out.record_period = None if self.record_period is None else self.record_period * every
        return out

    def take(self, indices: np.ndarray, *, qpos: bool = True) -> Recording:
        """An in-memory recording of the samples at ``indices`` (sorted, unique, in range).

        A file-backed recording is read row group by row group, so memory stays that of the
        result. Without ``qpos``, the result's qpos has no columns.
        """
        indices = np.asarray(indices, dtype=np.int64)
        if indices.ndim != 1 or (indices.size and (indices[0] < 0 or indices[-1] >= self.size
                                                   or np.any(np.diff(indices) <= 0))):
            raise ParameterError(f"indices: must be sorted, unique sample numbers in [0, {self.size})")
        nq = self.nq if qpos else 0
        out = Recording(self.joints, 0, nq, circuits=self.circuits)
        out.size = len(indices)
        out.status, out.failure = self.status, self.failure
        out.switches, out.start_switches = self.switches.copy(), self.start_switches.copy()
        out.peak_switch_rate = self.peak_switch_rate.copy()
        out.valve_switches = dict(self.valve_switches)
        out.start_time, out.end_time = self.start_time, self.end_time
        out.record_period = None
        if self.path is None:
            out._time, out._data = self._time[indices], self._data[indices]
            out._extra = self._extra[indices]
            out._qpos = self._qpos[indices, :nq]
            return out
        names = column_names(self.joints, nq, self.circuits)
        table = np.empty((out.size, len(names)))
        parquet = self._parquet()
        offset = 0
        for group in range(parquet.metadata.num_row_groups):
            count = parquet.metadata.row_group(group).num_rows
            lo, hi = np.searchsorted(indices, [offset, offset + count])
            if lo < hi:
                chunk = self._row_group(group, names)
                local = indices[lo:hi] - offset
                for c, name in enumerate(names):
                    table[lo:hi, c] = chunk[name][local]
            offset += count
        _release_arrow_memory()
        signal_columns = len(SIGNALS) * len(self.joints)
        extras = 1 + signal_columns + len(self.extra_names)
        out._time = table[:, 0]
        out._data = table[:, 1:1 + signal_columns].reshape(out.size, len(SIGNALS), len(self.joints))
        out._extra = table[:, 1 + signal_columns:extras]
        out._qpos = table[:, extras:]
        return out

    def windowed(self) -> Recording | _WindowedView:
        """A view for code that reads windows of signals: ``signal()`` reads only the rows asked for.

        Its ``signal(name, joint)`` is an array-like whose boolean-mask, slice and integer
        indexing read just the rows between the first and last selected sample from the file,
        so per-move metrics of a long run need not hold whole columns (any other use reads the
        whole column). An in-memory recording is returned as it is.
        """
        return self if self.path is None else _WindowedView(self)

    def write(self, path: str | Path, **metadata: Any) -> None:
        """Write the samples of an in-memory recording to a time series file ``path``."""
        writer = TimeseriesWriter(path, self.joints, self.nq, circuits=self.circuits, **metadata)
        try:
            for start in range(0, self.size, CHUNK_ROWS):
                stop = min(start + CHUNK_ROWS, self.size)
                if self.path is None:
                    writer.write(self._time[start:stop], self._data[start:stop], self._qpos[start:stop],
                                 self._extra[start:stop])
                else:
                    part = self._read(column_names(self.joints, self.nq, self.circuits), slice(start, stop))
                    k = len(SIGNALS) * len(self.joints)
                    e = 1 + k + len(self.extra_names)
                    writer.write(part[:, 0], part[:, 1:1 + k].reshape(-1, len(SIGNALS), len(self.joints)),
                                 part[:, e:], part[:, 1 + k:e])
        finally:
            writer.close()


def _release_arrow_memory() -> None:
    """Return the memory Arrow's allocator keeps after reading many row groups to the system.

    Its pool keeps freed blocks for reuse: after reading a long run row group by row group it
    held about 25 MB more than it uses, which the plots that follow would add to.
    """
    import pyarrow as pa

    pa.default_memory_pool().release_unused()


def _open_parquet(path: Path) -> Any:
    import pyarrow.parquet as pq

    try:
        return pq.ParquetFile(path)
    except FileNotFoundError:
        raise ParameterError(f"{path}: no such time series file") from None
    except Exception as error:  # pyarrow's errors for a truncated or foreign file vary by version
        raise ParameterError(f"{path}: not a readable Parquet time series (truncated or damaged?): "
                             f"{error}") from None



class SampleTimes:
    """The sample times of a recording [s] (non-decreasing), looked up a row group at a time.

    ``searchsorted`` gives :func:`numpy.searchsorted` of the whole time column and ``t[i]``
    its sample ``i`` (negative counts from the end), reading at most one row group.
    """

    def __init__(self, recording: Recording) -> None:
        self._recording = recording
        self._array: np.ndarray | None = None
        self._cached: tuple[int, np.ndarray] | None = None
        if recording.path is None:
            self._array = recording.times
            return
        meta = recording._parquet().metadata
        counts = [meta.row_group(g).num_rows for g in range(meta.num_row_groups)]
        self._offsets = np.concatenate([[0], np.cumsum(counts, dtype=np.int64)])
        last = []  # the last time of each row group: which group a time falls in
        for group, count in enumerate(counts):
            last.append(float(self._group(group)[-1]) if count else -math.inf)
        self._last = np.asarray(last)
        _release_arrow_memory()

    def __len__(self) -> int:
        return self._recording.size

    def _group(self, group: int) -> np.ndarray:
        if self._cached is None or self._cached[0] != group:
            self._cached = (group, self._recording._row_group(group, ["time"])["time"])
        return self._cached[1]

    def searchsorted(self, value: float, side: str = "left") -> int:
        """Where ``value`` [s] would be inserted to keep the times sorted (``side`` as numpy's)."""
        if side not in ("left", "right"):
            raise ParameterError(f"side = {side!r}: must be 'left' or 'right'")
        if self._array is not None:
            return int(np.searchsorted(self._array, value, side=side))  # type: ignore[call-overload]
        # The first group holding a time >= value ("left") or > value ("right"); every earlier
        # group lies wholly before it, so the index within that group is the answer.
        group = int(np.searchsorted(self._last, value, side=side))  # type: ignore[call-overload]
        if group == len(self._last):
            return self._recording.size
        inside = int(np.searchsorted(self._group(group), value, side=side))  # type: ignore[call-overload]
        return int(self._offsets[group]) + inside

    def __getitem__(self, index: int) -> np.float64:
        size = self._recording.size
        if not -size <= index < size:
            raise IndexError(f"sample {index} of a recording of {size}")
        index %= size
        if self._array is not None:
            return np.float64(self._array[index])
        group = int(np.searchsorted(self._offsets, index, side="right")) - 1
        return np.float64(self._group(group)[index - int(self._offsets[group])])


class _WindowedView:
    """A file-backed recording whose signals are read window by window (see Recording.windowed)."""

    def __init__(self, recording: Recording) -> None:
        self.recording = recording
        self.joints = recording.joints
        self.size = recording.size

    @property
    def times(self) -> np.ndarray:
        return self.recording.times

    def signal(self, name: str, joint: str | None = None) -> Any:
        if joint is None:
            return self.recording.signal(name)
        if name not in SIGNALS or joint not in self.joints:
            return self.recording.signal(name, joint)  # raises the usual error
        return _LazyColumn(self.recording, f"{joint}.{name}")

    def __getattr__(self, attribute: str) -> Any:
        return getattr(self.recording, attribute)


class _LazyColumn:
    """One column of a file-backed recording that reads only the rows an index selects."""

    def __init__(self, recording: Recording, name: str) -> None:
        self._recording, self._name = recording, name
        self.shape = (recording.size,)
        self.dtype = np.dtype(np.float64)

    def __len__(self) -> int:
        return self._recording.size

    def _rows(self, start: int, stop: int) -> np.ndarray:
        return self._recording._read([self._name], slice(start, stop))[:, 0]

    def __getitem__(self, key: Any) -> Any:
        size = self._recording.size
        if isinstance(key, np.ndarray) and key.dtype == np.bool_ and key.shape == self.shape:
            hits = np.flatnonzero(key)
            if hits.size == 0:
                return np.empty(0)
            start, stop = int(hits[0]), int(hits[-1]) + 1
            return self._rows(start, stop)[key[start:stop]]
        if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
            if not -size <= key < size:
                raise IndexError(f"index {key} out of range for {size} samples")
            index = int(key) % size
            return self._rows(index, index + 1)[0]
        if isinstance(key, slice) and (key.step is None or key.step > 0):
            start, stop, step = key.indices(size)
            return self._rows(start, max(start, stop))[::step]
        return np.asarray(self)[key]

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        column = self._rows(0, self._recording.size)
        return column if dtype is None else column.astype(dtype)
