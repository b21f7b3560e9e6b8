"""The committed label (models.activity.live.committed_labels): the label a robot
acting on the filtered belief holds, changed only on a confident belief.

The reference is the rule written frame by frame (hold the label; take the argmax when
it differs and its belief reaches the threshold), against the vectorised "argmax of
the last confident frame" (evaluate_live's committed figures: test_live_beliefs)."""

from __future__ import annotations

import numpy as np
import pytest

from models.activity.live import committed_labels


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
