"""Table frame from a rendered chessboard: accuracy over camera poses, corner order."""

import numpy as np
import pytest

from tracking._geom import rotation_angle
from tracking.calibration import (
    CalibrationError,
    calibrate_table,
    find_chessboard,
    load_table_frame,
    normalise_corner_order,
    save_table_frame,
)
from tracking.camera import KINECT
from tracking.render import Renderer, default_camera

INTR = KINECT.scaled(320, 240)
# azimuths all round the table: the detector returns the grid in different orders
POSES = [(az, el) for az in (-90, -30, 0, 60, 90, 150, 180, -150) for el in (50, 70)]


def _board_image(az, el, intr=INTR, seed=1):
    pose = default_camera(target=(0.1, 0.06, 0.0), distance=0.7, elevation_deg=el, azimuth_deg=az)
    frame = Renderer(intr, pose).render(None, None, None, np.random.default_rng(seed))
    return frame.color, pose


@pytest.mark.parametrize("az,el", POSES)
def test_table_frame_recovered_across_poses(az, el):
    image, pose = _board_image(az, el)
    tf = calibrate_table(image, INTR)
    assert np.degrees(rotation_angle(tf.pose.R, pose.R)) <= 1.0
    assert np.linalg.norm(tf.pose.t - pose.t) <= 0.002  # the origin, in the camera frame
    # a point in the work area, 30 cm from the origin, maps to within 5 mm
    p = np.array([0.3, 0.2, 0.1])
    assert np.linalg.norm(tf.to_table(pose.to_camera(p)) - p) <= 0.005
    assert tf.reprojection_error < 0.5


def test_detector_orders_differ_and_are_normalised():
    """Every order the detector may return (as found, mirrored along either axis,
    rotated 180 degrees) gives the same, right-handed, z-up frame.

    OpenCV 5.1 happens to return this board in one order relative to its squares, so
    the other orders are produced by permuting its output.
    """
    for az, el in POSES[::2]:
        image, pose = _board_image(az, el)
        raw = find_chessboard(image)
        for perm in (raw, raw[:, ::-1], raw[::-1], raw[::-1, ::-1]):
            c, R, t = normalise_corner_order(perm, image, INTR, 0.025)
            assert np.degrees(rotation_angle(R, pose.R)) < 1.0
            assert np.linalg.norm(t - pose.t) < 0.002
            assert np.linalg.det(R) > 0 and (-R.T @ t)[2] > 0  # camera above the table


def test_full_resolution():
    intr = KINECT
    image, pose = _board_image(-60, 55, intr)
    tf = calibrate_table(image, intr)
    assert np.degrees(rotation_angle(tf.pose.R, pose.R)) <= 0.3
    assert np.linalg.norm(tf.pose.t - pose.t) <= 0.001


def test_no_board_names_the_file():
    blank = np.full((240, 320, 3), 128, np.uint8)
    with pytest.raises(CalibrationError, match="color/000000.png"):
        calibrate_table(blank, INTR, source="color/000000.png")


def test_ambiguous_board_rejected():
    image, _ = _board_image(-90, 60)
    with pytest.raises(CalibrationError, match="odd"):
        calibrate_table(image, INTR, inner_corners=(8, 6))


def test_json_round_trip(tmp_path):
    image, _ = _board_image(-60, 60)
    tf = calibrate_table(image, INTR)
    save_table_frame(tf, tmp_path / "table.json")
    back = load_table_frame(tmp_path / "table.json")
    assert np.allclose(back.pose.R, tf.pose.R) and np.allclose(back.pose.t, tf.pose.t)
    assert back.inner_corners == (9, 6)
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(CalibrationError, match="bad.json"):
        load_table_frame(tmp_path / "bad.json")


def test_simulated_takes_start_with_the_board_visible():
    """DATA_FORMAT.md: the board is visible in the first frames.  The world keeps the
    object off it (before, the hammer of seed 0's tluse_03 hid it in every frame)."""
    from tracking.world import simulate_trajectories

    renderer = Renderer(INTR, default_camera())
    for name, traj in simulate_trajectories(4, 0).items():
        frame = renderer.render(traj.hand[0], traj.object_class, traj.object_pose[0])
        tf = calibrate_table(frame.color, INTR, source=name)
        assert tf.reprojection_error < 0.5, name
