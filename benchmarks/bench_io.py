"""Time the readers: a dataset folder of CSV sequences, and a BIF network.

The unit tests check what these readers return; how long they take is measured here
(the targets: 32 files of 300 rows in under 0.5 s, alarm.bif in under 0.1 s).

Run from the repository root::

    python benchmarks/bench_io.py
    python benchmarks/bench_io.py --files 64 --rows 600 --repeat 5
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_static import best_time  # noqa: E402  (median of repeated runs)

from dbn.readwrite import read_bif  # noqa: E402
from tracking.io import read_dataset, write_sequence  # noqa: E402
from tracking.scene import FEATURE_COLUMNS  # noqa: E402


def _table(rows: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    cols = {"frame": np.arange(rows)}
    cols.update({c: rng.standard_normal(rows) for c in FEATURE_COLUMNS})
    cols["object"] = np.array(["MUG"] * rows)
    cols["primitive"] = np.array(["LIFT"] * rows)
    return cols


def bench_dataset(files: int, rows: int, repeat: int) -> None:
    with tempfile.TemporaryDirectory() as folder:
        for k in range(files):
            write_sequence(Path(folder) / f"s_{k:03d}.csv", _table(rows, k))
        t = best_time(lambda: read_dataset(folder), repeat)
    print(
        f"read_dataset: {files} CSV files x {rows} rows in {t:.3f} s (target < 0.5 s for 32 x 300)"
    )


def bench_bif(repeat: int) -> None:
    text = (ROOT / "tests" / "data" / "bif" / "alarm.bif").read_text()
    t = best_time(lambda: read_bif(text), repeat)
    print(f"read_bif: alarm in {t:.4f} s (target < 0.1 s)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--files", type=int, default=32)
    parser.add_argument("--rows", type=int, default=300)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    bench_dataset(args.files, args.rows, args.repeat)
    bench_bif(args.repeat)
    return 0


if __name__ == "__main__":
    sys.exit(main())
