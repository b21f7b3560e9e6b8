"""Sampling labelled datasets from any hhmm spec (models.hhmm.sampling, ``hhmm simulate --spec``).

Every expected value comes from the spec's numbers written in this file (closed forms of
the generative model), never from the compiled model the sampler uses.
"""

from __future__ import annotations

import copy
import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import yaml

import dbn
from models.hhmm.model import from_spec
from models.hhmm.sampling import sample_dataset, sequence_task

REPO = Path(__file__).resolve().parents[1]

# A 2-level spec of its own vocabulary: chore > motion, every kind of sampleable
# observation (full Gaussian, velocity, GMM, discrete) and a sequence attribute.
A1 = [[0.6, 0.4], [0.3, 0.7]]
SUB = {
    "water": {
        "children": ["reach", "grip", "tilt"],
        "start": [0.8, 0.2, 0.0],
        "transitions": [[0.7, 0.3, 0.0], [0.0, 0.6, 0.4], [0.1, 0.0, 0.9]],
        "end": [0.0, 0.0, 0.25],
    },
    "wipe": {
        "children": ["reach", "scrub"],
        "start": [1.0, 0.0],
        "transitions": [[0.8, 0.2], [0.0, 1.0]],
        "end": [0.0, 0.2],
    },
}
MOTION = ["reach", "grip", "tilt", "scrub"]
POS_MEAN = [[0.0, 0.0], [3.0, 1.0], [-2.0, 4.0], [5.0, -3.0]]
POS_COV = [
    [[1.0, 0.3], [0.3, 0.5]],
    [[0.4, -0.1], [-0.1, 0.9]],
    [[2.0, 0.0], [0.0, 0.2]],
    [[0.7, 0.5], [0.5, 1.1]],
]
VEL_MEAN = [[0.5], [-1.0], [2.0], [0.0]]
VEL_VAR = [[0.2], [0.5], [0.1], [0.3]]
GMM_W = [[0.3, 0.7], [0.5, 0.5], [0.9, 0.1], [0.2, 0.8]]
GMM_MEAN = [[[-2.0], [2.0]], [[0.0], [6.0]], [[1.0], [-1.0]], [[3.0], [4.0]]]
GMM_VAR = [[[0.5], [1.0]], [[1.0], [0.2]], [[0.3], [0.3]], [[2.0], [0.5]]]
TOOL = ["sponge", "can", "none"]
TOOL_P = [[0.1, 0.1, 0.8], [0.2, 0.7, 0.1], [0.05, 0.9, 0.05], [0.8, 0.1, 0.1]]
ROOM = {"water": [0.3, 0.7], "wipe": [0.9, 0.1]}


def _spec(top_transitions=A1) -> dict:
    """A fresh copy (tests edit it; the module's parameter lists stay as they are)."""
    return copy.deepcopy(_SPEC(top_transitions))


def _SPEC(top_transitions) -> dict:
    return {
        "kind": "hhmm",
        "name": "chores",
        "levels": [
            {
                "name": "chore",
                "states": ["water", "wipe"],
                "start": [0.5, 0.5],
                "transitions": top_transitions,
            },
            {"name": "motion", "states": MOTION, "models": SUB},
        ],
        "observations": {
            "pos": {
                "type": "gaussian",
                "columns": ["x", "y"],
                "cpd": {"mean": POS_MEAN, "cov": POS_COV},
            },
            "vel": {
                "type": "gaussian",
                "covariance": "diag",
                "columns": ["u"],
                "derive": "velocity",
                "lag": 2,
                "cpd": {"mean": VEL_MEAN, "cov": VEL_VAR},
            },
            "mix": {
                "type": "gmm",
                "components": 2,
                "covariance": "diag",
                "columns": ["g"],
                "cpd": {"weights": GMM_W, "mean": GMM_MEAN, "cov": GMM_VAR},
            },
            "tool": {
                "type": "discrete",
                "states": TOOL,
                "column": "tool",
                "cpd": {"table": TOOL_P},
            },
        },
        "sequence_observations": {
            "room": {"column": "room", "states": ["kitchen", "garden"], "table": ROOM}
        },
    }


def _stack(seqs, column):
    return np.concatenate([s.columns[column] for s in seqs])


@pytest.fixture(scope="module")
def chores():
    """400 x 60 frames per chore of the spec with chore switches."""
    return sample_dataset(from_spec(_spec()), reps=200, length=60, seed=11)


def _sub(chore: str):
    """(children, start, A, end) of a sub-model over the level's state indices."""
    m = SUB[chore]
    idx = [MOTION.index(c) for c in m["children"]]
    n = len(MOTION)
    start, end, A = np.zeros(n), np.zeros(n), np.zeros((n, n))
    start[idx] = m["start"]
    end[idx] = m["end"]
    A[np.ix_(idx, idx)] = m["transitions"]
    return idx, start, A, end


# ---------------------------------------------------------------------- grammar
def test_every_sampled_move_is_allowed_by_the_spec(chores):
    chores_ = ["water", "wipe"]
    for s in chores:
        c, m = s.columns["chore"], s.columns["motion"]
        _, start0, _, _ = _sub(c[0])
        assert start0[MOTION.index(m[0])] > 0
        for t in range(1, len(c)):
            k, k2 = chores_.index(c[t - 1]), chores_.index(c[t])
            i, j = MOTION.index(m[t - 1]), MOTION.index(m[t])
            _, start, A, end = _sub(c[t - 1])
            if k != k2:  # the chore's motion ended, the top moved, the new chore started
                _, start2, _, _ = _sub(c[t])
                assert end[i] > 0 and A1[k][k2] > 0 and start2[j] > 0, (s.name, t)
            else:  # a transition, or an end and a restart of the same chore
                assert A[i, j] > 0 or (end[i] > 0 and A1[k][k] > 0 and start[j] > 0), (s.name, t)


def test_reps_per_top_state_named_and_grouped_by_their_task(chores):
    names = [s.name for s in chores]
    assert names == [f"water_{r:03d}" for r in range(1, 201)] + [
        f"wipe_{r:03d}" for r in range(1, 201)
    ]
    for s in chores:
        counts = Counter(s.columns["chore"])
        top = max(sorted(counts), key=lambda k: counts[k])
        assert s.task == top == s.name.rsplit("_", 1)[0]
        assert set(s.columns) == {"chore", "motion", "x", "y", "u", "g", "tool", "room"}
        assert all(len(v) == 60 for v in s.columns.values())


# ---------------------------------------------------------------------- statistics
def test_motion_moves_match_the_spec_parameters():
    """With the top level fixed per sequence, P(motion_t = j | motion_{t-1} = i) within a
    chore is (1 - end_i) A(i, j) + end_i start(j) (the motion ends and restarts)."""
    seqs = sample_dataset(from_spec(_spec([[1.0, 0.0], [0.0, 1.0]])), 150, 80, seed=5)
    for chore in ("water", "wipe"):
        idx, start, A, end = _sub(chore)
        want = (1 - end)[:, None] * A + end[:, None] * start[None, :]
        counts = np.zeros((len(MOTION), len(MOTION)))
        for s in seqs:
            if s.task != chore:
                continue
            assert set(s.columns["chore"]) == {chore}
            m = np.array([MOTION.index(v) for v in s.columns["motion"]])
            np.add.at(counts, (m[:-1], m[1:]), 1)
        for i in idx:
            n = counts[i].sum()
            assert n > 500
            got = counts[i] / n
            tol = 5 * np.sqrt(want[i] * (1 - want[i]) / n) + 1e-12
            assert np.all(np.abs(got - want[i]) <= tol), (chore, MOTION[i], got, want[i])


def test_chore_switches_match_the_spec_parameters(chores):
    """P(chore changes to k' at t | motion_{t-1} = i in chore k) = end_k(i) A1(k, k').
    (The sequences are kept by their most frequent chore, which conditions the top
    level's path a little: the tolerance allows for it.)"""
    for k, chore in enumerate(("water", "wipe")):
        _, _, _, end = _sub(chore)
        i = int(np.argmax(end))
        switches = total = 0
        for s in chores:
            c, m = s.columns["chore"], s.columns["motion"]
            at = (c[:-1] == chore) & (m[:-1] == MOTION[i])
            total += at.sum()
            switches += (at & (c[1:] != chore)).sum()
        want = end[i] * A1[k][1 - k]
        assert total > 1000
        assert abs(switches / total - want) < 0.03, (chore, switches / total, want)


def test_observations_match_the_spec_parameters(chores):
    motion = _stack(chores, "motion")
    x = np.column_stack([_stack(chores, "x"), _stack(chores, "y")])
    g = _stack(chores, "g")
    tool = _stack(chores, "tool")
    for j, name in enumerate(MOTION):
        at = motion == name
        n = at.sum()
        assert n > 1000
        mean, cov = np.asarray(POS_MEAN[j]), np.asarray(POS_COV[j])
        se = np.sqrt(np.diag(cov) / n)
        np.testing.assert_array_less(np.abs(x[at].mean(axis=0) - mean), 5 * se)
        np.testing.assert_allclose(np.cov(x[at].T), cov, atol=5 * np.sqrt(2 / n) * cov.max())
        # a two-component mixture: mean sum w m, variance sum w (v + m^2) - mean^2
        w, mu, v = np.asarray(GMM_W[j]), np.ravel(GMM_MEAN[j]), np.ravel(GMM_VAR[j])
        m_mix = w @ mu
        v_mix = w @ (v + mu**2) - m_mix**2
        assert abs(g[at].mean() - m_mix) < 5 * np.sqrt(v_mix / n)
        assert abs(g[at].var() - v_mix) < 0.1 * v_mix
        freq = np.array([(tool[at] == t).mean() for t in TOOL])
        p = np.asarray(TOOL_P[j])
        np.testing.assert_array_less(np.abs(freq - p), 5 * np.sqrt(p * (1 - p) / n) + 1e-9)


def test_velocity_columns_are_positions_whose_differences_have_the_spec_moments(chores):
    """``derive: velocity, lag: 2``: the written column u is a position; its backward
    difference (u_t - u_{t-2}) / 2 per frame is the spec's Gaussian of the motion at t."""
    vel, motion = [], []
    for s in chores:
        u = s.columns["u"]
        vel.append((u[2:] - u[:-2]) / 2)
        motion.append(s.columns["motion"][2:])
    vel, motion = np.concatenate(vel), np.concatenate(motion)
    for j, name in enumerate(MOTION):
        at = motion == name
        n = at.sum()
        assert abs(vel[at].mean() - VEL_MEAN[j][0]) < 5 * np.sqrt(VEL_VAR[j][0] / n)
        assert abs(vel[at].var() - VEL_VAR[j][0]) < 5 * np.sqrt(2 / n) * VEL_VAR[j][0]


def test_sequence_attribute_is_constant_and_drawn_from_its_table(chores):
    for chore, p in ROOM.items():
        values = []
        for s in chores:
            if s.task == chore:
                assert len(set(s.columns["room"])) == 1
                values.append(s.columns["room"][0])
        n = len(values)
        got = values.count("kitchen") / n
        assert abs(got - p[0]) < 5 * np.sqrt(p[0] * (1 - p[0]) / n), (chore, got)


def test_missing_blanks_that_fraction_of_observation_cells_only():
    seqs = sample_dataset(from_spec(_spec()), 3, 50, seed=2, missing=0.1)
    for s in seqs:
        blank = sum(int(np.isnan(s.columns[c]).sum()) for c in ("x", "y", "u", "g"))
        blank += int((s.columns["tool"] == "").sum())
        assert blank == round(0.1 * 50 * 5)
        for c in ("chore", "motion", "room"):
            assert np.all(s.columns[c] != "")


# ---------------------------------------------------------------------- reproducibility
def _same(a, b) -> bool:
    return [s.name for s in a] == [s.name for s in b] and all(
        s.columns.keys() == t.columns.keys()
        and all(
            np.array_equal(s.columns[k], t.columns[k], equal_nan=s.columns[k].dtype.kind == "f")
            for k in s.columns
        )
        for s, t in zip(a, b, strict=True)
    )


def test_sampling_is_reproducible_by_seed():
    model = from_spec(_spec())
    a = sample_dataset(model, 3, 40, seed=9, missing=0.05)
    b = sample_dataset(from_spec(_spec()), 3, 40, seed=9, missing=0.05)
    c = sample_dataset(model, 3, 40, seed=10, missing=0.05)
    assert _same(a, b)
    assert not _same(a, c)


# ---------------------------------------------------------------------- independent states
def test_independent_top_states_get_no_files_and_do_not_make_the_task():
    """A level's ``independent`` states (the spec option, read from the parsed level)
    are never a sequence's task."""
    spec = _spec()
    spec["levels"][0]["states"] = ["water", "wipe", "idle"]
    spec["levels"][0]["start"] = [0.2, 0.2, 0.6]
    spec["levels"][0]["transitions"] = [[0.4, 0.3, 0.3], [0.3, 0.4, 0.3], [0.3, 0.3, 0.4]]
    spec["levels"][1]["models"]["idle"] = {
        "children": ["reach"],
        "start": [1.0],
        "transitions": [[1.0]],
        "end": [0.3],
    }
    spec["sequence_observations"]["room"]["table"]["idle"] = [0.5, 0.5]
    spec["levels"][0]["independent"] = ["idle"]
    model = from_spec(spec)
    seqs = sample_dataset(model, 4, 40, seed=3)
    assert sorted({s.task for s in seqs}) == ["water", "wipe"]
    for s in seqs:
        c = Counter(v for v in s.columns["chore"] if v != "idle")
        assert s.task == max(sorted(c), key=lambda k: c[k])
    assert sequence_task(np.array([2, 2, 2, 0]), 3, np.array([False, False, True])) == 0
    assert sequence_task(np.array([2, 2]), 3, np.array([False, False, True])) is None


# ---------------------------------------------------------------------- refusals
@pytest.mark.parametrize(
    "edit, path",
    [
        # raw beside velocity (no cpd either: the structural reason is the one given)
        (
            lambda s: (
                s["observations"]["vel"].update(derive="both", cpd=None)
                or s["observations"]["vel"].pop("cpd")
            ),
            "observations.vel.derive",
        ),
        (
            lambda s: (
                s["observations"]["pos"].update(
                    transform="planar", columns=["x", "y", "z"], cpd=None
                )
                or s["observations"]["pos"].pop("cpd")
            ),
            "observations.pos.transform",
        ),
        (lambda s: s["observations"]["pos"].update(origin="start"), "observations.pos.origin"),
        (
            lambda s: s["observations"]["pos"].update(relative_to=["u", "g"]),
            "observations.pos.relative_to",
        ),
        (lambda s: s["observations"]["pos"].pop("cpd"), "observations.pos.cpd"),
        (lambda s: s["observations"]["mix"].update(columns=["x"]), "observations.mix.columns"),
        (lambda s: s["observations"]["tool"].update(column="motion"), "observations.tool.columns"),
        (
            lambda s: s["sequence_observations"]["room"].pop("table"),
            "sequence_observations.room.table",
        ),
    ],
)
def test_what_cannot_be_sampled_is_refused_with_its_yaml_path(edit, path):
    spec = _spec()
    edit(spec)
    with pytest.raises(dbn.errors.SpecError) as info:
        sample_dataset(from_spec(spec), 1, 10, seed=0)
    assert info.value.path == path


def test_a_task_that_is_never_sampled_is_an_error_naming_it():
    spec = _spec([[1.0, 0.0], [0.0, 1.0]])
    spec["levels"][0]["start"] = [1.0, 0.0]  # wipe is never entered
    with pytest.raises(dbn.errors.ParameterError, match=r"'wipe' \(0 of 1\)"):
        sample_dataset(from_spec(spec), 1, 10, seed=0)


def test_standardised_velocity_with_a_scaler_is_unscaled():
    """A fitted scaler is undone: the written columns' velocities have the spec's mean
    times the scale plus the offset."""
    spec = _spec()
    spec["observations"]["vel"].update(standardize=True, scaler={"mean": [1.0], "scale": [2.0]})
    seqs = sample_dataset(from_spec(spec), 100, 40, seed=4)
    vel = np.concatenate([(s.columns["u"][2:] - s.columns["u"][:-2]) / 2 for s in seqs])
    motion = np.concatenate([s.columns["motion"][2:] for s in seqs])
    at = motion == "tilt"
    want = 2.0 * VEL_MEAN[2][0] + 1.0
    assert abs(vel[at].mean() - want) < 5 * 2.0 * np.sqrt(VEL_VAR[2][0] / at.sum())


# ---------------------------------------------------------------------- the 3-level spec
def test_three_level_sampling_spec_is_the_example_hierarchy_with_separated_means():
    example = yaml.safe_load((REPO / "specs" / "three_level_example.yaml").read_text())
    sampling = yaml.safe_load((REPO / "specs" / "three_level_sampling.yaml").read_text())
    assert sampling["levels"] == example["levels"]
    model = from_spec(sampling)
    cpd = sampling["observations"]["hand"]["cpd"]
    mean, sd = np.asarray(cpd["mean"], float), np.sqrt(np.asarray(cpd["cov"], float))
    assert mean.shape == (len(model.states("primitive")), 3)
    gaps = np.abs(mean[:, None, :] - mean[None, :, :]) / sd.max()
    far = np.sqrt((gaps**2).sum(axis=2)) + np.eye(len(mean)) * 100
    assert far.min() >= 3
    seqs = model.sample_dataset(2, 120, seed=0)
    assert {s.task for s in seqs} == {"breakfast", "tidy_up"}
    assert set(seqs[0].columns) == {"activity", "task", "primitive", "hand_x", "hand_y", "hand_z"}


# ---------------------------------------------------------------------- command line
def run(*args, cwd=None):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run(
        [sys.executable, "-m", "models.cli", *map(str, args)],
        capture_output=True,
        text=True,
        env=env,
        cwd=cwd,
        timeout=600,
    )


def _paper_column_spec(path: Path) -> Path:
    """A 2-level spec whose columns are DATA_FORMAT.md's (readable by any version of the
    dataset reader), with levels named task and primitive."""
    from tracking.scene import FEATURE_COLUMNS, OBJECT_CLASSES

    rng = np.random.default_rng(0)
    prims = ["GRMID", "LIFT", "PUTBK", "RELSE"]
    spec = {
        "kind": "hhmm",
        "levels": [
            {
                "name": "task",
                "states": ["POUR", "SHIFT"],
                "start": [0.5, 0.5],
                "transitions": [[1.0, 0.0], [0.0, 1.0]],
            },
            {
                "name": "primitive",
                "states": prims,
                "models": {
                    t: {
                        "children": prims,
                        "grammar": {
                            "starts": ["GRMID"],
                            "successors": {
                                "GRMID": ["LIFT"],
                                "LIFT": ["PUTBK"],
                                "PUTBK": ["RELSE"],
                                "RELSE": ["GRMID"],
                            },
                            "exits": ["RELSE"],
                            "duration": 5,
                        },
                    }
                    for t in ("POUR", "SHIFT")
                },
            },
        ],
        "observations": {
            "pose": {
                "type": "gaussian",
                "covariance": "diag",
                "columns": list(FEATURE_COLUMNS),
                "quaternion": False,
                "cpd": {
                    "mean": (4 * rng.normal(size=(4, len(FEATURE_COLUMNS)))).tolist(),
                    "cov": np.ones((4, len(FEATURE_COLUMNS))).tolist(),
                },
            },
            "object": {
                "type": "discrete",
                "states": list(OBJECT_CLASSES),
                "column": "object",
                "depends_on": ["task"],
                "cpd": {"table": [[0.5, 0.5, 0, 0, 0, 0], [0, 0, 0, 0, 0.5, 0.5]]},
            },
        },
    }
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


def test_simulate_spec_writes_a_dataset_the_reader_reads_and_is_reproducible(tmp_path):
    from tracking.io import read_dataset, read_metadata

    spec = _paper_column_spec(tmp_path / "paper_columns.yaml")
    args = ["simulate", "--spec", spec, "--reps", 2, "--length", 40, "--seed", 3, "--missing", 0.02]
    res = run(*args, "--out", tmp_path / "d")
    assert res.returncode == 0, res.stderr
    assert "wrote 4 sequences" in res.stdout
    names = sorted(p.name for p in (tmp_path / "d").iterdir())
    assert names == ["dataset.yaml", "pour_01.csv", "pour_02.csv", "shift_01.csv", "shift_02.csv"]
    meta = read_metadata(tmp_path / "d")
    assert meta["fps"] == 30 and meta["seed"] == 3
    seqs = read_dataset(tmp_path / "d")
    assert [len(s) for s in seqs] == [40] * 4
    assert all(s.primitive[0] == "GRMID" for s in seqs)
    # the same seed into another folder: the same bytes
    assert run(*args, "--out", tmp_path / "e").returncode == 0
    for n in names:
        assert (tmp_path / "d" / n).read_bytes() == (tmp_path / "e" / n).read_bytes()
    # an existing dataset is not replaced without --force, and is left as it was
    before = (tmp_path / "d" / "pour_01.csv").read_bytes()
    res = run(*args[:-2], "--seed", 4, "--out", tmp_path / "d")
    assert res.returncode == 2 and "--force" in res.stderr and "Traceback" not in res.stderr
    assert (tmp_path / "d" / "pour_01.csv").read_bytes() == before
    res = run(
        "simulate",
        "--spec",
        spec,
        "--reps",
        2,
        "--length",
        40,
        "--seed",
        4,
        "--force",
        "--out",
        tmp_path / "d",
    )
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "d" / "pour_01.csv").read_bytes() != before


@pytest.mark.parametrize(
    "args, message",
    [
        (["--spec", REPO / "specs" / "three_level_example.yaml"], "observations.hand.derive"),
        (["--spec", "activity"], "cannot be sampled"),
        (["--spec", REPO / "specs" / "three_level_sampling.yaml", "--render"], "--render"),
        (["--length", 10], "--length applies to --spec"),
        (["--spec", REPO / "specs" / "three_level_sampling.yaml", "--missing", 1], "fraction"),
    ],
)
def test_simulate_spec_refusals_exit_2_and_write_nothing(tmp_path, args, message):
    res = run("simulate", *args, "--out", tmp_path / "d")
    assert res.returncode == 2, res.stderr
    assert message in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "d").exists()
    assert [p.name for p in tmp_path.iterdir()] == []  # no staging folder left behind


def test_simulate_spec_refuses_an_output_holding_the_spec(tmp_path):
    spec = _paper_column_spec(tmp_path / "dataset.yaml")
    res = run("simulate", "--spec", spec, "--reps", 1, "--out", tmp_path, "--force")
    assert res.returncode == 2 and "input" in res.stderr
    assert yaml.safe_load(spec.read_text())["kind"] == "hhmm"


def test_draw_the_three_level_sampling_spec(tmp_path):
    pytest.importorskip("matplotlib")
    res = run(
        "draw", "--spec", REPO / "specs" / "three_level_sampling.yaml", "-o", tmp_path / "t.png"
    )
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "t.png").read_bytes()[:4] == b"\x89PNG"


def _simulate_then_train(tmp_path: Path, spec: Path, length: int) -> list[str]:
    """``hhmm simulate --spec`` (2 per task, 2 % missing) then ``hhmm train`` (3 EM
    iterations); returns the sequence files written."""
    res = run("simulate", "--spec", spec, "--reps", 2, "--length", length, "--missing", 0.02,
              "--out", tmp_path / "d")  # fmt: skip
    assert res.returncode == 0, res.stderr
    res = run("train", "--spec", spec, "--data", tmp_path / "d", "--out", tmp_path / "m.npz",
              "--max-iter", 3)  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert dbn.load_model(tmp_path / "m.npz").levels == from_spec(spec).levels
    return sorted(p.name for p in (tmp_path / "d").glob("*.csv"))


def test_paper_column_spec_simulate_then_train(tmp_path):
    spec = _paper_column_spec(tmp_path / "s.yaml")
    assert len(_simulate_then_train(tmp_path, spec, 40)) == 4
    # a trained model file samples too (its learned parameters)
    res = run("simulate", "--spec", tmp_path / "m.npz", "--reps", 1, "--length", 20,
              "--out", tmp_path / "again")  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert sorted(p.name for p in (tmp_path / "again").glob("*.csv")) == [
        "pour_01.csv",
        "shift_01.csv",
    ]


def test_three_level_sampling_simulate_then_train(tmp_path):
    names = _simulate_then_train(tmp_path, REPO / "specs" / "three_level_sampling.yaml", 80)
    assert names == ["breakfast_01.csv", "breakfast_02.csv", "tidy_up_01.csv", "tidy_up_02.csv"]
