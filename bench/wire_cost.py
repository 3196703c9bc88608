"""Cost per packet of the wire format: version 2 (tag + fixed-layout array) against
version 1 (msgpack map, no tag) loaded from an older commit, side by side in one run.

    python bench/wire_cost.py [--baseline 8c25514] [--n 50000]
"""

from __future__ import annotations

import argparse
import collections
import importlib.util
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from tbps_teleop.core.messages import F2L, L2F
from tbps_teleop.runtime.auth import Authenticator
from tbps_teleop.runtime.wire import Receiver, decode, encode, encode_body

ROOT = Path(__file__).resolve().parents[1]


def old_wire(rev: str) -> object:
    """The wire module of commit ``rev`` (``teleop/wire.py`` before the package took its
    one import root), imported as a separate module against this tree's messages."""
    src = subprocess.run(
        ["git", "show", f"{rev}:teleop/wire.py"], cwd=ROOT, check=True, capture_output=True, text=True
    ).stdout
    src = src.replace("from teleop.stabilizers.base import F2L, L2F", "from tbps_teleop.core.messages import F2L, L2F")
    path = Path(tempfile.mkdtemp()) / "wire_v1.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("wire_v1", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["wire_v1"] = mod  # dataclasses look their module up while being defined
    spec.loader.exec_module(mod)
    # Version 1 carried four l2f signals (no leader position).
    mod.L2F = collections.namedtuple("L2F", "v e_in e_hand e_lc")  # type: ignore[attr-defined]
    mod.SIGNALS = {"l2f": mod.L2F._fields, "f2l": ("f", "e_ret")}  # type: ignore[attr-defined]
    return mod


def per_call(f: Callable[[int], object], n: int) -> float:
    """Median over 5 rounds of the time per call, µs."""
    rounds = []
    for _ in range(5):
        t = time.perf_counter()
        for i in range(n):
            f(i)
        rounds.append((time.perf_counter() - t) / n * 1e6)
    return float(np.median(rounds))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--baseline", default="8c25514", help="commit with protocol version 1")
    p.add_argument("--n", type=int, default=50_000)
    a = p.parse_args()
    v1 = old_wire(a.baseline)
    auth = Authenticator("bench", bytes(range(32)))
    one = np.ones(1)
    sig2 = L2F(one, one, one, one, one)  # v2: v, e_in, e_hand, e_lc, x
    sig1 = (one,) * 4  # v1: v, e_in, e_hand, e_lc
    echo = (0.5, 1e-4)
    body = encode_body("l2f", 1, 5, 1.0, 1e-3, sig2, echo)
    pkt = auth.seal("l2f", body)
    old = v1.encode("l2f", 1, 5, 1.0, 1e-3, sig1, echo)  # type: ignore[attr-defined]
    pk2 = [encode(auth, "l2f", 1, i, 1.0, 1e-3, sig2, echo) for i in range(a.n)]
    pk1 = [v1.encode("l2f", 1, i, 1.0, 1e-3, sig1, echo) for i in range(a.n)]  # type: ignore[attr-defined]
    rows = [
        (
            "encode (l2f, 1 DoF)",
            per_call(lambda i: v1.encode("l2f", 1, i, 1.0, 1e-3, sig1, echo), a.n),  # type: ignore[attr-defined]
            per_call(lambda i: encode(auth, "l2f", 1, i, 1.0, 1e-3, sig2, echo), a.n),
        ),
        ("  of which the tag", None, per_call(lambda i: auth.tag("l2f", body), a.n)),
        (
            "decode + validate",
            per_call(lambda i: v1.decode(old, "l2f", 1), a.n),  # type: ignore[attr-defined]
            per_call(lambda i: decode(body, "l2f", 1), a.n),
        ),
        ("  tag check", None, per_call(lambda i: auth.open("l2f", pkt), a.n)),
        ("receiver offer (check, decode, rule)", None, None),
    ]
    r1 = v1.Receiver("l2f", 1)  # type: ignore[attr-defined]
    r2 = Receiver("l2f", 1, auth)
    t1 = per_call(lambda i: r1.offer(pk1[i], i * 1e-3), a.n)
    t2 = per_call(lambda i: r2.offer(pk2[i], i * 1e-3), a.n)
    rows[-1] = ("receiver offer (check, decode, rule)", t1, t2)
    f2l = F2L(one, one)
    print(f"# wire cost per packet, µs (median of 5 × {a.n:,}); v1 = {a.baseline}, v2 = this tree\n")
    print("| step | v1 (map, no tag) | v2 (tag + array) |")
    print("|---|---:|---:|")
    for name, x1, x2 in rows:
        print(f"| {name} | {'–' if x1 is None else f'{x1:.2f}'} | {'–' if x2 is None else f'{x2:.2f}'} |")
    size2 = (len(pkt), len(encode(auth, "f2l", 1, 5, 1.0, 1e-3, f2l, echo)))
    size1 = (len(old), len(v1.encode("f2l", 1, 5, 1.0, 1e-3, f2l, echo)))  # type: ignore[attr-defined]
    print(f"\npacket size, bytes (l2f / f2l, 1 DoF, with echo): v1 {size1[0]} / {size1[1]}, v2 {size2[0]} / {size2[1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
