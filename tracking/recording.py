"""Recording folders (DATA_FORMAT.md, "RGB-D recordings"): ``recording.yaml``, the frame
lists and the frames, validated once, here, before any tracking.

Every problem raises :class:`tracking.errors.RecordingError` with the file (and the
field or frame) named in the message and carried as attributes. Values that are
possible but unlikely for an RGB-D camera (a focal length that gives a field of view
outside 20-130 degrees, a depth unit outside 0.05-10 mm) are accepted with a warning
that names the field, since a recording whose every frame is lost because of them
would otherwise end without a word.
"""

from __future__ import annotations

import math
import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml

from .camera import CameraPose, Intrinsics
from .errors import RecordingError
from .mesh import TriangleMesh, read_ply
from .scene import OBJECT_CLASSES

__all__ = ["RecordingError", "Recording", "read_recording", "load_frame"]

_EXPONENT = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+$")
_FRAME_NAME = re.compile(r"^(\d+)\.(png|jpg|jpeg)$", re.IGNORECASE)
#: ``recording.yaml`` is a few lines; anything this big is not one.
_MAX_META_BYTES = 1 << 20
_KNOWN_KEYS = ("fps", "camera", "depth_scale", "chessboard", "object", "hand", "table_to_camera")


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
    table_to_camera : CameraPose or None
        The extrinsics given in ``recording.yaml`` (then no chessboard is needed).
    mesh : TriangleMesh or None
        ``object.ply``, in metres, when the folder has one.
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
    table_to_camera: CameraPose | None = None
    mesh: TriangleMesh | None = None

    def __len__(self) -> int:
        return len(self.color)


def _meta_error(path: Path, key: str, what: str) -> RecordingError:
    return RecordingError(f"{path}: '{key}': {what}", path, key)


def _number(d: dict, key: str, path: Path, where: str, low: float, high: float) -> float:
    """``d[key]``, a real number in ``[low, high]``, or a RecordingError naming
    ``where + key``."""
    v = d.get(key)
    if isinstance(v, str) and _EXPONENT.match(v):
        v = float(v)  # YAML 1.2's 1.0e300, which PyYAML (YAML 1.1) reads as a string
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise _meta_error(path, f"{where}{key}", f"expected a number, got {v!r}")
    if not low <= v <= high:
        raise _meta_error(
            path, f"{where}{key}", f"expected a number in [{low:g}, {high:g}], got {v!r}"
        )
    return float(v)


def _integer(d: dict, key: str, path: Path, where: str, low: int, high: int) -> int:
    v = d.get(key)
    if isinstance(v, float) and v.is_integer():
        v = int(v)  # 320.0 is 320; 320.7 is refused below
    if isinstance(v, bool) or not isinstance(v, int) or not low <= v <= high:
        raise _meta_error(
            path, f"{where}{key}", f"expected a whole number in [{low}, {high}], got {v!r}"
        )
    return v


def _fov_degrees(focal: float, size: int) -> float:
    return math.degrees(2 * math.atan(size / (2 * focal)))


def _intrinsics(cam, path: Path) -> Intrinsics:
    """``camera:``, checked: whole-pixel sizes, focal lengths giving a field of view
    of 1-179 degrees (warning outside 20-130), the principal point within one image
    size of the image (warning outside it)."""
    if not isinstance(cam, dict):
        raise _meta_error(path, "camera", "expected {fx, fy, cx, cy, width, height}")
    width = _integer(cam, "width", path, "camera.", 1, 100_000)
    height = _integer(cam, "height", path, "camera.", 1, 100_000)
    focal = {}
    for key, size in (("fx", width), ("fy", height)):
        # field of view 1 to 179 degrees: f = size / (2 tan(fov / 2))
        low, high = (
            size / (2 * math.tan(math.radians(89.5))),
            size / (2 * math.tan(math.radians(0.5))),
        )
        f = _number(cam, key, path, "camera.", round(low, 3), round(high, 1))
        fov = _fov_degrees(f, size)
        if not 20 <= fov <= 130:
            warnings.warn(
                f"{path}: 'camera.{key}' = {f:g} px gives a field of view of {fov:.1f} degrees "
                f"across {size} px; RGB-D cameras have 45-90 (Kinect: fx = 525 at 640 px); "
                "is it off by a factor of 10?",
                stacklevel=3,
            )
        focal[key] = f
    ratio = focal["fx"] / focal["fy"]
    if not 1 / 1.1 <= ratio <= 1.1:
        warnings.warn(
            f"{path}: 'camera.fx' = {focal['fx']:g} and 'camera.fy' = {focal['fy']:g} differ by a "
            f"factor of {max(ratio, 1 / ratio):.3g}; RGB-D cameras have square pixels (fx = fy "
            "within a few %)",
            stacklevel=3,
        )
    centre = {}
    for key, size in (("cx", width), ("cy", height)):
        c = _number(cam, key, path, "camera.", -size, 2 * size)
        if not 0 <= c <= size:
            warnings.warn(
                f"{path}: 'camera.{key}' = {c:g} lies outside the image (0 to {size} px); "
                f"the principal point is normally near its centre ({(size - 1) / 2:g})",
                stacklevel=3,
            )
        centre[key] = c
    return Intrinsics(focal["fx"], focal["fy"], centre["cx"], centre["cy"], width, height)


def _chessboard(board, path: Path) -> tuple[tuple[int, int], float]:
    if not isinstance(board, dict):
        raise _meta_error(path, "chessboard", "expected {inner_corners: [9, 6], square: 0.025}")
    corners = board.get("inner_corners")
    if (
        not isinstance(corners, list)
        or len(corners) != 2
        or not all(isinstance(c, int) and not isinstance(c, bool) and 1 < c <= 100 for c in corners)
    ):
        raise _meta_error(
            path, "chessboard.inner_corners", f"expected [columns, rows], got {corners!r}"
        )
    square = board.get("square")
    if isinstance(square, int | float) and not isinstance(square, bool) and 1 < square <= 1000:
        raise _meta_error(
            path, "chessboard.square", f"expected metres, got {square!r} (millimetres?)"
        )
    return (corners[0], corners[1]), _number(board, "square", path, "chessboard.", 0.001, 1.0)


def _table_to_camera(value, path: Path) -> CameraPose:
    """``table_to_camera``: a 4 x 4 rigid transform in metres, table frame to camera
    frame, with the camera above the table."""
    key = "table_to_camera"
    try:
        M = np.array(value, dtype=float)
    except (TypeError, ValueError):
        M = None
    if (
        M is None
        or M.shape != (4, 4)
        or not isinstance(value, list)
        or any(
            isinstance(x, bool | str)
            for row in value
            for x in (row if isinstance(row, list) else [row])
        )
    ):
        raise _meta_error(
            path, key, f"expected a 4 x 4 matrix (4 rows of 4 numbers), got {value!r}"
        )
    if not np.all(np.isfinite(M)):
        raise _meta_error(path, key, "expected finite numbers")
    if not np.allclose(M[3], (0, 0, 0, 1), atol=1e-9):
        raise _meta_error(path, key, f"the last row must be [0, 0, 0, 1], got {M[3].tolist()}")
    R, t = M[:3, :3], M[:3, 3]
    # hand-typed rotations carry a few decimals: accept them to 1e-3, then orthonormalise
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-3) or np.linalg.det(R) <= 0:
        raise _meta_error(path, key, "the upper-left 3 x 3 block must be a rotation")
    if np.linalg.norm(t) > 100:
        raise _meta_error(path, key, f"translation {t.tolist()} is over 100 m: metres expected")
    u, _, vt = np.linalg.svd(R)
    pose = CameraPose(u @ vt, t)
    if pose.center[2] <= 0:
        raise _meta_error(
            path,
            key,
            f"puts the camera below the table (z = {pose.center[2]:.3f} m in the table frame, "
            "which has z up)",
        )
    return pose


def _read_meta(path: Path) -> dict:
    try:
        size = path.stat().st_size
        if size > _MAX_META_BYTES:
            raise RecordingError(
                f"{path}: {size} bytes; expected a small YAML file of settings", path
            )
        data = path.read_bytes()
    except OSError as e:
        raise RecordingError(f"{path}: cannot read ({e.strerror or e})", path) from None
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise RecordingError(
            f"{path}: not UTF-8 text (byte {data[e.start]:#04x} at offset {e.start})", path
        ) from None
    try:
        meta = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise RecordingError(f"{path}: not valid YAML ({e})", path) from None
    except RecursionError:
        raise RecordingError(f"{path}: YAML nested too deeply", path) from None
    if not isinstance(meta, dict):
        raise RecordingError(f"{path}: expected a mapping of settings", path)
    unknown = sorted(str(k) for k in meta if k not in _KNOWN_KEYS)
    if unknown:
        warnings.warn(
            f"{path}: unknown setting(s) {unknown} ignored (known: {list(_KNOWN_KEYS)})",
            stacklevel=3,
        )
    return meta


def _frame_files(folder: Path, sub: str) -> list[Path]:
    """The frame files of ``folder/sub``, index = frame number, in O(number of files):
    one file per frame number, numbered from 0 without gaps."""
    d = folder / sub
    if not d.is_dir():
        raise RecordingError(f"{d}: missing folder of {sub} frames", d)
    found: dict[int, Path] = {}
    for p in d.iterdir():
        m = _FRAME_NAME.match(p.name)
        if not m:
            continue
        n = int(m.group(1))
        if n in found:
            a, b = sorted((found[n].name, p.name))
            raise RecordingError(f"{d}: frame {n} has two files, {a} and {b}; keep one", d / b)
        found[n] = p
    if not found:
        raise RecordingError(f"{d}: no frames (expected 000000.png, 000001.png, ...)", d)
    count = len(found)
    present = np.zeros(count + 1, bool)  # which of 0..count are there; count never is
    for n in found:
        if n < count:
            present[n] = True
    first = int(np.argmin(present))
    if first < count:
        largest = max(found)
        raise RecordingError(
            f"{d / f'{first:06d}.png'}: frame {first} is missing (frames are numbered from 0 "
            f"without gaps; {largest + 1 - count} missing up to the last, {found[largest].name})",
            d / f"{first:06d}.png",
        )
    return [found[i] for i in range(count)]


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
        Missing folder or file, malformed or non-UTF-8 ``recording.yaml``, a field of
        the wrong type or out of range (naming it), two files for one frame, gaps in
        the frame numbering or different colour and depth frame counts.

    Warns
    -----
    UserWarning
        Unknown settings; intrinsics or a depth unit that no RGB-D camera has (naming
        the field).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise RecordingError(f"{folder}: not a recording folder", folder)
    path = folder / "recording.yaml"
    meta = _read_meta(path)
    intr = _intrinsics(meta.get("camera"), path)
    fps = _number(meta, "fps", path, "", 0.1, 1000.0) if "fps" in meta else 30.0
    scale = _number(meta, "depth_scale", path, "", 1e-6, 1.0) if "depth_scale" in meta else 0.001
    if not 5e-5 <= scale <= 0.01:
        warnings.warn(
            f"{path}: 'depth_scale' = {scale:g} m a depth unit; RGB-D cameras store "
            "0.1-1 mm (0.0001-0.001)",
            stacklevel=2,
        )
    corners, square = _chessboard(
        meta.get("chessboard", {"inner_corners": [9, 6], "square": 0.025}), path
    )
    given = meta.get("table_to_camera")
    extrinsics = None if given is None else _table_to_camera(given, path)
    obj = meta.get("object")
    if not isinstance(obj, str) or obj not in OBJECT_CLASSES:
        raise _meta_error(path, "object", f"expected one of {list(OBJECT_CLASSES)}, got {obj!r}")
    hand = meta.get("hand", "right")
    if hand not in ("right", "left"):
        raise _meta_error(path, "hand", f"expected 'right' or 'left', got {hand!r}")
    color, depth = _frame_files(folder, "color"), _frame_files(folder, "depth")
    if len(color) != len(depth):
        short, n = ("depth", len(depth)) if len(depth) < len(color) else ("color", len(color))
        raise RecordingError(
            f"{folder / short / f'{n:06d}.png'}: frame {n} is missing "
            f"(color has {len(color)} frames, depth {len(depth)})",
            folder / short / f"{n:06d}.png",
        )
    mesh = _object_mesh(folder / "object.ply") if (folder / "object.ply").exists() else None
    return Recording(
        folder, fps, intr, scale, corners, square, obj, hand, color, depth, extrinsics, mesh
    )


def _object_mesh(path: Path) -> TriangleMesh:
    """``object.ply`` in metres: a mesh over 1 m across is taken to be in millimetres
    (a hand-held object is not that big) and scaled, with a warning; one under 5 mm
    is refused."""
    mesh = read_ply(path)
    size = float(np.ptp(mesh.vertices, axis=0).max())
    if size > 1.0:
        warnings.warn(
            f"{path}: the mesh is {size:g} units across; DATA_FORMAT.md asks for metres and "
            f"a hand-held object is under 1 m: read as millimetres ({size / 1000:g} m)",
            stacklevel=3,
        )
        mesh = TriangleMesh(mesh.vertices / 1000, mesh.faces)
    elif size < 0.005:
        raise RecordingError(
            f"{path}: the mesh is {size:g} m across; expected an object's size in metres", path
        )
    return mesh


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
        raise RecordingError(f"{cpath} (frame {t}): unreadable image", cpath)
    raw = cv2.imread(str(dpath), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise RecordingError(f"{dpath} (frame {t}): unreadable image", dpath)
    if raw.dtype != np.uint16 or raw.ndim != 2:
        kind = f"{raw.dtype}" + (f" with {raw.shape[2]} channels" if raw.ndim == 3 else "")
        raise RecordingError(
            f"{dpath} (frame {t}): depth must be a 16-bit one-channel PNG, got {kind}", dpath
        )
    want = (rec.intr.height, rec.intr.width)
    for path, img in ((cpath, bgr), (dpath, raw)):
        if img.shape[:2] != want:
            raise RecordingError(
                f"{path} (frame {t}): {img.shape[1]}x{img.shape[0]} pixels, but recording.yaml's "
                f"camera is {want[1]}x{want[0]}",
                path,
            )
    return np.ascontiguousarray(bgr[..., ::-1]), raw.astype(np.float64) * rec.depth_scale
