"""The enumeration oracle against closed forms, direct loops and itself.

Everything here is checked against something that does not share its code: sums of
products written out by hand (the sprinkler network), Bayes' rule on two nodes, a
plain Python loop over all configurations, and published numbers.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from netgen import network_spec, random_evidence, random_network

from dbn.cpds import TabularCPD
from dbn.enumeration import Enumeration, MPEResult
from dbn.errors import EvidenceError, ParameterError, ZeroProbabilityError

# ---------------------------------------------------------------------- fixtures


def sprinkler() -> list[TabularCPD]:
    """Murphy's sprinkler network (BNT documentation), states (false, true)."""
    return [
        TabularCPD("C", [0.5, 0.5]),
        TabularCPD("S", [[0.5, 0.5], [0.9, 0.1]], ["C"], [2]),
        TabularCPD("R", [[0.8, 0.2], [0.2, 0.8]], ["C"], [2]),
        TabularCPD("W", [[1.0, 0.0], [0.1, 0.9], [0.1, 0.9], [0.01, 0.99]], ["S", "R"], [2, 2]),
    ]


def brute_force(cpds, evidence=None):
    """P(x, e) for every full configuration by a plain loop (independent of the oracle)."""
    names = [c.child for c in cpds]
    cards = [c.card for c in cpds]
    out = {}
    for config in itertools.product(*[range(k) for k in cards]):
        x = dict(zip(names, config, strict=True))
        if any(x[n] != v for n, v in (evidence or {}).items()):
            continue
        p = 1.0
        for c in cpds:
            row = 0
            for parent, pcard in zip(c.parents, c.parent_cards, strict=True):
                row = row * pcard + x[parent]
            p *= c.table[row, x[c.child]]
        out[config] = p
    return names, out


class GaussianLeaf:
    """A 1-D Gaussian leaf with one mean per parent configuration (duck-typed CPD)."""

    discrete = False

    def __init__(self, child, means, sd, parents, parent_cards):
        self.child, self.parents, self.parent_cards = child, tuple(parents), tuple(parent_cards)
        self.means, self.sd = np.asarray(means, dtype=float), float(sd)

    def log_likelihood(self, values):
        x = np.asarray(values, dtype=float).reshape(-1, 1)
        z = (x - self.means[None, :]) / self.sd
        return -0.5 * z**2 - math.log(self.sd * math.sqrt(2 * math.pi))


# ---------------------------------------------------------------------- closed forms


def test_sprinkler_matches_hand_sums_and_published_values():
    cpds = sprinkler()
    oracle = Enumeration(cpds)
    pc, ps, pr, pw = (c.table for c in cpds)
    # P(W = 1) and P(S = 1, W = 1), P(R = 1, W = 1) written out as sums of products
    joint = {
        (c, s, r, w): pc[0, c] * ps[c, s] * pr[c, r] * pw[2 * s + r, w]
        for c, s, r, w in itertools.product(range(2), repeat=4)
    }
    p_w = sum(p for (c, s, r, w), p in joint.items() if w == 1)
    p_sw = sum(p for (c, s, r, w), p in joint.items() if w == 1 and s == 1)
    p_rw = sum(p for (c, s, r, w), p in joint.items() if w == 1 and r == 1)
    m = oracle.marginals({"W": 1})
    assert oracle.log_probability({"W": 1}) == pytest.approx(math.log(p_w), abs=1e-14)
    assert m["S"][1] == pytest.approx(p_sw / p_w, abs=1e-14)
    assert m["R"][1] == pytest.approx(p_rw / p_w, abs=1e-14)
    # the numbers of BNT's documentation: P(S=1|W=1) = 0.4298, P(R=1|W=1) = 0.7079
    assert m["S"][1] == pytest.approx(0.4298, abs=5e-5)
    assert m["R"][1] == pytest.approx(0.7079, abs=5e-5)
    # explaining away: observing rain lowers the sprinkler's posterior
    assert oracle.marginals({"W": 1, "R": 1})["S"][1] == pytest.approx(0.1945, abs=5e-5)
    np.testing.assert_array_equal(m["W"], [0.0, 1.0])


def test_two_nodes_bayes_rule():
    prior = np.array([0.3, 0.7])
    lik = np.array([[0.9, 0.05, 0.05], [0.2, 0.5, 0.3]])
    oracle = Enumeration([TabularCPD("A", prior), TabularCPD("B", lik, ["A"], [2])])
    for b in range(3):
        post = prior * lik[:, b] / (prior @ lik[:, b])
        np.testing.assert_allclose(oracle.marginals({"B": b})["A"], post, rtol=0, atol=1e-15)
        assert oracle.log_probability({"B": b}) == pytest.approx(math.log(prior @ lik[:, b]))
    np.testing.assert_allclose(oracle.marginals()["B"], prior @ lik, atol=1e-15)


def test_chain_marginals_are_matrix_products():
    rng = np.random.default_rng(3)
    T = [rng.dirichlet(np.ones(3), size=3) for _ in range(5)]
    pi = rng.dirichlet(np.ones(3))
    cpds = [TabularCPD("X0", pi)] + [
        TabularCPD(f"X{i + 1}", T[i], [f"X{i}"], [3]) for i in range(5)
    ]
    m = Enumeration(cpds).marginals()
    p = pi
    for i in range(5):
        p = p @ T[i]
        np.testing.assert_allclose(m[f"X{i + 1}"], p, rtol=0, atol=1e-15)


def test_log_space_survives_underflow():
    # 40 independent nodes would not fit a joint, so 10 nodes observed at 1e-40 each:
    # P(e) = 1e-400 underflows in probability space, not in log space.
    cpds = [TabularCPD(f"X{i}", [1 - 1e-40, 1e-40]) for i in range(10)]
    cpds.append(TabularCPD("Y", [[0.5, 0.5], [0.25, 0.75]], ["X0"], [2]))
    oracle = Enumeration(cpds)
    evidence = {f"X{i}": 1 for i in range(10)}
    assert oracle.log_probability(evidence) == pytest.approx(10 * math.log(1e-40), rel=1e-14)
    np.testing.assert_allclose(oracle.marginals(evidence)["Y"], [0.25, 0.75], atol=1e-15)


# ---------------------------------------------------------------------- vs a direct loop


@pytest.mark.parametrize("seed", range(6))
def test_random_networks_match_a_python_loop(seed):
    rng = np.random.default_rng(seed)
    cpds = random_network(rng, 7, max_parents=3, max_card=3, zero_fraction=0.1 * (seed % 2))
    oracle = Enumeration(cpds)
    for n_obs in (0, 2, 4):
        evidence = random_evidence(rng, cpds, n_obs)
        names, probs = brute_force(cpds, evidence)
        total = sum(probs.values())
        if total == 0:
            with pytest.raises(ZeroProbabilityError):
                oracle.marginals(evidence)
            continue
        assert oracle.log_probability(evidence) == pytest.approx(math.log(total), abs=1e-12)
        m = oracle.marginals(evidence)
        for i, name in enumerate(names):
            ref = np.zeros(cpds[i].card)
            for config, p in probs.items():
                ref[config[i]] += p / total
            np.testing.assert_allclose(m[name], ref, rtol=0, atol=1e-12)
        # the MPE is the arg max of the same loop, with the same log-probability
        best = max(probs, key=probs.get)
        result = oracle.mpe(evidence)
        assert isinstance(result, MPEResult)
        assert result.log_probability == pytest.approx(math.log(probs[best]), abs=1e-12)
        assert probs[tuple(result.assignment[n] for n in names)] == pytest.approx(
            probs[best], rel=1e-12
        )


def test_twelve_nodes_exact_to_1e12():
    rng = np.random.default_rng(12)
    cpds = random_network(rng, 12, max_parents=3, max_card=4)
    oracle = Enumeration(cpds)
    evidence = random_evidence(rng, cpds, 3)
    # the chain rule through the oracle's own marginals must give its log P(e)
    log_p, given = 0.0, {}
    for node, state in evidence.items():
        log_p += math.log(oracle.marginals(given)[node][state])
        given[node] = state
    assert oracle.log_probability(evidence) == pytest.approx(log_p, abs=1e-12)
    m = oracle.marginals(evidence)
    for v in m.values():
        assert v.sum() == pytest.approx(1.0, abs=1e-12)


# ---------------------------------------------------------------------- self-consistency


def test_joint_sums_to_marginals():
    rng = np.random.default_rng(7)
    cpds = random_network(rng, 8, max_parents=2, max_card=3)
    oracle = Enumeration(cpds)
    evidence = {cpds[-1].child: 0}
    m = oracle.marginals(evidence)
    nodes = ["X5", "X1", "X3"]
    j = oracle.joint(nodes, evidence)
    assert j.shape == tuple(oracle.cards[n] for n in nodes)
    assert j.sum() == pytest.approx(1.0, abs=1e-13)
    np.testing.assert_allclose(j.sum(axis=(1, 2)), m["X5"], atol=1e-14)
    np.testing.assert_allclose(j.sum(axis=(0, 2)), m["X1"], atol=1e-14)
    np.testing.assert_allclose(j.sum(axis=(0, 1)), m["X3"], atol=1e-14)
    # an observed node in the query gets a delta axis
    jo = oracle.joint([cpds[-1].child, "X2"], evidence)
    np.testing.assert_allclose(jo[0], m["X2"], atol=1e-14)
    assert np.all(jo[1:] == 0)


def test_mpe_of_all_nodes_is_argmax_of_the_full_joint():
    oracle = Enumeration(sprinkler())
    j = oracle.joint(["C", "S", "R", "W"], {})
    best = np.unravel_index(np.argmax(j), j.shape)
    result = oracle.mpe()
    assert tuple(result.assignment[n] for n in "CSRW") == tuple(int(i) for i in best)
    assert result.log_probability == pytest.approx(math.log(j.max()), abs=1e-14)
    # with evidence, the log-probability is log P(x*, e)
    r = oracle.mpe({"W": 1})
    assert r.assignment["W"] == 1
    jw = oracle.joint(["C", "S", "R"], {"W": 1}) * math.exp(oracle.log_probability({"W": 1}))
    assert r.log_probability == pytest.approx(math.log(jw.max()), abs=1e-14)


def test_soft_evidence_equals_a_virtual_child():
    cpds = sprinkler()
    lam = np.array([0.2, 0.6])
    soft = Enumeration(cpds)
    virtual = Enumeration(cpds + [TabularCPD("V", np.stack([lam, 1 - lam], 1), ["R"], [2])])
    m_soft = soft.marginals({"W": 1}, soft={"R": lam})
    m_virt = virtual.marginals({"W": 1, "V": 0})
    for n in "CSRW":
        np.testing.assert_allclose(m_soft[n], m_virt[n], atol=1e-15)
    assert soft.log_probability({"W": 1}, soft={"R": lam}) == pytest.approx(
        virtual.log_probability({"W": 1, "V": 0}), abs=1e-14
    )
    # a soft vector that is one-hot is hard evidence
    np.testing.assert_allclose(
        soft.marginals(soft={"R": [0.0, 1.0]})["S"], soft.marginals({"R": 1})["S"], atol=1e-15
    )


def test_continuous_leaf_by_bayes_rule():
    prior = np.array([0.25, 0.75])
    leaf = GaussianLeaf("Y", means=[-1.0, 2.0], sd=1.5, parents=["A"], parent_cards=[2])
    oracle = Enumeration([TabularCPD("A", prior), leaf])
    y = 0.3
    dens = np.exp(-0.5 * ((y - np.array([-1.0, 2.0])) / 1.5) ** 2) / (1.5 * math.sqrt(2 * math.pi))
    np.testing.assert_allclose(
        oracle.marginals({"Y": [y]})["A"], prior * dens / (prior @ dens), atol=1e-15
    )
    assert oracle.log_probability({"Y": [y]}) == pytest.approx(math.log(prior @ dens), abs=1e-14)
    # an unobserved continuous leaf integrates to one
    np.testing.assert_allclose(oracle.marginals()["A"], prior, atol=1e-15)
    assert "Y" not in oracle.marginals()


# ---------------------------------------------------------------------- errors


def test_impossible_evidence_names_the_node():
    oracle = Enumeration(sprinkler())
    # W = 0 is certain when S = R = 0, so (S=0, R=0, W=1) is impossible
    with pytest.raises(ZeroProbabilityError) as info:
        oracle.marginals({"S": 0, "R": 0, "W": 1})
    assert info.value.node == "W"
    assert "'W'" in str(info.value)
    assert oracle.log_probability({"S": 0, "R": 0, "W": 1}) == -math.inf
    with pytest.raises(ZeroProbabilityError):
        oracle.mpe({"S": 0, "R": 0, "W": 1})


@pytest.mark.parametrize(
    "evidence, match",
    [({"Q": 0}, "unknown node 'Q'"), ({"S": 2}, "2 states"), ({"S": "yes"}, "state index")],
)
def test_bad_evidence(evidence, match):
    with pytest.raises(EvidenceError, match=match):
        Enumeration(sprinkler()).marginals(evidence)


def test_unobserved_marks_are_ignored():
    oracle = Enumeration(sprinkler())
    np.testing.assert_allclose(oracle.marginals({"S": -1, "R": None})["W"], oracle.marginals()["W"])


def test_bad_soft_evidence():
    with pytest.raises(EvidenceError, match="likelihoods"):
        Enumeration(sprinkler()).marginals(soft={"S": [1.0, 2.0, 3.0]})


def test_bad_networks():
    a = TabularCPD("A", [[0.5, 0.5], [0.5, 0.5]], ["B"], [2])
    b = TabularCPD("B", [[0.5, 0.5], [0.5, 0.5]], ["A"], [2])
    with pytest.raises(ParameterError, match="cycle"):
        Enumeration([a, b])
    with pytest.raises(ParameterError, match="unknown"):
        Enumeration([a])
    with pytest.raises(ParameterError, match="assumes 3"):
        Enumeration(
            [TabularCPD("B", [0.5, 0.5]), TabularCPD("A", np.full((3, 2), 0.5), ["B"], [3])]
        )
    with pytest.raises(ParameterError, match="more than one CPD"):
        Enumeration([TabularCPD("B", [0.5, 0.5]), TabularCPD("B", [0.5, 0.5])])
    with pytest.raises(ParameterError, match="cards"):
        Enumeration([TabularCPD("B", [0.5, 0.5])], cards={"B": 3})


# ---------------------------------------------------------------------- the generator


def test_random_network_is_topological_and_normalised():
    rng = np.random.default_rng(0)
    cpds = random_network(rng, 10, max_parents=3, max_card=4, zero_fraction=0.3)
    seen = set()
    for c in cpds:
        assert set(c.parents) <= seen and len(c.parents) <= 3
        assert 2 <= c.card <= 4
        np.testing.assert_allclose(c.table.sum(axis=1), 1.0)
        assert np.all(c.table.max(axis=1) > 0)
        seen.add(c.child)
    spec = network_spec(cpds)
    assert spec["kind"] == "bayesian_network" and list(spec["nodes"]) == [c.child for c in cpds]
    again = random_network(np.random.default_rng(0), 10, 3, 4, zero_fraction=0.3)
    assert all(np.array_equal(a.table, b.table) for a, b in zip(cpds, again, strict=True))
