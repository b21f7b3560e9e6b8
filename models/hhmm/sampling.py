"""Labelled datasets sampled from an HHMM's generative model (``hhmm simulate --spec``).

Every hierarchy declared in YAML can be exercised end to end without recordings: the
compiled DBN is sampled ancestrally (:meth:`HHMM.sample`), and each sequence becomes
a table in the dataset format (docs/DATA_FORMAT.md):

* one label column per level, named after the level, holding that frame's state at
  that level (every frame labelled; finish flags are not written, they are not data);
* the observation nodes' ``columns``: a discrete node's state names, a Gaussian or
  GMM node's values taken back through the observation layer
  (:meth:`~models.hhmm.features.ObservationFeatures.columns_of`: raw columns, or
  positions integrated from a sampled velocity; a standardised node with a fitted
  scaler is unscaled, one without is read in column units).  A node whose features
  lose information (``transform``, ``relative_to``, ``origin``, quaternions, raw
  values beside their velocity) cannot be sampled: :func:`check_sampleable` says which
  option, with its YAML path;
* each ``sequence_observations`` attribute as a constant column, drawn once per
  sequence from ``P(value | k)`` for k the sequence's most frequent top-level state
  among those its table covers (an attribute entered at every entry into a state has
  no single generative value when several such states occur; the sequence's task is
  the state it informs in training and evaluation).  Its ``table`` must be given.

Sequences are grouped by their *task*: the most frequent top-level label that is not
one of the level's ``independent`` states.  ``reps`` sequences are kept per
non-independent top-level state, by rejection: sequences are drawn in rounds and the
first ``reps`` of each task are kept, so each is a draw of the model conditioned on
that task, the dataset is balanced, and names follow the simulator's ``<task>_<rr>``
(``breakfast_01``), which the repetition split of ``hhmm demo`` and the reports read.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

import dbn

from .sequence_obs import SequenceObservation, parse_sequence_observations

if TYPE_CHECKING:
    from .model import HHMM

__all__ = [
    "SampledSequence",
    "check_sampleable",
    "dataset_names",
    "independent_states",
    "sample_dataset",
    "sequence_task",
]

#: rounds of rejection sampling (of twice the sequences needed) before giving up on a
#: task that is never a sequence's most frequent state
MAX_ROUNDS = 50
#: sequences per engine call
CHUNK = 32


@dataclass(frozen=True)
class SampledSequence:
    """One sampled sequence as a table of the dataset format.

    Attributes
    ----------
    name : str
        File stem, ``<task>_<rr>`` (lower case, characters outside ``[a-z0-9_.-]``
        replaced by ``_``).
    task : str
        The top-level state it was kept for (its most frequent non-independent one).
    columns : dict of str -> ndarray, shape (T,)
        Label columns (str), observation columns (float with NaN missing, or str with
        '' missing) and sequence-observation columns (str, constant).
    """

    name: str
    task: str
    columns: dict[str, np.ndarray]


def independent_states(level) -> tuple[str, ...]:
    """A level's task-independent states (the spec's ``independent:``; none if the
    spec or this version of the parser has no such option)."""
    return tuple(getattr(level, "independent", None) or ())


def sequence_task(top: np.ndarray, card: int, excluded: np.ndarray) -> int | None:
    """The most frequent top-level state of a sequence among the allowed ones.

    Parameters
    ----------
    top : ndarray of int, shape (T,)
        Top-level state per frame.
    card : int
        Number of top-level states K.
    excluded : ndarray of bool, shape (K,)
        States that cannot be the sequence's task.

    Returns
    -------
    int or None
        The state index (the lowest on a tie), None if every frame is excluded.
    """
    counts = np.bincount(top, minlength=card).astype(float)
    counts[excluded] = -1.0
    best = int(np.argmax(counts))
    return None if counts[best] <= 0 else best


def check_sampleable(model: HHMM, source: str | None = None) -> list[SequenceObservation]:
    """Refuse a spec whose data a sample cannot give, naming the YAML path.

    Returns
    -------
    list of SequenceObservation
        The spec's sequence observations (each with its table).

    Raises
    ------
    dbn.errors.SpecError
        An observation without parameters, one whose columns cannot be produced from
        its values, two producers of one column, or a sequence observation without
        ``table``.
    """

    def fail(path: str, message: str):
        raise dbn.errors.SpecError(path, message, source)

    s = model.structure
    owner: dict[str, str] = {lv.name: f"level '{lv.name}'" for lv in s.levels}
    for ob in s.observations:
        path = f"observations.{ob.name}"
        why = model.features.features[ob.name].not_invertible()
        if why is not None:  # first: parameters would not help
            fail(f"{path}.{why[0]}", f"cannot be sampled: {why[1]}")
        if model.dbn.cpds[ob.name] is None:
            want = {"discrete": "table", "gmm": "weights, mean and cov"}.get(
                ob.type, "mean and cov"
            )
            fail(f"{path}.cpd", f"no parameters to sample from (give cpd: {want})")
        for c in ob.columns:
            if c in owner:
                fail(f"{path}.columns", f"column '{c}' is also {owner[c]}'s")
            owner[c] = f"observation '{ob.name}'"
    seq_obs = parse_sequence_observations(s.extra.get("sequence_observations"), s, source)
    for obs in seq_obs:
        path = f"sequence_observations.{obs.name}"
        if not obs.table:
            fail(f"{path}.table", "no table to sample from (give P(value | state) per state)")
        if obs.column in owner:
            fail(f"{path}.column", f"column '{obs.column}' is also {owner[obs.column]}'s")
        owner[obs.column] = f"sequence observation '{obs.name}'"
    return seq_obs


def _stems(states: tuple[str, ...]) -> list[str]:
    """File-name stems of the states, distinct (a clash gets the state's index)."""
    stems = [re.sub(r"[^a-z0-9_.-]", "_", s.lower()) or "state" for s in states]
    return [f"{st}{i}" if stems.count(st) > 1 else st for i, st in enumerate(stems)]


def _tasks(model: HHMM) -> tuple[list[int], np.ndarray]:
    """(task state indices, (K,) bool mask of the independent top-level states)."""
    top = model.structure.levels[0]
    excluded = np.isin(top.states, independent_states(top))
    return [k for k in range(top.card) if not excluded[k]], excluded


def dataset_names(model: HHMM, reps: int) -> list[str]:
    """The sequence names :func:`sample_dataset` gives, in its order (known before
    sampling, so that a command can refuse to replace files first)."""
    top = model.structure.levels[0]
    stems = _stems(top.states)
    width = max(2, len(str(reps)))
    return [f"{stems[k]}_{r:0{width}d}" for k in _tasks(model)[0] for r in range(1, reps + 1)]


def _blank(columns: dict[str, np.ndarray], names: list[str], fraction: float, rng) -> None:
    """Blank exactly round(fraction * cells) of the cells of ``names`` (in place)."""
    T = len(columns[names[0]])
    cells = T * len(names)
    k = int(round(fraction * cells))
    if k == 0:
        return
    chosen = rng.choice(cells, size=k, replace=False)
    col, row = np.divmod(chosen, T)
    for c in np.unique(col):
        name = names[int(c)]
        arr = columns[name]
        arr[row[col == c]] = np.nan if arr.dtype.kind == "f" else ""


def sample_dataset(
    model: HHMM,
    reps: int,
    length: int,
    seed: int | None = None,
    missing: float = 0.0,
    progress: Callable[[int], None] | None = None,
    source: str | None = None,
) -> list[SampledSequence]:
    """``reps`` labelled sequences per non-independent top-level state.

    Parameters
    ----------
    model : HHMM
        With parameters for every observation node (given in the spec or fitted).
    reps : int
        Sequences kept per task (top-level state that is not ``independent``).
    length : int
        Frames per sequence T.
    seed : int, optional
        Everything (states, observations, missing cells, sequence attributes) is a
        function of the seed.
    missing : float in [0, 1)
        Fraction of the per-frame observation cells of each sequence blanked (exactly
        the rounded count, chosen uniformly; labels and sequence attributes are kept).
    progress : callable, optional
        Called with the number of sequences kept after each round.
    source : str, optional
        The spec's file, quoted in errors.

    Returns
    -------
    list of SampledSequence
        Grouped by task in the level's state order, ``reps`` each.

    Raises
    ------
    dbn.errors.SpecError
        See :func:`check_sampleable`.
    dbn.errors.ParameterError
        Bad ``reps``, ``length`` or ``missing``; or a task that is never the most
        frequent top-level state within ``MAX_ROUNDS`` rounds (the message says
        which, and how many were found).
    """
    reps = dbn.validate.count(reps, "reps")
    length = dbn.validate.count(length, "length")
    if not (isinstance(missing, int | float) and 0.0 <= missing < 1.0):
        raise dbn.errors.ParameterError(f"missing: expected a fraction in [0, 1), got {missing!r}")
    seq_obs = check_sampleable(model, source)
    s = model.structure
    top = s.levels[0]
    tasks, excluded = _tasks(model)
    if not tasks:
        raise dbn.errors.SpecError(
            "levels[0].independent", "every top-level state is independent: no task", source
        )
    rng = np.random.default_rng(seed)
    kept: dict[int, list[dict[str, np.ndarray]]] = {k: [] for k in tasks}
    # rounds of about twice the sequences needed, drawn in chunks (one engine call
    # each, vectorised over the chunk) so that the progress moves on long sequences
    budget = MAX_ROUNDS * max(2 * reps * len(tasks), 16)
    chunk = min(max(2 * reps * len(tasks), 16), CHUNK)
    drawn = 0
    while drawn < budget:
        for sample in model.sample(chunk, length, seed=int(rng.integers(2**63))):
            k = sequence_task(sample[top.name], top.card, excluded)
            if k is not None and len(kept[k]) < reps:
                kept[k].append(sample)
        drawn += chunk
        if progress is not None:
            progress(sum(len(v) for v in kept.values()))
        if all(len(v) == reps for v in kept.values()):
            break
    else:
        short = {top.states[k]: len(v) for k, v in kept.items() if len(v) < reps}
        raise dbn.errors.ParameterError(
            f"after {drawn} sampled sequences of {length} frames, top-level state(s) "
            + ", ".join(f"{k!r} ({n} of {reps})" for k, n in short.items())
            + f" of level '{top.name}' were too rarely the most frequent state of a "
            "sequence (try another length, or check that the spec can reach them)"
        )
    names = iter(dataset_names(model, reps))
    frame_cols = [c for ob in s.observations for c in ob.columns]
    out = []
    for k in tasks:
        for sample in kept[k]:
            cols = _columns(model, sample, seq_obs, rng)
            _blank(cols, frame_cols, missing, rng)
            out.append(SampledSequence(next(names), top.states[k], cols))
    return out


def _columns(
    model: HHMM, sample: dict[str, np.ndarray], seq_obs: list[SequenceObservation], rng
) -> dict[str, np.ndarray]:
    """The data table of one sample: labels, observation columns, sequence attributes."""
    s = model.structure
    cols: dict[str, np.ndarray] = {}
    for lv in s.levels:
        cols[lv.name] = np.asarray(lv.states, dtype=str)[np.asarray(sample[lv.name])]
    for ob in s.observations:
        f = model.features.features[ob.name]
        for c, v in f.columns_of(sample[ob.name]).items():
            cols[c] = np.asarray(v, dtype=str) if f.states is not None else v
    top = s.levels[0]
    T = len(sample[top.name])
    for obs in seq_obs:
        covered = np.array([k not in obs.table for k in top.states])
        k = sequence_task(np.asarray(sample[top.name]), top.card, covered)
        value = (
            "" if k is None else obs.states[rng.choice(len(obs.states), p=obs.table[top.states[k]])]
        )
        cols[obs.column] = np.full(T, value, dtype=object).astype(str)
    return cols
