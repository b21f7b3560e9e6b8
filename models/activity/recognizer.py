"""The paper's task / primitive recogniser on DATA_FORMAT datasets.

Wraps an :class:`~models.hhmm.HHMM` (``specs/activity.yaml`` by default) with the data
conventions of DATA_FORMAT.md and the evaluation protocol of the paper (sec. V):

* training is semi-supervised: the primitive labels are observed and the top level
  hidden (``top="unsupervised"``, the paper's setting), or both observed
  (``top="supervised"``);
* prediction per frame is the marginal MAP of each level (the paper's "maximum
  likelihood estimator"), and also the Viterbi joint path; per sequence, the task
  whose posterior peaks highest (``sequence_rule``), and optionally that task in every
  frame the top level gives to a task (``decode='sequence'``);
* constant attributes of a sequence (the object class; the spec's
  ``sequence_observations``) are entered once, on the top level's choice
  (:mod:`models.hhmm.sequence_obs`);
* observation nodes that depend on the task and the primitive back off to a shared
  primitive model for pairs the training data never showed (``backoff``);
* evaluation gives Tables IV and V: row-normalised confusion matrices in percent,
  with the frame-level accuracies of DATA_FORMAT.md ("The hierarchy the labels
  imply": a frame's top-level truth is APPRH or RETRT where its primitive is one of
  those, and the sequence's task otherwise; task accuracy over frames whose truth is
  a task, primitive accuracy over all labelled frames);
* the split trains on half the repetitions of every task and tests on the rest.
"""

from __future__ import annotations

import os
import re
import time
import warnings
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
    modulated_cpds,
    parse_sequence_observations,
    sequence_value,
)
from ..resources import builtin_spec

__all__ = [
    "DEFAULT_SPEC",
    "TASK_INDEPENDENT",
    "Recognizer",
    "Evaluation",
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
#: primitives that belong to no task: the top level shows them too
TASK_INDEPENDENT = ("APPRH", "RETRT")


def as_columns(seq: Any) -> dict[str, Any]:
    """A sequence as ``{column: values}``: a :class:`tracking.io.Sequence` (anything
    with ``features``, ``object``, ``task`` and ``primitive``) or a mapping already."""
    if isinstance(seq, Mapping):
        return dict(seq)
    if hasattr(seq, "features") and hasattr(seq, "primitive"):
        out: dict[str, Any] = dict(seq.features)
        out["object"] = list(seq.object)
        out["task"] = list(seq.task)
        out["primitive"] = list(seq.primitive)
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


def top_truth(primitive: Sequence[str | None], task: Sequence[str | None] | str | None):
    """Top-level truth per frame: APPRH / RETRT where the primitive is one of those,
    the sequence's task elsewhere, None where unlabelled."""
    T = len(primitive)
    tasks = [task] * T if task is None or isinstance(task, str) else list(task)
    seq_task = next((t for t in tasks if t), None)
    out = []
    for p, t in zip(primitive, tasks, strict=True):
        if p in TASK_INDEPENDENT:
            out.append(p)
        elif p is None:
            out.append(None)
        else:
            out.append(t or seq_task)
    return out


def sequence_task_of(seq: Mapping[str, Any]) -> str | None:
    """The sequence's task label (the first non-empty ``task`` cell)."""
    return next(
        (
            t
            for t in _labels(seq.get("task"), 0 if seq.get("task") is None else len(seq["task"]))
            if t
        ),
        None,
    )


def repetition_of(name: str | None) -> int | None:
    """Repetition number of a sequence named like ``pour_03`` (None if unnamed)."""
    if not name:
        return None
    m = re.search(r"(\d+)$", Path(str(name)).stem)
    return int(m.group(1)) if m else None


def split_by_repetition(
    sequences: Sequence[Mapping[str, Any]], train_fraction: float = 0.5
) -> tuple[list, list]:
    """Train on the first half of the repetitions of every task, test on the rest.

    Repetitions are ordered by the number at the end of the sequence's name
    (``pour_01`` ...), else by their order in the list.
    """
    by_task: dict[str, list] = {}
    for i, s in enumerate(sequences):
        rep = repetition_of(s.get("name"))
        by_task.setdefault(sequence_task_of(s) or "", []).append((rep if rep is not None else i, i))
    train, test = [], []
    for items in by_task.values():
        items.sort()
        n_train = max(1, int(round(len(items) * train_fraction))) if len(items) > 1 else 1
        for k, (_, i) in enumerate(items):
            (train if k < n_train else test).append(sequences[i])
    return train, test


def confusion_matrix(
    truth: Iterable[str | None], predicted: Iterable[str | None], labels: Sequence[str]
) -> np.ndarray:
    """Counts C[i, j] of frames with truth ``labels[i]`` predicted ``labels[j]``
    (frames whose truth is not in ``labels`` are skipped)."""
    index = {lab: i for i, lab in enumerate(labels)}
    C = np.zeros((len(labels), len(labels)), dtype=np.int64)
    for t, p in zip(truth, predicted, strict=True):
        if t in index and p in index:
            C[index[t], index[p]] += 1
        elif t in index:  # predicted outside the label set: counts as an error only
            C[index[t], index[t]] += 0
    return C


def _percent(C: np.ndarray) -> np.ndarray:
    rows = C.sum(axis=1, keepdims=True)
    return np.where(rows > 0, 100.0 * C / np.where(rows > 0, rows, 1), 0.0)


@dataclass
class Evaluation:
    """Tables IV and V of the paper on a test set.

    Attributes
    ----------
    task_labels, primitive_labels : list of str
        Row/column order of the matrices.
    task_counts, primitive_counts : ndarray of int
        Confusion counts (truth rows, prediction columns).
    task_accuracy, primitive_accuracy : float
        Frame-level accuracies in [0, 1] (DATA_FORMAT.md definitions).
    sequence_accuracy : float
        Fraction of sequences whose predicted task is right.
    viterbi_task_accuracy, viterbi_primitive_accuracy : float
        The same frame accuracies for the Viterbi joint path.
    per_sequence : list of dict
        Name, true and predicted task of each test sequence.
    """

    task_labels: list[str]
    primitive_labels: list[str]
    task_counts: np.ndarray
    primitive_counts: np.ndarray
    task_accuracy: float
    primitive_accuracy: float
    sequence_accuracy: float
    viterbi_task_accuracy: float
    viterbi_primitive_accuracy: float
    per_sequence: list[dict[str, Any]] = field(default_factory=list)

    @property
    def task_confusion(self) -> np.ndarray:
        """Table IV: row-normalised percentages."""
        return _percent(self.task_counts)

    @property
    def primitive_confusion(self) -> np.ndarray:
        """Table V: row-normalised percentages."""
        return _percent(self.primitive_counts)

    def summary(self) -> dict[str, Any]:
        """Plain data for ``summary.json``."""
        return {
            "task_accuracy": self.task_accuracy,
            "primitive_accuracy": self.primitive_accuracy,
            "sequence_accuracy": self.sequence_accuracy,
            "viterbi_task_accuracy": self.viterbi_task_accuracy,
            "viterbi_primitive_accuracy": self.viterbi_primitive_accuracy,
            "task_labels": self.task_labels,
            "primitive_labels": self.primitive_labels,
            "task_confusion": self.task_confusion.round(2).tolist(),
            "primitive_confusion": self.primitive_confusion.round(2).tolist(),
            "per_sequence": self.per_sequence,
        }

    def format_table(self, which: str = "task") -> str:
        """A confusion matrix as text, as the paper prints it."""
        labels = self.task_labels if which == "task" else self.primitive_labels
        M = self.task_confusion if which == "task" else self.primitive_confusion
        width = max(7, max(len(x) for x in labels) + 1)
        lines = [" " * width + "".join(f"{x:>{width}}" for x in labels)]
        for lab, row in zip(labels, M, strict=True):
            lines.append(f"{lab:<{width}}" + "".join(f"{v:>{width}.2f}" for v in row))
        return "\n".join(lines)


def _accuracy(C: np.ndarray, n_frames: int) -> float:
    return float(np.trace(C) / n_frames) if n_frames else float("nan")


class Recognizer:
    """Learn tasks over primitives and recognise both in new sequences.

    Parameters
    ----------
    spec : path, mapping or HHMM
        A ``kind: hhmm`` spec with a top level named ``task`` and a bottom level named
        ``primitive`` (level names are configurable below); default the paper's
        ``specs/activity.yaml``.
    top : {'unsupervised', 'supervised'}
        Whether the top-level truth is given to EM (default: hidden, as the paper).
    top_level, bottom_level : str, optional
        Level names (default: the spec's first and last levels).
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
        top: str = "unsupervised",
        top_level: str | None = None,
        bottom_level: str | None = None,
        decode: str = "frame",
        sequence_rule: str = "peak",
        backoff: bool = True,
        backoff_min_count: float = 0.5,
    ):
        if top not in ("unsupervised", "supervised"):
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
        self.top = top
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
        #: constant attributes of a sequence entered on the top-level choice (the spec's
        #: ``sequence_observations``; see models.hhmm.sequence_obs)
        self.sequence_observations: list[SequenceObservation] = parse_sequence_observations(
            self.model.structure.extra.get("sequence_observations"),
            self.model.structure,
            self.model.source,
        )
        self.fit_time_: float | None = None

    # ------------------------------------------------------------------ evidence
    def _frames(self, seq: Mapping[str, Any]) -> int:
        for f in self.model.features.features.values():
            for c in f.columns:
                if c in seq:
                    return len(seq[c])
        raise dbn.errors.EvidenceError("the sequence has none of the model's feature columns")

    def _evidence(
        self, seq: Mapping[str, Any], labels: bool, every_level: bool = False
    ) -> dict[str, Any]:
        T = self._frames(seq)
        ev = {k: v for k, v in seq.items() if k not in ("task", "primitive", "name")}
        if labels:
            prim = _labels(seq.get("primitive"), T)
            ev[self.bottom_level] = prim
            if self.top == "supervised" or every_level:
                ev[self.top_level] = top_truth(prim, _labels(seq.get("task"), T))
        return ev

    def _level_labels(self, seq: Mapping[str, Any]) -> dict[str, Any]:
        """Every level's labels the sequence has, hidden or not: what the grammar is
        checked against (a hidden level's labels attribute the moves below it)."""
        return self._evidence(seq, True, every_level=True)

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
            if ob.type != "discrete" and bottom in ob.depends_on and len(ob.depends_on) > 1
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
                if key in ("covariance", "prior", "frozen"):
                    continue
                if key == "cov" and data["covariance"] == "tied":
                    continue  # one matrix for every configuration: nothing to back off
                arr = np.array(data[key], dtype=float)
                arr[empty] = np.asarray(value, dtype=float)[rows[empty]]
                data[key] = arr
            net.cpds[ob.name] = type(cpd).from_dict(
                data, ob.name, list(ob.depends_on), axes, prior=ob.node.get("prior")
            )
        self.model._read_back()  # to_spec / save carry the backed-off parameters

    def _choice_weights(self, seqs, posterior) -> np.ndarray:
        """Each training sequence's top-level choice, shape (n, K): the labels with
        ``top='supervised'``, else the model's posterior (the peak over the frames of
        P(Q_t = k | y, labels): the task level stays hidden)."""
        states = list(self.model.states(self.top_level))
        if self.top == "supervised":
            out = np.zeros((len(seqs), len(states)))
            for i, s in enumerate(seqs):
                task = sequence_task_of(s)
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
        net = self.model.dbn
        top = self.top_level
        for key, idx in groups.items():
            l = entry_factors(self.sequence_observations, key, states)
            batch = [ev[i] for i in idx]
            saved = net.cpds[top], net.initial_cpds[top]
            try:
                if l is not None:
                    net.cpds[top], net.initial_cpds[top] = modulated_cpds(self.model, l)
                p = self.model.predict_proba(batch)
                v = self.model.viterbi(batch) if viterbi else [None] * len(batch)
            finally:
                net.cpds[top], net.initial_cpds[top] = saved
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
        states = self.model.states(self.top_level)
        tasks = [i for i, s in enumerate(states) if s not in TASK_INDEPENDENT]
        pt = proba_top[:, tasks]
        score = pt.max(axis=0) if self.sequence_rule == "peak" else pt.sum(axis=0)
        total = score.sum()
        return score / total if total > 0 else np.full(len(tasks), 1.0 / len(tasks))

    def predict(self, data: Any) -> list[dict[str, Any]]:
        """Per sequence: per-frame ``task`` and ``primitive`` (marginal MAP; with
        ``decode='sequence'`` the frames of a task carry the sequence's task),
        ``task_viterbi`` and ``primitive_viterbi`` (the joint path), ``sequence_task``,
        ``sequence_proba`` ({task: P(task | y)}) and the posteriors ``proba``."""
        seqs = load_sequences(data)
        proba, paths = self._infer(seqs, viterbi=True)
        top_states = self.model.states(self.top_level)
        bottom_states = self.model.states(self.bottom_level)
        tasks = [i for i, s in enumerate(top_states) if s not in TASK_INDEPENDENT]
        out = []
        for p, v in zip(proba, paths, strict=True):
            pt, pb = p[self.top_level], p[self.bottom_level]
            post = self.sequence_posterior(pt) if tasks else np.zeros(0)
            best = tasks[int(post.argmax())] if tasks else None
            frame_top = pt.argmax(axis=1)
            if self.decode == "sequence" and tasks:
                # collapse the tasks into one "some task" state, then name it
                indep = np.array([i for i in range(len(top_states)) if i not in tasks], int)
                merged = np.column_stack([pt[:, indep], pt[:, tasks].sum(axis=1)])
                pick = merged.argmax(axis=1)
                named = np.append(indep, best)  # the last column is "some task"
                frame_top = named[pick]
            out.append(
                {
                    "task": [top_states[i] for i in frame_top],
                    "primitive": [bottom_states[i] for i in pb.argmax(axis=1)],
                    "task_viterbi": [top_states[i] for i in v[self.top_level]],
                    "primitive_viterbi": [bottom_states[i] for i in v[self.bottom_level]],
                    "sequence_task": top_states[best] if tasks else None,
                    "sequence_proba": {
                        top_states[k]: float(x) for k, x in zip(tasks, post, strict=True)
                    },
                    "proba": {self.top_level: pt, self.bottom_level: pb},
                }
            )
        return out

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, data: Any, predictions: list[dict[str, Any]] | None = None) -> Evaluation:
        """Tables IV and V on labelled sequences (see the module docstring)."""
        seqs = load_sequences(data)
        preds = predictions if predictions is not None else self.predict(seqs)
        return evaluate_predictions(
            seqs,
            preds,
            [s for s in self.model.states(self.top_level) if s not in TASK_INDEPENDENT],
            list(self.model.states(self.bottom_level)),
        )


def evaluate_predictions(
    seqs: Sequence[Mapping[str, Any]],
    preds: Sequence[Mapping[str, Any]],
    task_labels: Sequence[str],
    primitive_labels: Sequence[str],
) -> Evaluation:
    """Confusion matrices and accuracies from per-frame predictions.

    ``preds[i]`` holds ``task`` and ``primitive`` lists (and optionally their
    ``*_viterbi`` versions and ``sequence_task``); missing entries are skipped.
    """
    task_labels, primitive_labels = list(task_labels), list(primitive_labels)
    Ct = np.zeros((len(task_labels),) * 2, dtype=np.int64)
    Cp = np.zeros((len(primitive_labels),) * 2, dtype=np.int64)
    Cvt, Cvp = Ct.copy(), Cp.copy()
    n_task = n_prim = 0
    right = 0
    per_sequence = []
    for s, p in zip(seqs, preds, strict=True):
        T = len(s["primitive"]) if s.get("primitive") is not None else len(p["primitive"])
        prim = _labels(s.get("primitive"), T)
        top = top_truth(prim, _labels(s.get("task"), T))
        n_task += sum(t in task_labels for t in top)
        n_prim += sum(x is not None for x in prim)
        if "task" in p:
            Ct += confusion_matrix(top, p["task"], task_labels)
            Cp += confusion_matrix(prim, p["primitive"], primitive_labels)
        if "task_viterbi" in p:
            Cvt += confusion_matrix(top, p["task_viterbi"], task_labels)
            Cvp += confusion_matrix(prim, p["primitive_viterbi"], primitive_labels)
        truth = sequence_task_of(s)
        guess = p.get("sequence_task")
        right += int(truth is not None and guess == truth)
        per_sequence.append({"name": s.get("name"), "task": truth, "predicted": guess})
    return Evaluation(
        task_labels,
        primitive_labels,
        Ct,
        Cp,
        _accuracy(Ct, n_task),
        _accuracy(Cp, n_prim),
        right / len(seqs) if seqs else float("nan"),
        _accuracy(Cvt, n_task),
        _accuracy(Cvp, n_prim),
        per_sequence,
    )
