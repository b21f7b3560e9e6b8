"""Pinhole camera: intrinsics, rigid camera poses, projection and depth back-projection.

Conventions (OpenCV's): camera x to the right, y down, z forward along the optical
axis; pixel ``(u, v)`` = (column, row) with the centre of the top-left pixel at (0, 0).
A :class:`CameraPose` maps table-frame points into the camera frame,
``X_cam = R @ X_table + t`` (the ``rvec``/``tvec`` that ``cv2.solvePnP`` returns).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = [
    "Intrinsics",
    "CameraPose",
    "KINECT",
    "KINECT_QVGA",
    "look_at",
    "project",
    "backproject",
    "pixel_rays",
]


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of a registered colour + depth camera (no distortion).

    Attributes
    ----------
    fx, fy : float
        Focal lengths in pixels.
    cx, cy : float
        Principal point in pixels.
    width, height : int
        Image size in pixels.
    """

    fx: float = 525.0
    fy: float = 525.0
    cx: float = 319.5
    cy: float = 239.5
    width: int = 640
    height: int = 480

    @property
    def matrix(self) -> np.ndarray:
        """The 3 x 3 camera matrix ``K``, shape (3, 3)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)``, the numpy shape of one image plane."""
        return (self.height, self.width)

    def scaled(self, width: int, height: int | None = None) -> Intrinsics:
        """The same camera resampled to ``width`` x ``height`` pixels.

        Pixel *centres* keep their meaning: a pixel edge at 0 stays at 0, so
        ``cx' = (cx + 0.5) * s - 0.5`` (the Kinect's 319.5 becomes 159.5 at 320 x 240).
        """
        if height is None:
            height = round(self.height * width / self.width)
        sx, sy = width / self.width, height / self.height
        return Intrinsics(
            self.fx * sx,
            self.fy * sy,
            (self.cx + 0.5) * sx - 0.5,
            (self.cy + 0.5) * sy - 0.5,
            int(width),
            int(height),
        )

    def to_dict(self) -> dict:
        """Plain data in the ``camera:`` layout of ``recording.yaml``."""
        return {
            "fx": float(self.fx),
            "fy": float(self.fy),
            "cx": float(self.cx),
            "cy": float(self.cy),
            "width": int(self.width),
            "height": int(self.height),
        }


#: The Kinect v1 default of DATA_FORMAT.md (640 x 480, fx = fy = 525).
KINECT = Intrinsics()
#: The same camera at 320 x 240 (the tests' and the simulator's default).
KINECT_QVGA = KINECT.scaled(320, 240)


@dataclass(frozen=True)
class CameraPose:
    """Rigid transform from the table frame to the camera frame.

    Attributes
    ----------
    R : ndarray, shape (3, 3)
        Rotation, ``X_cam = R @ X_table + t``.
    t : ndarray, shape (3,)
        Translation in metres.
    """

    R: np.ndarray
    t: np.ndarray

    @property
    def center(self) -> np.ndarray:
        """The camera centre in the table frame, shape (3,)."""
        return -self.R.T @ self.t

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """Table-frame points, shape (..., 3), to camera-frame points, same shape."""
        return points @ self.R.T + self.t

    def to_table(self, points: np.ndarray) -> np.ndarray:
        """Camera-frame points, shape (..., 3), to table-frame points, same shape."""
        return (points - self.t) @ self.R

    def inverse_matrix(self) -> np.ndarray:
        """Camera-to-table homogeneous transform, shape (4, 4)."""
        m = np.eye(4)
        m[:3, :3] = self.R.T
        m[:3, 3] = self.center
        return m


def look_at(
    eye: np.ndarray | tuple[float, float, float],
    target: np.ndarray | tuple[float, float, float],
    up: tuple[float, float, float] = (0.0, 0.0, 1.0),
) -> CameraPose:
    """The pose of a camera at ``eye`` (table frame) looking at ``target``.

    The image's "up" is as close to the table's ``up`` as the view direction allows.
    """
    eye = np.asarray(eye, float)
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, float))
    if np.linalg.norm(x) < 1e-9:  # looking straight along `up`: any right vector will do
        x = np.cross(z, (0.0, 1.0, 0.0))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)  # image y points down
    R = np.stack([x, y, z])
    return CameraPose(R, -R @ eye)


def project(points: np.ndarray, intr: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Project camera-frame points to pixels.

    Parameters
    ----------
    points : ndarray, shape (..., 3)
        Camera-frame points (z > 0 in front of the camera).
    intr : Intrinsics

    Returns
    -------
    uv : ndarray, shape (..., 2)
        Pixel coordinates (column, row).
    z : ndarray, shape (...)
        Depth along the optical axis.
    """
    z = points[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = intr.fx * points[..., 0] / z + intr.cx
        v = intr.fy * points[..., 1] / z + intr.cy
    return np.stack([u, v], axis=-1), z


@lru_cache(maxsize=8)
def pixel_rays(intr: Intrinsics) -> np.ndarray:
    """Ray direction of every pixel, scaled so that its z is 1 (cached per camera,
    read-only: copy before modifying).

    Returns
    -------
    ndarray, shape (height, width, 3)
        ``depth * rays`` is the camera-frame point seen at that depth.
    """
    u = (np.arange(intr.width) - intr.cx) / intr.fx
    v = (np.arange(intr.height) - intr.cy) / intr.fy
    rays = np.empty((intr.height, intr.width, 3))
    rays[..., 0] = u[None, :]
    rays[..., 1] = v[:, None]
    rays[..., 2] = 1.0
    rays.flags.writeable = False
    return rays


def backproject(
    depth: np.ndarray, intr: Intrinsics, mask: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Back-project a depth image (metres, 0 = no reading) to camera-frame points.

    Parameters
    ----------
    depth : ndarray, shape (H, W)
        Depth along the optical axis in metres.
    intr : Intrinsics
    mask : ndarray of bool, shape (H, W), optional
        Only these pixels (and only where the depth is valid).

    Returns
    -------
    points : ndarray, shape (N, 3)
        Camera-frame points.
    index : ndarray of int, shape (N, 2)
        Their pixels as (row, column).
    """
    valid = depth > 0
    if mask is not None:
        valid &= mask
    rows, cols = np.nonzero(valid)
    z = depth[rows, cols].astype(float)
    points = np.stack([(cols - intr.cx) * z / intr.fx, (rows - intr.cy) * z / intr.fy, z], axis=-1)
    return points, np.stack([rows, cols], axis=-1)
