"""Time exact static inference on the literature networks: our junction tree vs pgmpy.

For each network (default: alarm), and each fixed evidence set of
``benchmarks/make_pgmpy_reference.py``, it times "all single-node posterior marginals
given the evidence" in our engine (``dbn.load(spec).marginals(evidence)``) and in
pgmpy's exact inference (``VariableElimination``, one query per hidden node, which is
how pgmpy gets all marginals without building their joint; ``--bp`` adds pgmpy's
``BeliefPropagation``, off by default because its calibration of alarm took about
400 s and tens of GiB of address space here with pgmpy 1.1.2),
in the same process, and prints the ratios.  Model compilation (loading the spec,
building the junction tree) is timed separately and not counted in the query times.
Before timing it checks that both libraries agree to 1e-9.

It also compares with pyAgrum's C++ ``LazyPropagation`` (one engine, its evidence
replaced per set, every posterior read): per evidence set, and for all the sets
together against ours given them as one batch (``marginals([e1, e2, ...])``: the
compiled junction tree's plan runs once for every set; for alarm the query path is the
level-batched one of ``dbn/_levels.py``, a few numpy calls per level of the tree for
all the sets together; target <= 0.5 x pyAgrum), as CPU time.

Run from the repository root::

    python benchmarks/bench_static.py                  # alarm
    python benchmarks/bench_static.py asia child insurance alarm --repeat 20

pgmpy and pyAgrum are optional (``pip install pgmpy pyagrum``; pyagrum is in the
``test`` extra): without them only our own times are printed.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from make_pgmpy_reference import EVIDENCE  # noqa: E402  (the same fixed evidence sets)

from dbn.readwrite import read_bif  # noqa: E402


def best_time(fn: Callable[[], object], repeat: int) -> float:
    """Median of ``repeat`` runs after one warm-up (seconds)."""
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def ours(spec: dict):
    """Our engine, or None (with the reason) if ``dbn.load`` is not importable yet."""
    try:
        from dbn import load
    except ImportError as exc:
        return None, f"dbn.load is not available ({exc})"
    t0 = time.perf_counter()
    bn = load(spec)
    return (bn, time.perf_counter() - t0), None


def pgmpy_engines(path: Path, with_bp: bool):
    """pgmpy's model and exact inference engines, or None if pgmpy is not installed."""
    try:
        import pgmpy
        from pgmpy.inference import BeliefPropagation, VariableElimination
        from pgmpy.readwrite import BIFReader
    except ImportError:
        return None
    warnings.filterwarnings("ignore")
    model = BIFReader(str(path)).get_model()
    for cpd in model.get_cpds():  # rows renormalised, as our TabularCPD does
        cpd.values = cpd.values / cpd.values.sum(axis=0, keepdims=True)
    engines = {"version": pgmpy.__version__, "ve": VariableElimination(model)}
    if with_bp:
        t0 = time.perf_counter()
        engines["bp"] = BeliefPropagation(model)
        engines["bp"].calibrate()
        engines["compile_bp"] = time.perf_counter() - t0
    return engines


def cpu_time(fn: Callable[[], object], repeat: int) -> float:
    """Median process time of ``repeat`` runs after one warm-up (seconds): the CPU this
    process used, what counts on a shared machine."""
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        times.append(time.process_time() - t0)
    return statistics.median(times)


def pyagrum_engine(path: Path, ours):
    """pyAgrum's network with our CPD tables (its BIF reader rounds the numbers to
    single precision, 6e-8, which would hide any difference below that) and a
    LazyPropagation engine on it, or None if pyAgrum is not installed."""
    try:
        import pyagrum as gum
    except ImportError:
        return None
    bn = gum.loadBN(str(path))
    for name, cpd in ours.cpds.items():
        table = np.asarray(cpd.table).reshape(-1, cpd.card)
        cards = tuple(cpd.parent_cards)
        for k, row in enumerate(table):
            at = np.unravel_index(k, cards) if cards else ()
            bn.cpt(name)[{p: int(i) for p, i in zip(cpd.parents, at, strict=True)}] = row.tolist()
    return {"version": gum.__version__, "bn": bn, "lazy": gum.LazyPropagation(bn)}


def pyagrum_marginals(engine, nodes, evidence) -> dict[str, np.ndarray]:
    """Every posterior after the evidence is replaced and inference rerun."""
    engine.setEvidence(evidence)
    engine.makeInference()
    return {n: engine.posterior(n).toarray() for n in nodes}


def pgmpy_marginals(engine, nodes, evidence) -> dict[str, np.ndarray]:
    """One query per node: a multi-node query in pgmpy contracts to their joint first
    (tens of GiB on alarm), so per-node queries are its practical way to get them all."""
    return {
        n: engine.query([n], evidence=evidence or None, show_progress=False).values for n in nodes
    }


def run(net: str, repeat: int, with_bp: bool = False) -> None:
    path = ROOT / "tests" / "data" / "bif" / f"{net}.bif"
    spec = read_bif(path)
    cases = EVIDENCE.get(net, [{}])
    print(f"\n== {net}: {len(spec['nodes'])} nodes, {len(cases)} evidence sets")
    mine, why = ours(spec)
    pg = pgmpy_engines(path, with_bp)
    print(f"  ours: compile {mine[1] * 1e3:.1f} ms" if mine else f"  ours: skipped: {why}")
    if pg is None:
        print("  pgmpy: not installed (pip install pgmpy), skipped")
    elif "bp" in pg:
        print(f"  pgmpy {pg['version']}: BeliefPropagation calibrate {pg['compile_bp']:.1f} s")
    else:
        print(f"  pgmpy {pg['version']}")
    engines = [k for k in ("ve", "bp") if pg is not None and k in pg]
    header = f"  {'evidence':<46} {'ours ms':>9}"
    for k in engines:
        header += f" {'pgmpy ' + k.upper() + ' ms':>12} {k.upper() + '/ours':>8}"
    print(header)
    for evidence in cases:
        nodes = [n for n in spec["nodes"] if n not in evidence]
        label = ", ".join(f"{k}={v}" for k, v in evidence.items()) or "(none)"
        label = label if len(label) <= 46 else label[:43] + "..."
        row = f"  {label:<46}"
        t_ours = None
        if mine is not None:
            t_ours = best_time(lambda e=evidence: mine[0].marginals(e), repeat)
            row += f" {t_ours * 1e3:9.2f}"
        else:
            row += f" {'-':>9}"
        if pg is not None and mine is not None:
            ref = pgmpy_marginals(pg["ve"], nodes, evidence)
            m = mine[0].marginals(evidence)
            err = max(float(np.abs(np.asarray(m[n]) - ref[n]).max()) for n in nodes)
            if err > 1e-9:
                print(f"  WARNING: ours and pgmpy differ by {err:.2e} on {label}")
        for k in engines:
            # pgmpy is much slower: fewer repeats keep the run short
            t = best_time(
                lambda e=evidence, n=nodes, k=k: pgmpy_marginals(pg[k], n, e), max(1, repeat // 5)
            )
            row += f" {t * 1e3:12.2f}" + (f" {t / t_ours:7.1f}x" if t_ours else f" {'-':>8}")
        print(row)
    if mine is not None:
        compare_pyagrum(path, spec, mine[0], cases, repeat)


def compare_pyagrum(path: Path, spec: dict, bn, cases: list[dict], repeat: int) -> None:
    """Ours against pyAgrum's LazyPropagation on every evidence set (CPU times)."""
    ag = pyagrum_engine(path, bn)
    if ag is None:
        print("  pyAgrum: not installed (pip install pyagrum), skipped")
        return
    hidden = [[n for n in spec["nodes"] if n not in e] for e in cases]
    err = 0.0
    for e, nodes, m in zip(cases, hidden, bn.marginals(cases), strict=True):
        ref = pyagrum_marginals(ag["lazy"], nodes, e)
        err = max(err, max(float(np.abs(np.asarray(m[n]) - ref[n]).max()) for n in nodes))
    if err > 1e-9:
        print(f"  WARNING: ours and pyAgrum differ by {err:.2e}")

    def theirs():
        for e, nodes in zip(cases, hidden, strict=True):
            pyagrum_marginals(ag["lazy"], nodes, e)

    t_ag = cpu_time(theirs, repeat)
    t_loop = cpu_time(lambda: [bn.marginals(e) for e in cases], repeat)
    t_batch = cpu_time(lambda: bn.marginals(cases), repeat)
    print(
        f"  pyAgrum {ag['version']} LazyPropagation, all marginals x {len(cases)} evidence sets"
        f" (max |diff| {err:.1e}), CPU:"
    )
    print(f"    pyAgrum                          {t_ag * 1e3:8.2f} ms")
    print(
        f"    ours, one call per set           {t_loop * 1e3:8.2f} ms   ours / pyAgrum"
        f" {t_loop / t_ag:5.2f}"
    )
    print(
        f"    ours, the sets as one batch      {t_batch * 1e3:8.2f} ms   ours / pyAgrum"
        f" {t_batch / t_ag:5.2f} (target <= 0.5)"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("networks", nargs="*", default=["alarm"])
    parser.add_argument("--repeat", type=int, default=10, help="timed runs per query")
    parser.add_argument(
        "--bp", action="store_true", help="also time pgmpy's BeliefPropagation (slow to compile)"
    )
    args = parser.parse_args(argv)
    for net in args.networks:
        run(net, args.repeat, args.bp)
    print(
        "\npgmpy ratios > 1 mean our engine is faster (median of the timed runs, compile "
        "excluded); pyAgrum ratios are ours / theirs"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
