"""Shared vocabulary of the manipulation world: labels, feature columns, the hand's
parameter layout and the six objects' geometry.

Everything in :mod:`tracking` (simulator, renderer, trackers, readers) speaks these
names; they are the columns and label sets of DATA_FORMAT.md.  Nothing here imports
from :mod:`dbn` or :mod:`models`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "OBJECT_CLASSES",
    "TASKS",
    "PRIMITIVES",
    "TASK_INDEPENDENT",
    "FINGERS",
    "REPORTED_FINGERS",
    "JOINTS",
    "HAND_POSITION",
    "HAND_ORIENTATION",
    "FINGER_COLUMNS",
    "OBJECT_POSITION",
    "OBJECT_ORIENTATION",
    "FEATURE_COLUMNS",
    "LABEL_COLUMNS",
    "HAND_PARAMETERS",
    "Part",
    "ObjectModel",
    "OBJECTS",
    "Trajectory",
]

OBJECT_CLASSES = ("MUG", "BOTTLE", "HAMMER", "SPRAY_BOTTLE", "SALT_SHAKER", "BOX")
TASKS = ("POUR", "HNDOVR", "TLUSE", "SPRAY", "DSHWSH", "DRINK", "SHIFT", "SPRINKLE")
PRIMITIVES = (
    "APPRH",
    "APTWH",
    "RETRT",
    "PUTBK",
    "GRTOP",
    "GRHDL",
    "GRMID",
    "GRTUE",
    "LIFT",
    "TILT",
    "UNTLT",
    "LWRTL",
    "RAITL",
    "MVTOU",
    "RELSE",
    "GRBOT",
    "INVRT",
    "PERLTGR",
    "SHAKE",
)
#: primitives that belong to no task: the top level of the hierarchy shows them too
TASK_INDEPENDENT = ("APPRH", "RETRT")

#: FORTH's finger order in its 27-parameter hand
FINGERS = ("pinky", "thumb", "ring", "index", "middle")
#: the fingers the features report (Table I of the paper)
REPORTED_FINGERS = ("index", "middle", "ring")
#: per finger: knuckle pitch, knuckle yaw, first-joint pitch, second-joint pitch
JOINTS = ("mcp_pitch", "mcp_yaw", "pip_pitch", "dip_pitch")

HAND_POSITION = ("hand_x", "hand_y", "hand_z")
HAND_ORIENTATION = ("hand_qw", "hand_qx", "hand_qy", "hand_qz")
FINGER_COLUMNS = tuple(f"{f}_{j}" for f in REPORTED_FINGERS for j in JOINTS)
OBJECT_POSITION = ("object_x", "object_y", "object_z")
OBJECT_ORIENTATION = ("object_qw", "object_qx", "object_qy", "object_qz")
#: the float feature columns of DATA_FORMAT.md, in a fixed order
FEATURE_COLUMNS = (
    HAND_POSITION + HAND_ORIENTATION + FINGER_COLUMNS + OBJECT_POSITION + OBJECT_ORIENTATION
)
LABEL_COLUMNS = ("object", "task", "primitive")

#: The hand's 27 parameters (FORTH layout): palm position (table frame, metres), palm
#: quaternion (w, x, y, z), then per finger of FINGERS the four JOINTS angles in radians
#: with DATA_FORMAT's convention (0 = straight, pitch > 0 flexes towards the palm, yaw > 0
#: spreads towards the thumb).  FORTH itself stores yaw with 1.57 = straight.
HAND_PARAMETERS = (
    "palm_x",
    "palm_y",
    "palm_z",
    "palm_qw",
    "palm_qx",
    "palm_qy",
    "palm_qz",
) + tuple(f"{f}_{j}" for f in FINGERS for j in JOINTS)


@dataclass(frozen=True)
class Part:
    """One solid of an object model, in the object frame (metres).

    kind : ``cylinder`` (axis along the part's local z, ``size`` = (radius, height)),
    ``box`` (``size`` = (x, y, z) full extents) or ``torus`` (a handle: ``size`` =
    (major radius, minor radius), axis along local y).
    """

    kind: str
    size: tuple[float, ...]
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: rotation of the part in the object frame, quaternion (w, x, y, z)
    rotation: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class ObjectModel:
    """A built-in object: parts in its frame (origin at the object's centre, z up when
    standing on the table), its resting height of the centre above the table, and the
    symmetry axis (local z) if the object is rotationally symmetric without its details.
    """

    name: str
    parts: tuple[Part, ...]
    rest_height: float
    symmetric: bool = False


OBJECTS: dict[str, ObjectModel] = {
    "MUG": ObjectModel(
        "MUG",
        (Part("cylinder", (0.040, 0.100)), Part("torus", (0.028, 0.007), (0.055, 0.0, 0.0))),
        0.050,
    ),
    "BOTTLE": ObjectModel(
        "BOTTLE",
        (
            Part("cylinder", (0.035, 0.180), (0.0, 0.0, -0.025)),
            Part("cylinder", (0.014, 0.070), (0.0, 0.0, 0.100)),
        ),
        0.115,
        symmetric=True,
    ),
    "HAMMER": ObjectModel(
        "HAMMER",
        (
            Part("cylinder", (0.014, 0.280), (0.0, 0.0, 0.0), (0.7071068, 0.0, 0.7071068, 0.0)),
            Part("box", (0.030, 0.110, 0.030), (0.150, 0.0, 0.0)),
        ),
        0.015,
    ),
    "SPRAY_BOTTLE": ObjectModel(
        "SPRAY_BOTTLE",
        (
            Part("cylinder", (0.040, 0.170), (0.0, 0.0, -0.030)),
            Part("box", (0.070, 0.030, 0.060), (0.020, 0.0, 0.085)),
        ),
        0.115,
    ),
    "SALT_SHAKER": ObjectModel(
        "SALT_SHAKER",
        (Part("cylinder", (0.022, 0.090)),),
        0.045,
        symmetric=True,
    ),
    "BOX": ObjectModel("BOX", (Part("box", (0.150, 0.100, 0.080)),), 0.040),
}


@dataclass
class Trajectory:
    """Ground truth of one performed task, frame by frame (what the simulator produces
    and the renderer draws).

    Attributes
    ----------
    hand : ndarray, shape (T, 27)
        Hand parameters in the HAND_PARAMETERS layout.
    object_pose : ndarray, shape (T, 7)
        Object centre position (table frame, metres) and orientation quaternion (w, x, y, z).
    object_class : str
        One of OBJECT_CLASSES.
    task : str
        One of TASKS.
    primitive : list of str, length T
        The primitive label of each frame (PRIMITIVES).
    fps : float
    """

    hand: np.ndarray
    object_pose: np.ndarray
    object_class: str
    task: str
    primitive: list[str]
    fps: float = 30.0
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.hand)
