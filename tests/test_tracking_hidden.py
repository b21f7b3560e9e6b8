"""An object the frame does not show (inside the hand that holds it) keeps a pose the
depth does not contradict: where it was, or carried by the palm; and a hand fit whose
palm lies mostly beyond the image is reported lost while the track goes on."""

import numpy as np

from tests.tracking_scenes import hand_motion
from tracking._geom import matrix_to_quat, quat_to_matrix, rot_x
from tracking.calibration import TableFrame
from tracking.camera import KINECT_QVGA, project
from tracking.hand_model import N_PALM_SPHERES
from tracking.objects import ObjectView
from tracking.render import Renderer, default_camera
from tracking.rgbd import HAND_BUDGETS, FrameTracker

POSE = default_camera(target=(0.45, 0.08, 0.12), distance=0.8, elevation_deg=55)
TABLE = TableFrame(POSE)
SHAKER = np.r_[0.45, 0.08, 0.045, 1.0, 0.0, 0.0, 0.0]  # standing on the table


def _tracker() -> FrameTracker:
    # opt-in (FrameTracker's docstring: recognition reads carried poses worse)
    return FrameTracker(KINECT_QVGA, TABLE, "SALT_SHAKER", track_hand=False, carry_frames=60)


def _palm(position, R=None) -> np.ndarray:
    return np.r_[position, matrix_to_quat(np.eye(3) if R is None else R)]


def _view(depth) -> ObjectView:
    return ObjectView(depth, KINECT_QVGA, TABLE)


HIDDEN = _view(np.zeros((240, 320)))  # no depth reading contradicts any pose
# the bare table: it is seen where an object standing on it would be
TABLE_ONLY = _view(
    Renderer(KINECT_QVGA, POSE).render(None, None, None, np.random.default_rng(0)).depth * 0.001
)


def _carry(trk, palms, view=HIDDEN):
    """Hidden-object poses over palm poses (7,) in turn, from SHAKER seen last."""
    trk._last_object = SHAKER.copy()
    out = []
    for before, after in zip(palms[:-1], palms[1:], strict=True):
        pose = trk._hidden_object(view, before, after)
        trk._last_object = pose
        out.append(pose)
    return np.array(out)


def test_a_lifted_and_turned_object_follows_the_palm_rigidly():
    # the palm on top of the shaker lifts it 10 cm while turning 90 degrees
    start = _palm([0.45, 0.08, 0.11])
    steps = [
        _palm([0.45 + 0.01 * k, 0.08, 0.11 + 0.01 * k], rot_x(np.radians(9 * k)))
        for k in range(1, 11)
    ]
    poses = _carry(_tracker(), [start, *steps])
    # closed form: the shaker's pose in the palm frame stays what it was at the start
    for k, pose in enumerate(poses, 1):
        Rp = rot_x(np.radians(9 * k))
        want = steps[k - 1][:3] + Rp @ (SHAKER[:3] - start[:3])
        assert np.allclose(pose[:3], want, atol=1e-9)
        assert np.allclose(quat_to_matrix(pose[3:7]), Rp, atol=1e-9)


def test_a_palm_closing_on_it_from_above_leaves_it_where_it_was():
    # the palm comes down 3 cm onto the shaker: carried, it would go through the table
    palms = [_palm([0.45, 0.08, 0.14 - 0.01 * k]) for k in range(4)]
    poses = _carry(_tracker(), palms)
    assert np.allclose(poses, SHAKER[None], atol=1e-12)
    # ... then lifts it: the grip is the one it closed with (no 3 cm jump)
    trk = _tracker()
    lift = [*palms, *(_palm([0.45, 0.08, 0.11 + 0.01 * k]) for k in range(1, 6))]
    poses = _carry(trk, lift)
    assert np.allclose(poses[-1, :3], SHAKER[:3] + [0, 0, 0.05], atol=1e-9)


def test_put_back_it_stays_when_the_hand_rises_from_it():
    up = [_palm([0.45, 0.08, 0.11 + 0.01 * k]) for k in range(6)]  # lift 5 cm
    down = up[::-1]  # put back
    rise = [_palm([0.45, 0.08, 0.11 + 0.01 * k]) for k in range(1, 6)]  # let go
    poses = _carry(_tracker(), [*up, *down[1:], *rise])
    assert np.allclose(poses[len(up) - 2, :3], SHAKER[:3] + [0, 0, 0.05], atol=1e-9)
    assert np.allclose(poses[-len(rise) :, :3], SHAKER[None, :3], atol=2e-3)


def test_far_from_the_palm_it_is_not_carried_and_the_seen_table_loses_it():
    trk = _tracker()
    far = [_palm([0.25, 0.3, 0.2]), _palm([0.25, 0.3, 0.3])]
    assert np.allclose(_carry(trk, far), SHAKER[None])
    # the table seen through where it stood: not there, and nothing carried it
    trk = _tracker()
    assert np.all(np.isnan(_carry(trk, far, TABLE_ONLY)))
    # lifted in front of it, the table seen through it loses it too; hidden behind
    # something nearer the camera (the hand, 30 cm away here), it is carried
    lift = [_palm([0.45, 0.08, 0.11]), _palm([0.45, 0.08, 0.16])]
    assert np.all(np.isnan(_carry(_tracker(), lift, TABLE_ONLY)))
    near = _view(np.full((240, 320), 0.3))
    assert np.allclose(_carry(_tracker(), lift, near)[0, :3], SHAKER[:3] + [0, 0, 0.05])


def test_only_carry_frames_in_a_row():
    trk = _tracker()
    trk.carry_frames = 3
    palms = [_palm([0.25, 0.3, 0.2])] * 6
    poses = _carry(trk, palms)
    assert np.all(np.isfinite(poses[:3])) and np.all(np.isnan(poses[3:]))


def test_beyond_counts_the_palm_spheres_projected_outside_the_image():
    traj = hand_motion(2)
    params = traj.hand[0].copy()
    trk = FrameTracker(KINECT_QVGA, TABLE, "BOTTLE", hand_scale=1.0).hands

    class Obs:
        table, intr = TABLE, KINECT_QVGA

    def share(p):
        c, _ = trk.geometry.spheres(p[None])
        uv, z = project(TABLE.to_camera(c[0, :N_PALM_SPHERES]), KINECT_QVGA)
        ok = (z > 0) & (uv[:, 0] >= -0.5) & (uv[:, 0] < 319.5)
        return 1 - np.mean(ok & (uv[:, 1] >= -0.5) & (uv[:, 1] < 239.5))

    assert trk._beyond(params, Obs) == share(params) == 0.0
    # slide the palm along the camera's x until it straddles the image's side
    right = TABLE.pose.R.T @ np.array([1.0, 0.0, 0.0])  # camera x in the table frame
    values = []
    for shift in np.linspace(0.0, 0.6, 25):
        p = params.copy()
        p[:3] += shift * right
        values.append(trk._beyond(p, Obs))
        assert values[-1] == share(p)
    assert values[-1] == 1.0 and any(0 < v < 1 for v in values)
    assert np.all(np.diff(values) >= 0)


def test_a_fit_beyond_the_image_is_reported_lost_and_the_track_goes_on():
    traj = hand_motion(3)
    r = Renderer(KINECT_QVGA, POSE)
    rng = np.random.default_rng(0)
    frames = [r.render(traj.hand[t], traj.object_class, traj.object_pose[t], rng) for t in range(3)]

    def run(max_beyond):
        trk = FrameTracker(KINECT_QVGA, TABLE, "BOTTLE", "right", HAND_BUDGETS["default"], 1.0)
        trk.hands.max_beyond = max_beyond
        trk.hands.reset(traj.hand[0])
        out = [trk.step(f.color, f.depth * 0.001)[0] for f in frames]
        return np.array(out), trk

    seen, _ = run(0.5)
    assert np.all(np.isfinite(seen[:, 0]))
    # every fit counts as beyond: never reported, yet tracked all along
    hidden, trk = run(-1.0)
    assert np.all(np.isnan(hidden))
    assert trk.hands.params is not None and trk.last_hand.beyond == 0.0
    assert np.allclose(trk.hands.params[:3], seen[-1, :3], atol=1e-9)
