"""Tracker speed and accuracy on rendered frames (not run by the tests).

Prints, on one core:
- the table frame from the chessboard over 16 camera poses all round the table at
  320 x 240 and 640 x 480: rotation and origin errors, and time per detection;
- simulating the paper's dataset (8 tasks x 4 repetitions) in memory and as a folder;
- rendering alone, and writing a recording folder of up to 240 frames (rendering +
  lossless PNGs);
- calibration of small boards (320 x 240, 0.9-1.1 m): how many of 36 camera poses each
  detector finds, and the table frame's errors;
- calibration of a partly covered board (a skin-coloured disc over one of four board
  points, 6 camera poses, one frame): how many are found, and the errors;
- object tracking with the built-in model and with ``object.ply`` (a mesh of the
  same object) through the whole recording pipeline;
- object tracking (segmentation + back-projection + ICP) frames per second at
  320 x 240 and 640 x 480, with the pose errors;
- hand tracking frames per second and mean joint error at three budgets, fitting a
  hand model 6% larger than the rendered one (and 8% larger, 6% smaller, and 6%
  smaller with the size fitted on the first frame);
- per task of tracking.world (one performance each): object position / orientation,
  palm position and index/middle/ring angle errors through the whole pipeline.

- the tracker on the named render settings of tracking.testbed (a drawn hand the
  tracker does not share, left and right, varied camera, light and Kinect-like depth):
  one table per group: the tuning settings (used for the tracker's choices), the
  report group ``report`` (fresh9-16, never used for a decision) and,
  with ``--group used_fresh``, ``used_report`` or ``all``, the earlier report groups (their
  failures chose tuning settings, so they are no longer independent), medians after
  the best constant offsets, % of frames whose object and whose hand are lost (and,
  from the truth, % of frames whose palm centre is out of the image), % reported
  > 30 mm off, frames per CPU second.

Usage: python benchmarks/bench_tracking.py [--quick] [--settings-only] [--frames N]
       [--group tuning|report|used_fresh|used_report|both|all] [--settings NAME,NAME,...]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core, as the targets are stated
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from tests.tracking_scenes import hand_motion, object_lift_tilt, pose_errors  # noqa: E402
from tracking.calibration import TableFrame, calibrate_table  # noqa: E402
from tracking.camera import KINECT, backproject  # noqa: E402
from tracking.hand_model import REPORTED_COLUMNS, HandGeometry, joint_error  # noqa: E402
from tracking.hand_tracker import HandTracker, observe_hand  # noqa: E402
from tracking.objects import ObjectTracker, surface_model  # noqa: E402
from tracking.render import Renderer, default_camera  # noqa: E402
from tracking.rgbd import HAND_BUDGETS, FrameTracker  # noqa: E402
from tracking.segmentation import (  # noqa: E402
    blue_mask,
    depth_gate,
    largest_blobs,
    open_close,
    skin_mask,
)

cv2.setNumThreads(1)


def _frames(traj, intr, pose, seed=0):
    r = Renderer(intr, pose)
    rng = np.random.default_rng(seed)
    return [
        r.render(traj.hand[t], traj.object_class, traj.object_pose[t], rng)
        for t in range(len(traj))
    ]


def bench_chessboard() -> None:
    from tracking._geom import rotation_angle

    print("chessboard (16 camera poses: 8 azimuths x elevations 50/70 deg, 0.7 m away)")
    for width in (320, 640):
        intr = KINECT.scaled(width)
        rot, pos, work, times = [], [], [], []
        for az in (-90, -30, 0, 60, 90, 150, 180, -150):
            for el in (50, 70):
                pose = default_camera((0.1, 0.06, 0.0), 0.7, el, az)
                image = (
                    Renderer(intr, pose).render(None, None, None, np.random.default_rng(1)).color
                )
                t0 = time.perf_counter()
                tf = calibrate_table(image, intr)
                times.append(time.perf_counter() - t0)
                rot.append(np.degrees(rotation_angle(tf.pose.R, pose.R)))
                pos.append(np.linalg.norm(tf.pose.t - pose.t))
                p = np.array([0.3, 0.2, 0.1])  # a point in the work area
                work.append(np.linalg.norm(tf.to_table(pose.to_camera(p)) - p))
        print(
            f"  {width}x{intr.height}: rotation median {np.median(rot):.2f} / max {np.max(rot):.2f}"
            f" deg, origin median {np.median(pos) * 1000:.2f} / max {np.max(pos) * 1000:.2f} mm, "
            f"work-area point max {np.max(work) * 1000:.2f} mm, {np.median(times) * 1000:.1f} ms"
        )


def bench_simulate() -> None:
    import tempfile

    from tracking.world import simulate_dataset, simulate_trajectories

    t0 = time.perf_counter()
    simulate_trajectories(reps=4, seed=1)
    mem = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        simulate_dataset(Path(tmp) / "ds", reps=4, seed=0)
        disk = time.perf_counter() - t0
    print(f"simulate 8 tasks x 4 reps: {mem:.2f} s in memory, {disk:.2f} s written as CSV")


def bench_render(T: int) -> None:
    traj = object_lift_tilt("MUG", T)
    r = Renderer(KINECT.scaled(320), default_camera())
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for t in range(T):
        r.render(traj.hand[t], "MUG", traj.object_pose[t], rng)
    elapsed = time.perf_counter() - t0
    print(f"render: {T} frames at 320x240, {elapsed / T * 1000:.1f} ms a frame")


def bench_small_boards() -> None:
    from tracking._geom import rotation_angle
    from tracking.calibration import DETECTION_ATTEMPTS, CalibrationError, find_chessboard

    intr = KINECT.scaled(320)
    found = {a: 0 for a in DETECTION_ATTEMPTS}
    rot, pos, times, n = [], [], [], 0
    for dist in (0.9, 1.0, 1.1):
        for el in (40, 50, 65):
            for az in (90, 60, 120, -90):
                pose = default_camera((0.40, 0.10, 0.12), dist, el, az)
                image = (
                    Renderer(intr, pose).render(None, None, None, np.random.default_rng(1)).color
                )
                n += 1
                for a in DETECTION_ATTEMPTS:
                    found[a] += find_chessboard(image, attempts=(a,)) is not None
                t0 = time.perf_counter()
                try:
                    tf = calibrate_table(image, intr)
                except CalibrationError:
                    continue
                times.append(time.perf_counter() - t0)
                rot.append(np.degrees(rotation_angle(tf.pose.R, pose.R)))
                pos.append(np.linalg.norm(tf.pose.t - pose.t))
    each = ", ".join(f"{d} {s}x {k}" for (d, s), k in found.items())
    print(
        f"small boards (320x240, 0.9-1.1 m, elevation 40-65 deg): {len(rot)} of {n} calibrated "
        f"({each}); rotation median {np.median(rot):.2f} / max {np.max(rot):.2f} deg, origin "
        f"median {np.median(pos) * 1000:.1f} / max {np.max(pos) * 1000:.1f} mm, "
        f"{np.median(times) * 1000:.0f} ms median"
    )


def bench_covered_boards() -> None:
    import warnings

    from tracking._geom import rotation_angle
    from tracking.calibration import CalibrationError, calibrate_from_frames
    from tracking.camera import project

    intr = KINECT.scaled(320)
    rot, pos, times, n = [], [], [], 0
    for az, el in ((-90, 60), (0, 50), (150, 70), (60, 50), (-150, 70), (90, 60)):
        pose = default_camera((0.1, 0.06, 0.0), 0.7, el, az)
        image = Renderer(intr, pose).render(None, None, None, np.random.default_rng(1)).color
        for point in ((0.0, 0.0), (0.2, 0.125), (0.2, 0.0), (0.1, 0.125)):
            covered = image.copy()
            (u, v), _ = project(pose.to_camera(np.array([*point, 0.0])), intr)
            cv2.circle(covered, (int(u), int(v)), 14, (200, 140, 110), -1)
            n += 1
            t0 = time.perf_counter()
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    tf = calibrate_from_frames([covered], intr)
            except CalibrationError:
                continue
            times.append(time.perf_counter() - t0)
            rot.append(np.degrees(rotation_angle(tf.pose.R, pose.R)))
            pos.append(np.linalg.norm(tf.pose.t - pose.t))
    print(
        f"partly covered boards (320x240, 0.7 m, a 14 px disc over a board point): {len(rot)} of "
        f"{n} calibrated; rotation median {np.median(rot):.2f} / max {np.max(rot):.2f} deg, "
        f"origin median {np.median(pos) * 1000:.1f} / max {np.max(pos) * 1000:.1f} mm, "
        f"{np.median(times):.1f} s median"
    )


def bench_object_mesh(T: int) -> None:
    import shutil
    import tempfile

    from tests.tracking_scenes import object_mesh, write_ply
    from tracking.render import write_recording
    from tracking.rgbd import track_recording

    print("object.ply (a mesh of the same object) vs the built-in model, whole pipeline")
    for cls in ("MUG", "SPRAY_BOTTLE", "BOX"):
        traj = object_lift_tilt(cls, T)
        with tempfile.TemporaryDirectory() as tmp:
            built_in = write_recording(Path(tmp) / "a", traj, seed=5)
            meshed = Path(tmp) / "b"
            shutil.copytree(built_in, meshed)
            write_ply(meshed / "object.ply", *object_mesh(cls), "binary_little_endian")
            for name, folder in (("built-in", built_in), ("object.ply", meshed)):
                c = track_recording(folder, track_hand=False)
                keys = ("x", "y", "z", "qw", "qx", "qy", "qz")
                est = np.stack([c[f"object_{k}"] for k in keys], 1)
                pos, ang = pose_errors(est, traj.object_pose, surface_model(cls))
                print(
                    f"  {cls:12s} {name:10s}: median {np.nanmedian(pos) * 1000:.2f} mm / "
                    f"{np.nanmedian(ang):.2f} deg, max {np.nanmax(pos) * 1000:.1f} mm, "
                    f"lost {np.isnan(pos).mean():.0%}"
                )


def bench_write_recording(T: int) -> None:
    import tempfile

    from tracking.render import write_recording
    from tracking.world import simulate_task

    traj = simulate_task("SPRINKLE", 7)
    traj.hand, traj.object_pose = traj.hand[:T], traj.object_pose[:T]
    T = len(traj)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        folder = write_recording(Path(tmp) / "take", traj)
        elapsed = time.perf_counter() - t0
        size = sum(f.stat().st_size for f in folder.rglob("*.png"))
    print(
        f"write_recording: {T} frames at 320x240 in {elapsed:.1f} s "
        f"({T / elapsed:.0f} fps, {size / 2**20:.0f} MB of PNGs)"
    )


def bench_objects(T: int) -> None:
    print("object tracking (MUG lifted and tilted; segmentation + ICP, frames in memory)")
    for width in (320, 640):
        intr = KINECT.scaled(width)
        pose = default_camera()
        table = TableFrame(pose)
        traj = object_lift_tilt("MUG", T)
        frames = _frames(traj, intr, pose)
        trk = ObjectTracker(surface_model("MUG"))
        est, elapsed = [], 0.0
        for f in frames:
            t0 = time.perf_counter()
            depth = f.depth * 0.001
            m = open_close(blue_mask(f.color), 1, 0) & depth_gate(depth, intr, table)
            pts, _ = backproject(depth, intr, largest_blobs(m))
            est.append(trk.update(table.to_table(pts), pose.center).pose)
            elapsed += time.perf_counter() - t0
        pos, ang = pose_errors(np.array(est), traj.object_pose, trk.model)
        print(
            f"  {width}x{intr.height}: {T / elapsed:6.1f} fps   median error "
            f"{np.nanmedian(pos) * 1000:.2f} mm / {np.nanmedian(ang):.2f} deg"
        )


def bench_hand(T: int) -> None:
    print("hand tracking (320x240, camera at 0.6 m; the fitted model is off in size)")
    intr = KINECT.scaled(320)
    pose = default_camera(target=(0.45, 0.08, 0.12), distance=0.6)
    table = TableFrame(pose)
    traj = hand_motion(T)
    frames = _frames(traj, intr, pose)
    runs = [("fast", 1.06, False), ("default", 1.06, False), ("accurate", 1.06, False)]
    runs += [("fast", 1.08, False), ("fast", 0.94, False), ("fast", 0.94, True)]

    def observe(f):
        depth = f.depth * 0.001
        gate = depth_gate(depth, intr, table)
        skin = largest_blobs(skin_mask(f.color) & gate)
        return observe_hand(depth, skin, blue_mask(f.color) & gate, intr, table)

    for name, scale, search in runs:
        trk = HandTracker(HandGeometry(scale=scale), **HAND_BUDGETS[name])
        trk.reset(traj.hand[0])
        size = f"model {scale - 1:+4.0%}"
        if search:  # the size chosen on the first frame (as track_recording does)
            t0 = time.perf_counter()
            trk.fit_size(observe(frames[0]))
            fitted = trk.geometry.scale - 1
            size += f" -> {fitted:+4.0%} fitted in {time.perf_counter() - t0:.1f} s"
            trk.reset(traj.hand[0])
        est, elapsed = [traj.hand[0]], 0.0
        for f in frames[1:]:
            t0 = time.perf_counter()
            est.append(trk.update(observe(f)).params)
            elapsed += time.perf_counter() - t0
        est = np.array(est)
        je = joint_error(est, traj.hand)
        palm = np.linalg.norm(est[:, :3] - traj.hand[:, :3], axis=1)
        ang = np.degrees(np.abs(est[:, REPORTED_COLUMNS] - traj.hand[:, REPORTED_COLUMNS]))
        print(
            f"  {name:8s} {size} {HAND_BUDGETS[name]}: {(T - 1) / elapsed:5.1f} fps"
            f"   mean joint error {np.mean(je) * 1000:.1f} mm, palm median "
            f"{np.median(palm) * 1000:.1f} mm, index/middle/ring angles median {np.median(ang):.1f} deg"
        )


def bench_tasks(width: int, max_frames: int | None) -> None:
    try:
        from tracking.world import simulate_task
    except ImportError:
        print("per-task accuracy: tracking.world not available")
        return
    from tracking.scene import TASKS

    intr = KINECT.scaled(width)
    pose = default_camera()
    print(
        f"per task, whole pipeline (calibration from frame 0, {width}x{intr.height}, default "
        "camera at 1.05 m, hand model 6% larger, 'default' budget, one performance each)"
    )
    print(
        "  task      object   frames  obj pos mm  obj deg  palm mm  angles deg  lost hand/obj  fps"
    )
    for task in TASKS:
        traj = simulate_task(task, 7)
        if max_frames:
            traj.hand, traj.object_pose = traj.hand[:max_frames], traj.object_pose[:max_frames]
        frames = _frames(traj, intr, pose)
        table = calibrate_table(frames[0].color, intr)
        trk = FrameTracker(intr, table, traj.object_class, "right", HAND_BUDGETS["default"], 1.06)
        hand, obj = [], []
        t0 = time.perf_counter()
        for f in frames:
            h, o = trk.step(f.color, f.depth * 0.001)
            hand.append(h)
            obj.append(o)
        fps = len(frames) / (time.perf_counter() - t0)
        hand, obj = np.array(hand), np.array(obj)
        pos, ang = pose_errors(obj, traj.object_pose, trk.objects.model)
        palm = np.linalg.norm(hand[:, :3] - traj.hand[:, :3], axis=1)
        fa = np.degrees(np.abs(hand[:, REPORTED_COLUMNS] - traj.hand[:, REPORTED_COLUMNS]))
        print(
            f"  {task:9s} {traj.object_class:12s} {len(frames):4d}  {np.nanmedian(pos) * 1000:9.1f}"
            f"  {np.nanmedian(ang):7.1f}  {np.nanmedian(palm) * 1000:7.1f}  {np.nanmedian(fa):10.1f}"
            f"  {np.isnan(palm).mean():5.0%}/{np.isnan(pos).mean():4.0%}  {fps:5.1f}"
        )


def bench_settings(max_frames: int | None, groups=("tuning", "report"), names=None) -> None:
    import warnings

    from tracking.testbed import GROUPS, run_setting

    targets = (
        "targets: palm <= 8 mm, fingers <= 8 deg, object <= 2 mm / 2 deg, lost <= 5 %, "
        "none > 30 mm unmarked, hand >= 10 fps at 320x240, object >= 30 fps"
    )
    print(
        "tracker on rendered recordings (tracking.testbed: its own hand, varied scenes; "
        "medians after the best constant offsets; fps = frames per CPU second, one core)"
    )
    print("  " + targets)
    header = (
        "  setting   task     hand  res  dist  elev  calib  frames  palm mm  palm deg  "
        "finger deg  obj mm  obj deg  obj lost %  lost %  (out %)  >30mm %  max mm  hand fps  "
        "obj fps"
    )
    labels = {
        "tuning": "used for tuning",
        "report": "never used for a decision",
        "used_fresh": "the first fresh group: its failures chose tune17-21",
        "used_report": "the first report group: its camera distances chose tuning settings",
    }
    for role in groups:
        group = GROUPS[role]
        if names is not None:
            group = tuple(s for s in group if s.name in names)
            if not group:
                continue
        print(f" {role} settings ({labels[role]}): {', '.join(s.name for s in group)}")
        print(header)
        rows = []
        for setting in group:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = run_setting(setting, max_frames)
            row = res.row()
            rows.append((setting, row))
            print(
                f"  {setting.name:8s}  {setting.task:8s} {setting.side:5s} {setting.width:4d}"
                f"  {setting.distance:4.2f}  {setting.elevation:4.0f}  "
                f"{'yes' if res.calibrated else 'NO':5s}  {res.frames:6d}  {row['palm_mm']:7.1f}"
                f"  {row['palm_deg']:8.1f}  {row['finger_deg']:10.1f}  {row['object_mm']:6.1f}"
                f"  {row['object_deg']:7.1f}  {row['object_lost'] * 100:10.1f}  {row['lost'] * 100:6.1f}  {row['out_of_view'] * 100:7.1f}  {row['wrong'] * 100:7.1f}"
                f"  {row['max_palm_mm']:6.0f}  {row['hand_fps']:8.1f}  {row['object_fps']:7.1f}",
                flush=True,
            )
        med = {k: np.nanmedian([r[k] for _, r in rows]) for k in rows[0][1]}
        qvga = [r["hand_fps"] for s, r in rows if s.width == 320] or [np.nan]
        print(
            f"  median over {role} settings: palm {med['palm_mm']:.1f} mm, fingers "
            f"{med['finger_deg']:.1f} deg, object {med['object_mm']:.1f} mm / "
            f"{med['object_deg']:.1f} deg (lost {med['object_lost'] * 100:.1f} %), hand lost "
            f"{med['lost'] * 100:.1f} %, >30 mm unmarked "
            f"{med['wrong'] * 100:.1f} %; hand {np.median(qvga):.1f} fps at 320x240, object "
            f"{med['object_fps']:.0f} fps"
        )
        worst = max(rows, key=lambda r: r[1]["wrong"])
        print(
            f"  worst over {role} settings: >30 mm unmarked {worst[1]['wrong'] * 100:.1f} % "
            f"({worst[0].name}), object lost {max(r['object_lost'] for _, r in rows) * 100:.1f} %"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter sequences")
    ap.add_argument("--no-tasks", action="store_true", help="skip the per-task pipeline runs")
    ap.add_argument("--task-width", type=int, default=640, help="image width for the tasks")
    ap.add_argument(
        "--settings-only", action="store_true", help="only the table per render setting"
    )
    ap.add_argument(
        "--frames", type=int, default=None, help="frames per render setting (default: all)"
    )
    ap.add_argument(
        "--group",
        choices=("tuning", "report", "used_fresh", "used_report", "both", "all"),
        default="both",
        help="which render settings the table covers: both = tuning and report (the report "
        "group, default), all = the four groups",
    )
    ap.add_argument(
        "--settings",
        default=None,
        help="comma-separated setting names: only these rows (to split the table over processes)",
    )
    args = ap.parse_args()
    groups = {
        "both": ("tuning", "report"),
        "all": ("tuning", "report", "used_fresh", "used_report"),
    }.get(args.group, (args.group,))
    names = None
    if args.settings is not None:
        from tracking.testbed import SETTINGS

        names = set(args.settings.split(","))
        unknown = sorted(names - set(SETTINGS))
        if unknown:
            ap.error(
                f"--settings: unknown setting(s) {', '.join(unknown)}; known: {', '.join(SETTINGS)}"
            )
    if args.settings_only:
        bench_settings(args.frames or (60 if args.quick else None), groups, names)
        return
    bench_chessboard()
    bench_small_boards()
    bench_covered_boards()
    bench_object_mesh(12 if args.quick else 24)
    bench_simulate()
    bench_render(30)
    bench_write_recording(60 if args.quick else 240)
    bench_objects(40 if args.quick else 120)
    bench_hand(16 if args.quick else 40)
    if not args.no_tasks:
        bench_tasks(args.task_width, 60 if args.quick else None)
    bench_settings(args.frames or (60 if args.quick else None), groups, names)


if __name__ == "__main__":
    main()
