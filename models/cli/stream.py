"""``hhmm stream``: online recognition as frames arrive."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

import dbn

from ..activity.recognizer import Recognizer
from .common import EXIT_OK, BadInput, _load_model


def _cmd_stream(args) -> int:
    from tracking.io import read_metadata
    from tracking.stream import replay

    model = _load_model(args.model)
    rec = Recognizer(model)
    levels = model.levels
    states = {lv: model.states(lv) for lv in levels}
    scored = {lv: set(rec.labels(lv)) for lv in levels}  # independent states do not count
    online = model.online()
    fps = read_metadata(Path(args.file).parent)["fps"]  # what replay paces by
    frames = replay(args.file, realtime=not args.no_wait, speed=args.speed)
    right = {lv: [0, 0] for lv in levels}
    spent, n = 0.0, 0
    width = {lv: _width(states[lv]) for lv in levels}
    print(f"{'time':>8}  " + " ".join(f"{lv:<{width[lv][1]}}" for lv in levels) + " truth")
    for i, frame in frames:
        # the label columns named after the levels are the truth, not evidence
        labels = {lv: [frame.pop(lv, None)] for lv in levels}
        truth = {lv: t[0] for lv, t in rec.truth(labels).items()}
        t0 = time.perf_counter()
        try:
            beliefs = online.step(frame)
        except dbn.errors.DBNError as exc:
            raise BadInput(f"{args.file}: frame {i} (line {i + 2}): {exc}") from None
        spent += time.perf_counter() - t0
        n += 1
        for lv in levels:
            if truth[lv] in scored[lv]:
                guess = states[lv][int(beliefs[lv].argmax())]
                right[lv][0] += truth[lv] == guess
                right[lv][1] += 1
        if i % args.every == 0:
            shown = "/".join(str(truth[lv]) for lv in levels) if any(truth.values()) else ""
            beliefs_shown = " ".join(_belief(beliefs[lv], states[lv], *width[lv]) for lv in levels)
            print(f"{i / fps:>7.2f}s  {beliefs_shown} {shown}", flush=True)
    summary = f"streamed {n} frames; recognition {n / spent:.0f} frames/s" if spent else ""
    for lv in levels:
        ok, total = right[lv]
        if total:
            summary += f"; online {lv} accuracy {100 * ok / total:.1f} %"
    print(summary)
    return EXIT_OK


def _width(states: Sequence[str]) -> tuple[int, int]:
    """(name, column) widths of a level's belief column, sized from its longest state
    name so that the columns stay aligned (at least 8 and 26, the widths of short names).
    """
    longest = max(len(str(s)) for s in states)
    name = max(8, longest)
    # "BEST" padded, " 0.97", " (", the second name, " 0.02)"
    return name, max(26, name + 5 + 2 + longest + 6)


def _belief(p: np.ndarray, states: Sequence[str], name: int = 8, column: int = 26) -> str:
    """``BEST 0.97 (SECOND 0.02)``: the filtered belief's two most probable states,
    the best one's name padded to ``name`` characters, the whole to ``column``."""
    order = np.argsort(p)[::-1]
    text = f"{states[int(order[0])]:<{name}} {p[order[0]]:4.2f}"
    if len(p) > 1:
        text += f" ({states[int(order[1])]} {p[order[1]]:.2f})"
    return f"{text:<{column}}"
