"""A synthetic manipulation world: a right hand and one of six objects on a table,
performing the paper's eight tasks (Table II) as sequences of its 19 action
primitives (Table III).

Frames and conventions
----------------------
Everything is in the table frame of DATA_FORMAT.md (metres, z up).  The person sits
at the near edge (small y) and works over the table towards +y; their right is +x.
The palm frame is :mod:`tracking.hand_model`'s: x from the wrist to the fingers, y
towards the thumb, z out of the back of the hand (the palm faces -z).  Quaternions are
(w, x, y, z), unit, and sign-continuous within a sequence.

How a task is performed
-----------------------
A task is a grammar over primitives (:data:`GRAMMARS`; ``GRASP`` stands for the grasp
chosen for the object, :data:`TASK_GRASPS`).  Each primitive is one segment of frames
whose motion is a minimum-jerk profile (Flash & Hogan 1985), so every segment starts
and ends at rest:

- reaches (APPRH, APTWH, RETRT) move the palm from the rest pose to a pre-grasp pose
  5 cm off the object (and back) on an arc, opening the fingers to a pre-shape; APTWH
  arrives with the hand turned 180 degrees about the palm normal (thumb down);
- grasps (GRTOP, GRHDL, GRMID, GRBOT, GRTUE) close the last centimetres and flex the
  fingers, finger by finger, to a closure that depends on the grasp type and on the
  radius the fingers wrap around;
- from the end of the grasp until the release the object is rigidly held: its pose
  is the palm pose composed with the grasp offset (``meta['held']`` marks the frames);
- LIFT / PUTBK translate up / down (mirror images), PUTBK ending with the object
  resting on the table (its support height is computed from the object's parts);
  TILT / UNTLT rotate about a horizontal axis through the wrist (70-110 degrees for
  pouring, 35-60 for drinking, with a hold while the liquid flows); RAITL / LWRTL
  swing the hammer head up and down; MVTOU carries the object to the mouth or to
  another person; INVRT turns the forearm 180 degrees; SHAKE is a small 3.5-5 Hz
  oscillation; PERLTGR flexes the index finger on the trigger 2-5 times; RELSE opens
  the hand and backs off.

Other worlds (:mod:`tracking.worlds`) pass their own grammar (optional and repeated
:class:`Repeat` groups, other orders of the same primitives), :class:`Habits` (speed,
style, direction conventions) and object sizes to :func:`simulate_task`; the
defaults are the original world, whose sequences do not change.

Durations are drawn around realistic means in seconds (moves grow with distance),
and so are amplitudes, start poses, object placement and the grasp where the grammar
allows several, so that repetitions differ.  :func:`trajectory_features` turns the
ground truth into the DATA_FORMAT feature table with tracker-like noise (correlated
mm-level position noise, small angle noise), NaN dropout runs and one-frame glitches.

References
----------
T. Flash and N. Hogan, "The coordination of arm movements: an experimentally
confirmed mathematical model", J. Neuroscience 5(7), 1985 (minimum-jerk profile).
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Iterable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ._geom import matrix_to_quat, quat_multiply, quat_to_matrix, sign_continuous
from .hand_model import LOWER, UPPER
from .io import DEFAULT_FPS, write_dataset
from .scene import (
    FINGER_COLUMNS,
    FINGERS,
    HAND_ORIENTATION,
    HAND_POSITION,
    JOINTS,
    OBJECT_ORIENTATION,
    OBJECT_POSITION,
    OBJECTS,
    TASKS,
    Trajectory,
)

__all__ = [
    "GRASP",
    "Repeat",
    "Grammar",
    "DIRECTIONS",
    "Habits",
    "GRAMMARS",
    "TASK_OBJECTS",
    "TASK_GRASPS",
    "SensorModel",
    "minimum_jerk",
    "support_height",
    "task_sequences",
    "grammar_transitions",
    "simulate_task",
    "simulate_trajectories",
    "trajectory_features",
    "simulate_dataset",
]

# ------------------------------------------------------------------ the task grammar

#: placeholder in a grammar for the grasp chosen for the object (see TASK_GRASPS)
GRASP = "GRASP"


@dataclass(frozen=True)
class Repeat:
    """A group of primitives performed ``low`` to ``high`` times in a row (``low = 0``
    makes the group optional)."""

    primitives: tuple[str, ...]
    low: int
    high: int

    def __post_init__(self):
        if not (0 <= self.low <= self.high) or not self.primitives:
            raise ValueError(f"Repeat: need primitives and 0 <= low <= high, got {self!r}")


#: One grammar per task (Table II) over the primitives of Table III.
GRAMMARS: dict[str, tuple[str | Repeat, ...]] = {
    "POUR": ("APPRH", GRASP, "LIFT", "TILT", "UNTLT", "PUTBK", "RELSE", "RETRT"),
    "HNDOVR": ("APPRH", GRASP, "LIFT", "MVTOU", "RELSE", "RETRT"),
    "TLUSE": ("APPRH", GRASP, "LIFT", Repeat(("RAITL", "LWRTL"), 2, 4), "PUTBK", "RELSE", "RETRT"),
    "SPRAY": ("APPRH", GRASP, "LIFT", "PERLTGR", "PUTBK", "RELSE", "RETRT"),
    # a mug goes into the rack upside down: grasp with the hand turned, then untwist
    "DSHWSH": ("APTWH", GRASP, "LIFT", "INVRT", "PUTBK", "RELSE", "RETRT"),
    "DRINK": ("APPRH", GRASP, "LIFT", "MVTOU", "TILT", "UNTLT", "PUTBK", "RELSE", "RETRT"),
    "SHIFT": ("APPRH", GRASP, "LIFT", "PUTBK", "RELSE", "RETRT"),
    # the second INVRT turns the shaker upright again before it is put back
    "SPRINKLE": ("APPRH", GRASP, "LIFT", "INVRT", "SHAKE", "INVRT", "PUTBK", "RELSE", "RETRT"),
}

#: The objects each task is performed with (the paper: a mug and a bottle serve both
#: pouring and drinking; handover, shift and dishwashing take several objects).
TASK_OBJECTS: dict[str, tuple[str, ...]] = {
    "POUR": ("MUG", "BOTTLE"),
    "HNDOVR": ("MUG", "BOTTLE", "BOX"),
    "TLUSE": ("HAMMER",),
    "SPRAY": ("SPRAY_BOTTLE",),
    "DSHWSH": ("MUG", "BOTTLE"),
    "DRINK": ("MUG", "BOTTLE"),
    "SHIFT": ("BOX", "MUG", "BOTTLE"),
    "SPRINKLE": ("SALT_SHAKER",),
}

#: The grasps allowed per task and object.
TASK_GRASPS: dict[str, dict[str, tuple[str, ...]]] = {
    "POUR": {"MUG": ("GRHDL", "GRMID"), "BOTTLE": ("GRMID", "GRBOT")},
    "HNDOVR": {"MUG": ("GRHDL", "GRMID", "GRTOP"), "BOTTLE": ("GRMID", "GRTOP"),
               "BOX": ("GRTOP", "GRMID")},
    "TLUSE": {"HAMMER": ("GRTUE",)},
    "SPRAY": {"SPRAY_BOTTLE": ("GRMID",)},
    "DSHWSH": {"MUG": ("GRHDL", "GRMID"), "BOTTLE": ("GRMID",)},
    "DRINK": {"MUG": ("GRHDL", "GRMID"), "BOTTLE": ("GRMID",)},
    "SHIFT": {"BOX": ("GRTOP", "GRMID"), "MUG": ("GRHDL", "GRMID", "GRTOP"),
              "BOTTLE": ("GRMID", "GRBOT", "GRTOP")},
    "SPRINKLE": {"SALT_SHAKER": ("GRTOP", "GRMID")},
}  # fmt: skip


def _check_task(task: str, object_class: str | None = None, grasp: str | None = None) -> None:
    if task not in GRAMMARS:
        raise ValueError(f"task: unknown task {task!r} (expected one of {' '.join(TASKS)})")
    if object_class is not None and object_class not in TASK_OBJECTS[task]:
        raise ValueError(
            f"object_class: {task} is performed with {' or '.join(TASK_OBJECTS[task])}, "
            f"not {object_class!r}"
        )
    if grasp is not None:
        allowed = sorted({g for gs in TASK_GRASPS[task].values() for g in gs})
        if object_class is not None:
            allowed = list(TASK_GRASPS[task][object_class])
        if grasp not in allowed:
            raise ValueError(f"grasp: {grasp!r} is not allowed here (expected one of {allowed})")


#: a task grammar: primitives (or GRASP) and Repeat groups, in order
Grammar = tuple[str | Repeat, ...]


def _expand(
    task: str, grasp: str, repeats: dict[int, int], grammar: Grammar | None = None
) -> list[str]:
    """The grammar of ``task`` (default ``GRAMMARS[task]``) with ``grasp`` and a repeat
    count per Repeat position."""
    out: list[str] = []
    for k, step in enumerate(GRAMMARS[task] if grammar is None else grammar):
        if isinstance(step, Repeat):
            out.extend(list(step.primitives) * repeats[k])
        else:
            out.append(grasp if step == GRASP else step)
    return out


def task_sequences(task: str, grammar: Grammar | None = None) -> list[tuple[str, ...]]:
    """Every primitive sequence the grammar of ``task`` allows (over all its objects,
    grasps and repeat counts).

    Parameters
    ----------
    task : str
        One of TASKS.
    grammar : tuple, optional
        The task's grammar; default ``GRAMMARS[task]`` (a world's own grammar:
        :attr:`tracking.worlds.World.grammars`).

    Returns
    -------
    list of tuple of str
        Sorted, without duplicates.
    """
    _check_task(task)
    grasps = sorted({g for gs in TASK_GRASPS[task].values() for g in gs})
    grammar = GRAMMARS[task] if grammar is None else grammar
    slots = [k for k, s in enumerate(grammar) if isinstance(s, Repeat)]
    ranges = [range(grammar[k].low, grammar[k].high + 1) for k in slots]
    out = set()
    for g in grasps:
        for counts in itertools.product(*ranges):
            out.add(tuple(_expand(task, g, dict(zip(slots, counts, strict=True)), grammar)))
    return sorted(out)


def grammar_transitions(
    task: str, *, independent: bool = True, grammar: Grammar | None = None
) -> dict:
    """The grammar of ``task`` as allowed starts, successors and ends.

    Parameters
    ----------
    task : str
    grammar : tuple, optional
        As :func:`task_sequences`.
    independent : bool
        Keep the task-independent APPRH / RETRT at the ends (default); with False they
        are dropped, which gives the task's sub-HMM of the paper's hierarchy.

    Returns
    -------
    dict
        ``start``: tuple of first primitives; ``next``: dict primitive -> tuple of
        allowed successors (a primitive never follows itself: a segment is one label
        run); ``end``: tuple of last primitives.
    """
    starts, ends, succ = set(), set(), {}
    for seq in task_sequences(task, grammar):
        if not independent:
            seq = tuple(p for p in seq if p not in ("APPRH", "RETRT"))
        starts.add(seq[0])
        ends.add(seq[-1])
        for a, b in itertools.pairwise(seq):
            succ.setdefault(a, set()).add(b)
    return {
        "start": tuple(sorted(starts)),
        "next": {k: tuple(sorted(v)) for k, v in sorted(succ.items())},
        "end": tuple(sorted(ends)),
    }


# ------------------------------------------------------------------ kinematics helpers

_UP = np.array([0.0, 0.0, 1.0])
_IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def minimum_jerk(tau: np.ndarray) -> np.ndarray:
    """The minimum-jerk position profile s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5.

    Parameters
    ----------
    tau : array_like
        Normalised time, clipped to [0, 1].

    Returns
    -------
    ndarray, same shape
        Goes from 0 to 1 with zero velocity and acceleration at both ends.

    References
    ----------
    Flash & Hogan (1985), eq. (A.13) with boundary conditions at rest.
    """
    t = np.clip(np.asarray(tau, float), 0.0, 1.0)
    return t**3 * (10.0 - 15.0 * t + 6.0 * t * t)


def _profile(n: int, start=0.0, stop=1.0) -> np.ndarray:
    """Minimum-jerk progress over the n frames of a segment, shape (n,) (or (n, k) when
    ``start``/``stop`` are arrays of k, one per joint).

    Frame i of the segment sits at tau = (i + 1) / n, so its last frame reaches the
    target and its first frame is one step after the previous segment's last.
    ``start`` / ``stop`` delay and end the motion within the segment (a hold after).
    """
    tau = (np.arange(1, n + 1) / n).reshape((n,) + (1,) * np.ndim(start))
    return minimum_jerk((tau - start) / (np.asarray(stop) - start))


def _bump(s: np.ndarray) -> np.ndarray:
    # 0 at s = 0 and 1 with zero slope there, 1 at s = 1/2: an arc over a path
    return 16.0 * s * s * (1.0 - s) ** 2


def _axis_angle(axis: np.ndarray, angle) -> np.ndarray:
    """Quaternions of rotations by ``angle`` (shape (n,) or scalar) about ``axis`` (3,)."""
    half = 0.5 * np.asarray(angle, float)[..., None]
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([np.cos(half), np.sin(half) * axis], axis=-1)


def _conj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (..., 3) by quaternions q (..., 4)."""
    return np.einsum("...ij,...j->...i", quat_to_matrix(q), v)


def _slerp(q0: np.ndarray, q1: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Shortest-arc interpolation from q0 to q1 at fractions s (n,), shape (n, 4)."""
    rel = quat_multiply(_conj(q0), q1)
    rel = rel if rel[0] >= 0 else -rel
    norm = np.linalg.norm(rel[1:])
    if norm < 1e-12:
        return np.repeat(q0[None], len(s), axis=0)
    angle = 2.0 * np.arctan2(norm, rel[0])
    return quat_multiply(q0, _axis_angle(rel[1:] / norm, angle * s))


def _frame(x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Quaternion of the frame with axes x and z (orthonormalised; y = z cross x)."""
    z = z / np.linalg.norm(z)
    x = x - x.dot(z) * z
    x = x / np.linalg.norm(x)
    return matrix_to_quat(np.stack([x, np.cross(z, x), z], axis=1))


def _horizontal(azimuth: float) -> np.ndarray:
    return np.array([np.cos(azimuth), np.sin(azimuth), 0.0])


def _surface_points(name: str) -> np.ndarray:
    """Points on the outline of an object's parts, object frame, shape (P, 3)."""
    pts = []
    u = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    for part in OBJECTS[name].parts:
        if part.kind == "cylinder":
            r, h = part.size
            ring = np.stack([r * np.cos(u), r * np.sin(u), np.zeros_like(u)], axis=1)
            local = np.concatenate([ring + [0, 0, h / 2], ring - [0, 0, h / 2]])
        elif part.kind == "box":
            local = np.array(list(itertools.product(*[(-s / 2, s / 2) for s in part.size])))
        else:  # torus about local y
            big, small = part.size
            uu, vv = np.meshgrid(u, np.linspace(0, 2 * np.pi, 8, endpoint=False))
            rad = big + small * np.cos(vv)
            local = np.stack([rad * np.cos(uu), small * np.sin(vv), rad * np.sin(uu)], -1)
            local = local.reshape(-1, 3)
        pts.append(_rotate(np.array(part.rotation), local) + np.array(part.center))
    return np.concatenate(pts)


_POINTS = {name: _surface_points(name) for name in OBJECTS}


def support_height(object_class: str, quaternion: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Height of the object's centre above the table when it rests in an orientation.

    Parameters
    ----------
    object_class : str
    quaternion : ndarray, shape (4,) or (T, 4)
    scale : float
        Size of the object instance relative to ``OBJECTS[object_class]`` (uniform).

    Returns
    -------
    float or ndarray, shape (T,)
        Minus the lowest z of the object's parts rotated by ``quaternion``; for the
        standing object this is ``OBJECTS[name].rest_height``.
    """
    q = np.asarray(quaternion, float)
    pts = _POINTS[object_class] if scale == 1.0 else _POINTS[object_class] * scale
    z = np.einsum("...j,pj->...p", quat_to_matrix(q)[..., 2, :], pts)
    return -z.min(axis=-1)


# -------------------------------------------------------------------------- hand postures

_F = {f: i for i, f in enumerate(FINGERS)}
#: spread direction of each finger's yaw (towards the thumb is positive)
_SPREAD = np.array([-0.15, 0.0, -0.07, 0.10, 0.0])
_THUMB = _F["thumb"]


def _posture(mcp, pip, dip, spread, thumb) -> np.ndarray:
    """20 finger angles (FINGERS x JOINTS); mcp/pip/dip scalars or (5,) per finger."""
    a = np.empty((5, 4))
    a[:, 0], a[:, 1], a[:, 2], a[:, 3] = mcp, _SPREAD * spread, pip, dip
    a[_THUMB] = thumb
    return a.ravel()


_REST = _posture(0.35, 0.45, 0.30, 0.7, (0.30, 0.20, 0.20, 0.15))
_OPEN = _posture(0.12, 0.15, 0.10, 1.0, (0.20, 0.30, 0.10, 0.10))
_PRESHAPE = _posture(0.05, 0.08, 0.05, 1.4, (0.10, 0.50, 0.05, 0.05))


def _closure(kind: str, radius: float) -> np.ndarray:
    """The fingers' closure for a grasp: the smaller the radius, the more they flex."""
    c = float(np.clip((0.055 - radius) / 0.043, 0.0, 1.0))
    if kind == "hook":  # index and middle through a mug handle, ring and pinky curled
        curl = np.array([1.0, 0.0, 1.0, 0.0, 0.0])
        return _posture(0.45 + 0.75 * curl, 1.35 + 0.1 * curl, 1.0, 0.1, (0.30, 0.20, 0.25, 0.20))
    if kind == "top":  # fingers spread over the top, bent down its sides
        return _posture(
            0.45 + 0.6 * c, 0.35 + 0.6 * c, 0.20 + 0.4 * c, 1.4, (0.50, 0.70, 0.30, 0.30)
        )
    # power grasp around a cylinder or a box side; ring and pinky wrap a little more
    extra = np.array([0.08, 0.0, 0.04, 0.0, 0.0])
    return _posture(
        0.30 + 0.75 * c + extra,
        0.40 + 1.0 * c + extra,
        0.25 + 0.7 * c,
        0.3,
        (0.50 + 0.3 * c, 0.60, 0.30 + 0.4 * c, 0.20 + 0.4 * c),
    )


@dataclass(frozen=True)
class _Shape:
    """Where and how a grasp holds an object.

    kind : "side" (palm against the side, fingers wrapping horizontally, thumb up),
        "top" (palm over the top, fingers pointing away from the person) or "hook".
    height : palm height above the object centre (side grasps).
    standoff : palm distance from the object axis (side) or above its top (top).
    radius : what the fingers close around (sets the closure).
    yaw : object yaw relative to the palm's azimuth around it; None = any (symmetric).
    turn : azimuth of the palm around the object, relative to the person's right.
    grip : object-frame (x, y) of the point the hand holds (top grasps).
    closure : how the fingers close ("wrap", "top" spread over a lid, "hook"); default
        "top" for top grasps, "hook" for hooks, else "wrap".
    """

    kind: str
    height: float
    standoff: float
    radius: float
    yaw: float | None = None
    turn: float = 0.0
    grip: tuple[float, float] = (0.0, 0.0)
    closure: str | None = None


_SHAPES: dict[tuple[str, str], _Shape] = {
    # the handle is at the mug's +x: the palm sits just outside it
    ("MUG", "GRHDL"): _Shape("hook", 0.0, 0.105, 0.007, yaw=0.0),
    ("MUG", "GRMID"): _Shape("side", 0.0, 0.058, 0.040, yaw=np.pi / 2),
    ("MUG", "GRTOP"): _Shape("top", 0.0, 0.025, 0.040),
    ("BOTTLE", "GRMID"): _Shape("side", -0.020, 0.053, 0.035),
    ("BOTTLE", "GRBOT"): _Shape("side", -0.075, 0.053, 0.035),
    ("BOTTLE", "GRTOP"): _Shape("top", 0.0, 0.020, 0.014),
    ("BOX", "GRTOP"): _Shape("top", 0.0, 0.020, 0.050, yaw=0.0),
    ("BOX", "GRMID"): _Shape("side", 0.0, 0.068, 0.050, yaw=-np.pi / 2),
    # the head is at the hammer's +x: it points to the person's left, the grip right
    # from above, but wrapping the handle in a power grasp
    ("HAMMER", "GRTUE"): _Shape(
        "top", 0.0, 0.020, 0.014, yaw=np.pi, grip=(-0.09, 0.0), closure="wrap"
    ),
    # the palm behind the neck, the nozzle (+x) pointing away from the person
    ("SPRAY_BOTTLE", "GRMID"): _Shape(
        "side", 0.035, 0.055, 0.035, yaw=0.75 * np.pi, turn=-np.pi / 4
    ),
    ("SALT_SHAKER", "GRMID"): _Shape("side", 0.0, 0.040, 0.022),
    ("SALT_SHAKER", "GRTOP"): _Shape("top", 0.0, 0.020, 0.022),
}


def _top_of(object_class: str, scale: float = 1.0) -> float:
    top = float(_POINTS[object_class][:, 2].max())
    return top if scale == 1.0 else top * scale


def _scaled_shape(shape: _Shape, scale: float) -> _Shape:
    """The grasp on an instance ``scale`` times the built-in size: distances from the
    object's axis and heights scale, a top grasp's standoff above the lid does not."""
    if scale == 1.0:
        return shape
    standoff = shape.standoff if shape.kind == "top" else shape.standoff * scale
    return replace(
        shape,
        height=shape.height * scale,
        standoff=standoff,
        radius=shape.radius * scale,
        grip=(shape.grip[0] * scale, shape.grip[1] * scale),
    )


#: the table area of tracking.render's default chessboard (9 x 6 inner corners of
#: 25 mm squares at the origin, with its 2 cm white border): x range, y range
_BOARD_AREA = ((-0.045, 0.245), (-0.045, 0.170))


def _board_clearance(
    object_class: str, quaternion: np.ndarray, position: np.ndarray, scale: float = 1.0
) -> float:
    """How far along +x the object must move for its outline to clear the board area
    by 2 cm (0 if it already does)."""
    pts = _POINTS[object_class] if scale == 1.0 else _POINTS[object_class] * scale
    pts = _rotate(quaternion, pts) + position
    (x0, x1), (y0, y1) = _BOARD_AREA
    margin = 0.02
    if pts[:, 1].min() > y1 + margin or pts[:, 1].max() < y0 - margin:
        return 0.0
    return max(0.0, x1 + margin - pts[:, 0].min())


# ------------------------------------------------------------------------ durations

#: mean duration in seconds of the primitives whose length does not scale with a distance
_SECONDS = {
    "GRTOP": 0.60, "GRHDL": 0.75, "GRMID": 0.60, "GRBOT": 0.65, "GRTUE": 0.60,
    "INVRT": 0.80, "RAITL": 0.38, "LWRTL": 0.26, "RELSE": 0.50, "SHAKE": 1.50,
}  # fmt: skip


#: direction names of :class:`Habits`, relative to the performer's body
DIRECTIONS = ("left", "right", "away", "towards")


@dataclass(frozen=True)
class Habits:
    """How one user performs the tasks (the defaults are the original world's user).

    Directions are relative to the performer's body: ``left`` / ``right`` of it,
    ``away`` from it / ``towards`` it, seen from the object.  They are given for the
    right-handed performance this module simulates; a left-handed world
    (:mod:`tracking.worlds`) mirrors the performance afterwards and swaps left and
    right when it draws them.

    Attributes
    ----------
    speed : float
        Multiplies every duration (> 1 is slower).
    duration_spread : float
        Standard deviation of the log-normal factor on each segment's duration.
    amplitude : float
        Multiplies lift heights and carries.
    tilt_scale : float
        Multiplies tilt angles.
    arc_scale : float
        Multiplies the height of the reaching arcs.
    pour_tilt, drink_tilt : str
        Where the container's top tips when pouring / drinking (DIRECTIONS);
        ``towards`` for drinking is to the mouth.
    handover : str
        Where the other person stands: ``across_or_right`` / ``across_or_left``
        (across the table or on that side, drawn per repetition), ``away`` (across
        the table), ``left`` or ``right``.
    shift : str
        Where SHIFT puts the object (DIRECTIONS).
    rack : str
        Side of the dish rack (``left`` / ``right``).
    """

    speed: float = 1.0
    duration_spread: float = 0.12
    amplitude: float = 1.0
    tilt_scale: float = 1.0
    arc_scale: float = 1.0
    pour_tilt: str = "left"
    drink_tilt: str = "towards"
    handover: str = "across_or_right"
    shift: str = "away"
    rack: str = "right"

    def __post_init__(self):
        for name in ("speed", "duration_spread", "amplitude", "tilt_scale", "arc_scale"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0 and (v > 0 or name == "duration_spread")):
                raise ValueError(f"Habits.{name}: expected a positive number, got {v!r}")
        allowed = {
            "pour_tilt": DIRECTIONS,
            "drink_tilt": DIRECTIONS,
            "handover": ("across_or_right", "across_or_left", "away", "left", "right"),
            "shift": DIRECTIONS,
            "rack": ("left", "right"),
        }
        for name, names in allowed.items():
            if getattr(self, name) not in names:
                raise ValueError(
                    f"Habits.{name}: expected one of {names}, got {getattr(self, name)!r}"
                )


_DEFAULT_HABITS = Habits()


class _Performer:
    """Builds one sequence segment by segment; the state is the last frame's pose.

    Everything the original world does is drawn from ``rng`` in the original order;
    what other worlds add (habits, grammars, sizes) either multiplies by 1 there or
    draws only where the original grammars never go, so the original world's
    sequences stay bit-identical.
    """

    def __init__(
        self,
        task,
        object_class,
        grasp,
        rng: np.random.Generator,
        fps: float,
        habits: Habits = _DEFAULT_HABITS,
        grammar: Grammar | None = None,
        scale: float = 1.0,
    ):
        self.task, self.cls, self.grasp, self.rng, self.fps = task, object_class, grasp, rng, fps
        self.habits, self.scale = habits, scale
        self.grammar = GRAMMARS[task] if grammar is None else grammar
        self.chunks: list[tuple] = []
        self.grip = None  # (position (3,), quaternion (4,)) of the object in the palm frame
        self.params: dict = {}
        self._placed = self._tilted = 0  # PUTBK / TILT segments so far
        self._plan()

    # ------------------------------------------------------------ sampling helpers
    def _u(self, lo, hi, size=None):
        return self.rng.uniform(lo, hi, size)

    def _jitter(self, posture: np.ndarray, sd: float = 0.03) -> np.ndarray:
        """A posture varied between repetitions, kept within the hand model's joint
        limits (segments interpolate between postures, so they stay within too)."""
        return np.clip(posture + self.rng.normal(0, sd, posture.shape), LOWER[7:], UPPER[7:])

    def _frames(self, seconds: float) -> int:
        # durations vary by about 12% between repetitions (log-normal)
        h = self.habits
        return max(
            4, round(seconds * h.speed * self.fps * self.rng.lognormal(0.0, h.duration_spread))
        )

    def _move_frames(self, distance: float, extra: float = 0.0) -> int:
        # longer moves take longer (Fitts-like): ~1 s for a 35 cm reach
        return self._frames(0.6 + 1.5 * distance + extra)

    # --------------------------------------------------------------------- the plan
    def _plan(self):
        rng, u = self.rng, self._u
        # the workspace sits right of the chessboard, in the middle of the default
        # camera's view (tracking.render.default_camera), the hand resting near the person
        self.rest = np.array([u(0.40, 0.52), u(-0.12, -0.05), u(0.08, 0.12)])
        # resting hand: palm down, fingers towards the table (+y), a little turned
        rest_x = _horizontal(np.pi / 2 + rng.normal(0, 0.2))
        rest_q = _frame(rest_x, _UP + rng.normal(0, 0.08, 3))
        obj_xy = np.array([u(0.26, 0.48), u(0.06, 0.22)])
        # azimuth from the object towards the hand's rest: where the person is
        self.alpha = float(np.arctan2(*(self.rest[:2] - obj_xy)[::-1]))
        shape = _scaled_shape(_SHAPES[(self.cls, self.grasp)], self.scale)
        # side grasps put the palm on the person's right of the object, thumb up; the
        # turned-over hand of APTWH (thumb down, forearm still from the person) can
        # only hold it from the left
        twisted = "APTWH" in self.grammar
        side = -np.pi / 2 if twisted else np.pi / 2
        palm_az = self.alpha + side + shape.turn + rng.normal(0, 0.15)
        yaw = u(-np.pi, np.pi) if shape.yaw is None else palm_az + shape.yaw + rng.normal(0, 0.1)
        obj_q = _axis_angle(_UP, yaw)
        obj_p = np.array([*obj_xy, support_height(self.cls, obj_q, self.scale)])
        # a user starts with the chessboard in view (DATA_FORMAT.md): an object that
        # would stand on it is pushed along +x, off the board
        obj_p[0] += _board_clearance(self.cls, obj_q, obj_p, self.scale)

        # the grasp pose in the table frame (the object stands upright)
        if shape.kind == "top":
            grip = _rotate(obj_q, np.array([*shape.grip, 0.0]))
            top = _top_of(self.cls, self.scale)
            pos = obj_p + grip + _UP * (top + shape.standoff + u(-0.003, 0.005))
            quat = _frame(_horizontal(self.alpha + np.pi + rng.normal(0, 0.2)), _UP)
        else:
            out = _horizontal(palm_az)
            height = shape.height + rng.normal(0, 0.006)
            pos = obj_p + out * (shape.standoff + u(-0.003, 0.004)) + _UP * height
            quat = _frame(np.cross(_UP, out), out)
        if twisted:  # turned 180 degrees about the palm normal: thumb down
            quat = quat_multiply(quat, _axis_angle(np.array([0.0, 0.0, 1.0]), np.pi))
        back = _rotate(quat, np.array([0.0, 0.0, 1.0]))  # out of the back of the hand
        self.grasp_pose = (pos, quat)
        self.pregrasp = (pos + back * u(0.04, 0.06) + _UP * u(0.01, 0.03), quat)
        self.closure = self._jitter(_closure(shape.closure or shape.kind, shape.radius), 0.04)
        self.home = obj_p[:2].copy()
        self.params.update(object_yaw=float(yaw), grasp_kind=shape.kind)

        hand = np.concatenate([self.rest, rest_q, self._jitter(_REST)])
        self.hp, self.hq, self.fg = hand[:3], hand[3:7], hand[7:]
        self.op, self.oq = obj_p, obj_q

    def _place(self, distance=(0.0, 0.0), spread=0.0, azimuth=0.0) -> np.ndarray:
        """A put-back spot: ``distance`` away at ``azimuth`` (+- spread), on the table."""
        az = azimuth + self._u(-spread, spread)
        xy = self.home + _horizontal(az)[:2] * self._u(*distance) + self.rng.normal(0, 0.01, 2)
        return np.clip(xy, [0.05, 0.0], [0.80, 0.45])

    # ------------------------------------------------------------------ emitting
    def _emit(self, label, hp, hq, fg, op=None, oq=None):
        n = len(hp)
        held = self.grip is not None
        if held:  # rigidly held: object pose = palm pose composed with the grip
            op = hp + _rotate(hq, self.grip[0])
            oq = quat_multiply(hq, self.grip[1])
        elif op is None:
            op, oq = np.repeat(self.op[None], n, 0), np.repeat(self.oq[None], n, 0)
        self.chunks.append((label, hp, hq, fg, op, oq, np.full(n, held)))
        self.hp, self.hq, self.fg, self.op, self.oq = hp[-1], hq[-1], fg[-1], op[-1], oq[-1]

    def _free(
        self, label, n, pos, quat, fingers, *, arc=0.0, stop=1.0, finger_start=0.0, op=None, oq=None
    ):
        """Move the hand (not holding anything) to a pose while the fingers re-shape."""
        s = _profile(n, 0.0, stop)[:, None]
        hp = self.hp + (pos - self.hp) * s + _UP * arc * _bump(s)
        hq = _slerp(self.hq, quat, s[:, 0])
        sf = _profile(n, finger_start, 1.0)
        fg = self.fg + (fingers - self.fg) * (sf if sf.ndim == 2 else sf[:, None])
        self._emit(label, hp, hq, fg, op, oq)

    def _held(
        self,
        label,
        n,
        *,
        shift=(0.0, 0.0, 0.0),
        axis=None,
        angle=0.0,
        pivot=None,
        arc=0.0,
        stop=1.0,
        wobble=None,
        fingers=None,
    ):
        """Move the held object: rotate by ``angle`` about ``axis`` through ``pivot``
        (default the palm) while translating by ``shift``, on a min-jerk profile."""
        s = _profile(n, 0.0, stop)
        rq = np.repeat(_IDENTITY[None], n, 0) if axis is None else _axis_angle(axis, angle * s)
        pivot = self.hp if pivot is None else pivot
        hp = (
            pivot
            + _rotate(rq, self.hp - pivot)
            + np.outer(s, shift)
            + np.outer(_bump(s), _UP) * arc
        )
        if wobble is not None:
            hp = hp + wobble
        hq = quat_multiply(rq, self.hq)
        fg = np.repeat(self.fg[None], n, 0) if fingers is None else fingers
        self._emit(label, hp, hq, fg)

    def _axes(self):
        m = quat_to_matrix(self.hq)
        return m[:, 0], m[:, 1], m[:, 2]

    def _forearm_axis(self):
        # horizontal part of the fingers' direction: the forearm's roll axis
        x = self._axes()[0] * np.array([1.0, 1.0, 0.0])
        return x / np.linalg.norm(x)

    def _wrist(self):
        return self.hp - 0.07 * self._axes()[0]

    # ---------------------------------------------------------------- primitives
    def approach(self, label):
        pos, quat = self.pregrasp
        extra = 0.3 if label == "APTWH" else 0.0  # turning the hand over takes time
        n = self._move_frames(np.linalg.norm(pos - self.hp), extra)
        fingers = self._jitter(_PRESHAPE)
        arc = self._u(0.03, 0.08) * self.habits.arc_scale
        self._free(label, n, pos, quat, fingers, arc=arc, finger_start=0.1)

    def grasp_object(self, label):
        pos, quat = self.grasp_pose
        n = self._frames(_SECONDS[label])
        # the hand closes in during the first 55%, fingers close one after another
        delay = np.repeat(self._u(0.25, 0.4, 5), 4)
        self._free(label, n, pos, quat, self.closure, stop=0.55, finger_start=delay)
        self.grip = (
            _rotate(_conj(self.hq), self.op - self.hp),
            quat_multiply(_conj(self.hq), self.oq),
        )

    def lift(self, label):
        h = self.lift_height
        shift = np.array([*self.rng.normal(0, 0.01, 2), h]) + self.lift_lateral
        n = self._move_frames(np.linalg.norm(shift))
        axis, angle = (_UP, self.aim) if self.aim else (None, 0.0)
        self._held(label, n, shift=shift, axis=axis, angle=angle)

    def putback(self, label):
        if self._placed:  # put down again (a world's grammar may repeat LIFT PUTBK)
            self.place = self._place((0.08, 0.20), np.pi, 0.0)
        self._placed += 1
        target = np.array([*self.place, support_height(self.cls, self.oq, self.scale)])
        shift = target - self.op
        n = self._move_frames(np.linalg.norm(shift))
        self._held(label, n, shift=shift, arc=self.place_arc)

    def tilt(self, label):
        # the top tips towards `tilt_dir`: rotation about the horizontal (z x dir)
        axis = np.cross(_UP, self.tilt_dir)
        if self._tilted:  # tilting again (a world's grammar may repeat TILT UNTLT)
            self.tilt_angle = self.first_tilt * self._u(0.6, 1.1)
        self._tilted += 1
        angle, stop = self.tilt_angle, self.tilt_stop
        n = self._frames((0.5 + 0.35 * angle) / stop)
        self.tilt_pivot = self._wrist()
        drift = self.tilt_dir * self._u(0.0, 0.025)
        self._held(label, n, shift=drift, axis=axis, angle=angle, pivot=self.tilt_pivot, stop=stop)
        self.tilt_pivot = self.tilt_pivot + drift

    def untilt(self, label):
        axis = np.cross(_UP, self.tilt_dir)
        n = self._frames(0.45 + 0.3 * self.tilt_angle)
        drift = self.rng.normal(0, 0.01, 3)
        self._held(label, n, shift=drift, axis=axis, angle=-self.tilt_angle, pivot=self.tilt_pivot)

    def mvtou(self, label):
        if self.task not in ("HNDOVR", "DRINK"):  # a world's grammar carries elsewhere
            dist = self._u(0.12, 0.25) * self.habits.amplitude
            shift = self.carry_dir * dist + _UP * self._u(0.0, 0.06)
            self.carry_to = self.op + shift
        shift = self.carry_to - self.op
        n = self._move_frames(np.linalg.norm(shift))
        self._held(label, n, shift=shift, arc=self._u(0.0, 0.03))

    def invert(self, label):
        axis = self._forearm_axis()
        if self.inverted is None:
            # turn the way that swings the object up, not through the table
            lever = np.cross(axis, self.op - self.hp)[2]
            self.inverted = np.pi if lever >= 0 else -np.pi
            angle = self.inverted
        else:  # back upright, the same way round
            angle, self.inverted = -self.inverted, None
        self._held(label, self._frames(_SECONDS[label]), axis=axis, angle=angle)

    def hammer(self, label):
        axis = self._forearm_axis()
        if label == "RAITL":
            head = self.op + _rotate(self.oq, np.array([0.15, 0.0, 0.0]))
            sign = 1.0 if np.cross(axis, head - self.hp)[2] >= 0 else -1.0
            self.stroke = (sign * np.radians(self._u(35, 55)), self._u(0.02, 0.05))
            angle, up = self.stroke
        else:  # the strike retraces the swing, faster
            angle, up = -self.stroke[0], -self.stroke[1]
        n = self._frames(_SECONDS[label])
        self._held(label, n, shift=_UP * up, axis=axis, angle=angle)

    def press_trigger(self, label):
        presses = int(self.rng.integers(2, 6))
        n = self._frames(presses * self._u(0.35, 0.5))
        tau = np.arange(1, n + 1) / n
        press = np.sin(np.pi * presses * tau) ** 2  # 0 -> pressed -> 0, `presses` times
        delta = np.zeros(20)
        i = 4 * _F["index"]
        delta[[i, i + 2, i + 3]] = self._u(0.30, 0.45), self._u(0.35, 0.55), self._u(0.2, 0.3)
        fingers = np.clip(self.fg + np.outer(press, delta), LOWER[7:], UPPER[7:])
        recoil = np.outer(press, -0.003 * self._axes()[0])
        self._held(label, n, wobble=recoil, fingers=fingers)

    def shake(self, label):
        n = self._frames(_SECONDS[label] * self._u(0.7, 1.3))
        t = np.arange(1, n + 1) / self.fps
        env = np.sin(np.pi * np.arange(1, n + 1) / n) ** 2  # starts and ends at rest
        freq, amp = self._u(3.5, 5.0), self._u(0.012, 0.025)
        direction = _UP + np.r_[self.rng.normal(0, 0.3, 2), 0.0]
        wobble = np.outer(amp * env * np.sin(2 * np.pi * freq * t), direction)
        self._held(label, n, wobble=wobble)

    def release(self, label):
        self.grip = None
        pos = self.hp + self._axes()[2] * self._u(0.03, 0.05) + _UP * self._u(0.0, 0.02)
        n = self._frames(_SECONDS[label])
        self._free(label, n, pos, self.hq, self._jitter(_OPEN))

    def retreat(self, label):
        pos = self.rest + self.rng.normal(0, 0.015, 3)
        quat = _frame(_horizontal(np.pi / 2 + self.rng.normal(0, 0.2)), _UP)
        n = self._move_frames(np.linalg.norm(pos - self.hp))
        op = oq = None
        if self.task == "HNDOVR":  # the other person takes the object away meanwhile
            away = self.carry_dir * self._u(0.15, 0.25) + _UP * self._u(0.0, 0.05)
            op = self.op + np.outer(_profile(n), away)
            oq = np.repeat(self.oq[None], n, 0)
        self._free(
            label,
            n,
            pos,
            quat,
            self._jitter(_REST),
            arc=self._u(0.02, 0.06),
            op=op,
            oq=oq,
        )

    _ACTIONS = {
        "APPRH": approach, "APTWH": approach, "RETRT": retreat, "PUTBK": putback,
        "GRTOP": grasp_object, "GRHDL": grasp_object, "GRMID": grasp_object,
        "GRTUE": grasp_object, "GRBOT": grasp_object, "LIFT": lift, "TILT": tilt,
        "UNTLT": untilt, "LWRTL": hammer, "RAITL": hammer, "MVTOU": mvtou,
        "RELSE": release, "INVRT": invert, "PERLTGR": press_trigger, "SHAKE": shake,
    }  # fmt: skip

    # --------------------------------------------------------------- task settings
    def _task_settings(self, labels: list[str]):
        """Per-task amplitudes and targets (the variation between repetitions)."""
        u, rng, task, h = self._u, self.rng, self.task, self.habits
        right = self.alpha + np.pi / 2  # the person's right, seen from the object
        # azimuths (seen from the object) of the directions of Habits
        toward = {"left": right + np.pi, "right": right, "away": right + np.pi / 2}
        toward["towards"] = self.alpha

        def lift(lo, hi):
            return u(lo, hi) * h.amplitude

        def tilt(lo, hi):
            return np.radians(u(lo, hi)) * h.tilt_scale

        self.lift_lateral, self.aim, self.place_arc, self.inverted = np.zeros(3), 0.0, 0.0, None
        self.carry_to, self.carry_dir, self.tilt_dir = None, None, None
        self.place = self._place()
        self.lift_height = lift(0.08, 0.14)
        if task == "POUR":  # pour (originally to the left) into a glass next to the object
            self.lift_height = lift(0.16, 0.22)
            self.tilt_dir = _horizontal(toward[h.pour_tilt] + rng.normal(0, 0.3))
            self.lift_lateral = self.tilt_dir * u(0.0, 0.05)
            self.tilt_angle, self.tilt_stop = tilt(70, 110), u(0.5, 0.65)
        elif task == "DRINK":  # to the mouth, tip (originally) towards the face, sip
            mouth = np.array([self.rest[0] - u(0.05, 0.12), u(-0.28, -0.22), u(0.36, 0.43)])
            self.carry_to = mouth + np.array([0.0, u(0.05, 0.08), -u(0.05, 0.08)])
            to_mouth = (mouth - self.carry_to)[:2]
            self.tilt_dir = np.array([*to_mouth / np.linalg.norm(to_mouth), 0.0])
            if h.drink_tilt != "towards":
                self.tilt_dir = _horizontal(toward[h.drink_tilt] + rng.normal(0, 0.3))
            self.tilt_angle, self.tilt_stop = tilt(35, 60), u(0.45, 0.6)
        elif task == "HNDOVR":  # to someone across the table or on the right (originally)
            if h.handover == "across_or_right":
                az = rng.choice([right + np.pi / 2, right]) + rng.normal(0, 0.3)
            elif h.handover == "across_or_left":
                az = rng.choice([right + np.pi / 2, right + np.pi]) + rng.normal(0, 0.3)
            else:
                az = toward[h.handover] + rng.normal(0, 0.3)
            self.carry_dir = _horizontal(az)
            lifted = self.op + _UP * self.lift_height
            self.carry_to = lifted + self.carry_dir * u(0.22, 0.32) + _UP * u(0.06, 0.14)
        elif task == "SHIFT":  # somewhere else on the table (originally away from the person)
            self.lift_height = lift(0.05, 0.10)
            spread = np.pi / 2 if h.shift == "away" else 0.5
            reach = (0.10, 0.20) if h.shift == "towards" else (0.15, 0.30)
            self.place = self._place(reach, spread, toward[h.shift])
            self.place_arc = u(0.02, 0.05)
        elif task == "DSHWSH":  # into the rack (originally on the right), upside down
            self.lift_height = lift(0.10, 0.16)
            self.place = self._place((0.18, 0.30), 0.4, toward[h.rack])
            self.place_arc = u(0.03, 0.06)
        elif task == "SPRAY":
            self.lift_height, self.aim = lift(0.12, 0.20), u(-0.4, 0.4)
        elif task == "SPRINKLE":
            self.lift_height = lift(0.12, 0.18)
        # what a world's grammar adds: drawn only then, so the original stream is kept
        if "TILT" in labels and self.tilt_dir is None:  # a spray aimed down, a shaker tipped
            self.tilt_dir = _horizontal(toward["away"] + rng.normal(0, 0.3))
            big = task == "SPRINKLE"
            self.tilt_angle = tilt(100, 140) if big else tilt(20, 45)
            self.tilt_stop = u(0.5, 0.65)
        if "MVTOU" in labels and self.carry_to is None:  # carried before the action
            az = {"POUR": toward[h.pour_tilt], "DSHWSH": toward[h.rack]}.get(task)
            az = toward[h.shift] if task == "SHIFT" else az
            az = toward["away"] if az is None else az
            self.carry_dir = _horizontal(az + rng.normal(0, 0.3))
        self.params.update(lift_height=float(self.lift_height))
        if "TILT" in labels:
            self.first_tilt = self.tilt_angle
            self.params.update(tilt_degrees=float(np.degrees(self.tilt_angle)))

    def perform(self, labels: list[str]) -> None:
        self._task_settings(labels)
        for label in labels:
            self._ACTIONS[label](self, label)


def simulate_task(
    task: str,
    rng: np.random.Generator | int | None = None,
    object_class: str | None = None,
    *,
    grasp: str | None = None,
    fps: float = DEFAULT_FPS,
    habits: Habits | None = None,
    grammar: Grammar | None = None,
    object_scale: float = 1.0,
) -> Trajectory:
    """Simulate one performance of ``task``: the ground truth of hand and object.

    Parameters
    ----------
    task : str
        One of TASKS.
    rng : numpy Generator, int seed or None
        All randomness comes from it: the same seed gives the same trajectory.
    object_class : str, optional
        One of ``TASK_OBJECTS[task]``; default drawn at random from them.
    grasp : str, optional
        One of ``TASK_GRASPS[task][object_class]``; default drawn at random.
    fps : float
    habits : Habits, optional
        The user's speed, style and direction conventions; default the original
        world's (``Habits()``).
    grammar : tuple, optional
        The task's grammar (primitives, ``GRASP`` and :class:`Repeat` groups); default
        ``GRAMMARS[task]``.  Its primitives must be ones the simulator can perform
        (any of the 19) and no primitive may follow itself.
    object_scale : float
        Size of the object instance relative to ``OBJECTS[object_class]``.

    Returns
    -------
    Trajectory
        ``hand`` (T, 27), ``object_pose`` (T, 7), per-frame ``primitive`` labels, and
        ``meta`` with ``segments`` (list of (primitive, start, stop) frame ranges),
        ``held`` (bool (T,): frames where the object is rigidly held), ``grasp`` and
        ``params`` (sampled amplitudes).

    Raises
    ------
    ValueError
        If the task, object or grasp is unknown or not allowed together.
    """
    _check_task(task, object_class, grasp)
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    rng = np.random.default_rng(rng)
    if object_class is None:
        object_class = str(rng.choice(TASK_OBJECTS[task]))
    if grasp is None:
        grasp = str(rng.choice(TASK_GRASPS[task][object_class]))
    _check_task(task, object_class, grasp)
    if not (np.isfinite(object_scale) and object_scale > 0):
        raise ValueError(f"object_scale must be a positive number, got {object_scale!r}")
    grammar = GRAMMARS[task] if grammar is None else tuple(grammar)
    repeats = {
        k: int(rng.integers(s.low, s.high + 1))
        for k, s in enumerate(grammar)
        if isinstance(s, Repeat)
    }
    labels = _expand(task, grasp, repeats, grammar)
    bad = [p for p in labels if p not in _Performer._ACTIONS]
    if bad or any(a == b for a, b in itertools.pairwise(labels)):
        raise ValueError(
            f"grammar of {task}: {' '.join(labels)} has "
            + (f"unknown primitives {bad}" if bad else "a primitive following itself")
        )
    habits = _DEFAULT_HABITS if habits is None else habits
    performer = _Performer(
        task, object_class, grasp, rng, float(fps), habits, grammar, object_scale
    )
    performer.perform(labels)

    labels, hp, hq, fg, op, oq, held = zip(*performer.chunks, strict=True)
    lengths = [len(h) for h in hp]
    stops = np.cumsum(lengths)
    segments = [(lab, int(b - n), int(b)) for lab, n, b in zip(labels, lengths, stops, strict=True)]
    hand = np.concatenate(
        [np.concatenate(hp), sign_continuous(np.concatenate(hq)), np.concatenate(fg)], 1
    )
    obj = np.concatenate([np.concatenate(op), sign_continuous(np.concatenate(oq))], 1)
    # one hemisphere for the first frame, continuity after it
    for block in (hand[:, 3:7], obj[:, 3:7]):
        block *= np.sign(block[0, 0]) or 1.0
    return Trajectory(
        hand=hand,
        object_pose=obj,
        object_class=object_class,
        task=task,
        primitive=[lab for lab, n in zip(labels, lengths, strict=True) for _ in range(n)],
        fps=float(fps),
        meta={
            "segments": segments,
            "held": np.concatenate(held),
            "grasp": grasp,
            "params": performer.params,
        },
    )


# ----------------------------------------------------------------------------- sensor


@dataclass(frozen=True)
class SensorModel:
    """What the tracker does to the truth: noise, lost values and glitches.

    Noise is Gaussian and correlated from frame to frame (AR(1) with ``correlation``),
    as a tracker that starts each frame from the last solution produces.  Dropouts are
    runs of NaN: the object (its 7 columns), the fingers (their 12 columns) or the
    whole hand (19 columns); glitches are single frames where a position jumps.

    Attributes
    ----------
    hand_position, object_position : float
        Standard deviation in metres.
    hand_orientation, object_orientation : float
        Standard deviation of the rotation error per axis, radians.
    fingers : float
        Standard deviation of the joint angles, radians.
    correlation : float
        AR(1) coefficient in [0, 1).
    object_dropouts, finger_dropouts, hand_dropouts, glitches : float
        Expected number per second of sequence.
    object_dropout_frames, finger_dropout_frames, hand_dropout_frames : (int, int)
        Inclusive range of a dropout run's length in frames.
    glitch_size : (float, float)
        Range of a glitch's jump in metres.
    """

    hand_position: float = 0.004
    object_position: float = 0.0015
    hand_orientation: float = 0.025
    object_orientation: float = 0.015
    fingers: float = 0.05
    correlation: float = 0.6
    object_dropouts: float = 0.12
    object_dropout_frames: tuple[int, int] = (3, 15)
    finger_dropouts: float = 0.15
    finger_dropout_frames: tuple[int, int] = (2, 10)
    hand_dropouts: float = 0.04
    hand_dropout_frames: tuple[int, int] = (2, 6)
    glitches: float = 0.05
    glitch_size: tuple[float, float] = (0.03, 0.08)


def _ar1(rng: np.random.Generator, shape: tuple[int, int], a: float) -> np.ndarray:
    """Stationary AR(1) noise of unit variance along axis 0, shape (T, D)."""
    from scipy.signal import lfilter  # imported here: scipy.signal is slow to import

    white = rng.standard_normal(shape)
    start = a * rng.standard_normal(shape[1])  # the state before frame 0: stationary
    return lfilter([np.sqrt(1.0 - a * a)], [1.0, -a], white, axis=0, zi=start[None])[0]


def _runs(rng: np.random.Generator, t: int, per_frame: float, lengths: tuple[int, int]):
    """Boolean mask (T,) of random runs (a Poisson number of them)."""
    mask = np.zeros(t, bool)
    for _ in range(rng.poisson(per_frame * t)):
        start, n = rng.integers(0, t), rng.integers(lengths[0], lengths[1] + 1)
        mask[start : start + n] = True
    return mask


def trajectory_features(
    traj: Trajectory,
    rng: np.random.Generator | int | None = None,
    *,
    noise: bool = True,
    sensor: SensorModel | None = None,
) -> dict[str, np.ndarray]:
    """The DATA_FORMAT feature table of a trajectory, as a tracker would report it.

    Parameters
    ----------
    traj : Trajectory
    rng : numpy Generator, int seed or None
        Randomness of the sensor model (unused without noise).
    noise : bool
        Apply ``sensor`` (noise, NaN dropouts, glitches); False returns the truth.
    sensor : SensorModel, optional
        Default ``SensorModel()``.

    Returns
    -------
    dict of str -> ndarray, each of length T
        ``frame`` (int), the 23 FEATURE_COLUMNS (float, NaN where lost), ``object``,
        ``task``, ``primitive`` (unicode).  Accepted as is by
        :func:`tracking.io.write_sequence`.
    """
    t = len(traj)
    hand_pos, hand_q = traj.hand[:, :3].copy(), traj.hand[:, 3:7].copy()
    finger_idx = [
        7 + 4 * FINGERS.index(c.split("_", 1)[0]) + JOINTS.index(c.split("_", 1)[1])
        for c in FINGER_COLUMNS
    ]
    fingers = traj.hand[:, finger_idx].copy()
    obj_pos, obj_q = traj.object_pose[:, :3].copy(), traj.object_pose[:, 3:].copy()
    if noise:
        s = sensor or SensorModel()
        rng = np.random.default_rng(rng)
        a, per_frame = s.correlation, 1.0 / traj.fps
        hand_pos += s.hand_position * _ar1(rng, (t, 3), a)
        obj_pos += s.object_position * _ar1(rng, (t, 3), a)
        fingers += s.fingers * _ar1(rng, (t, fingers.shape[1]), a)
        for q, sd in ((hand_q, s.hand_orientation), (obj_q, s.object_orientation)):
            # a small rotation error in the body frame; w stays near 1, so the sign
            # continuity of the truth carries over
            err = sd * _ar1(rng, (t, 3), a)
            angle = np.linalg.norm(err, axis=1, keepdims=True)
            axis = np.divide(err, angle, out=np.zeros_like(err), where=angle > 0)
            dq = np.concatenate([np.cos(angle / 2), np.sin(angle / 2) * axis], 1)
            q[:] = quat_multiply(q, dq)
        for pos in (hand_pos, obj_pos):
            for i in np.flatnonzero(_runs(rng, t, 0.5 * s.glitches * per_frame, (1, 1))):
                direction = rng.standard_normal(3)
                pos[i] += direction / np.linalg.norm(direction) * rng.uniform(*s.glitch_size)
        lost_obj = _runs(rng, t, s.object_dropouts * per_frame, s.object_dropout_frames)
        lost_hand = _runs(rng, t, s.hand_dropouts * per_frame, s.hand_dropout_frames)
        lost_fingers = lost_hand | _runs(
            rng, t, s.finger_dropouts * per_frame, s.finger_dropout_frames
        )
        obj_pos[lost_obj], obj_q[lost_obj] = np.nan, np.nan
        hand_pos[lost_hand], hand_q[lost_hand] = np.nan, np.nan
        fingers[lost_fingers] = np.nan
    out: dict[str, np.ndarray] = {"frame": np.arange(t)}
    for names, block in (
        (HAND_POSITION, hand_pos),
        (HAND_ORIENTATION, hand_q),
        (FINGER_COLUMNS, fingers),
        (OBJECT_POSITION, obj_pos),
        (OBJECT_ORIENTATION, obj_q),
    ):
        out.update({c: block[:, k] for k, c in enumerate(names)})
    out["object"] = np.full(t, traj.object_class)
    out["task"] = np.full(t, traj.task)
    out["primitive"] = np.array(traj.primitive)
    return out


# ---------------------------------------------------------------------------- datasets


def _sequence_rng(seed: int, task: str, rep: int) -> tuple[np.random.Generator, ...]:
    # one stream per (task, repetition): pour_02 is the same whatever else is simulated
    world, sensor = np.random.SeedSequence([seed, TASKS.index(task), rep]).spawn(2)
    return np.random.default_rng(world), np.random.default_rng(sensor)


def _check_run(reps: int, seed: int, tasks: Iterable[str]) -> list[str]:
    if isinstance(reps, bool) or not isinstance(reps, int | np.integer) or reps < 1:
        raise ValueError(f"reps must be a positive integer, got {reps!r}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    tasks = list(tasks)
    for task in tasks:
        _check_task(task)
    return tasks


def simulate_trajectories(
    reps: int = 4, seed: int = 0, tasks: Iterable[str] = TASKS, *, fps: float = DEFAULT_FPS
) -> dict[str, Trajectory]:
    """Simulate ``reps`` repetitions of each task.

    Repetition r of a task uses object ``TASK_OBJECTS[task][r % n_objects]`` and cycles
    through that object's grasps, so that a few repetitions already cover them.

    Parameters
    ----------
    reps : int
    seed : int
        Sequence ``(task, r)`` depends only on ``seed``, the task and r.
    tasks : iterable of str
    fps : float

    Returns
    -------
    dict of str -> Trajectory
        Keyed ``pour_01``, ``pour_02``, ... in task order.
    """
    out = {}
    for task in _check_run(reps, seed, tasks):
        objects = TASK_OBJECTS[task]
        for r in range(reps):
            obj = objects[r % len(objects)]
            grasps = TASK_GRASPS[task][obj]
            grasp = grasps[(r // len(objects)) % len(grasps)]
            world, _ = _sequence_rng(seed, task, r)
            out[f"{task.lower()}_{r + 1:02d}"] = simulate_task(
                task, world, obj, grasp=grasp, fps=fps
            )
    return out


def simulate_dataset(
    out_dir: str | os.PathLike,
    reps: int = 4,
    seed: int = 0,
    tasks: Iterable[str] = TASKS,
    *,
    fps: float = DEFAULT_FPS,
    noise: bool = True,
    sensor: SensorModel | None = None,
    format: str = "csv",
    overwrite: bool = False,
) -> list[Path]:
    """Simulate a labelled dataset folder: one file per sequence plus ``dataset.yaml``.

    Parameters
    ----------
    out_dir : path
        Created if missing.  Existing files of the same names are not replaced unless
        ``overwrite`` (then nothing is written at all).
    reps, seed, tasks, fps
        As :func:`simulate_trajectories`.
    noise : bool
        Apply the sensor model (default) or write the ground truth.
    sensor : SensorModel, optional
    format : {"csv", "npz"}
    overwrite : bool

    Returns
    -------
    list of Path
        The sequence files (``pour_01.csv``, ...), in task order.

    Raises
    ------
    FileExistsError
        If a target file exists and ``overwrite`` is False.
    """
    trajectories = simulate_trajectories(reps, seed, tasks, fps=fps)
    tables = {}
    for name, traj in trajectories.items():
        task, rep = traj.task, int(name.rsplit("_", 1)[1]) - 1
        tables[name] = trajectory_features(
            traj, _sequence_rng(seed, task, rep)[1], noise=noise, sensor=sensor
        )
    metadata = {
        "units": {"position": "metres", "angle": "radians"},
        "description": f"synthetic manipulation sequences from tracking.world "
        f"(seed {seed}, {reps} repetitions per task, noise {'on' if noise else 'off'})",
        "seed": int(seed),
    }
    return write_dataset(
        out_dir, tables, fps=fps, format=format, overwrite=overwrite, metadata=metadata
    )
