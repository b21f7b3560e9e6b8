"""The ``hhmm`` command line: the paper's experiment and the recogniser on your own data.

::

    hhmm demo [--out DIR] [--render]           the whole paper on the synthetic world
    hhmm simulate --out DIR [--reps N] [--seed S] [--render]
    hhmm track FRAMES_DIR --out SEQ.csv          RGB-D recording -> DATA_FORMAT features
    hhmm train [--spec SPEC] --data DIR --out MODEL [--top supervised|unsupervised]
    hhmm infer --model MODEL --data DIR|FILE --out DIR
    hhmm evaluate --model MODEL --data DIR --report DIR
    hhmm stream --model MODEL FILE [--no-wait]
    hhmm draw [--spec SPEC] -o FILE.png

Exit codes: 0 success; 2 bad input (one line on stderr naming the file and what is
wrong, no traceback); 1 internal error (one line; the traceback with ``--debug``).
Outputs are written under a temporary name and renamed into place, so a failed run
never leaves a half-written model, CSV or report folder over a good one, and a folder
is only replaced if this program wrote it (see :mod:`models._atomic`).

Results (tables, per-sequence lines, live beliefs) go to stdout; progress bars,
status and warnings to stderr (``--quiet`` keeps only warnings and errors).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import shutil
import sys
import tempfile
import time
import traceback
import warnings
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

import dbn
from dbn import Progress  # the engine's bar: one look for every bar of the CLI

from ._atomic import (
    OutputRefused,
    atomic_directory,
    check_replaceable_directory,
    give_user_mode,
    is_our_picture,
    refuse_inputs,
)
from ._sequence_obs import sequence_value
from .hhmm import HHMM, from_spec
from .recognizer import TASK_INDEPENDENT, Recognizer, as_columns, split_by_repetition, top_truth

# Model files name their kind; the CLI reads kind: hhmm files, so it registers the
# plugin itself instead of relying on ``import models`` having run (an editable install
# made while models/ had no __init__.py imports models as a namespace package, and the
# registration in models/__init__.py never runs).
dbn.register_kind("hhmm", from_spec)

__all__ = ["main", "build_parser", "builtin_spec", "resolve_spec", "BadInput", "MissingDependency"]

log = logging.getLogger("hhmm")

EXIT_OK, EXIT_INTERNAL, EXIT_BAD_INPUT = 0, 1, 2
#: the spec every command uses unless ``--spec`` names another
DEFAULT_SPEC_NAME = "activity"
#: EM iterations of train and demo: on the simulator more iterations fit the two
#: training repetitions of a task closer and test worse (demo, seed 0: task 99.0 %,
#: primitive 88.8 % at 10; 97.5 % / 87.9 % at 30)
EM_ITERATIONS = 10


class BadInput(Exception):
    """Input the command line refuses (exit 2); the message names file and field."""


class MissingDependency(Exception):
    """An optional extra is not installed (exit 1, with the command that installs it)."""


# ---------------------------------------------------------------------- specs


def _spec_folders() -> list[Path]:
    """Where built-in specs may be: inside the installed package (``models/specs``,
    the pyproject's package data) or the repository's ``specs/`` folder (a checkout)."""
    here = Path(__file__).resolve().parent
    folders = []
    try:
        from importlib.resources import files

        folders.append(Path(str(files("models.specs"))))
    except (ImportError, TypeError, ValueError):  # not packaged as models.specs
        pass
    folders += [here / "specs", here.parent / "specs"]
    return folders


def builtin_spec(name: str = DEFAULT_SPEC_NAME) -> Path:
    """The path of a spec shipped with the library (``activity``: the paper's model).

    Raises
    ------
    BadInput
        If no such spec is installed.
    """
    stem = name[:-5] if name.endswith(".yaml") else name
    for folder in _spec_folders():
        path = folder / f"{stem}.yaml"
        if path.is_file():
            return path
    raise BadInput(
        f"built-in spec '{stem}' not found (looked in {', '.join(str(f) for f in _spec_folders())})"
    )


def resolve_spec(value: str | None) -> Path:
    """``--spec``: a file, else the name of a built-in spec; None = the paper's model."""
    if value is None:
        return builtin_spec()
    path = Path(value)
    if path.exists():
        return path
    # a bare name ('activity'), or the README's specs/activity.yaml run outside a
    # checkout; any other missing path is reported by the loader, by its name
    if path.suffix in ("", ".yaml") and str(path.parent) in (".", "specs"):
        try:
            found = builtin_spec(path.stem)
        except BadInput:
            return path
        if path.suffix:
            log.info("%s not found here: using the built-in spec %s", value, found)
        return found
    return path


# ---------------------------------------------------------------------- parsing


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2), as every other bad input."""

    def error(self, message: str):
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _number(cast: type, ok: Callable[[Any], bool], expected: str) -> Callable[[str], Any]:
    """An argparse ``type=`` that casts and range-checks, with a one-line message."""

    def parse(text: str):
        try:
            value = cast(text)
        except ValueError:
            value = None
        if value is None or not ok(value):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
        return value

    return parse


_positive_int = _number(int, lambda v: v >= 1, "a positive integer")
_seed = _number(int, lambda v: v >= 0, "an integer >= 0")
_positive_float = _number(float, lambda v: bool(np.isfinite(v) and v > 0), "a positive number")
#: playback speeds: 1e-300 would wait 1e300 s per frame
_speed = _number(float, lambda v: bool(0.01 <= v <= 1000), "a speed between 0.01 and 1000")


def _jobs(text: str) -> int:
    value = int(text) if text.lstrip("-").isdigit() else 0
    if value == -1:
        return os.cpu_count() or 1
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer or -1, got {text!r}")
    return value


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
    p.set_defaults(run=_cmd_demo)

    p = command("simulate", "simulate a labelled dataset folder (DATA_FORMAT.md)")
    p.add_argument("--out", required=True, help="dataset folder")
    p.add_argument("--reps", type=_positive_int, default=4, help="repetitions per task (4)")
    p.add_argument("--seed", type=_seed, default=0, help="seed (0)")
    p.add_argument(
        "--render",
        action="store_true",
        help="also write an RGB-D recording per sequence under DIR/recordings/",
    )
    p.add_argument("--force", action="store_true", help="replace files of the same names")
    p.add_argument("--jobs", type=_jobs, default=min(2, os.cpu_count() or 1), help="processes")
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
        default="unsupervised",
        help="task labels hidden from EM (the paper) or given (default: unsupervised)",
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
        "--force", action="store_true", help="replace an existing --out that is not a model file"
    )
    p.set_defaults(run=_cmd_train)

    p = command("infer", "per-frame task and primitive with posteriors, as CSV")
    p.add_argument("--model", required=True, help="model file from hhmm train")
    p.add_argument("--data", required=True, help="dataset folder or sequence file")
    p.add_argument("--out", required=True, help="output folder (one CSV per sequence)")
    p.add_argument(
        "--force", action="store_true", help="replace an existing folder not written by hhmm"
    )
    p.set_defaults(run=_cmd_infer)

    p = command("evaluate", "Tables IV/V on labelled sequences, and a report folder")
    p.add_argument("--model", required=True, help="model file from hhmm train")
    p.add_argument("--data", required=True, help="labelled dataset folder or sequence file")
    p.add_argument("--report", required=True, help="report folder to write")
    p.add_argument(
        "--force", action="store_true", help="replace an existing folder not written by hhmm"
    )
    p.set_defaults(run=_cmd_evaluate)

    p = command("stream", "online recognition of a sequence file, as its frames arrive")
    p.add_argument("--model", required=True, help="model file from hhmm train")
    p.add_argument("file", metavar="FILE", help="sequence file (.csv or .npz)")
    p.add_argument("--no-wait", action="store_true", help="do not wait for the file's fps")
    p.add_argument("--speed", type=_speed, default=1.0, help="playback speed (1; 0.01 to 1000)")
    p.add_argument("--every", type=_positive_int, default=1, help="print every N-th frame")
    p.set_defaults(run=_cmd_stream)

    p = command("draw", "draw a spec's DBN as two time slices (the paper's Fig. 2)")
    p.add_argument("--spec", default=None, help=spec_help + "; also kind: dbn, BN, BIF, model")
    p.add_argument("-o", "--out", required=True, help="picture to write (.png, .svg or .pdf)")
    p.add_argument("--title", default=None, help="title above the drawing")
    p.add_argument(
        "--force", action="store_true", help="replace an existing picture not drawn by hhmm"
    )
    p.set_defaults(run=_cmd_draw)
    return parser


# ---------------------------------------------------------------------- plumbing


def _bad_input_types() -> tuple[type[BaseException], ...]:
    from tracking.io import DataFormatError

    types: list[type[BaseException]] = [
        BadInput,
        dbn.errors.DBNError,
        DataFormatError,
        FileNotFoundError,
        FileExistsError,
        PermissionError,
        IsADirectoryError,
        NotADirectoryError,
    ]
    # the tracker's errors, only if the tracker was loaded (it imports OpenCV)
    rgbd = sys.modules.get("tracking.rgbd")
    if rgbd is not None:
        types.append(rgbd.RecordingError)
    calibration = sys.modules.get("tracking.calibration")
    if calibration is not None:
        types.append(calibration.CalibrationError)
    return tuple(types)


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.filename and exc.strerror:
        text = f"{exc.filename}: {exc.strerror}"
    else:
        text = str(exc) or type(exc).__name__
    return " ".join(text.split())


class _StderrHandler(logging.Handler):
    """Log records as ``hhmm: message`` lines on stderr (warnings say so)."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            prefix = "hhmm: warning: " if record.levelno >= logging.WARNING else "hhmm: "
            sys.stderr.write(prefix + " ".join(record.getMessage().split("\n")) + "\n")
            sys.stderr.flush()
        except Exception:  # logging must never take the command down
            self.handleError(record)


@contextlib.contextmanager
def _logging(quiet: bool, debug: bool) -> Iterator[None]:
    """Route log records and Python warnings to one-line stderr messages."""
    handler = _StderrHandler()
    root = logging.getLogger()
    old_level, old_show = root.level, warnings.showwarning
    root.addHandler(handler)
    root.setLevel(logging.DEBUG if debug else logging.WARNING if quiet else logging.INFO)

    def show(message, category, filename, lineno, file=None, line=None):
        log.warning("%s", message)

    warnings.showwarning = show
    try:
        yield
    finally:
        warnings.showwarning = old_show
        root.removeHandler(handler)
        root.setLevel(old_level)


@contextlib.contextmanager
def _degenerate_em_summary() -> Iterator[None]:
    """Collect the engine's DegenerateEMWarning (one per empty GMM component and
    iteration) into one line: they are expected with few sequences and regularised."""
    import dbn.cpds

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", dbn.cpds.DegenerateEMWarning)
        yield
    degenerate = [w for w in caught if issubclass(w.category, dbn.cpds.DegenerateEMWarning)]
    seen = set()
    for w in caught:
        if w in degenerate:
            continue
        key = (w.category, str(w.message))
        if key not in seen:
            seen.add(key)
            log.warning("%s", w.message)
    if degenerate:
        nodes = sorted({str(w.message).split("'")[1] for w in degenerate if "'" in str(w.message)})
        log.info(
            "EM: %d times a mixture component had no data and was regularised (%s); "
            "normal with few training sequences",
            len(degenerate),
            ", ".join(nodes) or "see --debug",
        )
        for w in degenerate[:20]:
            log.debug("%s", w.message)


def _bar(total: int, desc: str, quiet: bool) -> Progress:
    return Progress(total, desc, enabled=not quiet)


# ---------------------------------------------------------------------- data


def _read_data(path: str | os.PathLike) -> list[dict[str, Any]]:
    """Sequences of a dataset folder or file as column mappings with ``name``, ``fps``
    and ``path`` (validated by tracking.io: errors name file, column and row)."""
    from tracking.io import read_dataset

    out = []
    for s in read_dataset(path):
        cols = as_columns(s)
        cols["fps"] = s.fps
        cols["path"] = str(s.path) if s.path is not None else str(path)
        out.append(cols)
    return out


def _where(seq: dict[str, Any]) -> str:
    return seq.get("path") or seq.get("name") or "<sequence>"


def _check_against_model(seqs: Sequence[dict[str, Any]], rec: Recognizer, labels: bool) -> None:
    """Reject data the model cannot read, naming the file, column and row.

    The engine would raise too, but without the file's name; the columns a model
    needs, its discrete observations' states and (with ``labels``) the label columns
    against its levels' states are checked here, sequence by sequence.
    """
    model = rec.model
    levels = {rec.bottom_level: "primitive", rec.top_level: "task"}
    for seq in seqs:
        where = _where(seq)
        for f in model.features.features.values():
            for col in tuple(f.columns) + tuple(f.relative_to or ()):
                if col not in seq:
                    raise BadInput(f"{where}: column '{col}' is missing (observation '{f.name}')")
            if f.states is not None:
                _check_states(seq[f.columns[0]], f.states, where, f.columns[0])
            else:
                _check_feature_values(seq, f, where)
        for obs in rec.sequence_observations:
            try:
                sequence_value(seq, obs)  # one object class per file, a known one
            except dbn.errors.DBNError as exc:
                raise BadInput(f"{where}: {exc}") from None
        if not labels:
            continue
        for level, column in levels.items():
            values = seq.get(column)
            if values is None:
                continue
            states = model.states(level)
            if column == "task":
                # the top level's truth: APPRH/RETRT frames count as their own state
                states = tuple(states) + TASK_INDEPENDENT
            _check_states(values, states, where, column)


#: the largest magnitude a derived feature may have: standardisation and the Gaussians
#: square it (after dividing by a scale that may be 1e-12), which must stay finite
LARGEST_FEATURE = 1e100


def _check_feature_values(seq: dict[str, Any], f, where: str) -> None:
    """Refuse values whose derived features (differences, speeds, ...) overflow or are
    too large to standardise, naming the file, the row and the observation."""
    for col in tuple(f.columns) + tuple(f.relative_to or ()):
        with np.errstate(invalid="ignore"):
            raw = np.abs(np.asarray(seq[col], dtype=float))
        big = np.flatnonzero(raw > LARGEST_FEATURE)
        if big.size:
            r = int(big[0])
            raise BadInput(
                f"{where}: column '{col}' row {r + 1} (line {r + 2}): {float(raw[r]):g} is too "
                f"large (expected magnitudes below {LARGEST_FEATURE:.0e}: metres, radians)"
            )
    with np.errstate(all="ignore"):  # overflow is reported below, not as numpy warnings
        try:
            x = np.asarray(f.unscaled(seq), dtype=float).reshape(len(seq[f.columns[0]]), -1)
        except dbn.errors.DBNError as exc:
            raise BadInput(f"{where}: {exc}") from None
        bad = ~np.isnan(x) & ~(np.abs(x) <= LARGEST_FEATURE)
    if bad.any():
        row = int(np.flatnonzero(bad.any(axis=1))[0])
        raise BadInput(
            f"{where}: row {row + 1} (line {row + 2}): the values of columns "
            f"{', '.join(f.columns)} give observation '{f.name}' a feature of "
            f"{x[row][bad[row]][0]:.3g} (expected magnitudes below {LARGEST_FEATURE:.0e}: "
            "are the units metres and radians?)"
        )


def _check_standardisable(seqs: Sequence[dict[str, Any]], rec: Recognizer, data: str) -> None:
    """Every standardised feature needs an observed value in some training file."""
    for f in rec.model.features.features.values():
        if f.states is not None or not f.standardize or f.mean is not None:
            continue
        seen = None
        with np.errstate(all="ignore"):
            for seq in seqs:
                x = np.asarray(f.unscaled(seq), dtype=float).reshape(len(seq[f.columns[0]]), -1)
                now = ~np.isnan(x).all(axis=0)
                seen = now if seen is None else seen | now
        if seen is not None and not seen.all():
            k = int(np.flatnonzero(~seen)[0])
            raise BadInput(
                f"{data}: observation '{f.name}' (columns {', '.join(f.columns)}): feature {k} "
                f"is missing in every frame of all {len(seqs)} file(s), so it cannot be "
                "standardised"
            )


def _check_states(values, states, where: str, column: str) -> None:
    allowed = set(states)
    for i, v in enumerate(values):
        if v is None or v == "" or (isinstance(v, float) and np.isnan(v)):
            continue
        if str(v) not in allowed:
            raise BadInput(
                f"{where}: column '{column}' row {i + 1} (line {i + 2}): {v!r} is not a state "
                f"of the model (expected one of {' '.join(states)})"
            )


def _in_file(seqs: Sequence[dict[str, Any]], run: Callable[[], Any]) -> Any:
    """Run ``run``; an engine error that names a sequence index gets its file name."""
    try:
        return run()
    except dbn.errors.ZeroProbabilityError as exc:
        k = getattr(exc, "sequence", None)
        if k is not None and 0 <= k < len(seqs):
            raise BadInput(f"{_where(seqs[k])}: {exc}") from None
        raise


def _load_model(path: str | os.PathLike) -> HHMM:
    if Path(path).is_dir():
        raise IsADirectoryError(21, "is a folder, not a model file", str(path))
    return HHMM.load(path)


def _check_model_target(path: Path, inputs: Sequence[Any], force: bool) -> None:
    """A model file may replace a model file, never an input or (without ``force``)
    someone's other file."""
    refuse_inputs(path, inputs)
    if path.is_dir():
        raise IsADirectoryError(21, "is a folder, not a model file", str(path))
    if path.exists() and not force:
        try:
            dbn.load_model(path)
        except dbn.errors.DBNError:
            raise OutputRefused(
                f"{path}: exists and is not a model file; not replacing it (choose another "
                "--out, or --force to replace it)"
            ) from None


def _check_output_folder(out: str | os.PathLike, inputs: Sequence[Any], force: bool) -> None:
    """The one rule for a command's output folder (see :mod:`models._atomic`)."""
    refuse_inputs(out, inputs)
    check_replaceable_directory(out, force)


def _predict(rec: Recognizer, seqs: list[dict[str, Any]], quiet: bool, desc: str) -> list:
    """Recogniser predictions in small batches (the engine batches within each), with
    a progress bar over sequences."""
    out: list = []
    chunk = 4
    with _bar(len(seqs), desc, quiet) as bar:
        for i in range(0, len(seqs), chunk):
            part = seqs[i : i + chunk]
            out += _in_file(part, lambda part=part: rec.predict(part))
            bar.update(len(part))
    return out


def _fit(rec: Recognizer, seqs: list[dict[str, Any]], args, jobs: int = 1) -> None:
    frames = sum(len(s["object"]) for s in seqs)
    labelled = sum(sum(p is not None for p in s["primitive"]) for s in seqs)
    if labelled == 0:
        log.warning(
            "no frame has a primitive label: EM learns the primitives unsupervised "
            "(their names will not mean anything)"
        )
    log.info(
        "training on %d sequences (%d frames, %d with primitive labels), task level %s",
        len(seqs),
        frames,
        labelled,
        "observed" if rec.top == "supervised" else "hidden",
    )
    with _degenerate_em_summary():
        _in_file(
            seqs,
            lambda: rec.fit(
                seqs,
                max_iter=args.max_iter,
                seed=args.seed,
                tol=getattr(args, "tol", 1e-4),
                n_jobs=jobs,
                progress=not args.quiet,
            ),
        )


# ---------------------------------------------------------------------- printing


def _print_tables(ev, out=None) -> None:
    from .report import (
        PAPER_PRIMITIVE_ACCURACY,
        PAPER_PRIMITIVE_DIAGONAL,
        PAPER_TASK_ACCURACY,
        PAPER_TASK_DIAGONAL,
        format_confusion,
    )

    out = out or sys.stdout
    print(
        "Table IV: tasks (rows: true task, columns: recognised; % of the row's frames)",
        file=out,
    )
    print(
        format_confusion(ev.task_labels, ev.task_confusion, ev.task_counts, PAPER_TASK_DIAGONAL),
        file=out,
    )
    print(file=out)
    print("Table V: action primitives (rows: truth, columns: recognised; %)", file=out)
    print(
        format_confusion(
            ev.primitive_labels,
            ev.primitive_confusion,
            ev.primitive_counts,
            PAPER_PRIMITIVE_DIAGONAL,
        ),
        file=out,
    )
    print(file=out)

    def pct(x):
        return "  n/a" if x is None or not np.isfinite(x) else f"{100 * x:5.1f}"

    print(
        f"task accuracy      {pct(ev.task_accuracy)} %   (paper {100 * PAPER_TASK_ACCURACY:.0f} %)",
        file=out,
    )
    print(
        f"primitive accuracy {pct(ev.primitive_accuracy)} %   "
        f"(paper {100 * PAPER_PRIMITIVE_ACCURACY:.0f} %)",
        file=out,
    )
    print(
        f"sequence accuracy  {pct(ev.sequence_accuracy)} %   (Viterbi path: task "
        f"{pct(ev.viterbi_task_accuracy).strip()} %, primitive "
        f"{pct(ev.viterbi_primitive_accuracy).strip()} %)",
        file=out,
    )


# ---------------------------------------------------------------------- simulate / render


def _rig_calibration(trajectories: Sequence[Any]):
    """The table frame of the simulated rig, from the first frame that shows the board.

    Every simulated recording uses the same fixed camera, so the chessboard is found
    once, as a lab calibrates its camera once: in some performances the object lies on
    the board from the first frame on (tluse_03 at seed 0), where a per-recording
    calibration could not succeed.
    """
    from tracking.calibration import CalibrationError, calibrate_table
    from tracking.camera import KINECT_QVGA
    from tracking.render import render_trajectory

    for traj in trajectories:
        frame = next(iter(render_trajectory(traj, KINECT_QVGA, seed=0)))
        try:
            return calibrate_table(frame.color, KINECT_QVGA)
        except CalibrationError:
            continue
    raise CalibrationError("no rendered first frame shows the whole chessboard")


def _render_and_track(name: str, traj, seed: int, table, hand_budget: str) -> tuple[str, dict]:
    """Render one trajectory's RGB-D frames and track them back into feature columns.

    In memory (a 30 s recording is about 100 MB of PNGs); runs in a worker process.
    ``table`` is the rig's table frame (:func:`_rig_calibration`).
    """
    from tracking.camera import KINECT_QVGA
    from tracking.render import render_trajectory
    from tracking.rgbd import HAND_BUDGETS, FrameTracker, features_from_poses

    tracker = FrameTracker(
        KINECT_QVGA, table, traj.object_class, "right", HAND_BUDGETS[hand_budget]
    )
    hand, obj = [], []
    for frame in render_trajectory(traj, KINECT_QVGA, seed=seed):
        h, o = tracker.step(frame.color, frame.depth * 0.001)
        hand.append(h)
        obj.append(o)
    cols = features_from_poses(np.array(hand), np.array(obj), traj.object_class)
    cols["task"] = np.array([traj.task] * len(traj))
    cols["primitive"] = np.array(traj.primitive)
    return name, cols


def _write_recording(folder: str, name: str, traj, seed: int) -> str:
    from tracking.render import write_recording

    write_recording(Path(folder) / name, traj, seed=seed)
    return name


def _in_workers(fn, items: list[tuple], jobs: int, bar: Progress) -> list:
    """``fn(*item)`` for every item, on ``jobs`` processes, in order, with a bar."""
    if jobs <= 1 or len(items) <= 1:
        out = []
        for item in items:
            out.append(fn(*item))
            bar.update(1, str(item[0]))
        return out
    import concurrent.futures as cf

    pool = cf.ProcessPoolExecutor(max_workers=jobs)
    try:
        futures = [pool.submit(fn, *item) for item in items]
        results = []
        for fut, item in zip(futures, items, strict=True):
            results.append(fut.result())
            bar.update(1, str(item[0]))
    except BaseException:
        # a failed item (or Ctrl-C) stops the run now, not after every other item
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown()
    return results


def _simulate_into(
    folder: Path, reps: int, seed: int, quiet: bool, render: str | None, jobs: int
) -> None:
    """Simulate a labelled dataset into ``folder`` (empty).

    ``render``: None writes the simulator's sensor-model features; ``'recordings'``
    also writes an RGB-D recording per sequence under ``recordings/``; ``'track'``
    replaces the features by those the tracker recovers from rendered frames.
    """
    from tracking.io import write_dataset
    from tracking.scene import TASKS
    from tracking.world import simulate_dataset, simulate_trajectories

    if render != "track":
        with _bar(len(TASKS), "simulate", quiet) as bar:
            for task in TASKS:
                # one task at a time for the progress bar: sequence (task, r) depends only
                # on the seed, the task and r, so the dataset is the same as in one call
                simulate_dataset(folder, reps=reps, seed=seed, tasks=[task], overwrite=True)
                bar.update(1, task)
    if render is None:
        return
    trajs = simulate_trajectories(reps, seed)
    items = [(n, t, seed * 1000 + k) for k, (n, t) in enumerate(trajs.items())]
    frames = sum(len(t) for t in trajs.values())
    if render == "recordings":
        rec_dir = folder / "recordings"
        rec_dir.mkdir()
        log.info(
            "rendering %d RGB-D recordings (%d frames) on %d process(es)", len(items), frames, jobs
        )
        with _bar(len(items), "render", quiet) as bar:
            _in_workers(_write_recording, [(str(rec_dir), n, t, s) for n, t, s in items], jobs, bar)
        return
    log.info(
        "rendering and tracking %d sequences (%d frames) on %d process(es)",
        len(items),
        frames,
        jobs,
    )
    with _bar(len(items), "render+track", quiet) as bar:
        table = _rig_calibration(trajs.values())
        work = [(n, t, s, table, "fast") for n, t, s in items]
        tables = dict(_in_workers(_render_and_track, work, jobs, bar))
    write_dataset(
        folder,
        tables,
        fps=next(iter(trajs.values())).fps,
        metadata={
            "description": f"synthetic RGB-D frames (seed {seed}, {reps} repetitions per task) "
            "tracked by tracking.rgbd",
            "seed": int(seed),
        },
        overwrite=True,
    )


# ---------------------------------------------------------------------- commands


def _refuse_clash(out: Path, clash: list[str]) -> None:
    if clash:
        raise FileExistsError(
            f"{out}: would replace {', '.join(clash[:5])}{' ...' if len(clash) > 5 else ''}; "
            "nothing written (--force replaces them)"
        )


def _cmd_simulate(args) -> int:
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(20, "exists and is not a folder", str(out))
    if out.is_dir() and not args.force:
        # fail before simulating: the simulator names sequence r of a task <task>_<r>
        from tracking.scene import TASKS

        names = [f"{t.lower()}_{r:02d}.csv" for t in TASKS for r in range(1, args.reps + 1)]
        _refuse_clash(out, [n for n in names + ["dataset.yaml"] if (out / n).exists()])
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    try:
        give_user_mode(stage)  # mkdtemp makes it owner-only, and it becomes --out
        _simulate_into(
            stage,
            args.reps,
            args.seed,
            args.quiet,
            "recordings" if args.render else None,
            args.jobs,
        )
        made = sorted(p.name for p in stage.iterdir())
        if not out.exists():
            os.replace(stage, out)
        else:
            if not args.force:
                _refuse_clash(out, [n for n in made if (out / n).exists()])
            for n in made:
                if (out / n).is_dir():
                    shutil.rmtree(out / n)
                os.replace(stage / n, out / n)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    n = len([m for m in made if m.endswith(".csv")])
    print(
        f"wrote {n} sequences to {out}"
        + (f" and {n} recordings to {out / 'recordings'}" if args.render else "")
    )
    return EXIT_OK


def _cmd_track(args) -> int:
    out = Path(args.out)
    if out.suffix.lower() not in (".csv", ".npz"):
        raise BadInput(f"{out}: --out must end in .csv or .npz")
    if out.exists() and not args.force:
        raise FileExistsError(f"{out}: exists; not replacing it (--force replaces it)")
    if out.is_dir():
        raise IsADirectoryError(21, "is a folder", str(out))
    from tracking.rgbd import read_recording, track_recording, write_features_csv

    rec = read_recording(args.frames)  # validates the whole folder before the slow part
    with _bar(len(rec), "track", args.quiet) as bar:
        cols = track_recording(
            args.frames,
            progress=lambda done, total: bar.update(1),
            hand_budget=args.hand_budget,
            track_hand=not args.no_hand,
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    write_features_csv(cols, out, overwrite=args.force)
    lost_hand = float(np.isnan(cols["hand_x"]).mean())
    lost_obj = float(np.isnan(cols["object_x"]).mean())
    print(
        f"tracked {len(rec)} frames of {args.frames} -> {out} "
        f"(hand lost in {100 * lost_hand:.0f}% of frames, object in {100 * lost_obj:.0f}%)"
    )
    return EXIT_OK


def _cmd_train(args) -> int:
    out = Path(args.out)
    spec = resolve_spec(args.spec)
    _check_model_target(out, [spec, args.data], args.force)
    rec = Recognizer(spec, top=args.top)
    seqs = _read_data(args.data)
    _check_against_model(seqs, rec, labels=True)
    _check_standardisable(seqs, rec, str(args.data))
    start = time.perf_counter()
    _fit(rec, seqs, args, jobs=args.jobs)
    rec.model.save(out)
    h = rec.model.history_
    print(
        f"trained on {len(seqs)} sequences in {time.perf_counter() - start:.1f} s: "
        f"{len(h) - 1} EM iterations, log-likelihood {h[-1]:.6g} -> {out}"
    )
    return EXIT_OK


def _cmd_infer(args) -> int:
    from .report import write_inference

    _check_output_folder(args.out, [args.model, args.data], args.force)
    rec = Recognizer(_load_model(args.model))
    seqs = _read_data(args.data)
    _check_against_model(seqs, rec, labels=False)
    preds = _predict(rec, seqs, args.quiet, "infer")
    top, bottom = rec.model.states(rec.top_level), rec.model.states(rec.bottom_level)
    with atomic_directory(args.out, args.force) as tmp:
        write_inference(tmp, seqs, preds, top, bottom, rec.top_level, rec.bottom_level)
    for s, p in zip(seqs, preds, strict=True):
        print(f"{s['name']:<24} {len(p['task']):6d} frames   {rec.top_level} {p['sequence_task']}")
    print(f"per-frame results in {args.out}/")
    return EXIT_OK


def _evaluate_and_report(
    rec: Recognizer,
    seqs: list[dict[str, Any]],
    report: str | os.PathLike,
    quiet: bool,
    in_place: bool = False,
    force: bool = False,
    **extra: Any,
):
    """Predict, evaluate and write the report folder; returns the Evaluation.

    The folder is replaced atomically, unless ``in_place`` (it is already a temporary
    folder that the caller renames).
    """
    from .report import write_report

    preds = _predict(rec, seqs, quiet, "evaluate")
    ev = rec.evaluate(seqs, preds)
    top, bottom = rec.model.states(rec.top_level), rec.model.states(rec.bottom_level)
    frames = sum(len(p["task"]) for p in preds)
    folder = contextlib.nullcontext(Path(report)) if in_place else atomic_directory(report, force)
    with folder as tmp:
        with _bar(len(seqs), "report", quiet) as bar:
            write_report(
                tmp,
                ev,
                seqs,
                preds,
                top,
                bottom,
                model_to_draw=rec.model,
                top_level=rec.top_level,
                bottom_level=rec.bottom_level,
                progress=lambda: bar.update(1),
                n_sequences=len(seqs),
                n_frames=frames,
                **extra,
            )
    return ev


def _require_labels(seqs: Sequence[dict[str, Any]], where: str) -> None:
    if not any(p is not None for s in seqs for p in s["primitive"]):
        raise BadInput(f"{where}: no labelled frames (column 'primitive' is empty or missing)")


def _cmd_evaluate(args) -> int:
    _check_output_folder(args.report, [args.model, args.data], args.force)
    rec = Recognizer(_load_model(args.model))
    seqs = _read_data(args.data)
    _check_against_model(seqs, rec, labels=True)
    _require_labels(seqs, str(args.data))
    ev = _evaluate_and_report(
        rec,
        seqs,
        args.report,
        args.quiet,
        force=args.force,
        model=str(args.model),
        data=str(args.data),
    )
    _print_tables(ev)
    print(f"report: {Path(args.report) / 'report.md'}")
    return EXIT_OK


def _cmd_demo(args) -> int:
    start = time.perf_counter()
    if args.reps < 2:
        raise BadInput(
            f"--reps {args.reps}: the demo trains on half of every task's repetitions and "
            "tests on the rest, so it needs at least 2"
        )
    check_replaceable_directory(args.out, args.force)
    out = Path(args.out)
    spec = builtin_spec()
    with atomic_directory(out, args.force) as tmp:
        data = tmp / "data"
        data.mkdir()
        log.info(
            "simulating 8 tasks x %d repetitions%s",
            args.reps,
            " through rendered RGB-D frames and the tracker" if args.render else "",
        )
        t0 = time.perf_counter()
        _simulate_into(
            data, args.reps, args.seed, args.quiet, "track" if args.render else None, args.jobs
        )
        t_sim = time.perf_counter() - t0
        seqs = _read_data(data)
        train, test = split_by_repetition(seqs)
        for s in seqs:  # paths relative to the report, which is renamed at the end
            s["path"] = f"data/{Path(s['path']).name}"
        rec = Recognizer(spec)
        log.info("training on the first half of every task's repetitions, testing on the rest")
        t0 = time.perf_counter()
        _fit(rec, train, args)
        t_fit = time.perf_counter() - t0
        rec.model.save(tmp / "model.npz")
        ev = _evaluate_and_report(
            rec,
            test,
            tmp,
            args.quiet,
            extra_files=["model.npz", "data/"],
            model="model.npz",
            data="data",
            train=[s["name"] for s in train],
            test=[s["name"] for s in test],
            seed=args.seed,
            reps=args.reps,
            render=bool(args.render),
            em_iterations=len(rec.model.history_) - 1,
            seconds={"simulate": round(t_sim, 2), "train": round(t_fit, 2)},
            in_place=True,
        )
    _print_tables(ev)
    print(
        f"demo finished in {time.perf_counter() - start:.0f} s (simulation {t_sim:.0f} s, "
        f"training {t_fit:.0f} s); report: {out / 'report.md'}"
    )
    return EXIT_OK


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


def _cmd_draw(args) -> int:
    from .draw import draw_file
    from .report import have_matplotlib

    if not have_matplotlib():
        raise MissingDependency("drawing needs matplotlib: pip install 'hhmm-manipulation[plot]'")
    out = Path(args.out)
    if out.suffix.lower() not in (".png", ".svg", ".pdf"):
        raise BadInput(f"{out}: -o must end in .png, .svg or .pdf")
    spec = resolve_spec(args.spec)
    refuse_inputs(out, [spec])
    if out.is_dir():
        raise IsADirectoryError(21, "is a folder, not a picture", str(out))
    if out.exists() and not args.force and not is_our_picture(out):
        raise OutputRefused(
            f"{out}: exists and was not drawn by hhmm; not replacing it (choose another -o, "
            "or --force to replace it)"
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    draw_file(spec, out, args.title)
    print(f"drew {spec} -> {out}")
    return EXIT_OK


# ---------------------------------------------------------------------- entry point


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``hhmm`` with ``argv`` (default ``sys.argv[1:]``); returns the exit code.

    Parameters
    ----------
    argv : sequence of str, optional

    Returns
    -------
    int
        0 on success, 2 on bad input, 1 on an internal error, 130 if interrupted.
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a one-line usage error
        return int(exc.code or 0)
    if getattr(args, "run", None) is None:
        sys.stderr.write(
            "hhmm: error: a command is required: demo, simulate, track, train, infer, "
            "evaluate, stream or draw (see hhmm --help)\n"
        )
        return EXIT_BAD_INPUT
    with _logging(args.quiet, args.debug):
        try:
            return args.run(args)
        except KeyboardInterrupt:
            sys.stderr.write("\nhhmm: interrupted\n")
            return 130
        except BrokenPipeError:  # `hhmm stream ... | head`
            with contextlib.suppress(OSError):
                sys.stderr.close()
            return EXIT_OK
        except Exception as exc:
            if isinstance(exc, _bad_input_types()):
                if args.debug:
                    traceback.print_exc()
                sys.stderr.write(f"hhmm {args.command}: error: {_one_line(exc)}\n")
                return EXIT_BAD_INPUT
            if args.debug:
                traceback.print_exc()
            if isinstance(exc, MissingDependency):
                sys.stderr.write(f"hhmm {args.command}: error: {exc}\n")
                return EXIT_INTERNAL
            sys.stderr.write(
                f"hhmm {args.command}: internal error: {type(exc).__name__}: {_one_line(exc)} "
                "(run with --debug for the traceback)\n"
            )
            return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
