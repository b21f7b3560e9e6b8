"""Named render settings for measuring the tracker on scenes it was not built on.

Each :class:`RenderSetting` is one recording: a task performed by the world of
:mod:`tracking.world` (mirrored for a left hand, :func:`mirror_trajectory`), drawn with
a hand the tracker does not share (:class:`tracking.drawn_hand.DrawnHand`: its own
proportions, tapered phalanges, thenar pad, forearm and sleeve; size and skin tone
varied), seen by a camera placed per recording (distance 0.7-1.1 m, elevation 40-65
degrees, 320 x 240 or 640 x 480) under its own light, through a Kinect-like depth
sensor (:class:`tracking.render.KinectSensor`: disparity noise and quantisation,
projector shadows, 3-9 % missing depth).  The held object occludes the fingers
wherever the task puts it in front of them.

The settings come in disjoint groups (DESIGN.md, "Evaluating across worlds"):
:data:`TUNING_SETTINGS`, on which every choice of the tracker may be made, and
:data:`REPORT_SETTINGS` (``fresh9``-``fresh16``), never used for a decision, whose
figures are the ones reported; :data:`SEEN_FRESH_SETTINGS` (``fresh1``-``fresh8``)
and :data:`USED_REPORT_SETTINGS` are earlier report groups, which stopped being
independent when their failures chose tuning settings.  All are drawn from the
same ranges by different seeds; each has left and right hands at both resolutions.
Four of the ten first tuning settings are drawn at the near end of the camera's
ranges (0.70-0.76 m, 40-48 degrees), which the other six left uncovered, six more
(tune11-16) at the corners the ten left thin, and five (tune17-21) in the regimes
of the first fresh group's failures (:data:`_MODES`).

:func:`offset_errors` scores a tracked sequence against the truth after the best
constant offsets (issue 15): a palm-centre convention is a constant offset in the
palm frame and an axes convention a constant rotation, neither of which the
tracker's features depend on.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ._geom import matrix_to_quat, quat_to_matrix
from .camera import KINECT, CameraPose, project
from .drawn_hand import DrawnHand
from .hand_model import REPORTED_COLUMNS
from .render import KinectSensor, Lighting, RenderedFrame, Renderer, default_camera
from .scene import TASKS, Trajectory

__all__ = [
    "RenderSetting",
    "TUNING_SETTINGS",
    "REPORT_SETTINGS",
    "SEEN_FRESH_SETTINGS",
    "USED_REPORT_SETTINGS",
    "GROUPS",
    "SETTINGS",
    "mirror_trajectory",
    "setting_trajectory",
    "render_setting",
    "out_of_view",
    "offset_errors",
    "SettingResult",
    "run_setting",
]

#: The mirror plane of left-handed performances, x = this (table frame, metres): the
#: middle of the work area, so that the mirrored task stays in front of the camera.
MIRROR_X = 0.5

# skin albedos (RGB, 0..1) from light to dark, which the settings interpolate
_SKIN_LIGHT = np.array([0.93, 0.70, 0.58])
_SKIN_DARK = np.array([0.42, 0.26, 0.18])


@dataclass(frozen=True)
class RenderSetting:
    """One rendered recording's scene.

    Attributes
    ----------
    name : str
    role : {"tuning", "report", "used"}
        ``"used"``: a former report group that informed a decision
        (:data:`USED_REPORT_SETTINGS`).
    task : str
    task_seed : int
        Seed of :func:`tracking.world.simulate_task`.
    side : {"right", "left"}
    hand_scale : float
        The drawn hand's size (0.92-1.08).
    skin : float
        Skin tone, 0 = light to 1 = dark.
    width : int
        320 (320 x 240) or 640 (640 x 480).
    distance, elevation, azimuth : float
        Camera placement (metres, degrees) about the work area's centre.
    lighting : Lighting
    sensor : KinectSensor
    sleeve_rgb : (float, float, float)
    seed : int
        Sensor noise and the drawn hand's finger lengths.
    object_class, grasp : str, optional
        The task's object and grasp (:func:`tracking.world.simulate_task`); default
        drawn from ``task_seed`` with the rest of the performance.
    """

    name: str
    role: str
    task: str
    task_seed: int
    side: str
    hand_scale: float
    skin: float
    width: int
    distance: float
    elevation: float
    azimuth: float
    lighting: Lighting = field(default_factory=Lighting)
    sensor: KinectSensor = field(default_factory=KinectSensor)
    sleeve_rgb: tuple[float, float, float] = (0.25, 0.25, 0.30)
    seed: int = 0
    object_class: str | None = None
    grasp: str | None = None

    @property
    def intrinsics(self):
        return KINECT.scaled(self.width)

    @property
    def camera(self) -> CameraPose:
        return default_camera((0.45, 0.08, 0.12), self.distance, self.elevation, self.azimuth)

    @property
    def skin_rgb(self) -> np.ndarray:
        return (1 - self.skin) * _SKIN_LIGHT + self.skin * _SKIN_DARK

    def hand(self) -> DrawnHand:
        return DrawnHand.random(np.random.default_rng(self.seed + 7), self.side, self.hand_scale)

    def describe(self) -> str:
        """One line: the scene's parameters."""
        return (
            f"{self.name}: {self.task} {self.side} hand x{self.hand_scale:.2f} skin "
            f"{self.skin:.1f}, {self.width}x{self.width * 3 // 4} at {self.distance:.2f} m "
            f"el {self.elevation:.0f} az {self.azimuth:.0f}, light x{self.lighting.gain:.2f}, "
            f"{self.sensor.missing:.0%} missing depth"
        )


def _draw(
    name: str,
    role: str,
    rng: np.random.Generator,
    width: int,
    side: str,
    scale: tuple[float, float] = (0.92, 1.08),
) -> RenderSetting:
    """A setting with every free parameter drawn from the study's ranges (the hand's
    size from ``scale``)."""
    warm = rng.uniform(-1, 1)
    tilt = np.radians(rng.uniform(0, 40))
    turn = rng.uniform(0, 2 * np.pi)
    lighting = Lighting(
        ambient=rng.uniform(0.35, 0.5),
        camera=rng.uniform(0.25, 0.4),
        overhead=rng.uniform(0.15, 0.3),
        gain=rng.uniform(0.8, 1.15),
        tint=(1.0 + 0.06 * warm, 1.0, 1.0 - 0.08 * warm),
        light=(np.sin(tilt) * np.cos(turn), np.sin(tilt) * np.sin(turn), np.cos(tilt)),
    )
    sensor = KinectSensor(
        disparity_noise=rng.uniform(0.05, 0.1), missing=rng.uniform(0.03, 0.09), shadows=True
    )
    grey = rng.uniform(0.12, 0.45)
    return RenderSetting(
        name=name,
        role=role,
        task=str(rng.choice(TASKS)),
        task_seed=int(rng.integers(1000)),
        side=side,
        hand_scale=float(rng.uniform(*scale)),
        skin=float(rng.uniform(0.0, 1.0)),
        width=width,
        distance=float(rng.uniform(0.7, 1.1)),
        elevation=float(rng.uniform(40, 65)),
        azimuth=float(rng.uniform(75, 105)),
        lighting=lighting,
        sensor=sensor,
        sleeve_rgb=(grey, grey * rng.uniform(0.9, 1.1), grey * rng.uniform(1.0, 1.3)),
        seed=int(rng.integers(1 << 30)),
    )


def _group(
    prefix: str,
    role: str,
    seed: int,
    n: int,
    scale: tuple[float, float] = (0.92, 1.08),
    first: int = 1,
) -> tuple[RenderSetting, ...]:
    rng = np.random.default_rng(seed)
    # alternate both resolutions and both hands so that every group has each pair,
    # and go through the tasks in a shuffled order so that a group repeats none early
    combos = [(320, "right"), (640, "left"), (320, "left"), (640, "right")]
    tasks = rng.permutation(TASKS)
    out = []
    for k in range(n):
        s = _draw(f"{prefix}{k + first}", role, rng, *combos[k % len(combos)], scale)
        out.append(replace(s, task=str(tasks[k % len(tasks)])))
    return tuple(out)


def _near_group(first: int, seed: int, n: int) -> tuple[RenderSetting, ...]:
    """Tuning settings at the near end of the ranges (camera 0.70-0.76 m, elevation
    40-48 degrees), named ``tune<first>`` on: the six drawn tuning settings came no
    nearer than 0.80 m, and a near, low camera is where a hand leaves the view at the
    image's bottom edge (tune7)."""
    rng = np.random.default_rng(5)
    out = []
    for k, s in enumerate(_group("near", "tuning", seed, n)):
        near = {"distance": float(rng.uniform(0.70, 0.76)), "elevation": float(rng.uniform(40, 48))}
        out.append(replace(s, name=f"tune{first + k}", **near))
    return tuple(out)


#: The corners of the ranges the first ten tuning settings left thin (tune11-16): the
#: DRINK task (the mug held before the fingers) which none drew, left hands behind a
#: held object, 320 x 240 at the far end and at high elevation, 640 x 480 near and
#: low, light and dark skin at the light's ends.  Each row fixes task, side, width,
#: distance (m), elevation (deg), hand size, skin tone and light gain; the rest is
#: drawn as for the other settings.
_CORNERS = (
    ("DRINK", "left", 640, 0.71, 41.0, 0.97, 0.9, 0.85),
    ("POUR", "left", 320, 1.10, 64.0, 1.03, 0.1, 1.10),
    ("DRINK", "right", 320, 0.72, 63.0, 1.04, 0.5, 0.95),
    ("HNDOVR", "right", 320, 1.08, 41.0, 0.96, 1.0, 0.80),
    ("SPRINKLE", "left", 640, 0.98, 65.0, 0.96, 0.3, 1.15),
    ("DSHWSH", "left", 320, 0.86, 55.0, 1.04, 0.0, 1.15),
)


def _corner_group(first: int, seed: int) -> tuple[RenderSetting, ...]:
    """Tuning settings ``tune<first>`` on at the ranges' corners (:data:`_CORNERS`)."""
    rng = np.random.default_rng(seed)
    out = []
    for k, (task, side, width, dist, elev, scale, skin, gain) in enumerate(_CORNERS):
        s = _draw(f"tune{first + k}", "tuning", rng, width, side)
        out.append(
            replace(
                s,
                task=task,
                distance=dist,
                elevation=elev,
                hand_scale=scale,
                skin=skin,
                lighting=replace(s.lighting, gain=gain),
            )
        )
    return tuple(out)


#: The failure modes the fresh report group showed (tune17-21), each drawn afresh in
#: its regime (not fresh1-8's parameters): task, side, width, object, grasp, and the
#: ranges (m, degrees) distance and elevation are drawn from.  A close camera with a
#: left hand leaving the image while drinking (fresh2: reported 30-40 mm off, not
#: lost); a spray bottle at a mid distance and high camera (fresh5); a salt shaker
#: grasped from the top, hidden in the hand (the object lost in 43 % of
#: ``sprinkle_03``'s frames); a mug poured from, held by its middle under a close
#: high camera (fresh1: the mug's orientation 12.5 degrees off); a box grasped from
#: the top under a close high camera at 640 x 480 (fresh4: 3.1 mm, 17 frames/s).
_MODES = (
    ("DRINK", "left", 640, "MUG", "GRMID", (0.70, 0.78), (44.0, 52.0)),
    ("SPRAY", "right", 320, "SPRAY_BOTTLE", "GRMID", (0.88, 1.0), (54.0, 62.0)),
    ("SPRINKLE", "right", 320, "SALT_SHAKER", "GRTOP", (0.75, 0.9), (55.0, 65.0)),
    ("POUR", "right", 320, "MUG", "GRMID", (0.70, 0.8), (56.0, 65.0)),
    ("SHIFT", "left", 640, "BOX", "GRTOP", (0.70, 0.76), (56.0, 65.0)),
)


def _mode_group(first: int, seed: int) -> tuple[RenderSetting, ...]:
    """Tuning settings ``tune<first>`` on in the failure modes' regimes (:data:`_MODES`),
    the hand's size from the report groups' range (0.96-1.04)."""
    rng = np.random.default_rng(seed)
    out = []
    for k, (task, side, width, obj, grasp, dist, elev) in enumerate(_MODES):
        while True:
            s = _draw(f"tune{first + k}", "tuning", rng, width, side, (0.96, 1.04))
            s = replace(
                s,
                task=task,
                object_class=obj,
                grasp=grasp,
                distance=float(rng.uniform(*dist)),
                elevation=float(rng.uniform(*elev)),
            )
            # the drinking hand must leave the image (the mode): redrawn until its
            # palm is out of view in 15-35 % of frames (from the truth)
            if k > 0 or 0.15 <= out_of_view(s, setting_trajectory(s)).mean() <= 0.35:
                break
        out.append(s)
    return tuple(out)


def mirror_trajectory(traj: Trajectory, x0: float = MIRROR_X) -> Trajectory:
    """The same performance by the other hand: the scene mirrored in the plane x = x0.

    Positions map ``x -> 2 x0 - x``.  Rotations map ``R -> M R D`` with ``M =
    diag(-1, 1, 1)`` (the mirror) and ``D = diag(1, -1, 1)``: the mirrored palm frame
    has its fingers along ``M x`` and the back of the hand along ``M z``, a right-handed
    frame whose thumb lies towards ``-y`` (a left hand, :mod:`tracking.hand_model`).
    The objects are symmetric under ``D`` in their own frame (their parts are centred
    on the object's xz plane), so the same ``D`` mirrors them, and the held object's
    pose relative to the palm stays what the right hand's grasp made it, mirrored.
    Finger angles keep their meaning (yaw towards the thumb).
    """
    M, D = np.diag([-1.0, 1.0, 1.0]), np.diag([1.0, -1.0, 1.0])

    def flip(block: np.ndarray) -> np.ndarray:
        out = block.copy()
        out[:, 0] = 2 * x0 - block[:, 0]
        R = M @ quat_to_matrix(block[:, 3:7]) @ D
        q = matrix_to_quat(R)
        out[:, 3:7] = _continuous(q)
        return out

    hand = traj.hand.copy()
    hand[:, :7] = flip(traj.hand[:, :7])
    return Trajectory(
        hand,
        flip(traj.object_pose),
        traj.object_class,
        traj.task,
        list(traj.primitive),
        traj.fps,
        {**traj.meta, "mirrored": x0},
    )


def _continuous(q: np.ndarray) -> np.ndarray:
    """Flip quaternion signs (T, 4) so consecutive ones have a positive dot product."""
    out = q.copy()
    for t in range(1, len(out)):
        if out[t] @ out[t - 1] < 0:
            out[t] = -out[t]
    return out


def setting_trajectory(setting: RenderSetting, max_frames: int | None = None) -> Trajectory:
    """The ground truth of ``setting``'s performance (mirrored for a left hand)."""
    from .world import simulate_task

    traj = simulate_task(setting.task, setting.task_seed, setting.object_class, grasp=setting.grasp)
    if setting.side == "left":
        traj = mirror_trajectory(traj)
    if max_frames is not None and max_frames < len(traj):
        traj = Trajectory(
            traj.hand[:max_frames],
            traj.object_pose[:max_frames],
            traj.object_class,
            traj.task,
            traj.primitive[:max_frames],
            traj.fps,
            traj.meta,
        )
    return traj


def out_of_view(setting: RenderSetting, traj: Trajectory) -> np.ndarray:
    """Frames (T,) bool whose true palm centre projects outside ``setting``'s image."""
    intr = setting.intrinsics
    uv, z = project(setting.camera.to_camera(traj.hand[:, :3]), intr)
    inside = (z > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < intr.width)
    inside &= (uv[:, 1] >= 0) & (uv[:, 1] < intr.height)
    return ~inside


#: Settings on which the tracker may be tuned.
TUNING_SETTINGS: tuple[RenderSetting, ...] = (
    _group("tune", "tuning", 20261217, 6)
    + _near_group(7, 1217, 4)
    + _corner_group(11, 1612)
    + _mode_group(17, 1812)
)
#: Settings never used for a decision: the reported figures (``fresh9``-``fresh16``,
#: the second fresh group, from a seed no other group uses, with the issue's hand
#: sizes 0.96-1.04; drawn before the tuning runs that added tune17-21 were done, and
#: measured once after every decision).
REPORT_SETTINGS: tuple[RenderSetting, ...] = _group(
    "fresh", "report", 20261218, 8, scale=(0.96, 1.04), first=9
)
#: The first fresh group (``fresh1``-``fresh8``), measured once after the choices of
#: its stop; no longer independent: its failures chose the failure modes of
#: tune17-21 (:data:`_MODES`).  Kept to compare with earlier figures.
SEEN_FRESH_SETTINGS: tuple[RenderSetting, ...] = _group(
    "fresh", "used", 18122026, 8, scale=(0.96, 1.04)
)
#: The first report group (``report1``-``report8``), no longer independent: the
#: camera distances of its failing settings (0.70-0.71 m) chose tune7-10's, and its
#: figures were looked at between changes.  Kept to compare with earlier figures.
USED_REPORT_SETTINGS: tuple[RenderSetting, ...] = _group("report", "used", 71122026, 8)
#: The groups by name (``bench_tracking.py --group``).
GROUPS: dict[str, tuple[RenderSetting, ...]] = {
    "tuning": TUNING_SETTINGS,
    "report": REPORT_SETTINGS,
    "used_fresh": SEEN_FRESH_SETTINGS,
    "used_report": USED_REPORT_SETTINGS,
}
#: Every setting by name.
SETTINGS: dict[str, RenderSetting] = {s.name: s for group in GROUPS.values() for s in group}


def render_setting(setting: RenderSetting, traj: Trajectory):
    """Render ``traj`` as ``setting`` sees it.

    Yields
    ------
    RenderedFrame
        One per frame of ``traj``.
    """
    r = Renderer(
        setting.intrinsics,
        setting.camera,
        hand_geometry=setting.hand(),
        skin_rgb=tuple(setting.skin_rgb),
        sleeve_rgb=setting.sleeve_rgb,
        lighting=setting.lighting,
        sensor=setting.sensor,
    )
    rng = np.random.default_rng(setting.seed)
    for t in range(len(traj)):
        frame: RenderedFrame = r.render(traj.hand[t], traj.object_class, traj.object_pose[t], rng)
        yield frame


def _palm_frame_offset(est_pos, true_pos, true_R):
    """The constant offset (3,) in the true palm (or object) frame that best explains
    the position errors (component-wise median: robust to the frames a tracker got
    wrong), and the errors (T,) after removing it."""
    local = np.einsum("tji,tj->ti", true_R, est_pos - true_pos)  # R^T (e - t)
    ok = np.all(np.isfinite(local), axis=1)
    if not ok.any():
        return np.zeros(3), np.full(len(est_pos), np.nan)
    o = np.median(local[ok], axis=0)
    return o, np.linalg.norm(local - o, axis=1)


def _rotation_offset(est_R, true_R):
    """The constant rotation D (3, 3) with est ~ true @ D (the chordal L2 mean of
    ``true^T est`` projected onto SO(3)), and the angles (T,) degrees after it."""
    rel = np.einsum("tji,tjk->tik", true_R, est_R)
    ok = np.all(np.isfinite(rel), axis=(1, 2))
    if not ok.any():
        return np.eye(3), np.full(len(est_R), np.nan)
    U, _, Vt = np.linalg.svd(rel[ok].sum(axis=0))
    D = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    c = (np.trace(np.swapaxes(rel, 1, 2) @ D, axis1=1, axis2=2) - 1) / 2
    return D, np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def offset_errors(
    hand: np.ndarray, obj: np.ndarray, traj: Trajectory, object_symmetries=None, symmetric=False
) -> dict[str, np.ndarray]:
    """Per-frame errors of a tracked sequence after the best constant offsets.

    Parameters
    ----------
    hand : ndarray, shape (T, 27)
        Tracked hand parameters (NaN rows: lost).
    obj : ndarray, shape (T, 7)
        Tracked object poses (NaN rows: lost).
    traj : Trajectory
        The truth.
    object_symmetries : ndarray, shape (K, 3, 3), optional
        Rotations of the object onto itself (:attr:`SurfaceModel.symmetries`).
    symmetric : bool
        The object is rotationally symmetric about its z axis: only z axes compare.

    Returns
    -------
    dict
        ``palm_mm`` (T,), ``palm_deg`` (T,), ``finger_deg`` (T, 12) (the reported
        index/middle/ring angles), ``object_mm`` (T,), ``object_deg`` (T,); NaN where
        the tracker reported nothing; and the offsets: ``palm_offset`` (3,) (metres,
        palm frame), ``palm_rotation_offset`` (3, 3), ``finger_offset`` (12,) (radians).
    """
    Rt = quat_to_matrix(traj.hand[:, 3:7])
    finite = np.all(np.isfinite(hand[:, :7]), axis=1)
    Re = np.full_like(Rt, np.nan)
    Re[finite] = quat_to_matrix(hand[finite, 3:7])
    palm_off, palm = _palm_frame_offset(hand[:, :3], traj.hand[:, :3], Rt)
    rot_off, palm_deg = _rotation_offset(Re, Rt)
    diff = hand[:, REPORTED_COLUMNS] - traj.hand[:, REPORTED_COLUMNS]
    ok = np.all(np.isfinite(diff), axis=1)
    f_off = np.median(diff[ok], axis=0) if ok.any() else np.zeros(diff.shape[1])
    fingers = np.degrees(np.abs(diff - f_off))

    Ro = quat_to_matrix(traj.object_pose[:, 3:7])
    ofin = np.all(np.isfinite(obj), axis=1)
    _, obj_mm = _palm_frame_offset(obj[:, :3], traj.object_pose[:, :3], Ro)
    Reo = np.full_like(Ro, np.nan)
    Reo[ofin] = quat_to_matrix(obj[ofin, 3:7])
    syms = np.eye(3)[None] if object_symmetries is None else np.asarray(object_symmetries)
    cands = Reo[:, None] @ syms[None]
    if symmetric:
        c = np.einsum("tki,ti->tk", cands[..., :, 2], Ro[:, :, 2])
    else:
        c = (np.trace(np.swapaxes(cands, -1, -2) @ Ro[:, None], axis1=-2, axis2=-1) - 1) / 2
    with np.errstate(invalid="ignore"):
        obj_deg = np.degrees(np.arccos(np.clip(np.max(c, axis=1), -1, 1)))
    obj_deg[~ofin] = np.nan
    return {
        "palm_mm": palm * 1000,
        "palm_deg": palm_deg,
        "finger_deg": fingers,
        "object_mm": obj_mm * 1000,
        "object_deg": obj_deg,
        "palm_offset": palm_off,
        "palm_rotation_offset": rot_off,
        "finger_offset": f_off,
    }


@dataclass
class SettingResult:
    """What :func:`run_setting` measured on one setting.

    Attributes
    ----------
    setting : RenderSetting
    frames : int
    calibrated : bool
        The chessboard was found in the first second (else the true camera pose was
        used, so that the rest could still be measured).
    errors : dict
        :func:`offset_errors`.
    hand_fps, object_fps : float
        Frames per CPU second of the whole per-frame step and of its object part.
    lost : float
        Share of frames whose hand is marked lost (NaN).
    wrong : float
        Share of frames reported (not lost) more than 30 mm off (palm, after the offset).
    out_of_view : float
        Share of frames whose true palm centre projects outside the image (from the
        truth, for reading ``lost``: such a hand is lost by right).
    object_lost : float
        Share of frames whose object is marked lost (NaN).
    """

    setting: RenderSetting
    frames: int
    calibrated: bool
    errors: dict
    hand_fps: float
    object_fps: float
    lost: float
    wrong: float
    out_of_view: float = 0.0
    object_lost: float = 0.0

    def row(self) -> dict[str, float]:
        """The table row: medians over frames (fingers: over frames and joints)."""
        e = self.errors
        return {
            "palm_mm": float(np.nanmedian(e["palm_mm"])),
            "palm_deg": float(np.nanmedian(e["palm_deg"])),
            "finger_deg": float(np.nanmedian(e["finger_deg"])),
            "object_mm": float(np.nanmedian(e["object_mm"])),
            "object_deg": float(np.nanmedian(e["object_deg"])),
            "lost": self.lost,
            "wrong": self.wrong,
            "out_of_view": self.out_of_view,
            "object_lost": self.object_lost,
            "max_palm_mm": float(np.nanmax(e["palm_mm"]))
            if np.isfinite(e["palm_mm"]).any()
            else np.nan,
            "hand_fps": self.hand_fps,
            "object_fps": self.object_fps,
        }


def run_setting(
    setting: RenderSetting,
    max_frames: int | None = None,
    hand_budget: str | dict = "default",
    hand_scale: float | str = "auto",
) -> SettingResult:
    """Render ``setting``, calibrate from its first second, track every frame and score.

    The per-frame work is :class:`tracking.rgbd.FrameTracker`'s (as
    :func:`tracking.rgbd.track_recording` runs it, minus reading PNGs), with the
    setting's hand side, the built-in object model and the chessboard of the
    recording; CPU time is counted per frame step only.
    """
    from .calibration import CalibrationError, TableFrame, calibrate_from_frames
    from .rgbd import HAND_BUDGETS, FrameTracker

    traj = setting_trajectory(setting, max_frames)
    frames = list(render_setting(setting, traj))
    intr = setting.intrinsics
    first = [f.color for f in frames[: max(1, round(traj.fps))]]
    try:
        table = calibrate_from_frames(first, intr, (9, 6), 0.025)
        calibrated = True
    except CalibrationError:
        table, calibrated = TableFrame(setting.camera), False
    budget = HAND_BUDGETS[hand_budget] if isinstance(hand_budget, str) else hand_budget
    trk = FrameTracker(intr, table, traj.object_class, setting.side, budget, hand_scale)
    hand = np.full((len(traj), 27), np.nan)
    obj = np.full((len(traj), 7), np.nan)
    quality = np.full((len(traj), 3), np.nan)
    for t, f in enumerate(frames):
        hand[t], obj[t] = trk.step(f.color, f.depth * 0.001)
        h = trk.last_hand
        if h is not None:
            quality[t] = h.explained, h.outside, h.redetected
    model = trk.objects.model
    errors = offset_errors(hand, obj, traj, model.symmetries, model.symmetric)
    errors["quality"] = quality
    n = len(traj)
    total = trk.cpu["object"] + trk.cpu["hand"]
    lost = ~np.isfinite(hand[:, 0])
    inside = ~out_of_view(setting, traj)
    return SettingResult(
        setting,
        n,
        calibrated,
        errors,
        n / max(total, 1e-9),
        n / max(trk.cpu["object"], 1e-9),
        float(lost.mean()),
        float(np.mean(errors["palm_mm"][~lost] > 30.0) * (~lost).mean()) if (~lost).any() else 0.0,
        float(1.0 - inside.mean()),
        float(np.mean(~np.isfinite(obj[:, 0]))),
    )
