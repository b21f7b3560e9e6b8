"""Hierarchical HMMs declared in YAML (``kind: hhmm``), compiled to a DBN.

An HHMM (Fine, Singer & Tishby 1998) is solved here as Murphy & Paskin (2001) do: as a
dynamic Bayesian network of per-level state nodes Q^d_t, finish flags F^d_t and
observation nodes O_t (DESIGN.md, "models/: the HHMM plugin"), made of the engine's
tabular CPDs with fixed copy rows and tied restart rows, and solved by the engine's
generic interface algorithm.  No HHMM-specific inference code exists: this module
translates specs, evidence and results.

>>> import dbn, models
>>> model = dbn.load("specs/hhmm_bnt_reference.yaml")      # doctest: +SKIP
>>> model.predict_proba(seq)["Q1"].shape                    # doctest: +SKIP
(12, 2)

References
----------
K. Murphy and M. Paskin, "Linear time inference in hierarchical HMMs", NIPS 2001.
S. Fine, Y. Singer and N. Tishby, "The hierarchical hidden Markov model", Machine
Learning 32, 1998.
"""

from __future__ import annotations

import copy
import os
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

import dbn
import dbn.cpds

from . import moves
from .compile import compile_dbn, f_parents, q_parents, read_parameters
from .features import DEFAULT_FPS, FeaturePipeline, discrete_indices
from .flat import FlatHMM, HiddenNode, build_flat_hmm
from .layout import d_parents, duration_states
from .spec import FLAG_STATES, HHMMStructure, duration_node, finish_node, parse_spec

__all__ = ["HHMM", "FlatHMM", "from_spec", "load_spec"]


def load_spec(path: str | os.PathLike) -> dict[str, Any]:
    """Read a YAML spec with the engine's safe reader (errors name the file and line).

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    dict
        The parsed spec (checked by :func:`from_spec`, not here).

    Raises
    ------
    dbn.errors.SpecError
        As :func:`dbn.read_spec` raises it.
    """
    return dbn.read_spec(path)


def from_spec(spec: Mapping[str, Any] | str | os.PathLike, source: str | None = None) -> HHMM:
    """Build an :class:`HHMM` from a ``kind: hhmm`` spec (a mapping or a YAML path).

    This is the ``from_spec`` registered with :func:`dbn.register_kind`.

    Parameters
    ----------
    spec : mapping, str or path-like
        The parsed spec, or the YAML file to read it from (:func:`load_spec`).
    source : str, optional
        The file a mapping came from, quoted in errors (a path is its own source).

    Returns
    -------
    HHMM

    Raises
    ------
    dbn.errors.SpecError
        At the YAML path of the first problem of the spec (or of reading the file).
    """
    if not isinstance(spec, Mapping):
        source = str(spec)
        spec = load_spec(spec)
    return HHMM(spec, source=source)


def _is_batch(data: Any) -> bool:
    return isinstance(data, Sequence) and not isinstance(data, str | Mapping)


class HHMM:
    """A hierarchical HMM compiled to a :class:`dbn` DynamicBayesianNetwork.

    Parameters
    ----------
    spec : mapping
        A ``kind: hhmm`` spec (docs/hhmm_spec.md).
    source : str, optional
        The file it came from, quoted in errors.

    Attributes
    ----------
    levels : list of str
        Level names, top to bottom; also the names of the Q nodes.
    finish_flags : list of str
        Names of the finish-flag nodes, ``F_<level>``, bottom first.
    observations : list of str
        Observation node names.
    history_ : list of float
        Total log-likelihood per EM iteration of the last :meth:`fit`.

    Notes
    -----
    A sequence is a mapping over T frames, keyed by any of: a level name (labels as
    state names with None for unlabelled frames, or ints with -1), a finish flag, an
    observation node (its evidence array: (T, dim) floats with NaN missing, or (T,)
    indices), or the observation nodes' data columns (then the spec's observation
    layer applies: quaternion hemisphere, velocities, standardisation).
    """

    #: the spec ``kind`` (model files record it)
    kind = "hhmm"

    def __init__(self, spec: Mapping[str, Any], source: str | None = None):
        self.source = source
        self._raw_spec = copy.deepcopy(dict(spec))
        # the grammar, and the parameters until the DBN is compiled: from then on the
        # compiled CPDs own them and the structure's arrays are read from the CPDs
        # (see `structure`)
        self._structure: HHMMStructure = parse_spec(spec, source)
        self._read_from: tuple = ()  # the CPDs the structure's parameters were read from
        s = self._structure
        self.levels = [lv.name for lv in s.levels]
        self.finish_flags = [finish_node(n) for n in reversed(self.levels)]
        if not s.top_finish:
            self.finish_flags = self.finish_flags[:-1]
        self.observations = [ob.name for ob in s.observations]
        self.features = FeaturePipeline.from_observations(s.observations)
        self._dbn = None
        self.history_: list[float] = []
        #: plain data saved with the model file beside its spec (``hhmm train`` records
        #: the data it was trained on as ``trained_on``)
        self.metadata: dict[str, Any] = {}
        #: the lines of the last fit's added moves (``FILE frame N: SHIFT: PUTBK -> LIFT added``)
        self.added_moves_: list[str] = []

    # ------------------------------------------------------------------ structure
    @property
    def structure(self) -> HHMMStructure:
        """The levels, grammar and observation nodes, with the current parameters.

        The compiled DBN's CPDs own the parameters once it exists: whenever they have
        been replaced (by :meth:`fit`, :meth:`with_cpds`) the structure's parameter
        arrays are read from them again (:func:`models.hhmm.compile.read_parameters`).
        """
        if self._dbn is not None and not _same(self._read_from, self._parameters()):
            self._read_parameters()
        return self._structure

    @structure.setter
    def structure(self, value: HHMMStructure) -> None:
        """A new structure (a widened grammar): the DBN is compiled again from it."""
        self._structure, self._dbn, self._read_from = value, None, ()

    def _parameters(self) -> tuple:
        net = self._dbn
        return (*net.cpds.values(), *net.initial_cpds.values())

    def _read_parameters(self) -> None:
        """Read the structure's parameter arrays from the compiled CPDs."""
        cpds, init = self._dbn.cpds, self._dbn.initial_cpds
        s = self._structure
        tables = {n: np.asarray(cpds[n].table) for n in self._hidden_names()}
        initial = {n: np.asarray(init[n].table) for n in self.levels}
        read_parameters(s, tables, initial)
        for ob in s.observations:
            if cpds[ob.name] is not None:
                ob.node["cpd"] = _plain(cpds[ob.name].to_dict())
        self._read_from = self._parameters()

    @property
    def online_weight_scale(self) -> float | dict[str, float]:
        """The factor of the emission weights in live inference (the spec's
        ``online.weight_scale``: a number for every node, or ``{node: factor}``,
        default 1): :meth:`online` and :func:`models.activity.live.live_beliefs` use
        :meth:`reweighted` with it."""
        scale = (self.structure.extra.get("online") or {}).get("weight_scale", 1.0)
        return dict(scale) if isinstance(scale, Mapping) else float(scale)

    def weight_factors(self, scale: float | Mapping[str, float]) -> dict[str, float]:
        """Per continuous observation node, its factor under ``scale``.

        Parameters
        ----------
        scale : float or mapping of str -> float
            A number > 0 for every node, or factors > 0 of some nodes (the others 1).

        Returns
        -------
        dict of str -> float

        Raises
        ------
        dbn.errors.ParameterError
            A factor that is not a number > 0, or a name that is no continuous
            observation node (``weight_scale.NAME``).
        """
        nodes = [ob.name for ob in self.structure.observations if not ob.discrete]
        if not isinstance(scale, Mapping):
            c = dbn.validate.number(scale, "weight_scale", positive=True)
            return dict.fromkeys(nodes, c)
        out = dict.fromkeys(nodes, 1.0)
        for name, c in scale.items():
            if name not in out:
                raise dbn.errors.ParameterError(
                    f"weight_scale.{name}: expected a continuous observation node (one of {nodes})"
                )
            out[name] = dbn.validate.number(c, f"weight_scale.{name}", positive=True)
        return out

    def reweighted(self, scale: float | Mapping[str, float]) -> HHMM:
        """A new model whose observation nodes' emission weights are their factor
        under ``scale`` times this one's (a node without ``weight`` has weight 1);
        this one is unchanged.

        Tempering (``weight: w``) multiplies a node's log-likelihood by w, so the
        new model's frame evidence is log p_new(y_t | z) = sum_n c_n w_n log
        p(y^n_t | pa_n) with the factors c_n (:meth:`weight_factors`); the CPDs and
        the transitions are the same.  With factors > 1 the evidence of a frame
        counts more against the transitions: a filter, which has no later frames to
        confirm a change, follows it sooner.

        Parameters
        ----------
        scale : float or mapping of str -> float
            A factor > 0 for every continuous observation node, or ``{node:
            factor}`` (the others 1).

        Returns
        -------
        HHMM
            ``self`` when every factor is 1.
        """
        factors = self.weight_factors(scale)
        if all(c == 1.0 for c in factors.values()):
            return self
        new = self.with_cpds({})
        for ob in new._structure.observations:
            if ob.name in factors:
                ob.node["weight"] = factors[ob.name] * float(ob.node.get("weight", 1.0))
                new._dbn.weights[ob.name] = ob.node["weight"]
        return new

    def with_cpds(
        self,
        cpds: Mapping[str, Any] | None = None,
        initial_cpds: Mapping[str, Any] | None = None,
    ) -> HHMM:
        """A new model whose compiled DBN has some CPDs replaced; this one is unchanged.

        Parameters
        ----------
        cpds, initial_cpds : mapping of str -> dbn.cpds.CPD, optional
            New CPDs of nodes of the compiled DBN (levels, finish flags, observation
            nodes) for slices t >= 1, and of the levels for slice 0.

        Returns
        -------
        HHMM
            Its structure, :meth:`to_spec` and model file carry the new parameters.

        Raises
        ------
        dbn.errors.ParameterError
            An unknown node or a CPD that does not fit it.
        """
        net = self.dbn.with_cpds(cpds, initial_cpds)
        new = copy.copy(self)
        new._structure = copy.deepcopy(self.structure)
        new.features = copy.deepcopy(self.features)
        new.metadata = copy.deepcopy(self.metadata)
        new.history_, new.added_moves_ = list(self.history_), list(self.added_moves_)
        new._dbn, new._read_from = net, ()
        return new

    @property
    def depth(self) -> int:
        return self.structure.depth

    def states(self, node: str) -> tuple[str, ...]:
        """State names of a level, a finish flag or a discrete observation.

        Parameters
        ----------
        node : str
            A level, finish flag (``F_<level>``) or discrete observation node name.

        Returns
        -------
        tuple of str
            In index order (a finish flag's are :data:`FLAG_STATES`, false first).

        Raises
        ------
        KeyError
            For any other name (a continuous observation included).
        """
        if node in self.levels:
            return self.structure.level(node).states
        if node in self.finish_flags:
            return FLAG_STATES
        for ob in self.structure.observations:
            if ob.name == node and ob.discrete:
                return tuple(ob.node["states"])
        raise KeyError(node)

    def to_dbn_spec(self) -> dict[str, Any]:
        """The compiled ``kind: dbn`` spec (Q, F and observation nodes).

        Returns
        -------
        dict
            A spec :func:`dbn.load` builds :attr:`dbn` from, with the structure's
            current parameters.
        """
        return compile_dbn(self.structure)

    @property
    def dbn(self):
        """The compiled DynamicBayesianNetwork (built on first use)."""
        if self._dbn is None:
            self._dbn = dbn.load(self.to_dbn_spec())
            self._read_from = self._parameters()  # compiled from the structure's values
        return self._dbn

    # ------------------------------------------------------------------ evidence
    def evidence(self, seq: Mapping[str, Any]) -> dict[str, np.ndarray]:
        """The compiled DBN's evidence for one sequence (see the class Notes).

        Parameters
        ----------
        seq : mapping
            One sequence over T frames, as in the class Notes.

        Returns
        -------
        dict str -> ndarray, shape (T,) or (T, dim)
            State indices (-1 missing) of the labelled levels, flags and discrete
            observations; feature values (NaN missing) of continuous observations.

        Raises
        ------
        dbn.errors.EvidenceError
            Unknown labels (naming the level and frame) or missing columns.
        """
        if not isinstance(seq, Mapping):
            raise dbn.errors.EvidenceError(
                f"a sequence is a mapping of node or column names to arrays, got {type(seq).__name__}"
            )
        out: dict[str, np.ndarray] = {}
        for name in self.levels + self.finish_flags:
            if name in seq and seq[name] is not None:
                out[name] = discrete_indices(seq[name], self.states(name), f"level '{name}'")
        for name, value in self.features.transform(seq).items():
            f = self.features.features[name]
            if f.states is not None:
                out[name] = discrete_indices(value, f.states, f"observation '{name}'")
            else:
                arr = np.asarray(value, dtype=float)
                out[name] = arr.reshape(len(arr), -1)
        if not out:
            raise dbn.errors.EvidenceError(
                "the sequence names none of the model's levels, observations or their columns "
                f"(levels {self.levels}, observations {self.observations})"
            )
        lengths = {k: len(v) for k, v in out.items()}
        if len(set(lengths.values())) > 1:
            raise dbn.errors.EvidenceError(f"sequence entries have different lengths: {lengths}")
        return out

    def _batch(self, data) -> tuple[list[dict[str, np.ndarray]], bool]:
        if _is_batch(data):
            return [self.evidence(s) for s in data], True
        return [self.evidence(data)], False

    def _hidden_names(self) -> list[str]:
        return self.levels + self.finish_flags

    def _select(self, result: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {k: np.asarray(result[k]) for k in self._hidden_names() if k in result}

    def _run(self, method: str, data, **kwargs):
        batch, is_batch = self._batch(data)
        res = getattr(self.dbn, method)(batch, **kwargs)
        out = [self._select(r) for r in res]
        return out if is_batch else out[0]

    # ------------------------------------------------------------------ inference
    def predict_proba(self, data):
        """Smoothed marginals P(X_t | y_1:T) per level and flag, ``{name: (T, card)}``.

        A batch (list of sequences) gives a list.  For flags, column 1 is P(true).

        Parameters
        ----------
        data : mapping or list of mappings
            One sequence, or a batch of them, as in the class Notes.

        Returns
        -------
        dict str -> ndarray, shape (T, card)
            Every level and finish flag; a list of such dicts for a batch.

        Raises
        ------
        dbn.errors.EvidenceError, dbn.errors.ZeroProbabilityError
            As :meth:`evidence` and :meth:`dbn.DynamicBayesianNetwork.log_probability`
            raise them.
        """
        return self._run("predict_proba", data)

    def filter(self, data):
        """Filtered marginals P(X_t | y_1:t), ``{name: (T, card)}`` (list for a batch).

        Parameters
        ----------
        data
            As in :meth:`predict_proba` (and raising as it does); the engine's
            forward pass alone (:meth:`dbn.DynamicBayesianNetwork.filter`).

        Returns
        -------
        dict str -> ndarray, shape (T, card), or a list of such dicts
        """
        return self._run("filter", data)

    def predict(self, data):
        """Per-frame marginal MAP state indices, ``{name: (T,)}`` (the paper's protocol).

        Parameters
        ----------
        data
            As in :meth:`predict_proba`, whose errors it raises too.

        Returns
        -------
        dict str -> ndarray of int, shape (T,), or a list of such dicts
            The argmax of :meth:`predict_proba` per frame (names: :meth:`decode`).
        """
        return self._run("predict", data)

    def viterbi(self, data):
        """The most probable joint path over every hidden node, ``{name: (T,)}``.

        Parameters
        ----------
        data
            As in :meth:`predict_proba`; errors as there.  The engine's max-product
            pass, :meth:`dbn.DynamicBayesianNetwork.viterbi`.

        Returns
        -------
        dict str -> ndarray of int, shape (T,), or a list of such dicts
        """
        return self._run("viterbi", data)

    def log_probability(self, data) -> np.ndarray | float:
        """log P(y_1:T) per sequence, shape (n,) (a float for one sequence).

        Parameters
        ----------
        data
            The sequences of :meth:`predict_proba`, with its errors.

        Returns
        -------
        float or ndarray, shape (n,)
        """
        batch, is_batch = self._batch(data)
        ll = np.asarray(self.dbn.log_probability(batch), dtype=float)
        return ll if is_batch else float(ll[0])

    def decode(self, indices: Mapping[str, np.ndarray]) -> dict[str, list[str]]:
        """State names of integer paths such as :meth:`predict`'s output.

        Parameters
        ----------
        indices : mapping str -> array of int, shape (T,)
            Paths of levels, flags or discrete observations (one sequence).

        Returns
        -------
        dict str -> list of str
            T state names per node.

        Raises
        ------
        KeyError
            For a node :meth:`states` does not know.
        """
        return {k: [self.states(k)[int(i)] for i in v] for k, v in indices.items()}

    # ------------------------------------------------------------------ learning
    def fit(
        self,
        data,
        max_iter: int = 50,
        tol: float = 1e-4,
        seed: int | None = None,
        n_jobs: int = 1,
        executor=None,
        progress: bool = False,
        strict_grammar: bool = False,
        labels: Sequence[Mapping[str, Any]] | None = None,
        names: Sequence[str | None] | None = None,
        **kwargs,
    ) -> HHMM:
        """EM over a batch of sequences (semi-supervised: label any level in any frame).

        Fits the observation layer's standardisation on ``data`` first (if the spec
        asks for it and it is not fitted), then reads the moves of the sub-HMMs that
        the labels show (:mod:`models.hhmm.moves`): ``grammar: from_labels`` sub-models
        take them as their structure, and a move the grammar forbids is added to the
        structure (a :class:`~models.hhmm.moves.GrammarWidenedWarning` per move, listed
        in ``added_moves_``) unless ``strict_grammar``.  Then it runs the engine's EM
        on the compiled DBN: expected counts of the Q rows (transition, restart,
        slice-1 start) and F rows (end) and of the observation CPDs, tied and fixed
        entries respected.

        Parameters
        ----------
        strict_grammar : bool
            Refuse labels that contradict the grammar instead of widening it.
        labels : list of mapping, optional
            Per sequence, ``{level: labels}`` to read the moves from (default: the
            levels' labels in ``data``); a caller that hides a level from EM still
            passes its labels here, as the recogniser does.
        names : list of str, optional
            Per sequence, the file or name quoted in messages (default: the sequence's
            ``name``, else ``sequence N``).

        Returns
        -------
        self

        Raises
        ------
        models.hhmm.moves.ForbiddenMoveError
            With ``strict_grammar``: the first labelled move the grammar forbids, with
            the file, frame, move and the YAML path to edit.
        """
        seqs = list(data) if _is_batch(data) else [data]
        if self.features.needs_fit:
            self.features.fit(seqs)
        batch = [self.evidence(s) for s in seqs]
        if names is None:
            names = [s.get("name") if isinstance(s, Mapping) else None for s in seqs]
        self._fit_structure(batch if labels is None else list(labels), names, strict_grammar)
        self._fit_min_frames(seqs, batch if labels is None else list(labels))
        self.dbn.fit(
            batch,
            max_iter=max_iter,
            tol=tol,
            seed=seed,
            n_jobs=n_jobs,
            executor=executor,
            progress=progress,
            **kwargs,
        )
        self.history_ = list(getattr(self.dbn, "history_", []))
        return self

    def _fit_structure(
        self, labels: Sequence[Mapping[str, Any]], names: Sequence[str | None], strict: bool
    ) -> None:
        """Read the labelled moves; learn ``from_labels`` sub-models and add (or, with
        ``strict``, refuse) the moves the grammar forbids.  Sets ``added_moves_``."""
        s = self.structure
        rows = moves.labels_of(self.levels, self.states, labels)
        found = moves.labelled_moves(s, rows)
        widened, notes = moves.structure_from_labels(s, found, self.source)
        for note in notes:
            warnings.warn(f"grammar from labels: {note}", UserWarning, stacklevel=3)
        forbidden = moves.forbidden_moves(widened, found)

        def where(lm):
            name = names[lm.sequence] if lm.sequence < len(names) else None
            return name or f"sequence {lm.sequence}"

        if forbidden and strict:
            lm = forbidden[0]
            text = moves.move_text(widened, lm.move)
            path = moves.yaml_path(self._raw_spec, widened, lm.move)
            spec = f"{self.source}: " if self.source else ""
            raise moves.ForbiddenMoveError(
                f"{where(lm)} frame {lm.frame}: {text}: the labels make a move the grammar "
                f"forbids (allow it at {spec}{path}, or train without strict grammar to add "
                f"it{f'; {len(forbidden) - 1} more such move(s)' if len(forbidden) > 1 else ''})",
                where(lm),
                lm.frame,
                text,
                path,
            )
        if forbidden:
            widened = moves.widen(widened, [lm.move for lm in forbidden])
        self.added_moves_ = [
            f"{where(lm)} frame {lm.frame}: {moves.move_text(widened, lm.move)} added"
            for lm in forbidden
        ]
        for line in self.added_moves_:
            warnings.warn(line, moves.GrammarWidenedWarning, stacklevel=3)
        if widened is not s:
            self.structure = widened  # recompiled from it (the learned values kept)

    def _fit_min_frames(self, seqs, labels: Sequence[Mapping[str, Any]]) -> None:
        """Turn the bottom level's ``min_duration`` (seconds) into ``min_frames``: the
        seconds times the training data's frame rate (each sequence's ``fps``, else the
        data format's 30; the lowest if they differ), rounded, and for every state never
        more than its shortest labelled segment (one that ends in another label), so
        that the labels stay possible.  Once set (a refit, a loaded model), kept."""
        s = self.structure
        lv = s.levels[-1]
        if lv.min_duration is None or lv.min_frames is not None:
            return
        rates = [float(q["fps"]) for q in seqs if isinstance(q, Mapping) and q.get("fps")]
        fps = min(rates) if rates else DEFAULT_FPS
        frames = np.full(lv.card, max(1, int(round(lv.min_duration * fps))), dtype=np.int64)
        rows = moves.labels_of(self.levels, self.states, labels)
        for row in rows:
            z = row[-1]
            if z is None or len(z) < 2:
                continue
            z = np.asarray(z)
            cut = np.flatnonzero(z[1:] != z[:-1]) + 1  # first frame of each new run
            starts = np.concatenate([[0], cut])
            lengths = np.diff(np.concatenate([starts, [len(z)]]))
            # a run counts if it is labelled, ends in another label (not the sequence's
            # end, not an unlabelled frame) and does not follow an unlabelled frame
            state = z[starts]
            ended = np.concatenate([z[cut] >= 0, [False]])
            after_label = np.concatenate([[True], z[cut - 1] >= 0])
            ok = (state >= 0) & ended & after_label
            np.minimum.at(frames, state[ok], lengths[ok])
        s = copy.deepcopy(s)
        s.levels[-1].min_frames = frames
        self.structure = s  # recompiled with the counter

    def sample(self, n: int, length: int, seed: int | None = None) -> list[dict[str, np.ndarray]]:
        """Draw ``n`` sequences of ``length`` frames from the generative model.

        Parameters
        ----------
        n, length, seed
            As in :meth:`dbn.DynamicBayesianNetwork.sample` (``length`` T).

        Returns
        -------
        list of dict
            Per sequence, every level and finish flag as (T,) state indices and every
            observation node as (T, dim) floats or (T,) state indices, in feature
            space (after the observation layer; :meth:`sample_dataset` gives data
            columns and labels).
        """
        out = self.dbn.sample(n, length, seed=seed)
        keep = set(self._hidden_names()) | set(self.observations)
        return [{k: np.asarray(v) for k, v in s.items() if k in keep} for s in out]

    def sample_dataset(
        self,
        reps: int,
        length: int,
        seed: int | None = None,
        missing: float = 0.0,
        progress=None,
    ) -> list:
        """A labelled dataset in the data format: ``reps`` sequences per top-level
        state that is not ``independent``, as tables of label columns (one per level),
        observation columns and sequence attributes (:func:`models.hhmm.sampling.sample_dataset`).

        Parameters
        ----------
        reps, length, seed, missing, progress
            As in :func:`models.hhmm.sampling.sample_dataset` (which lists the errors).

        Returns
        -------
        list of models.hhmm.sampling.SampledSequence
        """
        from .sampling import sample_dataset

        return sample_dataset(self, reps, length, seed, missing, progress, source=self.source)

    def online(
        self,
        lag: int = 0,
        fps: float | None = None,
        present: bool = False,
        weight_scale: float | Mapping[str, float] | None = None,
    ) -> OnlineHHMM:
        """A streaming recogniser: ``step(frame) -> {level: (card,)}`` filtered beliefs;
        with ``lag=L`` frames the fixed-lag smoothed beliefs about frame t - L (None for
        the first L frames; ``flush()`` gives the last L; see :class:`dbn.OnlineFilter`).
        Features that look ahead (``difference: central``) add their ``delay``: the
        beliefs are about frame ``t - behind`` (:class:`OnlineHHMM`), or, with
        ``present=True``, about frame t - L of the stream's own clock (the delay
        predicted across where L is shorter); ``fps`` is the
        stream's frame rate, needed by ``lag_seconds``.  The spec's fitted
        ``sequence_observations`` (the object class) are entered as soon as a frame
        holds them (:class:`OnlineHHMM`).

        Parameters
        ----------
        lag : int
            Frames of fixed lag, >= 0.
        fps : float, optional
            Frames per second of the stream.
        present : bool
            Count ``lag`` from the newest frame that arrived, the features' look-ahead
            included (:class:`OnlineHHMM`).
        weight_scale : float or mapping of str -> float, optional
            The emission weights' factor in the stream, for every node or per node
            (:meth:`reweighted`); default
            the spec's ``online.weight_scale`` (:attr:`online_weight_scale`, 1 if
            not given).

        Returns
        -------
        OnlineHHMM

        Raises
        ------
        dbn.errors.ParameterError
            If ``lag`` is not an integer >= 0.
        dbn.errors.EvidenceError
            If a feature's lag is in seconds (``lag_seconds``) and no valid ``fps``
            is given.
        """
        return OnlineHHMM(self, lag, fps, present, weight_scale)

    # ------------------------------------------------------------------ data
    def to_spec(self) -> dict[str, Any]:
        """The ``kind: hhmm`` spec with the current (learned) parameters.

        Every sub-model is written with explicit ``initial`` (slice 1), ``restart``
        and ``transitions`` / ``end`` tables over its children; the observation nodes
        carry their learned ``cpd`` and fitted ``scaler``.

        Returns
        -------
        dict
            Plain data that :class:`HHMM` rebuilds this model from.
        """
        s = self.structure
        levels = []
        for l, lv in enumerate(s.levels):
            entry: dict[str, Any] = {"name": lv.name, "states": list(lv.states)}
            if lv.description:
                entry["description"] = lv.description
            if not lv.fixed_zeros:
                entry["zeros"] = "learnable"
            if lv.prior:
                entry["prior"] = lv.prior
            if lv.independent:
                entry["independent"] = list(lv.independent)
            if lv.min_duration is not None:
                entry["min_duration"] = lv.min_duration
            if lv.min_frames is not None:
                entry["min_frames"] = dict(zip(lv.states, lv.min_frames.tolist(), strict=True))
            models = {}
            for k in range(lv.n_parents):
                idx = lv.children[k]
                m: dict[str, Any] = {"children": [lv.states[i] for i in idx]}
                if lv.from_labels and lv.from_labels[k] is not None:  # not fitted yet
                    duration = dict(
                        zip(m["children"], lv.from_labels[k][idx].tolist(), strict=True)
                    )
                    m["grammar"] = {"from_labels": True, "duration": duration}
                    models[k] = m
                    continue
                m["initial"] = lv.initial[k, idx].tolist()
                m["start"] = lv.restart[k, idx].tolist()
                if not (l == 0 and lv.restart_after_child):
                    whole = np.array_equal(idx, np.arange(lv.card))  # no N x N copy
                    block = lv.trans[k] if whole else lv.trans[k][np.ix_(idx, idx)]
                    m["transitions"] = _rows(block, m["children"])
                if lv.end is not None:
                    m["end"] = lv.end[k, idx].tolist()
                models[k] = m
            if l == 0:
                top = models[0]
                top.pop("children")
                if not (s.top_finish or lv.restart_after_child) and "initial" in top:
                    top["start"] = top.pop("initial")
                entry.update(top)
                if s.top_finish:
                    entry["finish"] = True
                if lv.restart_after_child:
                    entry["restart_after_child"] = True
            else:
                parent = s.levels[l - 1]
                entry["models"] = {parent.states[k]: m for k, m in models.items()}
            levels.append(entry)
        observations = {}
        for ob in s.observations:
            entry = {
                "type": ob.type,
                "columns": list(ob.columns),
                "depends_on": list(ob.depends_on),
            }
            entry.update({k: v for k, v in ob.node.items() if k not in ("type", "dim")})
            entry.update({k: v for k, v in ob.features.items() if k != "scaler"})
            scaler = self.features.features[ob.name].scaler()
            if scaler is not None:
                entry["scaler"] = scaler
            observations[ob.name] = _plain(entry)
        out: dict[str, Any] = {"kind": "hhmm"}
        if s.name:
            out["name"] = s.name
        if s.description:
            out["description"] = s.description
        out["levels"] = levels  # plain already (tolist), and the largest part: not walked
        out["observations"] = observations
        out.update(_plain(copy.deepcopy(s.extra)))
        return out

    def save(self, path: str | os.PathLike) -> None:
        """Write a safe model file (the engine's ``.npz`` + JSON header, no pickle)
        holding :meth:`to_spec`; read it back with :func:`dbn.load_model`.

        The engine writes to a temporary file and renames it, so a failure never
        leaves a partial file over a good one.

        Parameters
        ----------
        path : str or path-like
            The model file; :attr:`metadata` is saved with the spec.
        """
        dbn.save_model(self, path, extra={"metadata": self.metadata} if self.metadata else None)

    def _restore_extra(self, extra: Mapping[str, Any]) -> None:
        """Take back the ``metadata`` a model file carries (called by the loader)."""
        meta = extra.get("metadata") if isinstance(extra, Mapping) else None
        if isinstance(meta, Mapping):
            self.metadata = dict(meta)

    def _migrate_from(self, file_format: str | None) -> None:
        """Bring a model file of an older format up to date (called by the loader).

        Files named ``hhmm-dbn-model`` were written before levels declared their
        ``independent`` states, when the paper's spec was the only one with such
        states.  A level of such a file that declares none, and has the name and the
        states of a level of the built-in paper's spec, takes that level's
        declaration, so its evaluation is what it was when it was saved."""
        if file_format != "hhmm-dbn-model":
            return
        from ..resources import builtin_spec

        try:
            paper = parse_spec(load_spec(builtin_spec()))
        except (OSError, dbn.errors.DBNError):
            return
        for lv in self.structure.levels:
            same = next((p for p in paper.levels if p.name == lv.name), None)
            if not lv.independent and same is not None and same.states == lv.states:
                lv.independent = tuple(same.independent)

    @classmethod
    def load(cls, path: str | os.PathLike) -> HHMM:
        """Read a model file written by :meth:`save` (via :func:`dbn.load_model`).

        Parameters
        ----------
        path : str or path-like

        Returns
        -------
        HHMM
            With the saved parameters and :attr:`metadata`.

        Raises
        ------
        dbn.errors.ModelFileError
            Missing or corrupted file, another version, or not an HHMM.
        """
        model = dbn.load_model(path)
        if not isinstance(model, cls):
            raise dbn.errors.ModelFileError(f"{path}: holds a {type(model).__name__}, not an HHMM")
        return model

    # ------------------------------------------------------------------ flat HMM
    def _tables(self):
        """(t >= 1 CPDs, slice-0 CPDs) of the compiled DBN: the engine's after fit,
        else built from the compiled spec with the engine's own CPD classes."""
        if self._dbn is not None:
            return self._dbn.cpds, self._dbn.initial_cpds
        spec = self.to_dbn_spec()["nodes"]
        card = {n: len(v["states"]) for n, v in spec.items() if "states" in v}
        cpds, init = {}, {}
        for name, node in spec.items():
            parents = list(node.get("previous", [])) + list(node.get("parents", []))
            decl = {
                k: v
                for k, v in node.items()
                if k not in ("cpd", "initial", "type", "parents", "previous")
            }
            if "cpd" not in node:
                continue
            cls = dbn.cpds.cpd_class(node["type"])
            cpds[name] = cls.from_dict(
                node["cpd"], name, parents, [card[p] for p in parents], **decl
            )
            if "initial" in node:
                same = list(node.get("parents", []))
                init[name] = dbn.cpds.TabularCPD.from_dict(
                    node["initial"], name, same, [card[p] for p in same], **decl
                )
        return cpds, init

    def to_flat_hmm(
        self, finish_flags: bool = True, prune: bool = True, weighted: bool = False
    ) -> FlatHMM:
        """The equivalent flat HMM over joint states (see :mod:`models.hhmm.flat`).

        Parameters
        ----------
        finish_flags : bool
            Joint state (Q^1..Q^D, F^2..F^D [, F^1]): exactly equivalent for the
            likelihood, all marginals and the joint Viterbi path.  False: states over
            (Q^1..Q^D) with the flags summed into the transition, exact for the
            likelihood and the Q marginals.
        prune : bool
            Drop joint states unreachable from the start (e.g. a child under a parent
            that never calls it).
        weighted : bool
            Multiply each observation node's log-likelihood by its emission weight
            (``weight:``, tempering), as the engine's inference does: the flat HMM then
            gives the engine's posteriors.  Default: the untempered emissions.

        Returns
        -------
        FlatHMM
            ``start`` (S,), ``transition`` (S, S) and ``log_emission(seq) -> (T, S)``
            taking the same sequences as this model.
        """
        cpds, init = self._tables()
        missing = [o for o in self.observations if o not in cpds]
        if missing:
            raise dbn.errors.ParameterError(
                f"observation '{missing[0]}' has no parameters yet (fit the model first)"
            )
        s = self.structure
        hidden = []
        for l, lv in enumerate(s.levels):
            prev, same = q_parents(s, l)
            hidden.append(
                HiddenNode(
                    lv.name,
                    lv.states,
                    tuple(prev),
                    tuple(same),
                    np.asarray(cpds[lv.name].table),
                    np.asarray(init[lv.name].table),
                )
            )
        for l, lv in enumerate(s.levels):  # duration counters: part of the joint state
            if lv.counts_duration:
                name = duration_node(lv.name)
                prev, same = d_parents(s, l)
                hidden.append(
                    HiddenNode(
                        name,
                        duration_states(s, l),
                        tuple(prev),
                        tuple(same),
                        np.asarray(cpds[name].table),
                        np.asarray(init[name].table),
                    )
                )
        for l in reversed(range(s.depth)):
            if l == 0 and not s.top_finish:
                continue
            name = finish_node(s.levels[l].name)
            hidden.append(
                HiddenNode(
                    name, FLAG_STATES, (), tuple(f_parents(s, l)), np.asarray(cpds[name].table)
                )
            )

        # the emission weights (tempering) the engine applies to the log-likelihoods
        if not weighted:
            weights = {}
        elif self._dbn is not None:
            weights = dict(self._dbn.weights)
        else:
            nodes = self.to_dbn_spec()["nodes"]
            weights = {o: float(nodes[o].get("weight", 1.0)) for o in self.observations}

        def loglik_of(ob_name):
            cpd = cpds[ob_name]
            weight = weights.get(ob_name, 1.0)

            def loglik(seq):
                return weight * np.asarray(cpd.log_likelihood(self.evidence(seq)[ob_name]))

            return loglik

        rows = [(ob.depends_on, loglik_of(ob.name)) for ob in s.observations]

        def hidden_evidence(seq):
            ev = self.evidence(seq)
            return {k: v for k, v in ev.items() if k in self._hidden_names()}

        return build_flat_hmm(hidden, self.finish_flags, rows, hidden_evidence, finish_flags, prune)

    def __repr__(self) -> str:
        shape = " > ".join(f"{lv.name}({lv.card})" for lv in self.structure.levels)
        return f"HHMM({shape}; observations {self.observations})"


class OnlineHHMM:
    """Frame-by-frame recognition: the observation layer's online features, then the
    engine's online filter (fixed-lag smoother with ``lag`` > 0 frames:
    :class:`dbn.OnlineFilter`).

    The spec's sequence observations (``sequence_observations``: the object class),
    once fitted, are entered as soon as a frame holds their column: from then on the
    beliefs are those of the model with the attribute observed on the top level's
    choice (:func:`models.hhmm.sequence_obs.modulated_model`, what the offline
    recogniser uses), exactly, because the frames seen so far are replayed through
    that model's filter.  So until every attribute is known the evidence of the
    frames seen is kept (none at all when the first frame names them, as in the data
    format, where the ``object`` column is filled in every frame), at most
    ``max_replay`` frames: a stream that has not named them by then goes on without
    them (a warning says so) in O(lag) memory.  Beliefs already returned are not
    revised.  An attribute whose value changes within the stream is refused.

    With ``present=True`` the lag counts on the stream's clock, the features'
    look-ahead included: after frame t arrived, :meth:`step` gives the beliefs about
    frame t - lag given what is known then, the evidence of frames up to r = t - delay.
    With lag >= delay that is the engine's fixed-lag belief at lag - delay; with a
    shorter lag (lag 0: the present frame) the filtered belief of frame r predicted
    k = delay - lag frames ahead, P(Q_{t-lag} | y_0:r) = sum_z P(z_r | y_0:r)
    P(z_{r+k} | z_r) (:meth:`dbn.OnlineFilter.predict`: k steps of the transition
    without evidence), and before any evidence (r < 0) the prior of frame t - lag.
    So a robot reads a belief about the frame it is at, not one about ``delay`` frames
    ago held for it; :func:`models.activity.live.live_beliefs` evaluates these.
    :meth:`flush` then gives the frames not yet returned the same way (with the last
    frames' evidence, whose differences the features end one-sided).

    Parameters
    ----------
    model : HHMM
    lag : int
        Frames of fixed lag: of the engine's smoother, or with ``present`` of the
        stream's clock.
    fps : float, optional
        The stream's frame rate (needed by features whose lag is in seconds).
    present : bool
        Count ``lag`` from the newest frame that arrived (above).
    weight_scale : float or mapping of str -> float, optional
        The stream's beliefs are those of ``model.reweighted(weight_scale)`` (the
        emission weights times ``weight_scale``, for every node or per node); default
        the spec's ``online.weight_scale`` (:attr:`HHMM.online_weight_scale`).  Offline
        smoothing keeps the weights it was fitted with; a filter has only the past,
        and with the weights that suit smoothing it follows a change of primitive or
        task frames late (models.activity.live, "weight_scale").

    Attributes
    ----------
    delay : int
        Frames the features look ahead (a central difference: :class:`OnlineFeatures`).
    behind : int
        ``delay + lag`` (``lag`` with ``present``): after frame t, :meth:`step` gives
        the beliefs about frame ``t - behind``.
    ahead : int
        Frames the newest filtered belief is predicted ahead (``delay - lag`` with
        ``present`` when positive, else 0).
    """

    #: frames kept for the replay while a sequence observation is unknown (5.5 min at
    #: 30 fps, a few tens of MB)
    max_replay = 10_000

    def __init__(
        self,
        model: HHMM,
        lag: int = 0,
        fps: float | None = None,
        present: bool = False,
        weight_scale: float | Mapping[str, float] | None = None,
    ):
        from .sequence_obs import parse_sequence_observations

        if isinstance(lag, bool) or not isinstance(lag, int | np.integer) or lag < 0:
            raise dbn.errors.ParameterError(f"lag: expected a number of frames >= 0, got {lag!r}")
        if weight_scale is None:
            weight_scale = model.online_weight_scale
        #: the emission weights' factors, per continuous observation node (the beliefs
        #: are those of ``self.model``, the model reweighted with them)
        self.weight_scale = model.weight_factors(weight_scale)
        self.model = model.reweighted(self.weight_scale)
        self._features = model.features.online(fps)
        self.delay = self._features.delay
        self.lag = int(lag)
        self.present = bool(present)
        # the engine's lag: with `present`, the part of the stream's lag that the
        # look-ahead leaves (the rest of the way, if any, is predicted)
        self._engine_lag = max(0, self.lag - self.delay) if self.present else self.lag
        self.ahead = max(0, self.delay - self.lag) if self.present else 0
        self.behind = self.lag if self.present else self.delay + self.lag
        self._filter = model.dbn.online(self._engine_lag)
        self._labels: list[dict[str, int]] = []  # label evidence of the delayed frames
        s = model.structure
        declared = parse_sequence_observations(
            s.extra.get("sequence_observations"), s, model.source
        )
        #: the fitted sequence observations (a table per top-level state)
        self.sequence_observations = [o for o in declared if o.table is not None]
        #: their state indices once known (-1: not yet)
        self.sequence_values = [-1] * len(self.sequence_observations)
        self._raw: list[Any] = [None] * len(self.sequence_observations)  # last cells read
        #: the engine evidence of every frame so far, while an attribute is unknown
        self._seen: list[dict[str, Any]] | None = [] if self.sequence_observations else None
        self.t = 0

    @property
    def window(self) -> int:
        """Frames held by the fixed-lag window (at most lag + 1)."""
        return self._filter.window

    def flush(self) -> list[dict[str, np.ndarray]]:
        """Beliefs ``{level or flag: (card,)}`` of the frames :meth:`step` has not
        returned yet (the last ``behind``), oldest first, smoothed on every frame seen.

        Returns
        -------
        list of dicts str -> ndarray, shape (card,)
            At most ``behind`` of them, one per frame not yet returned.
        """
        out = []
        if self.ahead:  # frames max(0, t - lag) .. t - 1, each from the evidence up to
            # `ahead` frames before it: the prior where there is none (a stream
            # shorter than its delay, so that nothing has been filtered yet)
            first = max(0, self.t - self.lag)
            out += [
                self._named(self._filter.predict(f + 1))
                for f in range(first, min(self.t, self.ahead))
            ]
        for ev in self._features.flush():
            beliefs = self._step_filter({**self._labels.pop(0), **ev})
            if self.ahead:
                if self._filter.t - 1 + self.ahead < self.t:  # not past the stream's end
                    out.append(self._named(self._filter.predict(self.ahead)))
            elif beliefs is not None:
                out.append(beliefs)
        return out + [self._named(b) for b in self._filter.flush()]

    def _named(self, beliefs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {k: np.asarray(beliefs[k]) for k in self.model._hidden_names() if k in beliefs}

    def _read_sequence_values(self, frame: Mapping[str, Any]) -> bool:
        """Take the attributes this frame holds; True if one became known."""
        from .sequence_obs import sequence_value

        new = False
        for i, obs in enumerate(self.sequence_observations):
            raw = frame.get(obs.column)
            if raw is None or raw is self._raw[i] or (isinstance(raw, str) and raw == self._raw[i]):
                continue  # absent, or the value of the last frame (already checked)
            self._raw[i] = raw
            try:
                v = sequence_value({obs.column: [raw]}, obs)
            except dbn.errors.EvidenceError as exc:
                raise dbn.errors.EvidenceError(f"frame {self.t}: {exc}") from None
            if v < 0:
                continue
            known = self.sequence_values[i]
            if known >= 0 and v != known:
                raise dbn.errors.EvidenceError(
                    f"frame {self.t}: column '{obs.column}' ({obs.name}) must hold one value "
                    f"per sequence, got {obs.states[known]!r} then {obs.states[v]!r}"
                )
            if known < 0:
                self.sequence_values[i], new = v, True
        return new

    def _enter_sequence_values(self) -> None:
        """Restart the filter on the model with the known attributes entered and
        replay the frames seen (their beliefs were returned already)."""
        from .sequence_obs import entry_factors, modulated_dbn

        states = self.model.states(self.model.levels[0])
        l = entry_factors(self.sequence_observations, self.sequence_values, states)
        self._filter = modulated_dbn(self.model, l).online(self._engine_lag)
        for ev in self._seen:
            self._filter.step(ev)
        if min(self.sequence_values) >= 0:
            self._seen = None  # every attribute known: nothing will be replayed again

    def _give_up_sequence_values(self) -> None:
        missing = [
            o.column
            for o, v in zip(self.sequence_observations, self.sequence_values, strict=True)
            if v < 0
        ]
        warnings.warn(
            f"column(s) {', '.join(map(repr, missing))} not seen in the first "
            f"{self.max_replay} frames: the stream goes on without them",
            RuntimeWarning,
            stacklevel=3,
        )
        self.sequence_observations = [
            o
            for o, v in zip(self.sequence_observations, self.sequence_values, strict=True)
            if v >= 0
        ]
        self.sequence_values = [v for v in self.sequence_values if v >= 0]
        self._raw = [None] * len(self.sequence_values)
        self._seen = None

    def step(self, frame: Mapping[str, Any]) -> dict[str, np.ndarray] | None:
        """Beliefs ``{level or flag: (card,)}`` after one frame of data: about the frame
        ``behind`` frames back (filtered when ``behind`` is 0); None before it exists.

        Parameters
        ----------
        frame : mapping
            One frame's data: observation columns (or observation nodes' values),
            optionally level labels and the sequence observations' columns.

        Returns
        -------
        dict str -> ndarray, shape (card,), or None
            The beliefs of every level and finish flag (predicted ones with
            ``present`` and ``ahead`` > 0, the prior before any evidence).

        Raises
        ------
        dbn.errors.EvidenceError
            For an unknown label or a bad value, or a sequence observation's column
            changing value within the stream.
        dbn.errors.ZeroProbabilityError
            If the frame's evidence is impossible given the stream so far.
        """
        labels: dict[str, int] = {}
        for name in self.model.levels + self.model.finish_flags:
            if name in frame and frame[name] is not None:
                labels[name] = int(
                    discrete_indices([frame[name]], self.model.states(name), name)[0]
                )
        self._labels.append(labels)
        if self.sequence_observations and self._read_sequence_values(frame):
            self._enter_sequence_values()
        self.t += 1
        ev = self._features.step(frame)
        if ev is None:  # the features of the oldest frame need frames still to come
            if self.ahead and self.t > self.lag:  # no evidence yet: the prior of t - lag
                return self._named(self._filter.predict(self.t - self.lag))
            return None
        beliefs = self._step_filter({**self._labels.pop(0), **ev})
        if self.ahead:  # filtered up to frame t - delay: predicted to frame t - lag
            return self._named(self._filter.predict(self.ahead))
        return beliefs

    def _step_filter(self, ev: dict[str, Any]) -> dict[str, np.ndarray] | None:
        """One frame's evidence into the filter (kept for a replay while a sequence
        observation is unknown)."""
        if self._seen is not None:
            self._seen.append(ev)
            if len(self._seen) > self.max_replay:
                self._give_up_sequence_values()
        beliefs = self._filter.step(ev)
        return None if beliefs is None else self._named(beliefs)


def _rows(matrix: np.ndarray, labels: list[str]) -> list[list[float]] | dict[str, dict]:
    """A transition matrix as spec data: nested lists, or ``{i: {j: p}}`` over its
    non-zero entries when most entries are zero (a grammar over many states), so that
    the spec and the model file grow with the allowed moves, not with N^2.  Both forms
    read back to the same numbers."""
    rows, cols = np.nonzero(matrix)
    if 4 * rows.size >= matrix.size:
        return matrix.tolist()
    out: dict[str, dict[str, float]] = {label: {} for label in labels}
    for i, j, p in zip(rows.tolist(), cols.tolist(), matrix[rows, cols].tolist(), strict=True):
        out[labels[i]][labels[j]] = p
    return out


def _same(a: tuple, b: tuple) -> bool:
    """The same CPD objects (CPDs are values: a changed parameter is a new object)."""
    return len(a) == len(b) and all(x is y for x, y in zip(a, b, strict=True))


def _plain(obj):
    """Convert numpy values inside nested containers into plain Python (YAML-safe)."""
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    return obj
