"""Rigid object tracking: surface models of the built-in objects and point-to-plane ICP.

Each frame the observed object points (the blue mask, back-projected, in the table
frame) are registered to the object's surface model by point-to-plane ICP (Chen &
Medioni 1992; the linearised step of Low 2004) started from a constant-velocity
prediction, with

- only model points that face the camera as correspondences (the far side of a mug
  is a millimetre-close but wrong match for its handle);
- robust (Huber) weights and a correspondence distance that shrinks with the
  iterations;
- a Tikhonov prior pulling the step towards the prediction, strong about the symmetry
  axis of a rotationally symmetric object (that rotation is unobservable, and without
  the prediction the estimate spins about it, TRACKING.md);
- loss detection from the final inlier ratio and point count, and re-initialisation
  from the mask's centroid and principal axes (several orientation candidates, each
  refined by a short ICP, the best kept).

The tree over the model points is built once, in the object frame: each iteration
moves the observed points into the object frame instead of moving the model.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from ._geom import (
    matrix_to_quat,
    matrix_to_rotvec,
    quat_to_matrix,
    rot_x,
    rot_y,
    rot_z,
    rotvec_to_matrix,
)
from .scene import OBJECTS

__all__ = [
    "SurfaceModel",
    "surface_model",
    "mesh_model",
    "ObjectEstimate",
    "ObjectTracker",
    "ObjectView",
    "icp",
]


@dataclass(frozen=True)
class SurfaceModel:
    """Points and outward normals on an object's surface, in the object frame.

    Attributes
    ----------
    name : str
    points, normals : ndarray, shape (M, 3)
    symmetric : bool
        Rotationally symmetric about the object's z axis.
    rest_height : float
        Height of the origin above the table when the object stands on it.
    symmetries : ndarray, shape (K, 3, 3)
        The rotations (identity first) that map the surface onto itself among the
        half and quarter turns about the object axes; a box has four, so its
        orientation is only defined up to them.
    """

    name: str
    points: np.ndarray
    normals: np.ndarray
    symmetric: bool
    rest_height: float
    symmetries: np.ndarray = field(default_factory=lambda: np.eye(3)[None])

    def canonical(self, R: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
        """The equivalent of rotation ``R`` (3, 3) under :attr:`symmetries` that is
        nearest to ``reference`` (default: the identity)."""
        ref = np.eye(3) if reference is None else reference
        cands = R @ self.symmetries
        cos = (np.trace(np.swapaxes(cands, 1, 2) @ ref, axis1=1, axis2=2) - 1) / 2
        return cands[int(np.argmax(cos))]

    @property
    def radius(self) -> float:
        """Largest distance of a surface point from the origin."""
        return float(np.max(np.linalg.norm(self.points, axis=1)))


def _sample_part(kind: str, size: tuple, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Points and normals on one part, in its own frame, roughly ``spacing`` apart."""
    if kind == "cylinder":
        r, h = size
        n_around = max(int(np.ceil(2 * np.pi * r / spacing)), 8)
        n_up = max(int(np.ceil(h / spacing)), 2)
        th, z = np.meshgrid(
            np.linspace(0, 2 * np.pi, n_around, endpoint=False), np.linspace(-h / 2, h / 2, n_up)
        )
        side = np.stack([r * np.cos(th), r * np.sin(th), z], -1).reshape(-1, 3)
        side_n = side * np.array([1, 1, 0]) / r
        # caps on a sunflower (Vogel) spiral: even density without a grid's seams
        n_cap = max(int(np.pi * r * r / spacing**2), 4)
        k = np.arange(n_cap) + 0.5
        rad, ang = r * np.sqrt(k / n_cap), k * np.pi * (3 - np.sqrt(5))
        disc = np.stack([rad * np.cos(ang), rad * np.sin(ang)], -1)
        caps = [np.c_[disc, np.full(n_cap, s * h / 2)] for s in (-1, 1)]
        caps_n = [np.tile([0.0, 0.0, s], (n_cap, 1)) for s in (-1, 1)]
        return np.vstack([side, *caps]), np.vstack([side_n, *caps_n])
    if kind == "box":
        half = np.asarray(size) / 2
        pts, nrm = [], []
        for axis in range(3):
            a, b = [i for i in range(3) if i != axis]
            na = max(int(np.ceil(2 * half[a] / spacing)), 2)
            nb = max(int(np.ceil(2 * half[b] / spacing)), 2)
            ga, gb = np.meshgrid(
                np.linspace(-half[a], half[a], na), np.linspace(-half[b], half[b], nb)
            )
            for s in (-1, 1):
                p = np.zeros((ga.size, 3))
                p[:, a], p[:, b], p[:, axis] = ga.ravel(), gb.ravel(), s * half[axis]
                n = np.zeros_like(p)
                n[:, axis] = s
                pts.append(p)
                nrm.append(n)
        return np.vstack(pts), np.vstack(nrm)
    if kind == "torus":
        big, small = size
        nu = max(int(np.ceil(2 * np.pi * big / spacing)), 12)
        nv = max(int(np.ceil(2 * np.pi * small / spacing)), 8)
        u, v = np.meshgrid(
            np.linspace(0, 2 * np.pi, nu, endpoint=False),
            np.linspace(0, 2 * np.pi, nv, endpoint=False),
        )
        u, v = u.ravel(), v.ravel()
        # the ring lies in the xz plane (axis y), as the renderer draws it
        ring = np.stack([np.cos(u), np.zeros_like(u), np.sin(u)], -1)
        n = np.cos(v)[:, None] * ring + np.sin(v)[:, None] * np.array([0.0, 1.0, 0.0])
        return big * ring + small * n, n
    raise ValueError(f"unknown part kind {kind!r}")


def _inside_part(kind: str, size: tuple, p: np.ndarray, margin: float) -> np.ndarray:
    """Points ``p`` (N, 3), in the part's frame, strictly inside it by ``margin``."""
    if kind == "cylinder":
        r, h = size
        return (np.hypot(p[:, 0], p[:, 1]) < r - margin) & (np.abs(p[:, 2]) < h / 2 - margin)
    if kind == "box":
        return np.all(np.abs(p) < np.asarray(size) / 2 - margin, axis=1)
    big, small = size
    return (np.hypot(p[:, 0], p[:, 2]) - big) ** 2 + p[:, 1] ** 2 < (small - margin) ** 2


def surface_model(object_class: str, spacing: float = 0.004) -> SurfaceModel:
    """Sample the built-in model of ``object_class`` (:data:`tracking.scene.OBJECTS`).

    Points of one part that lie inside another (the mug handle's ends inside the
    body) are dropped: no camera can see them.

    Parameters
    ----------
    object_class : str
        One of OBJECT_CLASSES.
    spacing : float
        Approximate distance between neighbouring samples, metres.

    Returns
    -------
    SurfaceModel
    """
    if object_class not in OBJECTS:
        raise ValueError(f"unknown object class {object_class!r}; expected one of {list(OBJECTS)}")
    model = OBJECTS[object_class]
    frames = [
        (quat_to_matrix(np.asarray(part.rotation)), np.asarray(part.center)) for part in model.parts
    ]
    pts, nrm = [], []
    for part, (R, c) in zip(model.parts, frames, strict=True):
        p, n = _sample_part(part.kind, part.size, spacing)
        pts.append(p @ R.T + c)
        nrm.append(n @ R.T)
    points, normals = np.vstack(pts), np.vstack(nrm)
    hidden = np.zeros(len(points), bool)
    for part, (R, c) in zip(model.parts, frames, strict=True):
        hidden |= _inside_part(part.kind, part.size, (points - c) @ R, 1e-4)
    points, normals = points[~hidden], normals[~hidden]
    return SurfaceModel(
        object_class,
        points,
        normals,
        model.symmetric,
        model.rest_height,
        _symmetries(points, spacing),
    )


def _symmetries(points: np.ndarray, spacing: float) -> np.ndarray:
    """Half and quarter turns about the object axes that map ``points`` onto themselves."""
    tree = cKDTree(points)
    found = [np.eye(3)]
    for R in (rot_x(np.pi), rot_y(np.pi), rot_z(np.pi), rot_z(np.pi / 2), rot_z(-np.pi / 2)):
        if tree.query(points @ R.T)[0].max() < 0.75 * spacing:
            found.append(R)
    return np.stack(found)


def mesh_model(
    vertices: np.ndarray,
    faces: np.ndarray,
    name: str,
    spacing: float = 0.004,
    seed: int = 0,
) -> SurfaceModel:
    """Sample a triangle mesh's surface as a :class:`SurfaceModel`.

    The object frame is the mesh's own (metres). Points are drawn uniformly over the
    surface (triangles by area, then uniform barycentric coordinates), about one per
    ``spacing`` squared; normals are the triangles', oriented outwards by the sign of
    the enclosed volume (or, for an open mesh, away from the centroid). The resting
    height is the lowest vertex's depth below the origin (the object stands on it);
    the symmetries (rotation about z, half and quarter turns) are found by comparing
    the rotated samples with an independent second sample.

    Parameters
    ----------
    vertices : ndarray, shape (V, 3)
    faces : ndarray, shape (F, 3), int
    name : str
    spacing : float
        Approximate distance between samples, metres (200 to 20,000 points).
    seed : int

    Returns
    -------
    SurfaceModel
    """
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    cross = np.cross(b - a, c - a)
    area = 0.5 * np.linalg.norm(cross, axis=1)
    total = area.sum()
    rng = np.random.default_rng(seed)

    def sample(n: int) -> tuple[np.ndarray, np.ndarray]:
        tri = rng.choice(len(area), n, p=area / total)
        r1, r2 = rng.random(n), rng.random(n)
        s = np.sqrt(r1)
        w = np.stack([1 - s, s * (1 - r2), s * r2], axis=1)
        pts = w[:, :1] * a[tri] + w[:, 1:2] * b[tri] + w[:, 2:] * c[tri]
        return pts, cross[tri] / (2 * area[tri, None])

    n = int(np.clip(total / spacing**2, 200, 20_000))
    points, normals = sample(n)
    volume = np.einsum("ij,ij->", a, np.cross(b, c)) / 6
    extent = np.ptp(vertices, axis=0)
    if abs(volume) > 1e-3 * np.prod(np.maximum(extent, 1e-6)):
        normals = normals if volume > 0 else -normals
    else:  # open or inconsistently wound: away from the centroid
        normals = (
            normals
            * np.sign(np.einsum("ij,ij->i", normals, points - points.mean(0)) + 1e-12)[:, None]
        )
    other, _ = sample(n)
    tree = cKDTree(other)
    base = np.percentile(tree.query(points)[0], 97)

    def maps_onto_itself(R: np.ndarray) -> bool:
        return np.percentile(tree.query(points @ R.T)[0], 97) <= 1.5 * base

    symmetric = all(maps_onto_itself(rot_z(t)) for t in (0.4, 1.3, 2.9))
    turns = (rot_x(np.pi), rot_y(np.pi), rot_z(np.pi), rot_z(np.pi / 2), rot_z(-np.pi / 2))
    symmetries = np.stack([np.eye(3), *(R for R in turns if maps_onto_itself(R))])
    return SurfaceModel(
        name, points, normals, bool(symmetric), float(-vertices[:, 2].min()), symmetries
    )


@dataclass(frozen=True)
class ObjectEstimate:
    """One frame's object pose.

    Attributes
    ----------
    pose : ndarray, shape (7,)
        Position (table frame, metres) and quaternion (w, x, y, z); NaN when lost.
    lost : bool
    inlier_ratio : float
        Fraction of observed points within the inlier distance of the model.
    rmse : float
        Point-to-plane RMS residual of the inliers, metres.
    n_points : int
        Observed points used.
    reinitialised : bool
        The pose came from a fresh initialisation, not from tracking.
    """

    pose: np.ndarray
    lost: bool
    inlier_ratio: float
    rmse: float
    n_points: int
    reinitialised: bool = False


@dataclass(frozen=True)
class _IcpResult:
    R: np.ndarray
    p: np.ndarray
    inlier_ratio: float
    rmse: float


def icp(
    model: SurfaceModel,
    tree: cKDTree,
    observed: np.ndarray,
    camera_centre: np.ndarray,
    R0: np.ndarray,
    p0: np.ndarray,
    iterations: int = 15,
    max_distance: float = 0.02,
    min_distance: float = 0.006,
    inlier_distance: float = 0.005,
    prior: float = 1e-3,
    spin_prior: float = 0.0,
) -> _IcpResult:
    """Point-to-plane ICP of observed points to a surface model.

    Parameters
    ----------
    model : SurfaceModel
    tree : cKDTree
        Over ``model.points``.
    observed : ndarray, shape (N, 3)
        Observed surface points, table frame.
    camera_centre : ndarray, shape (3,)
        Table frame (for the visibility test).
    R0, p0 : ndarray, shapes (3, 3), (3,)
        Starting pose (object to table); also the prior's centre.
    iterations : int
    max_distance, min_distance : float
        Correspondence gate, shrinking linearly from the first to the second.
    inlier_distance : float
        Point-to-point distance that counts as an inlier in the final ratio.
    prior : float
        Tikhonov weight (per observed point) of the step towards the start, on
        translation (metres) and rotation (radians times the object's radius).
    spin_prior : float
        Extra weight on rotation about the object's z axis (symmetric objects).

    Returns
    -------
    _IcpResult
    """
    R, p = R0.copy(), p0.copy()
    n_obs = len(observed)
    scale = max(model.radius, 0.02)
    # accumulated step relative to the start, in the object frame, for the prior
    acc = np.zeros(6)
    # rotation steps move points by ~ radius * angle: weigh both halves alike
    reg = np.full(6, prior * n_obs)
    reg[:3] *= scale**2
    reg[2] += spin_prior * n_obs * scale**2
    gates = np.linspace(max_distance, min_distance, max(iterations, 1))
    for it in range(iterations):
        x = (observed - p) @ R  # object frame
        cam = (camera_centre - p) @ R
        dist, idx = tree.query(x, distance_upper_bound=gates[it])
        ok = np.isfinite(dist)
        if ok.sum() < 6:
            break
        xo, q, nrm = x[ok], model.points[idx[ok]], model.normals[idx[ok]]
        facing = np.einsum("ij,ij->i", nrm, xo - cam) < 0
        xo, q, nrm = xo[facing], q[facing], nrm[facing]
        if len(xo) < 6:
            break
        r = np.einsum("ij,ij->i", xo - q, nrm)
        J = np.hstack([np.cross(xo, nrm), nrm])  # d r / d (omega, v)
        # Huber weights, scale from the median absolute residual
        s = max(1.4826 * np.median(np.abs(r)), 5e-4)
        w = np.minimum(1.0, 1.5 * s / np.maximum(np.abs(r), 1e-12))
        H = (J * w[:, None]).T @ J + np.diag(reg)
        g = (J * w[:, None]).T @ r + reg * acc
        delta = -np.linalg.solve(H, g)
        acc += delta
        Rd = rotvec_to_matrix(delta[:3])
        R = R @ Rd.T
        p = p - R @ delta[3:]
        if np.linalg.norm(delta[:3]) < 1e-4 and np.linalg.norm(delta[3:]) < 1e-5:
            break
    R = _orthonormal(R)
    x = (observed - p) @ R
    dist, idx = tree.query(x)
    inl = dist < inlier_distance
    resid = np.einsum("ij,ij->i", x - model.points[idx], model.normals[idx])
    rmse = float(np.sqrt(np.mean(resid[inl] ** 2))) if inl.any() else np.inf
    return _IcpResult(R, p, float(inl.mean()) if n_obs else 0.0, rmse)


@dataclass(frozen=True)
class ObjectView:
    """A frame's depth, for :meth:`ObjectTracker.support`.

    Attributes
    ----------
    depth : ndarray, shape (H, W)
        Metres, 0 = no reading.
    intr : Intrinsics
    table : TableFrame
    tolerance : float
        Metres: an observed depth this much beyond a model point sees through it.
    """

    depth: np.ndarray
    intr: object
    table: object
    tolerance: float = 0.02


class ObjectTracker:
    """Frame-to-frame tracker of one rigid object.

    Parameters
    ----------
    model : SurfaceModel
    max_points : int
        Observed points per frame (subsampled evenly beyond this).
    min_points : int
        Fewer observed points and the object is lost.
    min_inlier_ratio : float
        Below this after ICP the object is lost (and re-initialised next frame).
    iterations : int
        ICP iterations per frame.
    seed : int
        For the subsampling.
    min_support : float
        With a :class:`ObjectView`, a pose whose camera-facing model surface falls
        on the object's (or an occluder's) pixels in under this share is doubted:
        the object is detected afresh from the frame and the better supported pose
        kept (:meth:`support`).
    """

    def __init__(
        self,
        model: SurfaceModel,
        max_points: int = 1200,
        min_points: int = 40,
        min_inlier_ratio: float = 0.6,
        iterations: int = 12,
        seed: int = 0,
        min_support: float = 0.8,
    ):
        self.model = model
        self.min_support = min_support
        self.tree = cKDTree(model.points)
        # the model's principal axis, for initial orientations from the observed one
        centred = model.points - model.points.mean(axis=0)
        self._axis = np.linalg.svd(centred, full_matrices=False)[2][0]
        self._centroid = model.points.mean(axis=0)
        self._yaws = [0.0] if model.symmetric else np.radians(np.arange(0, 360, 30))
        self.max_points = max_points
        self.min_points = min_points
        self.min_inlier_ratio = min_inlier_ratio
        self.iterations = iterations
        self.rng = np.random.default_rng(seed)
        self.R: np.ndarray | None = None
        self.p: np.ndarray | None = None
        self._prev: tuple[np.ndarray, np.ndarray] | None = None

    def reset(self, pose: np.ndarray | None = None) -> None:
        """Forget the track; with ``pose`` (7,) start from that known pose."""
        self._prev = None
        if pose is None:
            self.R = self.p = None
        else:
            self.R, self.p = (
                quat_to_matrix(np.asarray(pose[3:7], float)),
                np.asarray(pose[:3], float),
            )

    @property
    def pose(self) -> np.ndarray:
        """Current pose (7,), NaN if none."""
        if self.R is None:
            return np.full(7, np.nan)
        return np.concatenate([self.p, matrix_to_quat(self.R)])

    def _subsample(self, points: np.ndarray) -> np.ndarray:
        if len(points) <= self.max_points:
            return points
        return points[self.rng.choice(len(points), self.max_points, replace=False)]

    def _run(self, obs, cam, R0, p0, iterations, max_distance=0.02) -> _IcpResult:
        return icp(
            self.model,
            self.tree,
            obs,
            cam,
            R0,
            p0,
            iterations=iterations,
            max_distance=max_distance,
            spin_prior=1.0 if self.model.symmetric else 0.0,
        )

    def candidates(self, obs: np.ndarray, cam: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """Starting poses for (re-)initialisation from the observed points.

        The centroid of a visible surface lies in front of the object's centre, so it
        is pushed away from the camera by half the model's radius; orientations are
        upright ones at several yaws (the object standing on the table) plus the
        model's principal axis along the observed one, both ways, at several rolls.
        """
        m = obs.mean(axis=0)
        away = m - cam
        away /= np.linalg.norm(away)
        centre = m + away * 0.5 * min(self.model.radius, 0.06)
        rotations = [rot_z(y) for y in self._yaws]
        # the model's principal axis along the observed one, both ways, several rolls
        # (a lifted, tilted bottle or a hammer lying at any angle)
        _, _, vt = np.linalg.svd(obs - m, full_matrices=False)
        rolls = [0.0] if self.model.symmetric else np.radians(np.arange(0, 360, 90))
        for sign in (1.0, -1.0):
            align = _align(self._axis, sign * vt[0])
            rotations += [rotvec_to_matrix(vt[0] * r) @ align for r in rolls]
        # the model's centroid (not its origin: a hammer's head pulls it aside) goes
        # to the observed one
        out = [(R, centre - R @ self._centroid) for R in rotations]
        rest = [(rot_z(y), np.r_[m[:2], self.model.rest_height]) for y in self._yaws]
        if abs(centre[2] - self.model.rest_height) < 0.03:
            out += [(R, p - R @ self._centroid * np.array([1, 1, 0])) for R, p in rest]
        return out

    def _score(self, res: _IcpResult, view: ObjectView | None = None) -> float:
        """Inlier ratio minus 50 x RMSE (capped at 1 cm), plus the support with a view."""
        score = res.inlier_ratio - 50.0 * min(res.rmse, 0.01)
        return score + (self.support(res.R, res.p, view) if view is not None else 0.0)

    def _initialise(
        self, obs: np.ndarray, cam: np.ndarray, view: ObjectView | None = None
    ) -> _IcpResult:
        coarse = obs[:: max(len(obs) // 300, 1)]
        best = None
        for R0, p0 in self.candidates(obs, cam):
            res = self._run(coarse, cam, R0, p0, 10, max_distance=0.04)
            score = self._score(res, view)
            if best is None or score > best[0]:
                best = (score, res)
        res = best[1]
        res = self._run(obs, cam, res.R, res.p, 20)
        # of the poses a symmetric box cannot tell apart, report the most upright
        R = self.model.canonical(res.R)
        return _IcpResult(R, res.p, res.inlier_ratio, res.rmse)

    def support(self, R: np.ndarray, p: np.ndarray, view: ObjectView) -> float:
        """Share of the model's camera-facing surface points at pose (R (3, 3), p (3,))
        that the frame's depth does not see through (free space): the observed depth
        at the point's pixel is missing, nearer (an occluder: the hand) or within
        ``view.tolerance`` beyond the point; points out of view count as supported.

        The data term of ICP only asks that observed points lie on the model; a box
        half hidden by the hand fits its visible half anywhere along its length with
        every point an inlier (tune1: 28 mm off, inlier ratio 1.0).  The table seen
        where the model's surface would be says it is not there.
        """
        pts = self.model.points @ R.T + p
        normals = self.model.normals @ R.T
        facing = np.einsum("ij,ij->i", normals, view.table.pose.center - pts) > 0
        if not facing.any():
            return 0.0
        cam = view.table.to_camera(pts[facing])
        intr = view.intr
        z = np.maximum(cam[:, 2], 1e-6)
        u = np.rint(intr.fx * cam[:, 0] / z + intr.cx).astype(int)
        v = np.rint(intr.fy * cam[:, 1] / z + intr.cy).astype(int)
        inside = (u >= 0) & (u < intr.width) & (v >= 0) & (v < intr.height) & (cam[:, 2] > 0)
        ok = np.ones(len(u), bool)  # out of view: not evidence against the pose
        d = view.depth[v[inside], u[inside]]
        ok[inside] = (d <= 0) | (d <= cam[inside, 2] + view.tolerance)
        return float(ok.mean())

    def update(
        self, observed: np.ndarray, camera_centre: np.ndarray, view: ObjectView | None = None
    ) -> ObjectEstimate:
        """Track one frame.

        Parameters
        ----------
        observed : ndarray, shape (N, 3)
            The object's observed surface points, table frame.
        camera_centre : ndarray, shape (3,)
            Table frame.
        view : ObjectView, optional
            The frame's pixels where the object may be seen: with it, a tracked pose
            whose model surface is not supported by them (:meth:`support`) competes
            with a fresh detection.

        Returns
        -------
        ObjectEstimate
        """
        obs = self._subsample(np.asarray(observed, float))
        n = len(obs)
        if n < self.min_points:
            self.reset()
            return ObjectEstimate(np.full(7, np.nan), True, 0.0, np.inf, n)
        reinit = self.R is None
        if reinit:
            res = self._initialise(obs, camera_centre, view)
        else:
            # constant-velocity prediction
            R0, p0 = self.R, self.p
            if self._prev is not None:
                Rp, pp = self._prev
                # the last frame's turn in the object's own frame, without its spin
                # about the object's z axis: a mug whose handle is out of sight turns
                # freely about it, and a spin carried on from frame to frame never
                # stops (tune14: the mug standing on the table went on turning,
                # 20-180 degrees off); re-orthonormalised: the product amplifies
                # round-off frame by frame
                w = matrix_to_rotvec(_orthonormal(Rp.T @ self.R))
                w[2] = 0.0
                R0 = _orthonormal(self.R @ rotvec_to_matrix(w))
                p0 = 2 * self.p - pp
            res = self._run(obs, camera_centre, R0, p0, self.iterations)
            if res.inlier_ratio < self.min_inlier_ratio:
                # the prediction may have overshot a sudden stop: try the last pose
                alt = self._run(obs, camera_centre, self.R, self.p, self.iterations)
                if alt.inlier_ratio > res.inlier_ratio:
                    res = alt
            if res.inlier_ratio < self.min_inlier_ratio:
                res = self._initialise(obs, camera_centre, view)
                reinit = True
            elif view is not None and self.support(res.R, res.p, view) < self.min_support:
                alt = self._initialise(obs, camera_centre, view)
                if alt.inlier_ratio >= self.min_inlier_ratio and self._score(
                    alt, view
                ) > self._score(res, view):
                    res, reinit = alt, True
        lost = res.inlier_ratio < self.min_inlier_ratio
        if lost:
            self.reset()
            return ObjectEstimate(np.full(7, np.nan), True, res.inlier_ratio, res.rmse, n, reinit)
        self._prev = None if reinit else (self.R, self.p)
        self.R, self.p = res.R, res.p
        return ObjectEstimate(self.pose, False, res.inlier_ratio, res.rmse, n, reinit)


def _orthonormal(m: np.ndarray) -> np.ndarray:
    """The rotation nearest to ``m`` (3, 3) (polar decomposition by SVD)."""
    u, _, vt = np.linalg.svd(m)
    return u @ vt


def _align(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector ``a`` to unit vector ``b``, (3, 3)."""
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(np.dot(a, b))
    if s < 1e-9:
        if c > 0:
            return np.eye(3)
        # opposite: half a turn about any axis perpendicular to a
        perp = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        return rotvec_to_matrix(perp / np.linalg.norm(perp) * np.pi)
    return rotvec_to_matrix(axis / s * np.arctan2(s, c))
