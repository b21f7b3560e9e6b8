"""``hhmm train``: fit a spec to a labelled dataset and save the model."""

from __future__ import annotations

import time
from pathlib import Path

import dbn

from ..activity.recognizer import (
    Recognizer,
)
from .common import (
    EXIT_OK,
    BadInput,
    _check_against_model,
    _check_model_target,
    _check_standardisable,
    _fit,
    _read_data,
    resolve_spec,
)


def _cmd_train(args) -> int:
    out = Path(args.out)
    spec = resolve_spec(args.spec)
    _check_model_target(out, [spec, args.data], args.force)
    try:
        rec = Recognizer(spec, top=args.top, hide=args.hide)
    except dbn.errors.ParameterError as exc:
        raise BadInput(f"--hide: {exc}") from None
    seqs = _read_data(args.data)
    _check_against_model(seqs, rec, labels=True)
    _check_standardisable(seqs, rec, str(args.data))
    start = time.perf_counter()
    _fit(rec, seqs, args, jobs=args.jobs)
    rec.model.metadata["trained_on"] = {
        "data": str(Path(args.data).resolve()),
        "sequences": [s.get("name") for s in seqs],
        "hidden": list(rec.hide),
    }
    rec.model.save(out)
    h = rec.model.history_
    print(
        f"trained on {len(seqs)} sequences in {time.perf_counter() - start:.1f} s: "
        f"{len(h) - 1} EM iterations, log-likelihood {h[-1]:.6g} -> {out}"
    )
    return EXIT_OK
