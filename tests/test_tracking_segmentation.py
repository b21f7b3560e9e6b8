"""Pixel masks, and the skin colour model adapted from the first frame: checked
against the renderer's labels, under the default skin tone and under a warm light
that the fixed YCrCb box half misses."""

import numpy as np
import pytest

from tests.tracking_scenes import hand_motion, object_lift_tilt
from tracking.calibration import TableFrame
from tracking.camera import KINECT_QVGA
from tracking.render import (
    LABEL_HAND,
    LABEL_OBJECT,
    LABEL_SLEEVE,
    LABEL_TABLE,
    Renderer,
    default_camera,
)
from tracking.rgbd import FrameTracker
from tracking.segmentation import SkinModel, depth_gate, largest_blobs, open_close, skin_mask

POSE = default_camera()
TABLE = TableFrame(POSE)
#: a hand under a warm (orange) light: its bright palm falls outside the YCrCb box
WARM = (1.0, 0.6, 0.35)


def _frames(skin_rgb=None, T=12):
    traj = object_lift_tilt("MUG", T)
    r = Renderer(KINECT_QVGA, POSE, skin_rgb=skin_rgb)
    rng = np.random.default_rng(0)
    return [r.render(traj.hand[t], "MUG", traj.object_pose[t], rng) for t in range(T)]


def _box_blob(frame):
    gate = depth_gate(frame.depth * 0.001, KINECT_QVGA, TABLE)
    return largest_blobs(open_close(skin_mask(frame.color), 0, 1) & gate, 1, 30), gate


def _scores(mask, frame, gate):
    truth = (frame.labels == LABEL_HAND) & gate
    hit = (mask & truth).sum()
    return hit / max(mask.sum(), 1), hit / truth.sum()


@pytest.mark.parametrize("tone", [None, WARM, (0.35, 0.22, 0.16)], ids=["light", "warm", "dark"])
def test_adapted_model_finds_the_hand(tone):
    frames = _frames(tone)
    blob, _ = _box_blob(frames[0])
    model = SkinModel.fit(frames[0].color, blob)
    assert model is not None
    for f in frames[3::4]:  # later frames: the model is not refitted
        box, gate = _box_blob(f)
        adapted = largest_blobs(open_close(model.mask(f.color), 0, 1) & gate, 1, 30)
        precision, recall = _scores(adapted, f, gate)
        assert precision >= 0.98 and recall >= 0.9
        if tone == WARM:  # the box alone misses the brightly lit palm
            assert _scores(box, f, gate)[1] < 0.7


def test_model_rejects_table_sleeve_and_object():
    f = _frames(None, 1)[0]
    model = SkinModel.fit(f.color, _box_blob(f)[0])
    m = model.mask(f.color)
    # (a few sleeve pixels at the wrist are blurred into the hand's colour)
    for label in (LABEL_TABLE, LABEL_SLEEVE, LABEL_OBJECT):
        assert m[f.labels == label].mean() < 0.01, label


def test_fit_needs_pixels():
    f = _frames(None, 1)[0]
    few = np.zeros(f.labels.shape, bool)
    few[100:104, 100:105] = True
    assert SkinModel.fit(f.color, few) is None


def test_pipeline_tracks_a_warmly_lit_hand():
    """Through :class:`FrameTracker`: with the adapted model the palm is tracked as
    under white light; the box alone leaves the fit half the hand."""
    traj = hand_motion(16)
    pose = default_camera(target=(0.45, 0.08, 0.12), distance=0.6)
    r = Renderer(KINECT_QVGA, pose, skin_rgb=WARM)
    rng = np.random.default_rng(0)
    frames = [
        r.render(traj.hand[t], traj.object_class, traj.object_pose[t], rng) for t in range(16)
    ]
    errors = {}
    for adapt in (True, False):
        trk = FrameTracker(
            KINECT_QVGA, TableFrame(pose), traj.object_class, hand_scale=1.06, adapt_skin=adapt
        )
        trk.hands.reset(traj.hand[0])
        est = np.array([trk.step(f.color, f.depth * 0.001)[0] for f in frames])
        errors[adapt] = np.nanmedian(np.linalg.norm(est[:, :3] - traj.hand[:, :3], axis=1))
    assert errors[True] <= 0.008
    assert errors[True] < errors[False]


def test_model_rejects_a_dark_sleeve_beside_dark_skin():
    """tune3's first frame: dark skin and a dark grey sleeve.  In the dark the colour
    noise widens the skin's acceptance, which took most of the sleeve before colours
    nearer a grey than the skin were refused (the fit then slid the palm up the arm)."""
    from tracking.testbed import SETTINGS, render_setting, setting_trajectory

    s = SETTINGS["tune3"]
    f = next(iter(render_setting(s, setting_trajectory(s, 1))))
    table = TableFrame(s.camera)
    gate = depth_gate(f.depth * 0.001, s.intrinsics, table)
    blob = largest_blobs(open_close(skin_mask(f.color), 0, 1) & gate, 1, 30)
    m = SkinModel.fit(f.color, blob).mask(f.color)
    assert m[f.labels == LABEL_SLEEVE].mean() < 0.02
    assert m[(f.labels == LABEL_HAND) & (f.depth > 0)].mean() > 0.9
