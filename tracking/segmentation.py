"""Pixel masks: the blue object, skin, depth above the table, largest blobs.

All functions take whole images and return boolean masks of the same height and
width; the work is done by OpenCV (colour conversion, in-range tests, morphology,
connected components), so nothing loops over pixels in Python.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .calibration import TableFrame
from .camera import Intrinsics, pixel_rays

__all__ = [
    "ColorThresholds",
    "blue_mask",
    "skin_mask",
    "height_above_table",
    "depth_gate",
    "largest_blobs",
    "open_close",
]


@dataclass(frozen=True)
class ColorThresholds:
    """Colour ranges (OpenCV's 8-bit conventions).

    ``blue_hsv`` = (H min, H max, S min, V min) with H in [0, 180); ``skin_ycrcb`` =
    (Cr min, Cr max, Cb min, Cb max, Y min).
    """

    blue_hsv: tuple[int, int, int, int] = (95, 135, 90, 30)
    skin_ycrcb: tuple[int, int, int, int, int] = (135, 180, 80, 130, 40)


DEFAULT = ColorThresholds()


def blue_mask(rgb: np.ndarray, thresholds: ColorThresholds = DEFAULT) -> np.ndarray:
    """Saturated blue pixels (the objects' paint).

    Parameters
    ----------
    rgb : ndarray, shape (H, W, 3), uint8

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    h0, h1, s0, v0 = thresholds.blue_hsv
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    return cv2.inRange(hsv, (h0, s0, v0), (h1, 255, 255)) > 0


def skin_mask(rgb: np.ndarray, thresholds: ColorThresholds = DEFAULT) -> np.ndarray:
    """Skin-coloured pixels by a YCrCb box (Chai & Ngan 1999, tightened on Y).

    Parameters
    ----------
    rgb : ndarray, shape (H, W, 3), uint8

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    cr0, cr1, cb0, cb1, y0 = thresholds.skin_ycrcb
    ycc = cv2.cvtColor(rgb, cv2.COLOR_RGB2YCrCb)
    return cv2.inRange(ycc, (y0, cr0, cb0), (255, cr1, cb1)) > 0


def height_above_table(depth: np.ndarray, intr: Intrinsics, table: TableFrame) -> np.ndarray:
    """Height of every pixel's 3-D point above the table plane (metres; NaN: no depth).

    Parameters
    ----------
    depth : ndarray, shape (H, W)
        Metres, 0 = no reading.

    Returns
    -------
    ndarray, shape (H, W)
    """
    n = table.pose.R[:, 2]  # table z in camera coordinates
    rays = pixel_rays(intr)
    h = depth * (rays @ n) - n @ table.pose.t
    return np.where(depth > 0, h, np.nan)


def depth_gate(
    depth: np.ndarray,
    intr: Intrinsics,
    table: TableFrame,
    min_height: float = 0.006,
    max_height: float = 0.8,
) -> np.ndarray:
    """Pixels with a depth reading between ``min_height`` and ``max_height`` above the table.

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    h = height_above_table(depth, intr, table)
    with np.errstate(invalid="ignore"):
        return (h > min_height) & (h < max_height)


def open_close(mask: np.ndarray, open_px: int = 1, close_px: int = 1) -> np.ndarray:
    """Morphological opening (removes specks) then closing (fills pinholes)."""
    m = mask.astype(np.uint8)
    if open_px:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * open_px + 1,) * 2)
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, k)
    if close_px:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * close_px + 1,) * 2)
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, k)
    return m > 0


def largest_blobs(mask: np.ndarray, n: int = 1, min_area: int = 20) -> np.ndarray:
    """Keep the ``n`` largest 8-connected components of at least ``min_area`` pixels.

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), 8)
    if count <= 1:
        return np.zeros(mask.shape, bool)
    areas = stats[1:, cv2.CC_STAT_AREA]
    order = np.argsort(areas)[::-1][:n]
    keep = order[areas[order] >= min_area] + 1
    return np.isin(labels, keep)
