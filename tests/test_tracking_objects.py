"""Object models and the ICP object tracker on rendered sequences."""

import numpy as np
import pytest

from tests.tracking_scenes import object_lift_tilt, pose_errors
from tracking._geom import quat_to_matrix, rot_x
from tracking.calibration import TableFrame
from tracking.camera import KINECT_QVGA, backproject
from tracking.objects import ObjectTracker, icp, surface_model
from tracking.render import Renderer, default_camera
from tracking.scene import OBJECT_CLASSES
from tracking.segmentation import blue_mask, depth_gate, largest_blobs, open_close

POSE = default_camera()
TABLE = TableFrame(POSE)


def _observe(frame):
    depth = frame.depth * 0.001
    mask = open_close(blue_mask(frame.color), 1, 0) & depth_gate(depth, KINECT_QVGA, TABLE)
    pts, _ = backproject(depth, KINECT_QVGA, largest_blobs(mask))
    return TABLE.to_table(pts)


def _track(traj, visible=None, seed=0):
    r = Renderer(KINECT_QVGA, POSE)
    rng = np.random.default_rng(seed)
    model = surface_model(traj.object_class)
    trk = ObjectTracker(model)
    out, lost = [], []
    for t in range(len(traj)):
        show = visible is None or visible[t]
        frame = r.render(
            traj.hand[t], traj.object_class if show else None, traj.object_pose[t], rng
        )
        e = trk.update(_observe(frame), POSE.center)
        out.append(e.pose)
        lost.append(e.lost)
    return np.array(out), np.array(lost), model


@pytest.mark.parametrize("name", OBJECT_CLASSES)
def test_surface_models(name):
    m = surface_model(name)
    assert len(m.points) > 500
    assert np.allclose(np.linalg.norm(m.normals, axis=1), 1.0)
    assert np.allclose(m.symmetries[0], np.eye(3))
    # outward normals: stepping along them moves away from the centroid on average
    c = m.points.mean(axis=0)
    assert np.mean(np.einsum("ij,ij->i", m.points - c, m.normals) > 0) > 0.8


def test_symmetries_found():
    assert len(surface_model("BOX").symmetries) == 4  # half turns about x, y, z
    assert len(surface_model("SPRAY_BOTTLE").symmetries) == 1


@pytest.mark.parametrize("name", ["MUG", "HAMMER"])
def test_tracks_lift_and_tilt(name):
    traj = object_lift_tilt(name, 40)
    est, lost, model = _track(traj)
    assert not lost.any()
    pos, ang = pose_errors(est, traj.object_pose, model)
    assert np.median(pos) <= 0.005 and np.median(ang) <= 5.0
    assert np.max(pos) <= 0.015 and np.max(ang) <= 10.0


def test_symmetric_object_axis():
    traj = object_lift_tilt("BOTTLE", 40)
    est, lost, model = _track(traj)
    pos, ang = pose_errors(est, traj.object_pose, model)
    assert not lost.any() and np.median(pos) <= 0.005 and np.median(ang) <= 5.0


def test_lost_and_reinitialised():
    traj = object_lift_tilt("MUG", 30)
    visible = np.ones(30, bool)
    visible[12:16] = False
    est, lost, model = _track(traj, visible)
    assert lost[12:16].all() and np.isnan(est[12:16]).all()
    assert not lost[16:].any()
    pos, ang = pose_errors(est[17:], traj.object_pose[17:], model)
    assert np.median(pos) <= 0.005 and np.median(ang) <= 5.0


def test_icp_converges_from_perturbation():
    model = surface_model("SPRAY_BOTTLE")
    from scipy.spatial import cKDTree

    tree = cKDTree(model.points)
    R, p = rot_x(0.3), np.array([0.3, 0.2, 0.12])
    cam = np.array([0.3, -0.4, 0.6])
    world = model.points @ R.T + p
    facing = np.einsum("ij,ij->i", model.normals @ R.T, world - cam) < 0
    obs = world[facing]
    res = icp(model, tree, obs, cam, rot_x(0.38) @ quat_to_matrix([1, 0.03, 0, 0.02]), p + 0.006)
    assert np.linalg.norm(res.p - p) < 1e-3
    assert np.degrees(np.arccos((np.trace(res.R.T @ R) - 1) / 2)) < 1.0
    assert res.inlier_ratio > 0.95


def test_support_sees_through_a_wrong_pose():
    """The free-space support of a pose: the box where it stands is supported by the
    frame's depth; moved 3 cm along the table, the table is seen through much of its
    camera-facing surface; a pose out of view is not evidence against it."""
    from tracking.objects import ObjectView

    traj = object_lift_tilt("BOX", 1)
    pose = default_camera()
    frame = Renderer(KINECT_QVGA, pose).render(
        None, "BOX", traj.object_pose[0], np.random.default_rng(0)
    )
    view = ObjectView(frame.depth * 0.001, KINECT_QVGA, TableFrame(pose))
    trk = ObjectTracker(surface_model("BOX"))
    R, p = quat_to_matrix(traj.object_pose[0, 3:7]), traj.object_pose[0, :3]
    assert trk.support(R, p, view) > 0.95
    for shift in ([0.03, 0, 0], [0, 0.03, 0]):
        assert trk.support(R, p + shift, view) < 0.7
    assert trk.support(R, p + [3.0, 0, 0], view) == 1.0  # out of the image


def test_a_spin_about_the_axis_is_not_carried_on_once_the_handle_is_hidden():
    # a mug turned about its own axis 8 degrees a frame with its handle in sight,
    # then standing still with only the body's points seen: the constant-velocity
    # prediction's spin would go on turning it (nothing in a body observes it)
    from tracking._geom import rot_z, rotation_angle

    model = surface_model("MUG")
    cam = TABLE.pose.center
    body = np.hypot(model.points[:, 0], model.points[:, 1]) < 0.0405  # not the handle

    def seen(R, p, keep):
        pts, nrm = model.points[keep] @ R.T + p, model.normals[keep] @ R.T
        return pts[np.einsum("ij,ij->i", nrm, cam - pts) > 0]

    p = np.array([0.40, 0.10, model.rest_height])
    trk = ObjectTracker(model)
    turns = [rot_z(np.radians(8.0 * k)) for k in range(4)]
    for R in turns:
        trk.update(seen(R, p, np.ones(len(body), bool)), cam)
    for _ in range(6):
        est = trk.update(seen(turns[-1], p, body), cam)
    off = np.degrees(rotation_angle(quat_to_matrix(est.pose[3:7]), turns[-1]))
    assert off < 4.0, off  # not 6 x 8 = 48 degrees further on
