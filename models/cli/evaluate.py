"""``hhmm evaluate``: the paper's tables, live and segmentation metrics, a report folder."""

from __future__ import annotations

import argparse
import contextlib
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..activity.recognizer import (
    Recognizer,
)
from .common import (
    EXIT_OK,
    BadInput,
    _bar,
    _check_against_model,
    _check_output_folder,
    _load_model,
    _predict,
    _print_tables,
    _read_data,
    log,
)
from .outputs import (
    atomic_directory,
)

#: hhmm evaluate --lags: the fixed lags (seconds) evaluated by default
DEFAULT_LAGS = (0.25, 0.5, 1.0)


def _lags(text: str) -> tuple[float, ...]:
    """``--lags 0.25,0.5,1``: distinct lags in seconds, each in [0, 3600]."""
    out = []
    for part in text.split(","):
        try:
            value = float(part)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and 0 <= value <= 3600):
            raise argparse.ArgumentTypeError(
                f"expected comma-separated lags in seconds between 0 and 3600, got {text!r}"
            )
        if value not in out:
            out.append(value)
    return tuple(out)


def _evaluate_and_report(
    rec: Recognizer,
    seqs: list[dict[str, Any]],
    report: str | os.PathLike,
    quiet: bool,
    in_place: bool = False,
    force: bool = False,
    lags: Sequence[float] = DEFAULT_LAGS,
    timelines: bool = True,
    **extra: Any,
):
    """Predict, evaluate (offline, live at the fixed ``lags`` in seconds, and as
    segmentations) and write the report folder; returns (Evaluation, LiveEvaluation).

    The folder is replaced atomically, unless ``in_place`` (it is already a temporary
    folder that the caller renames); ``timelines=False`` skips the timeline pictures.
    """
    from ..activity.live import evaluate_live, evaluate_segmentation
    from ..activity.live_figures import live_section
    from ..activity.report import write_report

    preds = _predict(rec, seqs, quiet, "evaluate")
    ev = rec.evaluate(seqs, preds)
    if not quiet:
        log.info("live beliefs: filtered and fixed lags %s s", ", ".join(f"{s:g}" for s in lags))
    live = evaluate_live(rec, seqs, lags)
    segmentation = evaluate_segmentation(rec, seqs, preds, ev.counts)
    extra["live"] = live.summary()
    extra["segmentation"] = segmentation
    top, bottom = rec.model.states(rec.top_level), rec.model.states(rec.bottom_level)
    frames = sum(len(p["task"]) for p in preds)
    trained = rec.model.metadata.get("trained_on")
    if isinstance(trained, dict) and trained.get("data") and "trained_on" not in extra:
        extra["trained_on"] = trained["data"]
    truths = [rec.truth(s) for s in seqs]
    section = live_section(
        live,
        segmentation,
        ev.accuracy,
        seqs,
        truths,
        preds,
        top,
        rec.top_level,
        rec.independent(rec.top_level),
    )
    folder = contextlib.nullcontext(Path(report)) if in_place else atomic_directory(report, force)
    with folder as tmp:
        with _bar(len(seqs) if timelines else 0, "report", quiet) as bar:
            write_report(
                tmp,
                ev,
                seqs,
                preds,
                top,
                bottom,
                truths=truths,
                independent=rec.independent(rec.top_level),
                model_to_draw=rec.model,
                top_level=rec.top_level,
                bottom_level=rec.bottom_level,
                timelines=timelines,
                progress=lambda: bar.update(1),
                n_sequences=len(seqs),
                n_frames=frames,
                sections=[section],
                **extra,
            )
    return ev, live


def _print_live(live, accuracy) -> None:
    """The live table under the paper's tables: accuracy per level filtered, at each
    lag and smoothed; latency, false switches and calibration of the top level."""
    lags = [f"lag {s:g} s" for s in live.lags_s]
    width = max(len(lv) for lv in accuracy) + 2
    print(
        f"\nlive recognition (frame accuracy, %)\n{'':<{width}}"
        + "".join(f"{c:>11}" for c in ["filtered", *lags, "smoothed"])
    )
    for lv, smoothed in accuracy.items():
        row = [live.filtered_accuracy[lv], *(live.lag_accuracy[s][lv] for s in live.lags_s)]
        cells = "".join(f"{_pct(x):>11}" for x in [*row, smoothed])
        print(f"{lv:<{width}}{cells}")
    latency = ", ".join(
        f"{k} {v:.2f}" if math.isfinite(v) else f"{k} never" for k, v in live.latency_s.items()
    )
    print(f"detection latency (s, median per task): {latency or '-'}")
    print(
        f"median over tasks {live.latency_median_s:.2f} s; false switches "
        f"{live.switches_per_sequence:.2f} per sequence; ECE {live.ece:.3f}"
    )
    c = live.committed
    print(
        f"committed label (held until a belief >= {c['threshold']:g}): {_pct(c['accuracy'])} %, "
        f"latency median over tasks {c['latency_median_s']:.2f} s; false switches "
        f"{c['switches_per_sequence']:.2f} per sequence"
    )


def _pct(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{100 * x:.1f}"


def _require_labels(seqs: Sequence[dict[str, Any]], rec: Recognizer, where: str) -> None:
    """Some frame must be labelled at some level (a column named after a level)."""
    for s in seqs:
        if any(x is not None for labels in rec.truth(s).values() for x in labels):
            return
    columns = ", ".join(repr(lv) for lv in rec.model.levels)
    raise BadInput(f"{where}: no labelled frames (columns {columns} are empty or missing)")


def _cmd_evaluate(args) -> int:
    _check_output_folder(args.report, [args.model, args.data], args.force)
    rec = Recognizer(_load_model(args.model))
    seqs = _read_data(args.data)
    _check_against_model(seqs, rec, labels=True)
    _require_labels(seqs, rec, str(args.data))
    ev, live = _evaluate_and_report(
        rec,
        seqs,
        args.report,
        args.quiet,
        force=args.force,
        lags=args.lags,
        timelines=args.timelines,
        model=str(args.model),
        data=str(Path(args.data).resolve()),
    )
    _print_tables(ev)
    _print_live(live, ev.accuracy)
    print(f"report: {Path(args.report) / 'report.md'}")
    return EXIT_OK
