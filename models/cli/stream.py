"""``hhmm stream``: online recognition as frames arrive."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

import dbn

from ..activity.recognizer import (
    TASK_INDEPENDENT,
    Recognizer,
    top_truth,
)
from .common import EXIT_OK, BadInput, _load_model


def _cmd_stream(args) -> int:
    from tracking.io import read_metadata
    from tracking.stream import replay

    model = _load_model(args.model)
    rec = Recognizer(model)
    top_states, bottom_states = model.states(rec.top_level), model.states(rec.bottom_level)
    online = model.online()
    fps = read_metadata(Path(args.file).parent)["fps"]  # what replay paces by
    frames = replay(args.file, realtime=not args.no_wait, speed=args.speed)
    right = {"task": [0, 0], "primitive": [0, 0]}
    spent, n = 0.0, 0
    print(f"{'time':>8}  {rec.top_level:<26} {rec.bottom_level:<26} truth")
    for i, frame in frames:
        truth_p = frame.pop("primitive", None)
        truth_t = frame.pop("task", None)
        t0 = time.perf_counter()
        try:
            beliefs = online.step(frame)
        except dbn.errors.DBNError as exc:
            raise BadInput(f"{args.file}: frame {i} (line {i + 2}): {exc}") from None
        spent += time.perf_counter() - t0
        n += 1
        pt, pb = beliefs[rec.top_level], beliefs[rec.bottom_level]
        guess_t, guess_p = top_states[int(pt.argmax())], bottom_states[int(pb.argmax())]
        truth_top = top_truth([truth_p], truth_t)[0] if truth_p else None
        for key, truth, guess in (("task", truth_top, guess_t), ("primitive", truth_p, guess_p)):
            if truth is not None and (key == "primitive" or truth not in TASK_INDEPENDENT):
                right[key][0] += truth == guess
                right[key][1] += 1
        if i % args.every == 0:
            shown = f"{truth_top}/{truth_p}" if truth_p else ""
            print(
                f"{i / fps:>7.2f}s  {_belief(pt, top_states)} {_belief(pb, bottom_states)} {shown}",
                flush=True,
            )
    summary = f"streamed {n} frames; recognition {n / spent:.0f} frames/s" if spent else ""
    for key in ("task", "primitive"):
        ok, total = right[key]
        if total:
            summary += f"; online {key} accuracy {100 * ok / total:.1f} %"
    print(summary)
    return EXIT_OK


def _belief(p: np.ndarray, states: Sequence[str]) -> str:
    """``BEST 0.97 (SECOND 0.02)``: the filtered belief's two most probable states."""
    order = np.argsort(p)[::-1]
    text = f"{states[int(order[0])]:<8} {p[order[0]]:4.2f}"
    if len(p) > 1:
        text += f" ({states[int(order[1])]} {p[order[1]]:.2f})"
    return f"{text:<26}"
