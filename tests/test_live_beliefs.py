"""Live beliefs: the evaluation's filtered / fixed-lag beliefs (models.activity.live,
computed on the flat HMM) against the engine's online filter, and the sequence
observations (the object class) entered online.

References are the engine's own inference run another way: ``HHMM.filter`` /
``predict_proba`` of the prefix (the interface algorithm over the whole sequence) on
the model with the object entered (:func:`models.hhmm.sequence_obs.modulated_model`,
what the offline recogniser uses), and ``HHMM.online(lag)`` (a junction-tree step per
frame and a backward pass over a window).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from test_live_commit import held_by_hand
from test_recognizer import _tiny_with_sequence_object, tiny_sequence

import dbn
from models.activity.live import (
    detection_latencies,
    evaluate_live,
    evaluate_segmentation,
    false_switches,
    format_live,
    live_beliefs,
    live_table,
    summarise_live,
)
from models.activity.recognizer import Recognizer, split_by_repetition
from models.hhmm.sequence_obs import entry_factors, modulated_model, sequence_value

ATOL = 1e-8
LEVELS = ("task", "primitive")


@pytest.fixture(scope="module")
def rec():
    rng = np.random.default_rng(5)
    data = [tiny_sequence(t, r, rng) for t in ("A", "B") for r in range(1, 5)]
    train, _ = split_by_repetition(data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", dbn.cpds.DegenerateEMWarning)
        return Recognizer(_tiny_with_sequence_object()).fit(train, max_iter=3)


@pytest.fixture(scope="module")
def test_seqs():
    rng = np.random.default_rng(11)
    return [tiny_sequence(t, r, rng) for t in ("A", "B") for r in (7, 8)]


def _columns(seq):
    return {k: v for k, v in seq.items() if k not in ("task", "primitive", "name")}


def _frames(seq):
    cols = _columns(seq)
    T = len(seq["x0"])
    return [{k: v[t] for k, v in cols.items()} for t in range(T)]


def _with_object(rec, seq):
    key = tuple(sequence_value(seq, o) for o in rec.sequence_observations)
    l = entry_factors(rec.sequence_observations, key, list(rec.model.states("task")))
    return modulated_model(rec.model, l)


def _stream(model, frames, lag):
    online = model.online(lag=lag)
    out = [b for b in (online.step(f) for f in frames) if b is not None]
    return out + online.flush()


def test_the_fitted_object_is_in_the_model_the_stream_reads(rec):
    (obs,) = rec.sequence_observations
    assert obs.table is not None
    online = rec.model.online()
    assert [o.name for o in online.sequence_observations] == [obs.name]


def test_online_with_the_object_equals_offline_filtering_with_it_entered(rec, test_seqs):
    for seq in test_seqs:
        ref = _with_object(rec, seq).filter(_columns(seq))
        got = _stream(rec.model, _frames(seq), 0)
        for lv in LEVELS:
            np.testing.assert_allclose(np.array([b[lv] for b in got]), ref[lv], atol=ATOL)
        # and it is not the filter without the object (the test could fail)
        plain = rec.model.filter(_columns(seq))
        assert not np.allclose(plain["task"], ref["task"], atol=1e-3)


@pytest.mark.parametrize("lag", [2, 100])
def test_object_known_from_a_later_frame_is_entered_from_that_frame_on(rec, test_seqs, lag):
    """Before frame t0 the stream cannot know the object: the beliefs are the plain
    model's; from t0 on they are the model's with the object entered, on every frame
    so far (fixed lag: P(Q_{t-L} | y_0:t, o) once t >= t0)."""
    seq = test_seqs[2]
    t0 = 9
    frames = _frames(seq)
    for f in frames[:t0]:
        f["object"] = ""  # not known yet (an empty cell)
    cols = _columns(seq)
    T = len(frames)
    with_obj, plain = _with_object(rec, seq), rec.model
    online = rec.model.online(lag=lag)
    got = []
    for t, f in enumerate(frames):
        b = online.step(f)
        if b is None:
            continue
        ref_model = with_obj if t >= t0 else plain
        prefix = {k: np.asarray(v)[: t + 1] for k, v in cols.items() if k != "object"}
        ref = ref_model.predict_proba(prefix)
        for lv in LEVELS:
            np.testing.assert_allclose(b[lv], ref[lv][t - lag], atol=ATOL, err_msg=f"t={t}")
        got.append(b)
    assert len(got) == max(0, T - lag)
    assert online._seen is None  # nothing kept once the object is known
    rest = online.flush()
    ref = with_obj.predict_proba({k: v for k, v in cols.items() if k != "object"})
    for k, b in enumerate(rest):
        np.testing.assert_allclose(b["task"], ref["task"][T - len(rest) + k], atol=ATOL)


def test_an_object_that_changes_within_the_stream_is_refused(rec, test_seqs):
    frames = _frames(test_seqs[0])
    frames[5]["object"] = "box" if frames[0]["object"] == "cup" else "cup"
    online = rec.model.online()
    for f in frames[:5]:
        online.step(f)
    with pytest.raises(dbn.errors.EvidenceError, match="frame 5: column 'object'.*one value"):
        online.step(frames[5])
    online = rec.model.online()
    frames[1]["object"] = "mug"
    online.step(frames[0])
    with pytest.raises(dbn.errors.EvidenceError, match="frame 1.*unknown state 'mug'"):
        online.step(frames[1])


@pytest.mark.parametrize("lag_s", [0.1, 2.0])  # 3 frames at 30 fps; 60: past the end
def test_evaluation_beliefs_equal_the_engines_online_filter(rec, test_seqs, lag_s):
    got = live_beliefs(rec, test_seqs, [lag_s])
    for seq, b in zip(test_seqs, got, strict=True):
        L = int(round(lag_s * 30))
        assert b.lags == {lag_s: L}
        ref_filter = _stream(rec.model, _frames(seq), 0)
        ref_lag = _stream(rec.model, _frames(seq), L)
        for lv in LEVELS:
            np.testing.assert_allclose(
                b.filtered[lv], np.array([r[lv] for r in ref_filter]), atol=ATOL
            )
            np.testing.assert_allclose(
                b.lagged[lag_s][lv], np.array([r[lv] for r in ref_lag]), atol=ATOL
            )


def test_evaluate_live_and_segmentation_on_the_tiny_world(rec, test_seqs):
    ev_live = evaluate_live(rec, test_seqs, lags_s=[0.1, 5.0])
    # a lag past every sequence's end is offline smoothing: the recogniser's accuracy
    ev = rec.evaluate(test_seqs)
    for lv in LEVELS:
        assert ev_live.lag_accuracy[5.0][lv] == pytest.approx(ev.accuracy[lv])
    # filtered accuracy from the engine's filter with the object entered
    right = total = 0
    for seq in test_seqs:
        f = _with_object(rec, seq).filter(_columns(seq))["task"].argmax(axis=1)
        truth = rec.truth(seq)["task"]
        for t, x in enumerate(truth):
            if x in ("A", "B"):
                total += 1
                right += rec.model.states("task")[f[t]] == x
    assert ev_live.filtered_accuracy["task"] == pytest.approx(right / total)
    assert set(ev_live.latency_s) <= {"A", "B"}
    assert len(ev_live.switches) == len(test_seqs)
    assert 0.0 <= ev_live.ece <= 1.0
    assert ev_live.reliability.count.sum() == total
    summary = ev_live.summary()
    assert set(summary["lag_accuracy"]) == {"0.1", "5"}
    seg = evaluate_segmentation(rec, test_seqs, rec.predict(test_seqs), ev.counts)
    assert set(seg) == set(LEVELS)
    assert set(seg["task"]["per_class"]) == {"A", "B"}
    for lv in LEVELS:
        assert 0.0 <= seg[lv]["edit"] <= 1.0 and 0.0 <= seg[lv]["f1_50"] <= 1.0


@pytest.mark.parametrize("threshold", [0.0, 0.5, 0.8])
def test_evaluate_live_scores_the_committed_label_with_the_argmax_metrics(
    rec, test_seqs, threshold
):
    seqs = test_seqs
    ev = evaluate_live(rec, seqs, [0.1], commit=threshold)
    states = rec.model.states("task")
    tasks = [states.index(k) for k in rec.tasks]
    index = {s: i for i, s in enumerate(states)}
    switches, latency, right, total = [], {}, 0, 0
    for seq, b in zip(seqs, ev.beliefs, strict=True):
        truth = np.array([index.get(x, -1) if x else -1 for x in rec.truth(seq)["task"]])
        held = held_by_hand(b.filtered["task"], threshold)
        switches.append(false_switches(held, truth))
        for k, sec in detection_latencies(np.eye(len(states))[held], truth, tasks, 30.0):
            latency.setdefault(states[k], []).append(sec)
        scored = np.isin(truth, tasks)
        right += int((held[scored] == truth[scored]).sum())
        total += int(scored.sum())
    assert ev.committed_switches == switches
    assert ev.committed_accuracy == pytest.approx(right / total)
    assert ev.committed_latency_s == {k: float(np.median(v)) for k, v in latency.items()}
    if threshold == 0.0:  # the argmax itself
        assert ev.committed_switches == ev.switches
        assert ev.committed_accuracy == pytest.approx(ev.filtered_accuracy["task"])
        assert ev.committed_latency_s == ev.latency_s
    if threshold == 0.8:  # here the rule holds a label the argmax left (a flicker)
        assert sum(ev.committed_switches) < sum(ev.switches)
    summary = ev.summary()["committed"]
    assert summary["threshold"] == threshold
    assert summary["switches_per_sequence"] == pytest.approx(np.mean(switches))


def test_the_live_table_and_the_protocol_printout_carry_the_committed_label(rec, test_seqs):
    seqs = test_seqs
    table = live_table(rec, seqs, {"task": 1.0, "primitive": 1.0})
    ev = evaluate_live(rec, seqs, (0.25, 0.5, 1.0))
    assert table["committed"] == ev.committed
    line = format_live(table)[-1]
    assert "committed label (belief >= 0.5)" in line
    assert f"false switches {ev.committed['switches_per_sequence']:.2f}" in line
    worlds = summarise_live(
        [{"live": table}, {"live": {**table, "committed": {**table["committed"], "accuracy": 0.0}}}]
    )
    assert worlds["committed"]["accuracy"] == {
        "mean": table["committed"]["accuracy"] / 2,
        "worst": 0.0,
    }
    # records without it (written before) still summarise
    old = {k: v for k, v in table.items() if k != "committed"}
    assert "committed" not in summarise_live([{"live": old}])


def test_a_stream_that_never_names_the_object_stops_keeping_frames(rec, test_seqs):
    seq = test_seqs[1]
    frames = _frames(seq)
    for f in frames:
        f["object"] = ""
    frames[8]["object"] = "box"  # too late: after max_replay frames
    online = rec.model.online()
    online.max_replay = 5
    plain = rec.model.filter({k: v for k, v in _columns(seq).items() if k != "object"})
    got = []
    with pytest.warns(RuntimeWarning, match="'object'.* not seen in the first 5 frames"):
        for f in frames:
            got.append(online.step(f)["task"])
    assert online._seen is None and online.sequence_observations == []
    np.testing.assert_allclose(np.array(got), plain["task"], atol=ATOL)


def test_the_weighted_flat_hmm_tempers_the_emissions_as_the_engine_does():
    from test_hhmm import random_sequence, random_spec

    from models.hhmm.model import from_spec

    rng = np.random.default_rng(7)
    spec = random_spec(2, rng, "gaussian", finish=True)
    spec["observations"]["Y"]["weight"] = 0.3
    model = from_spec(spec)
    seq = random_sequence(model, 12, rng)
    plain = model.to_flat_hmm().log_emission(seq)
    for m in (model, from_spec(spec)):  # compiled or not yet
        np.testing.assert_allclose(m.to_flat_hmm(weighted=True).log_emission(seq), 0.3 * plain)
