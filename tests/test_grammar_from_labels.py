"""Labels that contradict the grammar widen it (models.hhmm.moves, HHMM.fit, hhmm train).

Reference values come from outside the code under test: hand-written move lists, a
plain loop over the labels, and the simulator's own segment boundaries.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import dbn
import models  # noqa: F401  (registers kind: hhmm)
import tracking.world as world
from models.activity.recognizer import (
    Recognizer,
    _labels,
    load_sequences,
    split_by_repetition,
    top_truth,
)
from models.hhmm import HHMM
from models.hhmm.moves import (
    EXIT,
    START,
    TRANSITION,
    ForbiddenMoveError,
    GrammarWidenedWarning,
    LabelledMove,
    Move,
    forbidden_moves,
    labelled_moves,
    labels_of,
)

REPO = Path(__file__).resolve().parents[1]


def run(*args, cwd: Path = REPO, timeout: float = 300) -> subprocess.CompletedProcess:
    """``hhmm ARGS`` in a fresh interpreter, as a user runs it."""
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run(
        [sys.executable, "-m", "models.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
        env=env,
    )


# ---------------------------------------------------------------- a small hierarchy
def small_spec(
    wide: bool = False, top_labels_grammar=None, bottom_grammar=None, prior: float = 0.5
) -> dict:
    """top {A, B} over bottom {x, y, z}; A: x -> y -> end, B: z -> end.  ``wide``
    allows more in A (y -> x and a start in y) and a start in x for B, so that data
    sampled from it shows moves the narrow grammar forbids."""
    a = {"starts": ["x"], "successors": {"x": ["y"], "y": []}, "exits": ["y"], "duration": 4}
    b = {"starts": ["z"], "successors": {"z": []}, "exits": ["z"], "duration": 4}
    a_children, b_children = ["x", "y"], ["z"]
    if wide:
        a = {"starts": ["x", "y"], "successors": {"x": ["y"], "y": ["x"]}, "exits": ["y"]}
        a["duration"] = 4
        b = {"starts": ["z", "x"], "successors": {"z": ["x"], "x": ["z"]}, "exits": ["z"]}
        b["duration"] = 4
        b_children = ["z", "x"]
    top = {"starts": ["A", "B"], "successors": {"A": ["B"], "B": ["A"]}}
    bottom = {
        "name": "bottom",
        "states": ["x", "y", "z"],
        "models": {
            "A": {"children": a_children, "grammar": a},
            "B": {"children": b_children, "grammar": b},
        },
    }
    if bottom_grammar is not None:
        bottom = {"name": "bottom", "states": ["x", "y", "z"], "grammar": bottom_grammar}
    return {
        "kind": "hhmm",
        "levels": [
            {
                "name": "top",
                "states": ["A", "B"],
                "grammar": top if top_labels_grammar is None else top_labels_grammar,
                "prior": prior,
            },
            {**bottom, "prior": prior},
        ],
        "observations": {
            "y": {
                "type": "gaussian",
                "columns": ["v"],
                "depends_on": ["bottom"],
                "standardize": False,
                "cpd": {"mean": [[0.0], [5.0], [10.0]], "cov": [[[1.0]], [[1.0]], [[1.0]]]},
            }
        },
    }


def sampled(spec: dict, n: int = 6, length: int = 60, seed: int = 3) -> list[dict]:
    """Sequences sampled from ``spec``: labels of both levels and the column ``v``."""
    model = dbn.load(spec)
    out = []
    for s in model.sample(n, length, seed=seed):
        out.append(
            {
                "top": [model.states("top")[i] for i in s["top"]],
                "bottom": [model.states("bottom")[i] for i in s["bottom"]],
                "v": np.asarray(s["y"], dtype=float).reshape(-1),
                "name": f"seq{len(out)}",
            }
        )
    return out


def moves_by_loop(seqs: list[dict], bottom_self_loops: bool = True) -> list[tuple]:
    """The moves of fully labelled 2-level sequences by a plain loop (the oracle):
    (sequence, frame, owner, from, to) with 'start' / 'end' for starts and exits."""
    out = []
    for n, s in enumerate(seqs):
        top, bot = s["top"], s["bottom"]
        out.append((n, 0, "top", "start", top[0]))
        out.append((n, 0, top[0], "start", bot[0]))
        for t in range(1, len(top)):
            if top[t] != top[t - 1]:
                out.append((n, t, "top", top[t - 1], top[t]))
                out.append((n, t, top[t - 1], bot[t - 1], "end"))
                out.append((n, t, top[t], "start", bot[t]))
            elif bot[t] != bot[t - 1] or bottom_self_loops:
                out.append((n, t, top[t], bot[t - 1], bot[t]))
    return out


def as_tuples(model: HHMM, found: list[LabelledMove]) -> list[tuple]:
    s = model.structure
    out = []
    for lm in found:
        m = lm.move
        lv = s.levels[m.level]
        owner = "top" if m.level == 0 else s.levels[0].states[m.parent]
        a = "start" if m.source < 0 else lv.states[m.source]
        b = "end" if m.target < 0 else lv.states[m.target]
        out.append((lm.sequence, lm.frame, owner, a, b))
    return out


# ---------------------------------------------------------------- move detection
def test_move_detection_against_a_hand_written_list():
    model = dbn.load(small_spec())
    A, B = 0, 1
    x, y, z = 0, 1, 2
    #        frame: 0  1  2  3  4  5  6   7  8   9
    top = np.array([A, A, A, A, B, B, B, B, -1, B])
    bot = np.array([x, x, y, x, z, z, -1, x, z, x])
    found = labelled_moves(model.structure, [[top, bot]])
    expected = [
        (0, Move(0, 0, START, -1, A)),
        (0, Move(1, A, START, -1, x)),
        (1, Move(1, A, TRANSITION, x, x)),  # the bottom's self loop
        (2, Move(1, A, TRANSITION, x, y)),
        (3, Move(1, A, TRANSITION, y, x)),
        (4, Move(0, 0, TRANSITION, A, B)),
        (4, Move(1, A, EXIT, x, -1)),
        (4, Move(1, B, START, -1, z)),
        (5, Move(1, B, TRANSITION, z, z)),
        # frames 5-7: z, (gap), x is no evidence of z -> x; frames 7-9: the parent is
        # unlabelled at 8, so neither x -> z nor z -> x is attributed to a sub-model
    ]
    assert [(lm.frame, lm.move) for lm in found] == expected
    assert all(lm.sequence == 0 for lm in found)


def restart_spec(top_self: bool = True, a_grammar: dict | None = None) -> dict:
    """small_spec with A over x, y, z: x -> y -> z -> end (``a_grammar`` replaces it);
    the top allows A -> A when ``top_self``."""
    successors = {"A": ["A", "B"] if top_self else ["B"], "B": ["A"]}
    spec = small_spec(top_labels_grammar={"starts": ["A", "B"], "successors": successors})
    a = {"starts": ["x"], "successors": {"x": ["y"], "y": ["z"], "z": []}, "exits": ["z"]}
    spec["levels"][1]["models"]["A"] = {
        "children": ["x", "y", "z"],
        "grammar": {**a, "duration": 4, **(a_grammar or {})},
    }
    return spec


@pytest.mark.parametrize(
    "top_self, a_grammar, bottom, added",
    [
        # z exits A, A -> A, A starts at x: the labels A, A with z -> x are that
        (True, None, "xyzx", []),
        (False, None, "xyzx", [("z", "x")]),  # the top forbids A -> A
        (True, None, "xyzy", [("z", "y")]),  # y is no start of A
        (True, None, "xyx", [("y", "x")]),  # y is no exit of A
        # the bottom's self loop: z z without a self loop of z, read as z ending A and
        # A starting again at z
        (True, {"starts": ["x", "z"], "self_loops": False}, "xyzz", []),
        (True, {"self_loops": False}, "xyzz", [("z", "z")]),  # z is no start
    ],
)
def test_an_exit_and_restart_of_the_parent_explains_a_forbidden_transition(
    top_self, a_grammar, bottom, added
):
    """A change i -> j under an unchanged parent label k is added only if no allowed
    reading explains it: k exiting after i, entered anew and starting at j is one."""
    model = dbn.load(restart_spec(top_self, a_grammar))
    s = model.structure
    index = {n: k for k, n in enumerate(s.levels[1].states)}
    bot = np.array([index[c] for c in bottom])
    top = np.zeros(len(bot), dtype=np.int64)  # A throughout
    found = forbidden_moves(s, labelled_moves(s, [[top, bot]]))
    expected = [Move(1, 0, TRANSITION, index[i], index[j]) for i, j in added]
    assert [lm.move for lm in found] == expected


def three_level_labels(s, activity, task, primitive) -> list:
    """The index arrays of three label lists (None: the level unlabelled)."""
    out = []
    for lv, names in zip(s.levels, (activity, task, primitive), strict=True):
        out.append(None if names is None else np.array([lv.states.index(n) for n in names]))
    return out


@pytest.mark.parametrize("activity_known", [True, False])
def test_a_restart_two_levels_up_explains_a_forbidden_transition(activity_known):
    """tidy_up, SHIFT throughout and RELSE -> GRMID: SHIFT exits after RELSE, tidy_up
    exits after SHIFT (SHIFT -> SHIFT is no move of tidy_up), the activity goes
    tidy_up -> tidy_up, tidy_up starts at SHIFT and SHIFT at GRMID: allowed, nothing
    added (with the activity unlabelled, some activity allows it).  With tidy_up never
    entered anew (no self transition, no restart in it) the transition is added."""
    spec = dbn.read_spec(REPO / "specs" / "three_level_sampling.yaml")
    prim = ["GRMID", "LIFT", "PUTBK", "RELSE", "GRMID", "LIFT"]
    activity = ["tidy_up"] * 6 if activity_known else None
    s = HHMM(spec).structure
    rows = [three_level_labels(s, activity, ["SHIFT"] * 6, prim)]
    assert forbidden_moves(s, labelled_moves(s, rows)) == []
    top = spec["levels"][0]
    top["transitions"], top["start"] = [[0.2, 0.8], [1.0, 0.0]], [1.0, 0.0]
    s = HHMM(spec).structure
    found = forbidden_moves(s, labelled_moves(s, rows))
    shift, relse, grmid = 2, 6, 0  # the spec's state orders
    assert [(lm.frame, lm.move) for lm in found] == [(4, Move(2, shift, TRANSITION, relse, grmid))]


def test_the_tutorials_three_level_data_adds_no_move():
    """docs/tutorial_own_hierarchy.md section 7's training data (hhmm simulate --spec
    three_level_sampling --reps 3 --length 150 --missing 0.02 --seed 1): tidy_up_01
    holds, at frame 43, an activity tidy_up ending after SHIFT and tidy_up beginning
    again with SHIFT (RELSE -> GRMID under unchanged labels above); nothing is added."""
    from models.hhmm.model import from_spec

    model = from_spec(REPO / "specs" / "three_level_sampling.yaml")
    seqs = model.sample_dataset(3, 150, seed=1, missing=0.02)
    tidy = next(s.columns for s in seqs if s.name == "tidy_up_01")
    assert [tidy[c][42:44].tolist() for c in ("activity", "task", "primitive")] == [
        ["tidy_up", "tidy_up"],
        ["SHIFT", "SHIFT"],
        ["RELSE", "GRMID"],
    ]
    s = model.structure
    rows = labels_of(model.levels, model.states, [q.columns for q in seqs])
    found = labelled_moves(s, rows)
    assert len(found) > 800  # every frame's moves were read
    assert forbidden_moves(s, found) == []


def test_move_detection_three_levels_and_unlabelled_parents():
    spec = dbn.read_spec(REPO / "specs" / "three_level_example.yaml")
    model = HHMM(spec)
    s = model.structure
    i0, i1, i2 = ({n: k for k, n in enumerate(lv.states)} for lv in s.levels)
    P, Q = s.levels[0].states[:2]
    a = s.levels[1].states[0]
    u, v, w = s.levels[2].states[:3]
    top = np.array([i0[P], i0[P], i0[Q], i0[Q]])
    mid = np.array([i1[a]] * 4)
    low = np.array([i2[u], i2[v], i2[v], i2[w]])
    found = labelled_moves(s, [[top, mid, low]])
    ka = i1[a]
    expected = [
        (0, Move(0, 0, START, -1, i0[P])),
        (0, Move(1, i0[P], START, -1, ka)),
        (0, Move(2, ka, START, -1, i2[u])),
        (1, Move(2, ka, TRANSITION, i2[u], i2[v])),
        # the activity changes with the task unchanged: the task's sub-model ended and
        # restarted, so the primitive level exits and starts (no v -> v self loop)
        (2, Move(0, 0, TRANSITION, i0[P], i0[Q])),
        (2, Move(1, i0[P], EXIT, ka, -1)),
        (2, Move(1, i0[Q], START, -1, ka)),
        (2, Move(2, ka, EXIT, i2[v], -1)),
        (2, Move(2, ka, START, -1, i2[v])),
        (3, Move(2, ka, TRANSITION, i2[v], i2[w])),
    ]
    assert [(lm.frame, lm.move) for lm in found] == expected
    # the middle level unlabelled: nothing below it can be attributed to a sub-model
    found = labelled_moves(s, [[top, None, low]])
    assert [lm.move.level for lm in found] == [0, 0]


def test_detection_matches_a_plain_loop_on_sampled_sequences():
    seqs = sampled(small_spec(wide=True))
    model = dbn.load(small_spec())
    rows = labels_of(model.levels, model.states, seqs)
    found = as_tuples(model, labelled_moves(model.structure, rows))
    assert sorted(found) == sorted(moves_by_loop(seqs))
    assert [r[:2] for r in found] == sorted(r[:2] for r in found)  # in order of frames


# ---------------------------------------------------------------- HHMM.fit
def first_forbidden_by_loop(seqs, allowed) -> list[str]:
    """The expected lines: the first occurrence of each move outside ``allowed``."""
    lines, seen = [], set()
    for n, t, owner, a, b in moves_by_loop(seqs):
        if a == b:
            continue  # self loops of the bottom: allowed by both grammars here
        if (owner, a, b) not in allowed and (owner, a, b) not in seen:
            seen.add((owner, a, b))
            lines.append(f"{seqs[n]['name']} frame {t}: {owner}: {a} -> {b} added")
    return lines


NARROW = {
    ("top", "start", "A"),
    ("top", "start", "B"),
    ("top", "A", "B"),
    ("top", "B", "A"),
    ("A", "start", "x"),
    ("A", "x", "y"),
    ("A", "y", "end"),
    ("B", "start", "z"),
    ("B", "z", "end"),
}


def test_fit_adds_forbidden_moves_and_saves_them(tmp_path):
    seqs = sampled(small_spec(wide=True))
    expected = first_forbidden_by_loop(seqs, NARROW)
    assert len(expected) >= 3  # the sample shows moves the narrow grammar forbids
    model = dbn.load(small_spec())
    with pytest.warns(GrammarWidenedWarning) as caught:
        model.fit(seqs, max_iter=3, seed=0)
    lines = [str(w.message) for w in caught if w.category is GrammarWidenedWarning]
    assert model.added_moves_ == expected
    assert lines == expected
    model.save(tmp_path / "m.npz")
    back = dbn.load_model(tmp_path / "m.npz")
    rows = labels_of(back.levels, back.states, seqs)
    assert forbidden_moves(back.structure, labelled_moves(back.structure, rows)) == []
    # a second fit of the reloaded model has nothing to add
    back.fit(seqs, max_iter=1, seed=0)
    assert back.added_moves_ == []
    # and the moves the data never showed stay forbidden: z -> y in B was never seen
    lv = back.structure.level("bottom")
    assert lv.trans[1, 2, 1] == 0 and 1 not in lv.children[1]


def test_strict_grammar_refuses_with_file_frame_move_and_path():
    seqs = sampled(small_spec(wide=True))
    first = first_forbidden_by_loop(seqs, NARROW)[0]
    where, rest = first.split(" frame ")
    frame, move = rest.removesuffix(" added").split(": ", 1)
    model = dbn.load(small_spec())
    with pytest.raises(ForbiddenMoveError) as err:
        model.fit(seqs, max_iter=1, strict_grammar=True)
    e = err.value
    assert (e.where, e.frame, e.move) == (where, int(frame), move)
    owner, a_b = move.split(": ")
    a, b = a_b.split(" -> ")
    key = {"start": "starts", "end": "exits"}.get(a if a == "start" else b, "successors")
    path = "levels[0]" if owner == "top" else f"levels[1].models.{owner}"
    want = f"{path}.grammar.{key}" + (f".{a}" if key == "successors" else "")
    assert e.path == want
    assert f"{where} frame {frame}: {move}" in str(e) and want in str(e)
    assert model.added_moves_ == [] and model.history_ == []


def test_from_labels_learns_exactly_the_moves_seen():
    seqs = sampled(small_spec(wide=True))
    spec = small_spec(
        top_labels_grammar="from_labels",
        bottom_grammar={"from_labels": True, "duration": 4},
        prior=0.0,
    )
    model = dbn.load(spec)
    with warnings.catch_warnings():
        warnings.simplefilter("error", GrammarWidenedWarning)  # nothing to add
        model.fit(seqs, max_iter=2, seed=0)
    assert model.added_moves_ == []
    seen = {(o, a, b) for _, _, o, a, b in moves_by_loop(seqs)}
    s = model.structure
    top, bot = s.levels
    allowed = set()
    for j, name in enumerate(top.states):
        if top.initial[0, j] > 0:
            allowed.add(("top", "start", name))
        for i, src in enumerate(top.states):
            if top.trans[0, i, j] > 0 and i != j:
                allowed.add(("top", src, name))
    for k, owner in enumerate(top.states):
        # children never entered under k (no start, no move into them) are unreachable
        kids = {
            j
            for j in bot.children[k].tolist()
            if bot.initial[k, j] > 0
            or bot.restart[k, j] > 0
            or any(bot.trans[k, i, j] > 0 for i in bot.children[k] if i != j)
        }
        for j in kids:
            if bot.initial[k, j] > 0 or bot.restart[k, j] > 0:
                allowed.add((owner, "start", bot.states[j]))
            for i in kids:
                if bot.trans[k, i, j] * (1 - bot.end[k, i]) > 0:
                    allowed.add((owner, bot.states[i], bot.states[j]))
            if bot.end[k, j] > 0:
                allowed.add((owner, bot.states[j], "end"))
    # the top's self loops are the running sub-model, never a labelled move
    assert allowed == {m for m in seen if not (m[0] == "top" and m[1] == m[2])}
    # the learned structure is saved: the spec export has no from_labels left
    exported = model.to_spec()
    assert "from_labels" not in str(exported)


def test_a_move_under_an_unlabelled_level_is_not_invented():
    # bottom labels only: x -> y is allowed in A, not in B; nothing says which task
    # ran, so no move is attributed to B (nor added anywhere) and EM explains the
    # frames with A
    seqs = [s for s in sampled(small_spec()) if "x" in s["bottom"]]
    assert seqs
    hidden = [{"bottom": s["bottom"], "v": s["v"], "name": s["name"]} for s in seqs]
    model = dbn.load(small_spec())
    before = model.structure
    with warnings.catch_warnings():
        warnings.simplefilter("error", GrammarWidenedWarning)
        model.fit(hidden, max_iter=2, seed=0)
    assert model.added_moves_ == []
    for old, new in zip(before.levels, model.structure.levels, strict=True):
        assert [c.tolist() for c in old.children] == [c.tolist() for c in new.children]
        np.testing.assert_array_equal(old.trans == 0, new.trans == 0)


# ---------------------------------------------------------------- the paper's spec, hhmm train
#: another task structure (issue 11): a SHIFT that lifts and puts back twice, a POUR
#: that tilts twice, a SPRAY that tilts before spraying
ODD_GRAMMARS = {
    "SHIFT": ("APPRH", world.GRASP, "LIFT", "PUTBK", "LIFT", "PUTBK", "RELSE", "RETRT"),
    "POUR": (
        *("APPRH", world.GRASP, "LIFT", "TILT", "UNTLT", "TILT", "UNTLT"),
        *("PUTBK", "RELSE", "RETRT"),
    ),
    "SPRAY": (
        *("APPRH", world.GRASP, "LIFT", "TILT", "PERLTGR", "UNTLT"),
        *("PUTBK", "RELSE", "RETRT"),
    ),
}
#: the moves of ODD_GRAMMARS that specs/activity.yaml forbids (read off its grammar)
ODD_FORBIDDEN = {
    ("SHIFT", "PUTBK", "LIFT"),
    ("POUR", "UNTLT", "TILT"),
    ("SPRAY", "LIFT", "TILT"),
    ("SPRAY", "TILT", "PERLTGR"),
    ("SPRAY", "PERLTGR", "UNTLT"),
    ("SPRAY", "UNTLT", "PUTBK"),
}
ODD_TASKS = ["POUR", "SHIFT", "SPRAY"]


@contextlib.contextmanager
def another_task_structure():
    """The simulator performing ODD_GRAMMARS (a SPRAY tilts like a gentle pour)."""
    grammars = dict(world.GRAMMARS)
    settings = world._Performer._task_settings

    def odd_settings(self, *args):
        settings(self, *args)
        if self.task == "SPRAY":
            self.tilt_dir = world._horizontal(self.alpha + self.rng.normal(0, 0.3))
            self.tilt_angle, self.tilt_stop = np.radians(self._u(30, 45)), self._u(0.5, 0.65)

    world.GRAMMARS.update(ODD_GRAMMARS)
    world._Performer._task_settings = odd_settings
    try:
        yield
    finally:
        world.GRAMMARS.clear()
        world.GRAMMARS.update(grammars)
        world._Performer._task_settings = settings


@pytest.fixture(scope="module")
def odd(tmp_path_factory):
    """4 repetitions of POUR, SHIFT, SPRAY in the other structure; ``hhmm train`` with
    the default spec on repetitions 1-2 (relative paths, as a user types them)."""
    root = tmp_path_factory.mktemp("odd")
    with another_task_structure():
        world.simulate_dataset(root / "all", reps=4, seed=3, tasks=ODD_TASKS)
        segments = {
            name: traj.meta["segments"]
            for name, traj in world.simulate_trajectories(4, 3, ODD_TASKS).items()
        }
    (root / "train").mkdir()
    for f in sorted((root / "all").iterdir()):
        if f.suffix == ".yaml" or f.stem.endswith(("_01", "_02")):
            (root / "train" / f.name).write_bytes(f.read_bytes())
    res = run("train", "--data", "train", "--out", "model.npz", cwd=root)
    return root, res, segments


def expected_lines(segments, names) -> list[str]:
    """From the simulator's segments: the first frame of each forbidden move."""
    lines, seen = [], set()
    for name in names:
        task = name.split("_")[0].upper()
        for (a, _, _), (b, start, _) in zip(segments[name], segments[name][1:], strict=False):
            move = (task, a, b)
            if move in ODD_FORBIDDEN and move not in seen:
                seen.add(move)
                lines.append(f"train/{name}.csv frame {start}: {task}: {a} -> {b} added")
    return lines


def test_train_adds_the_forbidden_moves_prints_and_saves_them(odd):
    root, res, segments = odd
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr
    train = sorted(f.stem for f in (root / "train").glob("*.csv"))
    want = expected_lines(segments, train)
    assert len(want) == len(ODD_FORBIDDEN)
    printed = [x for x in res.stdout.splitlines() if x.endswith(" added")]
    assert printed == want
    model = HHMM.load(root / "model.npz")
    s = model.structure
    task, prim = s.levels
    for owner, a, b in ODD_FORBIDDEN:
        k, i, j = task.states.index(owner), prim.states.index(a), prim.states.index(b)
        assert i in prim.children[k] and j in prim.children[k]
        assert prim.trans[k, i, j] * (1 - prim.end[k, i]) > 0, (owner, a, b)
    # the spec export shows them: SPRAY now calls TILT and UNTLT
    exported = model.to_spec()["levels"][1]["models"]
    assert {"TILT", "UNTLT"} <= set(exported["SPRAY"]["children"])
    shift = exported["SHIFT"]
    row = shift["transitions"]["PUTBK"] if isinstance(shift["transitions"], dict) else None
    if row is None:
        kids = shift["children"]
        row = dict(zip(kids, shift["transitions"][kids.index("PUTBK")], strict=True))
    assert row["LIFT"] > 0


def test_strict_grammar_exits_2_naming_file_frame_move_and_path(odd):
    root, _, segments = odd
    res = run("train", "--data", "train", "--out", "strict.npz", "--strict-grammar", cwd=root)
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr
    first = expected_lines(segments, sorted(f.stem for f in (root / "train").glob("*.csv")))[0]
    assert first.startswith("train/pour_01.csv frame ")
    err = res.stderr.strip().splitlines()[-1]
    assert first.removesuffix(" added") in err
    assert "activity.yaml: levels[1].models.POUR.grammar.successors.UNTLT" in err
    assert not (root / "strict.npz").exists()


def test_frames_around_the_added_moves_are_recognised_as_well_as_the_rest(odd):
    """Held-out repetitions 3-4: primitive and task accuracy within 15 frames (half a
    second) of each added move against the other frames (boundaries are harder in
    general: measured on seeds 1, 3, 5 at +-5 frames the allowed moves' frames scored
    lower than the added moves')."""
    root, res, segments = odd
    assert res.returncode == 0, res.stderr
    rec = Recognizer(HHMM.load(root / "model.npz"))
    test = [s for s in load_sequences(root / "all") if s["name"].endswith(("_03", "_04"))]
    assert len(test) == 6
    _, held_out = split_by_repetition(load_sequences(root / "all"))
    assert {s["name"] for s in held_out} == {s["name"] for s in test}
    pred = rec.predict(test)
    ok = {"near": [[], []], "rest": [[], []]}
    n_moves = 0
    for s, p in zip(test, pred, strict=True):
        T, task = len(s["primitive"]), s["name"].split("_")[0].upper()
        near = np.zeros(T, dtype=bool)
        for (a, _, _), (b, start, _) in zip(
            segments[s["name"]], segments[s["name"]][1:], strict=False
        ):
            if (task, a, b) in ODD_FORBIDDEN:
                near[max(0, start - 15) : start + 15] = True
                n_moves += 1
        prim = np.array(s["primitive"], dtype=object)
        top = np.array(top_truth(list(prim), _labels(s["task"], T)), dtype=object)
        right = [
            prim == np.array(p["primitive"], dtype=object),
            top == np.array(p["task"], dtype=object),
        ]
        for level, r in enumerate(right):
            ok["near"][level].append(r[near])
            ok["rest"][level].append(r[~near])
    assert n_moves >= 6
    for level in (0, 1):
        near = np.concatenate(ok["near"][level]).mean()
        rest = np.concatenate(ok["rest"][level]).mean()
        assert near >= rest - 0.05, ("primitive" if level == 0 else "task", near, rest)


def test_the_demo_data_obeys_the_shipped_grammar(tmp_path):
    """hhmm demo's world (8 tasks x 4 repetitions, seed 0): its training adds no move,
    so the demo's figures cannot change."""
    world.simulate_dataset(tmp_path, reps=4, seed=0)
    rec = Recognizer()
    seqs = load_sequences(tmp_path)
    train, _ = split_by_repetition(seqs)
    m = rec.model
    rows = labels_of(m.levels, m.states, [rec._level_labels(s) for s in seqs])
    found = labelled_moves(m.structure, rows)
    assert len(found) > 1000  # the labels were read
    assert forbidden_moves(m.structure, found) == []
    assert len(train) == 16
