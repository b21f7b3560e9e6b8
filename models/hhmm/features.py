"""The observation layer: data columns -> observation-node arrays.

What an HHMM spec's observation node may ask of its columns (docs/hhmm_spec.md):

* ``quaternion: true`` (automatic for four columns ending in ``_qw _qx _qy _qz``): q
  and -q are the same rotation, so a Gaussian would see two clusters.  The sign is
  made continuous through time (each frame on the side of the last valid one) and the
  whole sequence is then put on the hemisphere of its first valid frame (w >= 0).
  The rule is causal, so the online recogniser computes the same features.
* ``transform: up | tilt | norm | planar``: a per-frame function of the (relative)
  columns.  ``up`` turns a quaternion into the world's up axis in the body frame (the
  vertical component of each body axis; the z-component is the cosine of the tilt),
  which is the same for q and -q and for any heading of the scene, unlike raw
  quaternion components; ``tilt`` is that z-component alone (for bodies symmetric
  about their z axis, whose other two components depend on how they are turned);
  ``norm`` is the Euclidean length (a distance, 1 dim); ``planar`` maps a
  3-vector to (horizontal length, vertical component), the same whatever the azimuth
  at which the object stands.
* ``transform: lean`` with ``facing: {from: [ax, ay], to: [bx, by]}``: how far the
  body's z axis leans, horizontally, along the axis from point a to point b as they
  were at the first frame both are observed (the object's place to the hand's rest:
  towards the person), a number in [-1, 1] (NaN before that frame).  A POUR tilts the
  container away from the person, a DRINK towards: the tilt alone cannot tell them
  apart, nor can any direction in the scene's own frame (the heading of the scene,
  where the person sits, is arbitrary); the lean along this axis can, whatever the
  heading and the quaternion's sign.
* ``origin: start``: subtract the first frame in which every column is observed
  (displacement from where the sequence started: the hand's rest, the object's place);
  NaN before that frame.
* ``derive: raw | velocity | both`` or a list of ``raw``, ``velocity``, ``speed``
  with ``lag: L``: the paper's features are *motion*; mirror-image primitives (lift /
  put back, tilt / untilt) differ only in the sign of their velocity.  The velocity is
  the backward difference ``(x_t - x_{t-L}) / L`` per frame, ``speed`` its norm (1
  dim); both are NaN where either end is missing or t < L (propagated, never
  invented), and causal, for the same reason as above.  ``least`` and ``most`` are the
  running minimum and maximum since the sequence began (a memory: has the object been
  turned over?), causal too.
* ``relative_to: [columns]``: subtract other columns first (the hand relative to the
  object: the paper's features describe the *interaction* of hand and object).
* ``standardize: true``: per-dimension centring and scaling fitted on the training
  data (NaN ignored), stored in the spec as ``scaler: {mean, scale}``.
* ``every: N``: enter the node's evidence only every N-th frame (others missing), so
  that a constant attribute (the object class) does not multiply its evidence by the
  sequence length.

The steps apply in the order columns, ``relative_to``, ``origin``, quaternion sign,
``transform``, ``derive``, ``standardize``, ``every``.

Discrete columns hold state names or indices; None, '' and NaN are missing (-1).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

import dbn

__all__ = [
    "FEATURE_OPTIONS",
    "TRANSFORMS",
    "DERIVED",
    "quaternion_hemisphere",
    "quaternion_up",
    "quaternion_tilt",
    "planar",
    "norm",
    "backward_difference",
    "difference",
    "ObservationFeatures",
    "OptionError",
    "FeaturePipeline",
    "OnlineFeatures",
    "discrete_indices",
]

_QUAT_SUFFIXES = ("_qw", "_qx", "_qy", "_qz")
#: spec keys of an observation node that configure its features (ObservationFeatures'
#: keyword arguments, minus ``states``)
FEATURE_OPTIONS = (
    "derive",
    "lag",
    "lag_seconds",
    "difference",
    "quaternion",
    "standardize",
    "scaler",
    "every",
    "relative_to",
    "transform",
    "origin",
    "facing",
)
#: frames per second of a sequence that does not say (DATA_FORMAT.md's default)
DEFAULT_FPS = 30.0
#: where a velocity's difference sits (``difference``)
DIFFERENCES = ("backward", "central")
#: the outputs ``derive`` may list (``both`` is raw then velocity)
DERIVED = ("raw", "velocity", "speed", "speed_rate", "least", "most")
_DERIVE_ALIASES = {"raw": ("raw",), "velocity": ("velocity",), "both": ("raw", "velocity")}
#: the running extremes ``derive`` may list, with the ufunc that accumulates each
_RUNNING = {"least": np.fmin, "most": np.fmax}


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


def _rotation_terms(q: np.ndarray) -> tuple[np.ndarray, ...]:
    """(w, x, y, z, s) of quaternions (T, 4), s = 2 / |q|^2: the rotation matrix's
    entries are quadratic in q times s (so q need not be unit; NaN rows give NaN)."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = q.T
    n2 = np.einsum("ij,ij->i", q, q)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = 2.0 / n2
    return w, x, y, z, s


def quaternion_up(q: np.ndarray) -> np.ndarray:
    """The world's up axis in the body frame: the third row of the rotation matrix.

    Component i is the vertical (z) component of body axis i, so the result does not
    change with the heading of the scene (a rotation about the world's z axis) nor
    with the sign of q (it is quadratic in q); its last component is the cosine of the
    body's tilt from upright.

    Parameters
    ----------
    q : ndarray, shape (T, 4)
        Quaternions (w, x, y, z), not necessarily unit (they are normalised); NaN rows
        give NaN rows.

    Returns
    -------
    ndarray, shape (T, 3)
        ``(R[2, 0], R[2, 1], R[2, 2])`` of the rotation R of each q.
    """
    w, x, y, z, s = _rotation_terms(q)
    return np.column_stack([s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)])


def quaternion_tilt(q: np.ndarray) -> np.ndarray:
    """Cosine of the angle between the body's z axis and the world's up, shape (T, 1).

    The last component of :func:`quaternion_up`: for a body that is symmetric about its
    z axis (a mug, a bottle) the other two depend on how it happens to be turned, the
    tilt does not.
    """
    return quaternion_up(q)[:, 2:]


def quaternion_lean(q: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """The horizontal lean of the body's z axis along a horizontal unit axis, (T, 1).

    The body's z axis in the world frame is the third column of the rotation R of q,
    ``(R[0, 2], R[1, 2], R[2, 2])``; its horizontal part dotted with ``axis``: 0 for
    an upright body, sin(tilt) for a body tilted straight along ``axis``, -sin(tilt)
    against it.  Quadratic in q (the same for -q); rotating the scene about the
    vertical turns the z axis and ``axis`` together, so it does not change.

    Parameters
    ----------
    q : ndarray, shape (T, 4)
        Quaternions (w, x, y, z), not necessarily unit; NaN rows give NaN.
    axis : ndarray, shape (T, 2)
        Unit horizontal axis per frame (NaN rows: no axis yet, NaN).

    Returns
    -------
    ndarray, shape (T, 1)
    """
    w, x, y, z, s = _rotation_terms(q)
    zx, zy = s * (x * z + w * y), s * (y * z - w * x)
    return (zx * axis[:, 0] + zy * axis[:, 1])[:, None]


def facing_axis(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The horizontal unit axis from a to b at the first frame both are observed
    (and apart), for every frame from then on; NaN before, shape (T, 2).

    Parameters
    ----------
    a, b : ndarray, shape (T, 2)
        Horizontal positions (x, y) per frame.
    """
    d = np.asarray(b, dtype=float) - np.asarray(a, dtype=float)
    length = np.hypot(d[:, 0], d[:, 1])
    ok = np.flatnonzero(np.isfinite(length) & (length > 0))
    out = np.full(d.shape, np.nan)
    if ok.size:
        out[ok[0] :] = d[ok[0]] / length[ok[0]]
    return out


def planar(v: np.ndarray) -> np.ndarray:
    """(Horizontal length, vertical component) of 3-vectors: ``(hypot(x, y), z)``.

    The same whatever the azimuth of the vector, so a reach towards an object
    looks alike wherever the object stands on the table.

    Parameters
    ----------
    v : ndarray, shape (T, 3)

    Returns
    -------
    ndarray, shape (T, 2)
    """
    v = np.asarray(v, dtype=float)
    return np.column_stack([np.hypot(v[:, 0], v[:, 1]), v[:, 2]])


def norm(v: np.ndarray) -> np.ndarray:
    """Euclidean length per frame, shape (T, 1) (NaN if any component is NaN)."""
    v = np.asarray(v, dtype=float)
    return np.sqrt(np.einsum("ij,ij->i", v, v))[:, None]


#: per-frame transforms: name -> (function (T, D) -> (T, D'), output dim given D or
#: None, required input dim or None)
TRANSFORMS: dict[str, tuple] = {
    "up": (quaternion_up, lambda d: 3, 4),
    "tilt": (quaternion_tilt, lambda d: 1, 4),
    "planar": (planar, lambda d: 2, 3),
    "norm": (norm, lambda d: 1, None),
    # needs the node's ``facing`` axis as a second argument (ObservationFeatures)
    "lean": (quaternion_lean, lambda d: 1, 4),
}


def backward_difference(x: np.ndarray, lag: int) -> np.ndarray:
    """Per-frame velocity ``(x_t - x_{t-lag}) / lag``, shape (T, D); NaN for t < lag."""
    return difference(x, lag, ahead=0)


def difference(x: np.ndarray, lag: int, ahead: int = 0) -> np.ndarray:
    """Per-frame velocity ``(x_{t+a} - x_{t+a-lag}) / lag`` with ``a = ahead``.

    ``ahead = 0`` is the causal backward difference; ``ahead = lag // 2`` the central
    one (``difference: central``).

    Parameters
    ----------
    x : ndarray, shape (T, D)
    lag : int
        Frames between the two ends (>= 1).
    ahead : int
        Frames the later end lies after t (0 <= ahead <= lag).

    Returns
    -------
    ndarray, shape (T, D)
        NaN where an end falls outside the sequence (t < lag - a or t >= T - a) or is
        missing.
    """
    x = np.asarray(x, dtype=float)
    out = np.full_like(x, np.nan)
    if len(x) > lag:
        out[lag - ahead : len(x) - ahead] = (x[lag:] - x[:-lag]) / lag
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


def derive_outputs(derive: str | Sequence[str], where: str = "derive") -> tuple[str, ...]:
    """The outputs a ``derive`` value asks for, in order (``both`` = raw, velocity).

    Raises
    ------
    dbn.errors.ParameterError
        For an unknown or repeated output, naming ``where``.
    """
    if isinstance(derive, str):
        if derive not in _DERIVE_ALIASES and derive not in DERIVED:
            detail = f"expected raw, velocity, both or a list of {list(DERIVED)}, got {derive!r}"
            raise OptionError(f"{where}: {detail}", "derive", detail)
        return _DERIVE_ALIASES.get(derive, (derive,))
    out = tuple(derive) if isinstance(derive, Sequence) else ()
    bad = [d for d in out if not isinstance(d, str) or d not in DERIVED]
    if bad or not out or len(set(out)) != len(out):
        detail = f"expected a non-empty list of distinct {list(DERIVED)}, got {derive!r}"
        raise OptionError(f"{where}: {detail}", "derive", detail)
    return out


class ObservationFeatures:
    """Column -> feature transform of one observation node.

    Parameters
    ----------
    name : str
        The observation node.
    columns : sequence of str
        Its data columns, D_raw of them.
    derive : str or sequence of str
        ``raw``, ``velocity``, ``both`` (raw then velocity), or a list of ``raw``,
        ``velocity`` and ``speed`` (the norm of the velocity), concatenated in order.
    lag : int
        Frames of the backward difference.
    lag_seconds : float, optional
        The lag in seconds instead (resolved with each sequence's ``fps``; the velocity
        is then per second).
    difference : {'backward', 'central'}
        Where the difference sits: ending at the frame (causal, default) or centred on
        it (``lag // 2`` frames ahead).
    quaternion : bool, optional
        Treat the columns as one quaternion (default: inferred from the names).
    standardize : bool
        Centre and scale with statistics fitted on the training data.
    scaler : mapping, optional
        ``{mean: (dim,), scale: (dim,)}`` already fitted.
    every : int
        Keep the evidence of every ``every``-th frame only.
    states : sequence of str, optional
        For a discrete node: its states (then no transform applies).
    relative_to : sequence of str, optional
        Columns subtracted from ``columns`` (same count) before anything else.
    transform : {'up', 'tilt', 'planar', 'norm', 'lean'}, optional
        A per-frame function applied before the velocities (see :data:`TRANSFORMS`).
    origin : {'start'}, optional
        Subtract the first frame in which every column is observed.
    facing : mapping, optional
        ``{from: [ax, ay], to: [bx, by]}``: the columns of two points whose horizontal
        axis at the first frame both are observed ``transform: lean`` measures the lean
        along (required by it, refused without it).
    """

    def __init__(
        self,
        name: str,
        columns: Sequence[str],
        derive: str | Sequence[str] = "raw",
        lag: int = 1,
        quaternion: bool | None = None,
        standardize: bool = False,
        lag_seconds: float | None = None,
        difference: str = "backward",
        scaler: Mapping[str, Any] | None = None,
        every: int = 1,
        states: Sequence[str] | None = None,
        relative_to: Sequence[str] | None = None,
        transform: str | None = None,
        origin: str | None = None,
        facing: Mapping[str, Sequence[str]] | None = None,
    ):
        self.name = name
        self.columns = tuple(columns)
        self.relative_to = tuple(relative_to) if relative_to else None
        if self.relative_to is not None and len(self.relative_to) != len(self.columns):
            raise _option_error(
                name,
                "relative_to",
                f"names {len(self.relative_to)} columns, it needs {len(self.columns)} "
                "(one per column)",
            )
        self.derive = derive if isinstance(derive, str) else list(derive)
        self.outputs = derive_outputs(derive, f"observation '{name}': derive")
        self.lag = _option(name, "lag", dbn.validate.count, lag)
        self.lag_seconds = (
            None if lag_seconds is None else _option(name, "lag_seconds", _seconds, lag_seconds)
        )
        if difference not in DIFFERENCES:
            raise _option_error(
                name, "difference", f"expected one of {list(DIFFERENCES)}, got {difference!r}"
            )
        self.difference = difference
        if quaternion is None:
            quaternion = len(self.columns) == 4 and all(
                c.endswith(s) for c, s in zip(self.columns, _QUAT_SUFFIXES, strict=True)
            )
        self.quaternion = _option(name, "quaternion", dbn.validate.boolean, quaternion)
        if transform is not None and (
            not isinstance(transform, str) or transform not in TRANSFORMS
        ):
            raise _option_error(
                name, "transform", f"expected one of {list(TRANSFORMS)}, got {transform!r}"
            )
        self.transform_name = transform
        if transform is not None:
            needs = TRANSFORMS[transform][2]
            if needs is not None and needs != len(self.columns):
                detail = f"transform {transform!r} takes {needs} columns, got {len(self.columns)}"
                raise OptionError(f"observation '{name}': {detail}", "transform", detail)
        if origin is not None and origin != "start":
            raise _option_error(name, "origin", f"expected 'start', got {origin!r}")
        if origin is not None and self.quaternion:
            detail = "origin does not apply to a quaternion"
            raise OptionError(f"observation '{name}': {detail}", "origin", detail)
        self.origin = origin
        self.facing = self._read_facing(facing, transform)
        self.standardize = _option(name, "standardize", dbn.validate.boolean, standardize)
        self.every = _option(name, "every", dbn.validate.count, every)
        self.states = tuple(states) if states is not None else None
        self.mean: np.ndarray | None = None
        self.scale: np.ndarray | None = None
        if scaler is not None:
            self.mean, self.scale = self._read_scaler(scaler)

    def _read_facing(self, facing: Any, transform: str | None) -> tuple[tuple, tuple] | None:
        """``facing: {from: [ax, ay], to: [bx, by]}`` checked against ``transform``:
        the (from, to) column pairs, or None."""
        if facing is None:
            if transform == "lean":
                raise _option_error(
                    self.name, "transform", "'lean' needs facing: {from: [x, y], to: [x, y]}"
                )
            return None
        if transform != "lean":
            raise _option_error(self.name, "facing", "applies to transform: lean only")
        ok = isinstance(facing, Mapping) and set(facing) == {"from", "to"}
        pairs = []
        for key in ("from", "to"):
            cols = facing.get(key) if ok else None
            if not (
                isinstance(cols, Sequence)
                and not isinstance(cols, str)
                and len(cols) == 2
                and all(isinstance(c, str) for c in cols)
            ):
                ok = False
                break
            pairs.append(tuple(cols))
        if not ok:
            raise _option_error(
                self.name,
                "facing",
                f"expected {{from: [x column, y column], to: [x column, y column]}}, got {facing!r}",
            )
        return pairs[0], pairs[1]

    @property
    def input_columns(self) -> tuple[str, ...]:
        """Every data column the node reads (``columns``, ``relative_to``, ``facing``)."""
        extra = tuple(self.relative_to or ())
        if self.facing is not None:
            extra += self.facing[0] + self.facing[1]
        return tuple(self.columns) + extra

    def _read_scaler(self, scaler: Any) -> tuple[np.ndarray, np.ndarray]:
        """``{mean: (dim,), scale: (dim,)}`` checked: finite numbers, scales > 0."""
        if not isinstance(scaler, Mapping) or set(scaler) != {"mean", "scale"}:
            raise _option_error(
                self.name, "scaler", f"expected {{mean: [...], scale: [...]}}, got {scaler!r}"
            )
        out = []
        for key in ("mean", "scale"):
            try:
                arr = np.asarray(scaler[key], dtype=float)
            except (TypeError, ValueError, OverflowError):
                arr = np.full(0, np.nan)
            if arr.shape != (self.dim,) or not np.all(np.isfinite(arr)):
                raise _option_error(
                    self.name, "scaler", f"{key}: expected {self.dim} finite numbers"
                )
            out.append(arr)
        if np.any(out[1] <= 0):
            raise _option_error(self.name, "scaler", "scale: expected numbers > 0")
        return out[0], out[1]

    @classmethod
    def from_options(
        cls,
        name: str,
        columns: Sequence[str],
        options: Mapping[str, Any],
        states: Sequence[str] | None = None,
    ) -> ObservationFeatures:
        """Build from a parsed spec's feature options (the keys of this class's
        parameters; unknown keys are ignored: they belong to the node)."""
        kw = {k: options[k] for k in FEATURE_OPTIONS if k in options}
        return cls(name, columns, states=states, **kw)

    @property
    def base_dim(self) -> int:
        """Dimension after ``transform``, before the velocities."""
        d = len(self.columns)
        return d if self.transform_name is None else TRANSFORMS[self.transform_name][1](d)

    @property
    def dim(self) -> int:
        return sum(1 if o in ("speed", "speed_rate") else self.base_dim for o in self.outputs)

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

    def _per_frame(self, x: np.ndarray, axis: np.ndarray | None = None) -> np.ndarray:
        """``transform`` of a (T, D) block (after relative_to, origin, quaternion sign);
        ``axis`` (T, 2): the ``facing`` axis of every frame, for ``lean``."""
        if self.transform_name is None:
            return x
        if self.facing is not None:
            return TRANSFORMS[self.transform_name][0](x, axis)
        return TRANSFORMS[self.transform_name][0](x)

    def _outputs(
        self, base: np.ndarray, fps: Any = None, before: Mapping[str, np.ndarray] | None = None
    ) -> np.ndarray:
        """The ``derive`` outputs of a block of consecutive frames' per-frame values.

        Parameters
        ----------
        base : ndarray, shape (T, base_dim)
            Values after ``transform`` (the whole sequence, or the online window).
        fps : float, optional
            The frame rate (``lag_seconds``).
        before : mapping, optional
            ``{"least": (base_dim,), "most": (base_dim,)}``: the running extremes of the
            frames before the block (the online window's dropped frames; NaN or absent:
            none).

        Returns
        -------
        ndarray, shape (T, dim)
            ``raw`` is ``base``; ``velocity`` its difference over the lag (per frame,
            or per second with ``lag_seconds``); ``speed`` the velocity's norm;
            ``speed_rate`` the speed's own difference over the same lag, the rate at
            which the motion speeds up (> 0 as a move starts) or slows down (< 0 as it
            ends), whatever its direction: what tells the last frames of one move from
            the first of the next, both near rest; ``least`` and ``most`` the running
            minimum and maximum of each value since the sequence began (missing frames
            skipped; NaN until the first valid one): a memory of what already happened,
            such as whether the object has been turned over, which tells the frames
            after a distinctive move apart from the same frames of another task.
        """
        parts = {"raw": base}
        for key, running in _RUNNING.items():
            if key in self.outputs:
                start = (before or {}).get(key)
                block = base if start is None else np.vstack([start[None], base])
                with np.errstate(invalid="ignore"):
                    acc = running.accumulate(block, axis=0)
                parts[key] = acc if start is None else acc[1:]
        if {"velocity", "speed", "speed_rate"} & set(self.outputs):
            lag, per = self.frames_of_lag(fps)
            a = self.ahead(lag)
            parts["velocity"] = difference(base, lag, a) * per
            parts["speed"] = norm(parts["velocity"])
            if "speed_rate" in self.outputs:
                parts["speed_rate"] = difference(parts["speed"], lag, a) * per
        return np.concatenate([parts[o] for o in self.outputs], axis=1)

    def _output_row(
        self,
        window: Sequence[np.ndarray],
        i: int,
        fps: Any = None,
        before: Mapping[str, np.ndarray] | None = None,
    ) -> np.ndarray:
        """Row ``i`` of :meth:`_outputs` on the frames ``window`` (per-frame values
        (base_dim,), oldest first), from the frames that row reads only: the same
        arithmetic, without the other rows (the online step's cost per frame)."""
        n = len(window)
        parts = {}
        if "raw" in self.outputs:
            parts["raw"] = window[i]
        for key, running in _RUNNING.items():
            if key in self.outputs:
                start = (before or {}).get(key)
                acc, rest = (
                    (window[0], window[1 : i + 1]) if start is None else (start, window[: i + 1])
                )
                with np.errstate(invalid="ignore"):
                    for row in rest:
                        acc = running(acc, row)
                parts[key] = acc
        if {"velocity", "speed", "speed_rate"} & set(self.outputs):
            lag, per = self.frames_of_lag(fps)
            a = self.ahead(lag)
            nan = np.full(self.base_dim, np.nan)

            def velocity(r: int) -> np.ndarray:  # as difference(): NaN past either end
                if r + a - lag < 0 or r + a >= n:
                    return nan
                return (window[r + a] - window[r + a - lag]) / lag * per

            parts["velocity"] = velocity(i)
            parts["speed"] = norm(parts["velocity"][None])[0]
            if "speed_rate" in self.outputs:
                if i + a - lag < 0 or i + a >= n:
                    parts["speed_rate"] = np.full(1, np.nan)
                else:
                    later, earlier = (norm(velocity(r)[None])[0] for r in (i + a, i + a - lag))
                    parts["speed_rate"] = (later - earlier) / lag * per
        return np.concatenate([parts[o] for o in self.outputs])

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
            if self.origin == "start":
                valid = np.flatnonzero(~np.isnan(x).any(axis=1))
                # before the first complete frame there is no origin yet: NaN (causal,
                # so that the online recogniser computes the same features)
                x = x - (x[valid[0]] if valid.size else np.nan)
                x[: valid[0] if valid.size else len(x)] = np.nan
            if self.quaternion:
                x = quaternion_hemisphere(x)
            axis = None
            if self.facing is not None:
                a, b = (self._stack_columns(seq, cols) for cols in self.facing)
                axis = facing_axis(a, b)
            out = self._outputs(self._per_frame(x, axis), seq.get("fps"))
        if self.every > 1:
            out = out.copy()
            drop = np.arange(len(out)) % self.every != 0
            out[drop] = -1 if self.states is not None else np.nan
        return out

    def frames_of_lag(self, fps: Any = None) -> tuple[int, float]:
        """The lag in frames and the factor that turns a difference over it into the
        velocity: ``(lag, 1.0)`` (per frame), or with ``lag_seconds`` ``(max(1,
        round(lag_seconds * fps)), fps)`` (per second).

        A sequence without ``fps`` has the data format's default, 30 frames/s
        (DATA_FORMAT.md: a dataset without ``dataset.yaml`` or without its ``fps``).

        Raises
        ------
        dbn.errors.EvidenceError
            With ``lag_seconds`` and a frame rate that is not a number > 0.
        """
        if self.lag_seconds is None:
            return self.lag, 1.0
        if fps is None:  # the data format's default: a dataset.yaml without fps
            fps = DEFAULT_FPS
        ok = isinstance(fps, int | float | np.number) and not isinstance(fps, bool)
        if not ok or not np.isfinite(float(fps)) or float(fps) <= 0:
            raise dbn.errors.EvidenceError(
                f"observation '{self.name}': lag_seconds needs a frame rate (fps) > 0, got {fps!r}"
            )
        fps = float(fps)
        return max(1, int(round(self.lag_seconds * fps))), fps

    def ahead(self, lag: int) -> int:
        """Frames the difference looks ahead: 0 (backward) or ``lag // 2`` (central)."""
        return lag // 2 if self.difference == "central" else 0

    def window(self, fps: Any = None) -> tuple[int, int]:
        """Frames (behind, ahead) of frame t that its features read: 0, 0 for a
        discrete node or raw values; the difference's ends otherwise, twice as far for
        ``speed_rate`` (which differences the speed again).  ``ahead`` is the latency
        online (:class:`OnlineFeatures`)."""
        if self.states is not None or self.outputs == ("raw",):
            return 0, 0
        lag = self.frames_of_lag(fps)[0]
        times = 1 + ("speed_rate" in self.outputs)
        return (lag - self.ahead(lag)) * times, self.ahead(lag) * times

    def not_invertible(self) -> tuple[str, str] | None:
        """Why :meth:`columns_of` cannot give this node's columns, or None if it can.

        Returns
        -------
        (key, reason) or None
            ``key`` is the spec option at fault (``transform``, ``derive``, ...).
            Invertible: a discrete node; a continuous node whose features are its raw
            columns or their velocity alone (``derive: raw`` or ``velocity``), without
            ``transform``, ``relative_to``, ``origin`` or a quaternion (the others
            lose information, as a norm or the up axis, or over-determine the
            columns, as raw values beside their velocity).
        """
        if self.states is not None:
            return None
        if self.transform_name is not None:
            return "transform", f"{self.transform_name!r} is not invertible"
        if self.relative_to is not None:
            return "relative_to", "the columns it subtracts have no distribution"
        if self.origin is not None:
            return "origin", "the start position has no distribution"
        if self.quaternion:
            return "quaternion", "samples of a Gaussian are not unit quaternions"
        if self.outputs == ("velocity",) and (
            self.difference != "backward" or self.lag_seconds is not None
        ):
            key = "difference" if self.difference != "backward" else "lag_seconds"
            return key, "only a backward difference over lag frames is sampled"
        if self.outputs not in (("raw",), ("velocity",)):
            return "derive", (
                f"{self.derive!r} gives no columns whose features these are "
                "(only raw or velocity alone can be sampled)"
            )
        return None

    def columns_of(self, values: np.ndarray) -> dict[str, np.ndarray]:
        """The data columns whose features are ``values`` (the inverse of :meth:`transform`).

        Parameters
        ----------
        values : ndarray, shape (T, dim) floats, or (T,) state indices
            Feature values of every frame (a sample of the node).

        Returns
        -------
        dict of str -> ndarray, shape (T,)
            Column -> floats, or state names for a discrete node.  A standardised node
            without a fitted scaler is read in column units (identity scaler).  For a
            velocity, the first ``lag`` frames of every column are 0 and
            ``x_t = x_{t-lag} + lag v_t``: ``transform`` of the result gives ``values``
            back from frame ``lag`` on (before it the velocity is NaN anyway).  ``every``
            is ignored: every frame gets its value.

        Raises
        ------
        dbn.errors.ParameterError
            If :meth:`not_invertible` gives a reason (its key carried).
        """
        why = self.not_invertible()
        if why is not None:
            raise _option_error(self.name, why[0], f"cannot be sampled: {why[1]}")
        if self.states is not None:
            idx = np.asarray(values, dtype=np.int64).reshape(-1)
            return {self.columns[0]: np.asarray(self.states, dtype=object)[idx]}
        x = np.asarray(values, dtype=float).reshape(len(values), self.dim)
        if self.standardize and self.mean is not None:
            x = x * self.scale + self.mean
        if self.outputs == ("velocity",):
            L = self.lag
            pos = np.zeros_like(x)
            for r in range(min(L, len(x))):
                # frames r, r + L, r + 2L, ...: a running sum of the steps L * v
                steps = L * x[r::L]
                steps[0] = 0.0
                pos[r::L] = np.cumsum(steps, axis=0)
            x = pos
        return {c: x[:, i].copy() for i, c in enumerate(self.columns)}

    def fit(self, sequences: Sequence[Mapping[str, Any]]) -> ObservationFeatures:
        """Fit the standardisation on training sequences (NaN ignored)."""
        if self.states is not None or not self.standardize:
            return self
        x = np.concatenate([self.unscaled(s) for s in sequences], axis=0)
        ok = ~np.isnan(x)
        if not ok.any(axis=0).all():
            bad = int(np.flatnonzero(~ok.any(axis=0))[0])
            raise dbn.errors.EvidenceError(
                f"observation '{self.name}': no observed value to standardise feature {bad} "
                f"(columns {list(self.columns)})"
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

    @classmethod
    def from_observations(cls, observations: Sequence[Any]) -> FeaturePipeline:
        """The pipeline of a parsed spec's observation nodes (:class:`models._spec.Observation`:
        ``name``, ``type``, ``columns``, ``node`` and ``features``)."""
        return cls(
            [
                ObservationFeatures.from_options(
                    ob.name,
                    ob.columns,
                    ob.features,
                    states=ob.node.get("states") if ob.discrete else None,
                )
                for ob in observations
            ]
        )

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

    def online(self, fps: float | None = None) -> OnlineFeatures:
        """A frame-by-frame version of :meth:`transform` (``fps``: the stream's frame
        rate, needed by ``lag_seconds``)."""
        return OnlineFeatures(self, fps)

    def delay(self, fps: float | None = None) -> int:
        """Frames after frame t at which every node's features of frame t are known
        (the largest look-ahead of a central difference; 0 when all are causal)."""
        return max((f.window(fps)[1] for f in self.features.values()), default=0)


class _Causal:
    """The causal per-node state of the online features: the origin (the first
    complete frame, ``origin: start``) and the quaternion sign (each frame on the side
    of the last valid one, the first with w >= 0), as offline."""

    def __init__(self) -> None:
        self.origin: np.ndarray | None = None
        self.last_q: np.ndarray | None = None
        self.flip = 1.0
        self.axis: np.ndarray | None = None

    def apply(self, f: ObservationFeatures, x: np.ndarray) -> np.ndarray:
        """Node ``f``'s values x (after relative_to) with the origin subtracted and the
        sign chosen (a new array; the state moves on to this frame)."""
        if f.origin == "start":
            if self.origin is None and not np.isnan(x).any():
                self.origin = x
            x = x - self.origin if self.origin is not None else x * np.nan
        if f.quaternion and not np.isnan(x).any():
            if self.last_q is None:
                self.flip = -1.0 if x[0] < 0 else 1.0
            elif np.dot(x * self.flip, self.last_q) < 0:
                self.flip = -self.flip
            x = x * self.flip
            self.last_q = x
        return x

    def facing(self, f: ObservationFeatures, frame: Mapping[str, Any]) -> np.ndarray:
        """Node ``f``'s ``facing`` axis for this frame, shape (1, 2): the first frame's
        in which both points are observed, kept from then on (NaN before), as
        :func:`facing_axis` offline."""
        if self.axis is None:
            a, b = (_frame_values(frame, cols)[None] for cols in f.facing)
            found = facing_axis(a, b)[0]
            self.axis = None if np.isnan(found).any() else found
        return (self.axis if self.axis is not None else np.full(2, np.nan))[None]


class _Batched:
    """The online per-frame values and outputs of several continuous observation nodes
    at once: those whose outputs are raw values, velocities and speeds (the shipped
    recogniser's fourteen).  Per frame: the columns read once into one vector, the
    nodes' per-frame values side by side in one row (the transforms applied to every
    node of a transform at once), and at the emitted frame the differences of all
    nodes of one lag in one operation, the speeds as sums of squares over the nodes'
    segments, every output gathered and standardised as one vector.  The arithmetic
    of :meth:`ObservationFeatures._outputs`, row by row (tests: online equals offline).

    A node whose columns are all absent from a frame (or whose evidence the frame
    gives itself) has no evidence there, and the frame still counts in its lags."""

    OUTPUTS = frozenset({"raw", "velocity", "speed"})

    def __init__(self, features: list[ObservationFeatures], fps: Any, delay: int):
        self.features = features
        self.fps = fps
        columns: list[str] = []
        for f in features:
            for c in f.input_columns:
                if c not in columns:
                    columns.append(c)
        self.columns = columns
        at = {c: k for k, c in enumerate(columns)}
        zero = len(columns)  # the slot of the value vector that holds 0.0
        src, rel, self._raw, self._base = [], [], [], []
        r = b = 0
        for f in features:
            d = len(f.columns)
            src += [at[c] for c in f.columns]
            rel += [at[c] for c in f.relative_to] if f.relative_to else [zero] * d
            self._raw.append((r, r + d))
            self._base.append((b, b + f.base_dim))
            r, b = r + d, b + f.base_dim
        self.src, self.rel, self.width = np.array(src), np.array(rel), b
        self._names = {c: [k for k, f in enumerate(features) if c in f.columns] for c in columns}
        # the per-frame transforms, one call per (transform, input width)
        groups: dict = {}
        for k, f in enumerate(features):
            groups.setdefault((f.transform_name, len(f.columns)), []).append(k)
        self._transforms = []
        for (name, d), ks in groups.items():
            take = np.concatenate([np.arange(*self._raw[k]) for k in ks])
            put = np.concatenate([np.arange(*self._base[k]) for k in ks])
            fn = None if name is None else TRANSFORMS[name][0]
            self._transforms.append((fn, len(ks), d, take, put))
        self._causal = {k: _Causal() for k, f in enumerate(features) if f.origin or f.quaternion}
        # the differences: one per (lag, factor, look-ahead), over its nodes' columns
        diffs: dict = {}
        for k, f in enumerate(features):
            if {"velocity", "speed"} & set(f.outputs):
                lag, per = f.frames_of_lag(fps)
                diffs.setdefault((lag, per, f.ahead(lag)), []).append(k)
        self._diffs = [
            (lag, per, a, np.concatenate([np.arange(*self._base[k]) for k in ks]))
            for (lag, per, a), ks in diffs.items()
        ]
        # the outputs of every node side by side, as indices into the vector
        # [per-frame values (width) | velocities (width) | speeds (one per node)]
        gather, self.slices, o = [], [], 0
        for k, f in enumerate(features):
            b0, b1 = self._base[k]
            for out in f.outputs:
                if out == "raw":
                    gather += range(b0, b1)
                elif out == "velocity":
                    gather += range(self.width + b0, self.width + b1)
                else:
                    gather.append(2 * self.width + k)
            self.slices.append((o, o + f.dim))
            o += f.dim
        self.gather = np.array(gather)
        self.mean = np.concatenate([f.mean if f.standardize else np.zeros(f.dim) for f in features])
        self.scale = np.concatenate(
            [f.scale if f.standardize else np.ones(f.dim) for f in features]
        )
        self._starts = np.array([b0 for b0, _ in self._base])
        reach = max(f.window(fps)[0] for f in features)
        self.cap = reach + delay + 1
        self.rows: list[np.ndarray] = []
        self._values = np.zeros(len(columns) + 1)

    def push(self, frame: Mapping[str, Any]) -> list[int]:
        """Append the newest frame's row; the nodes (indices) that have evidence in it."""
        vals = self._values
        present = [c in frame for c in self.columns]
        if all(present):
            vals[:-1] = [np.nan if frame[c] is None else float(frame[c]) for c in self.columns]
            live = [k for k, f in enumerate(self.features) if f.name not in frame]
        else:
            vals[:-1] = [
                np.nan if not p or frame[c] is None else float(frame[c])
                for c, p in zip(self.columns, present, strict=True)
            ]
            live = []
            for k, f in enumerate(self.features):
                have = [c in frame for c in f.columns]
                if any(have) and not all(have):  # as _frame_values: the column is needed
                    frame[f.columns[have.index(False)]]
                if any(have) and f.name not in frame:
                    live.append(k)
        x = vals[self.src] - vals[self.rel]
        for k, state in self._causal.items():
            seg = slice(*self._raw[k])
            x[seg] = state.apply(self.features[k], x[seg].copy())
        row = np.empty(self.width)
        for fn, count, d, take, put in self._transforms:
            part = x[take]
            row[put] = part if fn is None else fn(part.reshape(count, d)).reshape(-1)
        if len(live) < len(self.features):
            for k in set(range(len(self.features))) - set(live):
                row[slice(*self._base[k])] = np.nan
        self.rows.append(row)
        if len(self.rows) > self.cap:
            self.rows.pop(0)
        return live

    def emit(self, u: int, last: int, live: list[int]) -> dict[str, np.ndarray]:
        """The evidence of frame u of the nodes ``live``, the newest frame seen being
        ``last``."""
        W = self.rows
        n, i = len(W), len(W) - 1 - (last - u)
        vel = np.full(self.width, np.nan)
        for lag, per, a, idx in self._diffs:
            if i + a - lag >= 0 and i + a < n:  # as difference(): NaN past either end
                vel[idx] = (W[i + a][idx] - W[i + a - lag][idx]) / lag * per
        speed = np.sqrt(np.add.reduceat(vel * vel, self._starts))
        out = (np.concatenate([W[i], vel, speed])[self.gather] - self.mean) / self.scale
        result = {}
        for k in live:
            f = self.features[k]
            feat = out[slice(*self.slices[k])]
            result[f.name] = feat if u % f.every == 0 else np.full_like(feat, np.nan)
        return result


class OnlineFeatures:
    """Frame-by-frame features with a buffer of the last ``lag + delay`` frames (O(1)
    memory in the sequence's length).

    Gives the same values as :meth:`FeaturePipeline.transform` on the whole sequence:
    the origin is the first complete frame, the quaternion sign follows the last valid
    frame, velocities look back ``lag`` frames, and a central difference (``difference:
    central``) looks ``lag // 2`` frames ahead.  With such a look-ahead the features of
    frame t are complete only after frame ``t + delay``: :meth:`step` then returns the
    evidence of frame ``t - delay`` (None for the first ``delay`` frames) and
    :meth:`flush` the last ``delay`` frames, whose differences reaching past the end are
    NaN, as in :meth:`FeaturePipeline.transform`.

    Attributes
    ----------
    delay : int
        Frames between a frame's arrival and its evidence (0 when every node is causal).
    """

    def __init__(self, pipeline: FeaturePipeline, fps: float | None = None):
        self.pipeline = pipeline
        self.fps = fps
        self.t = 0
        self.delay = pipeline.delay(fps)
        self._reach = {n: f.window(fps)[0] for n, f in pipeline.features.items()}
        self._history: dict[str, list[np.ndarray]] = {n: [] for n in pipeline.features}
        self._causal = {n: _Causal() for n in pipeline.features}
        # the running extremes (derive: least / most) of the frames the window dropped
        self._before: dict[str, dict[str, np.ndarray]] = {n: {} for n in pipeline.features}
        # per frame not yet returned: the evidence that needs no look-ahead (given
        # nodes, discrete nodes), which nodes had their columns in the frame, and
        # which of the batched nodes did
        self._pending: list[tuple[dict[str, Any], set[str], list[int]]] = []
        # the continuous nodes whose outputs are values, velocities and speeds: all
        # at once (:class:`_Batched`); the others node by node
        batched = [
            f
            for f in pipeline.features.values()
            if f.states is None
            and set(f.outputs) <= _Batched.OUTPUTS
            and f.facing is None  # its axis is read from other columns: node by node
            and not (f.standardize and f.mean is None)
        ]
        self._batched = _Batched(batched, fps, self.delay) if batched else None
        self._in_batch = {f.name for f in batched}

    def step(self, frame: Mapping[str, Any]) -> dict[str, Any] | None:
        """Evidence ``{node: value}`` of frame ``t - delay`` after frame t of data
        columns (None while ``t < delay``)."""
        ready: dict[str, Any] = {}
        computed: set[str] = set()
        live = self._batched.push(frame) if self._batched is not None else []
        for name, f in self.pipeline.features.items():
            if name in self._in_batch:  # batched: its value is in the frame's row
                if name in frame:
                    ready[name] = frame[name]
                continue
            if name in frame:
                ready[name] = frame[name]
                continue
            if not any(c in frame for c in f.columns):
                if f.states is None:  # no evidence; the frame still counts in the lags
                    self._append(name, np.full(f.base_dim, np.nan))
                continue
            if f.states is not None:
                v = discrete_indices([frame[f.columns[0]]], f.states, f"column '{f.columns[0]}'")[0]
                ready[name] = v if self.t % f.every == 0 else -1
                continue
            self._push(name, f, frame)
            computed.add(name)
        self._pending.append((ready, computed, live))
        self.t += 1
        if len(self._pending) <= self.delay:
            return None
        return self._emit(self.t - 1 - self.delay, last=self.t - 1)

    def flush(self) -> list[dict[str, Any]]:
        """The evidence of the last ``delay`` frames, oldest first (the sequence ended:
        differences reaching past its last frame are NaN)."""
        out = []
        while self._pending:
            out.append(self._emit(self.t - len(self._pending), last=self.t - 1))
        return out

    def _push(self, name: str, f: ObservationFeatures, frame: Mapping[str, Any]) -> None:
        """The node's per-frame value (before the velocities) of the newest frame."""
        x = _frame_values(frame, f.columns)
        if f.relative_to is not None:
            x = x - _frame_values(frame, f.relative_to)
        causal = self._causal[name]
        x = causal.apply(f, x)
        axis = causal.facing(f, frame) if f.facing is not None else None
        self._append(name, f._per_frame(x[None], axis)[0])

    def _append(self, name: str, base: np.ndarray) -> None:
        hist = self._history[name]
        hist.append(base)
        if len(hist) > self._reach[name] + self.delay + 1:
            gone = hist.pop(0)
            before = self._before[name]
            for key, running in _RUNNING.items():
                if key in self.pipeline.features[name].outputs:
                    before[key] = running(before[key], gone) if key in before else gone

    def _emit(self, u: int, last: int) -> dict[str, Any]:
        """The evidence of frame u, the newest frame seen being ``last``.

        The node's outputs are computed by the same code as offline on the window of
        per-frame values it holds (frames ``last - len + 1 .. last``), which reaches
        back as far as frame u's differences do, so frame u's row is the offline row.
        """
        out, computed, live = self._pending.pop(0)
        if live:
            out.update(self._batched.emit(u, last, live))
        for name in computed:
            f = self.pipeline.features[name]
            hist = self._history[name]
            i = len(hist) - 1 - (last - u)  # frame u's place in the window
            feat = f._output_row(hist, i, self.fps, self._before[name])
            if f.standardize:
                feat = (feat - f.mean) / f.scale
            if u % f.every != 0:
                feat = np.full_like(feat, np.nan)
            out[name] = feat
        return out


class OptionError(dbn.errors.ParameterError):
    """A bad option of an observation's feature layer.

    Attributes
    ----------
    key : str
        The option (``derive``, ``transform`` ...).
    detail : str
        The message without the observation's and the option's names, for a spec
        reader to quote after its YAML path (never parsed out of the text).
    """

    def __init__(self, message: str, key: str, detail: str):
        super().__init__(message, key=key)
        self.detail = detail


def _option_error(name: str, key: str, message: str) -> OptionError:
    """The error of one option of observation ``name``, carrying the option's key."""
    return OptionError(f"observation '{name}': {key}: {message}", key, message)


def _option(name: str, key: str, check, value):
    """``check(value, key)`` (a :mod:`dbn.validate` helper), its error carrying the key."""
    try:
        return check(value, key)
    except dbn.errors.SpecError as exc:
        raise _option_error(name, key, exc.message) from None


def _seconds(value: Any, key: str) -> float:
    """A number of seconds > 0 (``lag_seconds``)."""
    return dbn.validate.number(value, key, positive=True)


def _frame_values(frame: Mapping[str, Any], columns: Sequence[str]) -> np.ndarray:
    return np.array([np.nan if frame[c] is None else float(frame[c]) for c in columns])
