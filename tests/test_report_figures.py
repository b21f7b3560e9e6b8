"""Tests of models.activity.figures: the report's EM curve, grammar, durations and
feature traces, and the report folder's ``--no-timelines``.

References: the grammar matrices are checked against the flat HMM the model
compiles to (``to_flat_hmm``, its own code path) and against the spec's numbers;
segment durations against hand-counted runs; the feature ranking against a planted
signal.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import dbn
from models.activity import figures

pytest.importorskip("matplotlib")

ROOT = Path(__file__).resolve().parent.parent
BNT = ROOT / "specs" / "hhmm_bnt_reference.yaml"
GLITCH = ROOT / "tests" / "data" / "glitch"


def test_sub_hmm_matrices_equal_the_flat_hmm_s_transitions():
    """Row 1 + i of sub-HMM k is (1 - e_i) A_k(i, .) then e_i.  In the flat chain over
    (Q1, Q2), P((k, i) -> (k, j)) = (1 - e_i) A_k(i, j) + e_i A1(k, k) pi_k(j) and the
    mass leaving k is e_i (1 - A1(k, k)): both read back from the flat transition."""
    model = dbn.load(BNT)
    flat = model.to_flat_hmm(finish_flags=False, prune=False)
    index = {s: n for n, s in enumerate(flat.states)}
    A1 = np.array([[0.3, 0.7], [0.6, 0.4]])  # the spec's top-level transitions
    level = model.structure.levels[1]
    for k, parent in enumerate(("k0", "k1")):
        g = figures.grammar_matrix(level, k)
        kids = g["children"]
        assert sorted(kids) == ["j0", "j1", "j2"] and g["has_end"]
        m = g["matrix"]
        np.testing.assert_allclose(m.sum(axis=1), 1.0, atol=1e-12)
        for r, i in enumerate(kids, start=1):
            row = flat.transition[index[(parent, i)]]
            out = sum(row[index[(p, j)]] for p in ("k0", "k1") if p != parent for j in kids)
            end = out / (1 - A1[k, k])
            assert m[r, -1] == pytest.approx(end, abs=1e-12)
            for c, j in enumerate(kids):
                stay = row[index[(parent, j)]] - end * A1[k, k] * m[0, c]
                assert m[r, c] == pytest.approx(stay, abs=1e-12)
        # the start row: the flat chain's slice-1 prior over this parent's children
        first = np.array([flat.start[index[(parent, j)]] for j in kids])
        np.testing.assert_allclose(m[0, :-1], first / first.sum(), atol=1e-12)
        assert m[0, -1] == 0.0 and g["fixed"][0, -1]  # a sub-HMM cannot end before starting


def test_top_level_matrix_is_the_spec_s_start_and_transitions():
    model = dbn.load(BNT)
    g = figures.grammar_matrix(model.structure.levels[0], 0, top=True)
    assert g["children"] == ["k0", "k1"] and not g["has_end"]
    np.testing.assert_allclose(g["matrix"], [[0.6, 0.4], [0.3, 0.7], [0.6, 0.4]], atol=1e-12)


def test_children_are_ordered_along_the_grammar_and_its_zeros_are_fixed():
    model = dbn.load(ROOT / "specs" / "activity.yaml")
    s = model.structure
    k = s.levels[0].states.index("POUR")
    g = figures.grammar_matrix(s.levels[1], k)
    # the spec: starts GRHDL, GRMID, GRBOT; then LIFT, TILT, UNTLT, PUTBK, RELSE
    assert g["children"][3:] == ["LIFT", "TILT", "UNTLT", "PUTBK", "RELSE"]
    assert set(g["children"][:3]) == {"GRHDL", "GRMID", "GRBOT"}
    lift = 1 + g["children"].index("LIFT")
    allowed = ~g["fixed"][lift]
    cols = [*g["children"], "end"]
    assert [c for c, a in zip(cols, allowed, strict=True) if a] == ["LIFT", "TILT"]
    assert np.all(g["matrix"][g["fixed"]] == 0)


def test_segment_durations_are_the_runs_without_unlabelled_frames():
    labels = ["a", "a", None, None, "a", "b", "b", "b", None, "c"]
    assert figures.segment_durations(labels) == [("a", 2), ("a", 1), ("b", 3), ("c", 1)]
    assert figures.segment_durations([]) == []
    assert figures.segment_durations([None, None]) == []


def test_duration_numbers_count_segments_per_level(tmp_path):
    truths = [{"L": ["x"] * 30 + ["y"] * 60}, {"L": ["y"] * 15}]
    recog = [{"L": ["x"] * 30 + ["y"] * 30 + ["x"] * 30}, {"L": ["y"] * 15}]
    out = figures.plot_durations(tmp_path / "d.png", ["L"], truths, recog, [30.0, 15.0])
    assert out["L"]["true"] == {"segments": 3, "median_s": 1.0}  # 1 s, 2 s, 1 s
    assert out["L"]["recognised"] == {"segments": 4, "median_s": 1.0}
    assert (tmp_path / "d.png").stat().st_size > 0


def _two_feature_model():
    spec = {
        "kind": "hhmm",
        "levels": [
            {"name": "top", "states": ["u"]},
            {"name": "low", "states": ["x", "y"], "models": {"u": {"children": ["x", "y"]}}},
        ],
        "observations": {
            name: {
                "type": "gaussian",
                "columns": [name],
                "depends_on": ["low"],
                "standardize": True,
            }
            for name in ("noise", "signal")
        },
    }
    return dbn.load(spec)


def test_feature_traces_rank_a_planted_signal_first_and_are_z_scores():
    rng = np.random.default_rng(0)
    model = _two_feature_model()
    seqs, truths = [], []
    for _ in range(3):
        low = ["x"] * 40 + ["y"] * 40
        signal = np.where(np.array(low) == "x", 0.0, 3.0) + rng.normal(0, 0.5, 80)
        seqs.append({"signal": signal, "noise": rng.normal(0, 1, 80)})
        truths.append({"top": ["u"] * 80, "low": low})
    model.features.fit(seqs)
    traces = figures.feature_traces(model, seqs, truths, "low", k=2)
    assert [list(t) for t in traces] == [["signal", "noise"]] * 3
    for name in ("signal", "noise"):
        z = np.concatenate([t[name] for t in traces])
        assert z.mean() == pytest.approx(0, abs=1e-12) and z.std() == pytest.approx(1, abs=1e-12)
    assert figures.feature_traces(model, seqs, truths, "low", k=1)[0].keys() == {"signal"}


def test_em_curve_marks_a_decrease(tmp_path):
    """The picture is written for an increasing history and for one that decreases
    (a defect EM must not show, drawn in red rather than hidden)."""
    figures.plot_em_curve(tmp_path / "up.png", [-100.0, -60.0, -55.0, -54.9])
    figures.plot_em_curve(tmp_path / "down.png", [-100.0, -60.0, -61.0])
    assert (tmp_path / "up.png").stat().st_size and (tmp_path / "down.png").stat().st_size


def _hhmm(*args, cwd):
    return subprocess.run(
        [sys.executable, "-m", "models.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=cwd,
    )


def test_evaluate_writes_the_new_pictures(tmp_path):
    """The stored demo model (written before the history was kept: no EM curve) on one
    sequence: grammar, durations and the timeline are written, and report.md links
    only what exists."""
    data = tmp_path / "data"
    data.mkdir()
    (data / "pour_03.csv").write_bytes((GLITCH / "pour_03_glitch.csv").read_bytes())
    model = GLITCH / "demo_model.npz"
    res = _hhmm("evaluate", "--model", model, "--data", data, "--report", "r", "-q", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    report = tmp_path / "r"
    for f in ("grammar_task.png", "grammar_primitive.png", "durations.png"):
        assert (report / f).is_file(), f
    assert not (report / "em_curve.png").exists()
    summary = json.loads((report / "summary.json").read_text())
    assert "em_history" not in summary
    assert set(summary["durations"]) == {"task", "primitive"}
    assert (report / "timelines" / "pour_03.png").is_file()
    md = (report / "report.md").read_text()
    assert "grammar_primitive.png" in md and "em_curve.png" not in md


def test_a_saved_history_gives_the_em_curve_and_timelines_can_be_skipped(tmp_path):
    model = dbn.load_model(GLITCH / "demo_model.npz")
    model.history_ = [-900.0, -500.0, -480.0]
    model.save(tmp_path / "m.npz")
    data = tmp_path / "data"
    data.mkdir()
    (data / "pour_03.csv").write_bytes((GLITCH / "pour_03_glitch.csv").read_bytes())
    res = _hhmm(
        "evaluate", "--model", "m.npz", "--data", data, "--report", "r", "-q", "--no-timelines",
        cwd=tmp_path,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "r" / "em_curve.png").is_file()
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["em_history"] == [-900.0, -500.0, -480.0]
    md = (tmp_path / "r" / "report.md").read_text()
    assert "EM ran 2 iterations" in md
    # --no-timelines: no folder, none listed, none linked
    assert not (tmp_path / "r" / "timelines").exists()
    assert summary["timelines"] == []
    assert "timelines/" not in md


# ---------------------------------------------------------------------- the DBN drawing


def test_the_paper_s_dbn_drawing_is_readable(tmp_path, monkeypatch):
    """specs/activity.yaml: its 14 observation nodes in two boxes per slice (by their
    parents), at most 2,000 px wide, no text under 8 pt (12 px at 110 dpi), and the
    levels captioned with their names, d = 1 for the top, and the paper's numbers."""
    from matplotlib.figure import Figure
    from matplotlib.text import Text

    from models.draw import draw_file, layout_model

    model = dbn.load(ROOT / "specs" / "activity.yaml")
    layout = layout_model(model)
    boxes = {k: v for k, v in layout.nodes.items() if "size" in v}
    assert sorted(k.split("@")[0] for k in layout.nodes) == sorted(
        ["task", "primitive", "F_primitive", "O_1", "O_2"] * 2
    )
    assert len(boxes) == 4
    members = " ".join(v["detail"] for k, v in boxes.items() if k.endswith("@1"))
    for name in model.observations:
        assert name in members
    # the object's motion given task and primitive, the hand's and the posture given
    # the primitive: one box each
    by_parents = {v["label"].split("given ")[-1]: k for k, v in boxes.items() if k.endswith("@1")}
    assert sorted(by_parents) == ["primitive", "task, primitive"]
    specific, shared = by_parents["task, primitive"], by_parents["primitive"]
    assert [c for _, c in layout.rows][:2] == [
        "d = 1: task\n(the paper's level 2)",
        "d = 2: primitive\n(the paper's level 1)",
    ]
    # one arc per parent into each box, in each slice
    assert sorted(a for a, b in layout.intra if b == specific) == ["primitive@1", "task@1"]
    assert [a for a, b in layout.intra if b == shared] == ["primitive@1"]

    sizes = []
    save = Figure.savefig

    def spy(fig, *args, **kwargs):
        sizes.extend(t.get_fontsize() for t in fig.findobj(Text) if t.get_text().strip())
        return save(fig, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", spy)
    out = draw_file(ROOT / "specs" / "activity.yaml", tmp_path / "dbn.png")
    width = int.from_bytes(out.read_bytes()[16:20], "big")  # the PNG's IHDR
    assert 1000 < width <= 2000
    assert sizes and min(sizes) >= 8


def test_draw_grammar_draws_one_level_and_refuses_what_has_none(tmp_path):
    out = tmp_path / "g.png"
    spec = ROOT / "specs" / "activity.yaml"
    res = _hhmm("draw", "--spec", spec, "-o", out, "--grammar", "primitive", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert out.read_bytes()[:4] == b"\x89PNG" and b"hhmm draw" in out.read_bytes()[:4000]
    # its own picture: drawn again without --force
    res = _hhmm("draw", "--spec", spec, "-o", out, "--grammar", "task", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    for args, words in (
        (["--spec", spec, "--grammar", "chore"], "has the levels task, primitive"),
        (["--spec", ROOT / "specs" / "umbrella.yaml", "--grammar", "Rain"], "not a kind: hhmm"),
    ):
        res = _hhmm("draw", *args, "-o", tmp_path / "x.png", cwd=tmp_path)
        assert res.returncode == 2 and words in res.stderr and "Traceback" not in res.stderr
