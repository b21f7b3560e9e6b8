"""``hhmm stream``: online recognition as frames arrive."""

from __future__ import annotations

import re
import sys
import time
from collections import deque
from collections.abc import Sequence
from pathlib import Path

import numpy as np

import dbn

from ..activity.recognizer import Recognizer
from .common import EXIT_OK, BadInput, _load_model, _number


def _cmd_stream(args) -> int:
    from tracking.io import read_metadata
    from tracking.stream import replay

    model = _load_model(args.model)
    rec = Recognizer(model)
    levels = model.levels
    states = {lv: model.states(lv) for lv in levels}
    scored = {lv: set(rec.labels(lv)) for lv in levels}  # independent states do not count
    fps = read_metadata(Path(args.file).parent)["fps"]  # what replay paces by
    # --lag in seconds, as frames of this file: beliefs about frame i - lag after frame
    # i, given what has arrived by then (present: the features' look-ahead included)
    lag = int(round(args.lag * fps))
    online = model.online(lag=lag, fps=fps, present=True)
    frames = replay(args.file, realtime=not args.no_wait, speed=args.speed)
    right = {lv: [0, 0] for lv in levels}
    spent, n = 0.0, 0
    width = {lv: _width(states[lv]) for lv in levels}
    # the truths of the frames whose beliefs are still to come (at most lag + 1)
    pending: deque = deque()
    head = f"{'frame':>6} " if lag else ""
    # --commit: the top-level label a robot would hold (models.activity.live's
    # committed_labels, frame by frame: the first frame's argmax, then the argmax of
    # each frame whose largest belief reaches the threshold)
    top = levels[0]
    held: list = [None, [0, 0]]  # the held label, [right, scored]
    held_head = f" {'held':<{width[top][0]}}" if args.commit is not None else ""
    print(
        head
        + f"{'time':>8}  "
        + " ".join(f"{lv:<{width[lv][1]}}" for lv in levels)
        + held_head
        + " truth"
    )

    def show(beliefs) -> None:
        j, truth = pending.popleft()
        for lv in levels:
            if truth[lv] in scored[lv]:
                guess = states[lv][int(beliefs[lv].argmax())]
                right[lv][0] += truth[lv] == guess
                right[lv][1] += 1
        held_shown = ""
        if args.commit is not None:
            if held[0] is None or beliefs[top].max() >= args.commit:
                held[0] = states[top][int(beliefs[top].argmax())]
            if truth[top] in scored[top]:
                held[1][0] += truth[top] == held[0]
                held[1][1] += 1
            held_shown = f" {held[0]:<{width[top][0]}}"
        if j % args.every == 0:
            shown = "/".join(str(truth[lv]) for lv in levels) if any(truth.values()) else ""
            beliefs_shown = " ".join(_belief(beliefs[lv], states[lv], *width[lv]) for lv in levels)
            index = f"{j:>6} " if lag else ""
            print(f"{index}{j / fps:>7.2f}s  {beliefs_shown}{held_shown} {shown}", flush=True)

    known = list(online.sequence_values)  # the sequence observations entered so far
    for i, frame in frames:
        if i == 0 and online.delay:  # on stderr, so that stdout stays one line per frame
            print(_look_ahead_note(online, fps), file=sys.stderr)
        # the label columns named after the levels are the truth, not evidence
        labels = {lv: [frame.pop(lv, None)] for lv in levels}
        pending.append((i, {lv: t[0] for lv, t in rec.truth(labels).items()}))
        t0 = time.perf_counter()
        try:
            beliefs = online.step(frame)
        except dbn.errors.DBNError as exc:
            text = re.sub(r"^frame \d+: ", "", str(exc))  # the frame, said once with its line
            raise BadInput(f"{args.file}: frame {i} (line {i + 2}): {text}") from None
        spent += time.perf_counter() - t0
        n += 1
        if online.sequence_values != known:
            known = list(online.sequence_values)
            _print_entered(online, i)
        if beliefs is not None:  # None: the first lag frames, nothing lag frames back yet
            show(beliefs)
    t0 = time.perf_counter()
    rest = online.flush()  # the last lag frames, smoothed on the whole file
    spent += time.perf_counter() - t0
    for beliefs in rest:
        show(beliefs)
    summary = f"streamed {n} frames; recognition {n / spent:.0f} frames/s" if spent else ""
    what = f"lag {args.lag:g} s ({lag} frames)" if lag else "online"
    for lv in levels:
        ok, total = right[lv]
        if total:
            summary += f"; {what} {lv} accuracy {100 * ok / total:.1f} %"
    if args.commit is not None and held[1][1]:
        ok, total = held[1]
        summary += f"; held {top} (belief >= {args.commit:g}) accuracy {100 * ok / total:.1f} %"
    print(summary)
    return EXIT_OK


def _look_ahead_note(online, fps: float) -> str:
    """What features that look ahead do to the beliefs printed for a frame."""
    d = online.delay
    head = f"the features look {d} frame(s) ({d / fps:.2f} s) ahead: "
    if online.ahead:
        return head + (
            "each frame's belief is predicted from the evidence up to "
            f"{online.ahead} frame(s) before it"
        )
    return head + f"the lag smooths over {online.lag - d} frame(s) of evidence after each frame"


def _print_entered(online, frame: int) -> None:
    """Say which sequence observations (the object class) the stream has entered."""
    entered = [
        f"{obs.name} {obs.states[v]}"
        for obs, v in zip(online.sequence_observations, online.sequence_values, strict=True)
        if v >= 0
    ]
    top = online.model.levels[0]
    # on stderr, so that stdout stays one line per frame
    print(f"frame {frame}: entered {', '.join(entered)} on the {top} choice", file=sys.stderr)


#: hhmm stream --lag: seconds of fixed lag (0: filtered beliefs)
_lag_seconds = _number(
    float, lambda v: bool(np.isfinite(v) and 0 <= v <= 3600), "a lag between 0 and 3600 seconds"
)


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
