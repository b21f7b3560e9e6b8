"""Exactness under underflow: long runs of conflicting evidence, against log-space
references written here (independent of the engine).

A scaled forward-backward keeps one scale per sequence and step, so a hypothesis more
than ~745 nats below the best one is flushed to an exact zero; when later evidence
brings it back, the scaled pass would return rows of zeros or call possible evidence
impossible.  The engine must equal the log-space reference on both of its paths (the
flattened chain and the junction trees).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from dbn_helpers import random_dbn
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.special import logsumexp
from scipy.stats import norm

import dbn

PATHS = ["chain", "tree"]


def _chain_spec(transition, means, start=None, var=1.0):
    K = len(means)
    start = [1.0 / K] * K if start is None else start
    states = [f"s{i}" for i in range(K)]
    return {
        "kind": "dbn",
        "nodes": {
            "Q": {
                "type": "discrete",
                "states": states,
                "previous": ["Q"],
                "initial": {"table": list(start)},
                "cpd": {"table": [list(r) for r in transition]},
            },
            "Y": {
                "type": "gaussian",
                "dim": 1,
                "parents": ["Q"],
                "cpd": {"mean": [[m] for m in means], "cov": [[[var]]] * K},
            },
        },
    }


def log_forward_backward(log_start, log_trans, log_emit):
    """Log-space forward-backward of a flat HMM: (log P(y), posteriors (T, S),
    filtered (T, S)); log_emit (T, S), -inf allowed."""
    T, S = log_emit.shape
    la = np.empty((T, S))
    la[0] = log_start + log_emit[0]
    for t in range(1, T):
        la[t] = logsumexp(la[t - 1][:, None] + log_trans, axis=0) + log_emit[t]
    lb = np.zeros((T, S))
    for t in range(T - 2, -1, -1):
        lb[t] = logsumexp(log_trans + (log_emit[t + 1] + lb[t + 1])[None, :], axis=1)
    log_p = logsumexp(la[-1])
    post = np.exp(la + lb - log_p)
    filt = np.exp(la - logsumexp(la, axis=1, keepdims=True))
    return log_p, post, filt


def log_viterbi(log_start, log_trans, log_emit):
    T, S = log_emit.shape
    d = log_start + log_emit[0]
    back = np.zeros((T, S), dtype=int)
    for t in range(1, T):
        cand = d[:, None] + log_trans
        back[t] = cand.argmax(axis=0)
        d = cand.max(axis=0) + log_emit[t]
    path = [int(d.argmax())]
    for t in range(T - 1, 0, -1):
        path.append(int(back[t, path[-1]]))
    return path[::-1], float(d.max())


def _reference(spec, y, labels=None):
    q = spec["nodes"]["Q"]
    with np.errstate(divide="ignore"):
        log_start = np.log(q["initial"]["table"])
        log_trans = np.log(np.array(q["cpd"]["table"]))
    means = np.array(spec["nodes"]["Y"]["cpd"]["mean"])[:, 0]
    var = spec["nodes"]["Y"]["cpd"]["cov"][0][0][0]
    log_emit = norm.logpdf(y[:, None], means[None, :], np.sqrt(var))
    if labels is not None:
        for t, lab in enumerate(labels):
            if lab >= 0:
                mask = np.full(len(means), -np.inf)
                mask[lab] = 0.0
                log_emit[t] += mask
    return log_start, log_trans, log_emit


@pytest.mark.parametrize("path", PATHS)
def test_two_long_runs_on_an_identity_chain(path):
    """Identity transitions, Gaussians at 0 and 3: 200 frames at 0 then 200 at 3.  Both
    constant paths are equally likely, so every smoothed row is 0.5 / 0.5 (a scaled pass
    returned 69 rows of zeros and lost one path: log P off by ln 2)."""
    spec = _chain_spec([[1.0, 0.0], [0.0, 1.0]], [0.0, 3.0])
    model = dbn.load(spec)
    model.inference_path = path
    y = np.r_[np.zeros(200), np.full(200, 3.0)]
    seq = {"Y": y[:, None]}
    log_p, post, filt = log_forward_backward(*_reference(spec, y))
    np.testing.assert_allclose(post, 0.5, atol=1e-9)
    p = model.predict_proba(seq)["Q"]
    np.testing.assert_allclose(p, post, atol=1e-6)
    assert model.log_probability(seq) == pytest.approx(log_p, abs=1e-6)
    np.testing.assert_allclose(model.filter(seq)["Q"], filt, atol=1e-6)
    stream = model.online()
    online = np.array([stream.step({"Y": [v]})["Q"] for v in y])
    np.testing.assert_allclose(online, filt, atol=1e-6)
    assert stream.log_likelihood == pytest.approx(log_p, abs=1e-6)


@pytest.mark.parametrize("path", PATHS)
def test_possible_evidence_is_not_called_impossible(path):
    """170 frames at 0 then one frame labelled B: P(B) ~ e^-765 before it, below what a
    scaled message can hold; the true log P is about -927 (a scaled pass raised
    ZeroProbabilityError)."""
    spec = _chain_spec([[1.0, 0.0], [0.0, 1.0]], [0.0, 3.0])
    model = dbn.load(spec)
    model.inference_path = path
    y = np.zeros(171)
    labels = np.full(171, -1)
    labels[-1] = 1
    seq = {"Y": y[:, None], "Q": labels}
    log_p, post, _ = log_forward_backward(*_reference(spec, y, labels))
    assert log_p == pytest.approx(-927, abs=5)
    assert model.log_probability(seq) == pytest.approx(log_p, abs=1e-6)
    np.testing.assert_allclose(model.predict_proba(seq)["Q"], post, atol=1e-6)
    path_, lp = model.viterbi(seq, return_log_probability=True)
    assert path_["Q"].tolist() == [1] * 171 and lp == pytest.approx(log_p, abs=1e-6)


@pytest.mark.parametrize("path", PATHS)
def test_a_hypothesis_flushed_in_both_directions_is_recovered(path):
    """Identity transitions, three runs: at 8 (150 frames), at -6.5 (120), at 8 (80).
    The state at 2 is the most likely path (the middle run decides), but the scaled
    forward pass drops it during the first run (it trails the state at 5 by ~14 nats a
    frame) and the backward pass during the last, so both passes agree on the wrong
    state and log P(y) agrees through every step; only a bound that carries each
    pass's error into the other's catches it (found by the hypothesis test below)."""
    spec = _chain_spec(np.eye(4).tolist(), [-6.5, 2.0, 5.0, 8.0])
    model = dbn.load(spec)
    model.inference_path = path
    y = np.r_[np.full(150, 8.0), np.full(120, -6.5), np.full(80, 8.0)]
    seq = {"Y": y[:, None]}
    ref = _reference(spec, y)
    log_p, post, _ = log_forward_backward(*ref)
    assert post[:, 1].min() > 1 - 1e-9  # the state at 2 holds every frame
    np.testing.assert_allclose(model.predict_proba(seq)["Q"], post, atol=1e-6)
    assert model.log_probability(seq) == pytest.approx(log_p, abs=1e-6)


def test_truly_impossible_evidence_still_raises():
    spec = _chain_spec([[1.0, 0.0], [0.0, 1.0]], [0.0, 3.0], start=[1.0, 0.0])
    model = dbn.load(spec)
    labels = np.full(5, -1)
    labels[-1] = 1
    with pytest.raises(dbn.errors.ZeroProbabilityError):
        model.log_probability({"Y": np.zeros((5, 1)), "Q": labels})


@st.composite
def conflicting_chains(draw):
    """A random K-state chain (sticky, some structural zeros) and observations in long
    runs near different states' means (hundreds of nats apart over a run)."""
    K = draw(st.integers(2, 4))
    seed = draw(st.integers(0, 10_000))
    rng = np.random.default_rng(seed)
    stay = draw(st.sampled_from([1.0, 0.999, 0.99]))
    trans = np.eye(K) * stay
    off = rng.dirichlet(np.ones(K), size=K) * (1 - stay)
    off[rng.random((K, K)) < 0.3] = 0.0
    np.fill_diagonal(off, 0.0)
    trans += off
    trans /= trans.sum(axis=1, keepdims=True)
    means = np.sort(rng.normal(0, 3, size=K)) + np.arange(K) * 2.0
    runs = draw(
        st.lists(st.tuples(st.integers(0, K - 1), st.integers(20, 250)), min_size=2, max_size=4)
    )
    y = np.concatenate([rng.normal(means[k], 0.5, size=n) for k, n in runs])
    return _chain_spec(trans.tolist(), means.tolist()), y


# derandomized: CI runs the same examples every time (a failure reproduces); wider
# searches run offline with HYPOTHESIS_UNDERFLOW_EXAMPLES=<n>
@settings(
    max_examples=int(os.environ.get("HYPOTHESIS_UNDERFLOW_EXAMPLES", 12)),
    derandomize="HYPOTHESIS_UNDERFLOW_EXAMPLES" not in os.environ,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(case=conflicting_chains(), path=st.sampled_from(PATHS))
def test_random_chains_with_conflicting_runs_equal_log_space(case, path):
    spec, y = case
    model = dbn.load(spec)
    model.inference_path = path
    seq = {"Y": y[:, None]}
    ref = _reference(spec, y)
    log_p, post, filt = log_forward_backward(*ref)
    assert model.log_probability(seq) == pytest.approx(log_p, abs=1e-6)
    np.testing.assert_allclose(model.predict_proba(seq)["Q"], post, atol=1e-6)
    np.testing.assert_allclose(model.filter(seq)["Q"], filt, atol=1e-6)
    vpath, lp = model.viterbi(seq, return_log_probability=True)
    ref_path, ref_lp = log_viterbi(*ref)
    assert lp == pytest.approx(ref_lp, abs=1e-6)


def _flat_reference(model, seq, T):
    """Log-space forward-backward over the joint state of every discrete node of a
    slice (hidden and observed), built from the CPD tables: (log P, {node: (T, card)})."""
    import itertools

    nodes = model.hidden_nodes
    cards = [model.variables[n].card for n in nodes]
    configs = list(itertools.product(*[range(c) for c in cards]))
    idx = {n: i for i, n in enumerate(nodes)}

    def log_cpd(node, part, prev, cur):
        cpd = model.cpd_at(node, part)
        pa = model.family_parents(node, part)
        n_prev = len(model.previous[node]) if part == 1 else 0
        vals = [prev[idx[p]] if i < n_prev else cur[idx[p]] for i, p in enumerate(pa)]
        row = int(np.ravel_multi_index(vals, cpd.parent_cards)) if pa else 0
        with np.errstate(divide="ignore"):
            return float(np.log(cpd.table[row, cur[idx[node]]]))

    S = len(configs)
    log_start = np.array([sum(log_cpd(n, 0, None, c) for n in nodes) for c in configs])
    log_trans = np.array(
        [[sum(log_cpd(n, 1, a, b) for n in nodes) for b in configs] for a in configs]
    )
    log_emit = np.zeros((T, S))
    for n, vals in seq.items():
        var = model.variables[n]
        if var.discrete:
            for t in range(T):
                if vals[t] >= 0:
                    log_emit[t] += np.where([c[idx[n]] == vals[t] for c in configs], 0.0, -np.inf)
        else:
            cpd = model.cpd_at(n, 1)
            parent = model.family_parents(n, 1)
            ll = cpd.log_likelihood(np.asarray(vals, float))  # (T, P)
            for s, c in enumerate(configs):
                row = int(np.ravel_multi_index([c[idx[p]] for p in parent], cpd.parent_cards))
                log_emit[:, s] += ll[:, row]
    log_p, post, _ = log_forward_backward(log_start, log_trans, log_emit)
    out = {}
    for n in nodes:
        m = np.zeros((T, model.variables[n].card))
        for s, c in enumerate(configs):
            m[:, c[idx[n]]] += post[:, s]
        out[n] = m
    return log_p, out


@settings(
    max_examples=int(os.environ.get("HYPOTHESIS_UNDERFLOW_EXAMPLES", 8)),
    derandomize="HYPOTHESIS_UNDERFLOW_EXAMPLES" not in os.environ,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(seed=st.integers(0, 10_000), path=st.sampled_from(PATHS), run=st.integers(150, 400))
def test_random_2tbns_with_conflicting_runs_equal_log_space(seed, path, run):
    """Random 2TBNs whose Gaussian node's means are pushed far apart, observed in two
    long runs at different means (hidden chains sticky, so the runs conflict)."""
    rng = np.random.default_rng(seed)
    model = random_dbn(rng, n_hidden=2, max_card=3, gaussian=True)
    model.inference_path = path
    g, h0 = model.cpds["G"], model.cpds["H0"]
    g = type(g)("G", g.mean * 4.0, g.cov, g.parents, g.parent_cards)
    k = model.variables["H0"].card
    rows = h0.table.shape[0]
    sticky = 0.98 * np.eye(k)[np.arange(rows) % k] + 0.02 * h0.table
    sticky /= sticky.sum(axis=1, keepdims=True)
    h0 = type(h0)("H0", sticky, h0.parents, h0.parent_cards)
    model = model.with_cpds({"G": g, "H0": h0})
    T = 2 * run
    y = np.concatenate([np.tile(g.mean[0], (run, 1)), np.tile(g.mean[-1], (run, 1))])
    y = y + rng.normal(0, 0.3, size=y.shape)
    seq = {"G": y, "Y": rng.integers(0, model.variables["Y"].card, size=T)}
    log_p, post = _flat_reference(model, seq, T)
    assert model.log_probability(seq) == pytest.approx(log_p, abs=1e-6)
    smoothed = model.predict_proba(seq)
    for n in model.hidden_nodes:
        np.testing.assert_allclose(smoothed[n], post[n], atol=1e-6)


GLITCH = Path(__file__).parent / "data" / "glitch"


def _glitch_reference(path=GLITCH / "pour_03_glitch.csv"):
    """The recogniser's smoothed task and primitive posteriors on the glitched POUR (or
    the sequence in ``path``), by a log-space forward-backward over the model's flat HMM
    (models.hhmm.flat), with the object class entered as the recogniser enters it."""
    from models.activity.recognizer import Recognizer, load_sequences
    from models.hhmm.sequence_obs import entry_factors, modulated_model, sequence_value

    model = dbn.load_model(GLITCH / "demo_model.npz")
    rec = Recognizer(model)
    seq = load_sequences(path)[0]
    states = list(model.states(rec.top_level))
    key = tuple(sequence_value(seq, o) for o in rec.sequence_observations)
    factors = entry_factors(rec.sequence_observations, key, states)
    entered = model if factors is None else modulated_model(model, factors)
    net = entered.dbn
    flat = entered.to_flat_hmm()
    ev = model.evidence(rec._evidence(seq, False))
    # the emissions with their spec weights (the flat oracle's own emission has none)
    log_emit = np.zeros((len(ev[next(iter(ev))]), flat.n_states))
    for ob in model.structure.observations:
        if ob.name not in ev:
            continue
        cpd = net.cpds[ob.name]
        ll = np.asarray(cpd.log_likelihood(np.asarray(ev[ob.name], float)))
        cols = [flat.values[:, flat.variables.index(d)] for d in ob.depends_on]
        cards = [len(model.states(d)) for d in ob.depends_on]
        row = np.ravel_multi_index(cols, cards) if cols else np.zeros(flat.n_states, int)
        log_emit += net.weights.get(ob.name, 1.0) * ll[:, row]
    with np.errstate(divide="ignore"):
        _, post, _ = log_forward_backward(np.log(flat.start), np.log(flat.transition), log_emit)
    ref = {
        level: flat.marginal(post, level, len(model.states(level)))
        for level in (rec.top_level, rec.bottom_level)
    }
    return rec, seq, ref


def test_glitched_pour_equals_log_space_reference(tmp_path):
    """+0.3 m on hand_x / hand_y for 10 frames of a POUR: the scaled pass flushed the
    POUR hypothesis and returned rows of zeros (primitive accuracy 95 % -> 26 %).  The
    posteriors through the API and through ``hhmm infer`` equal the log-space flat HMM."""
    import csv

    from models.cli import main

    rec, seq, ref = _glitch_reference()
    got = rec.predict_proba([seq])[0]
    for level, p in ref.items():
        np.testing.assert_allclose(p.sum(axis=1), 1.0, atol=1e-9)
        np.testing.assert_allclose(got[level], p, atol=1e-6)
    out = tmp_path / "infer"
    assert (
        main(
            [
                "-q",
                "infer",
                "--model",
                str(GLITCH / "demo_model.npz"),
                "--data",
                str(GLITCH / "pour_03_glitch.csv"),
                "--out",
                str(out),
            ]
        )
        == 0
    )
    with open(out / "pour_03_glitch.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    for level, p in ref.items():
        states = rec.model.states(level)
        table = np.array([[float(r[f"p_{level}_{s}"]) for s in states] for r in rows])
        np.testing.assert_allclose(table, p, atol=2e-6)


def test_two_glitched_pours_back_to_back_equal_log_space_reference(tmp_path):
    """The glitched POUR twice in one file (446 frames; the scaled pass gave 360 rows of
    zeros): the second POUR follows a task end, so the flushed hypothesis must come
    back across a task boundary."""
    import csv

    with open(GLITCH / "pour_03_glitch.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], rows[1:]
    frame = header.index("frame")
    path = tmp_path / "two_pours.csv"
    with open(path, "w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(header)
        for k, row in enumerate(body + body):
            out.writerow([str(k) if i == frame else v for i, v in enumerate(row)])
    rec, seq, ref = _glitch_reference(path)
    got = rec.predict_proba([seq])[0]
    assert len(got[rec.bottom_level]) == 2 * len(body)
    for level, p in ref.items():
        np.testing.assert_allclose(p.sum(axis=1), 1.0, atol=1e-9)
        np.testing.assert_allclose(got[level], p, atol=1e-6)


@pytest.mark.skipif(
    not os.environ.get("HHMM_RUN_SLOW"),
    reason="simulates and trains 32 sequences for 10 EM iterations (minutes); HHMM_RUN_SLOW=1",
)
def test_em_with_full_weight_finger_motion_trains(tmp_path):
    """The shipped spec with finger_motion.weight 1.0 stopped EM on the seed-1 world with
    'frame 78: probability zero' (a flushed state that the next label needed)."""
    from models.cli import main

    spec = (Path(__file__).parents[1] / "specs" / "activity.yaml").read_text()
    at = spec.index("  finger_motion:")
    cut = spec.index("    weight: 0.5", at)
    (tmp_path / "w1.yaml").write_text(spec[:cut] + "    weight: 1.0" + spec[cut + 15 :])
    data = tmp_path / "data"
    assert main(["-q", "simulate", "--out", str(data), "--seed", "1"]) == 0
    out = tmp_path / "w1.npz"
    args = ["-q", "train", "--spec", str(tmp_path / "w1.yaml"), "--data", str(data)]
    assert main([*args, "--out", str(out)]) == 0  # exit 2 (ZeroProbabilityError) before
    assert out.is_file()
