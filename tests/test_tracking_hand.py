"""Hand model kinematics, the tile renderer and objective, and the hand tracker with a
deliberately mismatched (6% larger) hand model."""

import numpy as np
import pytest

from tests.tracking_scenes import hand_motion, held_turn_and_shake
from tracking._geom import quat_to_matrix, rotation_angle
from tracking.calibration import TableFrame
from tracking.camera import KINECT_QVGA
from tracking.hand_model import (
    REPORTED_COLUMNS,
    HandGeometry,
    finger_slice,
    joint_error,
    rest_pose,
)
from tracking.hand_tracker import HandTracker, observe_hand, render_tiles, tile_objective
from tracking.render import Renderer, default_camera
from tracking.segmentation import blue_mask, depth_gate, largest_blobs, skin_mask

POSE = default_camera(target=(0.45, 0.08, 0.12), distance=0.6)
TABLE = TableFrame(POSE)


def _observations(traj, seed=0, drawn=None):
    r = Renderer(KINECT_QVGA, POSE, hand_geometry=drawn)
    rng = np.random.default_rng(seed)
    out = []
    for t in range(len(traj)):
        f = r.render(traj.hand[t], traj.object_class, traj.object_pose[t], rng)
        depth = f.depth * 0.001
        gate = depth_gate(depth, KINECT_QVGA, TABLE)
        skin = largest_blobs(skin_mask(f.color) & gate)
        out.append(observe_hand(depth, skin, blue_mask(f.color) & gate, KINECT_QVGA, TABLE))
    return out


def test_kinematics_conventions():
    g = HandGeometry()
    p = rest_pose((0.0, 0.0, 0.0))
    p[7:] = 0.0
    j = g.joints(p)
    # identity palm: straight fingers point along +x, the index is on the thumb side (+y)
    idx, pinky = 3, 0
    assert np.all(np.diff(j[idx, :, 0]) > 0) and np.allclose(j[idx, :, 2], 0.0, atol=1e-9)
    assert j[idx, 0, 1] > j[pinky, 0, 1]
    # positive pitch flexes towards the palm (-z); positive yaw spreads towards the thumb
    q = p.copy()
    q[finger_slice("index").start] = 0.5
    assert g.joints(q)[idx, 3, 2] < -0.01
    q = p.copy()
    q[finger_slice("index").start + 1] = 0.3
    assert g.joints(q)[idx, 3, 1] > j[idx, 3, 1] + 0.01
    # the palm quaternion rotates everything rigidly
    q = p.copy()
    q[3:7] = (np.cos(0.4), 0.0, 0.0, np.sin(0.4))
    assert np.allclose(g.joints(q), j @ quat_to_matrix(q[3:7]).T)
    # scaling scales
    assert np.allclose(HandGeometry(scale=1.06).joints(p), 1.06 * j)


def test_sphere_model_batches():
    g = HandGeometry()
    params = np.tile(rest_pose(), (5, 1))
    params[:, 0] += np.arange(5) * 0.01
    c, r = g.spheres(params)
    assert c.shape == (5, len(r), 3) and np.all(r > 0.005)
    assert np.allclose(c[3] - c[0], [0.03, 0.0, 0.0])


def test_tile_renderer_against_ray_casting():
    """A lone finger-sized sphere's splatted depth matches the analytic front surface
    (the splat measures the lateral offset at the centre's depth: about r^2 / z off at
    the rim)."""
    from tracking.camera import Intrinsics

    intr = Intrinsics(400.0, 400.0, 31.5, 31.5, 64, 64)
    c = np.array([[[0.0, 0.0, 0.5]]])
    tiles = render_tiles(c, np.array([0.012]), intr, (0, 0, 64, 64), 64)[0]
    v, u = np.mgrid[0:64, 0:64]
    x, y = (u - 31.5) / 400.0, (v - 31.5) / 400.0
    # exact ray-sphere depth vs the splat's orthographic approximation: < 1 mm here
    a, b, cc = x * x + y * y + 1, 0.5, 0.25 - 0.012**2
    disc = b * b - a * cc
    exact = np.where(disc >= 0, (b - np.sqrt(np.maximum(disc, 0))) / a, np.inf)
    both = np.isfinite(exact) & np.isfinite(tiles)
    assert both.sum() > 0.9 * np.isfinite(exact).sum()
    assert np.max(np.abs(tiles[both] - exact[both])) < 0.0015
    assert np.abs(tiles[31, 31] - exact[31, 31]) < 1e-4


def test_objective_prefers_truth():
    traj = hand_motion(3)
    obs = _observations(traj)[1]
    g = HandGeometry(scale=1.06)
    from tracking.hand_tracker import _tile_window

    window = _tile_window(obs, traj.hand[1], g)
    hyp = np.tile(traj.hand[1], (4, 1))
    hyp[1, 0] += 0.02
    hyp[2, finger_slice("index").start] += 0.6
    hyp[3, 3:7] = (0.9, 0.3, 0.2, 0.1)
    e = tile_objective(hyp, obs, g, window)
    assert np.argmin(e) == 0 and np.all(e[1:] > e[0] + 0.01)


@pytest.fixture(scope="module")
def motion():
    traj = hand_motion(24)
    return traj, _observations(traj)


@pytest.mark.parametrize("method", ["lm"])
def test_tracks_with_mismatched_model(motion, method):
    traj, obs = motion
    trk = HandTracker(HandGeometry(scale=1.06), method=method)
    trk.reset(traj.hand[0])  # FORTH's protocol: the first frame's pose is known
    est = np.array([traj.hand[0]] + [trk.update(o).params for o in obs[1:]])
    palm = np.linalg.norm(est[:, :3] - traj.hand[:, :3], axis=1)
    angles = np.degrees(np.abs(est[:, REPORTED_COLUMNS] - traj.hand[:, REPORTED_COLUMNS]))
    assert np.median(palm) <= 0.010
    assert np.median(angles) <= 10.0
    assert np.mean(joint_error(est, traj.hand)) <= 0.010


def test_follows_a_held_object_through_turns_and_shakes():
    """Turning over at 12 degrees a frame needs the rotational part of the motion
    prediction; shaking by +-2 cm between frames defeats any constant-velocity model
    (the fit lands 1-3 cm off) and needs the palm carried by the object's motion."""
    traj = held_turn_and_shake(16)
    obs = _observations(traj)
    trk = HandTracker(HandGeometry(scale=1.06))
    trk.reset(traj.hand[0])
    est = [traj.hand[0]]
    for t in range(1, len(traj)):
        Ra, Rb = (
            quat_to_matrix(traj.object_pose[t - 1, 3:]),
            quat_to_matrix(traj.object_pose[t, 3:]),
        )
        R = Rb @ Ra.T
        motion = (R, traj.object_pose[t, :3] - R @ traj.object_pose[t - 1, :3])
        est.append(trk.update(obs[t], object_motion=motion).params)
    est = np.array(est)
    palm = np.linalg.norm(est[:, :3] - traj.hand[:, :3], axis=1)
    turn = np.degrees(
        rotation_angle(quat_to_matrix(est[:, 3:7]), quat_to_matrix(traj.hand[:, 3:7]))
    )
    assert np.median(palm) <= 0.005 and np.max(palm) <= 0.010
    assert np.max(turn) <= 8.0


def test_fits_the_hand_size():
    """A model 8% smaller than the hand loses the closing fist (the shorter fingers
    straighten to reach the points); the size fitted to the first frame errs on the
    large side and tracks it (the cost's minimum lies a few % above the true size)."""
    traj = hand_motion(24)
    obs = _observations(traj, drawn=HandGeometry(scale=1.08))
    errors = {}
    for search in (False, True):
        trk = HandTracker(HandGeometry())
        trk.reset(traj.hand[0])
        if search:
            assert 1.06 <= trk.fit_size(obs[0]) <= 1.15
        est = np.array([traj.hand[0]] + [trk.update(o).params for o in obs[1:]])
        errors[search] = np.mean(joint_error(est, traj.hand))
    assert errors[True] <= 0.006 and errors[False] > errors[True] + 0.002
    with pytest.raises(ValueError, match="current pose"):
        HandTracker().fit_size(obs[0])


def test_initialises_without_known_pose(motion):
    traj, obs = motion
    trk = HandTracker(HandGeometry(scale=1.06))
    # the forearm comes from the palm's -x side
    arm = quat_to_matrix(traj.hand[0, 3:7])[:, 0]
    e = trk.update(obs[0], arm_direction=arm)
    # a detection with no track before it is not reported, but the track starts there
    assert e.lost and e.unconfirmed and np.isnan(e.params).all()
    assert np.linalg.norm(trk.params[:3] - traj.hand[0, :3]) < 0.02
    e = trk.update(obs[1])
    assert not e.lost and not e.unconfirmed
    assert np.linalg.norm(e.params[:3] - traj.hand[1, :3]) < 0.02


def test_pso_budget_runs(motion):
    traj, obs = motion
    trk = HandTracker(HandGeometry(scale=1.06), method="pso", particles=16, generations=4)
    trk.reset(traj.hand[0])
    e = trk.update(obs[1])
    assert np.linalg.norm(e.params[:3] - traj.hand[1, :3]) < 0.02


def test_lost_without_skin(motion):
    _, obs = motion
    o = obs[0]
    empty = type(o)(o.points[:5], o.depth, o.skin & False, o.occluder, o.intr, o.table)
    trk = HandTracker()
    e = trk.update(empty)
    assert e.lost and np.isnan(e.params).all()
    with pytest.raises(ValueError, match="method"):
        HandTracker(method="gradient")


def test_spheres_beyond_the_image_border_are_judged_at_the_border(motion):
    """A hand partly out of view (the image cut through it) is not 'outside' where the
    allowed region reaches the border: past it the hand may go on; it is where the
    border pixel is not allowed.  Centres projected independently here."""
    from dataclasses import replace

    traj, obs = motion
    trk = HandTracker(HandGeometry(scale=1.06))
    params = traj.hand[0]
    centres, _ = trk.geometry.spheres(params[None])
    cam = TABLE.to_camera(centres[0])
    v = KINECT_QVGA.fy * cam[:, 1] / cam[:, 2] + KINECT_QVGA.cy
    cut = int(np.median(v))  # an image whose bottom edge runs through the hand
    intr = replace(KINECT_QVGA, height=cut)
    beyond = float(np.mean(np.rint(v) >= cut))
    assert 0.3 < beyond < 0.7
    o = obs[0]
    for allowed_rows, expected in ((cut, 0.0), (cut - 12, beyond)):
        allowed = np.zeros((cut, intr.width), bool)
        allowed[:allowed_rows] = True
        view = type(o)(o.points, o.depth[:cut], allowed, allowed & False, intr, TABLE, allowed)
        _, outside = trk._quality(params, view, trk._allowed(view))
        # the last 12 rows not allowed: every centre beyond the border is outside
        assert outside >= expected if expected else outside == 0.0


def test_a_short_loss_is_recovered_from_the_last_pose(motion):
    """One frame without the hand: the next frame's detection also starts from the
    lost track's last pose, which explains it, so the frame is reported (a pose from
    the segmentation alone would be marked unconfirmed)."""
    traj, obs = motion
    o = obs[0]
    empty = type(o)(o.points[:5], o.depth, o.skin & False, o.occluder, o.intr, o.table)
    trk = HandTracker(HandGeometry(scale=1.06))
    trk.reset(traj.hand[0])
    assert not trk.update(obs[1]).lost
    assert trk.update(empty).lost
    e = trk.update(obs[2])
    assert not e.lost and e.redetected and not e.unconfirmed
    assert np.linalg.norm(e.params[:3] - traj.hand[2, :3]) < 0.02
    # long after the loss the last pose is forgotten: a detection starts unconfirmed
    trk = HandTracker(HandGeometry(scale=1.06))
    trk.reset(traj.hand[0])
    for _ in range(trk.recall_frames + 1):
        trk.update(empty)
    assert trk.update(obs[2]).unconfirmed


def test_size_search_keeps_the_size_of_several_tracked_frames():
    """size_search: a provisional size on the first detection from a narrow grid
    (0.95-1.05), then the size refitted on the 12th, 18th, ... 36th tracked frames
    together, kept from then on (a hand 8% larger than the model: the cost's minimum
    lies a few % above the true size, as in test_fits_the_hand_size)."""
    traj = hand_motion(40)
    obs = _observations(traj, drawn=HandGeometry(scale=1.08))
    trk = HandTracker(HandGeometry(), size_search=True)
    scales = []
    for o in obs:
        trk.update(o)
        scales.append(trk.geometry.scale)
    assert 0.95 <= scales[0] <= 1.05
    assert len(set(scales[:35])) == 1  # unchanged until the 36th frame completes the views
    assert 1.06 <= scales[-1] <= 1.15 and scales[-1] != scales[0]


def _cut_view(o, traj_params, trk):
    """``o`` seen by a camera whose image ends at the row through the palm's centre:
    the blob reaches the bottom edge and the points below it are gone."""
    from dataclasses import replace

    centres, _ = trk.geometry.spheres(traj_params[None])
    cam = TABLE.to_camera(centres[0])
    cut = int(np.median(KINECT_QVGA.fy * cam[:, 1] / cam[:, 2] + KINECT_QVGA.cy))
    intr = replace(KINECT_QVGA, height=cut)
    pc = TABLE.to_camera(o.points)
    keep = KINECT_QVGA.fy * pc[:, 1] / pc[:, 2] + KINECT_QVGA.cy < cut - 0.5
    skin = o.skin[:cut]
    assert skin[-1].sum() >= 3 and keep.sum() >= 40  # the edge runs through the hand
    return type(o)(o.points[keep], o.depth[:cut], skin, o.occluder[:cut], intr, TABLE)


def test_no_track_starts_from_a_blob_the_border_cuts(motion):
    """A detection from a hand the image's edge cuts fits the whole model to the part
    in view: it starts no track (the frame is lost and unconfirmed, the next frame
    detects afresh, so a hand back in view is found); a lost track's last pose that explains such a frame is kept."""
    traj, obs = motion
    trk = HandTracker(HandGeometry(scale=1.06))
    cut = _cut_view(obs[0], traj.hand[0], trk)
    e = trk.update(cut)
    assert e.lost and np.isnan(e.params).all() and trk.params is None
    # the whole hand in view: the track starts (as test_initialises_without_known_pose)
    assert trk.update(obs[0]).unconfirmed and trk.params is not None
    # a track lost for a frame, recalled from its last pose on a cut frame
    trk = HandTracker(HandGeometry(scale=1.06))
    trk.reset(traj.hand[0])
    assert not trk.update(obs[1]).lost
    o = obs[2]
    assert trk.update(
        type(o)(o.points[:5], o.depth, o.skin & False, o.occluder, o.intr, TABLE)
    ).lost
    e = trk.update(_cut_view(obs[2], traj.hand[2], trk))
    assert not e.unconfirmed and trk.params is not None


def test_the_occluder_hides_only_spheres_behind_its_surface(motion):
    """Depth order: over the occluder's pixels a hand sphere whose near side is in front
    of the occluder's observed surface would have been seen as skin, so the silhouette
    term penalises it; behind the surface it is hidden and costs nothing.  Here
    everything is allowed and a rectangle is the occluder: the penalised spheres are
    those whose centres project into the rectangle (less its one-pixel rim) when the
    occluder's surface lies behind the hand, none when it lies in front."""
    traj, obs = motion
    o, params = obs[0], traj.hand[0]
    trk = HandTracker(HandGeometry(scale=1.06), depth_order=True)
    centres, radii = trk.geometry.spheres(params[None])
    cam = TABLE.to_camera(centres[0])
    u = np.rint(KINECT_QVGA.fx * cam[:, 0] / cam[:, 2] + KINECT_QVGA.cx).astype(int)
    v = np.rint(KINECT_QVGA.fy * cam[:, 1] / cam[:, 2] + KINECT_QVGA.cy).astype(int)
    assert np.all((v >= 0) & (v < KINECT_QVGA.height))  # the rectangle spans the rows
    shape = (KINECT_QVGA.height, KINECT_QVGA.width)
    occluder = np.zeros(shape, bool)
    u0, u1 = u.min() - 5, int(np.median(u))  # the rectangle covers about half the hand
    occluder[:, u0:u1] = True
    over = (u > u0) & (u < u1 - 1)  # centres on the rectangle less its rim
    assert 0.2 < over.mean() < 0.8
    allowed = np.ones(shape, bool)
    behind, in_front = cam[:, 2].max() + 0.05, cam[:, 2].min() - 0.05
    none = np.zeros(len(cam), bool)
    for surface, order, expected in (
        (behind, True, over),
        (in_front, True, none),
        (behind, False, none),
    ):
        depth = np.where(occluder, surface, 0.5)
        view = type(o)(o.points, depth, allowed & ~occluder, occluder, o.intr, TABLE, allowed)
        trk.depth_order = order
        r, _ = trk._residuals(params, view, trk._allowed(view), False)
        assert np.array_equal(r[len(o.points) :] > 0, expected)
