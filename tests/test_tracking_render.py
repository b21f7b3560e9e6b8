"""The synthetic RGB-D renderer: geometry, sensor model, recording folders."""

import cv2
import numpy as np
import pytest
import yaml

from tests.tracking_scenes import object_lift_tilt
from tracking.camera import KINECT, KINECT_QVGA, backproject, project
from tracking.hand_model import HandGeometry, rest_pose
from tracking.render import (
    LABEL_HAND,
    LABEL_OBJECT,
    LABEL_TABLE,
    Renderer,
    default_camera,
    render_trajectory,
    write_recording,
)

POSE = default_camera()


def test_intrinsics_scale():
    q = KINECT.scaled(320)
    assert (q.width, q.height) == (320, 240)
    assert q.fx == 262.5 and q.cx == 159.5 and q.cy == 119.5


def test_frame_contents_and_geometry():
    r = Renderer(KINECT_QVGA, POSE)
    obj = np.array([0.30, 0.22, 0.05, 1, 0, 0, 0])
    # away from the object, so that neither hides the other
    hand = rest_pose((0.52, 0.05, 0.12), (0.2588, 0, 0, 0.9659))
    f = r.render(hand, "MUG", obj, np.random.default_rng(0))
    assert f.color.shape == (240, 320, 3) and f.color.dtype == np.uint8
    assert f.depth.dtype == np.uint16 and f.labels.shape == (240, 320)
    # the object's centre projects onto object pixels, the palm onto hand pixels
    for point, label in ((obj[:3], LABEL_OBJECT), (hand[:3] + [0, 0, 0.012], LABEL_HAND)):
        (u, v), _ = project(POSE.to_camera(point), KINECT_QVGA)
        assert f.labels[int(round(v)), int(round(u))] == label
    # table pixels back-project onto z = 0 (noise about 1 mm at this range)
    pts, _ = backproject(f.depth * 0.001, KINECT_QVGA, f.labels == LABEL_TABLE)
    z = POSE.to_table(pts)[:, 2]
    assert abs(np.median(z)) < 0.001 and np.percentile(np.abs(z), 95) < 0.005
    # blue object, skin-coloured hand
    assert np.argmax(f.color[f.labels == LABEL_OBJECT].mean(axis=0)) == 2
    assert np.argmax(f.color[f.labels == LABEL_HAND].mean(axis=0)) == 0


def test_sensor_model():
    r = Renderer(KINECT_QVGA, POSE)
    f = r.render(None, "BOX", np.array([0.3, 0.2, 0.04, 1, 0, 0, 0]), np.random.default_rng(1))
    valid = f.depth > 0
    err = f.depth[valid] * 0.001 - f.true_depth[valid]
    assert np.all(np.abs(err) < 0.02)
    assert 0.0003 < np.std(err) < 0.003  # 1.425e-3 z^2 at ~0.8 m, plus 1 mm steps
    # readings are missing at the object's outline, rarely elsewhere
    edge = cv2.dilate((f.labels == LABEL_OBJECT).astype(np.uint8), None) - cv2.erode(
        (f.labels == LABEL_OBJECT).astype(np.uint8), None
    )
    assert np.mean(~valid[edge > 0]) > 0.2
    assert np.mean(~valid[(edge == 0) & np.isfinite(f.true_depth)]) < 0.01
    clean = r.render(None, "BOX", np.array([0.3, 0.2, 0.04, 1, 0, 0, 0]), noise=False)
    ok = clean.depth > 0
    assert np.all(np.abs(clean.depth[ok] * 0.001 - clean.true_depth[ok]) <= 0.0005 + 1e-9)


def test_left_hand_is_a_mirror():
    p = rest_pose((0.3, 0.2, 0.1))
    right, left = HandGeometry().joints(p), HandGeometry(side="left").joints(p)
    assert np.allclose(right[..., 0], left[..., 0])
    assert np.allclose(right[..., 1] - 0.2, -(left[..., 1] - 0.2))


def test_write_recording(tmp_path):
    traj = object_lift_tilt("MUG", 6)
    folder = write_recording(tmp_path / "rec", traj, ground_truth=True)
    meta = yaml.safe_load((folder / "recording.yaml").read_text())
    assert meta["camera"] == KINECT_QVGA.to_dict() and meta["depth_scale"] == 0.001
    assert meta["chessboard"] == {"inner_corners": [9, 6], "square": 0.025}
    assert meta["object"] == "MUG" and meta["hand"] == "right" and meta["fps"] == 30
    assert len(list((folder / "color").glob("*.png"))) == 6
    d = cv2.imread(str(folder / "depth" / "000005.png"), cv2.IMREAD_UNCHANGED)
    assert d.dtype == np.uint16 and d.shape == (240, 320) and d.max() > 500
    assert np.load(folder / "ground_truth.npz")["hand"].shape == (6, 27)
    # the fast PNG settings are lossless: the files hold exactly the rendered frames
    for t, frame in enumerate(render_trajectory(traj)):
        color = cv2.imread(str(folder / "color" / f"{t:06d}.png"))[..., ::-1]
        depth = cv2.imread(str(folder / "depth" / f"{t:06d}.png"), cv2.IMREAD_UNCHANGED)
        assert np.array_equal(color, frame.color) and np.array_equal(depth, frame.depth)
    with pytest.raises(FileExistsError):
        write_recording(folder, traj)
    assert [p.name for p in tmp_path.iterdir()] == ["rec"]  # no temporary left behind
