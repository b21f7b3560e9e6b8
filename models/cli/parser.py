"""The argument parser of ``hhmm`` (one sub-parser per command)."""

from __future__ import annotations

import argparse
import os

import dbn

from .common import (
    EM_ITERATIONS,
    _fraction,
    _jobs,
    _Parser,
    _positive_float,
    _positive_int,
    _probability,
    _seed,
    _speed,
)
from .demo import _cmd_demo
from .draw import _cmd_draw
from .evaluate import DEFAULT_LAGS, _cmd_evaluate, _lags
from .infer import _cmd_infer
from .simulate import _cmd_simulate
from .stream import _cmd_stream, _lag_seconds
from .track import _cmd_track
from .train import _cmd_train


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``hhmm`` (subcommands and their options)."""

    def add_common(p: argparse.ArgumentParser, default) -> None:
        p.add_argument("-q", "--quiet", action="store_true", default=default, help="no progress")
        p.add_argument(
            "--debug",
            action="store_true",
            default=default,
            help="show tracebacks of internal errors and debug messages",
        )

    parser = _Parser(
        prog="hhmm",
        description="Learn and recognise manipulation tasks from action primitives "
        "with a hierarchical HMM (the paper's experiment: hhmm demo).",
    )
    # -q/--debug work before or after the command: the command's copies default to
    # SUPPRESS so that they do not reset what was given before it (own action
    # objects: argparse's parents= would share them, and set_defaults would reach both)
    add_common(parser, False)
    parser.add_argument("--version", action="version", version=f"hhmm {dbn.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    def command(name: str, help: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help, description=help)
        add_common(p, argparse.SUPPRESS)
        return p

    spec_help = "a kind: hhmm spec (default: the paper's built-in 'activity' spec)"

    p = command(
        "demo",
        "the paper's experiment on the synthetic world: simulate 8 tasks x N repetitions, "
        "train on half the repetitions, evaluate on the rest, print Tables IV/V and write "
        "a report folder",
    )
    p.add_argument("--out", default="hhmm-report", help="report folder (default ./hhmm-report)")
    p.add_argument(
        "--render", action="store_true", help="go through rendered RGB-D frames and the tracker"
    )
    p.add_argument("--reps", type=_positive_int, default=4, help="repetitions per task (4)")
    p.add_argument("--seed", type=_seed, default=0, help="simulation and EM seed (0)")
    p.add_argument(
        "--max-iter",
        type=_positive_int,
        default=EM_ITERATIONS,
        help=f"EM iterations ({EM_ITERATIONS})",
    )
    p.add_argument(
        "--force", action="store_true", help="replace an existing folder not written by hhmm"
    )
    p.add_argument("--jobs", type=_jobs, default=min(2, os.cpu_count() or 1), help="processes")
    p.add_argument(
        "--no-timelines",
        dest="timelines",
        action="store_false",
        help="skip the per-sequence timeline pictures (the slowest part of the report)",
    )
    p.set_defaults(run=_cmd_demo)

    p = command("simulate", "simulate a labelled dataset folder (DATA_FORMAT.md)")
    p.add_argument("--out", required=True, help="dataset folder")
    p.add_argument(
        "--reps",
        type=_positive_int,
        default=None,
        help="repetitions per task (4; 8 with --world W other than 0)",
    )
    p.add_argument("--seed", type=_seed, default=0, help="seed (0)")
    p.add_argument(
        "--world",
        type=_seed,
        default=None,
        help="simulated world (tracking.worlds; 0 is the original world, the default)",
    )
    p.add_argument(
        "--render",
        action="store_true",
        help="also write an RGB-D recording per sequence under DIR/recordings/",
    )
    p.add_argument("--force", action="store_true", help="replace files of the same names")
    p.add_argument("--jobs", type=_jobs, default=min(2, os.cpu_count() or 1), help="processes")
    p.add_argument(
        "--spec",
        default=None,
        help="sample from this kind: hhmm spec (or model file) instead of the synthetic "
        "world: --reps sequences per top-level state (docs/spec_reference.md, Sampling limits)",
    )
    p.add_argument(
        "--length", type=_positive_int, default=None, help="frames per sequence (--spec; 200)"
    )
    p.add_argument(
        "--missing",
        type=_fraction,
        default=0.0,
        help="fraction of observation cells left empty (--spec; 0)",
    )
    p.set_defaults(run=_cmd_simulate)

    p = command("track", "track an RGB-D recording folder into a DATA_FORMAT.md sequence")
    p.add_argument("frames", metavar="FRAMES_DIR", help="recording folder (recording.yaml, ...)")
    p.add_argument("--out", required=True, help="sequence file to write (.csv or .npz)")
    p.add_argument(
        "--hand-budget",
        choices=["fast", "default", "accurate"],
        default="default",
        help="hand-fit effort (default: default)",
    )
    p.add_argument("--no-hand", action="store_true", help="object only (hand columns empty)")
    p.add_argument("--force", action="store_true", help="replace an existing --out file")
    p.set_defaults(run=_cmd_track)

    p = command("train", "learn a model from labelled sequences (EM, semi-supervised)")
    p.add_argument("--spec", default=None, help=spec_help)
    p.add_argument("--data", required=True, help="dataset folder or sequence file")
    p.add_argument("--out", required=True, help="model file to write (.npz)")
    p.add_argument(
        "--top",
        choices=["unsupervised", "supervised"],
        default=None,
        help="the top level's labels hidden from EM (the paper) or given (default: unsupervised)",
    )
    p.add_argument(
        "--hide",
        default=None,
        metavar="LEVEL[,LEVEL]",
        help="levels whose labels EM does not see (default: the top level); every other "
        "level's labels present in the data are used",
    )
    p.add_argument("--seed", type=_seed, default=0, help="EM initialisation seed (0)")
    p.add_argument(
        "--max-iter",
        type=_positive_int,
        default=EM_ITERATIONS,
        help=f"EM iterations ({EM_ITERATIONS})",
    )
    p.add_argument("--tol", type=_positive_float, default=1e-4, help="EM relative tolerance")
    p.add_argument("--jobs", type=_jobs, default=1, help="processes for the E-step (1)")
    p.add_argument(
        "--strict-grammar",
        action="store_true",
        help="refuse labels whose moves the spec's grammar forbids (default: add the moves)",
    )
    p.add_argument(
        "--force", action="store_true", help="replace an existing --out that is not a model file"
    )
    p.set_defaults(run=_cmd_train)

    p = command("infer", "per-frame states of every level with posteriors, as CSV")
    p.add_argument("--model", required=True, help="model file from hhmm train")
    p.add_argument("--data", required=True, help="dataset folder or sequence file")
    p.add_argument("--out", required=True, help="output folder (one CSV per sequence)")
    p.add_argument(
        "--force", action="store_true", help="replace an existing folder not written by hhmm"
    )
    p.set_defaults(run=_cmd_infer)

    p = command(
        "evaluate",
        "Tables IV/V (every level of the spec) on labelled sequences, and a report folder",
    )
    p.add_argument("--model", required=True, help="model file from hhmm train")
    p.add_argument("--data", required=True, help="labelled dataset folder or sequence file")
    p.add_argument("--report", required=True, help="report folder to write")
    p.add_argument(
        "--lags",
        type=_lags,
        default=DEFAULT_LAGS,
        metavar="S[,S...]",
        help="fixed lags in seconds for the live accuracy, converted with the data's fps "
        "(0.25,0.5,1)",
    )
    p.add_argument(
        "--force", action="store_true", help="replace an existing folder not written by hhmm"
    )
    p.add_argument(
        "--no-timelines",
        dest="timelines",
        action="store_false",
        help="skip the per-sequence timeline pictures (the slowest part of the report)",
    )
    p.set_defaults(run=_cmd_evaluate)

    p = command("stream", "online recognition of a sequence file, as its frames arrive")
    p.add_argument("--model", required=True, help="model file from hhmm train")
    p.add_argument("file", metavar="FILE", help="sequence file (.csv or .npz)")
    p.add_argument("--no-wait", action="store_true", help="do not wait for the file's fps")
    p.add_argument("--speed", type=_speed, default=1.0, help="playback speed (1; 0.01 to 1000)")
    p.add_argument("--every", type=_positive_int, default=1, help="print every N-th frame")
    p.add_argument(
        "--lag",
        type=_lag_seconds,
        default=0.0,
        metavar="SECONDS",
        help="fixed-lag beliefs about the frame SECONDS back, with its index (0: the present "
        "frame, filtered and predicted across the features' look-ahead)",
    )
    p.add_argument(
        "--commit",
        type=_probability,
        default=None,
        metavar="BELIEF",
        help="also print the top-level label a robot would hold: it changes only on a frame "
        "whose largest top-level belief reaches BELIEF (e.g. 0.5; hhmm evaluate's "
        "committed label)",
    )
    p.set_defaults(run=_cmd_stream)

    p = command("draw", "draw a spec's DBN as two time slices (the paper's Fig. 2)")
    p.add_argument("--spec", default=None, help=spec_help + "; also kind: dbn, BN, BIF, model")
    p.add_argument("-o", "--out", required=True, help="picture to write (.png, .svg or .pdf)")
    p.add_argument("--title", default=None, help="title above the drawing")
    p.add_argument(
        "--grammar",
        default=None,
        metavar="LEVEL",
        help="draw a kind: hhmm spec's grammar of LEVEL instead (a heat map per sub-HMM)",
    )
    p.add_argument(
        "--force", action="store_true", help="replace an existing picture not drawn by hhmm"
    )
    p.set_defaults(run=_cmd_draw)
    return parser
