"""``hhmm infer``: per-frame states and posteriors of every level, as CSV."""

from __future__ import annotations

from ..activity.recognizer import (
    Recognizer,
)
from .common import (
    EXIT_OK,
    _check_against_model,
    _check_output_folder,
    _load_model,
    _predict,
    _read_data,
)
from .outputs import (
    atomic_directory,
)


def _cmd_infer(args) -> int:
    from ..activity.report import write_inference

    _check_output_folder(args.out, [args.model, args.data], args.force)
    rec = Recognizer(_load_model(args.model))
    seqs = _read_data(args.data)
    _check_against_model(seqs, rec, labels=False)
    preds = _predict(rec, seqs, args.quiet, "infer")
    states = {lv: rec.model.states(lv) for lv in rec.model.levels}
    with atomic_directory(args.out, args.force) as tmp:
        write_inference(tmp, seqs, preds, states, rec.independent(rec.top_level))
    for s, p in zip(seqs, preds, strict=True):
        print(f"{s['name']:<24} {len(p['task']):6d} frames   {rec.top_level} {p['sequence_task']}")
    print(f"per-frame results in {args.out}/")
    return EXIT_OK
