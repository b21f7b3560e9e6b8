"""The RGB-D tracker: a recording folder in, DATA_FORMAT.md feature columns out.

Pipeline per recording (DATA_FORMAT.md, "RGB-D recordings"):

1. read and validate ``recording.yaml`` and the frame lists;
2. the table frame: ``table_to_camera`` from ``recording.yaml`` when given, else the
   chessboard in the first ``calibration_frames`` frames (one second) combined
   (:func:`tracking.calibration.calibrate_from_frames`: their median, then each, with
   two detectors at two scales); if the board is covered in all of them, in a dozen
   frames spread over the rest, with a warning; warnings when the board's distance
   by its corners and by its depth disagree (wrong intrinsics or square) or when
   the object is lost in every frame;
3. per frame: blue-object and skin masks gated to points above the table (skin by a
   colour model of the user's hand fitted to the first frame that shows it,
   :class:`tracking.segmentation.SkinModel`); the object by ICP
   (:class:`tracking.objects.ObjectTracker`) against ``object.ply``'s surface when
   the folder has one (:func:`tracking.objects.mesh_model`), else the built-in
   model of its class, a pose the frame's depth sees through competing with a
   fresh detection (:meth:`tracking.objects.ObjectTracker.support`); then the hand
   by the model-based fit
   (:class:`tracking.hand_tracker.HandTracker`) with the object as an occluder and
   the object's motion since the last frame as a prediction of a holding hand's;
4. the columns: palm position and quaternion, the index/middle/ring angles, object
   position and quaternion, all in the table frame, NaN where lost, quaternions made
   sign-continuous over time.

Every problem with the input raises :class:`RecordingError` naming the file (and the
frame); a frame where the hand or the object cannot be found is not an error.
"""

from __future__ import annotations

import os
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from ._geom import matrix_to_quat, quat_to_matrix, sign_continuous
from .calibration import CalibrationError, TableFrame, calibrate_from_frames
from .camera import CameraPose, Intrinsics, backproject
from .hand_model import HandGeometry, finger_slice
from .hand_tracker import HandTracker, allowed_region, observe_hand
from .objects import ObjectTracker, ObjectView, SurfaceModel, mesh_model, surface_model
from .recording import Recording, RecordingError, load_frame, read_recording
from .scene import (
    FINGER_COLUMNS,
    HAND_ORIENTATION,
    HAND_POSITION,
    OBJECT_ORIENTATION,
    OBJECT_POSITION,
    REPORTED_FINGERS,
)
from .segmentation import (
    SkinModel,
    blue_mask,
    depth_gate,
    largest_blobs,
    open_close,
    skin_mask,
)

__all__ = [
    "RecordingError",
    "Recording",
    "read_recording",
    "load_frame",
    "HAND_BUDGETS",
    "track_recording",
    "FrameTracker",
    "features_from_poses",
    "write_features_csv",
]


#: Hand-fit budgets by name (keyword arguments of :class:`HandTracker`).
HAND_BUDGETS: dict[str, dict] = {
    "fast": {"method": "lm", "iterations": 6},
    "default": {"method": "lm", "iterations": 12},
    "accurate": {"method": "lm+pso", "iterations": 12, "particles": 24, "generations": 10},
}


def _calibrate(rec: Recording, frames: int, later_frames: int = 12) -> TableFrame:
    """The table frame: ``table_to_camera`` from ``recording.yaml`` if given; else the
    chessboard in the first ``frames`` frames combined
    (:func:`tracking.calibration.calibrate_from_frames`) or, if it is covered in all
    of them, in ``later_frames`` frames spread over the rest of the recording (the
    camera does not move, so any frame that shows the board will do; a failed
    detection costs up to ~1 s at 640 x 480, hence only a sample of frames)."""
    if rec.table_to_camera is not None:
        table = TableFrame(rec.table_to_camera, rec.inner_corners, rec.square)
        _check_given_extrinsics(rec, table, load_frame(rec, 0)[1])
        return table
    first = min(frames, len(rec))
    later = np.unique(np.linspace(first, len(rec) - 1, later_frames).round().astype(int))
    tried = []
    for ts in (range(first), later[(later >= first) & (later < len(rec))]):
        if len(ts) == 0:
            continue
        loaded = [load_frame(rec, t) for t in ts]
        try:
            table = calibrate_from_frames(
                [rgb for rgb, _ in loaded],
                rec.intr,
                rec.inner_corners,
                rec.square,
                [rec.color[t] for t in ts],
            )
        except CalibrationError as e:
            tried.append(e.detail)
            continue
        if tried:
            warnings.warn(
                f"{rec.color[0]}: the chessboard is covered in the first {first} frame(s); "
                "the table frame comes from later frames",
                stacklevel=3,
            )
        depth = np.median(np.stack([d for _, d in loaded]), axis=0)
        _check_board_distance(rec, table, depth, rec.color[ts[0]])
        return table
    raise CalibrationError.at(
        rec.color[0],
        f"{'; later: '.join(tried)}; the board must be fully visible at the start, or "
        "recording.yaml must give 'table_to_camera' (DATA_FORMAT.md)",
    )


def _check_given_extrinsics(rec: Recording, table: TableFrame, depth: np.ndarray) -> None:
    """Warn when under 10 % of the first frame's depth pixels lie within 2 cm of the
    table plane that ``table_to_camera`` gives: the table, which fills much of the
    view, is not where it says (an inverted matrix, millimetres), and every frame
    would be lost."""
    pts, _ = backproject(depth, rec.intr, depth > 0)
    if len(pts) < 100:
        return

    def on_table(pose: CameraPose) -> float:
        return float(np.mean(np.abs(pose.to_table(pts)[:, 2]) < 0.02))

    share = on_table(table.pose)
    if share < 0.1:
        inverse = CameraPose(table.pose.R.T, -table.pose.R.T @ table.pose.t)
        hint = " (its inverse fits: camera_to_table given?)" if on_table(inverse) >= 0.1 else ""
        warnings.warn(
            f"{rec.folder / 'recording.yaml'}: 'table_to_camera' puts the table where only "
            f"{share:.0%} of {rec.depth[0]}'s depth pixels are (within 2 cm){hint}; it should "
            "map table-frame points (metres, z up) to camera-frame points",
            stacklevel=4,
        )


def _check_board_distance(
    rec: Recording, table: TableFrame, depth: np.ndarray, source: Path
) -> None:
    """Warn when the board's distance by its corners (which scales with ``camera.fx``
    and ``chessboard.square``) and by its depth pixels (``depth_scale``) disagree by
    more than 15 %: one of those fields is wrong and every frame would be lost."""
    long, short = table.inner_corners
    grid = np.zeros((short * long, 3))
    grid[:, 0] = np.tile(np.arange(long), short) * table.square
    grid[:, 1] = np.repeat(np.arange(short), long) * table.square
    cam = table.to_camera(grid)
    u = np.round(cam[:, 0] / cam[:, 2] * rec.intr.fx + rec.intr.cx).astype(int)
    v = np.round(cam[:, 1] / cam[:, 2] * rec.intr.fy + rec.intr.cy).astype(int)
    inside = (u >= 0) & (u < rec.intr.width) & (v >= 0) & (v < rec.intr.height)
    measured = depth[v[inside], u[inside]]
    ok = measured > 0
    if ok.sum() < 5:
        return
    ratio = float(np.median(measured[ok] / cam[inside][ok, 2]))
    if 1 / 1.15 <= ratio <= 1.15:
        return
    warnings.warn(
        f"{rec.folder / 'recording.yaml'}: the chessboard in {source} is "
        f"{np.median(measured[ok]):.3g} m from the camera by its depth pixels but "
        f"{np.median(cam[inside][ok, 2]):.3g} m by its corners (a factor of {ratio:.3g}); one of "
        f"'camera.fx' = {rec.intr.fx:g}, 'camera.fy' = {rec.intr.fy:g}, 'chessboard.square' = "
        f"{rec.square:g} or 'depth_scale' = {rec.depth_scale:g} is wrong, and the hand and the "
        "object will be lost",
        stacklevel=4,
    )


def _arm_direction(depth, rgb_fg, skin, intr, table) -> np.ndarray | None:
    """Unit vector from the forearm towards the hand (table frame), from the
    non-skin foreground touching the hand blob (the sleeve); None if not seen."""
    ring = cv2.dilate(skin.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
    contact = ring & rgb_fg & ~skin
    if contact.sum() < 5:
        return None
    a, _ = backproject(depth, intr, contact)
    h, _ = backproject(depth, intr, skin)
    if len(a) == 0 or len(h) == 0:
        return None
    d = table.to_table(h).mean(0) - table.to_table(a).mean(0)
    norm = np.linalg.norm(d)
    return d / norm if norm > 1e-6 else None


def track_recording(
    folder: str | os.PathLike | Recording,
    progress: Callable[[int, int], None] | None = None,
    hand_budget: str | dict = "default",
    hand_scale: float | str = "auto",
    calibration_frames: int | None = None,
    track_hand: bool = True,
) -> dict[str, np.ndarray]:
    """Track a recording folder into DATA_FORMAT.md feature columns.

    Parameters
    ----------
    folder : path or Recording
        A recording folder (DATA_FORMAT.md, "RGB-D recordings"), or the
        :class:`Recording` that :func:`read_recording` returned for it (not read,
        nor warned about, twice).
    progress : callable(done, total), optional
        Called after each frame.
    hand_budget : str or dict
        A name of :data:`HAND_BUDGETS` or keyword arguments of :class:`HandTracker`.
    hand_scale : float or "auto"
        Size of the fitted hand relative to the built-in model; ``"auto"`` (default)
        chooses it when the hand is first found (:meth:`HandTracker.fit_size`).
    calibration_frames : int, optional
        How many first frames may show the chessboard; default one second's worth
        (the board must be visible in the first second, DATA_FORMAT.md). Later
        frames are searched, with a warning, when none of these does.
    track_hand : bool
        False leaves the hand columns NaN (object tracking only: camera rate).

    Returns
    -------
    dict of str -> ndarray
        ``frame`` (T,) int; every float column of FEATURE_COLUMNS, (T,) with NaN where
        lost; ``object`` (T,) of str.

    Raises
    ------
    RecordingError
        Malformed folder, metadata or frame (naming the file and frame).
    CalibrationError
        No ``table_to_camera`` and no chessboard in the first frames nor in a sample
        of the later ones (the message says what was tried).

    Warns
    -----
    UserWarning
        Implausible intrinsics or extrinsics (naming the fields), a board covered at
        the start, or the object or the hand lost in every frame.
    """
    rec = folder if isinstance(folder, Recording) else read_recording(folder)
    if isinstance(hand_budget, str):
        if hand_budget not in HAND_BUDGETS:
            raise ValueError(
                f"hand_budget must be one of {list(HAND_BUDGETS)}, got {hand_budget!r}"
            )
        hand_budget = HAND_BUDGETS[hand_budget]
    _check_hand_scale(hand_scale)
    if calibration_frames is None:
        calibration_frames = max(1, round(rec.fps))
    table = _calibrate(rec, calibration_frames)
    model = None
    if rec.mesh is not None:
        model = mesh_model(rec.mesh.vertices, rec.mesh.faces, rec.object_class)
    tracker = FrameTracker(
        rec.intr,
        table,
        rec.object_class,
        rec.hand,
        hand_budget,
        hand_scale,
        track_hand,
        object_model=model,
    )
    T = len(rec)
    hand = np.full((T, 27), np.nan)
    obj = np.full((T, 7), np.nan)
    for t in range(T):
        hand[t], obj[t] = tracker.step(*load_frame(rec, t))
        if progress is not None:
            progress(t + 1, T)
    lost = [
        name
        for name, cols, tracked in (("object", obj, True), ("hand", hand, track_hand))
        if tracked and np.isnan(cols[:, 0]).all()
    ]
    if lost:
        warnings.warn(
            f"{rec.folder}: the {' and the '.join(lost)} lost in every frame; check "
            f"recording.yaml's 'camera' (fx = {rec.intr.fx:g}, fy = {rec.intr.fy:g}), "
            f"'depth_scale' ({rec.depth_scale:g}), 'object' ({rec.object_class})"
            + (" and 'table_to_camera'" if rec.table_to_camera is not None else ""),
            stacklevel=2,
        )
    return features_from_poses(hand, obj, rec.object_class)


class FrameTracker:
    """Object + hand tracking of one camera's frames, once the table is known.

    Parameters
    ----------
    intr : Intrinsics
    table : TableFrame
    object_class : str
    hand_side : {"right", "left"}
    hand_budget : dict
        Keyword arguments of :class:`HandTracker`.
    hand_scale : float or "auto"
        Size of the fitted hand relative to the built-in model; ``"auto"`` chooses it
        when the hand is first found (:meth:`HandTracker.fit_size`).
    track_hand : bool
    adapt_skin : bool
        Fit a colour model of the user's skin (:class:`SkinModel`) to the first frame
        where the fixed YCrCb box finds the hand, and segment with it from then on
        (TRACKING.md); False keeps the box.
    object_model : SurfaceModel, optional
        The object's surface (:func:`tracking.objects.mesh_model` of ``object.ply``);
        default the built-in model of ``object_class``.
    carry_frames : int
        For up to this many frames in a row, an object the frame does not show (too
        few points, or ICP lost it) keeps a pose the depth does not contradict: where
        it was, or carried by the hand's motion since the last frame (a salt shaker
        grasped from the top disappears in the hand while it is lifted and turned
        over: lost in 43 % of ``sprinkle_03``'s frames).  Of the two, the one whose
        camera-facing surface the depth sees through less
        (:meth:`tracking.objects.ObjectTracker.support`) is kept when at least
        :attr:`ObjectTracker.min_support` of it is supported; else the object is lost.
        0 (default): never.  Off because recognition reads the carried poses worse
        than the missing ones: through tracked frames of 8 test sequences in tune1,
        tune4, tune7 and tune19's scenes (``python -m tracking.recognition_check``),
        carry_frames=60 took the object lost from 6.9 % to 0 % of frames
        (``sprinkle_03``: 42 % -> 0 %) but the task accuracy from 91.0 % to 72.7 % and
        the primitive's from 83.9 % to 80.9 %: ``sprinkle_03``, its shaker carried
        through the grasp, lift and put-back, was no longer recognised as sprinkling
        (its frames' task 98.5 % -> 0 % right).
    """

    def __init__(
        self,
        intr: Intrinsics,
        table: TableFrame,
        object_class: str,
        hand_side: str = "right",
        hand_budget: dict | None = None,
        hand_scale: float | str = 1.0,
        track_hand: bool = True,
        adapt_skin: bool = True,
        object_model: SurfaceModel | None = None,
        carry_frames: int = 0,
    ):
        self.intr, self.table = intr, table
        self.carry_frames = carry_frames
        self._hidden_for = 0
        self._grip: tuple[np.ndarray, np.ndarray] | None = None
        self._lifted = False
        # a hidden object moves with a palm whose centre is within its radius plus
        # this (metres) of the object's: a palm's thickness and a finger's length
        self.carry_grip = 0.05
        self.objects = ObjectTracker(object_model or surface_model(object_class))
        _check_hand_scale(hand_scale)
        auto = hand_scale == "auto"
        self.hands = HandTracker(
            HandGeometry(scale=1.0 if auto else float(hand_scale), side=hand_side, forearm=True),
            **{"size_search": auto, **(hand_budget or {})},
        )
        self.track_hand = track_hand
        self.rng = np.random.default_rng(0)
        self._last_object: np.ndarray | None = None  # reported (seen or carried)
        self._last_seen: np.ndarray | None = None  # the ICP's (NaN: not seen)
        self.adapt_skin = adapt_skin
        self.skin_model: SkinModel | None = None
        #: the last frame's hand fit (:class:`HandEstimate`), None before the first
        self.last_hand = None
        #: CPU seconds spent so far on the object (segmentation + ICP) and on the hand
        self.cpu = {"object": 0.0, "hand": 0.0}

    def _skin(self, rgb: np.ndarray, gate: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The hand's pixels: the fitted skin model's largest blob above the table, or
        the fixed box's until a frame shows enough of the hand to fit the model; and
        the skin-coloured pixels before the depth gate (H, W) bool."""
        if self.skin_model is None:
            colour = open_close(skin_mask(rgb), 0, 1)
            blob = largest_blobs(colour & gate, 1, 30)
            if self.adapt_skin:
                self.skin_model = SkinModel.fit(rgb, blob)
            if self.skin_model is None:
                return blob, colour
        colour = open_close(self.skin_model.mask(rgb), 0, 1)
        return largest_blobs(colour & gate, 1, 30), colour

    def step(self, rgb: np.ndarray, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Track one frame: RGB (H, W, 3) uint8 and depth (H, W) metres.

        Returns
        -------
        hand : ndarray, shape (27,)
        object_pose : ndarray, shape (7,)
            Table frame; NaN where lost.
        """
        intr, table = self.intr, self.table
        t0 = time.process_time()
        gate = depth_gate(depth, intr, table)
        blue = open_close(blue_mask(rgb), 1, 0) & gate
        pts, _ = backproject(depth, intr, largest_blobs(blue, 1, 15))
        view = ObjectView(depth, intr, table)
        est = self.objects.update(table.to_table(pts), table.pose.center, view)
        obj = est.pose
        t1 = time.process_time()
        self.cpu["object"] += t1 - t0
        hand = np.full(27, np.nan)
        palm_before = None if self.hands.params is None else self.hands.params[:7].copy()
        if self.track_hand:
            skin, colour = self._skin(rgb, gate)
            occluder = cv2.dilate(blue.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
            allowed = allowed_region(skin, colour, occluder, depth)
            obs = observe_hand(depth, skin, occluder, intr, table, rng=self.rng, allowed=allowed)
            arm = None
            if self.hands.params is None:
                arm = _arm_direction(depth, gate & ~blue, skin, intr, table)
            # the object's motion between two frames that saw it (not a pose the hand
            # itself carried, :meth:`_hidden_object`)
            motion = _rigid_motion(self._last_seen, obj)
            self.last_hand = self.hands.update(obs, arm, motion)
            hand = self.last_hand.params
        t2 = time.process_time()
        self.cpu["hand"] += t2 - t1
        if est.lost and self.carry_frames:
            palm_after = None if self.hands.params is None else self.hands.params[:7]
            obj = self._hidden_object(view, palm_before, palm_after)
            self.cpu["object"] += time.process_time() - t2
        else:
            self._hidden_for = 0
        self._last_seen = est.pose
        self._last_object = obj
        return hand, obj

    def _hidden_object(self, view: ObjectView, palm_before, palm_after) -> np.ndarray:
        """The pose (7,) of an object this frame does not show (:attr:`carry_frames`),
        or NaN.

        Two candidates: where it was (the last pose reported), and that pose carried
        rigidly by the palm (its pose in the palm's frame kept from the last frame it
        stood still in, so the hand track's frame-to-frame errors do not add up).
        The depth rarely tells them apart (a salt shaker inside the hand is hidden
        either way), so the carried one is taken when the palm grips the object
        (its centre within the object's radius plus :attr:`carry_grip` of the palm)
        and it is not pushed down towards or into the table (a hand closing on an
        object from above would push it through); else where it was.  Once carried
        back down onto the table it stays there: the hand rising from it lets go.  Either must pass the depth's check
        (:meth:`tracking.objects.ObjectTracker.support` at least
        :attr:`ObjectTracker.min_support`).  ``palm_before`` and ``palm_after`` (7,)
        are the hand's track in the last frame and this one (None without one).
        """
        last = self._last_object
        lost = np.full(7, np.nan)
        if last is None or not np.all(np.isfinite(last)) or self._hidden_for >= self.carry_frames:
            self._hidden_for, self._grip = 0, None
            return lost
        model = self.objects.model
        if self._hidden_for == 0:  # the last frame saw the object: its pose in the palm
            self._grip = None if palm_before is None else _in_palm(palm_before, last)
            self._lifted = False
        R0 = quat_to_matrix(last[3:7])
        candidates = [(R0, last[:3])]
        grip = self._grip
        if grip is not None and palm_after is not None:
            if np.linalg.norm(grip[1]) < model.radius + self.carry_grip:
                Rp = quat_to_matrix(palm_after[3:7])
                R, p = Rp @ grip[0], palm_after[:3] + Rp @ grip[1]
                low = (model.points @ R.T + p)[:, 2].min()
                rest = (model.points @ R0.T + last[:3])[:, 2].min()
                if self._lifted and low < 0.01:
                    # carried back down onto the table: put back, resting on it, and
                    # the hand that rises from it now lets go (tune1, sprinkle_03:
                    # carried 5 cm up)
                    candidates.insert(0, (R, p - [0.0, 0.0, low]))
                    self._grip = None
                elif low >= min(rest, 0.01) - 0.001:
                    # (not pushed down into the table by a hand closing on it)
                    candidates.insert(0, (R, p))
        ok = [self.objects.support(R, p, view) >= self.objects.min_support for R, p in candidates]
        if not any(ok):
            self._hidden_for, self._grip = 0, None
            return lost
        k = ok.index(True)
        R, p = candidates[k]
        pose = np.concatenate([p, matrix_to_quat(R)])
        if k < len(candidates) - 1 and (model.points @ R.T + p)[:, 2].min() > 0.02:
            self._lifted = True
        if k == len(candidates) - 1 and palm_after is not None and self._grip is not None:
            # it stays where it was while the hand moves about it (reaching for it,
            # closing on it): the grip that will carry it is the latest one
            self._grip = _in_palm(palm_after, pose)
        # the next frame's ICP starts from it once the object shows again
        self.objects.reset(pose)
        self._hidden_for += 1
        return pose


def _in_palm(palm: np.ndarray, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Object pose (7,) in the frame of the palm (7,): rotation (3, 3), position (3,)."""
    Rp = quat_to_matrix(palm[3:7])
    return Rp.T @ quat_to_matrix(pose[3:7]), Rp.T @ (pose[:3] - palm[:3])


def _check_hand_scale(hand_scale) -> None:
    if hand_scale != "auto" and (
        isinstance(hand_scale, bool | str)
        or not isinstance(hand_scale, int | float)
        or not 0.5 <= hand_scale <= 2.0
    ):
        raise ValueError(f"hand_scale must be 'auto' or a number in [0.5, 2], got {hand_scale!r}")


def _rigid_motion(before: np.ndarray | None, after: np.ndarray):
    """The motion ``(R, t)`` taking object pose ``before`` (7,) to ``after`` (7,), in
    the table frame (``x -> R @ x + t``); None when either pose is missing."""
    if before is None or not (np.all(np.isfinite(before)) and np.all(np.isfinite(after))):
        return None
    R0, R1 = quat_to_matrix(before[3:7]), quat_to_matrix(after[3:7])
    R = R1 @ R0.T
    return R, after[:3] - R @ before[:3]


def features_from_poses(hand: np.ndarray, obj: np.ndarray, object_class: str) -> dict:
    """DATA_FORMAT columns from hand parameters (T, 27) and object poses (T, 7)."""
    T = len(hand)
    out: dict[str, np.ndarray] = {"frame": np.arange(T)}
    for i, c in enumerate(HAND_POSITION):
        out[c] = hand[:, i]
    for i, c in enumerate(HAND_ORIENTATION):
        out[c] = sign_continuous(hand[:, 3:7])[:, i]
    cols = iter(FINGER_COLUMNS)
    for f in REPORTED_FINGERS:
        s = finger_slice(f)
        for j in range(4):
            out[next(cols)] = hand[:, s.start + j]
    for i, c in enumerate(OBJECT_POSITION):
        out[c] = obj[:, i]
    for i, c in enumerate(OBJECT_ORIENTATION):
        out[c] = sign_continuous(obj[:, 3:7])[:, i]
    out["object"] = np.array([object_class] * T)
    return out


def write_features_csv(
    features: dict[str, np.ndarray], path: str | os.PathLike, overwrite: bool = False
) -> Path:
    """Write tracked columns as a DATA_FORMAT.md CSV, atomically (temporary file, then
    ``os.replace``), so an interrupted run never leaves a half-written file.

    Parameters
    ----------
    features : dict of str -> ndarray
        As returned by :func:`track_recording`.
    path : path
        Ending in ``.csv``.
    overwrite : bool
        Replace an existing file; default False raises FileExistsError.

    Returns
    -------
    Path
    """
    from .io import write_sequence  # validates the table as a reader would

    return write_sequence(path, features, overwrite=overwrite)
