"""The RGB-D tracker: a recording folder in, DATA_FORMAT.md feature columns out.

Pipeline per recording (DATA_FORMAT.md, "RGB-D recordings"):

1. read and validate ``recording.yaml`` and the frame lists;
2. the table frame from the chessboard in the first frames (the detection with the
   lowest reprojection error of the first ``calibration_frames``; if the board is
   covered in all of them, of a dozen frames spread over the rest, with a warning);
3. per frame: blue-object and skin masks gated to points above the table (skin by a
   colour model of the user's hand fitted to the first frame that shows it,
   :class:`tracking.segmentation.SkinModel`); the object by ICP
   (:class:`tracking.objects.ObjectTracker`), then the hand by the model-based fit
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
import re
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml

from ._geom import quat_to_matrix, sign_continuous
from .calibration import CalibrationError, TableFrame, calibrate_table
from .camera import Intrinsics, backproject
from .hand_model import HandGeometry, finger_slice
from .hand_tracker import HandTracker, observe_hand
from .objects import ObjectTracker, surface_model
from .scene import (
    FINGER_COLUMNS,
    HAND_ORIENTATION,
    HAND_POSITION,
    OBJECT_CLASSES,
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


class RecordingError(ValueError):
    """A recording folder breaks DATA_FORMAT.md; the message names the file and frame."""


#: Hand-fit budgets by name (keyword arguments of :class:`HandTracker`).
HAND_BUDGETS: dict[str, dict] = {
    "fast": {"method": "lm", "iterations": 6},
    "default": {"method": "lm", "iterations": 12},
    "accurate": {"method": "lm+pso", "iterations": 12, "particles": 24, "generations": 10},
}

_FRAME_NAME = re.compile(r"^(\d+)\.(png|jpg|jpeg)$", re.IGNORECASE)


@dataclass(frozen=True)
class Recording:
    """A validated recording folder.

    Attributes
    ----------
    folder : Path
    fps : float
    intr : Intrinsics
    depth_scale : float
        Metres per depth unit.
    inner_corners : (int, int)
    square : float
    object_class : str
    hand : str
        ``right`` or ``left``.
    color, depth : list of Path
        Frame files, index = frame number.
    """

    folder: Path
    fps: float
    intr: Intrinsics
    depth_scale: float
    inner_corners: tuple[int, int]
    square: float
    object_class: str
    hand: str
    color: list[Path]
    depth: list[Path]

    def __len__(self) -> int:
        return len(self.color)


def _meta_error(path: Path, key: str, what: str) -> RecordingError:
    return RecordingError(f"{path}: '{key}': {what}")


def _number(d: dict, key: str, path: Path, where: str, positive: bool = True) -> float:
    v = d.get(key)
    if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v):
        raise _meta_error(path, f"{where}{key}", f"expected a number, got {v!r}")
    if positive and v <= 0:
        raise _meta_error(path, f"{where}{key}", f"must be positive, got {v!r}")
    return float(v)


def _frame_files(folder: Path, sub: str) -> list[Path]:
    d = folder / sub
    if not d.is_dir():
        raise RecordingError(f"{d}: missing folder of {sub} frames")
    found = {}
    for p in d.iterdir():
        m = _FRAME_NAME.match(p.name)
        if m:
            found[int(m.group(1))] = p
    if not found:
        raise RecordingError(f"{d}: no frames (expected 000000.png, 000001.png, ...)")
    missing = sorted(set(range(max(found) + 1)) - set(found))
    if missing:
        raise RecordingError(
            f"{d / f'{missing[0]:06d}.png'}: frame {missing[0]} is missing "
            f"(frames are numbered from 0 without gaps; {len(missing)} missing)"
        )
    return [found[i] for i in range(len(found))]


def read_recording(folder: str | os.PathLike) -> Recording:
    """Read and validate a recording folder's metadata and frame lists.

    Parameters
    ----------
    folder : path

    Returns
    -------
    Recording

    Raises
    ------
    RecordingError
        Missing folder or file, malformed ``recording.yaml``, gaps in the frame
        numbering or different colour and depth frame counts.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise RecordingError(f"{folder}: not a recording folder")
    path = folder / "recording.yaml"
    try:
        meta = yaml.safe_load(path.read_text())
    except OSError as e:
        raise RecordingError(f"{path}: cannot read ({e.strerror or e})") from None
    except yaml.YAMLError as e:
        raise RecordingError(f"{path}: not valid YAML ({e})") from None
    if not isinstance(meta, dict):
        raise RecordingError(f"{path}: expected a mapping of settings")
    cam = meta.get("camera")
    if not isinstance(cam, dict):
        raise _meta_error(path, "camera", "expected {fx, fy, cx, cy, width, height}")
    fx, fy = (_number(cam, k, path, "camera.") for k in ("fx", "fy"))
    cx, cy = (_number(cam, k, path, "camera.", positive=False) for k in ("cx", "cy"))
    width, height = (int(_number(cam, k, path, "camera.")) for k in ("width", "height"))
    fps = _number(meta, "fps", path, "") if "fps" in meta else 30.0
    scale = _number(meta, "depth_scale", path, "") if "depth_scale" in meta else 0.001
    board = meta.get("chessboard", {"inner_corners": [9, 6], "square": 0.025})
    corners = board.get("inner_corners") if isinstance(board, dict) else None
    if (
        not isinstance(corners, list)
        or len(corners) != 2
        or not all(isinstance(c, int) and c > 1 for c in corners)
    ):
        raise _meta_error(
            path, "chessboard.inner_corners", f"expected [columns, rows], got {corners!r}"
        )
    square = _number(board, "square", path, "chessboard.")
    obj = meta.get("object")
    if obj not in OBJECT_CLASSES:
        raise _meta_error(path, "object", f"expected one of {list(OBJECT_CLASSES)}, got {obj!r}")
    hand = meta.get("hand", "right")
    if hand not in ("right", "left"):
        raise _meta_error(path, "hand", f"expected 'right' or 'left', got {hand!r}")
    color, depth = _frame_files(folder, "color"), _frame_files(folder, "depth")
    if len(color) != len(depth):
        short, n = ("depth", len(depth)) if len(depth) < len(color) else ("color", len(color))
        raise RecordingError(
            f"{folder / short / f'{n:06d}.png'}: frame {n} is missing "
            f"(color has {len(color)} frames, depth {len(depth)})"
        )
    if (folder / "object.ply").exists():
        warnings.warn(
            f"{folder / 'object.ply'}: meshes are not supported yet; using the built-in "
            f"{obj} model",
            stacklevel=2,
        )
    return Recording(
        folder,
        fps,
        Intrinsics(fx, fy, cx, cy, width, height),
        scale,
        (int(corners[0]), int(corners[1])),
        square,
        obj,
        hand,
        color,
        depth,
    )


def load_frame(rec: Recording, t: int) -> tuple[np.ndarray, np.ndarray]:
    """Frame ``t``'s colour and depth, validated.

    Returns
    -------
    rgb : ndarray, shape (H, W, 3), uint8
    depth : ndarray, shape (H, W), float
        Metres, 0 = no reading.

    Raises
    ------
    RecordingError
        Unreadable image, depth not 16-bit, or a size other than the camera's.
    """
    cpath, dpath = rec.color[t], rec.depth[t]
    bgr = cv2.imread(str(cpath), cv2.IMREAD_COLOR)
    if bgr is None:
        raise RecordingError(f"{cpath} (frame {t}): unreadable image")
    raw = cv2.imread(str(dpath), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise RecordingError(f"{dpath} (frame {t}): unreadable image")
    if raw.dtype != np.uint16 or raw.ndim != 2:
        kind = f"{raw.dtype}" + (f" with {raw.shape[2]} channels" if raw.ndim == 3 else "")
        raise RecordingError(
            f"{dpath} (frame {t}): depth must be a 16-bit one-channel PNG, got {kind}"
        )
    want = (rec.intr.height, rec.intr.width)
    for path, img in ((cpath, bgr), (dpath, raw)):
        if img.shape[:2] != want:
            raise RecordingError(
                f"{path} (frame {t}): {img.shape[1]}x{img.shape[0]} pixels, but recording.yaml's "
                f"camera is {want[1]}x{want[0]}"
            )
    return np.ascontiguousarray(bgr[..., ::-1]), raw.astype(np.float64) * rec.depth_scale


def _best_board(rec: Recording, frames) -> TableFrame | None:
    """The chessboard detection with the lowest reprojection error among ``frames``."""
    best = None
    for t in frames:
        rgb, _ = load_frame(rec, t)
        try:
            tf = calibrate_table(rgb, rec.intr, rec.inner_corners, rec.square, rec.color[t])
        except CalibrationError:
            continue
        if best is None or tf.reprojection_error < best.reprojection_error:
            best = tf
    return best


def _calibrate(rec: Recording, frames: int, later_frames: int = 12) -> TableFrame:
    """The table frame from the first ``frames`` frames or, if the board is covered in
    all of them, from ``later_frames`` frames spread over the rest of the recording
    (the camera does not move, so any frame that shows the board will do; a failed
    detection costs ~0.5 s at 640 x 480, hence only a sample of frames)."""
    first = min(frames, len(rec))
    best = _best_board(rec, range(first))
    if best is None and first < len(rec):
        later = np.unique(np.linspace(first, len(rec) - 1, later_frames).round().astype(int))
        best = _best_board(rec, later)
        if best is not None:
            warnings.warn(
                f"{rec.color[0]}: the chessboard is covered in the first {first} frame(s); "
                "the table frame comes from a later frame",
                stacklevel=3,
            )
    if best is None:
        raise CalibrationError(
            f"{rec.color[0]}: no {max(rec.inner_corners)} x {min(rec.inner_corners)} chessboard "
            f"found in the first {first} frame(s) nor in {later_frames} later ones; the board "
            "must be fully visible at the start"
        )
    return best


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
    folder: str | os.PathLike,
    progress: Callable[[int, int], None] | None = None,
    hand_budget: str | dict = "default",
    hand_scale: float | str = "auto",
    calibration_frames: int = 5,
    track_hand: bool = True,
) -> dict[str, np.ndarray]:
    """Track a recording folder into DATA_FORMAT.md feature columns.

    Parameters
    ----------
    folder : path
        A recording folder (DATA_FORMAT.md, "RGB-D recordings").
    progress : callable(done, total), optional
        Called after each frame.
    hand_budget : str or dict
        A name of :data:`HAND_BUDGETS` or keyword arguments of :class:`HandTracker`.
    hand_scale : float or "auto"
        Size of the fitted hand relative to the built-in model; ``"auto"`` (default)
        chooses it when the hand is first found (:meth:`HandTracker.fit_size`).
    calibration_frames : int
        How many first frames may show the chessboard (later frames are searched,
        with a warning, when none of these does).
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
        No chessboard in the first frames nor in a sample of the later ones.
    """
    rec = read_recording(folder)
    if isinstance(hand_budget, str):
        if hand_budget not in HAND_BUDGETS:
            raise ValueError(
                f"hand_budget must be one of {list(HAND_BUDGETS)}, got {hand_budget!r}"
            )
        hand_budget = HAND_BUDGETS[hand_budget]
    _check_hand_scale(hand_scale)
    table = _calibrate(rec, calibration_frames)
    tracker = FrameTracker(
        rec.intr, table, rec.object_class, rec.hand, hand_budget, hand_scale, track_hand
    )
    T = len(rec)
    hand = np.full((T, 27), np.nan)
    obj = np.full((T, 7), np.nan)
    for t in range(T):
        hand[t], obj[t] = tracker.step(*load_frame(rec, t))
        if progress is not None:
            progress(t + 1, T)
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
    ):
        self.intr, self.table = intr, table
        self.objects = ObjectTracker(surface_model(object_class))
        _check_hand_scale(hand_scale)
        auto = hand_scale == "auto"
        self.hands = HandTracker(
            HandGeometry(scale=1.0 if auto else float(hand_scale), side=hand_side),
            **{"size_search": auto, **(hand_budget or {})},
        )
        self.track_hand = track_hand
        self.rng = np.random.default_rng(0)
        self._last_object: np.ndarray | None = None
        self.adapt_skin = adapt_skin
        self.skin_model: SkinModel | None = None

    def _skin(self, rgb: np.ndarray, gate: np.ndarray) -> np.ndarray:
        """The hand's pixels: the fitted skin model's largest blob above the table, or
        the fixed box's until a frame shows enough of the hand to fit the model."""
        if self.skin_model is None:
            blob = largest_blobs(open_close(skin_mask(rgb), 0, 1) & gate, 1, 30)
            if self.adapt_skin:
                self.skin_model = SkinModel.fit(rgb, blob)
            if self.skin_model is None:
                return blob
        return largest_blobs(open_close(self.skin_model.mask(rgb), 0, 1) & gate, 1, 30)

    def step(self, rgb: np.ndarray, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Track one frame: RGB (H, W, 3) uint8 and depth (H, W) metres.

        Returns
        -------
        hand : ndarray, shape (27,)
        object_pose : ndarray, shape (7,)
            Table frame; NaN where lost.
        """
        intr, table = self.intr, self.table
        gate = depth_gate(depth, intr, table)
        blue = open_close(blue_mask(rgb), 1, 0) & gate
        pts, _ = backproject(depth, intr, largest_blobs(blue, 1, 15))
        obj = self.objects.update(table.to_table(pts), table.pose.center).pose
        hand = np.full(27, np.nan)
        if self.track_hand:
            skin = self._skin(rgb, gate)
            occluder = cv2.dilate(blue.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
            obs = observe_hand(depth, skin, occluder, intr, table, rng=self.rng)
            arm = None
            if self.hands.params is None:
                arm = _arm_direction(depth, gate & ~blue, skin, intr, table)
            hand = self.hands.update(obs, arm, _rigid_motion(self._last_object, obj)).params
        self._last_object = obj
        return hand, obj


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
