"""BayesianNetwork: the junction tree against the enumeration oracle and pgmpy's values."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from netgen import network_spec, random_evidence, random_network

import dbn
from dbn.cpds import GaussianCPD
from dbn.enumeration import Enumeration
from dbn.errors import EvidenceError, ZeroProbabilityError
from dbn.network import BayesianNetwork
from dbn.readwrite import read_bif

DATA = Path(__file__).parent / "data"


def _build(cpds, extra=()):
    from dbn.variables import Variable

    variables = [Variable(c.child, states=tuple(f"s{j}" for j in range(c.card))) for c in cpds]
    for c in extra:
        variables.append(Variable(c.child, dim=c.dim, type="gaussian"))
    parents = {c.child: list(c.parents) for c in [*cpds, *extra]}
    return BayesianNetwork(variables, parents, {c.child: c for c in [*cpds, *extra]})


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**32 - 1),
    n_nodes=st.integers(1, 12),
    max_card=st.integers(2, 4),
    n_observed=st.integers(0, 5),
    zeros=st.sampled_from([0.0, 0.0, 0.2]),
)
def test_junction_tree_equals_enumeration(seed, n_nodes, max_card, n_observed, zeros):
    rng = np.random.default_rng(seed)
    cpds = random_network(rng, n_nodes, max_card=max_card, zero_fraction=zeros)
    assume(np.prod([c.card for c in cpds]) <= 200_000)
    extra = []
    if rng.random() < 0.4:
        host = cpds[int(rng.integers(len(cpds)))]
        k = host.card
        extra.append(
            GaussianCPD("G", rng.normal(size=(k, 2)), np.stack([np.eye(2)] * k), [host.child], [k])
        )
    bn = _build(cpds, extra)
    oracle = Enumeration([*cpds, *extra])
    evidence = random_evidence(rng, cpds, n_observed)
    if extra:
        evidence["G"] = np.where(rng.random(2) < 0.3, np.nan, rng.normal(size=2))
    soft = {}
    if rng.random() < 0.3:
        c = cpds[int(rng.integers(len(cpds)))]
        soft[c.child] = rng.random(c.card) + 0.1
    ref_lp = oracle.log_probability(evidence, soft or None)
    if not np.isfinite(ref_lp):
        with pytest.raises(ZeroProbabilityError):
            bn.log_probability(evidence, soft=soft or None)
        return
    assert bn.log_probability(evidence, soft=soft or None) == pytest.approx(ref_lp, abs=1e-10)
    got = bn.marginals(evidence, soft=soft or None)
    ref = oracle.marginals(evidence, soft or None)
    for node in ref:
        np.testing.assert_allclose(got[node], ref[node], atol=1e-10)
    # the MPE attains the oracle's maximum
    assignment, log_max = bn.map(evidence, soft=soft or None, return_log_probability=True)
    ref_mpe = oracle.mpe(evidence, soft or None)
    assert log_max == pytest.approx(ref_mpe.log_probability, abs=1e-9)
    full = {**evidence, **{n: int(s[1:]) for n, s in assignment.items()}}
    assert oracle.log_probability(full, soft or None) == pytest.approx(
        ref_mpe.log_probability, abs=1e-9
    )
    # family marginals (what EM needs) equal the oracle's joints
    fams = bn.family_marginals(evidence, soft=soft or None)
    for c in cpds:
        np.testing.assert_allclose(
            fams[c.child], oracle.joint([*c.parents, c.child], evidence, soft or None), atol=1e-10
        )


@pytest.mark.parametrize("name", ["asia", "alarm", "child", "insurance", "sachs"])
def test_literature_networks_equal_pgmpy(name):
    ref = json.loads((DATA / f"pgmpy_{name}.json").read_text())
    bn = dbn.load(read_bif(DATA / "bif" / f"{name}.bif"))
    for case in ref["cases"]:
        evidence = case["evidence"]
        got = bn.marginals(evidence)
        for node, m in case["marginals"].items():
            np.testing.assert_allclose(got[node], m, atol=1e-9, err_msg=f"{name} {node} {evidence}")
        if case.get("log_probability") is not None:
            assert bn.log_probability(evidence) == pytest.approx(case["log_probability"], abs=1e-9)


def test_batch_queries_equal_single_queries():
    rng = np.random.default_rng(1)
    cpds = random_network(rng, 8, max_card=3)
    bn = dbn.load(network_spec(cpds))
    records = [
        {k: f"s{v}" for k, v in random_evidence(rng, cpds, int(rng.integers(0, 4))).items()}
        for _ in range(20)
    ]
    together = bn.marginals(records)
    lps = bn.log_probability(records)
    for r, m, lp in zip(records, together, lps, strict=True):
        alone = bn.marginals(r)
        for node in alone:
            np.testing.assert_allclose(m[node], alone[node], atol=1e-12)
        assert lp == pytest.approx(bn.log_probability(r), abs=1e-12)


def test_joint_marginal_of_clique_contained_set():
    rng = np.random.default_rng(2)
    cpds = random_network(rng, 6, max_card=3)
    bn = dbn.load(network_spec(cpds))
    oracle = Enumeration(cpds)
    child = next(c for c in cpds if c.parents)
    nodes = [*child.parents, child.child]
    np.testing.assert_allclose(bn.joint_marginal(nodes, {}), oracle.joint(nodes, {}), atol=1e-12)


def test_sprinkler_closed_form():
    spec = {
        "kind": "bayesian_network",
        "nodes": {
            "Rain": {"states": ["no", "yes"], "cpd": {"table": [0.8, 0.2]}},
            "Sprinkler": {
                "states": ["off", "on"],
                "parents": ["Rain"],
                "cpd": {"table": [[0.6, 0.4], [0.99, 0.01]]},
            },
            "Wet": {
                "states": ["dry", "wet"],
                "parents": ["Sprinkler", "Rain"],
                "cpd": {"table": [[1, 0], [0.2, 0.8], [0.1, 0.9], [0.01, 0.99]]},
            },
        },
    }
    bn = dbn.load(spec)
    # P(wet) = sum_{r,s} P(r) P(s|r) P(wet|s,r), written out by hand
    p_wet = 0.8 * (0.6 * 0.0 + 0.4 * 0.9) + 0.2 * (0.99 * 0.8 + 0.01 * 0.99)
    p_rain_wet = 0.2 * (0.99 * 0.8 + 0.01 * 0.99)
    assert bn.log_probability({"Wet": "wet"}) == pytest.approx(np.log(p_wet), abs=1e-12)
    assert bn.marginals({"Wet": "wet"})["Rain"][1] == pytest.approx(p_rain_wet / p_wet, abs=1e-12)


def test_bad_evidence_names_the_node():
    bn = dbn.load(read_bif(DATA / "bif" / "asia.bif"))
    with pytest.raises(EvidenceError, match="smokee"):
        bn.marginals({"smokee": "yes"})
    with pytest.raises(EvidenceError, match="perhaps"):
        bn.marginals({"smoke": "perhaps"})
