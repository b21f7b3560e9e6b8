"""A user's own hierarchy through the command line: its vocabulary comes from its spec.

A 2-level spec written here (chore over motion, with its own task-independent
``idle`` state and three observed columns; none of the paper's names), data generated
here with numpy (label columns named after the levels, only the observed columns,
2 % of the observed cells missing), then ``hhmm train``, ``evaluate``, ``infer`` and
``stream`` as subprocesses, as a user would run them.  The expected figures are
computed here from the generated truth and the commands' per-frame outputs, not read
from the code under test.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from test_cli import assert_bad_input, run  # hhmm as a subprocess; exit 2, one line

import dbn
from models.activity.recognizer import Recognizer

CHORES = {
    "kind": "hhmm",
    "name": "chores",
    "levels": [
        {
            "name": "chore",
            "states": ["idle", "water_plant", "wipe_table"],
            "independent": ["idle"],
            "prior": 1.0,
            "grammar": {
                "starts": ["idle"],
                "successors": {
                    "idle": ["water_plant", "wipe_table"],
                    "water_plant": ["idle"],
                    "wipe_table": ["idle"],
                },
            },
        },
        {
            "name": "motion",
            "states": ["rest", "reach", "grip", "tilt", "scrub", "let_go"],
            "prior": 1.0,
            "models": {
                "idle": {"children": ["rest"], "grammar": {"exits": ["rest"], "duration": 20}},
                "water_plant": {
                    "children": ["reach", "grip", "tilt", "let_go"],
                    "grammar": {
                        "starts": ["reach"],
                        "successors": {"reach": ["grip"], "grip": ["tilt"], "tilt": ["let_go"]},
                        "exits": ["let_go"],
                        "duration": 10,
                    },
                },
                "wipe_table": {
                    "children": ["reach", "grip", "scrub", "let_go"],
                    "grammar": {
                        "starts": ["reach"],
                        "successors": {"reach": ["grip"], "grip": ["scrub"], "scrub": ["let_go"]},
                        "exits": ["let_go"],
                        "duration": 10,
                    },
                },
            },
        },
    ],
    "observations": {
        "pose": {
            "type": "gaussian",
            "columns": ["a", "b", "c"],
            "covariance": "diag",
            "derive": "raw",
            "standardize": False,
            "prior": {"cov_prior_weight": 0.01},
        }
    },
}
#: the motions' means: every pair at least 4 standard deviations (sd 1) apart
MEANS = {
    "rest": (0, 0, 0),
    "reach": (4, 0, 0),
    "grip": (4, 4, 0),
    "tilt": (0, 4, 4),
    "scrub": (4, 0, 4),
    "let_go": (0, 4, 0),
}
PLANS = {
    "water_plant": ["reach", "grip", "tilt", "let_go"],
    "wipe_table": ["reach", "grip", "scrub", "let_go"],
}
MOTIONS = ["rest", "reach", "grip", "tilt", "scrub", "let_go"]


def chore_sequence(chore: str, rng) -> dict[str, list]:
    """Idle, the chore's motions, idle; the idle frames outnumber the chore's (so a
    sequence's chore is only right if idle is left out of it)."""
    segments = [("idle", "rest", int(rng.integers(24, 30)))]
    segments += [(chore, m, int(rng.integers(8, 12))) for m in PLANS[chore]]
    segments += [("idle", "rest", int(rng.integers(24, 30)))]
    chores = [c for c, _, n in segments for _ in range(n)]
    motions = [m for _, m, n in segments for _ in range(n)]
    x = np.array([MEANS[m] for m in motions], float) + rng.normal(0, 1.0, (len(motions), 3))
    x[rng.random(x.shape) < 0.02] = np.nan  # 2 % of the observed cells lost
    return {"a": x[:, 0], "b": x[:, 1], "c": x[:, 2], "chore": chores, "motion": motions}


def write_csv(path: Path, seq: dict[str, list]) -> None:
    """By hand (csv module), not through the library's writer."""
    names = list(seq)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for t in range(len(seq["chore"])):
            row = []
            for n in names:
                v = seq[n][t]
                row.append("" if isinstance(v, float) and np.isnan(v) else str(v))
            w.writerow(row)


def read_csv(path: Path) -> dict[str, list[str]]:
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return {h: [r[k] for r in rows[1:]] for k, h in enumerate(rows[0])}


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    root = tmp_path_factory.mktemp("chores")
    (root / "chores.yaml").write_text(yaml.safe_dump(CHORES, sort_keys=False))
    rng = np.random.default_rng(11)
    truth = {}
    for split, reps in (("train", 3), ("test", 2)):
        (root / split).mkdir()
        for chore in PLANS:
            for r in range(reps):
                seq = chore_sequence(chore, rng)
                name = f"{chore}_{r + 1:02d}"
                write_csv(root / split / f"{name}.csv", seq)
                if split == "test":
                    truth[name] = seq
    res = run(
        "train", "--spec", root / "chores.yaml", "--data", root / "train", "--out", root / "m.npz",
        "--max-iter", "5", "--quiet",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    return {"root": root, "truth": truth, "train": res}


def test_evaluate_reports_every_level_under_its_name(world):
    root, truth = world["root"], world["truth"]
    res = run(
        "evaluate",
        "--model",
        root / "m.npz",
        "--data",
        root / "test",
        "--report",
        root / "r",
        "--quiet",
    )
    assert res.returncode == 0, res.stderr
    summary = json.loads((root / "r" / "summary.json").read_text())
    assert set(summary["accuracy"]) == {"chore", "motion"}
    assert "task_accuracy" not in summary and "paper" not in summary
    assert summary["accuracy"]["chore"] > 0.9 and summary["accuracy"]["motion"] > 0.9
    # idle is no chore: it has no row in the chore matrix, every motion has one
    assert summary["labels"] == {"chore": ["water_plant", "wipe_table"], "motion": MOTIONS}
    # the sequence's chore leaves out idle, though idle labels most of its frames
    per = {s["name"]: s for s in summary["per_sequence"]}
    assert {n: per[n]["chore"] for n in truth} == {n: n.rsplit("_", 1)[0] for n in truth}
    assert summary["sequence_accuracy"] == 1.0
    # the data evaluated and the data the model was trained on
    assert Path(summary["data"]) == (root / "test").resolve()
    assert Path(summary["trained_on"]) == (root / "train").resolve()
    for level in ("chore", "motion"):
        assert (root / "r" / f"{level}_confusion.csv").is_file()
        assert f"{level} accuracy" in res.stdout
    report = (root / "r" / "report.md").read_text()
    assert "chore" in report and "Table IV" not in report
    # the summary's accuracies agree with the per-frame outputs of `hhmm infer`
    res = run("infer", "--model", root / "m.npz", "--data", root / "test", "--out", root / "i")
    assert res.returncode == 0, res.stderr
    right = {"chore": [0, 0], "motion": [0, 0]}
    for name, seq in truth.items():
        out = read_csv(root / "i" / f"{name}.csv")
        assert [c for c in out if not c.startswith("p_")] == [
            "frame", "time", "chore", "motion", "chore_viterbi", "motion_viterbi"
        ]  # fmt: skip
        assert {c for c in out if c.startswith("p_")} == {
            *(f"p_chore_{s}" for s in ("idle", "water_plant", "wipe_table")),
            *(f"p_motion_{m}" for m in MOTIONS),
        }
        for level in right:
            scored = [(t, p) for t, p in zip(seq[level], out[level], strict=True) if t != "idle"]
            right[level][0] += sum(t == p for t, p in scored)
            right[level][1] += len(scored)
    for level, (ok, n) in right.items():
        assert summary["accuracy"][level] == pytest.approx(ok / n), level
    sequences = read_csv(root / "i" / "sequences.csv")
    assert sequences["recognised_chore"] == [n.rsplit("_", 1)[0] for n in sequences["sequence"]]


def test_stream_prints_every_level(world):
    root = world["root"]
    res = run(
        "stream", "--model", root / "m.npz", root / "test" / "water_plant_01.csv", "--no-wait"
    )
    assert res.returncode == 0, res.stderr
    head = res.stdout.splitlines()[0].split()
    assert head == ["time", "chore", "motion", "truth"]
    assert "online chore accuracy" in res.stdout and "online motion accuracy" in res.stdout


def test_training_hides_the_top_level_by_default(world):
    model = dbn.load_model(world["root"] / "m.npz")
    assert model.metadata["trained_on"]["hidden"] == ["chore"]
    assert Recognizer(model).hide == ("chore",)
    assert Recognizer(model, hide="motion,chore").hide == ("motion", "chore")
    assert Recognizer(model, top="supervised").hide == ()
    with pytest.raises(dbn.errors.ParameterError, match="'room' is not a level"):
        Recognizer(model, hide=["room"])
    with pytest.raises(dbn.errors.ParameterError, match="contradicts"):
        Recognizer(model, top="supervised", hide="chore")


def test_hide_names_a_level(world):
    root = world["root"]
    res = run(
        "train", "--spec", root / "chores.yaml", "--data", root / "train",
        "--out", root / "h.npz", "--hide", "room",
    )  # fmt: skip
    assert_bad_input(res, "--hide", "'room' is not a level", "chore, motion")


def test_a_missing_observed_column_is_named(world, tmp_path):
    seq = chore_sequence("wipe_table", np.random.default_rng(3))
    del seq["b"]
    (tmp_path / "data").mkdir()
    write_csv(tmp_path / "data" / "wipe_table_09.csv", seq)
    res = run(
        "train", "--spec", world["root"] / "chores.yaml", "--data", tmp_path / "data",
        "--out", tmp_path / "m.npz",
    )  # fmt: skip
    assert_bad_input(res, "wipe_table_09.csv", "column 'b' is missing", "observation 'pose'")
    assert not (tmp_path / "m.npz").exists()


def test_an_unknown_label_is_named_with_the_specs_states(world, tmp_path):
    seq = chore_sequence("water_plant", np.random.default_rng(4))
    seq["motion"][5] = "jump"
    data = tmp_path / "data"
    data.mkdir()
    write_csv(data / "water_plant_09.csv", seq)
    res = run(
        "evaluate", "--model", world["root"] / "m.npz", "--data", data, "--report", tmp_path / "r"
    )
    assert_bad_input(
        res,
        "water_plant_09.csv",
        "column 'motion' frame 5",
        "'jump'",
        "rest reach grip tilt scrub let_go",
    )
    seq = chore_sequence("water_plant", np.random.default_rng(4))
    seq["chore"][0] = "sleep"
    write_csv(data / "water_plant_09.csv", seq)
    res = run(
        "train",
        "--spec",
        world["root"] / "chores.yaml",
        "--data",
        data,
        "--out",
        tmp_path / "m.npz",
    )
    assert_bad_input(res, "column 'chore' frame 0", "'sleep'", "idle water_plant wipe_table")


def test_independent_states_are_validated_with_their_yaml_path():
    spec = yaml.safe_load(yaml.safe_dump(CHORES))
    spec["levels"][0]["independent"] = ["idle", "sleep"]
    with pytest.raises(
        dbn.errors.SpecError, match=r"levels\[0\]\.independent\[1\]: unknown state 'sleep'"
    ):
        dbn.load(spec)
    spec["levels"][0]["independent"] = "rest"  # a state of another level
    with pytest.raises(dbn.errors.SpecError, match=r"levels\[0\]\.independent\[0\]"):
        dbn.load(spec)
