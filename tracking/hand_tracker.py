"""Model-based hand tracking from depth: palm pose and finger joints per frame.

Two fits of the 27-parameter hand (:mod:`tracking.hand_model`) to one frame, both
started from the previous frame's solution (FORTH's tracking-by-synthesis, Oikonomidis
et al., BMVC 2011):

- ``"lm"`` (default, ~10-30 ms a frame): Levenberg-Marquardt on 26 local
  coordinates (palm translation, a body-frame rotation vector, 20 angles) over
  (a) the distance of every observed hand point to the sphere model's surface (the
  ICP-like data term of sphere-mesh trackers, Tkach et al. 2016) and (b) a
  silhouette term keeping every hand sphere's disc inside the allowed region (the
  hand's blob, the object as occluder, skin colour without depth): its centre at
  least ``rim`` of its projected radius inside, through the signed distance
  transform of that region (centres alone let a palm lie on the narrower wrist).
  Optionally (``depth_order``, off by default: it helps some tuning settings and
  hurts others) the occluder's pixels count as allowed only to a sphere behind the
  occluder's observed surface: one in front of it would have been seen as skin
  there, so it is drawn sideways onto the hand's pixels (tune11: the fingers behind
  the held mug had swung 50-77 degrees off).  The sphere centres' Jacobian comes from
  batched finite differences of the vectorised forward kinematics (27 hypotheses per
  evaluation).
- ``"pso"``: FORTH's particle swarm over the rendered-tile objective
  (:func:`tile_objective`: clamped depth discrepancy over the union of observed and
  rendered hand pixels plus the silhouette disagreement, with the object as an
  occluder), seeded around the previous solution; ``"lm+pso"`` runs the swarm after
  the local fit, which rescues frames where the local fit is caught in a wrong basin.

Each frame's fit starts from the best (lowest data cost) of a few seeds: the
constant-velocity prediction of the palm's position and rotation, the last pose,
and, given the object's motion, the last pose carried rigidly with the object (the
object's ICP is more accurate than any motion model of a hand that shakes or turns
it over; a hand that does not hold it scores worse from that seed).

The fitted model may carry forearm spheres (``HandGeometry(forearm=True)``, as
:class:`tracking.rgbd.FrameTracker` fits it): without them a forearm in skin is
explained by the palm and the fingers, and the palm slides up the arm.  The point
term is truncated at ``far`` (3 cm): skin the model leaves unexplained costs as
much as a point 3 cm off, so no pose escapes the data by moving away from it.

Recovery: a fit that explains under ``min_explained`` of the observed points within
1.5 cm, whose hand spheres fall outside the skin / occluder / no-depth region in
more than ``max_outside`` of cases, or whose cost exceeds ``max_rms``, is a lost
hand: its parameters are NaN (DATA_FORMAT.md's missing values) and the next frame
detects the hand afresh from that frame's segmentation (:func:`initial_guesses`:
principal axes of the skin points, the palm at their centroid or behind their far
end).  Every ``redetect_every`` tracked frames the same detection, with the tracked
finger angles, competes with the track, which a track caught in a wrong basin loses.
Sphere centres beyond the image are judged at the nearest border pixel: a hand
leaving the view where its blob reaches the border is not lost.  A detection with
no track before it is not reported (its frame is NaN, :attr:`HandEstimate.unconfirmed`)
unless the lost track's last pose, refitted to the frame, agrees with it: one
frame's segmentation and guesses put the first frame's palm 20-34 mm off on the
tuning settings, and a re-detection after a loss once slid the hand 9 cm up the
arm for 17 frames.  The model's size (``size_search``) comes from several tracked
frames, not from the first detection's basin.

Budgets (LM iterations, particles x generations, tile size) are arguments.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from ._geom import matrix_to_quat, quat_multiply
from .calibration import TableFrame
from .camera import Intrinsics, backproject
from .hand_model import (
    N_FOREARM,
    N_PALM_SPHERES,
    N_PARAMS,
    UPPER,
    HandGeometry,
    clamp_params,
    rest_pose,
)

__all__ = [
    "HandObservation",
    "HandEstimate",
    "HandTracker",
    "observe_hand",
    "render_tiles",
    "tile_objective",
    "initial_guesses",
    "allowed_region",
    "SIZE_FACTORS",
]

_N_DOF = N_PARAMS - 1  # 26: the quaternion's 4 numbers are 3 degrees of freedom

#: Relative model sizes :meth:`HandTracker.fit_size` tries by default (then refines).
SIZE_FACTORS = np.array([0.9, 0.95, 1.0, 1.05, 1.1])
#: The provisional size's grid on the first detection (``size_search``): one frame's
#: fit may lie in a wrong basin, where the wide grid's ends win (tune1, tune4: 1.10).
PROVISIONAL_SIZE_FACTORS = np.array([0.95, 1.0, 1.05])


@dataclass(frozen=True)
class HandObservation:
    """What one frame shows of the hand.

    Attributes
    ----------
    points : ndarray, shape (N, 3)
        Observed hand-surface points (skin pixels with depth), table frame, subsampled.
    depth : ndarray, shape (H, W)
        The frame's depth in metres (0 = no reading).
    skin : ndarray of bool, shape (H, W)
        The hand's pixels.
    occluder : ndarray of bool, shape (H, W)
        Pixels of things that may hide the hand (the object).
    intr : Intrinsics
    table : TableFrame
    allowed : ndarray of bool, shape (H, W), optional
        Where the hand may be seen: the hand's pixels, the occluder and skin-coloured
        pixels without a depth reading (:func:`allowed_region`); default ``skin |
        occluder | no depth``.
    """

    points: np.ndarray
    depth: np.ndarray
    skin: np.ndarray
    occluder: np.ndarray
    intr: Intrinsics
    table: TableFrame
    allowed: np.ndarray | None = None


def observe_hand(
    depth: np.ndarray,
    skin: np.ndarray,
    occluder: np.ndarray,
    intr: Intrinsics,
    table: TableFrame,
    max_points: int = 500,
    rng: np.random.Generator | None = None,
    allowed: np.ndarray | None = None,
) -> HandObservation:
    """Bundle a frame's hand evidence; back-projects and subsamples the skin pixels.

    Parameters
    ----------
    depth : ndarray, shape (H, W), metres
    skin, occluder : ndarray of bool, shape (H, W)
    intr : Intrinsics
    table : TableFrame
    max_points : int
    rng : numpy Generator, optional
    allowed : ndarray of bool, shape (H, W), optional
        :attr:`HandObservation.allowed`.

    Returns
    -------
    HandObservation
    """
    pts, _ = backproject(depth, intr, skin)
    if len(pts) > max_points:
        rng = rng if rng is not None else np.random.default_rng(0)
        pts = pts[rng.choice(len(pts), max_points, replace=False)]
    return HandObservation(table.to_table(pts), depth, skin, occluder, intr, table, allowed)


def allowed_region(
    skin: np.ndarray, skin_colour: np.ndarray, occluder: np.ndarray, depth: np.ndarray
) -> np.ndarray:
    """Pixels where a hand sphere may be seen (H, W) bool.

    The hand blob, the occluder, and skin-coloured pixels without a depth reading (the
    sensor's dropouts on the hand), grown by one pixel (outline pixels blend the hand
    with what is behind it).  Not every pixel without depth: the projector's shadow
    beside the hand has none, and a model sphere there would go unpenalised.

    Parameters
    ----------
    skin : ndarray of bool, shape (H, W)
        The hand's blob (skin colour with depth above the table).
    skin_colour : ndarray of bool, shape (H, W)
        Skin colour alone, before any depth gating.
    occluder : ndarray of bool, shape (H, W)
    depth : ndarray, shape (H, W)
        Metres, 0 = no reading.
    """
    region = skin | occluder | (skin_colour & (depth <= 0))
    return cv2.dilate(region.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0


@dataclass(frozen=True)
class HandEstimate:
    """One frame's hand fit.

    Attributes
    ----------
    params : ndarray, shape (27,)
        NaN when lost.
    lost : bool
    cost : float
        Final LM cost (mean squared weighted residual per point, m^2; 0 for PSO alone).
    n_points : int
    explained : float
        Share of the observed points within :attr:`HandTracker.explained_distance` of
        the fitted model's surface (NaN when nothing was fitted).
    outside : float
        Share of the model's hand spheres (not the forearm's) whose centres project
        outside the region where the hand may be seen (skin, the occluder, no depth).
    redetected : bool
        This frame's pose comes from a detection in this frame's segmentation (the
        first frame, after a loss, or a periodic re-detection that beat the track).
    unconfirmed : bool
        A detection with no track before it (the first frame, or after a loss that
        the lost track's last pose does not explain): the track starts from it
        (:attr:`HandTracker.params`), but the frame is reported lost.  Such a pose
        rests on one frame's segmentation and initial guesses: on the tuning
        settings the first frame's was 20-34 mm off, the next frame's track mostly
        under 20.
    beyond : float
        Share of the fitted palm's spheres whose centres project beyond the image
        (or behind the camera); above :attr:`HandTracker.max_beyond` the frame is
        reported lost while the track goes on (NaN when nothing was fitted).
    """

    params: np.ndarray
    lost: bool
    cost: float
    n_points: int
    explained: float = np.nan
    outside: float = np.nan
    redetected: bool = False
    unconfirmed: bool = False
    beyond: float = np.nan


# ---------------------------------------------------------------- local coordinates
def _retract(params: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Apply local steps ``delta`` (..., 26) to ``params`` (..., 27).

    Translation adds; the rotation vector turns the palm in its own frame
    (``q * exp(omega)``); angles add, then are clipped to the joint limits.
    """
    out = np.array(np.broadcast_to(params, delta.shape[:-1] + (N_PARAMS,)))
    out[..., :3] += delta[..., :3]
    w = delta[..., 3:6]
    angle = np.linalg.norm(w, axis=-1, keepdims=True)
    half = angle / 2
    with np.errstate(invalid="ignore", divide="ignore"):
        axis = np.where(angle > 1e-12, w / angle, 0.0)
    dq = np.concatenate([np.cos(half), np.sin(half) * axis], axis=-1)
    out[..., 3:7] = quat_multiply(out[..., 3:7], dq)
    out[..., 7:] += delta[..., 6:]
    return clamp_params(out)


_FD_STEP = np.r_[np.full(3, 1e-4), np.full(3, 1e-3), np.full(20, 1e-3)]


def _sphere_jacobian(geometry: HandGeometry, params: np.ndarray):
    """Sphere centres (S, 3) and their Jacobian (S, 3, 26) by forward differences.

    Angles at an upper joint limit are differenced downwards, so that the clip in
    :func:`_retract` does not zero their column.
    """
    step = _FD_STEP.copy()
    at_top = params[7:] + step[6:] > UPPER[7:]
    step[6:][at_top] *= -1
    deltas = np.vstack([np.zeros(_N_DOF), np.diag(step)])
    centres, radii = geometry.spheres(_retract(params, deltas))
    J = (centres[1:] - centres[0]) / step[:, None, None]  # (26, S, 3)
    return centres[0], radii, np.transpose(J, (1, 2, 0))


# ---------------------------------------------------------------- tile rendering
def render_tiles(
    centres: np.ndarray,
    radii: np.ndarray,
    intr: Intrinsics,
    window: tuple[int, int, int, int],
    size: int = 64,
) -> np.ndarray:
    """Depth tiles of many sphere-model hypotheses (a z-buffer of sphere splats).

    Parameters
    ----------
    centres : ndarray, shape (N, S, 3)
        Sphere centres in the camera frame, one row per hypothesis.
    radii : ndarray, shape (S,)
    intr : Intrinsics
        Of the full image.
    window : (u0, v0, u1, v1)
        The image region the tiles cover (pixels, exclusive ends).
    size : int
        Tiles are ``size`` x ``size``.

    Returns
    -------
    ndarray, shape (N, size, size)
        Depth in metres, inf where no sphere is seen.
    """
    n, s, _ = centres.shape
    u0, v0, u1, v1 = window
    sx, sy = size / (u1 - u0), size / (v1 - v0)
    fx, fy = intr.fx * sx, intr.fy * sy
    cx, cy = (intr.cx - u0 + 0.5) * sx - 0.5, (intr.cy - v0 + 0.5) * sy - 0.5
    z = np.maximum(centres[..., 2], 1e-3)
    uc = fx * centres[..., 0] / z + cx
    vc = fy * centres[..., 1] / z + cy
    rpx = np.max(radii[None] * fx / z)
    k = int(np.ceil(rpx)) + 1
    off = np.arange(-k, k + 1)
    du, dv = np.meshgrid(off, off)
    du, dv = du.ravel(), dv.ravel()  # (K,)
    pu = np.rint(uc)[..., None] + du  # (N, S, K) pixel columns
    pv = np.rint(vc)[..., None] + dv
    # lateral distance from the centre, in metres at the sphere's depth
    ru = (pu - uc[..., None]) * z[..., None] / fx
    rv = (pv - vc[..., None]) * z[..., None] / fy
    rho2 = ru * ru + rv * rv
    r2 = (radii * radii)[None, :, None]
    hit = (rho2 < r2) & (pu >= 0) & (pu < size) & (pv >= 0) & (pv < size)
    depth = z[..., None] - np.sqrt(np.maximum(r2 - rho2, 0.0))
    tiles = np.full(n * size * size, np.inf)
    hyp = np.broadcast_to(np.arange(n)[:, None, None], hit.shape)
    flat = (hyp * size + pv.astype(np.int64)) * size + pu.astype(np.int64)
    np.minimum.at(tiles, flat[hit], depth[hit])
    return tiles.reshape(n, size, size)


def _tile_window(obs: HandObservation, params: np.ndarray, geometry: HandGeometry):
    """A square image window around the projected hand, with a 25% margin."""
    centres, radii = geometry.spheres(params[None])
    cam = obs.table.to_camera(centres[0])
    uv = cam[:, :2] / cam[:, 2:] * [obs.intr.fx, obs.intr.fy] + [obs.intr.cx, obs.intr.cy]
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    centre, half = (lo + hi) / 2, max((hi - lo).max() * 0.625, 8.0)
    u0, v0 = np.floor(centre - half).astype(int)
    side = int(np.ceil(2 * half))
    return (int(u0), int(v0), int(u0) + side, int(v0) + side)


def _crop(image: np.ndarray, window, size: int, fill) -> np.ndarray:
    """Nearest-neighbour crop-and-resample of ``image`` to a ``size`` tile (padding
    with ``fill`` outside the image)."""
    u0, v0, u1, v1 = window
    h, w = image.shape
    us = (u0 + (np.arange(size) + 0.5) * (u1 - u0) / size).astype(int)
    vs = (v0 + (np.arange(size) + 0.5) * (v1 - v0) / size).astype(int)
    inside = (us[None, :] >= 0) & (us[None, :] < w) & (vs[:, None] >= 0) & (vs[:, None] < h)
    out = image[np.clip(vs, 0, h - 1)[:, None], np.clip(us, 0, w - 1)[None, :]]
    return np.where(inside, out, fill)


def tile_objective(
    hypotheses: np.ndarray,
    obs: HandObservation,
    geometry: HandGeometry,
    window: tuple[int, int, int, int],
    size: int = 64,
    clamp: float = 0.04,
    silhouette_weight: float = 1.0,
) -> np.ndarray:
    """FORTH's objective for many hypotheses at once (lower is better).

    ``E = sum_{skin or rendered} min(|d_obs - d_ren|, clamp) / (clamp * |skin or rendered|)
    + silhouette_weight * |skin xor rendered| / |skin or rendered|``, where a rendered
    pixel behind the observed object (the occluder) counts as hidden.

    Parameters
    ----------
    hypotheses : ndarray, shape (N, 27)
    obs : HandObservation
    geometry : HandGeometry
    window : (u0, v0, u1, v1)
    size : int
    clamp : float
        Metres.
    silhouette_weight : float

    Returns
    -------
    ndarray, shape (N,)

    References
    ----------
    Oikonomidis, Kyriazis, Argyros, "Efficient model-based 3D tracking of hand
    articulations using Kinect", BMVC 2011, eq. (2).
    """
    centres, radii = geometry.spheres(hypotheses)
    cam = obs.table.to_camera(centres)
    rendered = render_tiles(cam, radii, obs.intr, window, size)
    d_obs = _crop(obs.depth, window, size, 0.0)
    skin = _crop(obs.skin, window, size, False)
    occ = _crop(obs.occluder, window, size, False) & (d_obs > 0)
    seen = np.isfinite(rendered) & ~(occ & (d_obs < rendered))
    union = skin | seen
    valid = union & (d_obs > 0)
    diff = np.minimum(np.abs(np.where(valid, d_obs - np.where(seen, rendered, d_obs), 0)), clamp)
    # observed skin not explained by the model: full clamp penalty
    diff = np.where(skin & ~seen, clamp, diff)
    n_union = np.maximum(union.sum(axis=(1, 2)), 1)
    depth_term = diff.sum(axis=(1, 2)) / (clamp * n_union)
    sil = (skin ^ seen).sum(axis=(1, 2)) / n_union
    return depth_term + silhouette_weight * sil


# ---------------------------------------------------------------- initialisation
def initial_guesses(
    obs: HandObservation, arm_direction: np.ndarray | None = None, scale: float = 1.0
) -> np.ndarray:
    """Candidate hand poses from the observed points alone (first frame, after loss).

    The fingers' direction is the points' principal axis (oriented away from the arm
    when ``arm_direction`` (3,), the unit vector from the forearm towards the hand, is
    known, both ways otherwise); the palm normal is the least-variance axis, both
    ways.  The palm goes to two places on that axis: 3 cm behind the points' centroid
    (a hand alone in view), and 8.5 cm (times ``scale``) behind the points' far end
    along it (the fingertips, when the skin goes on up the forearm and the centroid
    lies on the wrist); both 1 cm beyond the points, away from the camera.

    Returns
    -------
    ndarray, shape (K, 27)
    """
    pts = obs.points
    m = pts.mean(axis=0)
    cam = obs.table.pose.center
    away = (m - cam) / np.linalg.norm(m - cam)
    _, _, vt = np.linalg.svd(pts - m, full_matrices=False)
    x_axes = [vt[0], -vt[0]]
    if arm_direction is not None:
        x_axes = [vt[0] if vt[0] @ arm_direction > 0 else -vt[0]]
    out = []
    for x in x_axes:
        reach = float(np.percentile((pts - m) @ x, 98))
        centres = (m - x * 0.03, m + x * (reach - 0.085 * scale))
        for z in (vt[2], -vt[2]):
            zz = z - (z @ x) * x
            zz /= np.linalg.norm(zz)
            R = np.stack([x, np.cross(zz, x), zz], axis=1)
            q = matrix_to_quat(R)
            for c in centres:
                out.append(rest_pose(c + away * 0.01, q))
    return np.array(out)


def _signed_distance(region: np.ndarray):
    """Signed distance (H, W) in pixels to the edge of ``region`` (H, W) bool,
    positive outside, and its gradient (gx, gy)."""
    a = region.astype(np.uint8)
    sdf = cv2.distanceTransform(1 - a, cv2.DIST_L2, 3) - cv2.distanceTransform(a, cv2.DIST_L2, 3)
    gy, gx = np.gradient(sdf)
    return sdf, gx, gy


# ---------------------------------------------------------------- the tracker
class HandTracker:
    """Frame-to-frame fit of the 27-parameter hand.

    Parameters
    ----------
    geometry : HandGeometry
        The model fitted (need not match the observed hand exactly).
    method : {"lm", "pso", "lm+pso"}
    iterations : int
        LM iterations per frame.
    particles, generations : int
        PSO budget per frame.
    tile : int
        PSO tile size in pixels.
    min_points : int
        Fewer observed hand points and the hand is lost.
    max_rms : float
        A fit whose RMS residual (metres) exceeds this is a lost hand (the track is
        reset and re-initialised next frame).
    seed : int
    size_search : bool
        Choose the model's size: a provisional one on the first detection
        (:data:`PROVISIONAL_SIZE_FACTORS`), then the one to keep from five tracked
        frames (the 12th, 18th, ... 36th tracked frame, :meth:`_fit_size_views`).  The first
        detection's frame alone followed that detection's basin: tune4's 0.94 hand
        got a model of 1.10, the palm 2-3 cm up the arm and the fingers 8.5 degrees
        off (5.0 now); tune1's 1.04 hand got 1.10 and 34 mm unmarked errors.
    min_explained : float
        A fit that leaves more than ``1 - min_explained`` of the observed hand points
        further than :attr:`explained_distance` from its surface has lost the hand.
    max_outside : float
        A fit with more than this share of its hand spheres outside the region where
        the hand may be seen has lost the hand.
    redetect_every : int
        Every this many tracked frames, the pose is also detected afresh from the
        frame's segmentation (:func:`initial_guesses` with the tracked fingers,
        refined by one LM fit) and kept when it explains the frame better: a track
        that slid into a wrong basin that still passes the checks above is caught
        (0: never).
    depth_order : bool
        The occluder's pixels are allowed to a hand sphere only behind the occluder's
        observed surface (:meth:`_residuals`): in front, it would have been seen as
        skin.  Off by default: on the 16 tuning settings it helped where fingers
        hide behind the held object (tune11 fingers 5.0 -> 2.6 degrees, palm 3.0 ->
        1.9 mm; tune7 5.2 -> 4.0, tune10 2.4 -> 1.8) but hurt elsewhere (tune4 5.0 ->
        7.1 and tune6 3.2 -> 5.3 degrees; tune1's fingers resting on the box were
        bent back, 0 -> 1.3 % of frames > 30 mm off unmarked).
    max_beyond : float
        A fit with more than this share of its palm's spheres beyond the image is
        not reported (its frame is NaN) though the track goes on from it: the depth
        constrains a palm mostly out of view only through the fingers and wrist in
        view (a close camera, the left hand raised to drink: 30-40 mm off in
        16.8 % of frames, every check passed; :attr:`HandEstimate.beyond`).

    A lost hand's parameters are NaN; the next frame detects it afresh from its
    segmentation, with the lost track's last pose as one more start for
    ``recall_frames`` (5) frames; a detection is reported only when that start lands
    within ``recall_distance`` (1.5 cm) of it (:attr:`HandEstimate.unconfirmed`).
    """

    def __init__(
        self,
        geometry: HandGeometry | None = None,
        method: str = "lm",
        iterations: int = 12,
        particles: int = 32,
        generations: int = 16,
        tile: int = 64,
        min_points: int = 40,
        max_rms: float = 0.012,
        seed: int = 0,
        size_search: bool = False,
        min_explained: float = 0.6,
        max_outside: float = 0.35,
        redetect_every: int = 10,
        depth_order: bool = False,
        max_beyond: float = 0.5,
    ):
        if method not in ("lm", "pso", "lm+pso"):
            raise ValueError(f"method must be 'lm', 'pso' or 'lm+pso', got {method!r}")
        self.geometry = geometry or HandGeometry()
        self.method = method
        self.iterations = iterations
        self.particles = particles
        self.generations = generations
        self.tile = tile
        self.min_points = min_points
        self.max_rms = max_rms
        self.rng = np.random.default_rng(seed)
        self.size_search = size_search
        self.min_explained = min_explained
        self.max_outside = max_outside
        self.redetect_every = redetect_every
        self.explained_distance = 0.015  # metres
        self._since_detection = 0
        self._size_fitted = False
        # the size search's views: ``size_views`` tracked frames, the first after
        # ``size_start`` tracked frames (the first detection's basin is often 2-3 cm
        # up the arm; by then the track has mostly left it), then every ``size_every``
        self.size_views = 5
        self.size_start = 12
        self.size_every = 6
        self._tracked_frames = 0
        # a lost track's last pose is one more guess of the re-detection for this
        # many frames (a fit dropped by the checks is often right, or nearly)
        self.recall_frames = 5
        self.recall_distance = 0.015  # metres (palm to palm)
        # a detection (no recalled track) from a blob with this many pixels within
        # ``border_margin`` pixels of the image's edge starts no track
        self.border_margin = 2
        self.border_pixels = 3
        self._last_good: np.ndarray | None = None
        self._lost_for = 0
        self._size_base: HandGeometry | None = None  # the geometry before any size fit
        self._size_views: list = []
        self.params: np.ndarray | None = None
        self._prev: np.ndarray | None = None
        # weights: silhouette residuals vs point distances, prior on angles (per point)
        self.silhouette_weight = 0.5
        self.angle_prior = 3e-4  # per rad^2, against ~1e-3 per point per rad^2 of data
        self.huber = 0.006
        self.far = 0.03  # metres: the data term's truncation
        # share of a hand sphere's radius its centre keeps inside the allowed region
        self.rim = 0.6
        # depth order against the occluder (:meth:`_residuals`): a hand sphere whose
        # near side is more than ``order_margin`` in front of the occluder's surface
        # may not lie over it.  3 cm, not the depth noise's 1 cm: a finger resting on
        # the object lies in front of the surface behind it by its own thickness
        # (more, seen obliquely), and the model's fingertips, longer than the drawn
        # hand's, were bent back (tune1: 1 cm, 3 % of frames > 30 mm off unmarked)
        self.depth_order = depth_order
        self.order_margin = 0.03
        self.max_beyond = max_beyond

    def reset(self, params: np.ndarray | None = None) -> None:
        """Forget the track; with ``params`` (27,) start from that known pose."""
        self.params = None if params is None else clamp_params(np.array(params, float))
        self._prev = None
        self._last_good, self._lost_for = None, 0

    def _lose(self) -> None:
        """Drop the track, remembering its last pose for :attr:`recall_frames` frames."""
        last, lost_for = self._last_good, self._lost_for
        if self.params is not None:
            last, lost_for = self.params, 0
        self.reset()
        self._last_good, self._lost_for = last, lost_for + 1

    def fit_size(self, obs: HandObservation, factors: np.ndarray = SIZE_FACTORS) -> float:
        """Rescale the model to the size that best explains one frame.

        From the current pose, the model at each size ``factor * geometry.scale`` is
        fitted by LM (the per-frame iterations), the grid's best is refined by a
        parabola through it and its neighbours, and the size of the lowest cost is
        kept, together with its fit.  The cost's minimum lies 3-8% above the
        observed hand's size (the sphere model is slimmer than a real hand), which is
        the side a model may err on: a model 6% smaller than the hand straightens its
        shorter fingers to reach the points and loses the closing fist (TRACKING.md,
        benchmarks/bench_tracking.py).

        Parameters
        ----------
        obs : HandObservation
        factors : ndarray, shape (K,)
            Relative sizes to try.

        Returns
        -------
        float
            The chosen factor.

        References
        ----------
        Tkach, Tagliasacchi, Remelli, Pauly, Fitzgibbon, "Online generative model
        personalization for hand tracking", SIGGRAPH Asia 2017 (the model's shape
        fitted to the user; here only its overall size).
        """
        if self.params is None:
            raise ValueError("fit_size needs a current pose: call reset(params) or update first")
        self.params, _, factor = self._fit_size(self.params, obs, factors)
        self._prev = None
        return factor

    def _fit_size(self, params, obs, factors=SIZE_FACTORS):
        """(params, cost, factor) of the best size on one frame; sets the geometry."""
        fitted, cost, factor = self._fit_size_views([(params, obs, self._allowed(obs))], factors)
        return fitted[0], cost, factor

    def _fit_size_views(self, views, factors=SIZE_FACTORS):
        """(params per view, summed cost, factor) of the size that best explains several
        frames; sets the geometry to it.

        ``views`` is a list of (params (27,), HandObservation, silhouette) of tracked
        frames.  Each candidate size refits every view by LM from its pose and the
        costs add up: one frame's fit can sit in a wrong basin (the palm slid 2-3 cm
        along the arm) in which a wrong size fits best, several frames rarely all do.
        The cost is smooth in the size: after the grid, the vertex of the parabola
        through the best factor and its two neighbours is fitted too (a finer grid
        would cost one LM fit per view and point).
        """
        base = self.geometry
        # one view: the per-frame iterations (fit_size); several: half as many each
        # (they start from tracked poses; the search is paid for once, ~0.5 s)
        iterations = self.iterations if len(views) == 1 else max(3, self.iterations // 2)

        def fit(f):
            self.geometry = replace(base, scale=base.scale * float(f))
            fits = [self._lm(p, o, iterations, sil) for p, o, sil in views]
            return [p for p, _ in fits], float(sum(c for _, c in fits)), float(f)

        fits = [fit(f) for f in factors]
        k = int(np.argmin([c for _, c, _ in fits]))
        if 0 < k < len(fits) - 1:
            (_, c0, f0), (_, c1, f1), (_, c2, f2) = fits[k - 1 : k + 2]
            denom = (f0 - f1) * (f0 - f2) * (f1 - f2)
            a = (f2 * (c1 - c0) + f1 * (c0 - c2) + f0 * (c2 - c1)) / denom
            b = (f2 * f2 * (c0 - c1) + f1 * f1 * (c2 - c0) + f0 * f0 * (c1 - c2)) / denom
            if a > 0:
                fits.append(fit(np.clip(-b / (2 * a), f0, f2)))
        best = min(fits, key=lambda fit: fit[1])
        self.geometry = replace(base, scale=base.scale * best[2])
        self._size_fitted = True
        return best

    # ------------------------------------------------------------ LM pieces
    def _allowed(self, obs: HandObservation):
        """Signed distance (pixels; positive outside) to the region where the hand may
        be seen (:attr:`HandObservation.allowed`), and its gradient (gx, gy); then,
        with :attr:`depth_order`, the occluder's observed depth (H, W) (metres, 0 off
        the occluder or without a reading) and the signed distance and gradient of
        the region without the occluder (None, None, None, None without)."""
        allowed = obs.allowed
        if allowed is None:
            allowed = obs.skin | obs.occluder | (obs.depth <= 0)
        sdf, gx, gy = _signed_distance(allowed)
        if not self.depth_order:
            return sdf, gx, gy, None, None, None, None
        # the occluder's own pixels: its mask eroded by one pixel (tracking.rgbd
        # dilates the object's colour mask by one; at its rim the depth pixels blend
        # the object with the hand beside it)
        core = cv2.erode(obs.occluder.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        d_occ = np.where(core & (obs.depth > 0), obs.depth, 0.0)
        return (sdf, gx, gy, d_occ, *_signed_distance(allowed & ~core))

    def _residuals(self, params, obs, sil, with_jacobian: bool):
        """Stacked weighted residuals (and Jacobian, (M, 26)) of the LM cost."""
        geometry = self.geometry
        if with_jacobian:
            c, radii, Jc = _sphere_jacobian(geometry, params)
        else:
            cs, radii = geometry.spheres(params[None])
            c, Jc = cs[0], None
        Jc_all = Jc if with_jacobian else None
        pts = obs.points
        diff = pts[:, None, :] - c[None]  # (N, S, 3)
        dist = np.linalg.norm(diff, axis=2)
        surf = dist - radii[None]
        k = np.argmin(surf, axis=1)
        rows = np.arange(len(pts))
        r_d = surf[rows, k]
        # Huber weights on point distances; a point further than ``far`` from the model
        # costs what a point at ``far`` does, with no gradient (a truncated cost, as
        # FORTH's clamped depth term): a pose that leaves observed skin unexplained
        # pays for it, so the palm cannot slide onto the forearm or off the hand
        far = np.abs(r_d) >= self.far
        w_d = np.where(far, 0.0, np.minimum(1.0, self.huber / np.abs(r_d + 1e-12)))
        sw = np.sqrt(w_d)
        res = [np.where(far, np.sqrt(self.huber * self.far), sw * r_d)]
        # silhouette: a hand sphere's disc must lie inside the allowed region, its
        # centre at least ``rim`` of its projected radius from the region's edge (not
        # only the centre: a palm on the wrist keeps its centres on the skin but its
        # discs hang over the sides of the narrower wrist); metres at the sphere.
        # Not the forearm's: past the skin it is in a sleeve, which is not allowed
        sdf, gx, gy, d_occ, sdf_o, gx_o, gy_o = sil
        rad = radii
        if geometry.forearm:
            c, Jc = c[:-N_FOREARM], (Jc[:-N_FOREARM] if with_jacobian else None)
            rad = radii[:-N_FOREARM]
        R = obs.table.pose.R
        cam = c @ R.T + obs.table.pose.t
        intr = obs.intr
        u = intr.fx * cam[:, 0] / cam[:, 2] + intr.cx
        v = intr.fy * cam[:, 1] / cam[:, 2] + intr.cy
        ui = np.clip(np.rint(u).astype(int), 0, intr.width - 1)
        vi = np.clip(np.rint(v).astype(int), 0, intr.height - 1)
        scale = cam[:, 2] / intr.fx  # metres per pixel at the sphere
        ws = self.silhouette_weight * np.sqrt(len(pts) / len(c))
        d_here = sdf[vi, ui]
        if d_occ is not None:
            # depth order: a hand sphere over the occluder's pixels but in front of its
            # observed surface there (its near side more than ``order_margin`` in
            # front) would have been seen as skin: for it the occluder is not allowed,
            # and the silhouette term draws it sideways onto the hand's pixels (not
            # backwards: a depth push bent tune1's fingers, resting on the box, into
            # it).  Behind the surface the occluder hides it, as before
            z_occ = d_occ[vi, ui]
            ahead = (z_occ > 0) & (cam[:, 2] - rad < z_occ - self.order_margin)
            ahead &= (ui == np.rint(u)) & (vi == np.rint(v))  # in the image
            d_here = np.where(ahead, sdf_o[vi, ui], d_here)
        # sdf in metres at the sphere, plus rim * radius: > 0 when the disc leaves
        excess = d_here * scale + self.rim * rad
        active = excess > 0
        r_s = ws * np.where(active, excess, 0.0)
        res.append(r_s)
        r = np.concatenate(res)
        if not with_jacobian:
            return r, None
        unit = diff[rows, k] / np.maximum(dist[rows, k], 1e-9)[:, None]
        J_d = -np.einsum("ni,nid->nd", unit, Jc_all[k]) * sw[:, None]
        # d(u, v)/d(camera point), times metres-per-pixel: f/z * z/f = 1 (the change
        # of the metres-per-pixel factor itself is second order: left out)
        du = np.stack([np.ones_like(u), np.zeros_like(u), -cam[:, 0] / cam[:, 2]], 1)
        dv = np.stack([np.zeros_like(v), np.ones_like(v), -cam[:, 1] / cam[:, 2]], 1)
        g_u, g_v = gx[vi, ui], gy[vi, ui]
        if d_occ is not None:
            g_u, g_v = np.where(ahead, gx_o[vi, ui], g_u), np.where(ahead, gy_o[vi, ui], g_v)
        g = g_u[:, None] * du + g_v[:, None] * dv  # (S, 3) camera frame
        g_table = g @ R
        J_s = ws * np.einsum("si,sid->sd", g_table, Jc) * active[:, None]
        return r, np.vstack([J_d, J_s])

    def _lm(self, params: np.ndarray, obs: HandObservation, iterations: int, sil=None):
        sil = self._allowed(obs) if sil is None else sil
        prior_centre = params.copy()
        n = len(obs.points)
        prior = np.zeros(_N_DOF)
        prior[6:] = self.angle_prior
        mu = 1e-3
        r, J = self._residuals(params, obs, sil, True)
        cost = r @ r + self._prior_cost(params, prior_centre, prior)
        for _ in range(iterations):
            H = J.T @ J
            g = J.T @ r
            dang = params[7:] - prior_centre[7:]
            g[6:] += prior[6:] * dang
            H[np.diag_indices(_N_DOF)] += prior + mu * (np.diag(H) + 1e-9)
            step = -np.linalg.solve(H, g)
            cand = _retract(params, step)
            r2, _ = self._residuals(cand, obs, sil, False)
            cost2 = r2 @ r2 + self._prior_cost(cand, prior_centre, prior)
            if cost2 < cost:
                params, cost, mu = cand, cost2, max(mu / 3, 1e-6)
                r, J = self._residuals(params, obs, sil, True)
            else:
                mu *= 5
                if mu > 1e3:
                    break
        return params, cost / max(n, 1)

    @staticmethod
    def _prior_cost(params, centre, prior):
        d = params[7:] - centre[7:]
        return float(prior[6:] @ (d * d))

    # ------------------------------------------------------------ PSO
    def _pso(self, params: np.ndarray, obs: HandObservation):
        window = _tile_window(obs, params, self.geometry)
        n, rng = self.particles, self.rng
        spread = np.r_[np.full(3, 0.01), np.full(3, 0.1), np.full(20, 0.1)]
        x = rng.normal(0, 1, (n, _N_DOF)) * spread
        x[0] = 0.0  # the seed itself
        v = np.zeros_like(x)

        def f(xs):
            return tile_objective(_retract(params, xs), obs, self.geometry, window, self.tile)

        fx = f(x)
        best_x, best_f = x.copy(), fx.copy()
        g = int(np.argmin(fx))
        # constriction-factor PSO (Clerc & Kennedy 2002), as FORTH uses
        chi, c1, c2 = 0.7298, 2.05, 2.05
        for _ in range(self.generations):
            r1, r2 = rng.random(x.shape), rng.random(x.shape)
            v = chi * (v + c1 * r1 * (best_x - x) + c2 * r2 * (best_x[g] - x))
            x = x + v
            fx = f(x)
            better = fx < best_f
            best_x[better], best_f[better] = x[better], fx[better]
            g = int(np.argmin(best_f))
        return _retract(params, best_x[g]), float(best_f[g])

    # ------------------------------------------------------------ per frame
    def _predict(self) -> np.ndarray:
        """Constant velocity for the palm: position and (body-frame) rotation.

        The rotation matters as much as the position: turning a held object over
        (INVRT) spins the palm by up to ~15 degrees a frame about an axis through it,
        more than a local fit recovers from the last frame's pose.
        """
        p = self.params.copy()
        if self._prev is not None:
            p[:3] += self.params[:3] - self._prev[:3]
            q0, q1 = self._prev[3:7], self.params[3:7]
            dq = quat_multiply(q0 * [1.0, -1.0, -1.0, -1.0], q1)  # q0^-1 q1, body frame
            p[3:7] = quat_multiply(q1, dq)
        return clamp_params(p)

    def _seeds(self, object_motion) -> list[np.ndarray]:
        """Starting poses for this frame's fit: the constant-velocity prediction, the
        last pose (the prediction overshoots a sudden stop) and, when the object
        moved, the last pose carried along with it (a hand holding the object moves
        rigidly with it, and the object's ICP pose is far more accurate than the
        hand's own motion model on fast shakes and turns)."""
        seeds = [self._predict(), self.params.copy()]
        if object_motion is not None:
            R, t = object_motion
            carried = self.params.copy()
            carried[:3] = R @ self.params[:3] + t
            carried[3:7] = quat_multiply(matrix_to_quat(R), self.params[3:7])
            seeds.append(clamp_params(carried))
        return seeds

    def _seed_cost(self, params: np.ndarray, obs: HandObservation, sil) -> float:
        r, _ = self._residuals(params, obs, sil, False)
        return float(r @ r)

    def update(
        self,
        obs: HandObservation,
        arm_direction: np.ndarray | None = None,
        object_motion: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> HandEstimate:
        """Fit one frame.

        Parameters
        ----------
        obs : HandObservation
        arm_direction : ndarray, shape (3,), optional
            Unit vector from the forearm towards the hand (table frame), used only to
            initialise.
        object_motion : (R, t), optional
            The object's rigid motion since the previous frame in the table frame
            (``x -> R @ x + t``, R (3, 3), t (3,)), when it is tracked in both frames.
            The palm carried by it is one more seed of the fit (see :meth:`_seeds`);
            the seed that explains the observed points best is refined.

        Returns
        -------
        HandEstimate
        """
        n = len(obs.points)
        if n < self.min_points:
            self._lose()
            return HandEstimate(np.full(N_PARAMS, np.nan), True, np.inf, n)
        sil = self._allowed(obs)
        redetected = self.params is None
        unconfirmed = False
        recall = self._last_good is not None and self._lost_for <= self.recall_frames
        if redetected and not recall and self._cut_by_border(obs):
            # the image's border cuts the blob: part of the hand is out of view, and a
            # detection fits the whole model to the part in view (tune13: the hand
            # back from above the image fitted onto the wrist and forearm, 9-11 cm
            # off for 24 frames, every check passed).  No track starts here
            self._lose()
            return HandEstimate(np.full(N_PARAMS, np.nan), True, np.inf, n)
        if redetected:
            params, cost = self._detect(obs, arm_direction, sil)
            # a pose found in this frame's segmentation alone has nothing to agree
            # with yet: its frame is not reported (the track goes on from it and the
            # next frame's fit reports), unless the lost track's last pose, refitted
            # to this frame, lands within ``recall_distance`` of it (the track
            # recovered); the refit is kept when it explains the frame better
            unconfirmed = True
            if recall:
                p_r, c_r = self._lm(self._last_good, obs, 3 * self.iterations, sil)
                if c_r < cost:
                    params, cost = p_r, c_r
                unconfirmed = np.linalg.norm(params[:3] - p_r[:3]) > self.recall_distance
            if unconfirmed and self._cut_by_border(obs):
                # nor from a detection the recalled pose did not confirm
                explained, outside = self._quality(params, obs, sil)
                self._lose()
                return HandEstimate(
                    np.full(N_PARAMS, np.nan), True, float(cost), n, explained, outside, True, True
                )
            if self.size_search and self._size_base is None:
                # a provisional size from the first detection, on a narrow grid (its
                # basin may be wrong); the views below choose the size to keep
                self._size_base = self.geometry
                explained, outside = self._quality(params, obs, sil)
                if explained >= self.min_explained and outside <= self.max_outside:
                    params, cost, _ = self._fit_size(params, obs, PROVISIONAL_SIZE_FACTORS)
                    self._size_fitted = False
            self._since_detection = 0
        else:
            seeds = self._seeds(object_motion)
            seed = min(seeds, key=lambda s: self._seed_cost(s, obs, sil))
            params, cost = seed, 0.0
            if self.method in ("lm", "lm+pso"):
                params, cost = self._lm(seed, obs, self.iterations, sil)
            if self.method in ("pso", "lm+pso"):
                params, _ = self._pso(params, obs)
            self._since_detection += 1
            if self.redetect_every and self._since_detection >= self.redetect_every:
                self._since_detection = 0
                alt, alt_cost = self._detect(obs, None, sil, fingers=params, iterations=1)
                if alt_cost < 0.8 * cost:
                    params, cost, redetected = alt, alt_cost, True
        explained, outside = self._quality(params, obs, sil)
        lost = (
            cost > self.max_rms**2 or explained < self.min_explained or outside > self.max_outside
        )
        if lost:
            self._lose()
            return HandEstimate(
                np.full(N_PARAMS, np.nan), True, float(cost), n, explained, outside, redetected
            )
        restart = False  # the motion model restarts (a new size moves the palm)
        if self.size_search and not self._size_fitted and self._size_view_due():
            # the size from several tracked frames, refitted together once there
            # are ``size_views`` of them
            self._size_views.append((params, obs, sil))
            if len(self._size_views) >= self.size_views:
                self.geometry = self._size_base or self.geometry
                fitted, _, _ = self._fit_size_views(self._size_views)
                params, self._size_views, restart = fitted[-1], [], True
        self._prev = None if redetected or restart else self.params
        self.params = params
        self._last_good, self._lost_for = None, 0
        beyond = self._beyond(params, obs)
        if unconfirmed or beyond > self.max_beyond:
            return HandEstimate(
                np.full(N_PARAMS, np.nan),
                True,
                float(cost),
                n,
                explained,
                outside,
                redetected,
                unconfirmed,
                beyond,
            )
        return HandEstimate(
            params.copy(), False, float(cost), n, explained, outside, redetected, beyond=beyond
        )

    def _beyond(self, params: np.ndarray, obs: HandObservation) -> float:
        """Share of the palm's spheres (:data:`N_PALM_SPHERES`) of the fit ``params``
        (27,) whose centres project beyond the image or lie behind the camera."""
        centres, _ = self.geometry.spheres(params[None])
        cam = obs.table.to_camera(centres[0, :N_PALM_SPHERES])
        intr = obs.intr
        z = np.maximum(cam[:, 2], 1e-9)
        u = intr.fx * cam[:, 0] / z + intr.cx
        v = intr.fy * cam[:, 1] / z + intr.cy
        inside = (cam[:, 2] > 0) & (u >= -0.5) & (u < intr.width - 0.5)
        inside &= (v >= -0.5) & (v < intr.height - 0.5)
        return float(1.0 - inside.mean())

    def _size_view_due(self) -> bool:
        """Counts a tracked frame; True when it is one of the size search's views."""
        k = self._tracked_frames = self._tracked_frames + 1
        return k >= self.size_start and (k - self.size_start) % self.size_every == 0

    def _detect(self, obs, arm_direction, sil, fingers=None, iterations: int = 3):
        """The best LM fit (params, cost) from :func:`initial_guesses`.

        With ``fingers`` (27,), the guesses take its finger angles (a re-detection
        while tracking) and only the guess of lowest data cost is refined, by
        ``iterations`` times the per-frame LM iterations; otherwise every guess is.
        """
        guesses = initial_guesses(obs, arm_direction, self.geometry.scale)
        if fingers is not None:
            guesses[:, 7:] = fingers[7:]
            guesses = [min(guesses, key=lambda g: self._seed_cost(g, obs, sil))]
        best = None
        for guess in guesses:
            p, cost = self._lm(guess, obs, iterations * self.iterations, sil)
            if best is None or cost < best[1]:
                best = (p, cost)
        return best

    def _cut_by_border(self, obs: HandObservation) -> bool:
        """The hand's blob reaches the image's border: at least :attr:`border_pixels`
        of its pixels lie within :attr:`border_margin` pixels of an edge."""
        m, sk = self.border_margin, obs.skin
        n = sk[:m].sum() + sk[-m:].sum() + sk[m:-m, :m].sum() + sk[m:-m, -m:].sum()
        return bool(n >= self.border_pixels)

    def _quality(self, params: np.ndarray, obs: HandObservation, sil) -> tuple[float, float]:
        """(explained, outside) of :class:`HandEstimate` for a fit."""
        centres, radii = self.geometry.spheres(params[None])
        c = centres[0]
        d = np.linalg.norm(obs.points[:, None, :] - c[None], axis=2) - radii[None]
        explained = float(np.mean(np.abs(d.min(axis=1)) < self.explained_distance))
        if self.geometry.forearm:
            c = c[:-N_FOREARM]
        cam = obs.table.to_camera(c)
        intr = obs.intr
        # a centre beyond the image is judged at the nearest border pixel, as the
        # silhouette term of :meth:`_residuals` does: past a border the hand's blob
        # reaches, the hand goes on out of view (tune7: the fingers past the image's
        # bottom edge made 36 % of the spheres "outside", the track was dropped and
        # the re-detection slid the hand 9 cm up the arm, into view)
        u = np.clip(
            np.rint(intr.fx * cam[:, 0] / cam[:, 2] + intr.cx).astype(int), 0, intr.width - 1
        )
        v = np.clip(
            np.rint(intr.fy * cam[:, 1] / cam[:, 2] + intr.cy).astype(int), 0, intr.height - 1
        )
        dist = np.where(cam[:, 2] > 0, sil[0][v, u], np.inf)
        return explained, float(np.mean(dist > 2.0))
