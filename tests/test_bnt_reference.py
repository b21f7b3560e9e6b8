"""BNT's HHMM reference case written as a generic ``kind: dbn`` spec.

The nodes Q1, Q2, F2 and O with plain tabular CPDs (fixed copy rows, restart rows tied
over the previous state) must reproduce Murphy's Bayes Net Toolbox to 1e-8:
log-likelihoods, smoothed and filtered marginals, Viterbi paths and their log joint,
and the 5-iteration EM trace with its learned parameters (see
``tests/data/bnt/README.md``, a copy of the reference kept in the
repository so that every clone runs it; a missing file fails).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import dbn

REF = Path(__file__).resolve().parent / "data" / "bnt"


def _load():
    inp = json.loads((REF / "disc_F1off_input.json").read_text())
    out = json.loads((REF / "disc_F1off_bnt.json").read_text())
    return inp, out


def bnt_as_dbn_spec(p: dict) -> dict:
    """Murphy & Paskin's HHMM-as-DBN (BNT's mk_hhmm) with engine-level tabular CPDs."""
    K, J = p["Q1"], p["Q2"]
    pi1, A1 = np.array(p["pi1"]), np.array(p["A1"])
    pi2, A2, term2 = np.array(p["pi2"]), np.array(p["A2"]), np.array(p["term2"])
    B = np.array(p["obs"]["B"])
    # Q1_t | Q1_{t-1}, F2_{t-1}: copy if the bottom level has not finished, else A1
    q1_rows, q1_fixed = [], []
    for i in range(K):
        for f in (0, 1):
            q1_rows.append(np.eye(K)[i] if f == 0 else A1[i])
            q1_fixed.append(f == 0)
    # Q2_t | Q2_{t-1}, F2_{t-1}, Q1_t: A2 within a sub-model, pi2 on restart (tied over i)
    q2_rows, q2_tie = [], []
    for i in range(J):
        for f in (0, 1):
            for k in range(K):
                q2_rows.append(A2[k, i] if f == 0 else pi2[k])
                q2_tie.append(1000 + k if f == 1 else i * K + k)
    states = lambda n: [str(s) for s in range(n)]  # noqa: E731
    return {
        "kind": "dbn",
        "nodes": {
            "Q1": {
                "type": "discrete",
                "states": states(K),
                "parents": [],
                "previous": ["Q1", "F2"],
                "initial": {"table": pi1.tolist()},
                "cpd": {"table": np.array(q1_rows).tolist(), "fixed": q1_fixed},
            },
            "Q2": {
                "type": "discrete",
                "states": states(J),
                "parents": ["Q1"],
                "previous": ["Q2", "F2"],
                "initial": {"table": pi2.tolist()},
                "cpd": {"table": np.array(q2_rows).tolist(), "tie": q2_tie},
            },
            "F2": {
                "type": "discrete",
                "states": ["false", "true"],
                "parents": ["Q1", "Q2"],
                "cpd": {"table": np.stack([1 - term2, term2], -1).reshape(K * J, 2).tolist()},
            },
            "O": {
                "type": "discrete",
                "states": states(B.shape[2]),
                "parents": ["Q1", "Q2"],
                "cpd": {"table": B.reshape(K * J, -1).tolist()},
            },
        },
    }


@pytest.fixture(scope="module")
def case():
    inp, out = _load()
    model = dbn.load(bnt_as_dbn_spec(inp["params"]))
    seqs = [{"O": np.array(s["obs"], dtype=int)} for s in inp["sequences"]]
    return model, seqs, out


def test_log_likelihoods(case):
    model, seqs, out = case
    ll = model.log_probability(seqs)
    ref = [s["loglik"] for s in out["per_sequence"]]
    np.testing.assert_allclose(ll, ref, atol=1e-8)


def test_smoothed_and_filtered_marginals(case):
    model, seqs, out = case
    smoothed = model.predict_proba(seqs)
    filtered = model.filter(seqs)
    for s, f, ref in zip(smoothed, filtered, out["per_sequence"], strict=True):
        np.testing.assert_allclose(s["Q1"], ref["smoothed_Q1"], atol=1e-8)
        np.testing.assert_allclose(s["Q2"], ref["smoothed_Q2"], atol=1e-8)
        np.testing.assert_allclose(s["F2"][:, 1], ref["smoothed_F2"], atol=1e-8)
        np.testing.assert_allclose(f["Q1"], ref["filtered_Q1"], atol=1e-8)
        np.testing.assert_allclose(f["Q2"], ref["filtered_Q2"], atol=1e-8)
        np.testing.assert_allclose(f["F2"][:, 1], ref["filtered_F2"], atol=1e-8)


def test_viterbi_paths(case):
    model, seqs, out = case
    paths, log_joint = model.viterbi(seqs, return_log_probability=True)
    for path, lj, ref in zip(paths, log_joint, out["per_sequence"], strict=True):
        assert lj == pytest.approx(ref["viterbi_log_joint"], abs=1e-8)
        assert path["Q1"].tolist() == ref["viterbi_Q1"]
        assert path["Q2"].tolist() == ref["viterbi_Q2"]
        assert path["F2"].tolist() == ref["viterbi_F2"]


def test_em_trace_and_learned_parameters():
    inp, out = _load()
    model = dbn.load(bnt_as_dbn_spec(inp["params"]))
    seqs = [{"O": np.array(s["obs"], dtype=int)} for s in inp["sequences"]]
    model.fit(seqs, max_iter=5, tol=0.0)
    np.testing.assert_allclose(model.history_[:5], out["em_LL_trace"], atol=1e-8)
    assert model.history_[5] == pytest.approx(out["em_final_loglik"], abs=1e-8)
    learned = out["em_learned_params"]
    K, J = inp["params"]["Q1"], inp["params"]["Q2"]
    np.testing.assert_allclose(model.initial_cpds["Q1"].table[0], learned["pi1_t1"], atol=1e-8)
    np.testing.assert_allclose(model.initial_cpds["Q2"].table, learned["pi2_t1"], atol=1e-8)
    q1 = model.cpds["Q1"].table.reshape(K, 2, K)
    np.testing.assert_allclose(q1[:, 1, :], learned["A1"], atol=1e-8)
    q2 = model.cpds["Q2"].table.reshape(J, 2, K, J)
    np.testing.assert_allclose(q2[:, 0].transpose(1, 0, 2), learned["A2"], atol=1e-8)
    np.testing.assert_allclose(q2[0, 1], learned["pi2_restart"], atol=1e-8)
    f2 = model.cpds["F2"].table.reshape(K, J, 2)
    np.testing.assert_allclose(f2[..., 1], learned["term2"], atol=1e-8)
    np.testing.assert_allclose(model.cpds["O"].table.reshape(K, J, -1), learned["B"], atol=1e-8)
