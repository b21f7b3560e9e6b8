"""The paper's task / primitive recogniser on DATA_FORMAT datasets.

Wraps an :class:`~models.hhmm.HHMM` (``specs/activity.yaml`` by default) with the data
conventions of DATA_FORMAT.md and the evaluation protocol of the paper (sec. V):

* the labels come from the spec's vocabulary: one column per level, named after the
  level (``task``, ``primitive``; a user's ``chore``, ``motion``), holding that
  frame's state (:meth:`Recognizer.truth`); a level's ``independent`` states (the
  paper's APPRH and RETRT, a user's ``idle``) belong to no task;
* training is semi-supervised: the levels named in ``hide`` are hidden from EM (by
  default the top level, the paper's ``top="unsupervised"``) and every other label
  present is observed (``top="supervised"`` hides none);
* prediction per frame is the marginal MAP of each level (the paper's "maximum
  likelihood estimator"), and also the Viterbi joint path; per sequence, the task
  whose posterior peaks highest (``sequence_rule``), and optionally that task in every
  frame the top level gives to a task (``decode='sequence'``);
* constant attributes of a sequence (the object class; the spec's
  ``sequence_observations``) are entered once, on the top level's choice
  (:mod:`models.hhmm.sequence_obs`);
* observation nodes that depend on the task and the primitive back off to a shared
  primitive model for pairs the training data never showed (``backoff``);
* evaluation gives Tables IV and V, for every level: row-normalised confusion
  matrices in percent, with the frame-level accuracies of DATA_FORMAT.md (a level's
  accuracy counts the labelled frames whose truth is not one of its independent
  states; for the paper's spec, task accuracy over frames whose truth is a task,
  primitive accuracy over all labelled frames);
* the split trains on half the repetitions of every task and tests on the rest.
"""

from __future__ import annotations

import os
import re
import time
import warnings
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import dbn
import dbn.cpds

from ..hhmm.model import HHMM, from_spec
from ..hhmm.sequence_obs import (
    SequenceObservation,
    entry_factors,
    modulated_model,
    parse_sequence_observations,
    sequence_value,
)
from ..resources import builtin_spec

__all__ = [
    "DEFAULT_SPEC",
    "Recognizer",
    "Evaluation",
    "evaluate_levels",
    "evaluate_predictions",
    "as_columns",
    "load_sequences",
    "top_truth",
    "confusion_matrix",
    "split_by_repetition",
    "repetition_of",
    "sequence_task_of",
]

#: the paper's model
DEFAULT_SPEC = builtin_spec()
#: keys of a sequence mapping that are neither columns nor levels (``fps`` is not one
#: either, but it stays: the observation layer reads it for ``lag_seconds``)
_NOT_EVIDENCE = ("name", "path")


def as_columns(seq: Any) -> dict[str, Any]:
    """A sequence as ``{column: values}``: a :class:`tracking.io.Sequence` (numeric
    columns as float arrays, label columns as lists of str or None) or a mapping
    already."""
    if isinstance(seq, Mapping):
        return dict(seq)
    if hasattr(seq, "features") and hasattr(seq, "labels"):
        out: dict[str, Any] = dict(seq.features)
        out.update({c: list(v) for c, v in seq.labels.items()})
        out["name"] = getattr(seq, "name", None)
        return out
    raise dbn.errors.EvidenceError(
        f"a sequence is a mapping of columns or a tracking.io.Sequence, got {type(seq).__name__}"
    )


def load_sequences(data: Any) -> list[dict[str, Any]]:
    """Sequences as column mappings from a dataset folder, a file or a list."""
    if isinstance(data, str | os.PathLike):
        from tracking.io import read_dataset, read_sequence  # tracking imports nothing of dbn

        path = Path(data)
        seqs = read_dataset(path) if path.is_dir() else [read_sequence(path)]
        return [as_columns(s) for s in seqs]
    if isinstance(data, Mapping) or hasattr(data, "features"):
        return [as_columns(data)]
    return [as_columns(s) for s in data]


def _labels(values: Any, T: int) -> list[str | None]:
    if values is None:
        return [None] * T
    out = []
    for v in list(values):
        if v is None or v == "" or (isinstance(v, float) and np.isnan(v)):
            out.append(None)
        else:
            out.append(str(v))
    return out


def _check_states(values, states, where: str, column: str, what: str) -> None:
    allowed = set(states)
    for i, v in enumerate(_labels(values, 0)):
        if v is not None and v not in allowed:
            raise dbn.errors.EvidenceError(
                f"{where}: column {column!r} frame {i} (row {i + 1}, line {i + 2}): {v!r} is "
                f"not a state of {what} (the spec's states: {' '.join(states)})"
            )


def _check_numeric(values, where: str, column: str) -> None:
    if isinstance(values, np.ndarray) and values.dtype.kind in "fiu":
        return
    for i, v in enumerate(list(values)):
        if v is None or v == "":
            continue
        try:
            float(v)
        except (TypeError, ValueError):
            raise dbn.errors.EvidenceError(
                f"{where}: column {column!r} row {i + 1} (line {i + 2}): {v!r} is not a number"
            ) from None


def top_truth(
    primitive: Sequence[str | None],
    task: Sequence[str | None] | str | None,
    independent: Iterable[str] = (),
) -> list[str | None]:
    """A level's truth per frame in the paper's files, whose ``task`` column holds the
    sequence's task and whose APPRH / RETRT frames show in the ``primitive`` column.

    Parameters
    ----------
    primitive : sequence of (str or None), length T
        The level below's labels.
    task : str, None or sequence of (str or None), length T
        The level's own column (one value: every frame).
    independent : iterable of str
        The level's independent states that the level below names too (the paper's
        APPRH and RETRT).

    Returns
    -------
    list of (str or None), length T
        The independent state where the level below shows one; None where the level
        below is unlabelled (it might have been one); else the level's own label, and
        where that is empty the sequence's (most frequent) one.
    """
    independent = set(independent)
    T = len(primitive)
    tasks = [task] * T if task is None or isinstance(task, str) else list(task)
    seq_task = _most_frequent(tasks, independent)
    out = []
    for p, t in zip(primitive, tasks, strict=True):
        if p in independent:
            out.append(p)
        elif p is None:
            out.append(None)
        else:
            out.append(t or seq_task)
    return out


def _most_frequent(values: Iterable[str | None], independent: Iterable[str] = ()) -> str | None:
    """The most frequent label that is not empty nor independent (ties: the first)."""
    skip = set(independent)
    counts = Counter(v for v in values if v and v not in skip)
    return counts.most_common(1)[0][0] if counts else None


def sequence_task_of(
    seq: Mapping[str, Any], level: str = "task", independent: Iterable[str] = ()
) -> str | None:
    """The sequence's task: the most frequent non-independent label of the column
    named ``level`` (None if it has none)."""
    values = seq.get(level)
    return None if values is None else _most_frequent(_labels(values, 0), independent)


def repetition_of(name: str | None) -> int | None:
    """Repetition number of a sequence named like ``pour_03`` (None if unnamed)."""
    if not name:
        return None
    m = re.search(r"(\d+)$", Path(str(name)).stem)
    return int(m.group(1)) if m else None


def split_by_repetition(
    sequences: Sequence[Mapping[str, Any]],
    train_fraction: float = 0.5,
    level: str = "task",
    independent: Iterable[str] = (),
) -> tuple[list, list]:
    """Train on the first half of the repetitions of every task, test on the rest.

    Repetitions are ordered by the number at the end of the sequence's name
    (``pour_01`` ...), else by their order in the list; a sequence's task is
    :func:`sequence_task_of` its column ``level``.
    """
    by_task: dict[str, list] = {}
    for i, s in enumerate(sequences):
        rep = repetition_of(s.get("name"))
        task = sequence_task_of(s, level, independent) or ""
        by_task.setdefault(task, []).append((rep if rep is not None else i, i))
    train, test = [], []
    for items in by_task.values():
        items.sort()
        n_train = max(1, int(round(len(items) * train_fraction))) if len(items) > 1 else 1
        for k, (_, i) in enumerate(items):
            (train if k < n_train else test).append(sequences[i])
    return train, test


def confusion_matrix(
    truth: Iterable[str | None],
    predicted: Iterable[str | None],
    labels: Sequence[str],
    columns: Sequence[str] | None = None,
) -> np.ndarray:
    """Counts C[i, j] of frames with truth ``labels[i]`` predicted ``columns[j]``,
    shape (len(labels), len(columns)).

    ``columns`` (default ``labels``) starts with ``labels`` and may add more
    predictions (a level's independent states), so that a scored frame recognised as
    one of them stays in its row; frames whose truth is not in ``labels`` are skipped,
    and a prediction in no column counts in no cell.
    """
    columns = list(labels) if columns is None else list(columns)
    if columns[: len(labels)] != list(labels):
        raise ValueError(f"columns {columns} do not start with the labels {list(labels)}")
    rows = {lab: i for i, lab in enumerate(labels)}
    cols = {lab: j for j, lab in enumerate(columns)}
    C = np.zeros((len(labels), len(columns)), dtype=np.int64)
    for t, p in zip(truth, predicted, strict=True):
        if t in rows and p in cols:
            C[rows[t], cols[p]] += 1
    return C


def _percent(C: np.ndarray) -> np.ndarray:
    rows = C.sum(axis=1, keepdims=True)
    return np.where(rows > 0, 100.0 * C / np.where(rows > 0, rows, 1), 0.0)


@dataclass
class Evaluation:
    """Tables IV and V of the paper on a test set, for every level of the spec.

    Attributes
    ----------
    levels : list of str
        The levels, top to bottom, under the spec's names.
    labels : dict of str -> list of str
        Row order of each level's matrix (its states less its independent ones: the
        scored states), and its first K columns.
    counts : dict of str -> ndarray of int, shape (K, K + I)
        Confusion counts per level (truth rows, prediction columns ``columns[level]``).
    accuracy : dict of str -> float
        Frame-level accuracy per level in [0, 1], over the labelled frames whose truth
        is one of ``labels[level]`` (NaN where there are none).
    viterbi_accuracy : dict of str -> float
        The same for the Viterbi joint path (NaN where it was not computed).
    sequence_accuracy : float
        Fraction of sequences whose predicted task (top level) is right.
    per_sequence : list of dict
        Name, true and predicted task of each test sequence (keys ``name``, the top
        level's name, ``predicted``).
    columns : dict of str -> list of str
        Column order of each level's matrix: ``labels[level]`` then the level's I
        independent states (a scored frame recognised as one of them is an error of
        its row); a level not given has ``labels[level]`` (see :meth:`column_labels`).

    The paper's names stay as properties: ``task_*`` is the top level, ``primitive_*``
    the bottom one.
    """

    levels: list[str]
    labels: dict[str, list[str]]
    counts: dict[str, np.ndarray]
    accuracy: dict[str, float]
    viterbi_accuracy: dict[str, float]
    sequence_accuracy: float
    per_sequence: list[dict[str, Any]] = field(default_factory=list)
    columns: dict[str, list[str]] = field(default_factory=dict)

    def column_labels(self, level: str) -> list[str]:
        """A level's matrix columns: its scored states, then its independent ones."""
        return list(self.columns.get(level, self.labels[level]))

    def confusion(self, level: str) -> np.ndarray:
        """A level's confusion matrix as row-normalised percentages, shape (K, K + I)."""
        return _percent(self.counts[level])

    @property
    def task_labels(self) -> list[str]:
        return self.labels[self.levels[0]]

    @property
    def primitive_labels(self) -> list[str]:
        return self.labels[self.levels[-1]]

    @property
    def task_counts(self) -> np.ndarray:
        return self.counts[self.levels[0]]

    @property
    def primitive_counts(self) -> np.ndarray:
        return self.counts[self.levels[-1]]

    @property
    def task_accuracy(self) -> float:
        return self.accuracy[self.levels[0]]

    @property
    def primitive_accuracy(self) -> float:
        return self.accuracy[self.levels[-1]]

    @property
    def viterbi_task_accuracy(self) -> float:
        return self.viterbi_accuracy[self.levels[0]]

    @property
    def viterbi_primitive_accuracy(self) -> float:
        return self.viterbi_accuracy[self.levels[-1]]

    @property
    def task_confusion(self) -> np.ndarray:
        """Table IV: row-normalised percentages."""
        return self.confusion(self.levels[0])

    @property
    def primitive_confusion(self) -> np.ndarray:
        """Table V: row-normalised percentages."""
        return self.confusion(self.levels[-1])

    @property
    def paper_levels(self) -> bool:
        """Whether the levels are the paper's (``task`` over ``primitive``)."""
        return self.levels == ["task", "primitive"]

    def summary(self) -> dict[str, Any]:
        """Plain data for ``summary.json``: per level under its name (``accuracy``,
        ``viterbi_accuracy``, ``labels``, ``confusion``), and for the paper's levels
        also the flat ``task_*`` / ``primitive_*`` keys."""
        out: dict[str, Any] = {
            "levels": list(self.levels),
            "accuracy": dict(self.accuracy),
            "viterbi_accuracy": dict(self.viterbi_accuracy),
            "sequence_accuracy": self.sequence_accuracy,
            "labels": {lv: list(self.labels[lv]) for lv in self.levels},
            "columns": {lv: self.column_labels(lv) for lv in self.levels},
            "confusion": {lv: self.confusion(lv).round(2).tolist() for lv in self.levels},
        }
        if self.paper_levels:
            for lv in self.levels:
                out[f"{lv}_accuracy"] = self.accuracy[lv]
                out[f"viterbi_{lv}_accuracy"] = self.viterbi_accuracy[lv]
                out[f"{lv}_labels"] = list(self.labels[lv])
                out[f"{lv}_columns"] = self.column_labels(lv)
                out[f"{lv}_confusion"] = out["confusion"][lv]
        out["per_sequence"] = self.per_sequence
        return out

    def format_table(self, which: str = "task") -> str:
        """A confusion matrix as text, as the paper prints it (``which``: a level's
        name, or the paper's ``task`` / ``primitive`` for the top / bottom level)."""
        if which in self.labels:
            level = which
        else:
            level = {"task": self.levels[0], "primitive": self.levels[-1]}[which]
        labels, M = self.labels[level], self.confusion(level)
        columns = self.column_labels(level)
        width = max(7, max(len(x) for x in columns) + 1)
        lines = [" " * width + "".join(f"{x:>{width}}" for x in columns)]
        for lab, row in zip(labels, M, strict=True):
            lines.append(f"{lab:<{width}}" + "".join(f"{v:>{width}.2f}" for v in row))
        return "\n".join(lines)


def _accuracy(C: np.ndarray, n_frames: int) -> float:
    # C is (K, K + I): its diagonal is the K scored states' right frames
    return float(np.trace(C) / n_frames) if n_frames else float("nan")


class Recognizer:
    """Learn tasks over primitives and recognise both in new sequences.

    Parameters
    ----------
    spec : path, mapping or HHMM
        A ``kind: hhmm`` spec of any depth and vocabulary; default the paper's
        ``specs/activity.yaml``.  Its labels are read from columns named after its
        levels (:meth:`truth`).
    top : {'unsupervised', 'supervised'}, optional
        The paper's option: the top level hidden from EM (``'unsupervised'``) or given
        (``'supervised'``); the same as ``hide=[top_level]`` / ``hide=[]``.
    top_level, bottom_level : str, optional
        Level names (default: the spec's first and last levels): the top level's
        states are the "tasks" of the sequence-level decision.
    hide : str or sequence of str, optional
        Levels whose labels EM does not see (a comma-separated string or a list);
        default the top level.  Every other level's labels present in the data are
        observed.
    decode : {'frame', 'sequence'}
        Per-frame task: the marginal MAP of the top level ('frame', the paper's
        protocol), or the sequence's task wherever the top level's marginal MAP is a
        task rather than a task-independent state ('sequence': one task per sequence,
        decided over the whole sequence).
    sequence_rule : {'peak', 'mass'}
        The sequence's task: the task whose posterior peaks highest over the frames
        ('peak': with one task per sequence, max_t P(Q_t = k | y) is P(task = k | y)
        wherever the task surely runs), or the largest posterior mass summed over the
        frames ('mass', which favours long tasks).
    Attributes
    ----------
    model : HHMM
    fit_time_ : float
        Seconds spent in the last :meth:`fit`.
    """

    def __init__(
        self,
        spec: str | os.PathLike | Mapping[str, Any] | HHMM = DEFAULT_SPEC,
        top: str | None = None,
        top_level: str | None = None,
        bottom_level: str | None = None,
        decode: str = "frame",
        sequence_rule: str = "peak",
        backoff: bool = True,
        backoff_min_count: float = 0.5,
        hide: str | Sequence[str] | None = None,
    ):
        if top is not None and top not in ("unsupervised", "supervised"):
            raise dbn.errors.ParameterError(
                f"top: expected 'unsupervised' or 'supervised', got {top!r}"
            )
        if decode not in ("frame", "sequence"):
            raise dbn.errors.ParameterError(
                f"decode: expected 'frame' or 'sequence', got {decode!r}"
            )
        if sequence_rule not in ("peak", "mass"):
            raise dbn.errors.ParameterError(
                f"sequence_rule: expected 'peak' or 'mass', got {sequence_rule!r}"
            )
        self.model = spec if isinstance(spec, HHMM) else from_spec(spec)
        self.decode = decode
        self.sequence_rule = sequence_rule
        self.backoff = dbn.validate.boolean(backoff, "backoff")
        self.backoff_min_count = dbn.validate.number(
            backoff_min_count, "backoff_min_count", minimum=0.0
        )
        self.top_level = top_level or self.model.levels[0]
        self.bottom_level = bottom_level or self.model.levels[-1]
        for name in (self.top_level, self.bottom_level):
            if name not in self.model.levels:
                raise dbn.errors.ParameterError(
                    f"level {name!r} is not in the spec {self.model.levels}"
                )
        self.hide = self._hidden_levels(hide, top)
        #: the paper's name for the choice: the top level hidden or given
        self.top = "unsupervised" if self.top_level in self.hide else "supervised"
        #: constant attributes of a sequence entered on the top-level choice (the spec's
        #: ``sequence_observations``; see models.hhmm.sequence_obs)
        self.sequence_observations: list[SequenceObservation] = parse_sequence_observations(
            self.model.structure.extra.get("sequence_observations"),
            self.model.structure,
            self.model.source,
        )
        self.fit_time_: float | None = None

    def _hidden_levels(self, hide, top) -> tuple[str, ...]:
        """``hide`` as level names, checked; by default (and with the paper's
        ``top='unsupervised'``) the top level."""
        if hide is None:
            return () if top == "supervised" else (self.top_level,)
        names = [h.strip() for h in hide.split(",")] if isinstance(hide, str) else list(hide)
        names = [h for h in names if h]
        for name in names:
            if name not in self.model.levels:
                raise dbn.errors.ParameterError(
                    f"hide: {name!r} is not a level of the spec (levels: "
                    f"{', '.join(self.model.levels)})"
                )
        if top is not None and (self.top_level in names) != (top == "unsupervised"):
            raise dbn.errors.ParameterError(
                f"top={top!r} contradicts hide={names}: give one of them"
            )
        return tuple(dict.fromkeys(names))

    def independent(self, level: str) -> tuple[str, ...]:
        """The level's task-independent states (the spec's ``independent``)."""
        return self.model.structure.level(level).independent

    @property
    def tasks(self) -> list[str]:
        """The top level's states that belong to a task (not independent)."""
        skip = set(self.independent(self.top_level))
        return [s for s in self.model.states(self.top_level) if s not in skip]

    # ------------------------------------------------------------------ evidence
    def _frames(self, seq: Mapping[str, Any]) -> int:
        for f in self.model.features.features.values():
            for c in f.columns:
                if c in seq:
                    return len(seq[c])
        for level in self.model.levels:
            if seq.get(level) is not None:
                return len(seq[level])
        raise dbn.errors.EvidenceError("the sequence has none of the model's feature columns")

    def truth(self, seq: Mapping[str, Any]) -> dict[str, list[str | None]]:
        """Every level's labels per frame, ``{level: [state or None] * T}``.

        A level reads the column of its name: each cell is that frame's state (empty =
        unlabelled; frames of an independent state hold its name).  The paper's files
        keep working: where a level's independent states are also states of a level
        below (APPRH and RETRT are tasks and primitives), a frame takes such a state
        from the level below (the ``primitive`` column shows APPRH where the ``task``
        column holds the sequence's task) and is unlabelled where the level below is
        (:func:`top_truth`).
        """
        T = self._frames(seq)
        levels = self.model.levels
        out = {lv: _labels(seq.get(lv), T) for lv in levels}
        for d, lv in enumerate(levels):
            shared = set(self.independent(lv))
            for below in levels[d + 1 :]:
                common = shared & set(self.model.states(below))
                if common and seq.get(below) is not None:
                    out[lv] = top_truth(out[below], out[lv], common)
                    break
        return out

    def sequence_label(self, seq: Mapping[str, Any]) -> str | None:
        """The sequence's task: its most frequent non-independent top-level label."""
        return _most_frequent(self.truth(seq)[self.top_level], self.independent(self.top_level))

    def _evidence(
        self, seq: Mapping[str, Any], labels: bool, every_level: bool = False
    ) -> dict[str, Any]:
        levels = self.model.levels
        ev = {k: v for k, v in seq.items() if k not in levels and k not in _NOT_EVIDENCE}
        if labels:
            for level, values in self.truth(seq).items():
                hidden = level in self.hide and not every_level
                if not hidden and any(v is not None for v in values):
                    ev[level] = values
        return ev

    def _level_labels(self, seq: Mapping[str, Any]) -> dict[str, Any]:
        """Every level's labels the sequence has, hidden or not: what the grammar is
        checked against (a hidden level's labels attribute the moves below it)."""
        return self._evidence(seq, True, every_level=True)

    def check(self, seqs: Sequence[Mapping[str, Any]], labels: bool = True) -> None:
        """Refuse data this model cannot read, naming the file, frame, column and value.

        Every column the spec observes must be present and numeric (a discrete
        observation's column holds its states); with ``labels``, every label column
        named after a level must hold that level's states (or be empty).

        Raises
        ------
        dbn.errors.EvidenceError
            The first problem, as ``FILE: column 'c' ...``.
        """
        for seq in seqs:
            where = seq.get("path") or seq.get("name") or "<sequence>"
            for f in self.model.features.features.values():
                for col in f.input_columns:
                    if col not in seq:
                        raise dbn.errors.EvidenceError(
                            f"{where}: column {col!r} is missing (observation {f.name!r} "
                            f"reads columns {', '.join(f.columns)})"
                        )
                    if f.states is not None:
                        _check_states(seq[col], f.states, where, col, f"observation {f.name!r}")
                    else:
                        _check_numeric(seq[col], where, col)
            if labels:  # bottom up: the labels a user gives most often first
                for level in reversed(self.model.levels):
                    if seq.get(level) is not None:
                        states = self.model.states(level)
                        _check_states(seq[level], states, where, level, f"level {level!r}")

    # ------------------------------------------------------------------ learning
    def fit(
        self,
        data: Any,
        max_iter: int = 30,
        tol: float = 1e-4,
        seed: int | None = 0,
        strict_grammar: bool = False,
        **kwargs,
    ) -> Recognizer:
        """EM on labelled sequences (a dataset folder, a file or a list).

        Primitive labels are observed where present; the task level is observed too
        with ``top='supervised'``.  Standardisation is fitted on these sequences.
        Labelled moves the grammar forbids are added to it (``model.added_moves_``),
        or refused with ``strict_grammar`` (see :meth:`HHMM.fit`); the moves are read
        from every level's labels, the hidden top level's included.
        """
        seqs = load_sequences(data)
        if not seqs:
            raise dbn.errors.EvidenceError("no training sequences")
        start = time.perf_counter()
        evidence = [self._evidence(s, True) for s in seqs]
        kwargs.update(strict_grammar=strict_grammar, labels=[self._level_labels(s) for s in seqs])
        kwargs.setdefault("names", [s.get("path") or s.get("name") for s in seqs])
        backoff = self._context_nodes() if self.backoff else []
        with warnings.catch_warnings():
            if backoff:  # the backoff below fills the configurations EM had no data for
                warnings.filterwarnings(
                    "ignore", ".*: no expected data for parent", dbn.cpds.DegenerateEMWarning
                )
            self.model.fit(evidence, max_iter=max_iter, tol=tol, seed=seed, **kwargs)
            posterior = None
            if backoff or (self.sequence_observations and self.top == "unsupervised"):
                # P(Q_t | y, labels) of the training sequences, for both steps below
                posterior = self.model.predict_proba(evidence)
            if backoff:
                self._back_off(backoff, evidence, posterior, max_iter, tol, seed)
        if self.sequence_observations:
            self._fit_sequence_observations(seqs, posterior)
        self.fit_time_ = time.perf_counter() - start
        return self

    def _context_nodes(self) -> list:
        """Continuous observation nodes that depend on the bottom level and on others
        (context-dependent primitive models, e.g. ``depends_on: [task, primitive]``)."""
        bottom = self.bottom_level
        return [
            ob
            for ob in self.model.structure.observations
            if not ob.discrete and bottom in ob.depends_on and len(ob.depends_on) > 1
        ]

    def _back_off(self, nodes, evidence, posterior, max_iter, tol, seed) -> None:
        """Give every parent configuration of a context-dependent node that had no
        training frames the node's context-independent model.

        A model of the primitive given the task (``depends_on: [task, primitive]``) has
        no data for a pair the training sequences never showed (a grasp a task was not
        performed with), and EM leaves such a configuration at its arbitrary starting
        point.  Here the node is also fitted on the bottom level alone (the primitive
        labels observed), and configurations whose expected count is below
        ``backoff_min_count`` frames take that shared model: backing off, as speech
        recognisers back off from context-dependent to context-independent phone
        models.  Configurations with data keep their EM estimates.  The expected count
        of a configuration is sum_t prod_d P(Q^d_t = k_d | y, labels) over the node's
        levels, exact where all but one of them are observed (the primitive labels).
        """
        bottom = self.bottom_level
        states = list(self.model.states(bottom))
        spec: dict[str, Any] = {
            "kind": "dbn",
            "nodes": {bottom: {"type": "discrete", "states": states}},
        }
        for ob in nodes:
            decl = {k: v for k, v in ob.node.items() if k not in ("cpd", "weight")}
            spec["nodes"][ob.name] = {**decl, "parents": [bottom]}
        node_evidence = [self.model.evidence(e) for e in evidence]
        batch = [
            {k: ev[k] for k in [bottom, *(ob.name for ob in nodes)] if k in ev}
            for ev in node_evidence
        ]
        batch = [b for b in batch if bottom in b and (b[bottom] >= 0).any()]
        if not batch:
            return  # no labels of the bottom level: nothing to back off to
        shared = dbn.load(spec)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", dbn.cpds.DegenerateEMWarning)
            shared.fit(batch, max_iter=max_iter, tol=tol, seed=seed)
        cards = {lv.name: lv.card for lv in self.model.structure.levels}
        net = self.model.dbn
        backed_off = {}
        for ob in nodes:
            axes = [cards[d] for d in ob.depends_on]
            frames = {d: np.concatenate([p[d] for p in posterior]) for d in ob.depends_on}
            joint = frames[ob.depends_on[0]]
            for d in ob.depends_on[1:]:
                joint = np.einsum("t...,tk->t...k", joint, frames[d])
            counts = joint.sum(axis=0)
            empty = counts.reshape(-1) < self.backoff_min_count
            if not empty.any():
                continue
            # the bottom level's state in every configuration (row-major, last fastest)
            rows = np.indices(axes).reshape(len(axes), -1)[list(ob.depends_on).index(bottom)]
            cpd = net.cpds[ob.name]
            data, fallback = cpd.to_dict(), shared.cpds[ob.name].to_dict()
            for key, value in fallback.items():
                if key in ("covariance", "prior", "frozen") or np.ndim(value) == 0:
                    continue  # settings of the node (a Student t's dof), not per configuration
                if key == "cov" and data["covariance"] == "tied":
                    continue  # one matrix for every configuration: nothing to back off
                arr = np.array(data[key], dtype=float)
                arr[empty] = np.asarray(value, dtype=float)[rows[empty]]
                data[key] = arr
            backed_off[ob.name] = type(cpd).from_dict(
                data, ob.name, list(ob.depends_on), axes, prior=ob.node.get("prior")
            )
        if backed_off:  # a new model: its to_spec / save carry the backed-off parameters
            self.model = self.model.with_cpds(backed_off)

    def _choice_weights(self, seqs, posterior) -> np.ndarray:
        """Each training sequence's top-level choice, shape (n, K): the labels with
        ``top='supervised'``, else the model's posterior (the peak over the frames of
        P(Q_t = k | y, labels): the task level stays hidden)."""
        states = list(self.model.states(self.top_level))
        if self.top == "supervised":
            out = np.zeros((len(seqs), len(states)))
            for i, s in enumerate(seqs):
                task = self.sequence_label(s)
                if task in states:
                    out[i, states.index(task)] = 1.0
            return out
        return np.stack([p[self.top_level].max(axis=0) for p in posterior])

    def _fit_sequence_observations(self, seqs, posterior) -> None:
        weights = self._choice_weights(seqs, posterior)
        states = list(self.model.states(self.top_level))
        section = self.model.structure.extra.setdefault("sequence_observations", {})
        for obs in self.sequence_observations:
            weights_k = weights.copy()
            weights_k[:, [states.index(k) for k in obs.independent_of]] = 0.0
            total = weights_k.sum(axis=1, keepdims=True)
            weights_k = np.divide(weights_k, total, out=np.zeros_like(weights_k), where=total > 0)
            obs.fit(weights_k, [sequence_value(s, obs) for s in seqs], states)
            # kept in the spec, so that HHMM.save / to_spec carry the learned table
            section[obs.name] = obs.to_spec()

    # ------------------------------------------------------------------ prediction
    def _infer(self, seqs: Sequence[Mapping[str, Any]], viterbi: bool):
        """Smoothed posteriors (and Viterbi paths) with the sequence observations
        entered on the top-level choice: one engine call per group of sequences that
        share their attribute values (the engine shares tables over a batch)."""
        ev = [self._evidence(s, False) for s in seqs]
        states = list(self.model.states(self.top_level))
        groups: dict[tuple, list[int]] = {}
        for i, s in enumerate(seqs):
            key = tuple(sequence_value(s, o) for o in self.sequence_observations)
            groups.setdefault(key, []).append(i)
        proba: list = [None] * len(seqs)
        paths: list = [None] * len(seqs)
        for key, idx in groups.items():
            l = entry_factors(self.sequence_observations, key, states)
            batch = [ev[i] for i in idx]
            model = self.model if l is None else modulated_model(self.model, l)
            p = model.predict_proba(batch)
            v = model.viterbi(batch) if viterbi else [None] * len(batch)
            for i, pi, vi in zip(idx, p, v, strict=True):
                proba[i], paths[i] = pi, vi
        return proba, paths

    def predict_proba(self, data: Any) -> list[dict[str, np.ndarray]]:
        """Smoothed posteriors per level: ``[{level: (T, card)}]`` per sequence."""
        seqs = load_sequences(data)
        return self._infer(seqs, viterbi=False)[0]

    def sequence_posterior(self, proba_top: np.ndarray) -> np.ndarray:
        """P(task = k | y) over the tasks (the top-level states that are not task
        independent) from a sequence's top-level marginals (T, K), by the
        ``sequence_rule``; sums to 1."""
        skip = set(self.independent(self.top_level))
        tasks = [i for i, s in enumerate(self.model.states(self.top_level)) if s not in skip]
        pt = proba_top[:, tasks]
        score = pt.max(axis=0) if self.sequence_rule == "peak" else pt.sum(axis=0)
        total = score.sum()
        return score / total if total > 0 else np.full(len(tasks), 1.0 / len(tasks))

    def predict(self, data: Any) -> list[dict[str, Any]]:
        """Per sequence: every level's per-frame states under its name in ``levels``
        (marginal MAP; with ``decode='sequence'`` the top level's task frames carry the
        sequence's task) and in ``viterbi`` (the joint path), ``sequence_task``,
        ``sequence_proba`` ({task: P(task | y)}) and the posteriors ``proba``
        ({level: (T, card)}).  The paper's keys ``task``, ``primitive``,
        ``task_viterbi`` and ``primitive_viterbi`` name the top and bottom levels."""
        seqs = load_sequences(data)
        proba, paths = self._infer(seqs, viterbi=True)
        levels = self.model.levels
        names = {lv: self.model.states(lv) for lv in levels}
        top_states = names[self.top_level]
        skip = set(self.independent(self.top_level))
        tasks = [i for i, s in enumerate(top_states) if s not in skip]
        out = []
        for p, v in zip(proba, paths, strict=True):
            pt = p[self.top_level]
            post = self.sequence_posterior(pt) if tasks else np.zeros(0)
            best = tasks[int(post.argmax())] if tasks else None
            frame = {lv: p[lv].argmax(axis=1) for lv in levels}
            if self.decode == "sequence" and tasks:
                # collapse the tasks into one "some task" state, then name it
                indep = np.array([i for i in range(len(top_states)) if i not in tasks], int)
                merged = np.column_stack([pt[:, indep], pt[:, tasks].sum(axis=1)])
                pick = merged.argmax(axis=1)
                named = np.append(indep, best)  # the last column is "some task"
                frame[self.top_level] = named[pick]
            by_level = {lv: [names[lv][i] for i in frame[lv]] for lv in levels}
            viterbi = {lv: [names[lv][i] for i in v[lv]] for lv in levels}
            out.append(
                {
                    "levels": by_level,
                    "viterbi": viterbi,
                    "task": by_level[self.top_level],
                    "primitive": by_level[self.bottom_level],
                    "task_viterbi": viterbi[self.top_level],
                    "primitive_viterbi": viterbi[self.bottom_level],
                    "sequence_task": top_states[best] if tasks else None,
                    "sequence_proba": {
                        top_states[k]: float(x) for k, x in zip(tasks, post, strict=True)
                    },
                    "proba": {lv: p[lv] for lv in levels},
                }
            )
        return out

    # ------------------------------------------------------------------ evaluation
    def labels(self, level: str) -> list[str]:
        """A level's evaluated states: all but its independent ones."""
        skip = set(self.independent(level))
        return [s for s in self.model.states(level) if s not in skip]

    def evaluate(self, data: Any, predictions: list[dict[str, Any]] | None = None) -> Evaluation:
        """Tables IV and V, for every level, on labelled sequences (see the module
        docstring)."""
        seqs = load_sequences(data)
        preds = predictions if predictions is not None else self.predict(seqs)
        return evaluate_levels(
            [self.truth(s) for s in seqs],
            preds,
            {lv: self.labels(lv) for lv in self.model.levels},
            [self.sequence_label(s) for s in seqs],
            [s.get("name") for s in seqs],
            top_key=self.top_level,
            independent={lv: self.independent(lv) for lv in self.model.levels},
        )


def evaluate_levels(
    truths: Sequence[Mapping[str, Sequence[str | None]]],
    preds: Sequence[Mapping[str, Any]],
    labels: Mapping[str, Sequence[str]],
    sequence_truth: Sequence[str | None],
    names: Sequence[str | None] | None = None,
    top_key: str | None = None,
    independent: Mapping[str, Sequence[str]] | None = None,
) -> Evaluation:
    """Confusion matrices and accuracies of every level from per-frame predictions.

    Parameters
    ----------
    truths : sequence of mappings level -> labels per frame (None = unlabelled)
    preds : sequence of mappings
        ``preds[i]['levels'][level]`` (and optionally ``['viterbi'][level]``) per
        frame, and ``sequence_task``; a level a prediction does not give is skipped.
    labels : mapping level -> sequence of str
        The states each level is scored on, in matrix order (levels top to bottom);
        frames whose truth is not one of them (independent or unlabelled) do not count.
    sequence_truth : sequence of (str or None)
        Each sequence's true task.
    names : sequence of (str or None), optional
    top_key : str, optional
        Key of the true task in ``per_sequence`` (default the first level's name).
    independent : mapping level -> sequence of str, optional
        Each level's independent states: extra columns after ``labels[level]``, so
        that a scored frame recognised as one of them shows in its row (which then
        sums to 100 %) instead of vanishing from the matrix.
    """
    levels = list(labels)
    labels = {lv: list(labels[lv]) for lv in levels}
    independent = independent or {}
    columns = {
        lv: labels[lv] + [s for s in independent.get(lv, ()) if s not in labels[lv]]
        for lv in levels
    }
    counts = {lv: np.zeros((len(labels[lv]), len(columns[lv])), dtype=np.int64) for lv in levels}
    vcounts = {lv: c.copy() for lv, c in counts.items()}
    frames = dict.fromkeys(levels, 0)
    vframes = dict.fromkeys(levels, 0)
    right = 0
    per_sequence = []
    names = list(names) if names is not None else [None] * len(truths)
    for truth, p, seq_truth, name in zip(truths, preds, sequence_truth, names, strict=True):
        for lv in levels:
            t = truth.get(lv)
            if t is None:
                continue
            n = sum(x in labels[lv] for x in t)
            if lv in p.get("levels", {}):
                counts[lv] += confusion_matrix(t, p["levels"][lv], labels[lv], columns[lv])
                frames[lv] += n
            if lv in (p.get("viterbi") or {}):
                vcounts[lv] += confusion_matrix(t, p["viterbi"][lv], labels[lv], columns[lv])
                vframes[lv] += n
        guess = p.get("sequence_task")
        right += int(seq_truth is not None and guess == seq_truth)
        per_sequence.append({"name": name, top_key or levels[0]: seq_truth, "predicted": guess})
    n = len(truths)
    return Evaluation(
        levels,
        labels,
        counts,
        {lv: _accuracy(counts[lv], frames[lv]) for lv in levels},
        {lv: _accuracy(vcounts[lv], vframes[lv]) for lv in levels},
        right / n if n else float("nan"),
        per_sequence,
        columns,
    )


def evaluate_predictions(
    seqs: Sequence[Mapping[str, Any]],
    preds: Sequence[Mapping[str, Any]],
    task_labels: Sequence[str],
    primitive_labels: Sequence[str],
    independent: Iterable[str] = (),
) -> Evaluation:
    """Confusion matrices and accuracies of the paper's two levels (``task`` over
    ``primitive``) from per-frame predictions.

    ``preds[i]`` holds ``task`` and ``primitive`` lists (and optionally their
    ``*_viterbi`` versions and ``sequence_task``); missing entries are skipped.  The
    top-level truth follows DATA_FORMAT.md (:func:`top_truth`, with the top level's
    ``independent`` states).
    """
    independent = tuple(independent)
    truths, seq_truth, levelled = [], [], []
    for s, p in zip(seqs, preds, strict=True):
        T = len(s["primitive"]) if s.get("primitive") is not None else len(p["primitive"])
        prim = _labels(s.get("primitive"), T)
        top = top_truth(prim, _labels(s.get("task"), T), independent)
        truths.append({"task": top, "primitive": prim})
        seq_truth.append(_most_frequent(top, independent))
        entry = dict(p)
        if "task" in p:
            entry["levels"] = {"task": p["task"], "primitive": p["primitive"]}
        if "task_viterbi" in p:
            entry["viterbi"] = {"task": p["task_viterbi"], "primitive": p["primitive_viterbi"]}
        levelled.append(entry)
    return evaluate_levels(
        truths,
        levelled,
        {"task": list(task_labels), "primitive": list(primitive_labels)},
        seq_truth,
        [s.get("name") for s in seqs],
        independent={"task": independent},
    )
