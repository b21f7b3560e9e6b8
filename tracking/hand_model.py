"""A kinematic hand in FORTH's 27-parameter layout, made of spheres and cylinders.

Parameters follow :data:`tracking.scene.HAND_PARAMETERS`: palm centre position (table
frame, metres), palm quaternion (w, x, y, z), then per finger of
:data:`~tracking.scene.FINGERS` (pinky, thumb, ring, index, middle) the angles
``mcp_pitch, mcp_yaw, pip_pitch, dip_pitch`` in radians with DATA_FORMAT's convention
(0 = straight, pitch > 0 flexes towards the palm, yaw > 0 spreads towards the thumb).

The palm frame (what the palm quaternion rotates): origin at the palm centre, **x from
the wrist towards the fingers**, **y towards the thumb** (for a right hand), **z out of
the back of the hand** (the palm faces -z).  The identity quaternion is therefore a
hand lying flat, palm down, fingers along the table's +x.  A left hand is the mirror
image in the palm frame (its thumb is towards -y); the parameters mean the same.

Finger chains: a finger's local x points along the finger; ``mcp_yaw`` turns about
its local z (towards +y = the thumb side), each pitch about the current local y
(``rot_y(a) @ x`` tips x towards -z, the palm side).

Geometry is in metres for a medium adult hand (palm 9 cm long, 8 cm wide, middle
finger 9.2 cm).  :class:`HandGeometry` scales it uniformly.  The same geometry on
both sides flatters a tracker (TRACKING.md): the renderer draws this model's
kinematics as boxes and capsules only for the older tests (which fit it ~6 % off in
size); the benchmark's recordings (:mod:`tracking.testbed`) draw
:class:`tracking.drawn_hand.DrawnHand`, a hand of other proportions and surface
that shares nothing with this module but the parameters' meaning.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._geom import quat_to_matrix, rot_y, rot_z
from .scene import FINGERS, HAND_PARAMETERS, REPORTED_FINGERS

__all__ = [
    "HandGeometry",
    "N_FOREARM",
    "N_PALM_SPHERES",
    "LOWER",
    "UPPER",
    "N_PARAMS",
    "finger_slice",
    "clamp_params",
    "rest_pose",
    "joint_error",
    "REPORTED_COLUMNS",
]

N_PARAMS = len(HAND_PARAMETERS)  # 27

# per finger (FINGERS order): MCP position in the palm frame, rest rotation (yaw about z)
_BASE = np.array(
    [
        [0.036, -0.030, 0.000],  # pinky
        [-0.012, 0.026, -0.008],  # thumb (carpometacarpal region)
        [0.043, -0.012, 0.000],  # ring
        [0.045, 0.026, 0.000],  # index
        [0.047, 0.007, 0.000],  # middle
    ]
)
_BASE_YAW = np.array([-0.14, 0.0, -0.05, 0.06, 0.0])
# phalanx lengths: proximal, middle, distal (MCP->PIP, PIP->DIP, DIP->tip centre)
_LENGTHS = np.array(
    [
        [0.030, 0.020, 0.016],
        [0.040, 0.032, 0.024],
        [0.040, 0.026, 0.018],
        [0.040, 0.024, 0.017],
        [0.044, 0.028, 0.018],
    ]
)
# radii at MCP, PIP, DIP, tip
_RADII = np.array(
    [
        [0.0080, 0.0072, 0.0065, 0.0058],
        [0.0115, 0.0100, 0.0090, 0.0080],
        [0.0088, 0.0080, 0.0072, 0.0064],
        [0.0092, 0.0082, 0.0074, 0.0066],
        [0.0094, 0.0085, 0.0076, 0.0068],
    ]
)


def _thumb_frame() -> np.ndarray:
    """Rest frame of the thumb: along (+x, +y, -z), flexing across the palm."""
    x = np.array([0.55, 0.75, -0.35])
    x /= np.linalg.norm(x)
    flex = np.array([0.25, -0.6, -0.75])  # where positive pitch moves the thumb
    z = -(flex - flex.dot(x) * x)
    z /= np.linalg.norm(z)
    return np.stack([x, np.cross(z, x), z], axis=1)


_BASE_R = rot_z(_BASE_YAW)
_BASE_R[1] = _thumb_frame()

# palm solid of the drawn hand: box centre and full extents (palm frame)
_PALM_BOX = (np.array([0.000, 0.000, 0.000]), np.array([0.094, 0.078, 0.024]))
# palm spheres of the fitted hand: a 4 x 4 grid
_PALM_SPHERES = np.array(
    [[x, y, 0.0] for x in (-0.034, -0.014, 0.006, 0.026) for y in (-0.026, -0.009, 0.009, 0.026)]
)
_PALM_RADIUS = 0.0125
#: the palm's spheres come first in :meth:`HandGeometry.spheres`
N_PALM_SPHERES = len(_PALM_SPHERES)
#: forearm spheres (with ``HandGeometry(forearm=True)``): from just behind the wrist
#: back along the palm's -x, thickening a little
N_FOREARM = 6
_FOREARM_SPHERES = np.array([[-0.07 - 0.035 * k, 0.0, 0.0] for k in range(N_FOREARM)])
_FOREARM_RADII = np.linspace(0.024, 0.030, N_FOREARM)

#: Joint limits (27,), radians for angles; positions and quaternion unbounded.
LOWER = np.full(N_PARAMS, -np.inf)
UPPER = np.full(N_PARAMS, np.inf)
for _f in range(5):
    _s = 7 + 4 * _f
    LOWER[_s : _s + 4] = (-0.25, -0.5, 0.0, 0.0)
    UPPER[_s : _s + 4] = (1.6, 0.5, 1.75, 1.4)
LOWER[7 + 4 * 1 + 1], UPPER[7 + 4 * 1 + 1] = -0.6, 0.9  # the thumb's yaw is wider


def finger_slice(finger: str) -> slice:
    """Columns of ``finger``'s four angles in the 27-vector."""
    f = FINGERS.index(finger)
    return slice(7 + 4 * f, 11 + 4 * f)


def clamp_params(params: np.ndarray) -> np.ndarray:
    """Clip angles to the joint limits and renormalise the quaternion; shape (..., 27)."""
    p = np.clip(params, LOWER, UPPER)
    q = p[..., 3:7]
    p[..., 3:7] = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return p


def rest_pose(position=(0.0, 0.0, 0.1), quaternion=(1.0, 0.0, 0.0, 0.0)) -> np.ndarray:
    """A relaxed open hand at ``position`` (27,): fingers slightly flexed."""
    p = np.zeros(N_PARAMS)
    p[:3], p[3:7] = position, quaternion
    for f in range(5):
        p[7 + 4 * f : 11 + 4 * f] = (0.15, 0.0, 0.2, 0.1)
    return p


@dataclass(frozen=True)
class HandGeometry:
    """The hand's size and side; forward kinematics vectorised over hypotheses.

    Attributes
    ----------
    scale : float
        Uniform size factor (1 = the medium hand of this module).
    side : {"right", "left"}
    fingers_per_segment : int
        Spheres interpolated between consecutive joints in :meth:`spheres`.
    forearm : bool
        Append :data:`N_FOREARM` spheres for the forearm behind the wrist (along the
        palm's -x) to :meth:`spheres`: a tracker that sees the forearm's skin needs
        them to explain it, or it slides the palm onto the forearm.
    """

    scale: float = 1.0
    side: str = "right"
    fingers_per_segment: int = 2
    forearm: bool = False

    def __post_init__(self):
        if self.side not in ("right", "left"):
            raise ValueError(f"hand side must be 'right' or 'left', got {self.side!r}")

    # ---------------------------------------------------------------- kinematics
    def _local_joints(self, params: np.ndarray) -> np.ndarray:
        """Joint positions in the palm frame, shape (N, 5, 4, 3): MCP, PIP, DIP, tip."""
        n = params.shape[0]
        ang = params[:, 7:].reshape(n, 5, 4)
        R = _BASE_R @ rot_z(ang[..., 1]) @ rot_y(ang[..., 0])  # (N, 5, 3, 3)
        L = _LENGTHS * self.scale
        out = np.empty((n, 5, 4, 3))
        out[:, :, 0] = _BASE * self.scale
        out[:, :, 1] = out[:, :, 0] + R[..., :, 0] * L[:, 0, None]
        R = R @ rot_y(ang[..., 2])
        out[:, :, 2] = out[:, :, 1] + R[..., :, 0] * L[:, 1, None]
        R = R @ rot_y(ang[..., 3])
        out[:, :, 3] = out[:, :, 2] + R[..., :, 0] * L[:, 2, None]
        return out

    def _to_world(self, params: np.ndarray, local: np.ndarray) -> np.ndarray:
        """Palm-frame points (N, ..., 3) to the table frame."""
        if self.side == "left":
            local = local * np.array([1.0, -1.0, 1.0])
        R = quat_to_matrix(params[:, 3:7])  # (N, 3, 3)
        flat = local.reshape(len(params), -1, 3)
        world = np.einsum("nij,nkj->nki", R, flat) + params[:, None, :3]
        return world.reshape(local.shape)

    def joints(self, params: np.ndarray) -> np.ndarray:
        """Joint positions in the table frame.

        Parameters
        ----------
        params : ndarray, shape (N, 27) or (27,)

        Returns
        -------
        ndarray, shape (N, 5, 4, 3) (or (5, 4, 3))
            Per finger (FINGERS order): MCP, PIP, DIP and fingertip centre.
        """
        p = np.atleast_2d(params)
        out = self._to_world(p, self._local_joints(p))
        return out if np.ndim(params) == 2 else out[0]

    def sphere_radii(self) -> np.ndarray:
        """Radii of the spheres of :meth:`spheres`, shape (S,)."""
        k = self.fingers_per_segment
        alpha = np.arange(1, k + 1) / (k + 1)
        per_finger = [_RADII[:, :1]]
        for s in range(3):
            a, b = _RADII[:, s : s + 1], _RADII[:, s + 1 : s + 2]
            per_finger += [a + (b - a) * alpha, b]
        fingers = np.concatenate(per_finger, axis=1).ravel()
        palm = np.full(len(_PALM_SPHERES), _PALM_RADIUS)
        parts = [palm, fingers] + ([_FOREARM_RADII] if self.forearm else [])
        return np.concatenate(parts) * self.scale

    def spheres(self, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The sphere model (the one the tracker fits).

        Parameters
        ----------
        params : ndarray, shape (N, 27)

        Returns
        -------
        centres : ndarray, shape (N, S, 3)
            Table frame; the palm's 16 spheres first, then 3 * (k + 1) + 1 per finger,
        then (with ``forearm``) the forearm's N_FOREARM.
        radii : ndarray, shape (S,)
        """
        p = np.atleast_2d(params)
        j = self._local_joints(p)  # (N, 5, 4, 3)
        k = self.fingers_per_segment
        alpha = (np.arange(1, k + 1) / (k + 1))[:, None]
        parts = [j[:, :, :1]]
        for s in range(3):
            a, b = j[:, :, s : s + 1], j[:, :, s + 1 : s + 2]
            parts += [a + (b - a) * alpha, b]
        fingers = np.concatenate(parts, axis=2).reshape(len(p), -1, 3)
        palm = np.broadcast_to(_PALM_SPHERES * self.scale, (len(p),) + _PALM_SPHERES.shape)
        parts = [palm, fingers]
        if self.forearm:
            arm = _FOREARM_SPHERES * self.scale
            parts.append(np.broadcast_to(arm, (len(p),) + arm.shape))
        local = np.concatenate(parts, axis=1)
        return self._to_world(p, local), self.sphere_radii()

    def primitives(self, params: np.ndarray) -> dict:
        """The drawn hand of one parameter vector: joint spheres, phalanx cylinders and
        a palm box, all in the table frame.

        Parameters
        ----------
        params : ndarray, shape (27,)

        Returns
        -------
        dict
            ``spheres``: list of (centre (3,), radius); ``cylinders``: list of
            (end a (3,), end b (3,), radius); ``boxes``: list of (centre (3,),
            rotation (3, 3), full extents (3,)); ``palm_rotation`` (3, 3).
        """
        p = np.atleast_2d(params)
        j = self.joints(p)[0]
        R = quat_to_matrix(p[0, 3:7])
        radii = _RADII * self.scale
        spheres, cylinders = [], []
        for f in range(5):
            for s in range(4):
                spheres.append((j[f, s], radii[f, s]))
            for s in range(3):
                cylinders.append((j[f, s], j[f, s + 1], 0.5 * (radii[f, s] + radii[f, s + 1])))
        centre, size = _PALM_BOX
        mirror = np.array([1.0, -1.0, 1.0]) if self.side == "left" else np.ones(3)
        box_centre = p[0, :3] + R @ (centre * self.scale * mirror)
        return {
            "spheres": spheres,
            "cylinders": cylinders,
            "boxes": [(box_centre, R, size * self.scale)],
            "palm_rotation": R,
        }


def joint_error(
    estimate: np.ndarray, truth: np.ndarray, geometry: HandGeometry | None = None
) -> np.ndarray:
    """Mean distance between the joints of two hand poses, per frame (metres).

    Both poses are put through the *same* geometry, so that the figure measures the
    parameters, not the size mismatch of the fitted model.

    Parameters
    ----------
    estimate, truth : ndarray, shape (T, 27)
    geometry : HandGeometry, optional
        Default: the unit right hand.

    Returns
    -------
    ndarray, shape (T,)
        Mean over the 20 finger joints and the palm centre.
    """
    g = geometry or HandGeometry()
    je, jt = g.joints(np.atleast_2d(estimate)), g.joints(np.atleast_2d(truth))
    d = np.linalg.norm(je - jt, axis=-1).reshape(len(je), -1)
    palm = np.linalg.norm(np.atleast_2d(estimate)[:, :3] - np.atleast_2d(truth)[:, :3], axis=1)
    return (d.sum(axis=1) + palm) / (d.shape[1] + 1)


#: Columns of the 27-vector holding the index/middle/ring angles (Table I's finger
#: features), in REPORTED_FINGERS x JOINTS order.
REPORTED_COLUMNS = np.concatenate(
    [np.arange(finger_slice(f).start, finger_slice(f).stop) for f in REPORTED_FINGERS]
)
