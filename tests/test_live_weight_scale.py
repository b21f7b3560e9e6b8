"""The emission weights' factor of live inference (the spec's ``online.weight_scale``,
``HHMM.reweighted``).

References that share no code with what they check:

* ``model.reweighted(s)`` against the model read from a spec whose nodes give the
  weights times s (the spec reader's path to the engine's weights), through the
  engine's offline filter;
* the stream (``HHMM.online``, ``present=True``) and the live evaluation
  (:func:`models.activity.live.live_beliefs`, a flat HMM) against each other with the
  spec's factor, and the factor against an explicit ``weight_scale``;
* offline inference against the same model without the ``online`` key.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from test_live_predict import DELAY, LEVELS, _frames, fit_tiny
from test_recognizer import _tiny_with_sequence_object, tiny_sequence

import dbn
from models.activity.live import evaluate_live, live_beliefs

ATOL = 1e-8
SCALE = 3.0


def _spec(online=None):
    spec = copy.deepcopy(_tiny_with_sequence_object())
    spec["observations"]["x"].update(derive="both", lag=2 * DELAY, difference="central", weight=0.5)
    if online is not None:
        spec["online"] = online
    return spec


@pytest.fixture(scope="module")
def plain():
    return fit_tiny(_spec())


@pytest.fixture(scope="module")
def scaled():
    return fit_tiny(_spec({"weight_scale": SCALE}))


@pytest.fixture(scope="module")
def seq():
    return tiny_sequence("B", 7, np.random.default_rng(3))


def _evidence(model, seq):
    cols = {k: v for k, v in seq.items() if k in ("x0", "x1")}
    return model.evidence(cols)


def test_reweighted_is_the_model_whose_spec_scales_the_weights(plain, seq):
    spec = plain.model.to_spec()
    for ob in spec["observations"].values():
        ob["weight"] = SCALE * ob.get("weight", 1.0)
    ref = dbn.load(spec)
    got = plain.model.reweighted(SCALE)
    ev = _evidence(plain.model, seq)
    a, b = got.dbn.filter(ev), ref.dbn.filter(ev)
    for lv in LEVELS:
        np.testing.assert_allclose(a[lv], b[lv], atol=ATOL)
    assert got.dbn.weights == {"x": SCALE * 0.5}
    # the model itself is unchanged, and the factor changes the beliefs (can fail)
    assert plain.model.dbn.weights == {"x": 0.5}
    assert plain.model.reweighted(1.0) is plain.model
    assert np.abs(plain.model.dbn.filter(ev)["primitive"] - a["primitive"]).max() > 1e-3


def test_offline_inference_does_not_read_online(plain, scaled, seq):
    assert scaled.model.online_weight_scale == SCALE and plain.model.online_weight_scale == 1.0
    a, b = plain.predict_proba([seq])[0], scaled.predict_proba([seq])[0]
    for lv in LEVELS:
        np.testing.assert_allclose(a[lv], b[lv], atol=1e-12)


@pytest.mark.parametrize("lag", [0, 1, DELAY + 2])
def test_the_stream_and_the_evaluation_use_the_specs_factor(plain, scaled, seq, lag):
    """With ``online.weight_scale`` the stream's beliefs (present frame, fixed lag) are
    the live evaluation's, and both are those of an explicit ``weight_scale`` on the
    model without the key; not those of the factor 1."""
    seconds = lag / 30
    (b,) = live_beliefs(scaled, [seq], [seconds] if lag else [])
    (c,) = live_beliefs(plain, [seq], [seconds] if lag else [], weight_scale=SCALE)
    (d,) = live_beliefs(plain, [seq], [seconds] if lag else [])
    online = scaled.model.online(lag=lag, present=True)
    assert online.weight_scale == {"x": SCALE}
    got = [online.step(f) for f in _frames(seq)]
    got = [g for g in got if g is not None] + online.flush()
    for lv in LEVELS:
        want = (b.filtered if not lag else b.lagged[seconds])[lv]
        np.testing.assert_allclose(np.array([g[lv] for g in got]), want, atol=ATOL)
        np.testing.assert_allclose((c.filtered if not lag else c.lagged[seconds])[lv], want)
    other = (d.filtered if not lag else d.lagged[seconds])["primitive"]
    assert np.abs(other - (b.filtered if not lag else b.lagged[seconds])["primitive"]).max() > 1e-3


def test_the_factor_survives_the_model_file(scaled, tmp_path):
    scaled.model.save(tmp_path / "m.npz")
    assert dbn.load_model(tmp_path / "m.npz").online_weight_scale == SCALE


@pytest.mark.parametrize(
    "online, path",
    [
        ({"weight_scale": 0}, "online.weight_scale"),
        ({"weight_scale": "2"}, "online.weight_scale"),
        ({"scale": 2}, "online.scale"),
        ({"weight_scale": {"y": 2}}, "online.weight_scale.y"),
        ({"weight_scale": {"x": -2}}, "online.weight_scale.x"),
        ([2], "online"),
    ],
)
def test_a_bad_online_section_is_one_clear_error(online, path):
    with pytest.raises(dbn.errors.SpecError) as info:
        dbn.load(_spec(online))
    assert info.value.path == path


@pytest.mark.parametrize(
    "scale, match",
    [(0, "weight_scale"), (-1.0, "weight_scale"), ("2", "weight_scale"), (True, "weight_scale"),
     ({"y": 2}, r"weight_scale\.y: expected a continuous observation node"),
     ({"x": 0}, r"weight_scale\.x")],
)  # fmt: skip
def test_a_bad_weight_scale_argument_is_one_clear_error(plain, scale, match):
    with pytest.raises(dbn.errors.ParameterError, match=match):
        plain.model.online(weight_scale=scale)


def test_a_factor_per_node(seq):
    """``{node: factor}`` scales the named nodes only: the spec of the tiny world with a
    second node, scaled per node, against the spec with those weights."""
    spec = _spec({"weight_scale": {"x": SCALE}})
    spec["observations"]["z"] = {**copy.deepcopy(spec["observations"]["x"]), "weight": 0.2}
    rec = fit_tiny(spec)
    assert rec.model.online_weight_scale == {"x": SCALE}
    got = rec.model.reweighted(rec.model.online_weight_scale)
    assert got.dbn.weights == {"x": SCALE * 0.5, "z": 0.2}
    ref_spec = rec.model.to_spec()
    ref_spec["observations"]["x"]["weight"] = SCALE * 0.5
    ref = dbn.load(ref_spec)
    ev = _evidence(rec.model, seq)
    a, b = got.dbn.filter(ev), ref.dbn.filter(ev)
    for lv in LEVELS:
        np.testing.assert_allclose(a[lv], b[lv], atol=ATOL)
    (c,) = live_beliefs(rec, [seq], [])
    online = rec.model.online(present=True)
    steps = [online.step(f) for f in _frames(seq)] + online.flush()
    np.testing.assert_allclose(np.array([g["task"] for g in steps]), c.filtered["task"], atol=ATOL)


def test_the_evaluation_records_its_factor(plain, scaled, seq):
    assert evaluate_live(scaled, [seq], [0.1]).summary()["weight_scale"] == {"x": SCALE}
    ev = evaluate_live(plain, [seq], [0.1], weight_scale=2.0)
    assert ev.summary()["weight_scale"] == {"x": 2.0}
    (b,) = live_beliefs(plain, [seq], [0.1], weight_scale=2.0)
    np.testing.assert_allclose(ev.beliefs[0].filtered["task"], b.filtered["task"])
