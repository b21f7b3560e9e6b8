"""Tests of tracking.worlds: whole simulated worlds drawn from a world seed.

References are independent of the code under test: world 0 against the SHA-256 of
main's ``hhmm simulate`` files (tests/data/world0, recorded before worlds existed),
grammars as regular expressions built here from their text, rotations with scipy.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import replace
from itertools import groupby
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from models import cli as cli_main
from tracking.io import read_dataset, read_metadata
from tracking.scene import PRIMITIVES, TASKS
from tracking.world import GRAMMARS, TASK_GRASPS, support_height, task_sequences
from tracking.worlds import (
    FRAME_RATES,
    QUATERNION_SIGNS,
    World,
    draw_world,
    grammar_text,
    simulate_world_dataset,
    simulate_world_trajectories,
    world_features,
)

DATA = Path(__file__).parent / "data" / "world0"
BATCH = [draw_world(w) for w in range(1, 21)]


def _hashes(folder: Path) -> dict[str, str]:
    return {
        p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.glob("*.csv"))
    }


def _reference(name: str) -> dict[str, str]:
    lines = (DATA / name).read_text().split("\n")
    return {n: h for h, n in (line.split() for line in lines if line.strip())}


def _rot(q: np.ndarray) -> Rotation:
    """scipy rotations from (w, x, y, z) quaternions (scipy is x, y, z, w)."""
    return Rotation.from_quat(np.asarray(q)[..., [1, 2, 3, 0]])


def _runs(labels) -> list[str]:
    return [k for k, _ in groupby(labels)]


def _regex(task: str, text: str) -> re.Pattern:
    """A grammar's text as a regular expression over space-terminated labels."""
    grasps = "|".join(sorted({g for gs in TASK_GRASPS[task].values() for g in gs}))
    out = []
    for group, low, high, single in re.findall(r"\(([A-Z ]+)\)\{(\d+),(\d+)\}|(\S+)", text):
        if single:
            out.append(f"(?:{grasps}) " if single == "GRASP" else f"{single} ")
        else:
            out.append(f"(?:{''.join(p + ' ' for p in group.split())}){{{low},{high}}}")
    return re.compile("".join(out))


# --------------------------------------------------------------------- world 0


def test_world0_is_mains_simulator_byte_for_byte(tmp_path):
    """`hhmm simulate --seed 0` (and with --world 0) writes main's CSV bytes."""
    expected = _reference("seed0_reps4.sha256")
    assert len(expected) == 32
    assert cli_main.main(["simulate", "--seed", "0", "--out", str(tmp_path / "a"), "-q"]) == 0
    assert _hashes(tmp_path / "a") == expected
    assert "world" not in read_metadata(tmp_path / "a")  # today's dataset.yaml
    args = ["simulate", "--world", "0", "--out", str(tmp_path / "b"), "-q"]
    assert cli_main.main(args) == 0
    assert _hashes(tmp_path / "b") == expected
    assert read_metadata(tmp_path / "b")["world"]["id"] == 0


def test_world0_other_seed_is_mains(tmp_path):
    simulate_world_dataset(tmp_path, 0, reps=2, seed=5)
    assert _hashes(tmp_path) == _reference("seed5_reps2.sha256")


def test_world0_is_the_original_world():
    w = draw_world(0)
    assert w == World(0) and w.original and w.fps == 30.0 and w.hand == "right"
    assert {t: grammar_text(g) for t, g in w.grammars.items()} == {
        t: grammar_text(g) for t, g in GRAMMARS.items()
    }


# ----------------------------------------------------------- variation drawn


def _expansions(world: World, task: str) -> list[tuple[str, ...]]:
    return task_sequences(task, world.grammars[task])


def test_a_batch_of_worlds_draws_every_listed_variation():
    def some(pred):
        return any(pred(w) for w in BATCH)

    # grammars: a repeated tilt in POUR, two put-downs in SHIFT, a tilt before spraying
    assert some(lambda w: any(s.count("TILT") >= 2 for s in _expansions(w, "POUR")))
    assert some(lambda w: any(s.count("PUTBK") >= 2 for s in _expansions(w, "SHIFT")))
    assert some(
        lambda w: any(
            "TILT" in s and s.index("TILT") < s.index("PERLTGR") for s in _expansions(w, "SPRAY")
        )
    )
    # an optional segment: one world allows a sequence with and without it
    assert some(lambda w: len({len(s) for s in _expansions(w, "HNDOVR")}) > 1)
    for task in TASKS:  # every task has a world with an order the shipped grammar forbids
        shipped = set(task_sequences(task))
        assert some(lambda w, t=task, s=shipped: not set(_expansions(w, t)) <= s), task
    assert {w.hand for w in BATCH} == {"left", "right"}
    fps = {w.fps for w in BATCH}
    assert len(fps) >= 4 and min(fps) >= 15 and max(fps) <= 60 and fps <= set(FRAME_RATES)
    dicts = [w.to_dict()["habits"] for w in BATCH]
    assert {d["pour_tilt"] for d in dicts} == {"left", "right", "away", "towards"}
    opposite = {"left": "right", "right": "left", "away": "towards", "towards": "away"}
    assert any(d["drink_tilt"] == opposite[d["pour_tilt"]] for d in dicts)
    assert any(d["drink_tilt"] == d["pour_tilt"] for d in dicts)
    assert {d["rack"] for d in dicts} == {"left", "right"}
    assert len({d["shift"] for d in dicts}) >= 3 and len({d["handover"] for d in dicts}) >= 3
    speeds = [w.habits.speed for w in BATCH]
    assert min(speeds) < 0.85 and max(speeds) > 1.25
    assert {w.quaternion_sign for w in BATCH} == set(QUATERNION_SIGNS)
    assert len({w.hand_axes for w in BATCH}) >= 5 and len({w.object_axes for w in BATCH}) >= 5
    headings = [w.heading for w in BATCH]
    assert min(headings) < -90 and max(headings) > 90
    assert max(abs(v) for w in BATCH for v in w.table_offset) > 0.15
    assert min(w.noise_scale for w in BATCH) < 0.8 and max(w.noise_scale for w in BATCH) > 2
    assert min(w.dropout_scale for w in BATCH) < 0.5 and max(w.dropout_scale for w in BATCH) > 2
    scales = [s for w in BATCH for s in w.object_scale.values()]
    assert min(scales) < 0.85 and max(scales) > 1.2
    prefs = [p for w in BATCH for p in w.grasp_preference["POUR"]["MUG"]]
    assert min(prefs) < 0.2 and max(prefs) > 0.8


@pytest.mark.parametrize("world", BATCH[:10], ids=lambda w: f"world{w.id}")
def test_drawn_values_stay_in_the_documented_ranges(world):
    h = world.habits
    assert 0.6 <= h.speed <= 1.6 and 0.05 <= h.duration_spread <= 0.25
    assert 0.7 <= h.amplitude <= 1.4 and 0.75 <= h.tilt_scale <= 1.25
    assert 0.5 <= h.arc_scale <= 2.0
    assert all(0.8 <= s <= 1.25 for s in world.object_scale.values())
    assert all(abs(v) <= 0.25 for v in world.table_offset) and -180 <= world.heading <= 180
    assert 0.5 <= world.noise_scale <= 3 and 0.25 <= world.dropout_scale <= 4
    assert 0.3 <= world.sensor.correlation <= 0.9
    assert np.linalg.norm(world.hand_axes) == pytest.approx(1.0)
    assert world.to_dict() == draw_world(world.id).to_dict()  # reproducible from its id
    yaml.safe_load(yaml.safe_dump(world.to_dict()))  # plain YAML values


def test_every_drawn_grammar_is_a_valid_task_grammar():
    for w in [draw_world(i) for i in range(1, 60)]:
        for task in TASKS:
            for seq in _expansions(w, task):
                assert set(seq) <= set(PRIMITIVES), (w.id, task, seq)
                assert seq[0] in ("APPRH", "APTWH") and seq[-2:] == ("RELSE", "RETRT")
                assert all(a != b for a, b in zip(seq, seq[1:], strict=False)), (w.id, seq)
                assert sum(p.startswith("GR") for p in seq) == 1


def test_bad_world_ids_are_refused():
    for bad in (-1, 1.5, "3", True):
        with pytest.raises(ValueError, match="world"):
            draw_world(bad)


# -------------------------------------------------------- physical consistency


@pytest.fixture(scope="module")
def worlds_data():
    """One repetition of every task in six worlds (both hands, several fps)."""
    out = []
    for w in BATCH[:6]:
        out.append((w, simulate_world_trajectories(w, reps=1, seed=2)))
    return out


def test_labels_cover_every_frame_and_follow_the_worlds_grammar(worlds_data):
    for world, trajs in worlds_data:
        for name, traj in trajs.items():
            assert len(traj.primitive) == len(traj) == len(traj.object_pose)
            text = " ".join(_runs(traj.primitive)) + " "
            pattern = _regex(traj.task, grammar_text(world.grammars[traj.task]))
            assert pattern.fullmatch(text), (world.id, name, text)
            assert traj.fps == world.fps
            seconds = len(traj) / traj.fps  # durations are drawn in seconds
            assert 2.0 < seconds < 30.0, (world.id, name, seconds)


def test_held_object_moves_rigidly_with_the_hand(worlds_data):
    for world, trajs in worlds_data:
        for name, traj in trajs.items():
            held = traj.meta["held"]
            assert held.any() and not held[0] and not held[-1]
            hand_r, obj_r = _rot(traj.hand[:, 3:7]), _rot(traj.object_pose[:, 3:])
            offset = hand_r.inv().apply(traj.object_pose[:, :3] - traj.hand[:, :3])[held]
            relative = (hand_r.inv() * obj_r)[held]
            assert np.abs(offset - offset[0]).max() < 1e-9, (world.id, name)
            angle = (relative * relative[0].inv()).magnitude()
            assert angle.max() < 1e-7, (world.id, name)
            # moves while held, rests on the table before the grasp
            assert np.ptp(traj.object_pose[held, :3], axis=0).max() > 0.03
            free = np.flatnonzero(~held)
            before = free[free < np.flatnonzero(held)[0]]
            assert np.abs(traj.object_pose[before] - traj.object_pose[before[0]]).max() == 0.0
            lowest = support_height(
                traj.object_class, traj.object_pose[0, 3:], traj.meta["object_scale"]
            )
            assert traj.object_pose[0, 2] == pytest.approx(lowest, abs=1e-9)


def test_reported_features_keep_the_grip_under_the_worlds_conventions(worlds_data):
    """Without noise, the reported quaternions are true * axes (scipy), so the held
    object's pose in the reported hand frame is still constant."""
    for world, trajs in worlds_data[:4]:
        for name, traj in list(trajs.items())[:3]:
            table = world_features(traj, world, 0, noise=False)
            hq = np.stack([table[f"hand_q{c}"] for c in "wxyz"], 1)
            oq = np.stack([table[f"object_q{c}"] for c in "wxyz"], 1)
            np.testing.assert_allclose(np.linalg.norm(hq, axis=1), 1.0, atol=1e-9)
            want_h = _rot(traj.hand[:, 3:7]) * _rot(world.hand_axes)
            assert (want_h.inv() * _rot(hq)).magnitude().max() < 1e-7, (world.id, name)
            want_o = _rot(traj.object_pose[:, 3:]) * _rot(world.object_axes)
            assert (want_o.inv() * _rot(oq)).magnitude().max() < 1e-7, (world.id, name)
            held = traj.meta["held"]
            relative = (_rot(hq).inv() * _rot(oq))[held]
            assert (relative * relative[0].inv()).magnitude().max() < 1e-7


def test_sign_conventions_show_in_the_data():
    for sign in QUATERNION_SIGNS:
        world = replace(BATCH[0], quaternion_sign=sign)
        traj = simulate_world_trajectories(world, reps=1, seed=1, tasks=["POUR"])["pour_01"]
        w = world_features(traj, world, 3, noise=False)["hand_qw"]
        other = replace(world, quaternion_sign="continuous")
        ref = world_features(traj, other, 3, noise=False)["hand_qw"]
        np.testing.assert_allclose(np.abs(w), np.abs(ref))  # same rotations
        flips = np.sum(np.sign(w[1:]) != np.sign(w[:-1]))
        if sign == "positive_w":
            assert (w >= 0).all()
        elif sign == "per_frame":
            assert flips > len(w) // 4
        elif sign == "negative_start":
            assert w[0] <= 0
        else:
            assert w[0] >= 0


def test_left_hand_is_the_mirrored_performance():
    """A left-handed world's trajectory is the right-handed one mirrored about the
    body's plane x = 0.38, then turned and shifted (orientation H M R diag(1,-1,1))."""
    left = next(w for w in BATCH if w.hand == "left")
    right = replace(left, hand="right", heading=0.0, table_offset=(0.0, 0.0))
    a = simulate_world_trajectories(left, reps=1, seed=0, tasks=["DRINK"])["drink_01"]
    b = simulate_world_trajectories(right, reps=1, seed=0, tasks=["DRINK"])["drink_01"]
    assert a.meta["hand"] == "left" and a.primitive == b.primitive
    turn = Rotation.from_euler("z", left.heading, degrees=True)
    mirrored = b.hand[:, :3] * [-1, 1, 1] + [0.76, 0, 0]
    pivot = np.array([0.38, 0.10, 0.0])
    expected = turn.apply(mirrored - pivot) + pivot + [*left.table_offset, 0.0]
    np.testing.assert_allclose(a.hand[:, :3], expected, atol=1e-9)
    m, n = np.diag([-1.0, 1, 1]), np.diag([1.0, -1, 1])
    rb = _rot(b.hand[:, 3:7]).as_matrix()
    want = Rotation.from_matrix(turn.as_matrix() @ m @ rb @ n)
    assert (want.inv() * _rot(a.hand[:, 3:7])).magnitude().max() < 1e-7
    np.testing.assert_array_equal(a.hand[:, 7:], b.hand[:, 7:])  # same finger angles


def test_directions_follow_the_worlds_convention():
    """The pour tilts the container's top towards the drawn side of the body."""
    base = replace(World(0), id=99, heading=0.0)
    lean = {}
    for side in ("left", "right", "away", "towards"):
        w = replace(base, habits=replace(base.habits, pour_tilt=side))
        traj = simulate_world_trajectories(w, reps=1, seed=0, tasks=["POUR"])["pour_01"]
        tilt = np.flatnonzero(np.array(traj.primitive) == "TILT")[-1]
        up = _rot(traj.object_pose[tilt, 3:]).apply([0.0, 0.0, 1.0])  # the object's top
        lean[side] = up[:2] / np.linalg.norm(up[:2])
    # the person sits at small y facing +y, their right is +x
    assert lean["right"][0] > 0.7 and lean["left"][0] < -0.7
    assert lean["away"][1] > 0.7 and lean["towards"][1] < -0.7


# ------------------------------------------------------------------- datasets


def test_a_worlds_dataset_is_reproducible_from_world_and_seed(tmp_path):
    tasks = ["POUR", "SHIFT"]
    simulate_world_dataset(tmp_path / "a", 4, reps=1, seed=3, tasks=tasks)
    simulate_world_dataset(tmp_path / "b", draw_world(4), reps=1, seed=3, tasks=tasks)
    simulate_world_dataset(tmp_path / "c", 4, reps=1, seed=4, tasks=tasks)
    simulate_world_dataset(tmp_path / "d", 5, reps=1, seed=3, tasks=tasks)
    a, b = _hashes(tmp_path / "a"), _hashes(tmp_path / "b")
    assert a == b and len(a) == 2
    for other in ("c", "d"):
        assert set(_hashes(tmp_path / other).values()).isdisjoint(a.values())
    assert (tmp_path / "a" / "dataset.yaml").read_bytes() == (
        tmp_path / "b" / "dataset.yaml"
    ).read_bytes()


def test_cli_world_writes_eight_reps_and_records_the_world(tmp_path):
    out = tmp_path / "w7"
    assert cli_main.main(["simulate", "--world", "7", "--seed", "1", "--out", str(out), "-q"]) == 0
    names = sorted(p.stem for p in out.glob("*.csv"))
    assert names == sorted(f"{t.lower()}_{r:02d}" for t in TASKS for r in range(1, 9))
    meta = read_metadata(out)
    world = draw_world(7)
    assert meta["fps"] == world.fps and meta["world"] == world.to_dict() and meta["seed"] == 1
    data = read_dataset(out)
    seq = next(s for s in data if s.name == "pour_05")
    assert len(seq) > 0 and set(seq.primitive) <= set(PRIMITIVES)


def test_cli_world_refuses_bad_input(tmp_path, capsys):
    assert cli_main.main(["simulate", "--world", "-1", "--out", str(tmp_path / "x")]) == 2
    args = ["simulate", "--world", "2", "--render", "--out", str(tmp_path / "y"), "-q"]
    assert cli_main.main(args) == 2
    assert "--render" in capsys.readouterr().err
    assert not (tmp_path / "y").exists()
