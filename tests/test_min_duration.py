"""Minimum durations of the bottom level (``min_frames`` / ``min_duration``): the
duration counter of the compiled DBN against a brute-force sum over every path of the
HHMM's generative process written out here (tasks, primitives, finish flags), and the
resolution of seconds into frames from the training data."""

import itertools
import warnings

import numpy as np
import pytest
from scipy.special import logsumexp
from scipy.stats import norm

import dbn
from models.hhmm.model import from_spec

MIN = {"x": 3, "y": 2}  # z: 1 (a plain geometric duration)


def _spec(**bottom):
    return {
        "kind": "hhmm",
        "levels": [
            {"name": "task", "states": ["A", "B"], "grammar": {"duration": 3}},
            {
                "name": "prim",
                "states": ["x", "y", "z"],
                **bottom,
                "models": {
                    "A": {
                        "children": ["x", "y"],
                        "grammar": {
                            "starts": ["x"],
                            "successors": {"x": ["y"]},
                            "exits": ["y"],
                            "duration": 2,
                        },
                    },
                    "B": {
                        "children": ["y", "z"],
                        "grammar": {
                            "starts": ["z", "y"],
                            "successors": {"z": ["y"]},
                            "exits": ["y"],
                            "duration": 2,
                        },
                    },
                },
            },
        ],
        "observations": {"o": {"type": "gaussian", "columns": ["v"], "depends_on": ["prim"]}},
    }


@pytest.fixture(scope="module")
def fitted():
    m = from_spec(_spec(min_frames=MIN))
    rng = np.random.default_rng(0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m.fit([{"v": rng.standard_normal(12)} for _ in range(3)], max_iter=2, seed=0)
    return m


def _brute_force(m, y):
    """log P(y) and P(prim_t = i | y) by summing over every (task, prim, F) path of the
    HHMM's generative process with explicit segment ages: a primitive i that has lasted
    fewer than n_i frames can neither move on nor end."""
    top, bot = m.structure.levels
    n = np.array([MIN.get(s, 1) for s in bot.states])
    c = m.dbn.cpds["o"].to_dict()
    mu, sd = np.ravel(c["mean"]), np.sqrt(np.ravel(c["cov"]))
    T, K, N = len(y), top.card, bot.card
    logs, prims = [], []
    for path in itertools.product(range(K), range(N), range(2), repeat=T):
        k, i, f = path[0::3], path[1::3], path[2::3]
        p = top.initial[0, k[0]] * bot.initial[k[0], i[0]]
        age = 1
        for t in range(T):
            if t > 0:
                if f[t - 1]:  # the primitive's sub-HMM ended: the task moves, then restarts
                    p *= top.trans[0, k[t - 1], k[t]] * bot.restart[k[t], i[t]]
                    age = 1
                elif k[t] != k[t - 1]:
                    p = 0.0
                elif age < n[i[t - 1]]:  # too young: it stays
                    p *= float(i[t] == i[t - 1])
                    age += 1
                else:
                    p *= bot.trans[k[t], i[t - 1], i[t]]
                    age = age + 1 if i[t] == i[t - 1] else 1
            e = bot.end[k[t], i[t]] if age >= n[i[t]] else 0.0
            p *= e if f[t] else 1.0 - e
            if p == 0.0:
                break
        if p > 0.0:
            logs.append(np.log(p) + norm.logpdf(y, mu[list(i)], sd[list(i)]).sum())
            prims.append(i)
    logs, prims = np.array(logs), np.array(prims)
    total = logsumexp(logs)
    w = np.exp(logs - total)
    post = np.stack([np.bincount(prims[:, t], weights=w, minlength=N) for t in range(T)])
    return total, post


def test_counter_equals_brute_force(fitted):
    y = np.array([0.3, -0.5, 0.9, 0.1, -1.2, 0.4])
    want_lp, want_post = _brute_force(fitted, y)
    got_lp = fitted.log_probability({"v": y})
    got_post = fitted.predict_proba({"v": y})["prim"]
    np.testing.assert_allclose(got_lp, want_lp, rtol=0, atol=1e-10)
    np.testing.assert_allclose(got_post, want_post, rtol=0, atol=1e-10)


def test_flat_hmm_keeps_the_counter(fitted):
    y = {"v": np.array([0.3, -0.5, 0.9, 0.1, -1.2, 0.4])}
    flat = fitted.to_flat_hmm(finish_flags=False)
    assert "D_prim" in flat.variables
    # a scaled forward pass over the flat chain (live.py's fixed-lag evaluation uses it)
    e = flat.log_emission(y)
    alpha = flat.start * np.exp(e[0])
    lp = np.log(alpha.sum())
    for t in range(1, len(e)):
        alpha = (alpha / alpha.sum()) @ flat.transition * np.exp(e[t])
        lp += np.log(alpha.sum())
    np.testing.assert_allclose(lp, fitted.log_probability(y), atol=1e-10)


def _runs(model, n=100, length=20):
    """(state, length) of every segment but each sample's last (it may be cut): a
    segment begins where the state changes or the level finished the frame before."""
    out = []
    for s in model.sample(n, length, seed=1):
        p, f = s["prim"], s["F_prim"]
        begins = np.concatenate([[True], (p[1:] != p[:-1]) | (f[:-1] == 1)])
        starts = np.flatnonzero(begins)
        out += list(zip(p[starts[:-1]], np.diff(starts), strict=True))
    return out


def test_samples_respect_the_minimum(fitted):
    need = [MIN.get(st, 1) for st in fitted.states("prim")]
    assert all(length >= need[state] for state, length in _runs(fitted))


def test_without_a_counter_short_segments_occur():
    """The check above can fail: the plain HHMM makes one-frame segments of x."""
    m = from_spec(_spec())
    rng = np.random.default_rng(0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m.fit([{"v": rng.standard_normal(12)} for _ in range(3)], max_iter=2, seed=0)
    assert min(length for state, length in _runs(m) if state == 0) < MIN["x"]


def test_min_duration_seconds_from_fps_and_labels():
    """0.1 s at 40 frames/s is 4 frames, cut to each state's shortest labelled run."""
    m = from_spec(_spec(min_duration=0.1))
    z = ["x"] * 5 + ["y"] * 2 + ["x"] * 6 + ["y"] * 5  # y ends the sequence: not counted
    seq = {"v": np.zeros(len(z)), "prim": z, "task": ["A"] * len(z), "fps": 40}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m.fit([seq], max_iter=1, seed=0)
    frames = dict(zip(m.states("prim"), m.structure.levels[1].min_frames.tolist(), strict=True))
    assert frames == {"x": 4, "y": 2, "z": 4}
    again = from_spec(m.to_spec())  # the resolved frames travel with the model
    assert again.structure.levels[1].min_frames.tolist() == list(frames.values())


@pytest.mark.parametrize(
    ("bottom", "where"),
    [
        ({"min_frames": {"w": 2}}, "levels[1].min_frames.w"),
        ({"min_frames": 0}, "levels[1].min_frames"),
        ({"min_duration": -1}, "levels[1].min_duration"),
    ],
)
def test_bad_minimum_is_named(bottom, where):
    with pytest.raises(dbn.errors.SpecError, match=where.replace("[", r"\[").replace("]", r"\]")):
        from_spec(_spec(**bottom))


def test_only_the_bottom_level():
    spec = _spec()
    spec["levels"][0]["min_frames"] = 2
    with pytest.raises(dbn.errors.SpecError, match="only the bottom level"):
        from_spec(spec)


@pytest.mark.parametrize("lag", [0, 2])
def test_online_beliefs_equal_brute_force_on_the_prefix(fitted, lag):
    """Filtered (lag 0) and fixed-lag beliefs about frame t, given frames 0..t + lag."""
    y = np.array([0.3, -0.5, 0.9, 0.1, -1.2, 0.4])
    on = fitted.online(lag=lag)
    got = [b["prim"] for b in (on.step({"v": v}) for v in y) if b is not None]
    got += [b["prim"] for b in on.flush()]
    want = [_brute_force(fitted, y[: min(t + lag, len(y) - 1) + 1])[1][t] for t in range(len(y))]
    np.testing.assert_allclose(np.array(got), np.array(want), rtol=0, atol=1e-10)
