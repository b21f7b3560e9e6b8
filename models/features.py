"""The observation layer: data columns -> observation-node arrays.

What an HHMM spec's observation node may ask of its columns (docs/hhmm_spec.md):

* ``quaternion: true`` (automatic for four columns ending in ``_qw _qx _qy _qz``): q
  and -q are the same rotation, so a Gaussian would see two clusters.  The sign is
  made continuous through time (each frame on the side of the last valid one) and the
  whole sequence is then put on the hemisphere of its first valid frame (w >= 0).
  The rule is causal, so the online recogniser computes the same features.
* ``derive: raw | velocity | both`` with ``lag: L``: the paper's features are *motion*;
  mirror-image primitives (lift / put back, tilt / untilt) differ only in the sign of
  their velocity.  The velocity is the backward difference ``(x_t - x_{t-L}) / L`` per
  frame; it is NaN where either end is missing or t < L (propagated, never invented),
  and causal, for the same reason as above.
* ``relative_to: [columns]``: subtract other columns first (the hand relative to the
  object: the paper's features describe the *interaction* of hand and object).
* ``standardize: true``: per-dimension centring and scaling fitted on the training
  data (NaN ignored), stored in the spec as ``scaler: {mean, scale}``.
* ``every: N``: enter the node's evidence only every N-th frame (others missing), so
  that a constant attribute (the object class) does not multiply its evidence by the
  sequence length.

Discrete columns hold state names or indices; None, '' and NaN are missing (-1).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

import dbn

__all__ = [
    "quaternion_hemisphere",
    "backward_difference",
    "ObservationFeatures",
    "FeaturePipeline",
    "discrete_indices",
]

_QUAT_SUFFIXES = ("_qw", "_qx", "_qy", "_qz")


def quaternion_hemisphere(q: np.ndarray) -> np.ndarray:
    """Sign-continuous quaternions on the hemisphere of the first valid frame.

    Parameters
    ----------
    q : ndarray, shape (T, 4)
        Quaternions (w, x, y, z) per frame; rows with any NaN are left as they are.

    Returns
    -------
    ndarray, shape (T, 4)
        ``s_t q_t`` with s_t in {-1, +1} such that ``q_t . q_prev >= 0`` for the last
        valid frame ``q_prev`` before t, and ``w >= 0`` at the first valid frame.
    """
    q = np.array(q, dtype=float, copy=True)
    valid = np.flatnonzero(~np.isnan(q).any(axis=1))
    if valid.size == 0:
        return q
    # a sign flip between consecutive valid frames where their dot product is negative;
    # the cumulative parity of the flips gives each frame's sign
    dots = np.einsum("ij,ij->i", q[valid[1:]], q[valid[:-1]])
    parity = np.concatenate([[0], np.cumsum(dots < 0) % 2])
    sign = np.where(parity == 1, -1.0, 1.0)
    if q[valid[0], 0] < 0:
        sign = -sign
    q[valid] *= sign[:, None]
    return q


def backward_difference(x: np.ndarray, lag: int) -> np.ndarray:
    """Per-frame velocity ``(x_t - x_{t-lag}) / lag``, shape (T, D); NaN for t < lag."""
    x = np.asarray(x, dtype=float)
    out = np.full_like(x, np.nan)
    if len(x) > lag:
        out[lag:] = (x[lag:] - x[:-lag]) / lag
    return out


def discrete_indices(values: Any, states: Sequence[str], where: str) -> np.ndarray:
    """State indices (-1 = missing) from names, indices, None, '' or NaN.

    Raises
    ------
    dbn.errors.EvidenceError
        Naming ``where`` and the frame of the first unknown value.
    """
    arr = np.asarray(values, dtype=object).reshape(-1)
    if arr.dtype.kind in "iu":
        return arr.astype(np.int64)
    index = {s: i for i, s in enumerate(states)}
    out = np.empty(len(arr), dtype=np.int64)
    for t, v in enumerate(arr):
        if v is None or (isinstance(v, float) and np.isnan(v)) or v == "":
            out[t] = -1
        elif isinstance(v, int | np.integer) and not isinstance(v, bool):
            if not -1 <= v < len(states):
                raise dbn.errors.EvidenceError(f"{where} frame {t}: state index {v} out of range")
            out[t] = int(v)
        elif str(v) in index:
            out[t] = index[str(v)]
        else:
            raise dbn.errors.EvidenceError(
                f"{where} frame {t}: unknown state {v!r} (expected one of {list(states)})"
            )
    return out


class ObservationFeatures:
    """Column -> feature transform of one observation node.

    Parameters
    ----------
    name : str
        The observation node.
    columns : sequence of str
        Its data columns, D_raw of them.
    derive : {'raw', 'velocity', 'both'}
        Raw columns, their velocities, or both (raw first): output dim D_raw or 2 D_raw.
    lag : int
        Frames of the backward difference.
    quaternion : bool, optional
        Treat the columns as one quaternion (default: inferred from the names).
    standardize : bool
        Centre and scale with statistics fitted on the training data.
    scaler : mapping, optional
        ``{mean: (dim,), scale: (dim,)}`` already fitted.
    every : int
        Keep the evidence of every ``every``-th frame only.
    relative_to : sequence of str, optional
        Columns subtracted from ``columns`` (same count) before anything else.
    states : sequence of str, optional
        For a discrete node: its states (then no transform applies).
    """

    def __init__(
        self,
        name: str,
        columns: Sequence[str],
        derive: str = "raw",
        lag: int = 1,
        quaternion: bool | None = None,
        standardize: bool = False,
        scaler: Mapping[str, Any] | None = None,
        every: int = 1,
        states: Sequence[str] | None = None,
        relative_to: Sequence[str] | None = None,
    ):
        self.name = name
        self.columns = tuple(columns)
        self.relative_to = tuple(relative_to) if relative_to else None
        if self.relative_to is not None and len(self.relative_to) != len(self.columns):
            raise dbn.errors.ParameterError(
                f"observation '{name}': relative_to names {len(self.relative_to)} columns, "
                f"it needs {len(self.columns)} (one per column)"
            )
        self.derive = derive
        self.lag = int(lag)
        if quaternion is None:
            quaternion = len(self.columns) == 4 and all(
                c.endswith(s) for c, s in zip(self.columns, _QUAT_SUFFIXES, strict=True)
            )
        self.quaternion = bool(quaternion)
        self.standardize = bool(standardize)
        self.every = int(every)
        self.states = tuple(states) if states is not None else None
        self.mean: np.ndarray | None = None
        self.scale: np.ndarray | None = None
        if scaler is not None:
            self.mean = np.asarray(scaler["mean"], dtype=float)
            self.scale = np.asarray(scaler["scale"], dtype=float)

    @property
    def dim(self) -> int:
        return len(self.columns) * (2 if self.derive == "both" else 1)

    def _stack(self, seq: Mapping[str, Any]) -> np.ndarray:
        x = self._stack_columns(seq, self.columns)
        if self.relative_to is not None:
            x = x - self._stack_columns(seq, self.relative_to)
        return x

    def _stack_columns(self, seq: Mapping[str, Any], columns: Sequence[str]) -> np.ndarray:
        missing = [c for c in columns if c not in seq]
        if missing:
            raise dbn.errors.EvidenceError(
                f"observation '{self.name}' needs column '{missing[0]}' (or the node itself)"
            )
        try:
            cols = [np.asarray(seq[c], dtype=float).reshape(-1) for c in columns]
        except (TypeError, ValueError) as exc:
            raise dbn.errors.EvidenceError(
                f"observation '{self.name}': columns {list(columns)} must be numbers ({exc})"
            ) from None
        lengths = {len(c) for c in cols}
        if len(lengths) != 1:
            raise dbn.errors.EvidenceError(
                f"observation '{self.name}': columns have different lengths {sorted(lengths)}"
            )
        return np.stack(cols, axis=1)

    def unscaled(self, seq: Mapping[str, Any]) -> np.ndarray:
        """Features before standardisation, shape (T, dim) (or (T,) state indices)."""
        if self.states is not None:
            col = self.columns[0]
            if col not in seq:
                raise dbn.errors.EvidenceError(
                    f"observation '{self.name}' needs column '{col}' (or the node itself)"
                )
            out = discrete_indices(seq[col], self.states, f"column '{col}'")
        else:
            x = self._stack(seq)
            if self.quaternion:
                x = quaternion_hemisphere(x)
            if self.derive == "velocity":
                x = backward_difference(x, self.lag)
            elif self.derive == "both":
                x = np.concatenate([x, backward_difference(x, self.lag)], axis=1)
            out = x
        if self.every > 1:
            out = out.copy()
            drop = np.arange(len(out)) % self.every != 0
            out[drop] = -1 if self.states is not None else np.nan
        return out

    def fit(self, sequences: Sequence[Mapping[str, Any]]) -> ObservationFeatures:
        """Fit the standardisation on training sequences (NaN ignored)."""
        if self.states is not None or not self.standardize:
            return self
        x = np.concatenate([self.unscaled(s) for s in sequences], axis=0)
        ok = ~np.isnan(x)
        if not ok.any(axis=0).all():
            bad = self.columns[int(np.flatnonzero(~ok.any(axis=0))[0]) % len(self.columns)]
            raise dbn.errors.EvidenceError(
                f"observation '{self.name}': no observed value to standardise '{bad}'"
            )
        self.mean = np.nanmean(x, axis=0)
        scale = np.nanstd(x, axis=0)
        # a constant feature keeps unit scale rather than dividing by zero
        self.scale = np.where(scale > 1e-12, scale, 1.0)
        return self

    def transform(self, seq: Mapping[str, Any]) -> np.ndarray:
        """The node's evidence, shape (T, dim) floats or (T,) state indices."""
        x = self.unscaled(seq)
        if self.states is None and self.standardize:
            if self.mean is None:
                raise dbn.errors.EvidenceError(
                    f"observation '{self.name}': standardisation is not fitted (call fit first)"
                )
            x = (x - self.mean) / self.scale
        return x

    def scaler(self) -> dict[str, list[float]] | None:
        if self.mean is None:
            return None
        return {"mean": self.mean.tolist(), "scale": self.scale.tolist()}


class FeaturePipeline:
    """The observation layer of a whole model: one :class:`ObservationFeatures` per node.

    Parameters
    ----------
    features : sequence of ObservationFeatures
    """

    def __init__(self, features: Sequence[ObservationFeatures]):
        self.features = {f.name: f for f in features}

    @property
    def needs_fit(self) -> bool:
        return any(f.standardize and f.mean is None for f in self.features.values())

    def fit(self, sequences: Sequence[Mapping[str, Any]]) -> FeaturePipeline:
        """Fit every node's standardisation on sequences of data columns."""
        for f in self.features.values():
            seqs = [s for s in sequences if f.name not in s]
            if seqs and f.standardize:
                f.fit(seqs)
        return self

    def transform(self, seq: Mapping[str, Any]) -> dict[str, np.ndarray]:
        """``{node: evidence}`` for every observation node, from the node's own entry
        if the sequence has one, else from its columns."""
        out = {}
        for name, f in self.features.items():
            if name in seq:
                out[name] = seq[name]
            elif any(c in seq for c in f.columns):
                out[name] = f.transform(seq)
        return out

    def online(self) -> OnlineFeatures:
        """A causal, frame-by-frame version of :meth:`transform`."""
        return OnlineFeatures(self)


class OnlineFeatures:
    """Frame-by-frame features with a buffer of the last ``lag`` frames (O(1) memory).

    Gives the same values as :meth:`FeaturePipeline.transform` on the whole sequence,
    because every transform is causal.
    """

    def __init__(self, pipeline: FeaturePipeline):
        self.pipeline = pipeline
        self.t = 0
        self._history: dict[str, list[np.ndarray]] = {n: [] for n in pipeline.features}
        self._last_q: dict[str, np.ndarray | None] = {n: None for n in pipeline.features}
        self._flip: dict[str, float] = {n: 1.0 for n in pipeline.features}

    def step(self, frame: Mapping[str, Any]) -> dict[str, Any]:
        """Evidence ``{node: value}`` of one frame of data columns."""
        out: dict[str, Any] = {}
        for name, f in self.pipeline.features.items():
            if name in frame:
                out[name] = frame[name]
                continue
            if not any(c in frame for c in f.columns):
                continue
            if f.states is not None:
                v = discrete_indices([frame[f.columns[0]]], f.states, f"column '{f.columns[0]}'")[0]
                out[name] = v if self.t % f.every == 0 else -1
                continue
            x = _frame_values(frame, f.columns)
            if f.relative_to is not None:
                x = x - _frame_values(frame, f.relative_to)
            if f.quaternion and not np.isnan(x).any():
                last = self._last_q[name]
                if last is None:
                    self._flip[name] = -1.0 if x[0] < 0 else 1.0
                elif np.dot(x * self._flip[name], last) < 0:
                    self._flip[name] = -self._flip[name]
                x = x * self._flip[name]
                self._last_q[name] = x
            hist = self._history[name]
            hist.append(x)
            if len(hist) > f.lag + 1:
                hist.pop(0)
            vel = (x - hist[0]) / f.lag if len(hist) == f.lag + 1 else np.full_like(x, np.nan)
            feat = {"raw": x, "velocity": vel, "both": np.concatenate([x, vel])}[f.derive]
            if f.standardize:
                feat = (feat - f.mean) / f.scale
            if self.t % f.every != 0:
                feat = np.full_like(feat, np.nan)
            out[name] = feat
        self.t += 1
        return out


def _frame_values(frame: Mapping[str, Any], columns: Sequence[str]) -> np.ndarray:
    return np.array([np.nan if frame[c] is None else float(frame[c]) for c in columns])
