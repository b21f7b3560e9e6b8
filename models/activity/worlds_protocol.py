"""The cross-world protocol: the shipped recogniser and both baselines, world by world.

    python -m models.activity.worlds_protocol --dev 1-5 --report 11-20 [--jobs 2] [--out results.json] [--live]
        [--top supervised|unsupervised]

Seeds of one world share its grammars, habits, sensor and frame rate, so a choice
tuned on one seed and measured on another was tuned on the world it is measured on
(DESIGN.md, "Evaluating across worlds").  This script therefore works with whole
worlds (:mod:`tracking.worlds`): every world's dataset (8 tasks x 8 repetitions) is
simulated in memory; the spec (``specs/activity.yaml`` as shipped, trained with
every level's labels the world's data carry, ``--top supervised``; ``--top
unsupervised`` hides the task level from EM as the paper does; the CLI's EM
iterations) and the two baselines
(:mod:`models.activity.baselines`) are trained on repetitions 1-4 of every task and
tested on 5-8; a table per world and the mean and worst over the report worlds are
printed.

Development worlds (``--dev``) are the ones modelling decisions may be made on;
report worlds (``--report``) are the ones figures are reported on, and the script
refuses a world in both sets (never report a figure on the data you tuned on), and
world 0 (the original simulator, which the shipped spec was tuned on) as a report
world.  Which worlds were which, with a digest of each world's parameters, goes into
``--out`` (JSON).  Progress goes to stderr; the tables to stdout.  A world whose
training fails is named with its error and left out of the mean and worst (which say
over how many worlds they are).
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import copy
import hashlib
import json
import os
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

import dbn
import dbn.cpds
import dbn.errors

from .baselines import FramewiseGMM, TaskHMMs
from .live import format_live, format_live_summary, live_table, summarise_live
from .paper_protocol import PAPER
from .recognizer import DEFAULT_SPEC, Recognizer, as_columns, repetition_of

__all__ = [
    "parse_worlds",
    "check_world_sets",
    "simulate_world",
    "split_by_repetition_number",
    "evaluate_world",
    "summarise",
    "main",
]

#: EM iterations of ``hhmm train`` (models.cli.common.EM_ITERATIONS, not imported so
#: that this script does not pull in the command line)
EM_ITERATIONS = 10
#: the task labels of the training split given to EM (``supervised``) or hidden from it
#: (``unsupervised``, the paper).  Every world's dataset labels both levels, as the
#: baselines use them (the per-task HMMs train on each task's sequences), and with the
#: task hidden EM lets tasks whose grammars coincide absorb each other's training
#: sequences: dev worlds 1-16, task mean / worst 0.965 / 0.833 hidden, 0.974 / 0.883
#: given (world 13, whose pours and drinks share every primitive, 0.833 -> 0.993).
TOP = "supervised"
#: repetitions per task of a world's dataset (train on the first half, test on the rest)
REPS = 8
#: the figures of a world, in table order: (key, method label, accuracy attribute)
FIGURES = (
    ("hhmm", "HHMM", ("task", "primitive")),  # the training (--top) is in the header
    ("gmm", "frame-wise GMM per primitive", ("primitive",)),
    ("hmm", "one flat HMM per task", ("task",)),
)


class ProtocolError(ValueError):
    """Bad world sets (overlapping, empty, malformed)."""


# ------------------------------------------------------------------- world sets
def parse_worlds(text: str | None, option: str = "--worlds") -> list[int]:
    """World ids from ``"1-5"``, ``"1,3,7-9"`` (sorted, without repeats); None or ""
    gives []."""
    if not text:
        return []
    out: set[int] = set()
    for part in str(text).split(","):
        part = part.strip()
        lo, sep, hi = part.partition("-")
        try:
            a = int(lo)
            b = int(hi) if sep else a
        except ValueError:
            raise ProtocolError(
                f"{option}: {part!r} is not a world id or range (e.g. 3, 1-5, 1,3,7-9)"
            ) from None
        if a < 0 or b < a:
            raise ProtocolError(f"{option}: {part!r}: expected 0 <= first <= last")
        out.update(range(a, b + 1))
    return sorted(out)


def check_world_sets(dev: Sequence[int], report: Sequence[int]) -> None:
    """Refuse a world that is both a development and a report world, world 0 as a
    report world (the shipped spec was tuned on it), and no world at all."""
    if not dev and not report:
        raise ProtocolError("no worlds: give --dev and/or --report")
    both = sorted(set(dev) & set(report))
    if both:
        raise ProtocolError(
            f"worlds {', '.join(map(str, both))} are both development (--dev) and report "
            f"(--report) worlds: a figure is never reported on a world used for a decision"
        )
    if 0 in report:
        raise ProtocolError(
            "world 0 (the original simulator) cannot be a report world: specs/activity.yaml "
            "was tuned on it"
        )


def world_digest(params: dict) -> str:
    """A short id of a world's parameters (sha256 of their canonical JSON), so that a
    change in how :func:`tracking.worlds.draw_world` draws world W shows in the record."""
    text = json.dumps(params, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


# ------------------------------------------------------------------- data
def simulate_world(world_id: int, reps: int = REPS, seed: int = 0) -> tuple[list[dict], dict]:
    """A world's dataset in memory, as ``hhmm simulate --world W`` writes it.

    Returns
    -------
    sequences : list of dict
        Column mappings (features, ``task`` and ``primitive`` labels) with ``name``
        (``pour_01`` ...) and ``fps``, validated as the dataset readers validate files.
    params : dict
        The world's parameters (:meth:`tracking.worlds.World.to_dict`).
    """
    from tracking.io import sequence_from_columns
    from tracking.worlds import (
        _sequence_streams,
        draw_world,
        simulate_world_trajectories,
        world_features,
    )

    world = draw_world(world_id)
    seqs = []
    for name, traj in simulate_world_trajectories(world, reps, seed).items():
        rep = repetition_of(name) - 1
        # the sensor stream simulate_world_dataset uses, so the sequences are its own
        sensor_rng = _sequence_streams(seed, world, traj.task, rep)[1]
        table = world_features(traj, world, sensor_rng)
        cols = as_columns(sequence_from_columns(table, name=name, fps=world.fps))
        cols["fps"] = float(world.fps)
        seqs.append(cols)
    return seqs, world.to_dict()


def split_by_repetition_number(seqs: Sequence[dict], n_train: int) -> tuple[list[dict], list[dict]]:
    """Repetitions 1..n_train of every task for training, the others for testing.

    A sequence's task and repetition are read from its name (``pour_03``: task POUR,
    repetition 3), so the split cannot depend on the list's order.
    """
    train, test = [], []
    for s in seqs:
        rep = repetition_of(s.get("name"))
        if rep is None:
            raise ProtocolError(f"sequence {s.get('name')!r}: no repetition number in its name")
        (train if rep <= n_train else test).append(s)
    return train, test


# ------------------------------------------------------------------- one world
def _figures(ev) -> dict[str, float]:
    return {
        "task": float(ev.task_accuracy),
        "primitive": float(ev.primitive_accuracy),
        "sequence": float(ev.sequence_accuracy),
    }


def evaluate_world(
    world_id: int,
    spec: dict | str | os.PathLike = DEFAULT_SPEC,
    reps: int = REPS,
    max_iter: int = EM_ITERATIONS,
    seed: int = 0,
    keep: bool = False,
    live: bool = False,
    top: str = TOP,
) -> dict[str, Any]:
    """Simulate world ``world_id``, train on the first half of the repetitions of every
    task, test on the rest: the HHMM and both baselines.

    Parameters
    ----------
    top : {'supervised', 'unsupervised'}
        The HHMM's training: the task labels given to EM, or hidden (the paper's
        semi-supervised EM; :class:`~models.activity.recognizer.Recognizer`).
    keep : bool
        Also return the test sequences (``test``), the HHMM's per-frame predictions
        (``predictions``) and the evaluations (``evaluations``), which are not JSON.
    live : bool
        Also the HHMM's live table on the test split (``live``:
        :func:`models.activity.live.live_table`: filtered, fixed-lag 0.25 / 0.5 / 1 s
        and smoothed accuracy per level, detection latency, false switches, ECE).

    Returns
    -------
    dict
        ``world``, ``params`` (the world's parameters), ``params_id``, ``fps``,
        ``train`` / ``test`` (sequence names), ``frames``, per method (``hhmm``,
        ``gmm``, ``hmm``) ``{task, primitive, sequence}`` accuracies in [0, 1] (NaN
        where the method does not predict that level) and ``seconds`` per phase;
        ``error`` (a message) instead of the figures where training failed.
    """
    spec = dbn.read_spec(spec) if not isinstance(spec, dict) else spec
    t0 = time.perf_counter()
    seqs, params = simulate_world(world_id, reps, seed)
    train, test = split_by_repetition_number(seqs, reps // 2)
    out: dict[str, Any] = {
        "world": int(world_id),
        "params_id": world_digest(params),
        "params": params,
        "fps": params["fps"],
        "train": [s["name"] for s in train],
        "test": [s["name"] for s in test],
        "frames": {
            "train": int(sum(len(s["primitive"]) for s in train)),
            "test": int(sum(len(s["primitive"]) for s in test)),
        },
        "seconds": {"simulate": time.perf_counter() - t0},
    }
    nan = float("nan")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", dbn.cpds.DegenerateEMWarning)
        try:
            t = time.perf_counter()
            rec = Recognizer(copy.deepcopy(spec), top=top)
            rec.fit(train, max_iter=max_iter, seed=seed)
            out["seconds"]["hhmm_fit"] = time.perf_counter() - t
            out["em_iterations"] = len(rec.model.history_) - 1
            out["added_moves"] = len(getattr(rec.model, "added_moves_", None) or [])
            t = time.perf_counter()
            preds = rec.predict(test)
            ev = rec.evaluate(test, preds)
            out["seconds"]["hhmm_test"] = time.perf_counter() - t
            out["hhmm"] = _figures(ev)
            if live:
                t = time.perf_counter()
                out["live"] = live_table(rec, test, ev.accuracy)
                out["seconds"]["live"] = time.perf_counter() - t
            t = time.perf_counter()
            gmm = FramewiseGMM(copy.deepcopy(spec)).fit(train, max_iter=max_iter).evaluate(test)
            out["gmm"] = {**_figures(gmm), "task": nan, "sequence": nan}
            out["seconds"]["gmm"] = time.perf_counter() - t
            t = time.perf_counter()
            hmm = TaskHMMs(copy.deepcopy(spec)).fit(train, max_iter=max_iter).evaluate(test)
            out["hmm"] = {**_figures(hmm), "primitive": nan}
            out["seconds"]["hmm"] = time.perf_counter() - t
        except (dbn.errors.DBNError, np.linalg.LinAlgError, FloatingPointError) as exc:
            out["error"] = f"{type(exc).__name__}: {exc}"
    out["degenerate_em_warnings"] = sum(
        issubclass(w.category, dbn.cpds.DegenerateEMWarning) for w in caught
    )
    out["seconds"]["total"] = time.perf_counter() - t0
    if keep and "error" not in out:
        out["test_sequences"] = test
        out["predictions"] = preds
        out["evaluations"] = {"hhmm": ev, "gmm": gmm, "hmm": hmm}
    return out


# ------------------------------------------------------------------- aggregate
def summarise(results: Sequence[dict]) -> dict[str, Any]:
    """Mean and worst (minimum) of every method's figures over the worlds that
    trained, with the ids of those that did not.

    Returns
    -------
    dict
        ``worlds`` (ids used), ``failed`` (ids), and per method
        ``{figure: {"mean": float, "worst": float, "worst_world": int}}``.
    """
    ok = [r for r in results if "error" not in r]
    out: dict[str, Any] = {
        "worlds": [r["world"] for r in ok],
        "failed": [r["world"] for r in results if "error" in r],
    }
    for key, _, figures in FIGURES:
        out[key] = {}
        for fig in figures:
            vals = np.array([r[key][fig] for r in ok], float)
            if vals.size == 0:
                out[key][fig] = {"mean": float("nan"), "worst": float("nan"), "worst_world": None}
                continue
            i = int(np.nanargmin(vals)) if np.isfinite(vals).any() else 0
            out[key][fig] = {
                "mean": float(np.nanmean(vals)) if np.isfinite(vals).any() else float("nan"),
                "worst": float(vals[i]),
                "worst_world": ok[i]["world"],
            }
    live = summarise_live(results)  # with --live
    if live is not None:
        out["live"] = live
    return out


def _fmt(v: float) -> str:
    return f"{v:9.3f}" if np.isfinite(v) else f"{'':9s}"


def format_world(r: dict) -> str:
    """The table of one world (task / primitive / sequence accuracy per method)."""
    p = r["params"]
    head = (
        f"world {r['world']} ({p['fps']:g} fps, {p['hand']} hand, heading "
        f"{p['scene']['heading_degrees']:.0f} deg, quaternions {p['quaternions']['sign']}; "
        f"params {r['params_id']}): train {len(r['train'])} / test {len(r['test'])} sequences"
    )
    if "error" in r:
        return f"{head}\n  FAILED: {r['error']}"
    lines = [head, f"  {'':34s} {'task':>9s} {'primitive':>9s} {'sequences':>9s}"]
    for key, label, _ in FIGURES:
        f = r[key]
        lines.append(
            f"  {label:34s} {_fmt(f['task'])} {_fmt(f['primitive'])} {_fmt(f['sequence'])}"
        )
    if "live" in r:
        lines += format_live(r["live"])
    s = r["seconds"]
    lines.append(
        f"  seconds: simulate {s['simulate']:.1f}, HHMM fit {s['hhmm_fit']:.1f} "
        f"({r['em_iterations']} EM iterations) + test {s['hhmm_test']:.1f}, GMM {s['gmm']:.1f}, "
        f"HMMs {s['hmm']:.1f}; total {s['total']:.1f}"
    )
    return "\n".join(lines)


def format_summary(name: str, summary: dict, n_asked: int) -> str:
    """Mean and worst over a set of worlds."""
    used = summary["worlds"]
    lines = [
        f"{name} worlds {_ids(used)}: mean and worst over {len(used)} of {n_asked} worlds"
        + (f" (failed to train: {_ids(summary['failed'])})" if summary["failed"] else "")
    ]
    lines.append(f"  {'':34s} {'task':>17s} {'primitive':>17s}")
    lines.append(f"  {'':34s} {'mean':>8s} {'worst':>8s} {'mean':>8s} {'worst':>8s}")
    for key, label, figures in FIGURES:
        cells = []
        for fig in ("task", "primitive"):
            if fig in figures:
                m = summary[key][fig]
                cells.append(f"{m['mean']:8.3f} {m['worst']:8.3f}")
            else:
                cells.append(f"{'':17s}")
        lines.append(f"  {label:34s} {cells[0]} {cells[1]}")
    lines.append(
        f"  {'the paper (Tables IV, V; its own data)':34s} {PAPER['task']:8.2f} {'':8s} "
        f"{PAPER['primitive']:8.2f}"
    )
    if summary.get("live"):
        lines += format_live_summary(summary["live"])
    return "\n".join(lines)


def _ids(ids: Sequence[int]) -> str:
    return ", ".join(map(str, ids)) if ids else "none"


def _progress(msg: str) -> None:
    print(f"[worlds_protocol {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


_TRAINING = {
    "supervised": "task and primitive labels given in training",
    "unsupervised": "task level hidden in training",
}


def _run(args: tuple) -> dict[str, Any]:
    world, spec, reps, max_iter, seed, live, top = args
    _progress(f"world {world}: simulating and training (pid {os.getpid()})")
    start = time.perf_counter()
    options = {"live": True} if live else {}
    if top != TOP:
        options["top"] = top
    try:
        r = evaluate_world(world, spec, reps, max_iter, seed, **options)
    except Exception as exc:  # a bug, not bad data: still name it, keep the other worlds
        from tracking.worlds import draw_world

        params = draw_world(world).to_dict()
        r = {
            "world": int(world),
            "params_id": world_digest(params),
            "params": params,
            "fps": params["fps"],
            "train": [],
            "test": [],
            "error": f"internal error, {type(exc).__name__}: {exc}",
            "seconds": {"total": time.perf_counter() - start},
        }
    if "error" in r:
        _progress(f"world {world}: FAILED after {r['seconds']['total']:.1f} s: {r['error']}")
    else:
        _progress(
            f"world {world}: done in {r['seconds']['total']:.1f} s (HHMM task "
            f"{r['hhmm']['task']:.3f}, primitive {r['hhmm']['primitive']:.3f})"
        )
    return r


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) and not np.isfinite(x):
        return None  # JSON has no NaN
    return x


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(_jsonable(data), indent=1, allow_nan=False) + "\n")
    os.replace(tmp, path)  # never a half-written file over a good one


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m models.activity.worlds_protocol", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--dev", default="", help="development worlds, e.g. 1-5 or 1,3,7-9")
    parser.add_argument("--report", default="", help="report worlds, disjoint from --dev")
    parser.add_argument("--spec", default=str(DEFAULT_SPEC), help="spec (specs/activity.yaml)")
    parser.add_argument("--reps", type=int, default=REPS, help="repetitions per task (8)")
    parser.add_argument("--max-iter", type=int, default=EM_ITERATIONS, help="EM iterations (10)")
    parser.add_argument("--seed", type=int, default=0, help="simulation and EM seed (0)")
    parser.add_argument("--jobs", type=int, default=1, help="worlds evaluated in parallel (1)")
    parser.add_argument("--out", help="JSON results file")
    parser.add_argument(
        "--top",
        choices=("supervised", "unsupervised"),
        default=TOP,
        help=f"the HHMM's task labels given to EM or hidden from it as in the paper ({TOP})",
    )
    parser.add_argument(
        "--live",
        action="store_true",
        help="also the HHMM's live table on the test split (filtered, lag 0.25 / 0.5 / 1 s "
        "and smoothed accuracy, latency, false switches, ECE)",
    )
    args = parser.parse_args(argv)
    try:
        dev = parse_worlds(args.dev, "--dev")
        report = parse_worlds(args.report, "--report")
        check_world_sets(dev, report)
        if args.reps < 2 or args.reps % 2:
            raise ProtocolError(f"--reps: expected an even number >= 2, got {args.reps}")
        if args.max_iter < 1 or args.jobs < 1:
            raise ProtocolError("--max-iter and --jobs must be positive")
        out = Path(args.out) if args.out else None
        if out is not None and not out.parent.is_dir():
            raise ProtocolError(f"--out: folder {out.parent} does not exist")
        spec = dbn.read_spec(args.spec)
    except (ProtocolError, dbn.errors.DBNError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    worlds = dev + report
    _progress(
        f"development worlds {_ids(dev)}; report worlds {_ids(report)}; {args.reps} "
        f"repetitions per task (train 1-{args.reps // 2}, test {args.reps // 2 + 1}-{args.reps}); "
        f"EM {args.max_iter} iterations; {args.jobs} job(s)"
    )
    start = time.perf_counter()
    jobs = [(w, spec, args.reps, args.max_iter, args.seed, args.live, args.top) for w in worlds]
    if args.jobs > 1:
        with cf.ProcessPoolExecutor(min(args.jobs, len(jobs))) as pool:
            results = list(pool.map(_run, jobs))
    else:
        results = [_run(j) for j in jobs]
    wall = time.perf_counter() - start
    by_id = {r["world"]: r for r in results}
    print(
        f"cross-world protocol: {args.spec}, {_TRAINING[args.top]}, EM "
        f"{args.max_iter} iterations; per world 8 tasks x {args.reps} repetitions, train on "
        f"repetitions 1-{args.reps // 2}, test on {args.reps // 2 + 1}-{args.reps}"
    )
    print(f"development worlds: {_ids(dev)}\nreport worlds: {_ids(report)}\n")
    record: dict[str, Any] = {
        "spec": args.spec,
        "top": args.top,
        "max_iter": args.max_iter,
        "reps": args.reps,
        "train_repetitions": list(range(1, args.reps // 2 + 1)),
        "test_repetitions": list(range(args.reps // 2 + 1, args.reps + 1)),
        "seed": args.seed,
        "dev_worlds": dev,
        "report_worlds": report,
        "world_params_ids": {str(r["world"]): r["params_id"] for r in results},
        "wall_seconds": wall,
        "jobs": args.jobs,
        "live": bool(args.live),
    }
    for name, ids in (("development", dev), ("report", report)):
        if not ids:
            continue
        print(f"== {name} worlds ==")
        for w in ids:
            print(format_world(by_id[w]) + "\n")
        summary = summarise([by_id[w] for w in ids])
        print(format_summary(name, summary, len(ids)) + "\n")
        record[f"{name}_summary"] = summary
    record["worlds"] = [{k: v for k, v in r.items()} for r in results]
    print(f"wall time {wall:.1f} s for {len(worlds)} worlds with {args.jobs} job(s)")
    if out is not None:
        _write_json(out, record)
        _progress(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
