"""Per-tick recordings of the live processes: append-only, crash tolerant, one-call load.

File layout (``docs/protocol.md``): one JSON header line, then fixed-size rows of
little-endian float64::

    {"format": "tbps-teleop-recording", "version": 1, "fields": [[name, width], ...],
     "meta": {"role", "session", "run", "clock": {"epoch_s", "monotonic_s"}, "config"}}\\n
    <row 0><row 1>...

Times: ``t`` is the nominal tick time, ``wall`` the machine's monotonic clock;
:func:`epoch` maps ``wall`` to seconds since the epoch (the machine's wall clock) and
:func:`peer_clock` to the peer's monotonic clock (the ``clock_offset`` estimated from the
echo stamps, :mod:`tbps_teleop.runtime.timesync`), so two machines' files align either way.
:func:`to_dataframe` gives a pandas table (the ``pandas`` extra); :func:`sessions` finds
the leader and follower files of runs on disk.

Rows are buffered and written every ``flush_interval`` seconds (and on close) by a
writer thread, so the control loop never waits for the disk and a process killed with
SIGKILL loses at most the last interval; a trailing partial row is
ignored by :func:`load`. SIGTERM/SIGINT close the recorder: nothing is lost.
"""

from __future__ import annotations

import json
import os
import queue
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = "tbps-teleop-recording"


class Recorder:
    """Buffered writer of fixed-layout rows; the disk is written by a background thread.

    Rows go into a preallocated block; every ``flush_interval`` seconds (and when the
    block is full) the block is handed to a writer thread that writes and fsyncs it, so
    the control loop never waits for the disk.

    Args:
        path: Output file (created or truncated).
        fields: ``(name, width)`` pairs; a row is the concatenation of the fields.
            Width 0 is a scalar (one column, loaded 1-D); width ≥ 1 loads as
            ``(rows, width)``.
        meta: Free-form JSON-serialisable metadata for the header.
        flush_interval: Seconds between writes to disk.
        block: Rows per block.
        before_write: Called on the writer thread before each write (e.g. a
            :class:`tbps_teleop.runtime.realtime.ThreadRaiser`).
    """

    def __init__(
        self,
        path: str | Path,
        fields: Sequence[tuple[str, int]],
        meta: Mapping[str, Any] | None = None,
        flush_interval: float = 0.5,
        block: int = 1024,
        before_write: Callable[[], None] | None = None,
    ) -> None:
        self.path = Path(path)
        self._before_write = before_write
        self.fields = [(str(n), int(w)) for n, w in fields]
        self.width = sum(max(w, 1) for _, w in self.fields)
        self._slots: list[tuple[str, int, int]] = []  # (name, first column, width or 0)
        col = 0
        for n, w in self.fields:
            self._slots.append((n, col, w))
            col += max(w, 1)
        header = {"format": FORMAT, "version": 1, "fields": self.fields, "meta": dict(meta or {})}
        self._f = open(self.path, "wb")  # noqa: SIM115 - kept open for the process lifetime
        self._f.write((json.dumps(header) + "\n").encode())
        self._f.flush()
        self._block = block
        self._buf = np.zeros((block, self.width))
        self._n = 0
        self.rows = 0
        self.flush_interval = flush_interval
        self._last_flush = time.monotonic()
        self._queue: queue.Queue[np.ndarray | None] = queue.Queue()
        self._writer = threading.Thread(target=self._write_loop, name="recorder", daemon=True)
        self._writer.start()

    def append(self, values: Sequence[float] | np.ndarray) -> None:
        """Add one row (length ``width``)."""
        self._buf[self._n] = values
        self._next()

    def append_row(self, row: Mapping[str, Any]) -> None:
        """Add one row given as ``{field: scalar or per-DoF values}`` (written in place)."""
        buf = self._buf[self._n]
        for name, col, w in self._slots:
            if w:
                buf[col : col + w] = row[name]
            else:
                buf[col] = row[name]
        self._next()

    def _next(self) -> None:
        self._n += 1
        self.rows += 1
        if self._n == self._block or time.monotonic() - self._last_flush >= self.flush_interval:
            self._hand_over()

    def _hand_over(self) -> None:
        if self._n:
            self._queue.put(self._buf[: self._n])
            self._buf = np.zeros((self._block, self.width))
            self._n = 0
        self._last_flush = time.monotonic()

    def _write_loop(self) -> None:
        while True:
            rows = self._queue.get()
            try:
                if rows is None:
                    return
                if self._before_write is not None:
                    self._before_write()
                self._f.write(rows.astype("<f8").tobytes())
                self._f.flush()
                os.fsync(self._f.fileno())
            finally:
                self._queue.task_done()

    def flush(self) -> None:
        """Write every row so far to the file and the OS (waits for the writer)."""
        self._hand_over()
        self._queue.join()

    def close(self) -> None:
        """Write everything and close; safe to call twice."""
        if self._f.closed:
            return
        self._hand_over()
        self._queue.put(None)
        self._writer.join()
        self._f.close()


def load(path: str | Path) -> dict[str, Any]:
    """Load a recording: ``{field: array}`` (scalars ``(rows,)``, per-DoF
    ``(rows, dof)``) plus ``"meta"`` (the header's metadata).

    Raises:
        ValueError: not a recording (names the file).
    """
    p = Path(path)
    with open(p, "rb") as f:
        line = f.readline()
        try:
            header = json.loads(line)
        except ValueError:
            raise ValueError(f"{p}: not a {FORMAT} file") from None
        if not isinstance(header, dict) or header.get("format") != FORMAT:
            raise ValueError(f"{p}: not a {FORMAT} file")
        raw = f.read()
    fields = [(str(n), int(w)) for n, w in header["fields"]]
    width = sum(max(w, 1) for _, w in fields)
    rows = len(raw) // (8 * width)
    data = np.frombuffer(raw[: rows * 8 * width], dtype="<f8").reshape(rows, width)
    out: dict[str, Any] = {"meta": header.get("meta", {})}
    col = 0
    for name, w in fields:
        out[name] = data[:, col] if w == 0 else data[:, col : col + w]
        col += max(w, 1)
    return out


def epoch(rec: Mapping[str, Any]) -> np.ndarray:
    """Each row's ``wall`` time as seconds since the epoch on the recording machine's
    wall clock: ``epoch_s + (wall − monotonic_s)`` from the header's ``clock``.

    Raises:
        ValueError: the recording carries no clock stamp (written before they existed).
    """
    clock = rec["meta"].get("clock")
    if not isinstance(clock, dict) or "epoch_s" not in clock or "monotonic_s" not in clock:
        raise ValueError("recording has no clock stamp (meta.clock): record it again to get epoch times")
    return float(clock["epoch_s"]) + (np.asarray(rec["wall"], float) - float(clock["monotonic_s"]))


def peer_clock(rec: Mapping[str, Any]) -> np.ndarray:
    """Each row's ``wall`` time on the peer's monotonic clock, ``wall + clock_offset``
    (the offset held forward from its first estimate, back-filled before it; NaN if there
    was never one). The follower's rows on the leader's clock, or the other way round.
    """
    off = np.asarray(rec.get("clock_offset", np.full(len(rec["wall"]), np.nan)), float)
    ok = np.isfinite(off)
    if not ok.any():
        return np.full(len(off), np.nan)
    idx = np.where(ok, np.arange(len(off)), 0)
    np.maximum.accumulate(idx, out=idx)
    filled = off[idx]
    filled[: int(np.argmax(ok))] = off[ok][0]
    return np.asarray(rec["wall"], float) + filled


def columns(rec: Mapping[str, Any], prefix: str | None = None) -> Iterator[tuple[str, np.ndarray]]:
    """Flat ``(name, values)`` columns of a recording: ``<prefix>.<series>`` for a
    scalar series, ``<prefix>.<series>[i]`` for axis i of a per-DoF one (the naming of
    every flat table: CSV, data frames; ``prefix`` defaults to the recording's role)."""
    pre = prefix if prefix is not None else str(rec["meta"].get("role", ""))
    for name, v in rec.items():
        if name == "meta":
            continue
        head = f"{pre}.{name}" if pre else name
        if v.ndim == 1:
            yield head, v
        else:
            for i in range(v.shape[1]):
                yield f"{head}[{i}]", v[:, i]


def to_dataframe(rec: Mapping[str, Any] | str | Path) -> Any:
    """A recording (or its path) as a ``pandas.DataFrame``: one row per tick, the flat
    columns of :func:`columns` plus ``<role>.epoch`` (s since the epoch) when the file
    carries a clock stamp; the index is the nominal tick time ``<role>.t``, s.

    Raises:
        ImportError: pandas is not installed (``pip install 'tbps-teleop[pandas]'``).
    """
    try:
        import pandas as pd
    except ImportError:  # an optional extra
        raise ImportError("to_dataframe needs pandas: pip install 'tbps-teleop[pandas]'") from None
    r = load(rec) if isinstance(rec, (str, Path)) else rec
    role = str(r["meta"].get("role", ""))
    cols = dict(columns(r))
    if isinstance(r["meta"].get("clock"), dict):
        cols[f"{role}.epoch"] = epoch(r)
    index = cols.pop(f"{role}.t")
    return pd.DataFrame(cols, index=pd.Index(index, name=f"{role}.t"))


def sessions(paths: Sequence[str | Path], flag: str, most: int | None = None) -> list[dict[str, dict[str, Any]]]:
    """The runs named by ``paths``: each directory (with ``leader.rec`` / ``follower.rec``,
    as ``teleop demo --record`` and ``teleop study`` write them) is one run, loose
    recording files together form one. Each run is its recordings by role (from each
    file's header).

    Raises:
        ValueError: a path that does not exist or is not a recording, a role twice in
            one run, fewer than two rows, or more than ``most`` runs (``flag`` names the
            option in the message).
    """
    groups: list[list[Path]] = []
    loose: list[Path] = []
    for raw in paths:
        p = Path(raw)
        if p.is_dir():
            found = [p / f"{r}.rec" for r in ("leader", "follower") if (p / f"{r}.rec").is_file()]
            if not found:
                raise ValueError(f"{flag} {p}: no leader.rec or follower.rec in the directory")
            groups.append(found)
        elif p.is_file():
            loose.append(p)
        else:
            raise ValueError(f"{flag} {p}: no such file or directory")
    if loose:
        groups.append(loose)
    if most is not None and len(groups) > most:
        raise ValueError(f"{flag}: {len(groups)} runs given, at most {most}")
    return [_run(g, flag) for g in groups]


def _run(files: list[Path], flag: str) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for f in files:
        try:
            rec = load(f)
        except (ValueError, OSError) as e:
            raise ValueError(f"{flag} {f}: {e}") from None
        role = str(rec["meta"].get("role", ""))
        if role not in ("leader", "follower"):
            raise ValueError(f"{flag} {f}: role {role!r} is not leader or follower")
        if role in out:
            raise ValueError(f"{flag} {f}: a second {role} recording in one run")
        if len(rec["wall"]) < 2:
            raise ValueError(f"{flag} {f}: fewer than two rows")
        rec["meta"]["path"] = str(f)
        out[role] = rec
    return out
