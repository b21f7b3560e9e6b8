"""What every command shares: the default spec, argument types, error classes and exit codes, logging and progress, reading and checking data, model and output checks, training and prediction with progress, the printed tables."""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import sys
import warnings
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

import dbn
from dbn import Progress  # the engine's bar: one look for every bar of the CLI

from .. import resources
from ..activity.recognizer import (
    Recognizer,
    as_columns,
)
from ..hhmm.model import HHMM
from ..hhmm.moves import GrammarWidenedWarning
from ..hhmm.sequence_obs import sequence_value
from .outputs import (
    OutputRefused,
    check_replaceable_directory,
    refuse_inputs,
)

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


def builtin_spec(name: str = DEFAULT_SPEC_NAME) -> Path:
    """The path of a spec shipped with the library (``activity``: the paper's model).

    Raises
    ------
    BadInput
        If no such spec is installed.
    """
    try:
        return resources.builtin_spec(name)
    except FileNotFoundError as exc:
        raise BadInput(str(exc)) from None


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


#: hhmm simulate --missing: a fraction of cells (1 would leave nothing to observe)
_fraction = _number(float, lambda v: bool(0.0 <= v < 1.0), "a fraction in [0, 1)")
_probability = _number(float, lambda v: bool(0.0 <= v <= 1.0), "a belief in [0, 1]")


#: playback speeds: 1e-300 would wait 1e300 s per frame
_speed = _number(float, lambda v: bool(0.01 <= v <= 1000), "a speed between 0.01 and 1000")


def _jobs(text: str) -> int:
    value = int(text) if text.lstrip("-").isdigit() else 0
    if value == -1:
        return os.cpu_count() or 1
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer or -1, got {text!r}")
    return value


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
        if w in degenerate or issubclass(w.category, GrammarWidenedWarning):
            continue  # added moves: _fit prints them
        key = (w.category, str(w.message))
        if key not in seen:
            seen.add(key)
            log.warning("%s", w.message)
    if degenerate:
        nodes = sorted({n for w in degenerate if (n := getattr(w.message, "node", None))})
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
    """Reject data the model cannot read, naming the file, frame, column and value.

    The spec says what a dataset needs: the columns it observes (present and numeric,
    a discrete observation's holding its states) and, with ``labels``, label columns
    named after its levels holding their states (:meth:`Recognizer.check`); here also
    the magnitudes of the derived features and the sequence observations, sequence by
    sequence.  The engine would raise too, but without the file's name.
    """
    try:
        rec.check(seqs, labels=labels)
    except dbn.errors.EvidenceError as exc:
        raise BadInput(str(exc)) from None
    for seq in seqs:
        where = _where(seq)
        for f in rec.model.features.features.values():
            if f.states is None:
                _check_feature_values(seq, f, where)
        for obs in rec.sequence_observations:
            try:
                sequence_value(seq, obs)  # one object class per file, a known one
            except dbn.errors.DBNError as exc:
                raise BadInput(f"{where}: {exc}") from None


#: the largest magnitude a derived feature may have: standardisation and the Gaussians
#: square it (after dividing by a scale that may be 1e-12), which must stay finite
LARGEST_FEATURE = 1e100


def _check_feature_values(seq: dict[str, Any], f, where: str) -> None:
    """Refuse values whose derived features (differences, speeds, ...) overflow or are
    too large to standardise, naming the file, the row and the observation."""
    for col in f.input_columns:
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
    """The one rule for a command's output folder (see :mod:`models.cli.outputs`)."""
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
    frames = sum(rec._frames(s) for s in seqs)
    truths = [rec.truth(s) for s in seqs]
    observed = [lv for lv in rec.model.levels if lv not in rec.hide]
    labelled = {lv: sum(sum(x is not None for x in t[lv]) for t in truths) for lv in observed}
    for lv in observed:
        if lv == rec.bottom_level and labelled[lv] == 0:
            log.warning(
                "no frame has a %s label: EM learns the %ss unsupervised "
                "(their names will not mean anything)",
                lv,
                lv,
            )
    log.info(
        "training on %d sequences (%d frames%s), %s hidden",
        len(seqs),
        frames,
        "".join(f", {n} with {lv} labels" for lv, n in labelled.items()),
        " and ".join(rec.hide) or "no level",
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
                strict_grammar=getattr(args, "strict_grammar", False),
            ),
        )
    for line in rec.model.added_moves_:  # labelled moves the grammar forbade
        print(line)


def _print_tables(ev, out=None) -> None:
    """Every level's confusion matrix and accuracy under the spec's level names (for
    the paper's levels, as Tables IV and V beside the paper's figures)."""
    from ..activity.report import (
        PAPER_PRIMITIVE_ACCURACY,
        PAPER_PRIMITIVE_DIAGONAL,
        PAPER_TASK_ACCURACY,
        PAPER_TASK_DIAGONAL,
        format_confusion,
    )

    out = out or sys.stdout
    paper = {
        "task": (
            "Table IV: tasks (rows: true task, columns: recognised; % of the row's frames)",
            PAPER_TASK_DIAGONAL,
            PAPER_TASK_ACCURACY,
        ),
        "primitive": (
            "Table V: action primitives (rows: truth, columns: recognised; %)",
            PAPER_PRIMITIVE_DIAGONAL,
            PAPER_PRIMITIVE_ACCURACY,
        ),
    }
    for lv in ev.levels:
        if ev.paper_levels:
            title, diagonal, _ = paper[lv]
        else:
            title = f"{lv} (rows: true {lv}, columns: recognised; % of the row's frames)"
            diagonal = None
        print(title, file=out)
        table = format_confusion(
            ev.labels[lv], ev.confusion(lv), ev.counts[lv], diagonal, ev.column_labels(lv)
        )
        print(table, file=out)
        print(file=out)

    def pct(x):
        return "  n/a" if x is None or not np.isfinite(x) else f"{100 * x:5.1f}"

    width = max(18, max(len(f"{lv} accuracy") for lv in ev.levels) + 1)
    for lv in ev.levels:
        line = f"{lv + ' accuracy':<{width}}{pct(ev.accuracy[lv])} %"
        if ev.paper_levels:
            line += f"   (paper {100 * paper[lv][2]:.0f} %)"
        print(line, file=out)
    viterbi = ", ".join(f"{lv} {pct(ev.viterbi_accuracy[lv]).strip()} %" for lv in ev.levels)
    print(
        f"{'sequence accuracy':<{width}}{pct(ev.sequence_accuracy)} %   (Viterbi path: {viterbi})",
        file=out,
    )
