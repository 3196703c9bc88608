"""Per-tick recordings of the live processes: append-only, crash tolerant, one-call load.

File layout (``docs/protocol.md``): one JSON header line, then fixed-size rows of
little-endian float64::

    {"format": "tbps-teleop-recording", "version": 1, "fields": [[name, width], ...],
     "meta": {...}}\\n
    <row 0><row 1>...

Rows are buffered and written every ``flush_interval`` seconds (and on close), so a
process killed with SIGKILL loses at most the last interval; a trailing partial row is
ignored by :func:`load`. SIGTERM/SIGINT close the recorder: nothing is lost.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = "tbps-teleop-recording"


class Recorder:
    """Buffered writer of fixed-layout rows.

    Args:
        path: Output file (created or truncated).
        fields: ``(name, width)`` pairs; a row is the concatenation of the fields.
            Width 0 is a scalar (one column, loaded 1-D); width ≥ 1 loads as
            ``(rows, width)``.
        meta: Free-form JSON-serialisable metadata for the header.
        flush_interval: Seconds between writes to disk.
    """

    def __init__(
        self,
        path: str | Path,
        fields: Sequence[tuple[str, int]],
        meta: Mapping[str, Any] | None = None,
        flush_interval: float = 0.5,
    ) -> None:
        self.path = Path(path)
        self.fields = [(str(n), int(w)) for n, w in fields]
        self.width = sum(max(w, 1) for _, w in self.fields)
        header = {"format": FORMAT, "version": 1, "fields": self.fields, "meta": dict(meta or {})}
        self._f = open(self.path, "wb")  # noqa: SIM115 - kept open for the process lifetime
        self._f.write((json.dumps(header) + "\n").encode())
        self._f.flush()
        self._buf = np.zeros((1024, self.width))
        self._n = 0
        self.rows = 0
        self.flush_interval = flush_interval
        self._last_flush = time.monotonic()

    def append(self, values: Sequence[float] | np.ndarray) -> None:
        """Add one row (length ``width``); writes to disk when the interval elapsed."""
        if self._n == len(self._buf):
            self._buf = np.concatenate([self._buf, np.zeros_like(self._buf)])
        self._buf[self._n] = values
        self._n += 1
        self.rows += 1
        if time.monotonic() - self._last_flush >= self.flush_interval:
            self.flush()

    def flush(self) -> None:
        """Write buffered rows to the file and the OS."""
        if self._n:
            self._f.write(self._buf[: self._n].astype("<f8").tobytes())
            self._n = 0
        self._f.flush()
        os.fsync(self._f.fileno())
        self._last_flush = time.monotonic()

    def close(self) -> None:
        """Flush and close; safe to call twice."""
        if not self._f.closed:
            self.flush()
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
