"""End-to-end tests of the ``hhmm`` command line (models/cli/, activity/report.py, draw.py).

Every command runs as a subprocess (``python -m models.cli``), as a user would run it.
The recordings for ``train`` / ``evaluate`` / ``infer`` / ``stream`` are written here by
hand with numpy, in DATA_FORMAT.md's columns, not by the simulator: they stand for a
user's own data.  The README's demo runs once in a fast configuration (2 repetitions,
3 EM iterations).

Bad inputs must exit 2 with one line on stderr that names the file and the field, no
traceback, and leave every file the user owns byte-for-byte as it was.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import pickle
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]

# DATA_FORMAT.md's columns, spelled out here rather than imported from the code under test
FINGER = [
    f"{f}_{j}"
    for f in ("index", "middle", "ring")
    for j in ("mcp_pitch", "mcp_yaw", "pip_pitch", "dip_pitch")
]
FEATURES = (
    ["hand_x", "hand_y", "hand_z", "hand_qw", "hand_qx", "hand_qy", "hand_qz"]
    + FINGER
    + ["object_x", "object_y", "object_z", "object_qw", "object_qx", "object_qy", "object_qz"]
)
HEADER = ["frame", *FEATURES, "object", "task", "primitive"]


def run(*args: str, cwd: Path | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
    """``hhmm ARGS`` in a fresh interpreter."""
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run(
        [sys.executable, "-m", "models.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd or REPO,
        env=env,
    )


def assert_bad_input(res: subprocess.CompletedProcess, *fragments: str) -> None:
    """Exit 2, one line on stderr naming every fragment, no traceback."""
    assert res.returncode == 2, (res.returncode, res.stderr)
    assert "Traceback" not in res.stderr, res.stderr
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, res.stderr
    for f in fragments:
        assert f in lines[0], (f, lines[0])


def snapshot(*roots: Path) -> dict[str, str]:
    """sha256 of every file below ``roots`` (what the user owns)."""
    out = {}
    for root in roots:
        files = [root] if root.is_file() else sorted(p for p in root.rglob("*") if p.is_file())
        for p in files:
            out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


# ---------------------------------------------------------------------- a user's data


def _ramp(n: int) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n)
    return s**3 * (10 - 15 * s + 6 * s * s)


def _quat_x(angle: np.ndarray) -> np.ndarray:
    return np.stack(
        [np.cos(angle / 2), np.sin(angle / 2), np.zeros_like(angle), np.zeros_like(angle)], 1
    )


PLANS = {
    # task: (object, primitives) -- the grammars of DATA_FORMAT.md's hierarchy
    "POUR": ("MUG", ["APPRH", "GRHDL", "LIFT", "TILT", "UNTLT", "PUTBK", "RELSE", "RETRT"]),
    "SHIFT": ("BOX", ["APPRH", "GRTOP", "LIFT", "PUTBK", "RELSE", "RETRT"]),
}


def user_sequence(task: str, rng: np.random.Generator) -> dict[str, list]:
    """A hand reaching for an object, grasping, moving it and letting go: piecewise
    smooth trajectories per primitive, with sensor noise and a few lost values."""
    obj, plan = PLANS[task]
    hand = np.array([0.25, -0.20, 0.25])
    thing = np.array([0.50, 0.10, 0.05]) + rng.normal(0, 0.01, 3)
    grip = np.array([0.0, 0.0, 0.09]) if task == "SHIFT" else np.array([-0.07, 0.0, 0.02])
    flex, tilt = 0.1, 0.0
    rows = []
    for prim in plan:
        n = int(rng.integers(14, 22))
        s = _ramp(n)
        h0, o0, f0, t0 = hand.copy(), thing.copy(), flex, tilt
        if prim == "APPRH":
            hand_t = h0 + (thing + grip - h0) * s[:, None]
            thing_t = np.tile(o0, (n, 1))
        elif prim == "RETRT":
            hand_t = h0 + (np.array([0.25, -0.20, 0.25]) - h0) * s[:, None]
            thing_t = np.tile(o0, (n, 1))
        elif prim in ("LIFT", "PUTBK"):
            dz = 0.15 if prim == "LIFT" else -0.15
            thing_t = o0 + np.outer(s, [0, 0, dz])
            hand_t = thing_t + grip
        else:
            hand_t, thing_t = np.tile(h0, (n, 1)), np.tile(o0, (n, 1))
        flex_t = np.full(n, f0)
        if prim.startswith("GR"):
            flex_t = f0 + (0.9 - f0) * s
        elif prim == "RELSE":
            flex_t = f0 + (0.1 - f0) * s
        tilt_t = np.full(n, t0)
        if prim == "TILT":
            tilt_t = t0 + (1.4 - t0) * s
        elif prim == "UNTLT":
            tilt_t = t0 * (1 - s)
        hand, thing, flex, tilt = hand_t[-1], thing_t[-1], flex_t[-1], tilt_t[-1]
        for k in range(n):
            rows.append((prim, hand_t[k], thing_t[k], flex_t[k], tilt_t[k]))
    T = len(rows)
    cols: dict[str, list] = {c: [] for c in HEADER}
    hp = np.array([r[1] for r in rows]) + rng.normal(0, 0.004, (T, 3))
    op = np.array([r[2] for r in rows]) + rng.normal(0, 0.003, (T, 3))
    fl = np.array([r[3] for r in rows])
    tl = np.array([r[4] for r in rows])
    hq = _quat_x(tl * 0.8 + rng.normal(0, 0.02, T))
    oq = _quat_x(tl + rng.normal(0, 0.02, T))
    oq[rng.random(T) < 0.5] *= -1  # the sign of a quaternion is free (DATA_FORMAT.md)
    fingers = np.stack([fl * w for w in np.tile([1.0, 0.1, 1.1, 0.8], 3)], 1)
    fingers += rng.normal(0, 0.03, fingers.shape)
    table = np.concatenate([hp, hq, fingers, op, oq], axis=1)
    lost = rng.random(T) < 0.03  # the tracker lost the object now and then
    table[lost, -7:] = np.nan
    for t in range(T):
        cols["frame"].append(t)
        for c, v in zip(FEATURES, table[t], strict=True):
            cols[c].append(v)
        cols["object"].append(obj)
        cols["task"].append(task)
        cols["primitive"].append(rows[t][0])
    return cols


def write_csv(path: Path, cols: dict[str, list]) -> Path:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(list(cols))
        for row in zip(*cols.values(), strict=True):
            w.writerow(["" if isinstance(v, float) and np.isnan(v) else v for v in row])
    return path


@pytest.fixture(scope="module")
def user_data(tmp_path_factory) -> Path:
    """train/ (3 repetitions of 2 tasks) and test/ (2 more) folders of CSV files."""
    root = tmp_path_factory.mktemp("user")
    rng = np.random.default_rng(7)
    for split, reps in (("train", (1, 2, 3)), ("test", (4, 5))):
        (root / split).mkdir()
        for task in PLANS:
            for r in reps:
                write_csv(root / split / f"{task.lower()}_{r:02d}.csv", user_sequence(task, rng))
    (root / "train" / "dataset.yaml").write_text("fps: 30\ndescription: hand-made\n")
    return root


@pytest.fixture(scope="module")
def trained(user_data, tmp_path_factory) -> Path:
    """``hhmm train`` on the user's data with the built-in spec (its default)."""
    model = tmp_path_factory.mktemp("model") / "model.npz"
    res = run("train", "--data", user_data / "train", "--out", model, "--max-iter", "8")
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr
    assert "EM" in res.stderr  # the progress bar, with the log-likelihood
    assert "log-likelihood" in res.stdout and str(model) in res.stdout
    return model


# ---------------------------------------------------------------------- commands


def test_help_version_and_no_command():
    res = run("--help")
    assert res.returncode == 0
    for cmd in ("demo", "simulate", "track", "train", "infer", "evaluate", "stream", "draw"):
        assert cmd in res.stdout
    assert run("--version").stdout.startswith("hhmm ")
    assert_bad_input(run(), "a command is required")


def test_console_script(trained, user_data, tmp_path):
    """The installed ``hhmm`` script, from a folder that is not the checkout."""
    exe = shutil.which("hhmm")
    if exe is None:
        pytest.skip("the package is not installed (no hhmm script on PATH)")
    res = subprocess.run([exe, "--version"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and res.stdout.startswith("hhmm ")
    data = user_data / "test" / "shift_04.csv"
    res = subprocess.run(
        [exe, "infer", "--model", trained, "--data", data, "--out", "pred", "-q"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "pred" / "shift_04.csv").is_file()


@pytest.fixture(scope="module")
def demo(tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    """The README's first command, small: 8 tasks x 2 repetitions, 3 EM iterations."""
    out = tmp_path_factory.mktemp("demo") / "hhmm-report"
    res = run("demo", "--out", out, "--reps", "2", "--max-iter", "3", timeout=180)
    assert res.returncode == 0, res.stderr
    return out, res


def test_demo_prints_tables_and_writes_the_report(demo):
    out, res = demo
    assert "Traceback" not in res.stderr
    assert "Table IV" in res.stdout and "Table V" in res.stdout
    for name in ("POUR", "SPRINKLE", "APPRH", "PERLTGR"):
        assert name in res.stdout
    for f in (
        "model.npz",
        "summary.json",
        "report.md",
        "task_confusion.csv",
        "task_confusion.png",
        "primitive_confusion.csv",
        "primitive_confusion.png",
        "task_counts.csv",
        "dbn.png",
    ):
        assert (out / f).is_file(), f
    timelines = sorted((out / "timelines").glob("*.png"))
    assert len(timelines) == 8  # one per test sequence (the second repetition of each task)
    assert len(list((out / "data").glob("*.csv"))) == 16
    for png in [out / "dbn.png", out / "task_confusion.png", *timelines[:1]]:
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["task_labels"]) == 8 and len(summary["primitive_labels"]) == 19
    # the printed figures are the summary's
    for name in ("task", "primitive"):
        printed = next(x for x in res.stdout.splitlines() if x.startswith(f"{name} accuracy"))
        assert float(printed.split()[2]) == pytest.approx(
            100 * summary[f"{name}_accuracy"], abs=0.05
        )
    # every labelled frame is in the primitive counts: the accuracy is their diagonal
    counts = np.array(summary["primitive_counts"])
    assert summary["primitive_accuracy"] == pytest.approx(np.trace(counts) / counts.sum())
    seqs = summary["per_sequence"]
    assert summary["sequence_accuracy"] == pytest.approx(
        np.mean([s["task"] == s["predicted"] for s in seqs])
    )
    # a margin over the baseline that names every frame after the most frequent class
    for name in ("task", "primitive"):
        c = np.array(summary[f"{name}_counts"])
        majority = c.sum(axis=1).max() / c.sum()
        assert summary[f"{name}_accuracy"] > majority + 0.3, (name, summary[f"{name}_accuracy"])
    # rows: the 8 tasks; columns: the 8 tasks, then the independent APPRH and RETRT
    assert np.array(summary["task_confusion"]).shape == (8, 10)
    assert summary["task_columns"] == [*summary["task_labels"], "APPRH", "RETRT"]
    task_counts = np.array(summary["task_counts"])
    np.testing.assert_allclose(
        np.array(summary["task_confusion"]).sum(axis=1)[task_counts.sum(axis=1) > 0], 100, atol=0.1
    )
    assert np.array(summary["primitive_counts"]).shape == (19, 19)
    md = (out / "report.md").read_text()
    for link in ("task_confusion.png", "timelines/pour_02.png", "dbn.png", "summary.json"):
        assert f"({link})" in md
    with open(out / "task_confusion.csv") as fh:
        rows = list(csv.reader(fh))
    assert rows[0][1:] == summary["task_columns"]
    assert [r[0] for r in rows[1:]] == summary["task_labels"]
    np.testing.assert_allclose(
        [[float(x) for x in r[1:]] for r in rows[1:]], summary["task_confusion"], atol=0.01
    )


def test_demo_model_streams_online(demo):
    out, _ = demo
    res = run("stream", "--model", out / "model.npz", out / "data" / "pour_02.csv", "--no-wait")
    assert res.returncode == 0, res.stderr
    lines = res.stdout.strip().splitlines()
    T = len((out / "data" / "pour_02.csv").read_text().splitlines()) - 1
    assert len(lines) == T + 2  # a header, one line per frame, a summary
    assert lines[1].split()[0] == "0.00s" and "APPRH/APPRH" in lines[1]
    assert "frames/s" in lines[-1] and "online primitive accuracy" in lines[-1]


def test_stream_columns_stay_aligned_with_long_state_names():
    from models.cli.stream import _belief, _width

    states = ["idle", "water_the_plants", "wipe_table"]
    width = _width(states)
    shown = [
        _belief(np.array(p), states, *width)
        for p in ([0.9, 0.1, 0.0], [0.0, 0.7, 0.3], [0.2, 0.0, 0.8], [0.0, 0.0, 1.0])
    ]
    assert len({len(x) for x in shown}) == 1  # every line as wide: the next column aligned
    n = len("water_the_plants")  # the best state's probability in one column too
    assert [x[n : n + 5] for x in shown] == [" 0.90", " 0.70", " 0.80", " 1.00"]
    assert shown[1].startswith("water_the_plants 0.70 (wipe_table 0.30)")
    # short names keep the former widths
    assert _width(["rest", "reach"]) == (8, 26)


def test_train_then_evaluate_on_users_data(trained, user_data, tmp_path):
    report = tmp_path / "report"
    res = run("evaluate", "--model", trained, "--data", user_data / "test", "--report", report)
    assert res.returncode == 0, res.stderr
    assert "Table IV" in res.stdout
    s = json.loads((report / "summary.json").read_text())
    # chance: 1 in 8 tasks, 1 in 19 primitives
    assert s["task_accuracy"] > 0.6, s["task_accuracy"]
    assert s["primitive_accuracy"] > 0.4, s["primitive_accuracy"]
    assert s["task_labels"][0] == "POUR" and "SHIFT" in s["task_labels"]
    assert len(s["primitive_confusion"]) == len(s["primitive_labels"]) == 19
    assert {x["name"] for x in s["per_sequence"]} == {"pour_04", "pour_05", "shift_04", "shift_05"}
    assert len(list((report / "timelines").glob("*.png"))) == 4
    # the report folder is ours: evaluating again replaces it
    (report / "stale.txt").write_text("from the last run")
    res = run("evaluate", "--model", trained, "--data", user_data / "test", "--report", report)
    assert res.returncode == 0, res.stderr
    assert not (report / "stale.txt").exists() and (report / "summary.json").is_file()


def test_infer_writes_posteriors(trained, user_data, tmp_path):
    out = tmp_path / "pred"
    res = run("infer", "--model", trained, "--data", user_data / "test", "--out", out, "-q")
    assert res.returncode == 0, res.stderr
    assert res.stderr == ""  # --quiet: no progress, no status
    with open(out / "pour_04.csv") as fh:
        rows = list(csv.DictReader(fh))
    T = len((user_data / "test" / "pour_04.csv").read_text().splitlines()) - 1
    assert len(rows) == T
    p_task = np.array([[float(r[k]) for k in r if k.startswith("p_task_")] for r in rows])
    p_prim = np.array([[float(r[k]) for k in r if k.startswith("p_primitive_")] for r in rows])
    assert p_task.shape == (T, 10) and p_prim.shape == (T, 19)
    np.testing.assert_allclose(p_task.sum(1), 1, atol=1e-4)
    np.testing.assert_allclose(p_prim.sum(1), 1, atol=1e-4)
    assert {r["task"] for r in rows} <= {"APPRH", "POUR", "RETRT"} | {r["task"] for r in rows}
    assert rows[0]["primitive"] == "APPRH"
    with open(out / "sequences.csv") as fh:
        seqs = {r["sequence"]: r for r in csv.DictReader(fh)}
    assert seqs["pour_04"]["recognised_task"] == "POUR"
    assert seqs["shift_05"]["recognised_task"] == "SHIFT"
    # one file works too
    res = run(
        "infer",
        "--model",
        trained,
        "--data",
        user_data / "test" / "shift_04.csv",
        "--out",
        tmp_path / "one",
    )
    assert res.returncode == 0 and (tmp_path / "one" / "shift_04.csv").is_file()


def test_train_supervised_top_and_jobs(user_data, tmp_path):
    model = tmp_path / "sup.npz"
    # the README's --spec specs/activity.yaml, run outside a checkout: the built-in spec
    res = run(
        "train", "--spec", "specs/activity.yaml", "--data", user_data / "train", "--out", model,
        "--top", "supervised", "--max-iter", "2", "--jobs", "2", "--quiet", cwd=tmp_path,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert zipfile.is_zipfile(model)


def test_options_before_or_after_the_command():
    from models.cli import build_parser

    parser = build_parser()
    assert parser.parse_args(["--quiet", "demo"]).quiet
    assert parser.parse_args(["demo", "-q"]).quiet
    assert not parser.parse_args(["demo"]).quiet
    assert parser.parse_args(["--debug", "draw", "-o", "x.png"]).debug


def test_draw_specs(tmp_path):
    bn = tmp_path / "sprinkler.yaml"
    bn.write_text(
        "kind: bayesian_network\nnodes:\n"
        "  Rain: {type: discrete, states: [no, yes], parents: [], cpd: {table: [0.8, 0.2]}}\n"
        "  Sprinkler: {type: discrete, states: [off, on], parents: [Rain],\n"
        "              cpd: {table: [[0.6, 0.4], [0.99, 0.01]]}}\n"
        "  Wet: {type: gaussian, dim: 1, parents: [Rain, Sprinkler],\n"
        "        cpd: {mean: [[0], [1], [1], [2]], cov: [[[1]], [[1]], [[1]], [[1]]]}}\n"
    )
    for spec, out in (
        (None, tmp_path / "activity.png"),  # the built-in spec by default
        (REPO / "specs" / "three_level_example.yaml", tmp_path / "three.svg"),
        (bn, tmp_path / "bn.png"),
    ):
        args = ["draw", "-o", out] + ([] if spec is None else ["--spec", spec])
        res = run(*args)
        assert res.returncode == 0, res.stderr
        assert out.stat().st_size > 1000
    assert (tmp_path / "activity.png").read_bytes()[:4] == b"\x89PNG"
    assert b"<svg" in (tmp_path / "three.svg").read_bytes()[:500]


@pytest.fixture()
def umask_022():
    old = os.umask(0o022)
    yield
    os.umask(old)


def test_simulate_and_no_clobbering(tmp_path, umask_022):
    out = tmp_path / "sim"
    res = run("simulate", "--out", out, "--reps", "1", "--seed", "3")
    assert res.returncode == 0, res.stderr
    files = sorted(p.name for p in out.iterdir())
    assert len([f for f in files if f.endswith(".csv")]) == 8 and "dataset.yaml" in files
    # the umask's permissions, not mkdtemp's 0700 and mkstemp's 0600
    assert out.stat().st_mode & 0o777 == 0o755
    assert {(out / f).stat().st_mode & 0o777 for f in files} == {0o644}
    before = snapshot(out)
    assert_bad_input(run("simulate", "--out", out, "--reps", "1"), str(out), "--force")
    assert snapshot(out) == before
    assert run("simulate", "--out", out, "--reps", "1", "--force", "-q").returncode == 0


def test_track_a_recording(tmp_path, umask_022):
    pytest.importorskip("cv2")
    from tests.tracking_scenes import object_lift_tilt
    from tracking.render import write_recording

    rec = write_recording(tmp_path / "take", object_lift_tilt("MUG", 8), seed=1)
    assert rec.stat().st_mode & 0o777 == 0o755  # what simulate --render writes
    out = tmp_path / "take.csv"
    res = run("track", rec, "--out", out, "--no-hand")
    assert res.returncode == 0, res.stderr
    assert out.stat().st_mode & 0o777 == 0o644
    assert "tracked 8 frames" in res.stdout
    with open(out) as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 8 and rows[0]["object"] == "MUG" and rows[0]["object_x"] != ""
    # an existing output is kept unless --force
    before = snapshot(out)
    assert_bad_input(run("track", rec, "--out", out, "--no-hand"), str(out), "--force")
    assert snapshot(out) == before
    (rec / "recording.yaml").unlink()
    assert_bad_input(run("track", rec, "--out", tmp_path / "x.csv"), "take")


# ---------------------------------------------------------------------- bad inputs


class Evil:
    """A pickle that would create a file when loaded."""

    def __init__(self, target: str):
        self.target = target

    def __reduce__(self):
        return (open, (self.target, "w"))


@pytest.fixture()
def bad_inputs(user_data, trained, tmp_path):
    """A workspace of broken files, next to a copy of the good ones."""
    good = tmp_path / "good"
    shutil.copytree(user_data / "train", good)
    model = tmp_path / "good_model.npz"
    shutil.copy(trained, model)
    src = (good / "pour_01.csv").read_text().splitlines()

    def variant(name: str, edit) -> Path:
        folder = tmp_path / name
        folder.mkdir()
        lines = list(src)
        edit(lines)
        (folder / "pour_01.csv").write_text("\n".join(lines) + "\n")
        return folder

    col = {c: i for i, c in enumerate(src[0].split(","))}

    def set_cell(lines, row, column, value):
        cells = lines[row].split(",")
        cells[col[column]] = value
        lines[row] = ",".join(cells)

    def drop(lines, *columns):
        keep = [i for c, i in col.items() if c not in columns]
        lines[:] = [",".join(x.split(",")[i] for i in keep) for x in lines]

    w = {
        "good": good,
        "model": model,
        "not_a_number": variant("nan", lambda ls: set_cell(ls, 3, "hand_qw", "abc")),
        "infinite": variant("inf", lambda ls: set_cell(ls, 5, "object_z", "inf")),
        "bad_primitive": variant("prim", lambda ls: set_cell(ls, 2, "primitive", "JUMP")),
        "bad_object": variant("obj", lambda ls: set_cell(ls, 2, "object", "CUP")),
        "no_column": variant("col", lambda ls: drop(ls, "hand_qw")),
        "unlabelled": variant("unl", lambda ls: drop(ls, "task", "primitive")),
    }
    yaml_bad = tmp_path / "broken.yaml"
    yaml_bad.write_text("kind: hhmm\nlevels: [\n  - name: task\n")
    w["yaml_syntax"] = yaml_bad
    spec_bad = tmp_path / "invalid.yaml"
    spec_bad.write_text(
        "kind: hhmm\nlevels:\n  - name: task\n    states: [A, B]\n"
        "  - name: primitive\n    states: [LIFT]\n    models:\n"
        "      A: {children: [LIFT]}\n      C: {children: [LIFT]}\n"
        "observations:\n  hand: {type: gaussian, columns: [hand_x]}\n"
    )
    w["spec_invalid"] = spec_bad
    small = tmp_path / "small.yaml"  # valid, but knows fewer primitives than the data uses
    small.write_text(
        "kind: hhmm\nlevels:\n  - name: task\n    states: [APPRH, SHIFT, RETRT]\n"
        "    grammar: {starts: [APPRH], successors: {APPRH: [SHIFT], SHIFT: [RETRT], RETRT: []}}\n"
        "  - name: primitive\n    states: [APPRH, GRTOP, LIFT, PUTBK, RELSE, RETRT]\n"
        "    models:\n      APPRH: {children: [APPRH]}\n      RETRT: {children: [RETRT]}\n"
        "      SHIFT: {children: [GRTOP, LIFT, PUTBK, RELSE]}\n"
        "observations:\n  hand: {type: gaussian, columns: [hand_x, hand_y, hand_z]}\n"
    )
    w["spec_small"] = small
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(model.read_bytes()[: model.stat().st_size // 2])
    w["corrupt_model"] = corrupt
    w["pickle_target"] = tmp_path / "PWNED"
    evil = tmp_path / "evil.pkl"
    evil.write_bytes(pickle.dumps(Evil(str(w["pickle_target"]))))
    w["pickle"] = evil
    evil_npz = tmp_path / "evil.npz"  # a zip of .npy files, one holding a pickled object array
    np.savez(evil_npz, __header__=np.array([Evil(str(w["pickle_target"]))], dtype=object))
    w["pickle_npz"] = evil_npz
    text = tmp_path / "notes.txt"
    text.write_text("my notes\n")
    w["user_text"] = text
    user_folder = tmp_path / "my_folder"
    user_folder.mkdir()
    (user_folder / "thesis.tex").write_text("\\documentclass{article}\n")
    w["user_folder"] = user_folder
    empty = tmp_path / "empty"
    empty.mkdir()
    w["empty"] = empty
    # a demo's report folder: written by hhmm (it has the marker), and it holds the
    # model and the data that a later command reads from it
    own = tmp_path / "own"
    shutil.copytree(good, own / "data")
    shutil.copy(model, own / "model.npz")
    (own / ".hhmm-output").write_text("written by the hhmm command line\n")
    w["own"] = own
    picture = tmp_path / "holiday.png"
    picture.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4)
    w["user_picture"] = picture
    w["damaged_model"] = _flip_header_byte(model, tmp_path / "damaged.npz")
    # the data-format cases of issue 10, each in its own folder
    w["superscript"] = variant("sup", lambda ls: set_cell(ls, 3, "frame", "\u00b2"))
    w["frame_digits"] = variant("digits", lambda ls: set_cell(ls, 3, "frame", "1" * 30))
    w["mixed_objects"] = variant("mixed", lambda ls: set_cell(ls, 5, "object", "BOX"))

    def huge(lines):
        for r in range(1, len(lines)):
            set_cell(lines, r, "hand_x", "1e300" if r % 2 else "-1e300")

    w["huge_values"] = variant("huge", huge)

    def no_fingers(lines):
        for r in range(1, len(lines)):
            for c in FINGER:
                set_cell(lines, r, c, "")

    w["no_fingers"] = variant("nofingers", no_fingers)
    tiny_fps = variant("fps", lambda ls: None)
    (tiny_fps / "dataset.yaml").write_text("fps: 1.0e-300\n")
    w["tiny_fps"] = tiny_fps
    w["npz_corrupt"] = _corrupt_npz_sequence(good / "pour_01.csv", tmp_path / "npzbad")
    renamed = tmp_path / "npy"
    renamed.mkdir()
    with open(renamed / "pour_01.npz", "wb") as fh:
        np.save(fh, np.zeros((5, 3)))
    w["npy_renamed"] = renamed
    w["root"] = tmp_path
    return w


def _flip_header_byte(model: Path, out: Path) -> Path:
    """A copy of ``model`` with a byte flipped inside its compressed header."""
    shutil.copy(model, out)
    _flip_member_byte(out, "__header__.npy")
    return out


def _corrupt_npz_sequence(csv_path: Path, folder: Path) -> Path:
    """A folder holding ``csv_path`` as a compressed NPZ with one member damaged."""
    folder.mkdir()
    with open(csv_path) as fh:
        rows = list(csv.DictReader(fh))
    cols = {k: np.array([r[k] for r in rows]) for k in rows[0]}
    for k in FEATURES:
        cols[k] = np.array([float(v) if v else np.nan for v in cols[k]])
    cols["frame"] = cols["frame"].astype(int)
    path = folder / "pour_01.npz"
    np.savez_compressed(path, **cols)
    _flip_member_byte(path, "hand_y.npy")
    return folder


def _flip_member_byte(path: Path, member: str) -> None:
    """Flip a byte in the middle of the stored (compressed) data of archive ``member``."""
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo(member)
    data = bytearray(path.read_bytes())
    at = info.header_offset
    start = at + 30 + int.from_bytes(data[at + 26 : at + 28], "little")
    start += int.from_bytes(data[at + 28 : at + 30], "little")
    data[start + info.compress_size // 2] ^= 0xFF
    path.write_bytes(bytes(data))


# (command builder, fragments the one stderr line must contain)
BAD = {
    "missing data folder": (
        lambda w: ["train", "--data", w["root"] / "nowhere", "--out", w["root"] / "m.npz"],
        ["nowhere", "no such file or folder"],
    ),
    "empty data folder": (
        lambda w: ["train", "--data", w["empty"], "--out", w["root"] / "m.npz"],
        ["empty", "no sequence files"],
    ),
    "missing spec": (
        lambda w: ["train", "--spec", w["root"] / "nope.yaml", "--data", w["good"], "--out", w["root"] / "m.npz"],
        ["nope.yaml"],
    ),
    "YAML syntax error": (
        lambda w: ["train", "--spec", w["yaml_syntax"], "--data", w["good"], "--out", w["root"] / "m.npz"],
        ["broken.yaml", "YAML"],
    ),
    "spec fails validation": (
        lambda w: ["draw", "--spec", w["spec_invalid"], "-o", w["root"] / "x.png"],
        ["invalid.yaml", "C"],
    ),
    "not a number": (
        lambda w: ["train", "--data", w["not_a_number"], "--out", w["root"] / "m.npz"],
        ["pour_01.csv", "'hand_qw'", "row 3", "'abc'"],
    ),
    "infinite value": (
        lambda w: ["evaluate", "--model", w["model"], "--data", w["infinite"], "--report", w["root"] / "r"],
        ["pour_01.csv", "'object_z'", "row 5", "infinite"],
    ),
    "unknown primitive": (
        lambda w: ["train", "--data", w["bad_primitive"], "--out", w["root"] / "m.npz"],
        ["pour_01.csv", "'primitive'", "row 2", "JUMP"],
    ),
    "unknown object class": (
        lambda w: ["infer", "--model", w["model"], "--data", w["bad_object"], "--out", w["root"] / "o"],
        ["pour_01.csv", "'object'", "CUP"],
    ),
    "missing column": (
        lambda w: ["train", "--data", w["no_column"], "--out", w["root"] / "m.npz"],
        ["pour_01.csv", "column 'hand_qw' is missing", "observation"],
    ),
    "label the spec does not know": (
        lambda w: ["train", "--spec", w["spec_small"], "--data", w["good"], "--out", w["root"] / "m.npz"],
        ["pour_01.csv", "column 'primitive'", "'GRHDL' is not a state"],
    ),
    "no labels to evaluate": (
        lambda w: ["evaluate", "--model", w["model"], "--data", w["unlabelled"], "--report", w["root"] / "r"],
        ["unl", "no labelled frames", "primitive"],
    ),
    "corrupted model": (
        lambda w: ["evaluate", "--model", w["corrupt_model"], "--data", w["good"], "--report", w["root"] / "r"],
        ["corrupt.npz"],
    ),
    "pickle as model": (
        lambda w: ["infer", "--model", w["pickle"], "--data", w["good"], "--out", w["root"] / "o"],
        ["evil.pkl", "not a model file"],
    ),
    "pickle inside npz": (
        lambda w: ["stream", "--model", w["pickle_npz"], w["good"] / "pour_01.csv", "--no-wait"],
        ["evil.npz"],
    ),
    "text file as model": (
        lambda w: ["evaluate", "--model", w["user_text"], "--data", w["good"], "--report", w["root"] / "r"],
        ["notes.txt", "not a model file"],
    ),
    "folder as model": (
        lambda w: ["infer", "--model", w["good"], "--data", w["good"], "--out", w["root"] / "o"],
        ["good", "is a folder, not a model file"],
    ),
    "model over a user's file": (
        lambda w: ["train", "--data", w["good"], "--out", w["user_text"]],
        ["notes.txt", "not a model file", "not replacing"],
    ),
    "report over a user's folder": (
        lambda w: ["evaluate", "--model", w["model"], "--data", w["good"], "--report", w["user_folder"]],
        ["my_folder", "not written by hhmm"],
    ),
    "stream a missing file": (
        lambda w: ["stream", "--model", w["model"], w["root"] / "gone.csv", "--no-wait"],
        ["gone.csv", "no such file"],
    ),
    "bad option value": (
        lambda w: ["train", "--data", w["good"], "--out", w["root"] / "m.npz", "--top", "half"],
        ["--top", "half"],
    ),
    "zero repetitions": (
        lambda w: ["simulate", "--out", w["root"] / "s", "--reps", "0"],
        ["--reps", "positive integer"],
    ),
    "a demo without a test half": (
        lambda w: ["demo", "--out", w["root"] / "d", "--reps", "1"],
        ["--reps 1", "at least 2"],
    ),
    "picture type": (
        lambda w: ["draw", "-o", w["root"] / "x.txt"],
        ["x.txt", ".png"],
    ),
    # issue 10: an output that holds the command's inputs, even with --force
    "report over the folder of its own model and data": (
        lambda w: ["evaluate", "--model", w["own"] / "model.npz", "--data", w["own"] / "data", "--report", w["own"], "--force"],
        ["own", "holds the command's input", "--force does not change this"],
    ),
    "inference over the folder of its own model": (
        lambda w: ["infer", "--model", w["own"] / "model.npz", "--data", w["good"], "--out", w["own"], "--force"],
        ["own", "holds the command's input"],
    ),
    "inference over its data folder": (
        lambda w: ["infer", "--model", w["model"], "--data", w["own"] / "data", "--out", w["own"] / "data", "--force"],
        ["own/data", "is the command's input"],
    ),
    "inference inside its data folder": (
        lambda w: ["infer", "--model", w["model"], "--data", w["good"], "--out", w["good"] / "pred"],
        ["pred", "is inside the command's input"],
    ),
    "model into its data folder": (
        lambda w: ["train", "--data", w["good"], "--out", w["good"] / "model.npz", "--force"],
        ["model.npz", "is inside the command's input"],
    ),
    "report over a user's folder, even written into": (
        lambda w: ["infer", "--model", w["model"], "--data", w["good"], "--out", w["user_folder"]],
        ["my_folder", "not written by hhmm", "--force"],
    ),
    "drawing over a user's picture": (
        lambda w: ["draw", "-o", w["user_picture"]],
        ["holiday.png", "not drawn by hhmm", "--force"],
    ),
    "model over a model file with a damaged header": (
        lambda w: ["train", "--data", w["good"], "--out", w["damaged_model"]],
        ["damaged.npz", "not a model file", "not replacing"],
    ),
    "damaged model header": (
        lambda w: ["infer", "--model", w["damaged_model"], "--data", w["good"], "--out", w["root"] / "o"],
        ["damaged.npz", "corrupted model file"],
    ),
    # issue 10: sequence data
    "a superscript digit as frame number": (
        lambda w: ["infer", "--model", w["model"], "--data", w["superscript"], "--out", w["root"] / "o"],
        ["pour_01.csv", "'frame'", "row 3", "\u00b2", "not an integer"],
    ),
    "a 30-digit frame number": (
        lambda w: ["train", "--data", w["frame_digits"], "--out", w["root"] / "m.npz"],
        ["pour_01.csv", "'frame'", "row 3", "1" * 30],
    ),
    "two object classes in one file": (
        lambda w: ["infer", "--model", w["model"], "--data", w["mixed_objects"], "--out", w["root"] / "o"],
        ["mixed/pour_01.csv", "'object'", "one value per sequence"],
    ),
    "values near 1e300": (
        lambda w: ["train", "--data", w["huge_values"], "--out", w["root"] / "m.npz"],
        ["huge/pour_01.csv", "column 'hand_x' row 1 (line 2)", "too large"],
    ),
    "values near 1e300 at inference": (
        lambda w: ["evaluate", "--model", w["model"], "--data", w["huge_values"], "--report", w["root"] / "r"],
        ["huge/pour_01.csv", "column 'hand_x' row 1 (line 2)", "too large"],
    ),
    "a feature never observed cannot be standardised": (
        lambda w: ["train", "--data", w["no_fingers"], "--out", w["root"] / "m.npz"],
        ["nofingers", "index_mcp_pitch", "standardised"],
    ),
    "a corrupted member of an npz sequence": (
        lambda w: ["infer", "--model", w["model"], "--data", w["npz_corrupt"], "--out", w["root"] / "o"],
        ["npzbad/pour_01.npz", "not a readable"],
    ),
    "an npy renamed npz": (
        lambda w: ["infer", "--model", w["model"], "--data", w["npy_renamed"], "--out", w["root"] / "o"],
        ["npy/pour_01.npz", "single .npy array"],
    ),
    # issue 10: numbers
    "fps 1e-300": (
        lambda w: ["infer", "--model", w["model"], "--data", w["tiny_fps"], "--out", w["root"] / "o"],
        ["fps/dataset.yaml", "fps", "1e-300"],
    ),
    "playback speed 1e-300": (
        lambda w: ["stream", "--model", w["model"], w["good"] / "pour_01.csv", "--speed", "1e-300"],
        ["--speed", "1e-300"],
    ),
}  # fmt: skip


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_exits_2_and_touches_nothing(case, bad_inputs):
    build, fragments = BAD[case]
    w = bad_inputs
    before = snapshot(w["root"])
    res = run(*build(w))
    print(res.stderr)  # shown with -rP: what the user reads
    assert_bad_input(res, *fragments)
    assert snapshot(w["root"]) == before  # nothing the user owns changed, nothing added
    assert not w["pickle_target"].exists()


def test_force_replaces_what_the_user_allows_and_hhmm_redraws_its_own(bad_inputs):
    w = bad_inputs
    picture = w["user_picture"]
    assert run("draw", "-o", picture, "--force").returncode == 0
    assert picture.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and picture.stat().st_size > 1000
    # now it is hhmm's drawing: drawn again without --force, as a report folder is
    res = run("draw", "-o", picture, "--title", "again")
    assert res.returncode == 0, res.stderr
    svg = w["root"] / "dbn.svg"
    assert run("draw", "-o", svg).returncode == 0 and run("draw", "-o", svg).returncode == 0
    one = w["good"] / "pour_01.csv"
    res = run("infer", "--model", w["model"], "--data", one, "--out", w["user_folder"], "--force")
    assert res.returncode == 0, res.stderr
    assert (w["user_folder"] / "pour_01.csv").is_file()
    assert not (w["user_folder"] / "thesis.tex").exists()  # the user said --force


def test_failed_training_keeps_the_good_model(bad_inputs):
    w = bad_inputs
    before = snapshot(w["model"])
    res = run("train", "--data", w["infinite"], "--out", w["model"])
    assert_bad_input(res, "infinite")
    assert snapshot(w["model"]) == before
    assert not [p for p in w["root"].iterdir() if p.name.startswith(".")]  # no leftovers


# ---------------------------------------------------------------------- in process


def test_internal_error_exit_1_traceback_only_with_debug(monkeypatch, capsys, tmp_path):
    from models import cli
    from models.cli import parser

    def boom(args):
        raise RuntimeError("something broke")

    monkeypatch.setattr(parser, "_cmd_draw", boom)
    assert cli.main(["draw", "-o", str(tmp_path / "x.png")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "internal error" in err and "something broke" in err
    assert "Traceback" not in err
    assert cli.main(["draw", "-o", str(tmp_path / "x.png"), "--debug"]) == 1
    assert "Traceback" in capsys.readouterr().err


def test_atomic_directory_keeps_the_old_folder_on_failure(tmp_path):
    from models.cli.outputs import MARKER, atomic_directory

    target = tmp_path / "report"
    with atomic_directory(target) as tmp:
        (tmp / "a.txt").write_text("first")
    assert (target / MARKER).is_file()
    with pytest.raises(RuntimeError), atomic_directory(target) as tmp:
        (tmp / "a.txt").write_text("half")
        raise RuntimeError("crash while writing")
    assert (target / "a.txt").read_text() == "first"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]


@pytest.mark.slow
@pytest.mark.skipif(
    not os.environ.get("HHMM_RUN_SLOW"), reason="renders and tracks 3,300 frames; HHMM_RUN_SLOW=1"
)
def test_demo_through_rendered_frames_and_the_tracker(tmp_path):
    out = tmp_path / "report"
    res = run("demo", "--render", "--reps", "2", "--max-iter", "2", "--out", out, timeout=900)
    assert res.returncode == 0, res.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["render"] is True and 0 <= summary["primitive_accuracy"] <= 1
    assert len(list((out / "data").glob("*.csv"))) == 16


def test_the_em_summary_names_nodes_from_the_warnings_attribute(caplog):
    """The one-line summary of DegenerateEMWarning names the nodes the warnings carry
    (their ``node`` attribute), whatever their messages say."""
    import logging
    import warnings

    import dbn.cpds
    from models.cli.common import _degenerate_em_summary

    with caplog.at_level(logging.INFO, logger="hhmm"):
        with _degenerate_em_summary():
            warnings.warn(dbn.cpds.DegenerateEMWarning("no data", node="hand"), stacklevel=1)
            warnings.warn(dbn.cpds.DegenerateEMWarning("a 'quoted' text", node="obj"), stacklevel=1)
    line = next(r.getMessage() for r in caplog.records if "regularised" in r.getMessage())
    assert "2 times" in line and "(hand, obj)" in line


def test_stream_with_a_lag_prints_smoothed_beliefs_of_every_frame_once(demo):
    """--lag 0.2: every frame's line once, with its index, the belief about it 0.2 s
    after it arrived (the last ones given the whole file); checked against offline
    smoothing of the prefix."""
    from models.cli.common import _load_model
    from tracking.io import read_metadata
    from tracking.stream import replay

    out, _ = demo
    path = out / "data" / "pour_02.csv"
    res = run("stream", "--model", out / "model.npz", path, "--no-wait", "--lag", "0.2")
    assert res.returncode == 0, res.stderr
    lines = res.stdout.strip().splitlines()
    fps = read_metadata(path.parent)["fps"]
    lag = round(0.2 * fps)
    model = _load_model(out / "model.npz")
    frames = [f for _, f in replay(path, realtime=False)]
    for f in frames:
        for lv in model.levels:
            f.pop(lv, None)
    T = len(frames)
    assert lines[0].split()[:2] == ["frame", "time"]
    rows = [line.split() for line in lines[1:-1]]
    assert [int(r[0]) for r in rows] == list(range(T))
    assert f"lag 0.2 s ({lag} frames) primitive accuracy" in lines[-1]
    top = model.levels[0]
    # the stream enters the object class once known (here from frame 0): the reference
    # is the model with it entered on the task choice, as the offline recogniser does
    from models.activity.recognizer import Recognizer
    from models.hhmm.sequence_obs import entry_factors, modulated_model, sequence_value

    rec = Recognizer(model)
    obs = rec.sequence_observations
    values = [sequence_value({o.column: [f[o.column] for f in frames]}, o) for o in obs]
    # with the emission weights of live inference (the spec's online.weight_scale)
    live = model.reweighted(model.online_weight_scale)
    model = modulated_model(live, entry_factors(obs, values, list(model.states(top))))
    # the belief about frame j, printed once frame j + lag has arrived, is given the
    # features known by then: of frames up to j + lag - delay (a central difference
    # looks delay frames ahead), the whole file's features cut there
    delay = model.online(fps=fps).delay
    assert 0 < delay <= lag
    evidence = model.evidence({k: [f[k] for f in frames] for k in frames[0]})
    for j in (0, T // 2, T - 2, T - 1):
        t = min(j + lag - delay, T - 1)
        prefix = {k: np.asarray(v)[: t + 1] for k, v in evidence.items()}
        p = model.dbn.predict_proba([prefix])[0][top][j]
        best = int(p.argmax())
        assert rows[j][2] == model.states(top)[best]
        assert abs(float(rows[j][3]) - p[best]) <= 0.006


def test_stream_rejects_a_negative_lag(demo):
    out, _ = demo
    res = run("stream", "--model", out / "model.npz", out / "data" / "pour_02.csv", "--lag", "-1")
    assert res.returncode == 2 and "Traceback" not in res.stderr and "--lag" in res.stderr
