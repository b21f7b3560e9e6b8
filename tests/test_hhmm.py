"""Tests of models.hhmm.model: specs, compilation to a DBN, the flat HMM, and the engine.

References are independent of the code under test:

* BNT's numbers (tests/data/bnt, computed by Murphy's toolbox);
* a plain numpy forward-backward / Viterbi written here, on ``to_flat_hmm()``;
* brute-force enumeration of every hidden assignment of a short sequence, straight
  from the compiled DBN spec's tables (no flat-HMM code involved);
* an EM step on the flat chain that hands exact family counts to the engine's own
  TabularCPD M-step, against BNT's EM trace.

A missing reference file fails; nothing here skips.
"""

from __future__ import annotations

import copy
import itertools
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

import dbn
import dbn.cpds
import models
from models.hhmm.compile import f_parents, q_parents
from models.hhmm.model import HHMM, from_spec

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "specs" / "hhmm_bnt_reference.yaml"
BNT = ROOT / "tests" / "data" / "bnt"


# ---------------------------------------------------------------------- references
def forward_backward(start, trans, log_b):
    """Scaled forward-backward: (log-likelihood, smoothed (T, S), filtered (T, S))."""
    T, S = log_b.shape
    peak = log_b.max(axis=1, keepdims=True)
    b = np.exp(log_b - peak)
    alpha = np.zeros((T, S))
    c = np.zeros(T)
    a = start * b[0]
    c[0] = a.sum()
    alpha[0] = a / c[0]
    for t in range(1, T):
        a = (alpha[t - 1] @ trans) * b[t]
        c[t] = a.sum()
        alpha[t] = a / c[t]
    beta = np.ones((T, S))
    for t in range(T - 2, -1, -1):
        beta[t] = trans @ (b[t + 1] * beta[t + 1]) / c[t + 1]
    return np.log(c).sum() + peak.sum(), alpha * beta, alpha


def pairwise(start, trans, log_b):
    """Two-slice posteriors xi[t] = P(Z_t, Z_{t+1} | y), shape (T-1, S, S)."""
    T, S = log_b.shape
    b = np.exp(log_b - log_b.max(axis=1, keepdims=True))
    _, gamma, alpha = forward_backward(start, trans, log_b)
    beta = np.where(alpha > 0, gamma / np.where(alpha > 0, alpha, 1), 0)
    xi = alpha[:-1, :, None] * trans[None] * (b[1:] * beta[1:])[:, None, :]
    return gamma, xi / xi.sum(axis=(1, 2), keepdims=True)


def viterbi(start, trans, log_b):
    """Most probable path and its log joint probability."""
    T, S = log_b.shape
    with np.errstate(divide="ignore"):
        lt, ls = np.log(trans), np.log(start)
    delta = ls + log_b[0]
    back = np.zeros((T, S), dtype=int)
    for t in range(1, T):
        cand = delta[:, None] + lt
        back[t] = cand.argmax(axis=0)
        delta = cand.max(axis=0) + log_b[t]
    path = [int(delta.argmax())]
    for t in range(T - 1, 0, -1):
        path.append(int(back[t, path[-1]]))
    return path[::-1], float(delta.max())


def brute_force(model: HHMM, seq, T: int):
    """log P(y) and P(Q_t, F_t | y) by enumerating every hidden assignment.

    Reads the compiled DBN spec's tables directly (row-major parent configurations,
    previous-slice parents first), so it shares no code with the flat HMM.
    """
    nodes = model.to_dbn_spec()["nodes"]
    hidden = model.levels + model.finish_flags
    card = {n: len(nodes[n]["states"]) for n in hidden}
    ev = model.evidence(seq)
    obs_tables = {}
    for o in model.observations:
        cpd = dbn.cpds.TabularCPD.from_dict(
            nodes[o]["cpd"], o, nodes[o]["parents"], [card[p] for p in nodes[o]["parents"]]
        )
        obs_tables[o] = cpd.table
    slice_states = list(itertools.product(*[range(card[n]) for n in hidden]))
    combos = np.array(list(itertools.product(range(len(slice_states)), repeat=T)))
    vals = np.array(slice_states)[combos]  # (N, T, n_hidden)
    col = {n: i for i, n in enumerate(hidden)}

    def row(parents, t_prev, t):
        r = np.zeros(len(vals), dtype=np.int64)
        for p, tt in [(p, t_prev) for p in parents[0]] + [(p, t) for p in parents[1]]:
            r = r * card[p] + vals[:, tt, col[p]]
        return r

    logp = np.zeros(len(vals))
    with np.errstate(divide="ignore"):
        for t in range(T):
            for n in hidden:
                node = nodes[n]
                if t == 0 and "initial" in node:
                    table = np.array(node["initial"]["table"], dtype=float).reshape(-1, card[n])
                    r = row(([], node["parents"]), 0, 0)
                elif "previous" in node:
                    table = np.array(node["cpd"]["table"], dtype=float)
                    r = row((node["previous"], node["parents"]), t - 1, t)
                else:
                    table = np.array(node["cpd"]["table"], dtype=float)
                    r = row(([], node["parents"]), t, t)
                logp += np.log(table[r, vals[:, t, col[n]]])
            for o, table in obs_tables.items():
                r = row(([], nodes[o]["parents"]), t, t)
                logp += np.log(table[r, ev[o][t]])
    total = np.logaddexp.reduce(logp)
    w = np.exp(logp - total)
    marg = {n: np.zeros((T, card[n])) for n in hidden}
    for n in hidden:
        for t in range(T):
            np.add.at(marg[n][t], vals[:, t, col[n]], w)
    return total, marg


@pytest.fixture(scope="module")
def bnt():
    inp = json.loads((BNT / "disc_F1off_input.json").read_text())
    out = json.loads((BNT / "disc_F1off_bnt.json").read_text())
    seqs = [{"O": np.array(s["obs"])} for s in inp["sequences"]]
    return inp, out, seqs


@pytest.fixture()
def reference():
    return from_spec(SPEC)


# ---------------------------------------------------------------------- random specs
def random_spec(depth: int, rng: np.random.Generator, obs: str = "discrete", **top) -> dict:
    """A random HHMM with shared children: every parent calls a random subset of at
    least two states of the level below, which overlap between parents."""
    cards = {2: [2, 3], 3: [2, 2, 3]}[depth]
    levels = []
    names = [f"L{i}" for i in range(depth)]
    for l, n in enumerate(cards):
        states = [f"{names[l]}s{i}" for i in range(n)]
        if l == 0:
            lv = {
                "name": names[0],
                "states": states,
                "start": rng.dirichlet(np.ones(n)).tolist(),
                "transitions": rng.dirichlet(np.ones(n), size=n).tolist(),
            }
            if top.get("finish"):
                lv["finish"] = True
                lv["end"] = rng.uniform(0.1, 0.5, n).tolist()
                lv["initial"] = rng.dirichlet(np.ones(n)).tolist()
            if top.get("restart_after_child"):
                lv["restart_after_child"] = True
                del lv["transitions"]
        else:
            lv = {"name": names[l], "states": states, "models": {}}
            for k, parent in enumerate(levels[-1]["states"]):
                children = states if (k + l) % 2 == 0 else states[: max(2, n - 1)]
                m = len(children)
                lv["models"][parent] = {
                    "children": children,
                    "start": rng.dirichlet(np.ones(m)).tolist(),
                    "initial": rng.dirichlet(np.ones(m)).tolist(),
                    "transitions": rng.dirichlet(np.ones(m), size=m).tolist(),
                    "end": rng.uniform(0.1, 0.6, m).tolist(),
                }
        levels.append(lv)
    bottom = cards[-1]
    if obs == "discrete":
        observation = {
            "type": "discrete",
            "states": ["a", "b", "c"],
            "column": "y",
            "depends_on": [names[-1]],
            "cpd": {"table": rng.dirichlet(np.ones(3), size=bottom).tolist()},
        }
    else:
        observation = {
            "type": "gaussian",
            "columns": ["y0", "y1"],
            "covariance": "full",
            "depends_on": [names[0], names[-1]],
            "cpd": {
                "mean": rng.normal(0, 2, (cards[0] * bottom, 2)).tolist(),
                "cov": [
                    np.diag(rng.uniform(0.5, 1.5, 2)).tolist() for _ in range(cards[0] * bottom)
                ],
            },
        }
    return {"kind": "hhmm", "levels": levels, "observations": {"Y": observation}}


def random_sequence(model: HHMM, T: int, rng) -> dict:
    ob = model.structure.observations[0]
    if ob.type == "discrete":
        return {"y": rng.integers(0, 3, T)}
    y = rng.normal(0, 2, (T, 2))
    y[rng.random(T) < 0.1, 0] = np.nan  # partly missing frames
    return {"y0": y[:, 0], "y1": y[:, 1]}


# ---------------------------------------------------------------------- spec parsing
def test_reference_spec_parses(reference):
    assert reference.levels == ["Q1", "Q2"]
    assert reference.finish_flags == ["F_Q2"]
    assert reference.observations == ["O"]
    assert models.HHMM is HHMM


@pytest.mark.parametrize(
    "edit, path",
    [
        (lambda s: s["levels"].pop(), "levels"),
        (lambda s: s["levels"][1]["models"].pop("k1"), "levels[1].models"),
        (
            lambda s: s["levels"][1]["models"]["k0"].update(children=["j0", "jX"]),
            "levels[1].models.k0.children[1]",
        ),
        (
            lambda s: s["levels"][0].update(transitions=[[0.5, 0.6], [0.5, 0.5]]),
            "levels[0].transitions[0]",
        ),
        (
            lambda s: s["levels"][1]["models"]["k0"].update(end=[0.1, 0.2]),
            "levels[1].models.k0.end",
        ),
        (
            lambda s: s["observations"]["O"].update(depends_on=["Q3"]),
            "observations.O.depends_on[0]",
        ),
        (lambda s: s["observations"]["O"].update(type="poisson"), "observations.O.type"),
        (
            lambda s: s["levels"][1]["models"]["k0"].update(grammar={"starts": ["j0"]}),
            "levels[1].models.k0.start",
        ),
        (lambda s: s["levels"][0].update(bogus=1), "levels[0].bogus"),
    ],
)
def test_spec_errors_quote_the_yaml_path(edit, path):
    spec = yaml.safe_load(SPEC.read_text())
    edit(spec)
    with pytest.raises(dbn.errors.SpecError) as err:
        from_spec(spec, source="x.yaml")
    assert err.value.path == path
    assert str(err.value).startswith(f"x.yaml: {path}: ")


def test_grammar_becomes_tables_with_structural_zeros():
    spec = {
        "kind": "hhmm",
        "levels": [
            {
                "name": "task",
                "states": ["A", "B"],
                "grammar": {"starts": ["A"], "successors": {"A": ["B"], "B": ["A"]}},
            },
            {
                "name": "prim",
                "states": ["x", "y", "z"],
                "models": {
                    "A": {
                        "children": ["x", "y"],
                        "grammar": {
                            "starts": ["x"],
                            "successors": {"x": ["y"]},
                            "exits": ["y"],
                            "duration": 4,
                        },
                    },
                    "B": {"children": ["y", "z"], "grammar": {"duration": {"y": 2, "z": 5}}},
                },
            },
        ],
        "observations": {"o": {"type": "discrete", "states": ["u", "v"], "column": "o"}},
    }
    m = from_spec(spec)
    top, prim = m.structure.levels
    np.testing.assert_allclose(top.initial[0], [1, 0])
    np.testing.assert_allclose(top.trans[0], [[0, 1], [1, 0]])  # no self loops above the bottom
    # A: x stays 3/4 and leaves to y; y stays 3/4 and ends with 1/4 (A(y,y) = 1 given no end)
    np.testing.assert_allclose(prim.trans[0][:2, :2], [[0.75, 0.25], [0, 1]])
    np.testing.assert_allclose(prim.end[0][:2], [0, 0.25])
    assert prim.zero_end[0][0] and prim.zero_trans[0][1, 0] and prim.zero_initial[0][1]
    # B: every move allowed; y leaves with 1/2 split between z and the end
    np.testing.assert_allclose(prim.end[1][1:], [0.25, 0.1])
    np.testing.assert_allclose(prim.trans[1][1, 1:], [0.5 / 0.75, 0.25 / 0.75])
    cpd = m.to_dbn_spec()["nodes"]["prim"]["cpd"]
    fixed = np.array(cpd["fixed"])
    assert fixed.ndim == 2  # entry-level: structural zeros inside learnable rows


# ---------------------------------------------------------------------- compilation
def test_compiled_structure_follows_murphy_paskin(reference):
    nodes = reference.to_dbn_spec()["nodes"]
    assert nodes["Q1"]["previous"] == ["Q1", "F_Q2"] and nodes["Q1"]["parents"] == []
    assert nodes["Q2"]["previous"] == ["Q2", "F_Q2"] and nodes["Q2"]["parents"] == ["Q1"]
    assert nodes["F_Q2"]["parents"] == ["Q1", "Q2"] and "previous" not in nodes["F_Q2"]
    q1 = np.array(nodes["Q1"]["cpd"]["table"]).reshape(2, 2, 2)
    np.testing.assert_allclose(q1[:, 0], np.eye(2))  # F2 false: copy
    np.testing.assert_allclose(q1[:, 1], [[0.3, 0.7], [0.6, 0.4]])
    q2 = np.array(nodes["Q2"]["cpd"]["table"]).reshape(3, 2, 2, 3)
    tie = np.array(nodes["Q2"]["cpd"]["tie"]).reshape(3, 2, 2)
    # restart rows (F2 true) do not depend on the previous state: one group per parent
    assert len({int(tie[i, 1, 0]) for i in range(3)}) == 1
    assert tie[0, 1, 0] != tie[0, 1, 1]
    np.testing.assert_allclose(q2[:, 1, 1], [[0.1, 0.2, 0.7]] * 3)


def test_compiled_depth3_flags_and_ties():
    m = from_spec(random_spec(3, np.random.default_rng(0), finish=True))
    s = m.structure
    assert q_parents(s, 0) == (["L0", "F_L1", "F_L0"], [])
    assert q_parents(s, 1) == (["L1", "F_L2", "F_L1"], ["L0"])
    assert q_parents(s, 2) == (["L2", "F_L2"], ["L0", "L1"])
    assert f_parents(s, 1) == ["L0", "L1", "F_L2"]
    nodes = m.to_dbn_spec()["nodes"]
    f1 = np.array(nodes["F_L1"]["cpd"]["table"]).reshape(2, 2, 2, 2)
    np.testing.assert_allclose(f1[:, :, 0], np.broadcast_to([1.0, 0.0], (2, 2, 2)))
    q3 = np.array(nodes["L2"]["cpd"]["table"]).reshape(3, 2, 2, 2, 3)
    tie = np.array(nodes["L2"]["cpd"]["tie"]).reshape(3, 2, 2, 2)
    # the bottom's sub-model depends on its parent only: tied over the grandparent
    assert tie[1, 0, 0, 1] == tie[1, 0, 1, 1]
    np.testing.assert_allclose(q3[1, 0, 0, 1], q3[1, 0, 1, 1])


@pytest.mark.parametrize(
    "depth, top",
    [
        (2, {}),
        (2, {"finish": True}),
        (2, {"restart_after_child": True}),
        (3, {}),
        (3, {"finish": True}),
    ],
)
def test_flat_hmm_equals_brute_force(depth, top):
    rng = np.random.default_rng(depth * 10 + len(top))
    m = from_spec(random_spec(depth, rng, **top))
    T = 3 if depth == 2 else 2
    seq = random_sequence(m, T, rng)
    total, marg = brute_force(m, seq, T)
    flat = m.to_flat_hmm()
    ll, post, _ = forward_backward(flat.start, flat.transition, flat.log_emission(seq))
    assert ll == pytest.approx(total, abs=1e-10)
    for name in m.levels + m.finish_flags:
        card = len(m.states(name))
        np.testing.assert_allclose(flat.marginal(post, name, card), marg[name], atol=1e-10)
    folded = m.to_flat_hmm(finish_flags=False)
    ll2, post2, _ = forward_backward(folded.start, folded.transition, folded.log_emission(seq))
    assert ll2 == pytest.approx(total, abs=1e-10)
    for name in m.levels:
        np.testing.assert_allclose(
            folded.marginal(post2, name, len(m.states(name))), marg[name], atol=1e-10
        )
    np.testing.assert_allclose(flat.transition.sum(axis=1), 1.0, atol=1e-12)


# ---------------------------------------------------------------------- BNT via the flat HMM
def test_flat_hmm_matches_bnt(reference, bnt):
    _, out, seqs = bnt
    flat = reference.to_flat_hmm()
    assert flat.n_states == 12  # (Q1, Q2, F2)
    for seq, ref in zip(seqs, out["per_sequence"], strict=True):
        log_b = flat.log_emission(seq)
        ll, post, filt = forward_backward(flat.start, flat.transition, log_b)
        assert ll == pytest.approx(ref["loglik"], abs=1e-10)
        np.testing.assert_allclose(flat.marginal(post, "Q1", 2), ref["smoothed_Q1"], atol=1e-10)
        np.testing.assert_allclose(flat.marginal(post, "Q2", 3), ref["smoothed_Q2"], atol=1e-10)
        np.testing.assert_allclose(
            flat.marginal(post, "F_Q2", 2)[:, 1], ref["smoothed_F2"], atol=1e-10
        )
        np.testing.assert_allclose(flat.marginal(filt, "Q1", 2), ref["filtered_Q1"], atol=1e-10)
        np.testing.assert_allclose(flat.marginal(filt, "Q2", 3), ref["filtered_Q2"], atol=1e-10)
        np.testing.assert_allclose(
            flat.marginal(filt, "F_Q2", 2)[:, 1], ref["filtered_F2"], atol=1e-10
        )
        joint = np.zeros((len(post), 2, 3))
        for s, (q1, q2) in enumerate(flat.values[:, :2]):
            joint[:, q1, q2] += post[:, s]
        np.testing.assert_allclose(joint, ref["smoothed_Q1Q2"], atol=1e-10)
        path, log_joint = viterbi(flat.start, flat.transition, log_b)
        vals = flat.values[path]
        assert vals[:, 0].tolist() == ref["viterbi_Q1"]
        assert vals[:, 1].tolist() == ref["viterbi_Q2"]
        assert vals[:, 2].tolist() == ref["viterbi_F2"]
        assert log_joint == pytest.approx(ref["viterbi_log_joint"], abs=1e-10)
    assert sum(r["loglik"] for r in out["per_sequence"]) == pytest.approx(out["total_loglik"])


def _flat_family_counts(model, flat, seqs):
    """Exact expected family counts of every compiled CPD, from the flat chain's
    one- and two-slice posteriors: {node: (counts (P, card), initial counts or None)}."""
    nodes = model.to_dbn_spec()["nodes"]
    col = {n: i for i, n in enumerate(flat.variables)}
    card = {n: len(v["states"]) for n, v in nodes.items() if "states" in v}

    def rows(parents, prev_vals, cur_vals):
        r = 0
        for p in parents[0]:
            r = r * card[p] + prev_vals[..., col[p]]
        for p in parents[1]:
            r = r * card[p] + cur_vals[..., col[p]]
        return r

    counts = {
        n: np.zeros(
            (int(np.prod([card[p] for p in v.get("previous", []) + v["parents"]])), card[n])
        )
        for n, v in nodes.items()
    }
    initial = {
        n: np.zeros((int(np.prod([card[p] for p in v["parents"]])), card[n]))
        for n, v in nodes.items()
        if "initial" in v
    }
    V = flat.values
    total_ll = 0.0
    for seq in seqs:
        log_b = flat.log_emission(seq)
        ll, _, _ = forward_backward(flat.start, flat.transition, log_b)
        total_ll += ll
        gamma, xi = pairwise(flat.start, flat.transition, log_b)
        for n, node in nodes.items():
            if n in model.observations:
                r = rows(([], node["parents"]), None, V)
                np.add.at(
                    counts[n],
                    (r[None, :].repeat(len(gamma), 0), seq["O"][:, None].repeat(len(V), 1)),
                    gamma,
                )
            elif "previous" in node:
                r = rows((node["previous"], node["parents"]), V[:, None, :], V[None, :, :])
                r = r + np.zeros((len(V), len(V)), dtype=np.int64)
                np.add.at(counts[n], (r, np.broadcast_to(V[None, :, col[n]], r.shape)), xi.sum(0))
                r0 = rows(([], node["parents"]), None, V)
                np.add.at(initial[n], (r0, V[:, col[n]]), gamma[0])
            else:
                r = rows(([], node["parents"]), None, V)
                np.add.at(counts[n], (r, V[:, col[n]]), gamma.sum(0))
    return counts, initial, total_ll


def test_em_step_semantics_match_bnt_trace(reference, bnt):
    """EM with the compiled fixed/tied rows and the engine's TabularCPD M-step, the
    E-step done exactly on the flat chain: BNT's 5-iteration trace and parameters."""
    _, out, seqs = bnt
    model = reference
    trace = []
    for _ in range(5):
        spec = model.to_dbn_spec()
        flat = model.to_flat_hmm()
        counts, initial, ll = _flat_family_counts(model, flat, seqs)
        trace.append(ll)
        card = {n: len(v["states"]) for n, v in spec["nodes"].items()}
        tables, init_tables = {}, {}
        for n, node in spec["nodes"].items():
            parents = node.get("previous", []) + node["parents"]
            cpd = dbn.cpds.TabularCPD.from_dict(node["cpd"], n, parents, [card[p] for p in parents])
            tables[n] = cpd.maximize({"counts": counts[n]}).table
            if "initial" in node:
                c0 = dbn.cpds.TabularCPD.from_dict(
                    node["initial"], n, node["parents"], [card[p] for p in node["parents"]]
                )
                init_tables[n] = c0.maximize({"counts": initial[n]}).table
        from models.hhmm.compile import read_parameters

        read_parameters(model.structure, tables, init_tables)
        model.structure.observations[0].node["cpd"] = {"table": tables["O"].tolist()}
    np.testing.assert_allclose(trace, out["em_LL_trace"], atol=1e-8)
    final = sum(
        forward_backward(flat.start, flat.transition, flat.log_emission(s))[0]
        for s in seqs
        for flat in [model.to_flat_hmm()]
    )
    assert final == pytest.approx(out["em_final_loglik"], abs=1e-8)
    _check_learned(model, out["em_learned_params"])


def _check_learned(model: HHMM, ref: dict, atol: float = 1e-8) -> None:
    top, bottom = model.structure.levels
    np.testing.assert_allclose(top.initial[0], ref["pi1_t1"], atol=atol)
    np.testing.assert_allclose(top.trans[0], ref["A1"], atol=atol)
    np.testing.assert_allclose(bottom.initial, ref["pi2_t1"], atol=atol)
    np.testing.assert_allclose(bottom.restart, ref["pi2_restart"], atol=atol)
    np.testing.assert_allclose(bottom.trans, ref["A2"], atol=atol)
    np.testing.assert_allclose(bottom.end, ref["term2"], atol=atol)
    B = np.array(model.structure.observations[0].node["cpd"]["table"]).reshape(2, 3, 4)
    np.testing.assert_allclose(B, ref["B"], atol=atol)


def assert_same_spec(a, b, path="spec"):
    """Nested specs equal, numbers to 1e-12 (renormalised rows differ by round-off)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and sorted(a) == sorted(b), path
        for k in a:
            assert_same_spec(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list) and a and not isinstance(a[0], str):
        np.testing.assert_allclose(
            np.asarray(a, dtype=float), np.asarray(b, dtype=float), atol=1e-12, err_msg=path
        )
    else:
        assert a == b, path


def test_to_spec_round_trip(reference, tmp_path):
    spec = reference.to_spec()
    again = from_spec(copy.deepcopy(spec))
    assert_same_spec(again.to_dbn_spec(), reference.to_dbn_spec())
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(spec))
    assert_same_spec(from_spec(tmp_path / "s.yaml").to_dbn_spec(), reference.to_dbn_spec())
    for top in ({"finish": True}, {"restart_after_child": True}):
        m = from_spec(random_spec(3, np.random.default_rng(5), **top))
        assert_same_spec(from_spec(m.to_spec()).to_dbn_spec(), m.to_dbn_spec())


def test_save_and_load(reference, tmp_path):
    path = tmp_path / "m.npz"
    reference.save(path)
    back = HHMM.load(path)
    assert_same_spec(back.to_dbn_spec(), reference.to_dbn_spec())
    (tmp_path / "bad.npz").write_bytes(b"not a model")
    with pytest.raises(dbn.errors.ModelFileError):
        HHMM.load(tmp_path / "bad.npz")


def test_evidence_accepts_names_and_reports_bad_labels(reference):
    ev = reference.evidence({"O": ["o0", "o3", None], "Q1": ["k0", None, "k1"]})
    assert ev["O"].tolist() == [0, 3, -1] and ev["Q1"].tolist() == [0, -1, 1]
    with pytest.raises(dbn.errors.EvidenceError, match="level 'Q2' frame 1"):
        reference.evidence({"O": [0, 1], "Q2": ["j0", "jj"]})


# ---------------------------------------------------------------------- the engine
def test_registered_kind_loads_hhmm():
    model = dbn.load(SPEC)
    assert isinstance(model, HHMM)


def test_engine_matches_bnt(bnt):
    _, out, seqs = bnt
    model = dbn.load(SPEC)
    ll = model.log_probability(seqs)
    np.testing.assert_allclose(ll, [r["loglik"] for r in out["per_sequence"]], atol=1e-8)
    smoothed = model.predict_proba(seqs)
    filtered = model.filter(seqs)
    paths = model.viterbi(seqs)
    for s, f, p, ref in zip(smoothed, filtered, paths, out["per_sequence"], strict=True):
        np.testing.assert_allclose(s["Q1"], ref["smoothed_Q1"], atol=1e-8)
        np.testing.assert_allclose(s["Q2"], ref["smoothed_Q2"], atol=1e-8)
        np.testing.assert_allclose(s["F_Q2"][:, 1], ref["smoothed_F2"], atol=1e-8)
        np.testing.assert_allclose(f["Q1"], ref["filtered_Q1"], atol=1e-8)
        np.testing.assert_allclose(f["Q2"], ref["filtered_Q2"], atol=1e-8)
        np.testing.assert_allclose(f["F_Q2"][:, 1], ref["filtered_F2"], atol=1e-8)
        assert np.asarray(p["Q1"]).tolist() == ref["viterbi_Q1"]
        assert np.asarray(p["Q2"]).tolist() == ref["viterbi_Q2"]
        assert np.asarray(p["F_Q2"]).tolist() == ref["viterbi_F2"]


def test_engine_em_matches_bnt(bnt):
    _, out, seqs = bnt
    model = dbn.load(SPEC)
    model.fit(seqs, max_iter=5, tol=0.0)
    np.testing.assert_allclose(model.history_[:5], out["em_LL_trace"], atol=1e-6)
    assert float(np.sum(model.log_probability(seqs))) == pytest.approx(
        out["em_final_loglik"], abs=1e-6
    )
    _check_learned(model, out["em_learned_params"], atol=1e-6)
    # the learned spec reproduces the learned model
    again = from_spec(model.to_spec())
    np.testing.assert_allclose(again.log_probability(seqs), model.log_probability(seqs), atol=1e-9)


@pytest.mark.parametrize(
    "depth, obs, top",
    [
        (2, "discrete", {}),
        (2, "gaussian", {"finish": True}),
        (3, "discrete", {}),
        (3, "gaussian", {}),
        (3, "discrete", {"restart_after_child": True}),
    ],
)
def test_engine_equals_flat_hmm(depth, obs, top):
    rng = np.random.default_rng(100 + depth)
    model = from_spec(random_spec(depth, rng, obs, **top))
    seqs = [random_sequence(model, T, rng) for T in (1, 7, 30)]
    flat = model.to_flat_hmm()
    lls = model.log_probability(seqs)
    post = model.predict_proba(seqs)
    for seq, ll, p in zip(seqs, lls, post, strict=True):
        ref_ll, ref_post, _ = forward_backward(flat.start, flat.transition, flat.log_emission(seq))
        assert ll == pytest.approx(ref_ll, abs=1e-9)
        for name in model.levels + model.finish_flags:
            np.testing.assert_allclose(
                p[name], flat.marginal(ref_post, name, len(model.states(name))), atol=1e-9
            )


def test_emission_weight_reaches_the_engine_and_tempers_the_flat_chain():
    """``weight: w`` on an observation node multiplies its log-likelihood by w in
    inference: the engine equals forward-backward on w x the flat chain's emissions."""
    rng = np.random.default_rng(7)
    spec = random_spec(2, rng, "gaussian", finish=True)
    spec["observations"]["Y"]["weight"] = 0.3
    model = from_spec(spec)
    assert model.to_dbn_spec()["nodes"]["Y"]["weight"] == 0.3
    assert model.to_spec()["observations"]["Y"]["weight"] == 0.3
    seq = random_sequence(model, 25, rng)
    flat = model.to_flat_hmm()
    ll, post, _ = forward_backward(flat.start, flat.transition, 0.3 * flat.log_emission(seq))
    assert model.log_probability(seq) == pytest.approx(ll, abs=1e-9)
    np.testing.assert_allclose(
        model.predict_proba(seq)["L0"], flat.marginal(post, "L0", 2), atol=1e-9
    )


@pytest.mark.parametrize(
    "edit, path, message",
    [
        ({"weight": 0}, "observations.Y.weight", "expected a number > 0"),
        ({"weight": True}, "observations.Y.weight", "expected a number > 0"),
        ({"transform": "up"}, "observations.Y.transform", "takes 4 columns"),
        ({"transform": "exp"}, "observations.Y.transform", "expected one of"),
        ({"derive": ["raw", "jerk"]}, "observations.Y.derive", "distinct"),
        ({"origin": "end"}, "observations.Y.origin", "expected 'start'"),
    ],
)
def test_observation_option_errors_quote_the_yaml_path(edit, path, message):
    spec = random_spec(2, np.random.default_rng(8), "gaussian")
    spec["observations"]["Y"].update(edit)
    with pytest.raises(dbn.errors.SpecError, match=message) as err:
        from_spec(spec, source="x.yaml")
    assert err.value.path == path


def test_weight_on_a_discrete_observation_is_refused():
    spec = random_spec(2, np.random.default_rng(9))
    spec["observations"]["Y"]["weight"] = 0.5
    with pytest.raises(dbn.errors.SpecError, match="continuous") as err:
        from_spec(spec)
    assert err.value.path == "observations.Y.weight"


def test_derived_features_set_the_node_dimension():
    spec = random_spec(2, np.random.default_rng(10), "gaussian")
    ob = spec["observations"]["Y"]
    ob.update(columns=["a", "b", "c"], transform="planar", derive=["raw", "velocity", "speed"])
    ob.pop("cpd")
    model = from_spec(spec)
    assert model.to_dbn_spec()["nodes"]["Y"]["dim"] == 5
    rng = np.random.default_rng(11)
    ev = model.evidence({c: rng.normal(size=9) for c in "abc"})
    assert ev["Y"].shape == (9, 5)


def test_engine_semi_supervised_evidence_on_levels(reference, bnt):
    _, _, seqs = bnt
    seq = dict(seqs[1])
    labels = np.full(len(seq["O"]), -1)
    labels[3:8] = 1
    seq["Q2"] = labels
    flat = reference.to_flat_hmm()
    ll, post, _ = forward_backward(flat.start, flat.transition, flat.log_emission(seq))
    assert reference.log_probability(seq) == pytest.approx(ll, abs=1e-9)
    np.testing.assert_allclose(
        reference.predict_proba(seq)["Q1"], flat.marginal(post, "Q1", 2), atol=1e-9
    )


def test_sample_then_refit_recovers_parameters():
    """Sample 200 sequences x 60 frames of the BNT model, hide both levels in half the
    frames (the flags always), reset the end probabilities and the emission table, and
    refit.  Every (Q1, Q2) pair gets 1,200-2,800 frames; the complete-data standard
    error of an end probability near 0.05-0.4 is then 0.005-0.014 and of an emission
    entry about 0.01.  EM sees the flags only through the state changes and half the
    labels, which roughly doubles those errors: 0.05 on ends and 0.03 on emissions are
    about 3-4 such standard errors (measured errors: 0.036 and 0.015)."""
    truth = dbn.load(SPEC)
    data = truth.sample(200, 60, seed=1)
    rng = np.random.default_rng(2)
    train = []
    for s in data:
        hide = rng.random(len(s["O"])) < 0.5
        q1, q2 = np.asarray(s["Q1"]).copy(), np.asarray(s["Q2"]).copy()
        q1[hide], q2[hide] = -1, -1
        train.append({"O": s["O"], "Q1": q1, "Q2": q2})
    start = copy.deepcopy(truth.to_spec())
    for m in start["levels"][1]["models"].values():
        m["end"] = [0.2, 0.2, 0.2]
    start["observations"]["O"]["cpd"] = {"table": np.full((6, 4), 0.25).tolist()}
    model = from_spec(start).fit(train, max_iter=200, tol=1e-7, seed=0)
    got, want = model.structure.levels[1], truth.structure.levels[1]
    np.testing.assert_allclose(got.end, want.end, atol=0.05)
    B = np.array(model.structure.observations[0].node["cpd"]["table"])
    B0 = np.array(truth.structure.observations[0].node["cpd"]["table"])
    np.testing.assert_allclose(B, B0, atol=0.03)
    h = np.asarray(model.history_)
    assert np.all(np.diff(h) > -1e-8 * np.abs(h[1:]))


# ---------------------------------------------------------------------- 3 levels
def test_three_level_example_compiles_samples_and_learns():
    spec = yaml.safe_load((ROOT / "specs" / "three_level_example.yaml").read_text())
    rng = np.random.default_rng(7)
    spec["observations"]["hand"]["cpd"] = {
        "mean": rng.normal(0, 3, (7, 6)).tolist(),
        "cov": np.ones((7, 6)).tolist(),
    }
    truth = from_spec(spec)
    assert truth.finish_flags == ["F_primitive", "F_task", "F_activity"]
    data = truth.sample(20, 80, seed=3)
    assert set(data[0]) == {"activity", "task", "primitive", *truth.finish_flags, "hand"}
    seqs = [{"hand": s["hand"], "primitive": s["primitive"]} for s in data]
    flat = truth.to_flat_hmm()
    for seq, ll in zip(seqs[:3], truth.log_probability(seqs[:3]), strict=True):
        assert ll == pytest.approx(
            forward_backward(flat.start, flat.transition, flat.log_emission(seq))[0], abs=1e-9
        )
    model = from_spec(yaml.safe_load((ROOT / "specs" / "three_level_example.yaml").read_text()))
    model.fit(seqs, max_iter=15, seed=0)
    h = np.asarray(model.history_)
    assert np.all(np.diff(h) > -1e-8 * np.abs(h[1:]))
    # supervised primitives: the fitted emission means are the sample means per primitive
    prim = np.concatenate([s["primitive"] for s in data])
    hand = np.concatenate([s["hand"] for s in data])
    mean = np.array(model.structure.observations[0].node["cpd"]["mean"])
    for j in np.unique(prim):
        np.testing.assert_allclose(mean[j], hand[prim == j].mean(axis=0), atol=1e-6)


def test_with_cpds_gives_a_new_model_and_leaves_this_one_unchanged():
    """The compiled CPDs own the parameters: a replaced end CPD shows in the new
    model's structure and spec, read through the table layout, and the original keeps
    its own numbers and its inference."""
    m = from_spec(random_spec(2, np.random.default_rng(3)))
    seq = random_sequence(m, 4, np.random.default_rng(4))
    before = m.log_probability(seq)
    lv = m.structure.levels[1]
    end0 = lv.end.copy()
    flag = f"F_{lv.name}"
    cpd = m.dbn.cpds[flag]
    table = np.array(cpd.table, dtype=float)
    table[:, 1] = np.where(table[:, 1] > 0, 0.5, 0.0)  # every reachable end: 0.5
    table[:, 0] = 1.0 - table[:, 1]
    new = m.with_cpds({flag: dbn.cpds.TabularCPD(flag, table, cpd.parents, cpd.parent_cards)})
    got = new.structure.levels[1]
    for k in range(got.n_parents):
        np.testing.assert_allclose(got.end[k, got.children[k]], 0.5)
    np.testing.assert_allclose(m.structure.levels[1].end, end0)
    assert m.log_probability(seq) == before
    assert new.log_probability(seq) != pytest.approx(before)
    assert from_spec(new.to_spec()).log_probability(seq) == pytest.approx(
        new.log_probability(seq), abs=1e-10
    )
    with pytest.raises(dbn.errors.ParameterError, match="no node 'nope'"):
        m.with_cpds({"nope": cpd})
    with pytest.raises(dbn.errors.ParameterError, match="parent cardinalities"):
        m.with_cpds({lv.name: cpd})
