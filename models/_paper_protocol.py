"""The paper's evaluation on the simulator, with both baselines (a script).

    python -m models._paper_protocol [--reps 4] [--seed 0] [--max-iter 10] [--top unsupervised]

Simulates the 8 tasks x ``reps`` repetitions (tracking.world), trains on the first
half of the repetitions of every task, tests on the rest, and prints the HHMM's
Tables IV and V next to the frame-wise GMM and per-task HMM baselines, plus the
training time of the HHMM on all the sequences.
"""

from __future__ import annotations

import argparse
import tempfile
import time
import warnings

import dbn.cpds

from .baselines import FramewiseGMM, TaskHMMs
from .recognizer import Recognizer, load_sequences, split_by_repetition


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-iter", type=int, default=10)
    parser.add_argument("--top", default="unsupervised", choices=["unsupervised", "supervised"])
    parser.add_argument("--spec", default=None)
    parser.add_argument("--tables", action="store_true", help="print the confusion matrices")
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore", dbn.cpds.DegenerateEMWarning)
    from tracking.world import simulate_dataset

    with tempfile.TemporaryDirectory() as tmp:
        simulate_dataset(tmp, reps=args.reps, seed=args.seed)
        seqs = load_sequences(tmp)
    train, test = split_by_repetition(seqs)
    kw = {} if args.spec is None else {"spec": args.spec}
    out = {}
    rec = Recognizer(top=args.top, **kw).fit(train, max_iter=args.max_iter)
    ev = rec.evaluate(test)
    out["hhmm"] = ev
    print(
        f"HHMM ({args.top} top, {len(train)} training sequences, EM {len(rec.model.history_) - 1} "
        f"iterations in {rec.fit_time_:.1f} s)"
    )
    print(
        f"  task accuracy {ev.task_accuracy:.3f}  primitive accuracy {ev.primitive_accuracy:.3f}  "
        f"sequence accuracy {ev.sequence_accuracy:.3f}  (Viterbi: task {ev.viterbi_task_accuracy:.3f}, "
        f"primitive {ev.viterbi_primitive_accuracy:.3f});  the paper: task 0.91, primitive 0.88"
    )
    if args.tables:
        print(ev.format_table("task"))
        print(ev.format_table("primitive"))
    gmm = FramewiseGMM(**kw).fit(train, max_iter=args.max_iter)
    eg = gmm.evaluate(test)
    print(f"frame-wise GMM per primitive: primitive accuracy {eg.primitive_accuracy:.3f}")
    hmms = TaskHMMs(**kw).fit(train, max_iter=args.max_iter)
    eh = hmms.evaluate(test)
    print(
        f"one flat HMM per task: task accuracy {eh.task_accuracy:.3f}  "
        f"sequence accuracy {eh.sequence_accuracy:.3f}"
    )
    start = time.perf_counter()
    full = Recognizer(top=args.top, **kw).fit(seqs, max_iter=args.max_iter)
    seconds = time.perf_counter() - start
    frames = sum(len(s["primitive"]) for s in seqs)
    print(
        f"training on all {len(seqs)} sequences ({frames} frames, {frames / 30:.0f} s at 30 fps): "
        f"{seconds:.1f} s for {len(full.model.history_) - 1} EM iterations"
    )
    out.update(gmm=eg, task_hmms=eh, train_seconds=seconds)
    return out


if __name__ == "__main__":
    main()
