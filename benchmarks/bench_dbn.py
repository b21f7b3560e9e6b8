"""Engine speed, as ratios measured in one process (DESIGN.md "Performance targets").

1. Smoothing 40 sequences x 300 frames of a 190-state HMM with 26-D diagonal Gaussian
   emissions: the generic interface algorithm vs a hand-written batched numpy
   forward-backward (target <= 2x), and vs hmmlearn (target: faster).
2. The paper-scale HHMM (10 tasks x 19 primitives, GMM observations) through its
   factored Q/F nodes vs a flat forward-backward over the joint (Q1, Q2, F2) chain.
3. Online filtering frames per second on that HHMM (target >= 1,000 on one core).
4. One EM iteration as T and the number of sequences double (target: linear).

Run: ``python benchmarks/bench_dbn.py`` (medians of several repetitions).
"""

from __future__ import annotations

import os
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _hhmm_dbn import hhmm_dbn_spec  # noqa: E402

import dbn  # noqa: E402


def median_time(fn, repeat=5):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def numpy_forward_backward(log_b, start, trans, lengths):
    """Hand-written batched scaled forward-backward (the reference), log_b (T, B, K)."""
    T, B, K = log_b.shape
    peak = log_b.max(axis=2, keepdims=True)
    b = np.exp(log_b - peak)
    alpha = np.empty((T, B, K))
    c = np.empty((T, B))
    a = start[None] * b[0]
    c[0] = a.sum(1)
    alpha[0] = a / c[0][:, None]
    for t in range(1, T):
        a = (alpha[t - 1] @ trans) * b[t]
        c[t] = a.sum(1)
        alpha[t] = a / c[t][:, None]
    post = np.empty((T, B, K))
    beta = np.ones((B, K))
    post[T - 1] = alpha[T - 1]
    for t in range(T - 1, 0, -1):
        beta = ((b[t] * beta) @ trans.T) / c[t][:, None]
        post[t - 1] = alpha[t - 1] * beta
    ll = (np.log(c) + peak[..., 0]).sum(0)
    return post, ll


def bench_flat_hmm(B=40, T=300, K=190, D=26):
    rng = np.random.default_rng(0)
    start = rng.dirichlet(np.ones(K))
    trans = rng.dirichlet(np.ones(K), size=K)
    means = rng.normal(size=(K, D)) * 2
    var = 0.5 + rng.random((K, D))
    spec = {
        "kind": "dbn",
        "nodes": {
            "Q": {
                "type": "discrete",
                "states": [str(k) for k in range(K)],
                "previous": ["Q"],
                "initial": {"table": start.tolist()},
                "cpd": {"table": trans.tolist()},
            },
            "Y": {
                "type": "gaussian",
                "dim": D,
                "parents": ["Q"],
                "covariance": "diag",
                "cpd": {"mean": means.tolist(), "cov": var.tolist()},
            },
        },
    }
    model = dbn.load(spec)
    X = rng.normal(size=(B, T, D)) * 2
    seqs = [{"Y": X[b]} for b in range(B)]
    cpd = model.cpds["Y"]

    def reference():
        log_b = cpd.log_likelihood(X.transpose(1, 0, 2).reshape(-1, D)).reshape(T, B, K)
        return numpy_forward_backward(log_b, start, trans, None)

    post_ref, ll_ref = reference()
    post = model.predict_proba(seqs)
    err = max(np.abs(post[b]["Q"] - post_ref[:, b]).max() for b in range(B))
    t_engine = median_time(lambda: model.predict_proba(seqs), 3)
    t_numpy = median_time(reference, 3)
    print(f"[1] 190-state HMM, {B} x {T} frames, 26-D diag Gaussian: smoothing")
    print(
        f"    engine {t_engine * 1e3:8.1f} ms   numpy forward-backward {t_numpy * 1e3:8.1f} ms"
        f"   ratio {t_engine / t_numpy:5.2f}x (target <= 2x)   max |diff| {err:.1e}"
    )
    try:
        from hmmlearn import hmm
    except ImportError:
        print("    hmmlearn not installed: skipped")
        return
    ref = hmm.GaussianHMM(n_components=K, covariance_type="diag")
    ref.startprob_, ref.transmat_, ref.means_, ref.covars_ = start, trans, means, var
    flatX = X.reshape(-1, D)
    lengths = [T] * B
    t_hmmlearn = median_time(lambda: ref.predict_proba(flatX, lengths), 3)
    print(
        f"    hmmlearn {t_hmmlearn * 1e3:8.1f} ms   engine is {t_hmmlearn / t_engine:5.2f}x faster"
        " (target > 1x)"
    )


def flat_hhmm(model):
    """The (Q1, Q2, F2) joint chain of the HHMM spec: start (S,), transition (S, S)."""
    q1, q2, f2 = (model.cpds[n].table for n in ("Q1", "Q2", "F2"))
    K, J = model.variables["Q1"].card, model.variables["Q2"].card
    q1 = q1.reshape(K, 2, K)
    q2 = q2.reshape(J, 2, K, J)
    f2 = f2.reshape(K, J, 2)
    # trans[(k,i,f) -> (k',j,f')] = P(k'|k,f) P(j|i,f,k') P(f'|k',j)
    trans = np.einsum("afc,ifcj,cjg->aifcjg", q1, q2, f2).reshape(K * J * 2, K * J * 2)
    pi1 = model.initial_cpds["Q1"].table[0]
    pi2 = model.initial_cpds["Q2"].table
    start = np.einsum("a,aj,ajg->ajg", pi1, pi2, f2).reshape(-1)
    return start, trans


def bench_hhmm(B=40, T=300):
    model = dbn.load(hhmm_dbn_spec())
    seqs = [{"O": s["O"]} for s in model.sample(B, T, seed=1)]
    start, trans = flat_hhmm(model)
    cpd = model.cpds["O"]
    X = np.stack([s["O"] for s in seqs], 1)

    def flat():
        log_b = cpd.log_likelihood(X.reshape(-1, X.shape[2])).reshape(T, B, -1)
        log_b = np.repeat(np.tile(log_b, (1, 1, 10))[..., None], 2, axis=3).reshape(T, B, -1)
        # joint state (k, j, f): emission depends on j only
        return numpy_forward_backward(log_b, start, trans, None)

    post_ref, ll_ref = flat()
    ll = model.log_probability(seqs)
    t_engine = median_time(lambda: model.predict_proba(seqs), 3)
    t_flat = median_time(flat, 3)
    print(f"[2] HHMM 10 x 19 (+F2), GMM observations, {B} x {T} frames: smoothing")
    print(
        f"    factored interface algorithm {t_engine * 1e3:8.1f} ms   flat 380-state chain"
        f" {t_flat * 1e3:8.1f} ms   factored is {t_flat / t_engine:5.2f}x faster"
        f"   max |loglik diff| {np.abs(ll - ll_ref).max():.1e}"
    )
    online = model.online()
    frames = [{"O": f} for f in seqs[0]["O"]]
    for f in frames[:5]:
        online.step(f)

    def run():
        online.reset()
        for f in frames:
            online.step(f)

    t = median_time(run, 5)
    print(f"[3] online filtering on the HHMM: {len(frames) / t:8.0f} frames/s (target >= 1000)")


def bench_em_scaling():
    model = dbn.load(hhmm_dbn_spec(seed=2))
    base = model.sample(40, 300, seed=3)
    data = [{"O": s["O"]} for s in base]

    def em_iter(seqs):
        return lambda: model._e_step(seqs)

    print("[4] one EM iteration (E-step) as T and the number of sequences double")
    t0 = median_time(em_iter([{"O": s["O"][:150]} for s in data[:20]]), 3)
    rows = [("20 x 150", t0)]
    rows.append(("20 x 300", median_time(em_iter([{"O": s["O"]} for s in data[:20]]), 3)))
    rows.append(("40 x 150", median_time(em_iter([{"O": s["O"][:150]} for s in data]), 3)))
    rows.append(("40 x 300", median_time(em_iter(data), 3)))
    for name, t in rows:
        print(
            f"    {name} frames: {t * 1e3:8.1f} ms   ratio to 20 x 150: {t / t0:5.2f}"
            f" (linear: {int(name.split()[0]) * int(name.split()[2]) / 3000:.0f})"
        )


if __name__ == "__main__":
    bench_flat_hmm()
    bench_hhmm()
    bench_em_scaling()
