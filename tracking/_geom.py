"""Rotation helpers shared by the renderer and the trackers (quaternions w-first).

All functions are vectorised over leading axes.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "quat_to_matrix",
    "matrix_to_quat",
    "quat_multiply",
    "rotvec_to_matrix",
    "matrix_to_rotvec",
    "rotation_angle",
    "sign_continuous",
    "rot_x",
    "rot_y",
    "rot_z",
]


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z), shape (..., 4), to rotation matrices (..., 3, 3).

    The quaternion is normalised first, so slightly off-unit inputs are fine.
    """
    q = np.asarray(q, float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    m = np.empty(q.shape[:-1] + (3, 3))
    m[..., 0, 0] = 1 - 2 * (y * y + z * z)
    m[..., 0, 1] = 2 * (x * y - w * z)
    m[..., 0, 2] = 2 * (x * z + w * y)
    m[..., 1, 0] = 2 * (x * y + w * z)
    m[..., 1, 1] = 1 - 2 * (x * x + z * z)
    m[..., 1, 2] = 2 * (y * z - w * x)
    m[..., 2, 0] = 2 * (x * z - w * y)
    m[..., 2, 1] = 2 * (y * z + w * x)
    m[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return m


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """Rotation matrices, shape (..., 3, 3), to unit quaternions (w, x, y, z) with w >= 0.

    Shepperd's method: the largest of the four candidate divisors is used, so the
    result is accurate for every rotation (no loss near 180 degrees).
    """
    m = np.asarray(m, float)
    tr = np.trace(m, axis1=-2, axis2=-1)
    diag = np.stack([tr, m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]], axis=-1)
    k = np.argmax(diag, axis=-1)
    q = np.empty(m.shape[:-2] + (4,))
    r = {
        0: lambda: (
            1 + tr,
            m[..., 2, 1] - m[..., 1, 2],
            m[..., 0, 2] - m[..., 2, 0],
            m[..., 1, 0] - m[..., 0, 1],
        ),
        1: lambda: (
            m[..., 2, 1] - m[..., 1, 2],
            1 + 2 * m[..., 0, 0] - tr,
            m[..., 0, 1] + m[..., 1, 0],
            m[..., 0, 2] + m[..., 2, 0],
        ),
        2: lambda: (
            m[..., 0, 2] - m[..., 2, 0],
            m[..., 0, 1] + m[..., 1, 0],
            1 + 2 * m[..., 1, 1] - tr,
            m[..., 1, 2] + m[..., 2, 1],
        ),
        3: lambda: (
            m[..., 1, 0] - m[..., 0, 1],
            m[..., 0, 2] + m[..., 2, 0],
            m[..., 1, 2] + m[..., 2, 1],
            1 + 2 * m[..., 2, 2] - tr,
        ),
    }
    for case in range(4):
        sel = k == case
        if np.any(sel):
            cand = np.stack(r[case](), axis=-1)
            q[sel] = cand[sel]
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of quaternions (w, x, y, z), shapes broadcast (..., 4)."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a, float), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, float), -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def rotvec_to_matrix(v: np.ndarray) -> np.ndarray:
    """Rotation vectors (axis * angle), shape (..., 3), to matrices (..., 3, 3) (Rodrigues)."""
    v = np.asarray(v, float)
    theta = np.linalg.norm(v, axis=-1)[..., None, None]
    kx = np.zeros(v.shape[:-1] + (3, 3))
    kx[..., 0, 1], kx[..., 0, 2] = -v[..., 2], v[..., 1]
    kx[..., 1, 0], kx[..., 1, 2] = v[..., 2], -v[..., 0]
    kx[..., 2, 0], kx[..., 2, 1] = -v[..., 1], v[..., 0]
    small = theta < 1e-8
    # sin(t)/t and (1 - cos t)/t^2 with their Taylor limits at t = 0
    t = np.where(small, 1.0, theta)
    a = np.where(small, 1.0, np.sin(t) / t)
    b = np.where(small, 0.5, (1 - np.cos(t)) / (t * t))
    return np.eye(3) + a * kx + b * (kx @ kx)


def matrix_to_rotvec(m: np.ndarray) -> np.ndarray:
    """Rotation matrices, shape (..., 3, 3), to rotation vectors (..., 3), angle in [0, pi]."""
    q = matrix_to_quat(m)
    s = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    angle = 2 * np.arctan2(s, q[..., :1])
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(s > 1e-12, angle / s, 2.0)
    return q[..., 1:] * scale


def rotation_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle in radians between rotation matrices ``a`` and ``b``, shapes (..., 3, 3)."""
    rel = np.swapaxes(a, -1, -2) @ b
    c = (np.trace(rel, axis1=-2, axis2=-1) - 1) / 2
    return np.arccos(np.clip(c, -1.0, 1.0))


def sign_continuous(q: np.ndarray) -> np.ndarray:
    """Flip quaternion signs along axis 0 so consecutive ones lie in one hemisphere.

    Parameters
    ----------
    q : ndarray, shape (T, 4)
        Quaternions; rows of NaN (lost frames) are kept and skipped: the next valid
        row is compared with the last valid one.

    Returns
    -------
    ndarray, shape (T, 4)
    """
    q = np.array(q, float)
    valid = np.flatnonzero(np.all(np.isfinite(q), axis=1))
    if valid.size < 2:
        return q
    v = q[valid]
    # the sign of each row relative to its predecessor; a running product gives its
    # sign relative to the first valid row
    flips = np.where(np.sum(v[1:] * v[:-1], axis=1) < 0, -1.0, 1.0)
    signs = np.concatenate([[1.0], np.cumprod(flips)])
    q[valid] = v * signs[:, None]
    return q


def _axis_rotation(angle: np.ndarray, i: int, j: int) -> np.ndarray:
    angle = np.asarray(angle, float)
    c, s = np.cos(angle), np.sin(angle)
    m = np.zeros(angle.shape + (3, 3))
    k = 3 - i - j
    m[..., k, k] = 1.0
    m[..., i, i] = c
    m[..., j, j] = c
    m[..., i, j] = -s
    m[..., j, i] = s
    return m


def rot_x(angle: np.ndarray) -> np.ndarray:
    """Rotations about x, shape (..., 3, 3)."""
    return _axis_rotation(angle, 1, 2)


def rot_y(angle: np.ndarray) -> np.ndarray:
    """Rotations about y, shape (..., 3, 3) (``rot_y(a) @ x`` tips x towards -z for a > 0)."""
    return _axis_rotation(angle, 2, 0)


def rot_z(angle: np.ndarray) -> np.ndarray:
    """Rotations about z, shape (..., 3, 3)."""
    return _axis_rotation(angle, 0, 1)
