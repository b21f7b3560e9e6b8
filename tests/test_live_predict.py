"""The streamed belief about the present frame: with features that look ``delay``
frames ahead, the newest filtered belief (of frame t - delay) predicted to frame t.

References that share no code with what they check:

* :meth:`dbn.OnlineFilter.predict` (the engine's online step run on unobserved
  frames) against brute-force enumeration of the unrolled network given the frames up
  to t - k (:class:`dbn.enumeration.Enumeration`), on both online paths;
* ``HHMM.online(lag, present=True)`` against the engine's offline filter
  (``dbn.filter``, the interface algorithm over the whole sequence) of the sequence's
  evidence with every frame after t + lag - delay unobserved, on the model with the
  object entered;
* the live evaluation (:func:`models.activity.live.live_beliefs`, a flat HMM's
  alpha_r A^k) against that stream, and ``hhmm stream``'s printed beliefs against the
  evaluation.
"""

from __future__ import annotations

import copy
import re
import warnings

import numpy as np
import pytest
from dbn_helpers import random_dbn, unroll, unrolled_evidence
from test_fixed_lag import _on_path
from test_recognizer import _tiny_with_sequence_object, tiny_sequence

import dbn
from dbn.enumeration import Enumeration
from models.activity.live import live_beliefs
from models.activity.recognizer import Recognizer, split_by_repetition
from models.hhmm.sequence_obs import entry_factors, modulated_model, sequence_value

ATOL = 1e-8
LEVELS = ("task", "primitive")
DELAY = 2  # difference: central over lag 4 frames looks 2 frames ahead


# ---------------------------------------------------------------------- the engine
@pytest.mark.parametrize("path", ["chain", "tree"])
@pytest.mark.parametrize("seed", [1, 2])
def test_prediction_equals_enumeration_of_the_unrolled_network(seed, path):
    """P(X_{t-1+k} | y_0:t-1) by the online step on k unobserved frames equals
    enumeration over the unrolled network (T <= 5 slices) given y_0:t-1, the prior
    at t = 0; the stream afterwards is as if predict had not been called."""
    rng = np.random.default_rng(seed)
    model = random_dbn(rng, n_hidden=2, gaussian=False)
    T = 5
    seq = {"Y": model.sample(1, T, seed=seed)[0]["Y"]}
    online = _on_path(model, path).online()
    plain = model.online()
    for t in range(T - 1):  # t frames absorbed
        for k in range(1 if t == 0 else 0, T - t + 1):
            about = t - 1 + k
            ev = unrolled_evidence({"Y": seq["Y"][:t]}, t)
            ref = Enumeration(list(unroll(model, about + 1).cpds.values())).marginals(ev)
            got = online.predict(k)
            for n in model.hidden_nodes:
                np.testing.assert_allclose(got[n], ref[f"{n}@{about}"], atol=ATOL)
        frame = {"Y": int(seq["Y"][t])}
        a, b = online.step(frame), plain.step(frame)
        for n in model.hidden_nodes:  # predict left the stream alone
            np.testing.assert_allclose(a[n], b[n], atol=1e-12)


@pytest.mark.parametrize("ahead", [-1, 1.5, True])
def test_a_bad_prediction_horizon_is_one_clear_error(ahead):
    online = random_dbn(np.random.default_rng(1), n_hidden=2).online()
    with pytest.raises(dbn.errors.ParameterError, match="ahead"):
        online.predict(ahead)
    with pytest.raises(dbn.errors.ParameterError, match=r"ahead: .*>= 1 after 0 frames"):
        online.predict(0)  # no frame yet: nothing filtered to return


# ---------------------------------------------------------------------- the HHMM
@pytest.fixture(scope="module")
def rec():
    """The tiny two-task world with the object as a sequence observation and a
    central velocity that looks DELAY frames ahead."""
    spec = copy.deepcopy(_tiny_with_sequence_object())
    spec["observations"]["x"].update(derive="both", lag=2 * DELAY, difference="central")
    return fit_tiny(spec)


def fit_tiny(spec):
    """A recogniser of the tiny two-task world, fitted on repetitions 1-4 of each task."""
    rng = np.random.default_rng(5)
    data = [tiny_sequence(t, r, rng) for t in ("A", "B") for r in range(1, 5)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", dbn.cpds.DegenerateEMWarning)
        return Recognizer(spec).fit(split_by_repetition(data)[0], max_iter=3)


@pytest.fixture(scope="module")
def seq():
    return tiny_sequence("B", 7, np.random.default_rng(3))


def _frames(seq):
    cols = {k: v for k, v in seq.items() if k not in ("task", "primitive", "name")}
    return [{k: v[t] for k, v in cols.items()} for t in range(len(seq["x0"]))]


def _present(model, frames, lag):
    online = model.online(lag=lag, present=True)
    assert (online.delay, online.behind, online.ahead) == (DELAY, lag, max(0, DELAY - lag))
    got = [online.step(f) for f in frames]
    # a belief about frame u - lag from frame u = lag on (the prior before any evidence)
    assert got[:lag] == [None] * lag and None not in got[lag:]
    out = [g for g in got if g is not None] + online.flush()
    assert len(out) == len(frames)  # every frame's belief, once
    return out


def _evidence(rec, seq, n):
    """The model with the sequence's object entered (as the stream enters it) and the
    evidence of its first ``n`` frames (the whole sequence's features, cut)."""
    key = tuple(sequence_value(seq, o) for o in rec.sequence_observations)
    l = entry_factors(rec.sequence_observations, key, list(rec.model.states("task")))
    model = modulated_model(rec.model, l)
    cols = {k: v for k, v in seq.items() if k in ("x0", "x1")}
    return model, {k: np.array(v, dtype=float)[:n] for k, v in model.evidence(cols).items()}


def _known_up_to(rec, seq, t, r):
    """P(levels at t | evidence of frames 0..r): for r < t the engine's offline filter
    of the first t + 1 frames with frames r + 1 .. t unobserved, else its smoothing of
    the first r + 1 frames."""
    model, ev = _evidence(rec, seq, max(t, r) + 1)
    if r >= t:
        beliefs = model.dbn.predict_proba(ev)
    else:
        for v in ev.values():
            v[max(r + 1, 0) :] = np.nan
        beliefs = model.dbn.filter(ev)
    return {lv: beliefs[lv][t] for lv in LEVELS}


@pytest.mark.parametrize("lag", [0, 1, DELAY, 5])
def test_the_present_stream_is_the_belief_given_what_has_arrived(rec, seq, lag):
    """After frame u arrived, the belief about frame t = u - lag is P(Q_t | the
    evidence of frames 0 .. u - delay): predicted when lag < delay, fixed-lag when
    lag >= delay; at the end (flush) with the features of the last frames."""
    frames = _frames(seq)
    T = len(frames)
    got = _present(rec.model, frames, lag)
    for t in list(range(6)) + list(range(T - 6, T)):  # the start, the end
        ref = _known_up_to(rec, seq, t, min(t + lag - DELAY, T - 1))
        for lv in LEVELS:
            np.testing.assert_allclose(got[t][lv], ref[lv], atol=ATOL, err_msg=f"{lv} t={t}")
    if lag < DELAY:  # and not the belief held from frame t - delay (the test can fail)
        held = _known_up_to(rec, seq, 10 + lag - DELAY, 10 + lag - DELAY)
        assert np.abs(got[10]["primitive"] - held["primitive"]).max() > 1e-3


def test_the_evaluation_sees_what_the_present_stream_gives(rec, seq):
    """live_beliefs' filtered and fixed-lag beliefs (a flat HMM, alpha_r A^k) are the
    stream's with present=True, frame for frame, for lags below, at and above the
    features' delay."""
    lags = {0: None, 1: 1 / 30, DELAY: DELAY / 30, 5: 5 / 30}  # at the default 30 fps
    (b,) = live_beliefs(rec, [seq], [s for s in lags.values() if s is not None])
    frames = _frames(seq)
    for lag, seconds in lags.items():
        want = b.filtered if seconds is None else b.lagged[seconds]
        got = _present(rec.model, frames, lag)
        for lv in LEVELS:
            np.testing.assert_allclose(
                want[lv], np.array([g[lv] for g in got]), atol=ATOL, err_msg=f"lag {lag}"
            )


def test_a_stream_shorter_than_the_delay_gives_the_prior(rec, seq):
    frames = _frames(seq)[:1]
    for lag in (0, 1):
        (got,) = _present(rec.model, frames, lag)
        ref = _known_up_to(rec, seq, 0, -1)
        for lv in LEVELS:
            np.testing.assert_allclose(got[lv], ref[lv], atol=ATOL)


@pytest.mark.parametrize("lag_s", [0.0, 1 / 30, 0.1])  # 0, 1 and 3 frames at 30 fps
def test_hhmm_stream_prints_the_evaluations_beliefs(rec, seq, tmp_path, monkeypatch, lag_s):
    """``hhmm stream``'s line for frame t shows the belief the live evaluation scores
    for frame t (read from the file and the model file as the CLI reads them), to
    1e-8: the arrays its belief columns are printed from are captured."""
    from test_cli import write_csv

    import models.cli.stream as stream
    from models.cli.common import _read_data
    from models.cli.main import main

    rec.model.save(tmp_path / "model.npz")
    cols = {k: list(v) for k, v in seq.items() if k != "name"}
    path = write_csv(tmp_path / "b_07.csv", cols)
    (tmp_path / "dataset.yaml").write_text("fps: 30\n")
    shown: list[np.ndarray] = []
    belief = stream._belief

    def spy(p, states, *args):
        shown.append(np.array(p))
        return belief(p, states, *args)

    monkeypatch.setattr(stream, "_belief", spy)
    args = ["-q", "stream", "--model", str(tmp_path / "model.npz"), str(path), "--no-wait"]
    assert main([*args, "--lag", f"{lag_s!r}"]) == 0
    T = len(seq["x0"])
    assert len(shown) == 2 * T  # one belief per level per frame, in frame order
    loaded = Recognizer(dbn.load_model(tmp_path / "model.npz"))
    (data,) = _read_data(path)
    (b,) = live_beliefs(loaded, [data], [lag_s] if lag_s else [])
    want = b.filtered if not lag_s else b.lagged[lag_s]
    for k, lv in enumerate(LEVELS):  # the stream prints the levels in this order
        np.testing.assert_allclose(np.array(shown[k::2]), want[lv], atol=ATOL)


def test_hhmm_stream_holds_the_committed_label(rec, seq, tmp_path, capsys):
    """``hhmm stream --commit 0.5``'s held column is the evaluation's committed label
    (``committed_labels`` of the live evaluation's filtered top-level beliefs), and its
    summary scores it; without ``--commit`` the column is absent."""
    from test_cli import write_csv

    from models.activity.live import committed_labels
    from models.cli.common import _read_data
    from models.cli.main import main

    rec.model.save(tmp_path / "model.npz")
    cols = {k: list(v) for k, v in seq.items() if k != "name"}
    path = write_csv(tmp_path / "b_07.csv", cols)
    (tmp_path / "dataset.yaml").write_text("fps: 30\n")
    args = ["-q", "stream", "--model", str(tmp_path / "model.npz"), str(path), "--no-wait"]
    assert main([*args, "--commit", "0.5"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].split()[-2:] == ["held", "truth"]
    loaded = Recognizer(dbn.load_model(tmp_path / "model.npz"))
    (data,) = _read_data(path)
    (b,) = live_beliefs(loaded, [data], [])
    top = LEVELS[0]
    states = loaded.model.states(top)
    want = [states[k] for k in committed_labels(b.filtered[top], 0.5)]
    # the held label is the column after the last level's belief: "... (NAME p) HELD truth"
    held = [re.split(r"\)\s+", line)[len(LEVELS)].split()[0] for line in lines[1:-1]]
    assert held == want
    assert "held" in lines[-1] and "(belief >= 0.5) accuracy" in lines[-1]
    assert main(args) == 0
    assert "held" not in capsys.readouterr().out
    assert main([*args, "--commit", "1.5"]) == 2
