"""Whole simulated worlds: what seeds of one world share, drawn from a world seed.

Seeds of one world (:mod:`tracking.world`) differ in the repetitions only: the task
grammars, the hand, the user's conventions and habits, the objects, the layout, the
sensor and the frame rate stay those of the original world.  A model tuned on seed 1
and measured on seed 7 has been tuned on the world it is measured on.  A
:class:`World` is one draw of all of these, from :func:`draw_world` ``(world_id)``;
world 0 is the original world, so its datasets are those of the original simulator,
byte for byte.

What a world draws (world 0's value first, then the range the others draw from)
-------------------------------------------------------------------------------------
- ``grammars``: per task one of a few variants (the original one among them) with
  optional and repeated groups in orders the original grammars forbid, over the same
  19 primitives and 8 tasks (so the paper's spec can be trained on every world):

  - POUR: the original; ``(TILT UNTLT){1,a}`` (pouring in two or three goes);
    ``LIFT (MVTOU){0,1} (TILT UNTLT){1,a}`` (carried to the glass, or not);
  - HNDOVR: the original; ``(LIFT){0,1} MVTOU`` (straight into the carry, or not);
  - TLUSE: the original ``(RAITL LWRTL){2,4}`` or ``{l,h}`` with 1 <= l <= 3,
    l <= h <= l + 3, with or without an optional carry to the nail first;
  - SPRAY: the original; ``TILT PERLTGR UNTLT`` (tilting the bottle before
    spraying); ``LIFT (MVTOU){0,1} PERLTGR``; ``(TILT PERLTGR UNTLT){1,2}``;
  - DSHWSH: the original (APTWH first); ``LIFT (MVTOU){0,1} INVRT``; APPRH instead
    of APTWH (turning the object over only once it is held);
  - DRINK: the original; ``MVTOU (TILT UNTLT){1,a}`` (several sips);
    ``(LIFT){0,1} MVTOU TILT UNTLT``;
  - SHIFT: the original; ``(LIFT PUTBK){1,2}`` (lifted and put down twice);
    ``LIFT (MVTOU){0,1} PUTBK``; ``(LIFT MVTOU PUTBK){1,2}``;
  - SPRINKLE: the original ``INVRT SHAKE INVRT``; ``TILT SHAKE UNTLT`` (tipped, not
    turned over); ``LIFT (MVTOU){0,1} INVRT SHAKE INVRT`` (over the food);

  with ``a`` in 2-3.  Grammars are written in ``dataset.yaml`` as strings:
  ``GRASP`` for the grasp, ``(A B){l,h}`` for a group performed l to h times.
- ``hand``: right; right or left (a left-handed world is the right-handed
  performance mirrored about the person's sagittal plane; the hand parameters then
  follow :mod:`tracking.hand_model`'s left-hand convention, thumb towards -y).
- ``habits`` (:class:`tracking.world.Habits`), directions relative to the
  performer's body as seen from the object: pour tilt ``left``; any of left, right,
  away, towards.  Drink tilt ``towards`` (to the mouth); with probability 1/2
  ``towards``, else the same as or the opposite of the pour.  Handover
  ``across_or_right``; across_or_right, across_or_left, away, left, right.  Shift
  ``away``; any direction.  Rack ``right``; left or right.  Speed 1; 0.6-1.6
  (log-uniform, a factor on every duration).  Duration spread 0.12; 0.05-0.25.
  Amplitude 1; 0.7-1.4.  Tilt scale 1; 0.75-1.25.  Arc scale 1; 0.5-2.
- ``grasp_preference``: world 0 cycles through an object's grasps repetition by
  repetition; other worlds draw each repetition's grasp with Dirichlet(0.7) weights
  over the allowed grasps of every task and object (a user's habit).
- ``object_scale``: 1; per object class 0.8-1.25 (the instance's size; distances of
  the grasp from the object's axis scale with it).
- ``scene``: table offset (0, 0); each of x, y in -0.25-0.25 m.  Heading 0; the
  scene (person, objects, motion) rotated about the vertical by -180-180 degrees
  relative to the table frame (the camera's and chessboard's axes).
- ``sensor`` (:class:`tracking.world.SensorModel`): noise scale 1; 0.5-3
  (log-uniform, on every standard deviation).  Dropout scale 1; 0.25-4
  (log-uniform, on the dropout and glitch rates).  AR(1) correlation 0.6; 0.3-0.9.
  Dropout run lengths are the original's in seconds (3-15 frames at 30 fps for the
  object, ...), in frames at the world's rate.
- ``quaternions``: sign ``continuous`` (sign-continuous, first frame w >= 0);
  continuous, ``positive_w`` (every frame w >= 0, jumps where w crosses 0),
  ``negative_start`` (continuous, first frame w <= 0), ``per_frame`` (a random sign
  in every frame).  Body axes: identity; hand and object each one of the 24
  axis-aligned rotations (``reported = true * axes``, w first: the reported frame's
  axes are the true frame's axes permuted, as another tracker defines its palm or
  object frame).  The columns stay ``*_qw, *_qx, *_qy, *_qz`` (w first) in every world.
- ``fps``: 30; one of 15, 20, 24, 25, 29.97, 30, 48, 50, 60 (written as the
  dataset's ``fps``; durations are drawn in seconds, so sequences have as many more
  frames).
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ._geom import matrix_to_quat, quat_multiply, quat_to_matrix, sign_continuous
from .io import DEFAULT_FPS, write_dataset
from .scene import TASKS, Trajectory
from .world import (
    GRAMMARS,
    GRASP,
    TASK_GRASPS,
    TASK_OBJECTS,
    Grammar,
    Habits,
    Repeat,
    SensorModel,
    _check_run,
    simulate_task,
    trajectory_features,
)

__all__ = [
    "FRAME_RATES",
    "QUATERNION_SIGNS",
    "World",
    "draw_world",
    "grammar_text",
    "axis_rotations",
    "place_in_scene",
    "report_quaternions",
    "simulate_world_trajectories",
    "world_features",
    "simulate_world_dataset",
]

#: frame rates a world draws from (frames per second)
FRAME_RATES = (15.0, 20.0, 24.0, 25.0, 29.97, 30.0, 48.0, 50.0, 60.0)
#: quaternion sign conventions (see the module docstring)
QUATERNION_SIGNS = ("continuous", "positive_w", "negative_start", "per_frame")
#: the original world's repetitions per task, and every other world's default
REPS = {True: 4, False: 8}
#: x of the person's sagittal plane in the original world's table frame (the mouth of
#: DRINK sits there), and the point the scene turns about (the middle of the workspace)
_BODY_X = 0.38
_PIVOT = np.array([0.38, 0.10, 0.0])
_IDENTITY = (1.0, 0.0, 0.0, 0.0)


def axis_rotations() -> np.ndarray:
    """The 24 rotations that permute the coordinate axes (with signs), as quaternions.

    Returns
    -------
    ndarray, shape (24, 4)
        (w, x, y, z), w >= 0, the identity first.
    """
    import itertools

    mats = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            m = np.zeros((3, 3))
            m[range(3), perm] = signs
            if np.linalg.det(m) > 0:
                mats.append(m)
    return matrix_to_quat(np.array(mats))  # itertools' first is the identity


@dataclass(frozen=True)
class World:
    """One simulated world (see the module docstring for each field's range).

    Attributes
    ----------
    id : int
        The world seed; ``draw_world(id)`` returns this world again.
    grammars : dict task -> grammar
        ``tracking.world`` grammars (primitives, ``GRASP``, ``Repeat`` groups).
    hand : {"right", "left"}
    habits : Habits
        Directions for the right-handed performance (mirrored for a left hand).
    grasp_preference : dict task -> dict object -> tuple of float, or None
        Weights over ``TASK_GRASPS[task][object]``; None cycles (world 0).
    object_scale : dict object class -> float
    table_offset : (float, float)
        Metres, added to x and y after the heading.
    heading : float
        Degrees, the scene's rotation about the vertical through the workspace.
    sensor : SensorModel
    noise_scale, dropout_scale : float
        What ``sensor`` was scaled by (recorded for the reader).
    quaternion_sign : str
        One of QUATERNION_SIGNS.
    hand_axes, object_axes : (float, float, float, float)
        Body-axis conventions, quaternions (w, x, y, z): reported = true * axes.
    fps : float
    """

    id: int
    grammars: dict[str, Grammar] = field(default_factory=lambda: dict(GRAMMARS))
    hand: str = "right"
    habits: Habits = field(default_factory=Habits)
    grasp_preference: dict[str, dict[str, tuple[float, ...]]] | None = None
    object_scale: dict[str, float] = field(
        default_factory=lambda: {o: 1.0 for t in TASKS for o in TASK_OBJECTS[t]}
    )
    table_offset: tuple[float, float] = (0.0, 0.0)
    heading: float = 0.0
    sensor: SensorModel = field(default_factory=SensorModel)
    noise_scale: float = 1.0
    dropout_scale: float = 1.0
    quaternion_sign: str = "continuous"
    hand_axes: tuple[float, float, float, float] = _IDENTITY
    object_axes: tuple[float, float, float, float] = _IDENTITY
    fps: float = DEFAULT_FPS

    @property
    def original(self) -> bool:
        """True for the original world (world 0): sequences as tracking.world's."""
        return self.id == 0

    def to_dict(self) -> dict:
        """The world as plain YAML-safe values (``dataset.yaml``'s ``world`` mapping).

        Directions are the ones a reader sees (relative to the body, after the
        mirroring of a left-handed world).
        """
        habits = asdict(self.habits)
        if self.hand == "left":
            habits = {k: _swap_sides(v) if isinstance(v, str) else v for k, v in habits.items()}
        sensor = {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self.sensor).items()}
        return {
            "id": int(self.id),
            "fps": float(self.fps),
            "hand": self.hand,
            "grammars": {t: grammar_text(g) for t, g in self.grammars.items()},
            "habits": habits,
            "grasp_preference": None
            if self.grasp_preference is None
            else {
                t: {
                    o: dict(zip(TASK_GRASPS[t][o], map(float, w), strict=True))
                    for o, w in by_obj.items()
                }
                for t, by_obj in self.grasp_preference.items()
            },
            "object_scale": {k: float(v) for k, v in self.object_scale.items()},
            "scene": {
                "table_offset": [float(v) for v in self.table_offset],
                "heading_degrees": float(self.heading),
            },
            "sensor": {
                "noise_scale": float(self.noise_scale),
                "dropout_scale": float(self.dropout_scale),
                **sensor,
            },
            "quaternions": {
                "sign": self.quaternion_sign,
                "hand_axes": [float(v) for v in self.hand_axes],
                "object_axes": [float(v) for v in self.object_axes],
            },
        }


def grammar_text(grammar: Grammar) -> str:
    """A grammar as one line: ``APPRH GRASP LIFT (TILT UNTLT){1,3} PUTBK ...``."""
    parts = []
    for step in grammar:
        if isinstance(step, Repeat):
            parts.append(f"({' '.join(step.primitives)}){{{step.low},{step.high}}}")
        else:
            parts.append(step)
    return " ".join(parts)


def _swap_sides(name: str) -> str:
    return name.replace("left", "\0").replace("right", "left").replace("\0", "right")


# ------------------------------------------------------------------------ drawing


def _grammar_variants(task: str, rng: np.random.Generator) -> list[Grammar]:
    """The variants a world chooses the grammar of ``task`` from (the original first)."""
    a = int(rng.integers(2, 4))  # at most this many goes of a repeated group
    head = ("APPRH", GRASP)
    tail = ("PUTBK", "RELSE", "RETRT")
    tilt = Repeat(("TILT", "UNTLT"), 1, a)
    carry = Repeat(("MVTOU",), 0, 1)  # optional
    lift = Repeat(("LIFT",), 0, 1)
    if task == "POUR":
        return [GRAMMARS[task], (*head, "LIFT", tilt, *tail), (*head, "LIFT", carry, tilt, *tail)]
    if task == "HNDOVR":
        return [GRAMMARS[task], (*head, lift, "MVTOU", "RELSE", "RETRT")]
    if task == "TLUSE":
        low = int(rng.integers(1, 4))
        strokes = Repeat(("RAITL", "LWRTL"), low, low + int(rng.integers(0, 4)))
        return [
            GRAMMARS[task],
            (*head, "LIFT", strokes, *tail),
            (*head, "LIFT", carry, strokes, *tail),
        ]
    if task == "SPRAY":
        return [
            GRAMMARS[task],
            (*head, "LIFT", "TILT", "PERLTGR", "UNTLT", *tail),
            (*head, "LIFT", carry, "PERLTGR", *tail),
            (*head, "LIFT", Repeat(("TILT", "PERLTGR", "UNTLT"), 1, 2), *tail),
        ]
    if task == "DSHWSH":
        return [
            GRAMMARS[task],
            ("APTWH", GRASP, "LIFT", carry, "INVRT", *tail),
            (*head, "LIFT", "INVRT", *tail),
        ]
    if task == "DRINK":
        return [
            GRAMMARS[task],
            (*head, "LIFT", "MVTOU", tilt, *tail),
            (*head, lift, "MVTOU", "TILT", "UNTLT", *tail),
        ]
    if task == "SHIFT":
        return [
            GRAMMARS[task],
            (*head, Repeat(("LIFT", "PUTBK"), 1, 2), "RELSE", "RETRT"),
            (*head, "LIFT", carry, *tail),
            (*head, Repeat(("LIFT", "MVTOU", "PUTBK"), 1, 2), "RELSE", "RETRT"),
        ]
    if task == "SPRINKLE":
        return [
            GRAMMARS[task],
            (*head, "LIFT", "TILT", "SHAKE", "UNTLT", *tail),
            (*head, "LIFT", carry, "INVRT", "SHAKE", "INVRT", *tail),
        ]
    raise ValueError(f"task: unknown task {task!r}")


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def _r(x: float, digits: int = 4) -> float:
    # drawn values are rounded so that dataset.yaml records them exactly
    return float(round(float(x), digits))


_OPPOSITE = {"left": "right", "right": "left", "away": "towards", "towards": "away"}
_DIRECTIONS = ("left", "right", "away", "towards")


def draw_world(world_id: int) -> World:
    """The world of seed ``world_id`` (0: the original world).

    Parameters
    ----------
    world_id : int
        Non-negative.  The same id always gives the same world.

    Returns
    -------
    World

    Raises
    ------
    ValueError
        If ``world_id`` is not a non-negative integer.
    """
    if isinstance(world_id, bool) or not isinstance(world_id, int | np.integer) or world_id < 0:
        raise ValueError(f"world must be a non-negative integer, got {world_id!r}")
    world_id = int(world_id)
    if world_id == 0:
        return World(0)
    # a stream of its own ("world" in ASCII): no world shares draws with a seed's
    rng = np.random.default_rng(np.random.SeedSequence([world_id, 0x776F726C64]))
    grammars = {}
    for task in TASKS:
        variants = _grammar_variants(task, rng)
        grammars[task] = variants[int(rng.integers(len(variants)))]
    hand = "left" if rng.random() < 0.5 else "right"
    pour = _DIRECTIONS[int(rng.integers(4))]
    drink = ["towards", "towards", pour, _OPPOSITE[pour]][int(rng.integers(4))]
    handover = ("across_or_right", "across_or_left", "away", "left", "right")[int(rng.integers(5))]
    shift = _DIRECTIONS[int(rng.integers(4))]
    rack = ("left", "right")[int(rng.integers(2))]
    actual = {"pour_tilt": pour, "drink_tilt": drink, "shift": shift, "rack": rack}
    actual["handover"] = handover
    if hand == "left":  # drawn as the reader sees them; the simulator performs mirrored
        actual = {k: _swap_sides(v) for k, v in actual.items()}
    habits = Habits(
        speed=_r(_log_uniform(rng, 0.6, 1.6)),
        duration_spread=_r(rng.uniform(0.05, 0.25)),
        amplitude=_r(rng.uniform(0.7, 1.4)),
        tilt_scale=_r(rng.uniform(0.75, 1.25)),
        arc_scale=_r(_log_uniform(rng, 0.5, 2.0)),
        **actual,
    )
    preference = {
        t: {
            o: tuple(_r(w) for w in _normalised(rng.dirichlet(np.full(len(g), 0.7))))
            for o, g in TASK_GRASPS[t].items()
        }
        for t in TASKS
    }
    scales = {o: _r(rng.uniform(0.8, 1.25)) for o in World(0).object_scale}
    offset = (_r(rng.uniform(-0.25, 0.25)), _r(rng.uniform(-0.25, 0.25)))
    heading = _r(rng.uniform(-180.0, 180.0), 2)
    fps = float(FRAME_RATES[int(rng.integers(len(FRAME_RATES)))])
    noise, dropout = _r(_log_uniform(rng, 0.5, 3.0)), _r(_log_uniform(rng, 0.25, 4.0))
    sensor = _scaled_sensor(noise, dropout, _r(rng.uniform(0.3, 0.9)), fps)
    axes = axis_rotations()
    sign = QUATERNION_SIGNS[int(rng.integers(len(QUATERNION_SIGNS)))]
    hand_axes = tuple(float(v) for v in axes[int(rng.integers(24))])
    object_axes = tuple(float(v) for v in axes[int(rng.integers(24))])
    return World(
        id=world_id,
        grammars=grammars,
        hand=hand,
        habits=habits,
        grasp_preference=preference,
        object_scale=scales,
        table_offset=offset,
        heading=heading,
        sensor=sensor,
        noise_scale=noise,
        dropout_scale=dropout,
        quaternion_sign=sign,
        hand_axes=hand_axes,
        object_axes=object_axes,
        fps=fps,
    )


def _normalised(w: np.ndarray) -> np.ndarray:
    # Dirichlet draws can underflow to exact zeros; keep every grasp possible
    w = np.maximum(w, 1e-3)
    return w / w.sum()


def _scaled_sensor(noise: float, dropout: float, correlation: float, fps: float) -> SensorModel:
    """The original sensor with noise and dropout rates scaled, run lengths in frames
    at ``fps`` (the original's are frames at 30 fps)."""
    s = SensorModel()

    def frames(lo_hi: tuple[int, int]) -> tuple[int, int]:
        lo, hi = (max(1, round(n * fps / DEFAULT_FPS)) for n in lo_hi)
        return int(lo), int(max(lo, hi))

    return SensorModel(
        hand_position=_r(s.hand_position * noise, 6),
        object_position=_r(s.object_position * noise, 6),
        hand_orientation=_r(s.hand_orientation * noise, 6),
        object_orientation=_r(s.object_orientation * noise, 6),
        fingers=_r(s.fingers * noise, 6),
        correlation=correlation,
        object_dropouts=_r(s.object_dropouts * dropout, 6),
        object_dropout_frames=frames(s.object_dropout_frames),
        finger_dropouts=_r(s.finger_dropouts * dropout, 6),
        finger_dropout_frames=frames(s.finger_dropout_frames),
        hand_dropouts=_r(s.hand_dropouts * dropout, 6),
        hand_dropout_frames=frames(s.hand_dropout_frames),
        glitches=_r(s.glitches * dropout, 6),
        glitch_size=s.glitch_size,
    )


# ------------------------------------------------------------- scene and sensor


def _heading_matrix(degrees: float) -> np.ndarray:
    c, s = np.cos(np.radians(degrees)), np.sin(np.radians(degrees))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def place_in_scene(traj: Trajectory, world: World) -> Trajectory:
    """Mirror a right-handed performance for a left-handed world, turn it by the
    world's heading and shift it by the table offset (a rigid motion of the whole
    scene, plus the mirror).

    A position p becomes ``H (M p - c) + c + offset`` (M the mirror x -> 2 b - x about
    the person's sagittal plane x = b, H the heading rotation about the vertical
    through c); an orientation R becomes ``H M R N`` (N = diag(1, -1, 1): mirrored
    frames keep x and z and flip y, so they stay right-handed and a mirrored right
    palm is a left palm of :mod:`tracking.hand_model`; the built-in objects are
    symmetric in their y, so a mirrored object is the same object).

    Parameters
    ----------
    traj : Trajectory
    world : World

    Returns
    -------
    Trajectory
        A new trajectory (``meta['hand']`` set), quaternions sign-continuous with the
        first frame's w >= 0; ``traj`` itself when the world changes nothing.
    """
    left = world.hand == "left"
    if not left and world.heading == 0.0 and world.table_offset == (0.0, 0.0):
        return traj
    mirror = np.diag([-1.0, 1.0, 1.0]) if left else np.eye(3)
    flip = np.diag([1.0, -1.0, 1.0]) if left else np.eye(3)
    turn = _heading_matrix(world.heading)
    offset = np.array([*world.table_offset, 0.0])

    def position(p: np.ndarray) -> np.ndarray:
        m = p.copy()
        if left:
            m[:, 0] = 2.0 * _BODY_X - m[:, 0]
        return (m - _PIVOT) @ turn.T + _PIVOT + offset

    def orientation(q: np.ndarray) -> np.ndarray:
        r = turn @ mirror @ quat_to_matrix(q) @ flip
        out = sign_continuous(matrix_to_quat(r))
        return out * (np.sign(out[0, 0]) or 1.0)

    hand = traj.hand.copy()
    hand[:, :3], hand[:, 3:7] = position(traj.hand[:, :3]), orientation(traj.hand[:, 3:7])
    pose = np.concatenate(
        [position(traj.object_pose[:, :3]), orientation(traj.object_pose[:, 3:])], 1
    )
    meta = {**traj.meta, "hand": world.hand}
    return Trajectory(
        hand, pose, traj.object_class, traj.task, list(traj.primitive), traj.fps, meta
    )


def report_quaternions(
    table: dict[str, np.ndarray], world: World, rng: np.random.Generator
) -> dict[str, np.ndarray]:
    """The world's quaternion conventions applied to a feature table.

    Each quaternion q (w first, as the columns stay) becomes ``q * axes`` (the
    world's body-axis convention), then gets the world's sign convention.  NaN rows
    stay NaN.

    Parameters
    ----------
    table : dict of str -> ndarray
        A :func:`tracking.world.trajectory_features` table.
    world : World
    rng : numpy Generator
        Used by the ``per_frame`` sign convention only.

    Returns
    -------
    dict
        A new table (``table`` itself for the original conventions).
    """
    if (
        world.quaternion_sign == "continuous"
        and world.hand_axes == _IDENTITY
        and world.object_axes == _IDENTITY
    ):
        return table
    out = dict(table)
    for prefix, axes in (("hand", world.hand_axes), ("object", world.object_axes)):
        cols = [f"{prefix}_q{c}" for c in "wxyz"]
        q = quat_multiply(np.stack([table[c] for c in cols], 1), np.asarray(axes, float))
        valid = np.all(np.isfinite(q), axis=1)
        if world.quaternion_sign == "positive_w":
            q = q * np.where(q[:, :1] < 0, -1.0, 1.0)
        elif world.quaternion_sign == "per_frame":
            q = q * rng.choice([-1.0, 1.0], size=(len(q), 1))
        else:  # sign-continuous, first valid frame in the stated hemisphere
            q = sign_continuous(q)
            if valid.any():
                first = q[np.flatnonzero(valid)[0], 0]
                want = -1.0 if world.quaternion_sign == "negative_start" else 1.0
                q = q * (want if first * want < 0 else 1.0)
        for k, c in enumerate(cols):
            out[c] = q[:, k]
    return out


# --------------------------------------------------------------------- simulation


def _sequence_streams(seed: int, world: World, task: str, rep: int):
    """(performance, sensor, choices) generators of sequence ``(task, rep)``.

    World 0's first two are tracking.world's (SeedSequence children do not depend on
    how many are spawned), so its sequences are the original ones.
    """
    key = [seed, TASKS.index(task), rep] + ([] if world.original else [world.id])
    return tuple(np.random.default_rng(s) for s in np.random.SeedSequence(key).spawn(3))


def _choose(world: World, task: str, rep: int, rng: np.random.Generator) -> tuple[str, str]:
    """Object and grasp of repetition ``rep``: objects cycle (so a few repetitions
    cover them); grasps cycle in world 0, follow the world's preference elsewhere."""
    objects = TASK_OBJECTS[task]
    obj = objects[rep % len(objects)]
    grasps = TASK_GRASPS[task][obj]
    if world.grasp_preference is None:
        return obj, grasps[(rep // len(objects)) % len(grasps)]
    w = np.asarray(world.grasp_preference[task][obj], float)
    return obj, grasps[int(rng.choice(len(grasps), p=w / w.sum()))]


def simulate_world_trajectories(
    world: World, reps: int | None = None, seed: int = 0, tasks: Iterable[str] = TASKS
) -> dict[str, Trajectory]:
    """Simulate ``reps`` repetitions of each task in ``world`` (the ground truth).

    Parameters
    ----------
    world : World
    reps : int, optional
        Default 4 in world 0, 8 in the others.
    seed : int
        Sequence ``(task, r)`` depends only on the world, ``seed``, the task and r.
    tasks : iterable of str

    Returns
    -------
    dict of str -> Trajectory
        Keyed ``pour_01``, ... in task order, in the world's scene (mirrored, turned,
        shifted), at the world's fps.
    """
    reps = REPS[world.original] if reps is None else reps
    out = {}
    for task in _check_run(reps, seed, tasks):
        for r in range(reps):
            perform, _, choose = _sequence_streams(seed, world, task, r)
            obj, grasp = _choose(world, task, r, choose)
            traj = simulate_task(
                task,
                perform,
                obj,
                grasp=grasp,
                fps=world.fps,
                habits=world.habits,
                grammar=world.grammars[task],
                object_scale=world.object_scale[obj],
            )
            traj.meta["object_scale"] = world.object_scale[obj]
            out[f"{task.lower()}_{r + 1:02d}"] = place_in_scene(traj, world)
    return out


def world_features(
    traj: Trajectory,
    world: World,
    rng: np.random.Generator | int | None = None,
    *,
    noise: bool = True,
) -> dict[str, np.ndarray]:
    """The feature table of a world's trajectory: its sensor, then its quaternion
    conventions (both are what a tracker in that world reports).

    Parameters
    ----------
    traj : Trajectory
        From :func:`simulate_world_trajectories`.
    world : World
    rng : numpy Generator, int seed or None
    noise : bool
        Apply the world's sensor model; the quaternion conventions apply either way.

    Returns
    -------
    dict of str -> ndarray
        As :func:`tracking.world.trajectory_features`.
    """
    rng = np.random.default_rng(rng)
    table = trajectory_features(traj, rng, noise=noise, sensor=world.sensor)
    return report_quaternions(table, world, rng)


def simulate_world_dataset(
    out_dir: str | os.PathLike,
    world: World | int,
    reps: int | None = None,
    seed: int = 0,
    tasks: Iterable[str] = TASKS,
    *,
    noise: bool = True,
    format: str = "csv",
    overwrite: bool = False,
) -> list[Path]:
    """Write world ``world``'s dataset: one file per sequence plus ``dataset.yaml``
    with the world's fps and its ``world`` mapping (:meth:`World.to_dict`).

    Parameters
    ----------
    out_dir : path
    world : World or int
        A world, or its id for :func:`draw_world`.
    reps : int, optional
        Default 4 in world 0, 8 in the others (train on 1-4, test on 5-8).
    seed, tasks, noise, format, overwrite
        As :func:`tracking.world.simulate_dataset` (world 0's sequence files are
        byte-identical to it).

    Returns
    -------
    list of Path
    """
    world = draw_world(world) if not isinstance(world, World) else world
    reps = REPS[world.original] if reps is None else reps
    trajectories = simulate_world_trajectories(world, reps, seed, tasks)
    tables = {}
    for name, traj in trajectories.items():
        rep = int(name.rsplit("_", 1)[1]) - 1
        sensor_rng = _sequence_streams(seed, world, traj.task, rep)[1]
        tables[name] = world_features(traj, world, sensor_rng, noise=noise)
    metadata = {
        "units": {"position": "metres", "angle": "radians"},
        "description": f"synthetic manipulation sequences from tracking.worlds (world "
        f"{world.id}, seed {seed}, {reps} repetitions per task, noise {'on' if noise else 'off'})",
        "seed": int(seed),
        "world": world.to_dict(),
    }
    return write_dataset(
        out_dir, tables, fps=world.fps, format=format, overwrite=overwrite, metadata=metadata
    )
