"""Tests of models.hhmm.features: the observation layer (quaternions, velocities, scaling)."""

from __future__ import annotations

import numpy as np
import pytest

import dbn
from models.hhmm.features import (
    FeaturePipeline,
    ObservationFeatures,
    OptionError,
    backward_difference,
    discrete_indices,
    norm,
    planar,
    quaternion_hemisphere,
    quaternion_up,
)


def _random_rotation_path(rng, T=50):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = np.linspace(0, 1.8 * np.pi, T)  # more than 180 degrees: w changes sign
    return np.column_stack([np.cos(angle / 2), np.outer(np.sin(angle / 2), axis)])


def test_quaternion_hemisphere_continuous_and_first_frame_positive():
    rng = np.random.default_rng(0)
    q = _random_rotation_path(rng)
    flips = rng.random(len(q)) < 0.5
    noisy = np.where(flips[:, None], -q, q)
    noisy[0] = -noisy[0] if noisy[0, 0] > 0 else noisy[0]  # start on the wrong side
    noisy[10:13] = np.nan  # a tracking gap
    out = quaternion_hemisphere(noisy)
    valid = ~np.isnan(out).any(axis=1)
    v = out[valid]
    assert v[0, 0] >= 0
    assert np.all(np.einsum("ij,ij->i", v[1:], v[:-1]) > 0)
    # the same rotations: each row is +-1 times the input
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", v, q[valid])), 1.0, atol=1e-12)
    assert np.isnan(out[10:13]).all()


def test_backward_difference_propagates_nan():
    x = np.arange(10.0)[:, None] * np.array([[1.0, 2.0]])
    x[5, 0] = np.nan
    v = backward_difference(x, 2)
    assert np.isnan(v[:2]).all()
    np.testing.assert_allclose(v[2:5, 1], 2.0)
    assert np.isnan(v[5, 0]) and np.isnan(v[7, 0]) and not np.isnan(v[6, 0])
    np.testing.assert_allclose(v[6, 0], 1.0)


def test_standardisation_fitted_on_training_data_only():
    rng = np.random.default_rng(1)
    train = [{"a": rng.normal(5, 2, 200), "b": rng.normal(-1, 0.5, 200)} for _ in range(3)]
    f = ObservationFeatures("o", ["a", "b"], derive="both", lag=1, standardize=True).fit(train)
    z = np.concatenate([f.transform(s) for s in train])
    np.testing.assert_allclose(np.nanmean(z, axis=0), 0, atol=1e-12)
    np.testing.assert_allclose(np.nanstd(z, axis=0), 1, atol=1e-12)
    assert z.shape[1] == 4 and f.dim == 4
    test = {"a": np.full(5, 5.0), "b": np.full(5, -1.0)}
    assert np.abs(f.transform(test)[:, :2]).max() < 0.1
    with pytest.raises(dbn.errors.EvidenceError, match="not fitted"):
        ObservationFeatures("o", ["a"], standardize=True).transform(test)


def test_every_and_discrete_columns():
    f = ObservationFeatures("obj", ["object"], states=["MUG", "BOX"], every=3)
    out = f.transform({"object": ["MUG", "BOX", None, "BOX", "", "MUG", "BOX"]})
    assert out.tolist() == [0, -1, -1, 1, -1, -1, 1]
    assert discrete_indices([0, 1, -1], ["a", "b"], "x").tolist() == [0, 1, -1]
    with pytest.raises(dbn.errors.EvidenceError, match="frame 1: unknown state 'CUP'"):
        discrete_indices(["MUG", "CUP"], ["MUG"], "column 'object'")


def test_missing_column_is_an_evidence_error():
    f = ObservationFeatures("hand", ["hand_x", "hand_y"])
    with pytest.raises(dbn.errors.EvidenceError, match="hand_y"):
        f.transform({"hand_x": np.zeros(3)})


def test_online_features_equal_offline():
    rng = np.random.default_rng(2)
    T = 40
    q = _random_rotation_path(rng, T)
    q[rng.random(T) < 0.3] *= -1
    seq = {
        "hand_x": rng.normal(size=T),
        "hand_y": rng.normal(size=T),
        "object_qw": q[:, 0],
        "object_qx": q[:, 1],
        "object_qy": q[:, 2],
        "object_qz": q[:, 3],
        "object": ["MUG"] * T,
    }
    seq["hand_x"][7] = np.nan
    pipe = FeaturePipeline(
        [
            ObservationFeatures("h", ["hand_x", "hand_y"], derive="both", lag=3, standardize=True),
            ObservationFeatures(
                "q", ["object_qw", "object_qx", "object_qy", "object_qz"], derive="velocity", lag=2
            ),
            ObservationFeatures("c", ["object"], states=["MUG", "BOX"], every=4),
        ]
    ).fit([seq])
    assert pipe.features["q"].quaternion  # inferred from the column names
    offline = pipe.transform(seq)
    online = pipe.online()
    rows = [online.step({k: v[t] for k, v in seq.items()}) for t in range(T)]
    for name in ("h", "q"):
        np.testing.assert_allclose(np.array([r[name] for r in rows]), offline[name], atol=1e-12)
    assert [r["c"] for r in rows] == offline["c"].tolist()


def test_quaternion_up_is_the_third_row_of_the_rotation_sign_and_heading_invariant():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(3)
    rot = Rotation.random(20, random_state=4)
    q = rot.as_quat()[:, [3, 0, 1, 2]]  # scipy is scalar-last
    up = quaternion_up(q)
    np.testing.assert_allclose(up, rot.as_matrix()[:, 2, :], atol=1e-12)
    np.testing.assert_allclose(quaternion_up(-q), up, atol=1e-12)
    np.testing.assert_allclose(quaternion_up(2.5 * q), up, atol=1e-12)  # normalised
    heading = Rotation.from_euler("z", rng.uniform(-np.pi, np.pi, (20, 1)))
    turned = (heading * rot).as_quat()[:, [3, 0, 1, 2]]
    np.testing.assert_allclose(quaternion_up(turned), up, atol=1e-12)
    q[3] = np.nan
    assert np.isnan(quaternion_up(q)[3]).all()


def test_planar_norm_origin_and_speed():
    x = np.array([[3.0, 4.0, 1.0], [0.0, 1.0, 2.0], [np.nan, 0.0, 0.0], [6.0, 8.0, 5.0]])
    np.testing.assert_allclose(planar(x[[0, 1, 3]]), [[5.0, 1.0], [1.0, 2.0], [10.0, 5.0]])
    assert np.isnan(planar(x)[2, 0]) and planar(x)[2, 1] == 0.0
    np.testing.assert_allclose(norm(x[[0, 3]]), [[np.sqrt(26.0)], [np.sqrt(125.0)]])
    cols = {"a": x[:, 0], "b": x[:, 1], "c": x[:, 2]}
    f = ObservationFeatures("o", ["a", "b", "c"], origin="start", derive=["raw", "speed"])
    out = f.transform(cols)
    assert f.dim == 4 and out.shape == (4, 4)
    np.testing.assert_allclose(out[0, :3], 0.0)
    assert np.isnan(f.transform({**cols, "a": [np.nan, 0.0, 1.0, 2.0]})[0, :3]).all()
    np.testing.assert_allclose(out[3, :3], [3.0, 4.0, 4.0])
    np.testing.assert_allclose(out[1, 3], np.sqrt(9.0 + 9.0 + 1.0))
    assert np.isnan(out[0, 3]) and np.isnan(out[2, 3]) and np.isnan(out[3, 3])
    g = ObservationFeatures("o", ["a", "b", "c"], transform="planar", derive="both", lag=1)
    assert g.dim == 4
    np.testing.assert_allclose(g.transform(cols)[1], [1.0, 2.0, -4.0, 1.0])


def test_bad_feature_options_are_parameter_errors():
    with pytest.raises(dbn.errors.ParameterError, match="transform 'up' takes 4 columns"):
        ObservationFeatures("o", ["a", "b", "c"], transform="up")
    with pytest.raises(dbn.errors.ParameterError, match="transform: expected one of"):
        ObservationFeatures("o", ["a"], transform="log")
    with pytest.raises(dbn.errors.ParameterError, match="derive"):
        ObservationFeatures("o", ["a"], derive=["raw", "acceleration"])
    with pytest.raises(dbn.errors.ParameterError, match="origin does not apply"):
        ObservationFeatures("o", ["o_qw", "o_qx", "o_qy", "o_qz"], origin="start")


def test_online_features_equal_offline_for_derived_features():
    rng = np.random.default_rng(5)
    T = 30
    q = _random_rotation_path(rng, T)
    q[rng.random(T) < 0.3] *= -1
    seq = {f"h{c}": rng.normal(size=T) for c in "xyz"}
    seq.update({f"o{c}": rng.normal(size=T) for c in "xyz"})
    seq.update({f"q_q{c}": q[:, i] for i, c in enumerate("wxyz")})
    seq["hx"][0] = np.nan  # the origin is the first complete frame
    seq["ox"][9:12] = np.nan
    H, O = ["hx", "hy", "hz"], ["ox", "oy", "oz"]
    pipe = FeaturePipeline(
        [
            ObservationFeatures("d", H, origin="start", transform="planar", derive="both", lag=2),
            ObservationFeatures("r", H, relative_to=O, transform="norm", derive=["raw", "speed"]),
            ObservationFeatures(
                "u",
                ["q_qw", "q_qx", "q_qy", "q_qz"],
                transform="up",
                lag=3,
                derive=["velocity", "raw"],
                standardize=True,
            ),
        ]
    ).fit([seq])
    offline = pipe.transform(seq)
    online = pipe.online()
    rows = [online.step({k: v[t] for k, v in seq.items()}) for t in range(T)]
    for name in ("d", "r", "u"):
        np.testing.assert_allclose(np.array([r[name] for r in rows]), offline[name], atol=1e-12)


# ---------------------------------------------------------------------- columns_of (sampling)
@pytest.mark.parametrize(
    "options",
    [
        {},
        {"derive": "velocity", "lag": 3},
        {
            "derive": ["velocity"],
            "lag": 1,
            "standardize": True,
            "scaler": {"mean": [1, -2], "scale": [0.5, 3]},
        },
        {"standardize": True, "scaler": {"mean": [0.5, 0.0], "scale": [2.0, 1.0]}, "every": 2},
    ],
)
def test_columns_of_gives_columns_whose_features_are_the_values(options):
    f = ObservationFeatures("o", ["a", "b"], **options)
    values = np.random.default_rng(0).normal(size=(20, 2))
    cols = f.columns_of(values)
    assert set(cols) == {"a", "b"}
    back = ObservationFeatures("o", ["a", "b"], **{**options, "every": 1}).transform(cols)
    lag = f.lag if f.outputs == ("velocity",) else 0
    np.testing.assert_allclose(back[lag:], values[lag:], atol=1e-12)
    assert np.isnan(back[:lag]).all()


def test_columns_of_a_discrete_node_gives_state_names():
    f = ObservationFeatures("o", ["tool"], states=["can", "sponge"])
    assert f.columns_of(np.array([1, 0, 1]))["tool"].tolist() == ["sponge", "can", "sponge"]


@pytest.mark.parametrize(
    "options, key",
    [
        ({"derive": "both"}, "derive"),
        ({"derive": ["velocity", "speed"]}, "derive"),
        ({"transform": "norm"}, "transform"),
        ({"origin": "start"}, "origin"),
        ({"relative_to": ["c", "d"]}, "relative_to"),
    ],
)
def test_columns_of_refuses_features_that_lose_information(options, key):
    f = ObservationFeatures("o", ["a", "b"], **options)
    assert f.not_invertible()[0] == key
    with pytest.raises(dbn.errors.ParameterError) as info:
        f.columns_of(np.zeros((3, f.dim)))
    assert info.value.key == key


def test_columns_of_refuses_a_quaternion():
    f = ObservationFeatures("o", ["h_qw", "h_qx", "h_qy", "h_qz"])
    assert f.not_invertible()[0] == "quaternion"


@pytest.mark.parametrize(
    "options, key, detail",
    [
        ({"transform": "log"}, "transform", "expected one of"),
        ({"derive": ["raw", "acceleration"]}, "derive", "expected a non-empty list"),
        ({"transform": "up"}, "transform", "transform 'up' takes 4 columns, got 1"),
    ],
)
def test_option_errors_carry_the_key_and_the_bare_message(options, key, detail):
    """A spec reader extends its YAML path with ``key`` and quotes ``detail``: both are
    carried by the error, so that nobody parses them out of its text."""
    with pytest.raises(OptionError) as info:
        ObservationFeatures("o", ["a"], **options)
    assert info.value.key == key
    assert info.value.detail.startswith(detail)
    assert str(info.value).startswith("observation 'o': ")
    assert str(info.value).endswith(info.value.detail)


# ---------------------------------------------------------------------- central, seconds
def _central_by_definition(x, lag):
    """(x[t + a] - x[t - b]) / lag with a = lag // 2, b = lag - a, NaN off the ends,
    written out frame by frame."""
    a, b = lag // 2, lag - lag // 2
    out = np.full_like(x, np.nan)
    for t in range(len(x)):
        if t - b >= 0 and t + a < len(x):
            out[t] = (x[t + a] - x[t - b]) / lag
    return out


@pytest.mark.parametrize("lag", [1, 2, 5])
def test_central_difference_is_centred_on_the_frame(lag):
    x = np.random.default_rng(lag).normal(size=(17, 2))
    f = ObservationFeatures("v", ["a", "b"], derive="velocity", lag=lag, difference="central")
    got = f.transform({"a": x[:, 0], "b": x[:, 1]})
    np.testing.assert_allclose(got, _central_by_definition(x, lag), atol=1e-15)
    # a straight line's central difference is its slope at every inner frame, and the
    # feature of frame t no longer trails the motion by lag / 2 frames
    line = 0.25 * np.arange(20.0)
    v = ObservationFeatures("v", ["a"], derive="velocity", lag=lag, difference="central")
    inner = v.transform({"a": line})[:, 0]
    np.testing.assert_allclose(inner[~np.isnan(inner)], 0.25)
    assert np.isnan(inner).sum() == lag


def test_lag_in_seconds_gives_frames_from_fps_and_velocity_per_second():
    t30, t60 = np.arange(60) / 30.0, np.arange(120) / 60.0
    f = ObservationFeatures("v", ["a"], derive="velocity", lag_seconds=0.1)
    # x = t^2: the backward difference over 0.1 s at time t is 2t - 0.1 per second at
    # either frame rate (3 frames at 30 fps, 6 at 60)
    v30 = f.transform({"a": t30**2, "fps": 30.0})[:, 0]
    v60 = f.transform({"a": t60**2, "fps": 60.0})[:, 0]
    assert f.frames_of_lag(30.0) == (3, 30.0) and f.frames_of_lag(60.0) == (6, 60.0)
    np.testing.assert_allclose(v30[3:], 2 * t30[3:] - 0.1, atol=1e-12)
    np.testing.assert_allclose(v60[6:], 2 * t60[6:] - 0.1, atol=1e-12)
    # no fps: the data format's default, 30 frames/s
    np.testing.assert_array_equal(f.transform({"a": t30**2}), f.transform({"a": t30**2, "fps": 30}))
    with pytest.raises(dbn.errors.EvidenceError, match="lag_seconds needs a frame rate"):
        f.transform({"a": t30, "fps": 0})
    with pytest.raises(OptionError, match="lag_seconds"):
        ObservationFeatures("v", ["a"], derive="velocity", lag_seconds=-1)
    with pytest.raises(OptionError, match="difference"):
        ObservationFeatures("v", ["a"], derive="velocity", difference="forward")


@pytest.mark.parametrize("fps", [15.0, 50.0])
def test_online_features_with_look_ahead_equal_offline_after_their_delay(fps):
    rng = np.random.default_rng(int(fps))
    T = 41
    seq = {f"h{c}": rng.normal(size=T) for c in "xyz"}
    seq["hx"][10:13] = np.nan
    seq["object"] = ["MUG"] * T
    H = ["hx", "hy", "hz"]
    pipe = FeaturePipeline(
        [
            ObservationFeatures(
                "c", H, derive="both", lag=5, difference="central", standardize=True
            ),
            ObservationFeatures(
                "s", H, derive=["speed", "speed_rate"], lag_seconds=0.2, difference="central"
            ),
            ObservationFeatures("r", H, derive=["raw", "speed_rate"], lag=3),
            ObservationFeatures("b", H, origin="start", derive="both", lag=2),
            ObservationFeatures("k", ["object"], states=["MUG", "BOX"], every=3),
        ]
    ).fit([{**seq, "fps": fps}])
    offline = pipe.transform({**seq, "fps": fps})
    online = pipe.online(fps)
    # the speed's rate differences twice: twice the look-ahead of its lag
    assert online.delay == max(5 // 2, 2 * (max(1, round(0.2 * fps)) // 2))
    rows = [online.step({k: v[t] for k, v in seq.items()}) for t in range(T)]
    assert rows[: online.delay] == [None] * online.delay
    rows = rows[online.delay :] + online.flush()
    assert len(rows) == T
    for name in ("c", "s", "r", "b"):
        np.testing.assert_allclose(np.array([r[name] for r in rows]), offline[name], atol=1e-12)
    assert [r["k"] for r in rows] == offline["k"].tolist()


def test_speed_rate_is_the_speed_difference_and_tells_starting_from_ending():
    # a minimum-jerk-like bump along x: speeding up, then slowing down
    s = np.linspace(0, 1, 41)
    x = 10 * s**3 - 15 * s**4 + 6 * s**5
    f = ObservationFeatures(
        "m", ["a", "b"], derive=["speed", "speed_rate"], lag=2, difference="central"
    )
    got = f.transform({"a": x, "b": np.zeros_like(x)})
    speed = np.abs(_central_by_definition(x[:, None], 2))[:, 0]
    np.testing.assert_allclose(got[:, 0], speed, atol=1e-15)
    np.testing.assert_allclose(
        got[:, 1], _central_by_definition(speed[:, None], 2)[:, 0], atol=1e-15
    )
    assert (got[3:18, 1] > 0).all() and (got[23:-3, 1] < 0).all()


def test_running_extremes_by_definition_and_online():
    """``least`` / ``most``: the running min / max since the start, missing frames
    skipped (NaN until the first valid one); online equal to offline, here with a
    central difference beside them, so that the window drops frames and the stream
    returns each frame after its delay."""
    rng = np.random.default_rng(11)
    T = 40
    a = rng.normal(size=T)
    b = rng.normal(size=T)
    a[:3] = np.nan
    a[17:21] = np.nan
    b[25] = np.nan
    seq = {"a": a, "b": b, "fps": 30.0}
    f = ObservationFeatures(
        "m", ["a", "b"], derive=["least", "most", "velocity"], lag=4, difference="central"
    )
    pipe = FeaturePipeline([f]).fit([seq])
    got = pipe.transform(seq)["m"]
    want_least = np.array(
        [
            [np.nanmin(x[: t + 1]) if np.isfinite(x[: t + 1]).any() else np.nan for x in (a, b)]
            for t in range(T)
        ]
    )
    want_most = np.array(
        [
            [np.nanmax(x[: t + 1]) if np.isfinite(x[: t + 1]).any() else np.nan for x in (a, b)]
            for t in range(T)
        ]
    )
    np.testing.assert_array_equal(got[:, :2], want_least)
    np.testing.assert_array_equal(got[:, 2:4], want_most)
    online = pipe.online(30.0)
    rows = [online.step({k: seq[k][t] for k in ("a", "b")}) for t in range(T)]
    rows = rows[online.delay :] + online.flush()
    np.testing.assert_array_equal(np.array([r["m"] for r in rows]), got)


def _lean_sequence(rng, T=40, heading=0.0):
    """An object tilting towards, then away from, a hand that starts 0.4 m off, in a
    scene turned by ``heading`` about the vertical (positions and orientations)."""
    from scipy.spatial.transform import Rotation

    turn = Rotation.from_euler("z", heading)
    obj = np.column_stack([np.full(T, 0.1), np.full(T, -0.2), np.zeros(T)])
    hand = obj + np.array([0.4 * np.cos(0.7), 0.4 * np.sin(0.7), 0.1])
    hand[5:] += rng.normal(scale=0.05, size=(T - 5, 3))  # only the start sets the axis
    # tilt about the horizontal axis perpendicular to object -> hand: +/- 60 degrees
    towards = np.array([np.cos(0.7), np.sin(0.7), 0.0])
    hinge = np.cross([0.0, 0.0, 1.0], towards)
    angle = np.deg2rad(60) * np.sin(np.linspace(0, 2 * np.pi, T))
    rot = turn * Rotation.from_rotvec(angle[:, None] * hinge)
    q = rot.as_quat()[:, [3, 0, 1, 2]]
    q[::3] *= -1  # the sign is free
    seq = {f"o_q{c}": q[:, i] for i, c in enumerate("wxyz")}
    for name, pos in (("o", turn.apply(obj)), ("h", turn.apply(hand))):
        for i, c in enumerate("xyz"):
            seq[f"{name}_{c}"] = pos[:, i]
    return seq, np.sin(angle)


def _lean_node(**kw):
    return ObservationFeatures(
        "lean",
        ["o_qw", "o_qx", "o_qy", "o_qz"],
        transform="lean",
        facing={"from": ["o_x", "o_y"], "to": ["h_x", "h_y"]},
        **kw,
    )


def test_lean_is_the_sine_of_the_tilt_towards_the_hand_start_whatever_the_heading():
    """Tilting by a towards the hand's starting place gives sin(a), away -sin(a) (a
    closed form of the rotation), for any heading of the scene and either sign of q;
    before the hand is first seen there is no axis (NaN)."""
    rng = np.random.default_rng(5)
    seq, want = _lean_sequence(rng)
    f = _lean_node()
    np.testing.assert_allclose(f.unscaled(seq)[:, 0], want, atol=1e-12)
    for heading in (0.9, -2.4):
        turned, _ = _lean_sequence(np.random.default_rng(5), heading=heading)
        np.testing.assert_allclose(f.unscaled(turned)[:, 0], want, atol=1e-12)
    seq["h_x"][:4] = np.nan
    got = f.unscaled(seq)[:, 0]
    assert np.isnan(got[:4]).all()
    # the axis is the one of frame 4, where the hand is first seen (it has moved)
    d = np.array([seq["h_x"][4] - seq["o_x"][4], seq["h_y"][4] - seq["o_y"][4]])
    assert np.isfinite(got[4:]).all()
    assert abs(np.dot(d / np.hypot(*d), [np.cos(0.7), np.sin(0.7)])) > 0.9


def test_lean_online_equals_offline():
    rng = np.random.default_rng(8)
    seq, _ = _lean_sequence(rng, T=45)
    seq["h_x"][:3] = np.nan  # the axis comes at frame 3
    seq["o_qw"][20] = np.nan
    pipe = FeaturePipeline([_lean_node(derive="both", lag=4, difference="central")])
    pipe.fit([seq])
    offline = pipe.transform(seq)["lean"]
    online = pipe.online(30.0)
    rows = [online.step({k: v[t] for k, v in seq.items()}) for t in range(45)]
    rows = rows[online.delay :] + online.flush()
    np.testing.assert_allclose(np.array([r["lean"] for r in rows]), offline, atol=1e-12)
    assert np.isnan(offline[:3, 0]).all() and np.isfinite(offline[3:20, 0]).all()


@pytest.mark.parametrize(
    "options, key",
    [
        ({"transform": "lean"}, "transform"),
        ({"facing": {"from": ["o_x", "o_y"], "to": ["h_x", "h_y"]}}, "facing"),
        ({"transform": "lean", "facing": {"from": ["o_x"], "to": ["h_x", "h_y"]}}, "facing"),
        ({"transform": "lean", "facing": ["o_x", "o_y"]}, "facing"),
    ],
)
def test_lean_and_facing_need_each_other(options, key):
    with pytest.raises(OptionError) as err:
        ObservationFeatures("lean", ["o_qw", "o_qx", "o_qy", "o_qz"], **options)
    assert err.value.key == key


def test_spec_reader_names_the_facing_option():
    spec = dbn.read_spec("specs/activity.yaml")
    spec["observations"]["object_tilt"]["facing"] = {"from": ["object_x"], "to": ["hand_x"]}
    spec["observations"]["object_tilt"]["transform"] = "lean"
    from models.hhmm.model import from_spec

    with pytest.raises(dbn.errors.ParameterError, match=r"observations\.object_tilt\.facing"):
        from_spec(spec)


def test_shipped_recognisers_features_online_equal_offline_with_absent_columns():
    """specs/activity.yaml's fourteen observation nodes (origin, relative_to,
    quaternions, every transform, central differences over lag_seconds, speeds),
    computed online all at once (:class:`models.hhmm.features._Batched`): the offline
    rows, with NaN holes in the data and frames that lack a node's columns entirely
    (no evidence for it there; the frame still counts in its lags)."""
    from pathlib import Path

    from models.hhmm.model import from_spec

    spec = dbn.read_spec(Path(__file__).parents[1] / "specs" / "activity.yaml")
    pipe = from_spec(spec).features
    names = [f.name for f in pipe.features.values() if f.states is None]
    assert len(names) >= 10
    columns = sorted(
        {
            c
            for f in pipe.features.values()
            if f.states is None
            for c in (*f.columns, *(f.relative_to or ()))
        }
    )
    rng = np.random.default_rng(7)
    T = 60
    seq = {c: np.cumsum(rng.normal(size=T)) * 0.01 for c in columns}
    q = _random_rotation_path(rng, T)
    for part in ("hand", "object"):
        for i, c in enumerate("wxyz"):
            seq[f"{part}_q{c}"] = np.where(rng.random(T) < 0.3, -1, 1) * q[:, i]
    seq["hand_x"][[0, 20, 21]] = np.nan  # the origin is the first complete frame
    seq["object_qw"][33] = np.nan
    absent = {40, 41}  # frames without any object column
    obj = [c for c in columns if c.startswith("object_")]
    offline_seq = {c: v.copy() for c, v in seq.items()}
    for c in obj:
        offline_seq[c][sorted(absent)] = np.nan
    pipe.fit([offline_seq])
    offline = pipe.transform({**offline_seq, "fps": 30.0})
    online = pipe.online(30.0)
    rows = []
    for t in range(T):
        frame = {c: float(v[t]) for c, v in seq.items() if not (t in absent and c in obj)}
        rows.append(online.step(frame))
    rows = rows[online.delay :] + online.flush()
    for name in names:
        f = pipe.features[name]
        uses_object = any(c in obj for c in (*f.columns, *(f.relative_to or ())))
        only_object = all(c in obj for c in f.columns)
        for t, row in enumerate(rows):
            if t in absent and only_object:
                assert name not in row  # no evidence for the node in that frame
            elif not (t in absent and uses_object):
                np.testing.assert_allclose(row[name], offline[name][t], atol=1e-12, err_msg=name)
