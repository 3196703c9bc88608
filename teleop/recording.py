"""Per-tick recordings of the live processes: append-only, crash tolerant, one-call load.

File layout (``docs/protocol.md``): one JSON header line, then fixed-size rows of
little-endian float64::

    {"format": "tbps-teleop-recording", "version": 1, "fields": [[name, width], ...],
     "meta": {...}}\\n
    <row 0><row 1>...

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
from collections.abc import Mapping, Sequence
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
    """

    def __init__(
        self,
        path: str | Path,
        fields: Sequence[tuple[str, int]],
        meta: Mapping[str, Any] | None = None,
        flush_interval: float = 0.5,
        block: int = 1024,
    ) -> None:
        self.path = Path(path)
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
