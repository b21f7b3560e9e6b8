"""Engine speed, as ratios measured in one process (DESIGN.md "Performance targets").

1. Smoothing 40 sequences x 300 frames of a 190-state HMM with 26-D diagonal Gaussian
   emissions: the generic interface algorithm vs a hand-written batched numpy
   forward-backward (target <= 1.2), and vs hmmlearn (target: faster).
2. The paper-scale HHMM (10 tasks x 19 primitives, F2, 26-D diagonal GMM observations)
   vs a batched numpy forward-backward over the flattened **190-state** (Q1, Q2) chain
   a user would write (F2 summed into the transition): (a) dense random parameters
   (target <= 1.0), (b) the shipped grammar's structural zeros (specs/activity.yaml's
   hierarchy compiled by models.hhmm; target <= 0.3).  Posteriors checked against the
   flat chain.
3. Online filtering frames per second on the HHMM (target >= 1,000 on one core).
4. One EM iteration as T and the number of sequences double (target: linear).
5. One sequence of T = 100,000 frames, 2-state chain, 1-D Gaussian: smoothing vs a
   numpy scaled forward-backward looping over time (target <= 2).
6. The live path of the shipped recogniser (specs/activity.yaml trained by ``hhmm
   train`` on the simulator's 32 sequences): causal features and the online step per
   frame, as ``hhmm stream`` runs them, in frames per second (target >= 1,000), and
   the figure ``hhmm stream --no-wait`` itself prints.
7. ``hhmm train`` on those 32 sequences of ~7 s with the default EM iterations (target
   <= 15 s).

Every time is the median of repeated runs, as process time (the CPU this process used:
what counts on a shared machine) and wall time; ratios are engine / reference, the
engine and its reference run in turn (:func:`paired_times`) and the ratio the median of
the rounds' ratios.  The
run ends with a markdown table of the CPU ratios and rates (:data:`ROWS`), the table
README.md's "Measured figures" quotes.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/bench_dbn.py [flat] [hhmm] [long] [em]
[live]`` (``live`` runs 6 and 7: it simulates and trains, about a minute).
"""

from __future__ import annotations

import os
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from _hhmm_dbn import hhmm_dbn_spec  # noqa: E402

import dbn  # noqa: E402
from dbn.interface import encode_batch  # noqa: E402

#: the rows of the table the benchmark prints last (README.md's "Measured figures"
#: carries the same labels, checked by tests/test_bench_table.py without running this)
ROWS = {
    "1": "[1] smoothing 40 x 300 frames, 190-state HMM, 26-D diag Gaussians: engine / "
    "hand-written batched numpy forward-backward",
    "1h": "[1] the same / hmmlearn's `GaussianHMM.predict_proba`",
    "2a": "[2a] paper-scale HHMM (10 x 19, F2, 26-D diag GMM), dense random parameters, "
    "40 x 300: engine (Q1, Q2 posteriors, log P) / flat 190-state numpy forward-backward",
    "2b": "[2b] the same with the shipped grammar's structural zeros",
    "3": "[3] online filtering on the HHMM",
    "4": "[4] one E-step, 20 x 150 : 20 x 300 : 40 x 150 : 40 x 300 frames",
    "5": "[5] one sequence, T = 100,000, 2-state chain: engine / numpy scaled "
    "forward-backward looping over time",
    "6": "[6] live recognition, the shipped recogniser: features + online step",
    "6s": "[6] `hhmm stream --no-wait` prints",
    "7": "[7] `hhmm train`, 32 simulated sequences, default EM iterations",
}
TARGETS = {
    "1": "<= 1.2x",
    "1h": "< 1",
    "2a": "<= 1.0x",
    "2b": "<= 0.3x",
    "3": ">= 1,000 frames/s",
    "4": "linear (1 : 2 : 2 : 4)",
    "5": "<= 2x",
    "6": ">= 1,000 frames/s",
    "6s": ">= 1,000 frames/s",
    "7": "<= 15 s",
}
#: what each part measured, {row key: text}, printed as a markdown table at the end
MEASURED: dict[str, str] = {}


def table() -> str:
    """The markdown table of the rows measured in this run (README's format)."""
    lines = ["| what | measured | target |", "|---|---|---|"]
    for key, label in ROWS.items():
        if key in MEASURED:
            lines.append(f"| {label} | {MEASURED[key]} | {TARGETS[key]} |")
    return "\n".join(lines)


def median_time(fn, repeat=5):
    """Medians of (process time, wall time) over ``repeat`` runs, in seconds (process
    time, the CPU this process used, is what counts on a shared machine)."""
    cpu, wall = [], []
    for _ in range(repeat):
        c, w = time.process_time(), time.perf_counter()
        fn()
        cpu.append(time.process_time() - c)
        wall.append(time.perf_counter() - w)
    return statistics.median(cpu), statistics.median(wall)


def paired_times(fns, repeat=5):
    """Interleaved timing of ``fns`` (the reference first): each round runs every one
    once, in order.  Returns the (process, wall) medians of each, and the medians of
    each one's per-round ratios to the reference's (a change of load between rounds,
    on a shared machine, cancels in the ratio)."""
    cpu, wall = [[] for _ in fns], [[] for _ in fns]
    for _ in range(repeat):
        for k, fn in enumerate(fns):
            c, w = time.process_time(), time.perf_counter()
            fn()
            cpu[k].append(time.process_time() - c)
            wall[k].append(time.perf_counter() - w)
    times = [(statistics.median(c), statistics.median(w)) for c, w in zip(cpu, wall, strict=True)]
    ratios = [
        (
            statistics.median(a / b for a, b in zip(cpu[k], cpu[0], strict=True)),
            statistics.median(a / b for a, b in zip(wall[k], wall[0], strict=True)),
        )
        for k in range(len(fns))
    ]
    return times, ratios


def _fmt(t) -> str:
    return f"cpu {t[0] * 1e3:8.1f} ms  wall {t[1] * 1e3:8.1f} ms"


def _ratio(t, ref=None) -> str:
    """t / ref, or (with ``ref`` None) ``t`` a (cpu, wall) pair of ratios itself."""
    if ref is not None:
        t = (t[0] / ref[0], t[1] / ref[1])
    return f"cpu {t[0]:5.2f}  wall {t[1]:5.2f}"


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
    (t_numpy, t_engine), (_, r_engine) = paired_times(
        [reference, lambda: model.predict_proba(seqs)], 5
    )
    print(f"[1] 190-state HMM, {B} x {T} frames, 26-D diag Gaussian: smoothing")
    print(f"    numpy batched forward-backward {_fmt(t_numpy)}")
    print(
        f"    engine predict_proba           {_fmt(t_engine)}   ratio {_ratio(r_engine)}"
        f" (target <= 1.2)   max |diff| {err:.1e}"
    )
    MEASURED["1"] = f"{r_engine[0]:.2f}x"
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
        f"    hmmlearn predict_proba         {_fmt(t_hmmlearn)}   engine / hmmlearn"
        f" {_ratio(t_engine, t_hmmlearn)} (target < 1)"
    )
    MEASURED["1h"] = f"{t_engine[0] / t_hmmlearn[0]:.2f}x"


def flat_hhmm_190(model, q1="Q1", q2="Q2", f2="F2"):
    """The (Q1, Q2) chain a user would write, F2 summed into the transition:
    start (K J,), transition (K J, K J) with
    trans[(k, i) -> (k', j)] = sum_f P(f | k, i) P(k' | k, f) P(j | i, f, k')."""
    K, J = model.variables[q1].card, model.variables[q2].card
    a1 = model.cpds[q1].table.reshape(K, 2, K)
    a2 = model.cpds[q2].table.reshape(J, 2, K, J)
    fe = model.cpds[f2].table.reshape(K, J, 2)
    trans = np.einsum("kif,kfc,ifcj->kicj", fe, a1, a2).reshape(K * J, K * J)
    start = (model.initial_cpds[q1].table[0][:, None] * model.initial_cpds[q2].table).reshape(-1)
    return start, trans


def grammar_hhmm_spec(dim=26, components=2, seed=0):
    """The shipped recogniser's hierarchy (specs/activity.yaml: 10 tasks x 19
    primitives, its grammar's structural zeros fixed) compiled by models.hhmm, with the
    observation layer replaced by one 26-D diagonal GMM on the primitive."""
    import yaml

    from models.hhmm.model import from_spec

    root = os.path.join(os.path.dirname(__file__), "..")
    with open(os.path.join(root, "specs", "activity.yaml")) as fh:
        spec = yaml.safe_load(fh)
    nodes = from_spec(spec).to_dbn_spec()["nodes"]
    hidden = {k: v for k, v in nodes.items() if v["type"] == "discrete"}
    J = len(hidden["primitive"]["states"])
    rng = np.random.default_rng(seed)
    hidden["O"] = {
        "type": "gmm",
        "dim": dim,
        "components": components,
        "covariance": "diag",
        "parents": ["primitive"],
        "cpd": {
            "weights": rng.dirichlet(np.ones(components), size=J).tolist(),
            "mean": (rng.normal(size=(J, components, dim)) * 1.5).tolist(),
            "cov": (0.5 + rng.random((J, components, dim))).tolist(),
        },
    }
    return {"kind": "dbn", "nodes": hidden}


def _hhmm_case(name, spec, names, B, T, path=None):
    q1, q2, f2 = names
    model = dbn.load(spec)
    if path is not None:
        model.inference_path = path
    seqs = [{"O": s["O"]} for s in model.sample(B, T, seed=1)]
    start, trans = flat_hhmm_190(model, q1, q2, f2)
    K = model.variables[q1].card
    cpd = model.cpds["O"]
    X = np.stack([s["O"] for s in seqs], 1)

    def flat():
        log_b = cpd.log_likelihood(X.reshape(-1, X.shape[2])).reshape(T, B, -1)
        return numpy_forward_backward(np.tile(log_b, (1, 1, K)), start, trans, None)

    engine = model.engine
    batch = encode_batch(model, seqs)

    def same_outputs():  # what the flat chain gives: the Q1 and Q2 posteriors, log P(y)
        return engine.smooth(batch, beliefs=(q1, q2))

    post_ref, ll_ref = flat()
    res = same_outputs()
    ref = post_ref.reshape(T, B, K, -1)
    err = max(
        np.abs(res.smoothed[q1] - ref.sum(3)[:, batch.order]).max(),
        np.abs(res.smoothed[q2] - ref.sum(2)[:, batch.order]).max(),
        np.abs(res.log_lik - ll_ref[batch.order]).max() / T,
    )
    (t_flat, t_same, t_all), (_, r_same, r_all) = paired_times(
        [flat, same_outputs, lambda: model.predict_proba(seqs)]
    )
    how = "chain" if engine.chain is not None else "trees"
    print(f"[2{name}] HHMM 10 x 19 (+F2), {B} x {T} frames, 26-D diag GMM: smoothing ({how})")
    print(f"    {engine.describe() if hasattr(engine, 'describe') else ''}".rstrip())
    print(f"    flat 190-state numpy forward-backward {_fmt(t_flat)}")
    print(f"    engine, Q1 Q2 posteriors + log P(y)   {_fmt(t_same)}   ratio {_ratio(r_same)}")
    print(f"    engine predict_proba (+ F2)           {_fmt(t_all)}   ratio {_ratio(r_all)}")
    print(f"    max |diff| against the flat chain {err:.1e}")
    states = f", {engine.chain.n_J} reachable joint states" if engine.chain is not None else ""
    MEASURED["2" + name] = f"{r_same[0]:.2f}x ({how}{states})"
    return model, seqs


def bench_hhmm(B=40, T=300):
    model, seqs = _hhmm_case("a", hhmm_dbn_spec(), ("Q1", "Q2", "F2"), B, T)
    print("    target: engine / flat <= 1.0 (dense random parameters)")
    _hhmm_case("b", grammar_hhmm_spec(), ("task", "primitive", "F_primitive"), B, T)
    print("    target: engine / flat <= 0.3 (the shipped grammar's structural zeros)")
    online = model.online()
    frames = [{"O": f} for f in seqs[0]["O"]]
    for f in frames[:5]:
        online.step(f)

    def run():
        online.reset()
        for f in frames:
            online.step(f)

    t = median_time(run)
    print(
        f"[3] online filtering on the HHMM: cpu {len(frames) / t[0]:8.0f} frames/s"
        f"  wall {len(frames) / t[1]:8.0f} frames/s (target >= 1000)"
    )
    MEASURED["3"] = f"{len(frames) / t[0]:,.0f} frames/s"


def numpy_loop_forward_backward(b, start, trans):
    """Scaled forward-backward of one sequence, looping over time with vector
    operations per step: b (T, K) likelihoods, the reference of [5]."""
    T, K = b.shape
    alpha = np.empty((T, K))
    c = np.empty(T)
    a = start * b[0]
    c[0] = a.sum()
    alpha[0] = a / c[0]
    for t in range(1, T):
        a = (alpha[t - 1] @ trans) * b[t]
        c[t] = a.sum()
        alpha[t] = a / c[t]
    beta = np.ones(K)
    post = np.empty((T, K))
    post[-1] = alpha[-1]
    for t in range(T - 1, 0, -1):
        beta = (trans @ (b[t] * beta)) / c[t]
        post[t - 1] = alpha[t - 1] * beta
    return post, np.log(c).sum()


def bench_long_chain(T=100_000):
    trans = np.array([[0.95, 0.05], [0.1, 0.9]])
    start = np.array([0.5, 0.5])
    spec = {
        "kind": "dbn",
        "nodes": {
            "Q": {
                "type": "discrete",
                "states": ["a", "b"],
                "previous": ["Q"],
                "initial": {"table": start.tolist()},
                "cpd": {"table": trans.tolist()},
            },
            "Y": {
                "type": "gaussian",
                "dim": 1,
                "parents": ["Q"],
                "cpd": {"mean": [[0.0], [1.5]], "cov": [[[1.0]], [[1.0]]]},
            },
        },
    }
    model = dbn.load(spec)
    y = model.sample(1, T, seed=2)[0]["Y"]
    cpd = model.cpds["Y"]

    def reference():
        ll = cpd.log_likelihood(y)
        peak = ll.max(axis=1, keepdims=True)
        return numpy_loop_forward_backward(np.exp(ll - peak), start, trans)

    post_ref, _ = reference()
    post = model.predict_proba({"Y": y})["Q"]
    err = np.abs(post - post_ref).max()
    (t_ref, t_engine), (_, r_engine) = paired_times(
        [reference, lambda: model.predict_proba({"Y": y})], 3
    )
    print(f"[5] one sequence, T = {T:,}, 2-state chain with a 1-D Gaussian: smoothing")
    print(f"    numpy scaled forward-backward looping over time {_fmt(t_ref)}")
    print(
        f"    engine predict_proba {_fmt(t_engine)}   ratio {_ratio(r_engine)}"
        f" (target <= 2)   max |diff| {err:.1e}"
    )
    MEASURED["5"] = f"{r_engine[0]:.2f}x"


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
            f"    {name} frames: {_fmt(t)}   cpu ratio to 20 x 150: {t[0] / t0[0]:5.2f}"
            f" (linear: {int(name.split()[0]) * int(name.split()[2]) / 3000:.0f})"
        )
    MEASURED["4"] = "1 : " + " : ".join(f"{t[0] / t0[0]:.2f}" for _, t in rows[1:])


def _hhmm_cli(*args: str) -> tuple[str, float, float]:
    """Run ``hhmm ARGS`` in a child process: (stdout, its CPU seconds, wall seconds)."""
    import resource
    import subprocess

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    w = time.perf_counter()
    out = subprocess.run(
        [sys.executable, "-m", "models.cli", *args],
        check=True,
        capture_output=True,
        text=True,
        cwd=os.path.join(os.path.dirname(__file__), ".."),
    ).stdout
    wall = time.perf_counter() - w
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return out, cpu, wall


def bench_live_and_training():
    import glob
    import re
    import tempfile

    from models.hhmm.model import HHMM
    from tracking.stream import replay

    with tempfile.TemporaryDirectory() as tmp:
        data, model_path = os.path.join(tmp, "data"), os.path.join(tmp, "model.npz")
        _hhmm_cli("simulate", "--out", data, "--reps", "4", "-q")
        files = sorted(glob.glob(os.path.join(data, "*.csv")))
        out, cpu, wall = _hhmm_cli("train", "--data", data, "--out", model_path, "-q")
        print(f"[7] hhmm train, {len(files)} simulated sequences, default EM iterations")
        print(f"    cpu {cpu:6.1f} s  wall {wall:6.1f} s (target <= 15 s)   {out.strip()}")
        MEASURED["7"] = f"{cpu:.1f} s (CPU)"
        model = HHMM.load(model_path)
        tests = files[3::4]  # the last repetition of every task
        streams = []
        for f in tests:
            frames = [fr for _, fr in replay(f, realtime=False)]
            for fr in frames:
                for lv in model.levels:
                    fr.pop(lv, None)  # the truth, not evidence (as hhmm stream does)
            streams.append(frames)
        n = sum(len(s) for s in streams)

        def run():
            for frames in streams:
                online = model.online()
                for fr in frames:
                    online.step(fr)

        t = median_time(run)
        kind = type(getattr(model.online()._filter, "_stepper", None)).__name__
        print(f"[6] live recognition, the shipped recogniser, {len(tests)} files, {n} frames")
        print(
            f"    features + online step ({kind}): cpu {n / t[0]:6.0f} frames/s"
            f"  wall {n / t[1]:6.0f} frames/s (target >= 1000)"
        )
        MEASURED["6"] = f"{n / t[0]:,.0f} frames/s"
        shown = []
        for f in tests:
            text, _, _ = _hhmm_cli("stream", "--model", model_path, f, "--no-wait")
            shown.append(float(re.search(r"recognition (\d+) frames/s", text).group(1)))
        print(
            f"    hhmm stream --no-wait prints (wall, median of {len(tests)} files): "
            f"{statistics.median(shown):6.0f} frames/s"
        )
        MEASURED["6s"] = f"{statistics.median(shown):,.0f} frames/s (wall)"


if __name__ == "__main__":
    which = set(sys.argv[1:]) or {"flat", "hhmm", "long", "em"}
    if "flat" in which:
        bench_flat_hmm()
    if "hhmm" in which:
        bench_hhmm()
    if "long" in which:
        bench_long_chain()
    if "em" in which:
        bench_em_scaling()
    if "live" in which:
        bench_live_and_training()
    print()
    print(table())
