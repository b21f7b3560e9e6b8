"""Render simulated performances and track them back: the RGB-D path of the synthetic
world, as the command line's ``simulate --render`` and ``demo --render`` run it.

Each function is self-contained (imports inside) so that it can run in a worker
process of :class:`concurrent.futures.ProcessPoolExecutor`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["rig_calibration", "render_and_track", "write_named_recording"]


def rig_calibration(trajectories: Sequence[Any]):
    """The table frame of the simulated rig, from the first frame that shows the board.

    Every simulated recording uses the same fixed camera, so the chessboard is found
    once, as a lab calibrates its camera once: in some performances the object lies on
    the board from the first frame on (tluse_03 at seed 0), where a per-recording
    calibration could not succeed.
    """
    from tracking.calibration import CalibrationError, calibrate_table
    from tracking.camera import KINECT_QVGA
    from tracking.render import render_trajectory

    for traj in trajectories:
        frame = next(iter(render_trajectory(traj, KINECT_QVGA, seed=0)))
        try:
            return calibrate_table(frame.color, KINECT_QVGA)
        except CalibrationError:
            continue
    raise CalibrationError("no rendered first frame shows the whole chessboard")


def render_and_track(name: str, traj, seed: int, table, hand_budget: str) -> tuple[str, dict]:
    """Render one trajectory's RGB-D frames and track them back into feature columns.

    In memory (a 30 s recording is about 100 MB of PNGs); runs in a worker process.
    ``table`` is the rig's table frame (:func:`rig_calibration`).
    """
    from tracking.camera import KINECT_QVGA
    from tracking.render import render_trajectory
    from tracking.rgbd import HAND_BUDGETS, FrameTracker, features_from_poses

    tracker = FrameTracker(
        KINECT_QVGA, table, traj.object_class, "right", HAND_BUDGETS[hand_budget]
    )
    hand, obj = [], []
    for frame in render_trajectory(traj, KINECT_QVGA, seed=seed):
        h, o = tracker.step(frame.color, frame.depth * 0.001)
        hand.append(h)
        obj.append(o)
    cols = features_from_poses(np.array(hand), np.array(obj), traj.object_class)
    cols["task"] = np.array([traj.task] * len(traj))
    cols["primitive"] = np.array(traj.primitive)
    return name, cols


def write_named_recording(folder: str, name: str, traj, seed: int) -> str:
    from tracking.render import write_recording

    write_recording(Path(folder) / name, traj, seed=seed)
    return name
