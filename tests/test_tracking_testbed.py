"""The renderer's own hand, its Kinect-like sensor, the named render settings, the
left-handed mirror of a performance and the errors after the best constant offsets."""

import numpy as np
import pytest

from tracking._geom import matrix_to_quat, quat_to_matrix, rot_x, rot_z
from tracking.camera import Intrinsics, look_at
from tracking.drawn_hand import DrawnHand
from tracking.hand_model import HandGeometry, rest_pose
from tracking.render import (
    LABEL_HAND,
    LABEL_SLEEVE,
    KinectSensor,
    Renderer,
    _hit_cone,
    _hit_ellipsoid,
)
from tracking.testbed import (
    GROUPS,
    REPORT_SETTINGS,
    SEEN_FRESH_SETTINGS,
    SETTINGS,
    TUNING_SETTINGS,
    USED_REPORT_SETTINGS,
    mirror_trajectory,
    offset_errors,
    setting_trajectory,
)


def _march(d, inside, t_min=0.9, t_max=1.1, n=2001):
    """First ray parameter t (brute force, along rays d (P, 3) from the origin, steps
    of 1e-4) where ``inside`` (points (..., 3) -> bool) holds; inf if never."""
    ts = np.linspace(t_min, t_max, n)
    pts = ts[None, :, None] * d[:, None, :]
    hit = inside(pts)
    first = np.argmax(hit, axis=1)
    return np.where(hit.any(axis=1), ts[first], np.inf)


def test_cone_and_ellipsoid_against_ray_marching():
    rng = np.random.default_rng(0)
    d = np.column_stack([rng.uniform(-0.06, 0.06, (600, 2)), np.ones(600)])
    m = np.array([0.01, -0.01, 1.0])
    w = np.array([1.0, 0.4, 0.3])
    w /= np.linalg.norm(w)
    h, ra, rb = 0.04, 0.03, 0.012

    def in_cone(p):
        q = p - m
        s = q @ w
        radial = np.linalg.norm(q - s[..., None] * w, axis=-1)
        return (np.abs(s) <= h) & (radial <= ra + (rb - ra) * (s + h) / (2 * h))

    exact = _hit_cone(d, m, w, h, ra, rb)
    brute = _march(d, in_cone)
    # the open cone has no caps: compare the rays that enter through its side
    with np.errstate(invalid="ignore"):
        s_axis = (brute[:, None] * d - m) @ w
    side = np.isfinite(brute) & (np.abs(s_axis) < h - 1e-3)
    assert side.sum() > 40
    assert np.allclose(exact[side], brute[side], atol=2e-4)
    # a ray that misses the solid misses the surface (but for grazing rays, which
    # the marching steps over)
    assert np.mean(np.isfinite(exact[np.isinf(brute)])) < 0.02
    R = quat_to_matrix(matrix_to_quat(rot_z(0.7) @ rot_x(0.3)))
    semi = np.array([0.05, 0.03, 0.015])

    def in_ellipsoid(p):
        return np.sum(((p - m) @ R / semi) ** 2, axis=-1) <= 1.0

    e = _hit_ellipsoid(d, m, R, semi)
    b = _march(d, in_ellipsoid)
    assert np.isfinite(e).sum() > 50
    assert (
        np.array_equal(np.isfinite(e), np.isfinite(b))
        or np.mean(np.isfinite(e) != np.isfinite(b)) < 0.02
    )
    both = np.isfinite(e) & np.isfinite(b)
    assert np.allclose(e[both], b[both], atol=2e-4)


def test_drawn_hand_is_not_the_trackers_model():
    p = rest_pose((0.3, 0.2, 0.1))
    drawn = DrawnHand().joints(p)
    fitted = HandGeometry().joints(p)
    gap = np.linalg.norm(drawn - fitted, axis=-1)
    # other proportions and another palm-centre convention: centimetres apart
    assert np.median(gap) > 0.008
    # but the same meaning of the parameters: fingers along +x, thumb towards +y
    assert np.all(np.diff(drawn[3, :, 0]) > 0)
    assert drawn[3, 0, 1] > drawn[0, 0, 1]
    # flexing a finger moves its tip towards the palm side (-z)
    q = p.copy()
    q[7 + 4 * 3] = 1.0  # index mcp pitch
    assert DrawnHand().joints(q)[3, 3, 2] < drawn[3, 3, 2] - 0.02
    # the left hand is the mirror in the palm frame; scale scales about the origin
    left = DrawnHand(side="left").joints(p)
    assert np.allclose(left[..., 1] - 0.2, -(drawn[..., 1] - 0.2))
    big = DrawnHand(scale=1.08).joints(p)
    assert np.allclose(big - p[:3], 1.08 * (drawn - p[:3]))
    with pytest.raises(ValueError, match="side"):
        DrawnHand(side="both")


def test_drawn_hand_renders_skin_forearm_and_sleeve():
    intr = Intrinsics(262.5, 262.5, 79.5, 59.5, 160, 120)
    pose = look_at((0.3, 0.6, 0.6), (0.3, 0.2, 0.1))
    hand = rest_pose((0.3, 0.2, 0.1))
    r = Renderer(intr, pose, hand_geometry=DrawnHand(side="left"))
    f = r.render(hand, None, None, np.random.default_rng(0))
    assert (f.labels == LABEL_HAND).sum() > 150
    assert (f.labels == LABEL_SLEEVE).sum() > 50


def test_kinect_sensor_quantisation_shadow_and_missing_share():
    intr = Intrinsics(262.5, 262.5, 79.5, 59.5, 160, 120)
    # a flat wall 1 m away with a box 0.3 m in front of it, straight on
    pose = look_at((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0))
    sensor = KinectSensor(disparity_noise=0.0, missing=0.0, edge_drop=0.0)
    r = Renderer(intr, pose, sensor=sensor)
    f = r.render(None, "BOX", np.array([0.0, 0.0, 0.3, 1, 0, 0, 0]), np.random.default_rng(0))
    # depth comes in disparity steps of 1/8 native pixel: near 1 m (a tilted view of
    # the table) neighbouring depth values lie z^2 / (8 f b) apart, ~2.9 mm, not 1 mm
    tilted = Renderer(intr, look_at((0.0, 0.6, 0.8), (0.0, 0.0, 0.0)), sensor=sensor)
    t = tilted.render(None, None, None, np.random.default_rng(0)).depth
    values = np.unique(t[t > 0]) * 0.001
    near = values[(values > 0.95) & (values < 1.05)]
    gaps = np.diff(near)
    fb = sensor.native_fx * sensor.baseline
    assert len(near) > 5
    assert np.allclose(gaps, near[:-1] ** 2 / (8 * fb), rtol=0.25, atol=0.0007)
    # the projector (at +x) cannot light a band on the wall left of the box: its width
    # is fx b (1 / z_box - 1 / z_wall) pixels
    row = 60
    box = np.nonzero(np.abs(f.true_depth[row] - f.true_depth[row].min()) < 0.05)[0]
    left = box.min()
    band = np.nonzero(f.depth[row, :left] == 0)[0]
    z_box, z_wall = f.true_depth[row, left], f.true_depth[row, left - 12]
    expected = intr.fx * sensor.baseline * (1 / z_box - 1 / z_wall)
    assert band.size > 0 and abs((left - band.min()) - expected) <= 1.5
    # no shadow on the right of the box
    assert np.all(f.depth[row, box.max() + 1 : box.max() + 6] > 0)
    # the share of missing pixels is what the sensor asks for
    noisy = Renderer(intr, pose, sensor=KinectSensor(missing=0.06))
    g = noisy.render(None, "BOX", np.array([0.0, 0.0, 0.3, 1, 0, 0, 0]), np.random.default_rng(1))
    assert 0.055 <= np.mean(g.depth == 0) <= 0.075


def test_settings_are_named_disjoint_and_cover_both_hands_and_resolutions():
    groups = ((TUNING_SETTINGS, "tuning"), (REPORT_SETTINGS, "report"))
    used = ((SEEN_FRESH_SETTINGS, "used"), (USED_REPORT_SETTINGS, "used"))
    for group, role in groups + used:
        assert {s.role for s in group} == {role}
        assert {(s.side, s.width) for s in group} == {
            ("left", 320),
            ("left", 640),
            ("right", 320),
            ("right", 640),
        }
        for s in group:
            assert 0.7 <= s.distance <= 1.1 and 40 <= s.elevation <= 65
            assert 0.92 <= s.hand_scale <= 1.08 and 0.03 <= s.sensor.missing <= 0.09
    # the reported group: the hand sizes, and no seed shared with any other
    assert all(0.96 <= s.hand_scale <= 1.04 for s in REPORT_SETTINGS)
    everything = TUNING_SETTINGS + REPORT_SETTINGS + SEEN_FRESH_SETTINGS + USED_REPORT_SETTINGS
    names = [s.name for s in everything]
    assert len(set(names)) == len(names) and set(names) == set(SETTINGS)
    assert set(GROUPS) == {"tuning", "report", "used_fresh", "used_report"}
    seeds = [s.seed for s in everything]
    assert len(set(seeds)) == len(seeds)


def test_mirror_keeps_the_grasp_and_is_an_involution():
    traj = setting_trajectory(TUNING_SETTINGS[0], 80)
    left = mirror_trajectory(traj)
    Rh, Rl = quat_to_matrix(traj.hand[:, 3:7]), quat_to_matrix(left.hand[:, 3:7])
    assert np.allclose(np.linalg.det(Rl), 1.0)
    # the object relative to the palm: mirrored in the palm frame's y
    D = np.diag([1.0, -1.0, 1.0])
    rel = np.einsum("tji,tj->ti", Rh, traj.object_pose[:, :3] - traj.hand[:, :3])
    rel_l = np.einsum("tji,tj->ti", Rl, left.object_pose[:, :3] - left.hand[:, :3])
    assert np.allclose(rel_l, rel @ D)
    # a left hand drawn at the mirrored pose is the right hand's mirror image
    jr = DrawnHand().joints(traj.hand[40])
    jl = DrawnHand(side="left").joints(left.hand[40])
    assert np.allclose(jl[..., 0], 1.0 - jr[..., 0]) and np.allclose(jl[..., 1:], jr[..., 1:])
    back = mirror_trajectory(left)
    assert np.allclose(back.hand[:, :3], traj.hand[:, :3])
    assert np.allclose(quat_to_matrix(back.hand[:, 3:7]), Rh)
    assert np.all(np.sum(left.hand[1:, 3:7] * left.hand[:-1, 3:7], axis=1) > 0)


def test_offset_errors_remove_constant_conventions_only():
    traj = setting_trajectory(TUNING_SETTINGS[1], 60)
    R = quat_to_matrix(traj.hand[:, 3:7])
    est = traj.hand.copy()
    offset = np.array([0.012, -0.004, 0.02])  # another palm centre, in the palm frame
    est[:, :3] += R @ offset
    D = rot_z(0.2) @ rot_x(-0.1)  # other palm axes
    est[:, 3:7] = matrix_to_quat(R @ D)
    est[:, 7:] += 0.1  # another zero of the angles
    obj = traj.object_pose.copy()
    e = offset_errors(est, obj, traj)
    assert np.allclose(e["palm_offset"], offset)
    assert np.allclose(e["palm_rotation_offset"], D)
    assert np.nanmax(e["palm_mm"]) < 1e-6 and np.nanmax(e["palm_deg"]) < 1e-3
    assert np.nanmax(e["finger_deg"]) < 1e-6 and np.nanmax(e["object_mm"]) < 1e-6
    # a real error is not an offset: 10 mm of noise along table x stays about 10 mm
    est[:, 0] += np.where(np.arange(len(est)) % 2 == 0, 0.01, -0.01)
    est[5] = np.nan
    e = offset_errors(est, obj, traj)
    assert np.isnan(e["palm_mm"][5])
    assert 7.0 < np.nanmedian(e["palm_mm"]) < 13.0
