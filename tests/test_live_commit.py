"""The committed label (models.activity.live.committed_labels): the label a robot
acting on the filtered belief holds, changed only on a confident belief.

The reference is the rule written frame by frame (hold the label; take the argmax when
it differs and its belief reaches the threshold), against the vectorised "argmax of
the last confident frame"; evaluate_live's committed figures against the metrics
applied to the reference's labels."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from test_recognizer import _tiny_with_sequence_object, tiny_sequence

import dbn
from models.activity.live import (
    committed_labels,
    detection_latencies,
    evaluate_live,
    false_switches,
    format_live,
    live_table,
    summarise_live,
)
from models.activity.recognizer import Recognizer, split_by_repetition


def held_by_hand(belief: np.ndarray, threshold: float) -> np.ndarray:
    """The rule as a robot runs it, one frame after the other."""
    out = np.empty(len(belief), dtype=int)
    cur = int(belief[0].argmax())
    for t, p in enumerate(belief):
        best = int(p.argmax())
        if best != cur and p[best] >= threshold:
            cur = best
        out[t] = cur
    return out


def test_committed_labels_by_hand():
    P = np.array(
        [
            [0.90, 0.05, 0.05],  # 0 held
            [0.45, 0.40, 0.15],  # argmax 0
            [0.30, 0.45, 0.25],  # argmax 1 below 0.5: 0 held
            [0.30, 0.25, 0.45],  # argmax 2 below 0.5: 0 held
            [0.20, 0.60, 0.20],  # 1 reaches 0.5: committed
            [0.45, 0.35, 0.20],  # argmax 0 below 0.5: 1 held
            [0.10, 0.10, 0.80],  # 2
        ]
    )
    assert committed_labels(P, 0.5).tolist() == [0, 0, 0, 0, 1, 1, 2]
    assert committed_labels(P, 0.0).tolist() == P.argmax(axis=1).tolist()
    # nothing reaches the threshold: the first frame's argmax throughout
    assert committed_labels(P[1:4], 0.5).tolist() == [0, 0, 0]
    assert committed_labels(P, 1.0).tolist() == [0] * 7
    # a threshold of exactly the belief commits (>=)
    assert committed_labels(P, 0.6).tolist() == [0, 0, 0, 0, 1, 1, 2]
    assert committed_labels(P, 0.61).tolist() == [0, 0, 0, 0, 0, 0, 2]
    assert committed_labels(np.zeros((0, 3))).shape == (0,)


@pytest.mark.parametrize("threshold", [0.0, 0.3, 0.5, 0.7, 0.9])
def test_committed_labels_against_the_frame_by_frame_rule(threshold):
    rng = np.random.default_rng(int(threshold * 10))
    for _ in range(20):
        T, K = int(rng.integers(1, 60)), int(rng.integers(2, 6))
        P = rng.dirichlet(np.full(K, 0.7), size=T)
        np.testing.assert_array_equal(committed_labels(P, threshold), held_by_hand(P, threshold))


def test_bad_thresholds_and_shapes_are_named():
    with pytest.raises(ValueError, match="threshold: expected a number in"):
        committed_labels(np.full((3, 2), 0.5), 1.5)
    with pytest.raises(ValueError, match="belief: expected a .frames, states. array"):
        committed_labels(np.full(3, 0.5))


@pytest.fixture(scope="module")
def world():
    rng = np.random.default_rng(5)
    data = [tiny_sequence(t, r, rng) for t in ("A", "B") for r in range(1, 5)]
    train, _ = split_by_repetition(data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", dbn.cpds.DegenerateEMWarning)
        rec = Recognizer(_tiny_with_sequence_object()).fit(train, max_iter=3)
    rng = np.random.default_rng(11)
    return rec, [tiny_sequence(t, r, rng) for t in ("A", "B") for r in (7, 8)]


@pytest.mark.parametrize("threshold", [0.0, 0.5, 0.8])
def test_evaluate_live_scores_the_committed_label_with_the_argmax_metrics(world, threshold):
    rec, seqs = world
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
    summary = ev.summary()["committed"]
    assert summary["threshold"] == threshold
    assert summary["switches_per_sequence"] == pytest.approx(np.mean(switches))


def test_the_live_table_and_the_protocol_printout_carry_the_committed_label(world):
    rec, seqs = world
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
