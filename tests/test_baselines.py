"""Tests of models.activity.baselines on the tiny two-task world of test_recognizer."""

from __future__ import annotations

import numpy as np
import pytest
from test_recognizer import TINY, tiny_sequence

from models.activity.baselines import FramewiseGMM, TaskHMMs
from models.activity.recognizer import split_by_repetition


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(1)
    return split_by_repetition([tiny_sequence(t, r, rng) for t in ("A", "B") for r in range(1, 7)])


def test_framewise_gmm_classifies_frames(data):
    train, test = data
    clf = FramewiseGMM(TINY).fit(train, max_iter=10)
    ev = clf.evaluate(test)
    # the primitives' means are 2 standard deviations apart or more
    assert ev.primitive_accuracy > 0.8
    assert ev.task_accuracy == 0.0  # it does not predict tasks
    pred = clf.predict(test[:1])[0]["primitive"]
    assert len(pred) == len(test[0]["primitive"])
    assert set(pred) <= set(TINY["levels"][1]["states"])


def test_task_hmms_classify_sequences(data):
    train, test = data
    hmms = TaskHMMs(TINY, n_states=4).fit(train, max_iter=10)
    ll = hmms.log_likelihoods(test)
    assert ll.shape == (len(test), 2) and np.isfinite(ll).all()
    ev = hmms.evaluate(test)
    assert ev.sequence_accuracy == 1.0
    assert ev.task_accuracy == 1.0
