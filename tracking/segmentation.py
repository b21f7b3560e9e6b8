"""Pixel masks: the blue object, skin, depth above the table, largest blobs.

Skin starts from a fixed YCrCb box (:func:`skin_mask`) and is then told by a colour
model of the user's own hand fitted to the first frame that shows it
(:class:`SkinModel`, TRACKING.md): no fixed box fits every skin tone and light (under
a warm light the brightly lit palm leaves the box, and the fit then has half a
hand), while the hand's own chromaticity stays put as its shading changes.  A colour
nearer a grey than the fitted skin is never skin: in the dark, pixel noise widens the
skin's chromaticity test until it takes a dark grey sleeve.

All functions take whole images and return boolean masks of the same height and
width; the work is done by OpenCV (colour conversion, in-range tests, morphology,
connected components) and numpy table look-ups, so nothing loops over pixels in
Python.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from .calibration import TableFrame
from .camera import Intrinsics, pixel_rays

__all__ = [
    "ColorThresholds",
    "blue_mask",
    "skin_mask",
    "SkinModel",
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


#: chi-square quantile with 2 degrees of freedom at 0.999: the squared Mahalanobis
#: distance within which a pixel's chroma counts as the fitted skin colour
_CHI2_2_999 = 13.82
#: spread (standard deviation) of a grey's chromaticity about the neutral (1/3, 1/3)
#: under a lamp's tint (a few per cent in r and b) and the camera's white balance
_GREY_SPREAD = 0.02


@dataclass(frozen=True)
class SkinModel:
    """A Gaussian over the normalised chromaticity (r, g) of one person's skin.

    ``r = R / (R + G + B)`` and ``g = G / (R + G + B)`` do not change when a white
    light's shading dims or brightens a surface, so one Gaussian fitted to the hand in
    the first frame covers its bright and its shaded parts alike, while the grey
    table and sleeve and the blue object lie far off.

    Attributes
    ----------
    mean : ndarray, shape (2,)
        Mean (r, g).
    covariance : ndarray, shape (2, 2)
    min_sum : float
        Darkest ``R + G + B`` that may be skin (darker pixels' chromaticity is noise).
    threshold : float
        Squared Mahalanobis distance to the mean that still counts as skin.

    References
    ----------
    Yang, Lu, Waibel, "Skin-color modeling and adaptation", ACCV 1998 (a Gaussian
    in normalised rg, adapted to the user and the light).
    """

    mean: np.ndarray
    covariance: np.ndarray
    min_sum: float
    threshold: float = _CHI2_2_999

    @staticmethod
    def _chromaticity(pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(r, g) (..., 2) and the sum R + G + B (...) of uint8 RGB pixels (..., 3)."""
        x = pixels.astype(np.float32)
        total = x.sum(axis=-1)
        rg = x[..., :2] / np.maximum(total, 1.0)[..., None]
        return rg, total

    @classmethod
    def fit(cls, rgb: np.ndarray, mask: np.ndarray, min_pixels: int = 50) -> SkinModel | None:
        """Fit to the pixels of ``mask`` (a hand found by the fixed box).

        The mask is eroded by one pixel first when enough is left (outline pixels
        blend the hand with what is behind it; a hand of thin fingers, the rest
        missed by the box, keeps its outline) and the fit is repeated once without
        the pixels it rejects.

        Parameters
        ----------
        rgb : ndarray, shape (H, W, 3), uint8
        mask : ndarray of bool, shape (H, W)
        min_pixels : int
            Fewer pixels and there is nothing to fit: returns None.

        Returns
        -------
        SkinModel or None
        """
        inner = cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        if inner.sum() < min_pixels:
            inner = mask
        if inner.sum() < min_pixels:
            return None
        rg, total = cls._chromaticity(rgb[inner])
        rg = rg.astype(float)
        keep = np.ones(len(rg), bool)
        for _ in range(2):
            mean = rg[keep].mean(axis=0)
            cov = np.cov(rg[keep].T) + 2.5e-5 * np.eye(2)
            d = rg - mean
            keep = np.einsum("ni,ij,nj->n", d, np.linalg.inv(cov), d) <= _CHI2_2_999
        # the box's luma floor cut the darkest skin: allow down to half the 2nd
        # percentile, but not into the dark where chromaticity is noise
        min_sum = max(0.5 * float(np.percentile(total[keep], 2)), 45.0)
        return cls(mean, cov, min_sum)

    @cached_property
    def _table(self) -> np.ndarray:
        """Skin or not per colour bin of 4 x 4 x 4 levels, flat (64 ** 3,) bool.

        Each bin is tested at its centre with the covariance widened by the
        chromaticity noise at that brightness (pixel noise of ~2 levels plus the
        binning, over R + G + B): dark skin is noisier than bright skin.  A bin
        nearer (by Mahalanobis distance) to a grey than to the skin is not skin.
        """
        c = np.arange(64) * 4 + 1.5
        rgb = np.stack(np.meshgrid(c, c, c, indexing="ij"), -1).reshape(-1, 3)
        total = rgb.sum(-1)
        d = rgb[:, :2] / total[:, None] - self.mean
        noise = 2 * (2.0**2 + 4.0**2 / 12) / total**2
        cov = self.covariance + noise[:, None, None] * np.eye(2)
        d2 = np.einsum("ni,nij,nj->n", d, np.linalg.inv(cov), d)
        # the alternative: a grey (a sleeve, the table, a shadow), the neutral
        # chromaticity under a light tinted by a few per cent; in the dark the noise
        # widens the skin's acceptance until it takes a dark grey sleeve (tune3), so
        # a colour nearer grey than skin (by the same noise) is not skin
        g = rgb[:, :2] / total[:, None] - 1.0 / 3.0
        grey = (_GREY_SPREAD**2 + noise)[:, None, None] * np.eye(2)
        g2 = np.einsum("ni,nij,nj->n", g, np.linalg.inv(grey), g)
        return (d2 <= self.threshold) & (d2 < g2) & (total >= self.min_sum)

    def mask(self, rgb: np.ndarray) -> np.ndarray:
        """Pixels of this skin colour (a table look-up: ~2 ms at 640 x 480).

        Parameters
        ----------
        rgb : ndarray, shape (H, W, 3), uint8

        Returns
        -------
        ndarray of bool, shape (H, W)
        """
        q = rgb >> 2
        index = q[..., 0].astype(np.uint32) * 4096 + q[..., 1].astype(np.uint32) * 64 + q[..., 2]
        return np.take(self._table, index)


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
