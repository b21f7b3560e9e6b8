"""The cross-world protocol (models.activity.worlds_protocol): the split, the world
sets' guard and record, and a tiny run whose figures are recomputed from its
per-frame predictions."""

from __future__ import annotations

import hashlib
import json
import random
import re

import numpy as np
import pytest

from models.activity import worlds_protocol as wp
from tracking.scene import TASKS
from tracking.worlds import draw_world

# world 3 runs at 15 fps: the fewest frames, so the tiny run stays short
TINY_WORLD = 3


def _task_rep(name: str) -> tuple[str, int]:
    m = re.fullmatch(r"([a-z]+)_(\d+)", name)
    assert m, name
    return m.group(1).upper(), int(m.group(2))


def test_split_is_by_repetition_per_task_whatever_the_order():
    seqs, _ = wp.simulate_world(TINY_WORLD, reps=8)
    random.Random(1).shuffle(seqs)  # the split reads names, not positions
    train, test = wp.split_by_repetition_number(seqs, 4)
    for part, reps in ((train, {1, 2, 3, 4}), (test, {5, 6, 7, 8})):
        by_task: dict[str, set[int]] = {}
        for s in part:
            task, rep = _task_rep(s["name"])
            # the name's task is the sequence's labelled task
            assert {t for t in s["task"] if t} == {task}
            by_task.setdefault(task, set()).add(rep)
        assert by_task == {t: reps for t in TASKS}
    assert len(train) == len(test) == 8 * 4


def test_a_name_without_repetition_is_refused():
    with pytest.raises(wp.ProtocolError, match="'pour'"):
        wp.split_by_repetition_number([{"name": "pour"}], 4)


def test_parse_worlds():
    assert wp.parse_worlds("1-3,7,2") == [1, 2, 3, 7]
    assert wp.parse_worlds("") == []
    with pytest.raises(wp.ProtocolError, match="--dev.*'x'"):
        wp.parse_worlds("1,x", "--dev")
    with pytest.raises(wp.ProtocolError, match="'5-2'"):
        wp.parse_worlds("5-2")


@pytest.mark.parametrize(
    "dev, report, message",
    [
        ("1-5", "5-8", "worlds 5 are both development"),
        ("1-5", "2,4,9", "worlds 2, 4 are both development"),
        ("1", "0", "world 0"),
        ("", "", "no worlds"),
    ],
)
def test_bad_world_sets_are_refused_before_any_work(dev, report, message, capsys, monkeypatch):
    def boom(*a, **k):
        raise AssertionError("evaluated a world despite bad world sets")

    monkeypatch.setattr(wp, "evaluate_world", boom)
    assert wp.main(["--dev", dev, "--report", report]) == 2
    err = capsys.readouterr().err
    assert message in err
    assert "Traceback" not in err


def _stub(world, spec, reps, max_iter, seed):
    """What evaluate_world returns, without training (figures made up per world)."""
    params = draw_world(world).to_dict()
    x = 0.5 + world / 1000
    return {
        "world": world,
        "params": params,
        "params_id": wp.world_digest(params),
        "fps": params["fps"],
        "train": ["pour_01"],
        "test": ["pour_05"],
        "seconds": {"simulate": 0, "hhmm_fit": 0, "hhmm_test": 0, "gmm": 0, "hmm": 0, "total": 0},
        "em_iterations": max_iter,
        "hhmm": {"task": x, "primitive": x - 0.1, "sequence": x},
        "gmm": {"task": float("nan"), "primitive": x - 0.2, "sequence": float("nan")},
        "hmm": {"task": x - 0.3, "primitive": float("nan"), "sequence": x},
    }


def test_json_records_the_world_sets_and_parameters(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(wp, "evaluate_world", _stub)
    out = tmp_path / "results.json"
    assert wp.main(["--dev", "1-2", "--report", "11,13", "--out", str(out)]) == 0
    rec = json.loads(out.read_text())
    assert rec["dev_worlds"] == [1, 2]
    assert rec["report_worlds"] == [11, 13]
    assert rec["train_repetitions"] == [1, 2, 3, 4]
    assert rec["test_repetitions"] == [5, 6, 7, 8]
    for w in (1, 2, 11, 13):
        text = json.dumps(draw_world(w).to_dict(), sort_keys=True, separators=(",", ":"))
        assert rec["world_params_ids"][str(w)] == hashlib.sha256(text.encode()).hexdigest()[:16]
    # mean and worst over the report worlds only: 0.511 and 0.513 for the HHMM's task
    rep = rec["report_summary"]
    assert rep["worlds"] == [11, 13]
    assert rep["hhmm"]["task"]["mean"] == pytest.approx(0.512)
    assert rep["hhmm"]["task"]["worst"] == pytest.approx(0.511)
    assert rep["hhmm"]["task"]["worst_world"] == 11
    assert rec["development_summary"]["gmm"]["primitive"]["mean"] == pytest.approx(0.3015)
    printed = capsys.readouterr().out
    assert "development worlds: 1, 2" in printed
    assert "report worlds: 11, 13" in printed


def test_top_chooses_whether_the_task_labels_reach_em(tmp_path, monkeypatch, capsys):
    """By default the HHMM trains on both levels' labels (the worlds' data carry them);
    ``--top unsupervised`` hides the task level as the paper does, and the JSON says
    which was used."""
    seen = []

    def spy(world, *a, top=wp.TOP):
        seen.append(top)
        return _stub(world, *a)

    monkeypatch.setattr(wp, "evaluate_world", spy)
    out = tmp_path / "r.json"
    assert wp.main(["--dev", "1", "--out", str(out)]) == 0
    assert seen == ["supervised"] and json.loads(out.read_text())["top"] == "supervised"
    assert "task and primitive labels given in training" in capsys.readouterr().out
    assert wp.main(["--dev", "1", "--top", "unsupervised", "--out", str(out)]) == 0
    assert seen[-1] == "unsupervised" and json.loads(out.read_text())["top"] == "unsupervised"
    assert "task level hidden in training" in capsys.readouterr().out


def test_a_failed_world_is_named_and_left_out_of_the_summary(monkeypatch, capsys):
    def half(world, *a):
        r = _stub(world, *a)
        if world == 2:
            r = {k: r[k] for k in ("world", "params", "params_id", "fps", "train", "test")}
            r.update(error="ZeroProbabilityError: node x", seconds={"total": 0})
        return r

    monkeypatch.setattr(wp, "evaluate_world", half)
    assert wp.main(["--dev", "1-2"]) == 0
    out = capsys.readouterr().out
    assert "FAILED: ZeroProbabilityError: node x" in out
    assert "mean and worst over 1 of 2 worlds (failed to train: 2)" in out


def test_tiny_run_figures_match_its_per_frame_predictions():
    """One world, 2 repetitions per task to train and 2 to test, 2 EM iterations;
    the accuracies are recomputed from the predictions as DATA_FORMAT.md defines them
    (task: labelled frames whose truth is a task, not APPRH / RETRT; primitive: every
    labelled frame)."""
    r = wp.evaluate_world(TINY_WORLD, reps=4, max_iter=2, keep=True)
    assert "error" not in r, r.get("error")
    assert sorted(_task_rep(n)[1] for n in r["train"]) == [1] * 8 + [2] * 8
    assert sorted(_task_rep(n)[1] for n in r["test"]) == [3] * 8 + [4] * 8
    assert r["em_iterations"] == 2
    task_hits = task_n = prim_hits = prim_n = 0
    for seq, pred in zip(r["test_sequences"], r["predictions"], strict=True):
        truth_p = np.array([p or "" for p in seq["primitive"]])
        task = _task_rep(seq["name"])[0]
        labelled = truth_p != ""
        scored = labelled & ~np.isin(truth_p, ["APPRH", "RETRT"])
        pred_t = np.array([t or "" for t in pred["task"]])
        pred_p = np.array([p or "" for p in pred["primitive"]])
        assert len(pred_t) == len(truth_p)
        task_hits += int((pred_t[scored] == task).sum())
        task_n += int(scored.sum())
        prim_hits += int((pred_p[labelled] == truth_p[labelled]).sum())
        prim_n += int(labelled.sum())
    assert r["hhmm"]["task"] == pytest.approx(task_hits / task_n, abs=1e-12)
    assert r["hhmm"]["primitive"] == pytest.approx(prim_hits / prim_n, abs=1e-12)
    assert r["frames"]["test"] == sum(len(s["primitive"]) for s in r["test_sequences"])
    # the baselines ran on the same split and give figures in [0, 1]
    assert 0 <= r["gmm"]["primitive"] <= 1 and 0 <= r["hmm"]["task"] <= 1
    assert np.isnan(r["gmm"]["task"]) and np.isnan(r["hmm"]["primitive"])


def test_an_unexpected_error_in_one_world_keeps_the_others(monkeypatch, capsys):
    def bug(world, *a):
        if world == 1:
            raise KeyError("oops")
        return _stub(world, *a)

    monkeypatch.setattr(wp, "evaluate_world", bug)
    assert wp.main(["--dev", "1-2"]) == 0
    out = capsys.readouterr().out
    assert "FAILED: internal error, KeyError: 'oops'" in out
    assert "over 1 of 2 worlds (failed to train: 1)" in out


def test_in_memory_world_is_the_dataset_simulate_writes(tmp_path):
    """simulate_world gives the sequences `hhmm simulate --world W` writes (read back
    from NPZ, so without CSV rounding), with the world's fps."""
    from tracking.io import read_dataset
    from tracking.worlds import simulate_world_dataset

    seqs, params = wp.simulate_world(TINY_WORLD, reps=2)
    simulate_world_dataset(tmp_path, TINY_WORLD, reps=2, format="npz")
    written = {s.name: s for s in read_dataset(tmp_path)}
    assert sorted(written) == sorted(s["name"] for s in seqs)
    assert params == draw_world(TINY_WORLD).to_dict()
    for s in seqs:
        w = written[s["name"]]
        assert s["fps"] == w.fps == params["fps"]
        for col, values in w.features.items():
            np.testing.assert_array_equal(s[col], values, err_msg=f"{s['name']} {col}")
        for col, values in w.labels.items():
            assert s[col] == list(values), (s["name"], col)
