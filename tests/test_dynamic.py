"""DynamicBayesianNetwork: the interface algorithm against the unrolled junction tree,
textbook values, and hmmlearn."""

from __future__ import annotations

import numpy as np
import pytest
from dbn_helpers import UMBRELLA, random_dbn, unroll, unrolled_evidence

import dbn
from dbn.errors import EvidenceError, SpecError, ZeroProbabilityError

GAUSSIAN = True


def test_umbrella_textbook_values():
    """AIMA 3rd ed., sec. 15.2: filtering 0.818, 0.883; smoothing day 1 given 2 days 0.883."""
    model = dbn.load(UMBRELLA)
    seq = {"Umbrella": ["yes", "yes"]}
    f = model.filter(seq)["Rain"][:, 1]
    np.testing.assert_allclose(f, [0.818181818, 0.883357041], atol=1e-8)
    s = model.predict_proba(seq)["Rain"][:, 1]
    np.testing.assert_allclose(s, [0.883357041, 0.883357041], atol=1e-8)
    # AIMA fig. 15.5: Viterbi path for [true, true, false, true, true] is rain, rain, no, rain, rain
    path = model.viterbi({"Umbrella": ["yes", "yes", "no", "yes", "yes"]})["Rain"]
    assert path.tolist() == [1, 1, 0, 1, 1]


def _random_case(seed, T, hidden_evidence=True):
    rng = np.random.default_rng(seed)
    model = random_dbn(
        rng, n_hidden=int(rng.integers(1, 4)), gaussian=GAUSSIAN and bool(rng.random() < 0.7)
    )
    sampled = model.sample(1, T, seed=seed)[0]
    seq = {}
    for n, v in sampled.items():
        if model.variables[n].discrete:
            v = v.copy()
            if n.startswith("H"):
                keep = rng.random(T) < (0.3 if hidden_evidence else 0.0)
                v[~keep] = -1
            else:
                v[rng.random(T) < 0.2] = -1
            seq[n] = v
        else:
            v = v.astype(float).copy()
            v[rng.random(v.shape) < 0.25] = np.nan
            seq[n] = v
    return model, seq


@pytest.mark.parametrize("path", ["chain", "tree"])
@pytest.mark.parametrize("seed", range(40))
def test_interface_algorithm_equals_unrolled_junction_tree(seed, path):
    T = 1 + seed % 6
    model, seq = _random_case(seed, T)
    model.inference_path = path
    static = unroll(model, T)
    ev = unrolled_evidence(seq, T)
    ref = static.marginals(ev)
    smoothed = model.predict_proba(seq)
    for n in model.hidden_nodes:
        for t in range(T):
            np.testing.assert_allclose(smoothed[n][t], ref[f"{n}@{t}"], atol=1e-10)
    assert model.log_probability(seq) == pytest.approx(static.log_probability(ev), abs=1e-10)
    # filtering = the unrolled network given the evidence up to t
    filtered = model.filter(seq)
    for t in range(T):
        ev_t = {k: v for k, v in ev.items() if int(k.split("@")[1]) <= t}
        ref_t = unroll(model, t + 1).marginals(ev_t)
        for n in model.hidden_nodes:
            np.testing.assert_allclose(filtered[n][t], ref_t[f"{n}@{t}"], atol=1e-10)
    # viterbi = the unrolled MPE (same log probability; the path attains it)
    path, lp = model.viterbi(seq, return_log_probability=True)
    mpe, lp_ref = static.map(ev, return_log_probability=True)
    assert lp == pytest.approx(lp_ref, abs=1e-9)
    assign = {
        f"{n}@{t}": static.variables[f"{n}@{t}"].states[path[n][t]] for n in path for t in range(T)
    }
    full_ev = {**ev, **assign}
    assert static.log_probability(full_ev) == pytest.approx(lp_ref, abs=1e-9)


def test_online_equals_offline_filter():
    model, seq = _random_case(3, 25)
    offline = model.filter(seq)
    stream = model.online()
    for t in range(25):
        frame = {n: v[t] for n, v in seq.items()}
        beliefs = stream.step(frame)
        for n in model.hidden_nodes:
            np.testing.assert_allclose(beliefs[n], offline[n][t], atol=1e-12)
    assert stream.log_likelihood == pytest.approx(model.log_probability(seq), abs=1e-9)


def test_batch_of_different_lengths_equals_one_by_one():
    rng = np.random.default_rng(5)
    model = random_dbn(rng, n_hidden=2, gaussian=GAUSSIAN)
    seqs = model.sample(5, [7, 3, 12, 1, 5], seed=2)
    for s in seqs:
        s.pop("H0")
    together = model.predict_proba(seqs)
    lls = model.log_probability(seqs)
    for s, p, ll in zip(seqs, together, lls, strict=True):
        alone = model.predict_proba(s)
        for n in alone:
            np.testing.assert_allclose(p[n], alone[n], atol=1e-12)
        assert ll == pytest.approx(model.log_probability(s), abs=1e-10)


def test_long_sequence_does_not_underflow():
    model = dbn.load(UMBRELLA)
    rng = np.random.default_rng(0)
    seq = {"Umbrella": rng.integers(0, 2, size=100_000)}
    ll = model.log_probability(seq)
    assert np.isfinite(ll) and ll < -50_000
    post = model.predict_proba(seq)["Rain"]
    assert np.all(np.isfinite(post)) and np.allclose(post.sum(axis=1), 1.0)


def test_zero_probability_evidence_names_frame_and_node():
    spec = {**UMBRELLA, "nodes": {**UMBRELLA["nodes"]}}
    spec["nodes"]["Umbrella"] = {
        **UMBRELLA["nodes"]["Umbrella"],
        "cpd": {"table": [[1.0, 0.0], [0.1, 0.9]]},
    }
    model = dbn.load(spec)
    with pytest.raises(ZeroProbabilityError) as err:
        model.log_probability({"Umbrella": [1, 1, 1], "Rain": [1, 0, 1]})
    assert err.value.frame == 1 and "frame 1" in str(err.value)


def test_bad_sequences_raise_evidence_errors():
    model = dbn.load(UMBRELLA)
    with pytest.raises(EvidenceError, match="Umbrela"):
        model.predict_proba({"Umbrela": [0, 1]})
    with pytest.raises(EvidenceError, match="maybe"):
        model.predict_proba({"Umbrella": ["yes", "maybe"]})
    with pytest.raises(EvidenceError, match="frames"):
        model.predict_proba({"Umbrella": [0, 1], "Rain": [0]})


def test_missing_initial_is_a_spec_error():
    spec = {"kind": "dbn", "nodes": {k: dict(v) for k, v in UMBRELLA["nodes"].items()}}
    del spec["nodes"]["Rain"]["initial"]
    with pytest.raises(SpecError, match=r"nodes\.Rain\.initial"):
        dbn.load(spec)


def test_smoothing_memory_is_linear_in_interface_not_clique():
    """Peak memory of smoothing stays within a few copies of the stored interface
    messages (T x |I|), far below T x (largest clique) for a two-level HHMM."""
    import sys
    import tracemalloc
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from _hhmm_dbn import hhmm_dbn_spec

    model = dbn.load(hhmm_dbn_spec(K=6, J=12, dim=3, components=1))
    T = 1500
    seq = {"O": model.sample(1, T, seed=0)[0]["O"]}
    model.predict_proba({"O": seq["O"][:10]})  # compile outside the measurement
    interface = 6 * 12 * 2
    largest_clique = model.engine.slice1.tree.max_clique_size
    tracemalloc.start()
    model.predict_proba(seq)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    per_frame = peak / T / 8  # floats per frame
    assert largest_clique >= 6 * interface  # the distinction is real for this model
    assert per_frame < 4 * interface, (per_frame, interface, largest_clique)


def test_far_likelihoods_of_allowed_states_do_not_underflow():
    """The allowed state explains the data ~5,000 nats worse than a forbidden one: the
    per-frame scaling must not turn the positive probability into a false zero."""
    spec = {
        "kind": "dbn",
        "nodes": {
            "Q": {
                "type": "discrete",
                "states": ["far", "near"],
                "previous": ["Q"],
                "initial": {"table": [1.0, 0.0]},
                "cpd": {"table": [[1.0, 0.0], [0.5, 0.5]]},
            },
            "Y": {
                "type": "gaussian",
                "dim": 1,
                "parents": ["Q"],
                "cpd": {"mean": [[100.0], [0.0]], "cov": [[[1.0]], [[1.0]]]},
            },
        },
    }
    model = dbn.load(spec)
    x = np.array([[0.0], [0.5], [-0.3]])
    from scipy.stats import norm

    expected = norm.logpdf(x[:, 0], loc=100.0, scale=1.0).sum()
    assert model.log_probability({"Y": x}) == pytest.approx(expected, rel=1e-12)
    post = model.predict_proba({"Y": x})["Q"]
    np.testing.assert_allclose(post[:, 0], 1.0)
    path, lp = model.viterbi({"Y": x}, return_log_probability=True)
    assert path["Q"].tolist() == [0, 0, 0] and lp == pytest.approx(expected, rel=1e-12)
    online = model.online()
    for t in range(3):
        online.step({"Y": x[t]})
    assert online.log_likelihood == pytest.approx(expected, rel=1e-12)


def test_conflicting_likelihoods_on_nested_scopes_do_not_underflow():
    """Y1 (parents A, B) and Y2 (parent B) each peak where the other is 2,000 nats down,
    so every joint state lies >= 2,000 nats below the factors' own maxima: the two
    likelihoods must meet in one factor before scaling.  Brute-force enumeration of the
    4^3 paths is the reference."""
    import itertools

    from scipy.special import logsumexp
    from scipy.stats import norm

    far = float(np.sqrt(4000.0))  # -0.5 * far**2 = -2000
    chain = {
        "type": "discrete",
        "states": ["0", "1"],
        "previous": None,
        "initial": {"table": [0.5, 0.5]},
        "cpd": {"table": [[0.9, 0.1], [0.2, 0.8]]},
    }
    means1 = [[0.0], [far], [far], [far]]  # (A, B) row-major: only (0, 0) near
    spec = {
        "kind": "dbn",
        "nodes": {
            "A": {**chain, "previous": ["A"]},
            "B": {**chain, "previous": ["B"]},
            "Y1": {
                "type": "gaussian",
                "dim": 1,
                "parents": ["A", "B"],
                "cpd": {"mean": means1, "cov": [[[1.0]]] * 4},
            },
            "Y2": {
                "type": "gaussian",
                "dim": 1,
                "parents": ["B"],
                "cpd": {"mean": [[far], [0.0]], "cov": [[[1.0]]] * 2},
            },
        },
    }
    model = dbn.load(spec)
    T = 3
    y = {"Y1": np.zeros((T, 1)), "Y2": np.zeros((T, 1))}
    init, trans = np.log([0.5, 0.5]), np.log([[0.9, 0.1], [0.2, 0.8]])
    logs, a_marg = [], np.zeros((T, 2))
    paths = list(itertools.product(range(4), repeat=T))
    for path in paths:
        a, b = [z // 2 for z in path], [z % 2 for z in path]
        lp = init[a[0]] + init[b[0]]
        lp += sum(trans[a[t - 1], a[t]] + trans[b[t - 1], b[t]] for t in range(1, T))
        lp += sum(norm.logpdf(0.0, means1[2 * a[t] + b[t]][0]) for t in range(T))
        lp += sum(norm.logpdf(0.0, [far, 0.0][b[t]]) for t in range(T))
        logs.append(lp)
    logs = np.array(logs)
    expected = logsumexp(logs)
    for path, lp in zip(paths, logs, strict=True):
        for t, z in enumerate(path):
            a_marg[t, z // 2] += np.exp(lp - expected)
    assert expected < -5000  # far beyond what one scaled product can hold
    assert model.log_probability(y) == pytest.approx(expected, rel=1e-12)
    np.testing.assert_allclose(model.predict_proba(y)["A"], a_marg, atol=1e-10)
    path, lp = model.viterbi(y, return_log_probability=True)
    assert lp == pytest.approx(logs.max(), rel=1e-12)


def test_emission_weight_tempers_the_log_likelihood():
    spec = {
        "kind": "dbn",
        "nodes": {
            "Q": {
                "type": "discrete",
                "states": ["a", "b"],
                "parents": [],
                "cpd": {"table": [0.3, 0.7]},
            },
            "Y": {
                "type": "gaussian",
                "dim": 1,
                "parents": ["Q"],
                "weight": 0.5,
                "cpd": {"mean": [[0.0], [2.0]], "cov": [[[1.0]], [[1.0]]]},
            },
            "Z": {
                "type": "discrete",
                "states": ["x"],
                "previous": ["Q"],
                "initial": {"table": [1.0]},
                "cpd": {"table": [[1.0], [1.0]]},
            },
        },
    }
    model = dbn.load(spec)
    from scipy.stats import norm

    x = 1.3
    unnorm = np.array([0.3, 0.7]) * np.exp(0.5 * norm.logpdf(x, [0.0, 2.0], 1.0))
    post = model.predict_proba({"Y": np.array([[x]])})["Q"][0]
    np.testing.assert_allclose(post, unnorm / unnorm.sum(), atol=1e-12)
    with pytest.raises(SpecError, match=r"nodes\.Y\.weight"):
        bad = {**spec, "nodes": {**spec["nodes"], "Y": {**spec["nodes"]["Y"], "weight": -1}}}
        dbn.load(bad)


def test_with_cpds_replaces_in_a_copy():
    """A replaced CPD is used by the new network only; both give the log-likelihood
    of their own parameters (unrolled reference)."""
    model = dbn.load(UMBRELLA)
    seq = {"Umbrella": np.array([1, 1, 0, 1])}
    before = model.log_probability(seq)
    cpd = model.cpds["Rain"]
    flipped = type(cpd)("Rain", np.asarray(cpd.table)[:, ::-1], cpd.parents, cpd.parent_cards)
    other = model.with_cpds({"Rain": flipped})
    assert model.cpds["Rain"] is cpd
    assert model.log_probability(seq) == before
    assert other.cpds["Rain"] is flipped
    assert other.log_probability(seq) != pytest.approx(before)
    bn, ev = unroll(other, 4), unrolled_evidence(seq, 4)
    assert other.log_probability(seq) == pytest.approx(bn.log_probability(ev), abs=1e-10)
    with pytest.raises(dbn.errors.ParameterError):
        model.with_cpds(initial_cpds={"Umbrella": cpd})
