"""Spec reading at scale: an HHMM whose bottom level has N states (one cycle under one
parent), loaded, saved and loaded back from the model file.

    python benchmarks/bench_spec.py [N ...]      (default 1000 3000 10000)

Prints seconds per step; the cost grows with the allowed moves and with the level's
dense N x N table (filled once), not with Python loops over N^2 entries.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import dbn
import models  # noqa: F401  (registers kind: hhmm)


def chain_spec(n: int) -> dict:
    states = [f"s{i}" for i in range(n)]
    successors = {s: [states[(i + 1) % n]] for i, s in enumerate(states)}
    return {
        "kind": "hhmm",
        "levels": [
            {"name": "task", "states": ["A"], "grammar": {}},
            {
                "name": "prim",
                "states": states,
                "models": {"A": {"grammar": {"starts": [states[0]], "successors": successors}}},
            },
        ],
        "observations": {"x": {"type": "gaussian", "columns": ["x"]}},
    }


def main(sizes: list[int]) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "model.npz"
        for n in sizes:
            t0 = time.perf_counter()
            model = dbn.load(chain_spec(n))
            t1 = time.perf_counter()
            model.save(path)
            t2 = time.perf_counter()
            dbn.load_model(path)
            t3 = time.perf_counter()
            print(
                f"N = {n:6d}: load {t1 - t0:6.2f} s, save {t2 - t1:6.2f} s, "
                f"reload {t3 - t2:6.2f} s ({path.stat().st_size / 1e6:.1f} MB)"
            )


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [1000, 3000, 10000])
