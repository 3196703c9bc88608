"""Cost per tick of recording a leader row in the control loop: the fixed-row binary
recorder (``--record``) against writing the same row as an MCAP JSON message, side by side.

    python bench/record_cost.py [--n 20000]

The MCAP figure is what a ``--record FILE.mcap`` in the loop would cost; ``teleop
export`` does that work after the run instead.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from tbps_teleop.leader.endpoint import FIELDS
from tbps_teleop.runtime.recording import Recorder


def row(k: int, dof: int) -> dict[str, object]:
    rng = np.random.default_rng(k)
    return {n: (rng.normal(size=dof) if per else float(rng.normal())) for n, per in FIELDS}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--dof", type=int, default=1)
    a = ap.parse_args()
    rows = [row(k, a.dof) for k in range(256)]
    fields = [(n, a.dof if per else 0) for n, per in FIELDS]
    tmp = Path(tempfile.mkdtemp())
    rec = Recorder(tmp / "x.rec", fields)
    t0 = time.perf_counter()
    for k in range(a.n):
        rec.append_row(rows[k % 256])
    t_rec = (time.perf_counter() - t0) / a.n
    rec.close()

    from mcap.writer import Writer

    with open(tmp / "x.mcap", "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("tick", "jsonschema", b'{"type": "object"}')
        ch = w.register_channel("/leader/tick", "json", sid)
        t0 = time.perf_counter()
        for k in range(a.n):
            r = rows[k % 256]
            msg = {
                n: ([x if math.isfinite(x) else None for x in v.tolist()] if isinstance(v, np.ndarray) else v)
                for n, v in r.items()
            }
            ns = time.time_ns()
            w.add_message(ch, ns, json.dumps(msg).encode(), ns, sequence=k)
        t_mcap = (time.perf_counter() - t0) / a.n
        w.finish()
    print(f"rows {a.n}, dof {a.dof}, {len(FIELDS)} fields")
    print(f"binary recorder append_row   {t_rec * 1e6:7.2f} µs/tick")
    print(f"MCAP JSON message in loop    {t_mcap * 1e6:7.2f} µs/tick ({t_mcap / t_rec:.1f}x)")


if __name__ == "__main__":
    main()
