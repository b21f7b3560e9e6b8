"""Tests of tracking.world: the synthetic manipulation world.

Reference values are independent of the code under test: the grammars are written
out here as regular expressions from the paper (Fig. 1, Tables II-III), rotations are
checked with scipy, and the minimum-jerk profile against its closed-form derivatives.
"""

from __future__ import annotations

import re
import subprocess
import sys
from itertools import groupby

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tracking.io import read_dataset, read_metadata
from tracking.scene import (
    FEATURE_COLUMNS,
    OBJECT_CLASSES,
    OBJECTS,
    PRIMITIVES,
    TASKS,
)
from tracking.world import (
    TASK_GRASPS,
    TASK_OBJECTS,
    SensorModel,
    grammar_transitions,
    minimum_jerk,
    simulate_dataset,
    simulate_task,
    simulate_trajectories,
    support_height,
    task_sequences,
    trajectory_features,
)

GRASPS = "(GRTOP|GRHDL|GRMID|GRBOT|GRTUE)"
#: the task grammars, written out independently of tracking.world.GRAMMARS
EXPECTED = {
    "POUR": f"APPRH {GRASPS} LIFT TILT UNTLT PUTBK RELSE RETRT",
    "HNDOVR": f"APPRH {GRASPS} LIFT MVTOU RELSE RETRT",
    "TLUSE": "APPRH GRTUE LIFT (RAITL LWRTL ){2,4}PUTBK RELSE RETRT",
    "SPRAY": "APPRH GRMID LIFT PERLTGR PUTBK RELSE RETRT",
    "DSHWSH": f"APTWH {GRASPS} LIFT INVRT PUTBK RELSE RETRT",
    "DRINK": f"APPRH {GRASPS} LIFT MVTOU TILT UNTLT PUTBK RELSE RETRT",
    "SHIFT": f"APPRH {GRASPS} LIFT PUTBK RELSE RETRT",
    "SPRINKLE": "APPRH (GRTOP|GRMID) LIFT INVRT SHAKE INVRT PUTBK RELSE RETRT",
}
#: every (task, object, grasp) the world allows
COMBOS = [(t, o, g) for t in TASKS for o in TASK_OBJECTS[t] for g in TASK_GRASPS[t][o]]


@pytest.fixture(scope="module")
def dataset():
    """Two repetitions of every task, and a trajectory of every allowed combination."""
    trajs = list(simulate_trajectories(reps=2, seed=3).values())
    trajs += [simulate_task(t, 100 + k, o, grasp=g) for k, (t, o, g) in enumerate(COMBOS)]
    return trajs


def runs(labels):
    return [k for k, _ in groupby(labels)]


def segment(traj, name, which=0):
    return [s for s in traj.meta["segments"] if s[0] == name][which]


def rotations(q):
    return Rotation.from_quat(q, scalar_first=True)


def relative_pose(hand, obj):
    """Object pose in the palm frame: position (T, 3) and rotation."""
    rh = rotations(hand[:, 3:7])
    return rh.inv().apply(obj[:, :3] - hand[:, :3]), rh.inv() * rotations(obj[:, 3:])


# ---------------------------------------------------------------------- reproducibility


def test_same_seed_same_trajectory_and_features():
    a, b = simulate_task("POUR", 7), simulate_task("POUR", 7)
    assert np.array_equal(a.hand, b.hand) and np.array_equal(a.object_pose, b.object_pose)
    assert a.primitive == b.primitive and a.object_class == b.object_class
    fa, fb = trajectory_features(a, 1), trajectory_features(b, 1)
    for c in FEATURE_COLUMNS:
        assert np.array_equal(fa[c], fb[c], equal_nan=True)
    c = simulate_task("POUR", 8)
    assert len(c) != len(a) or not np.allclose(c.hand, a.hand)


def test_generator_argument_is_used():
    rng = np.random.default_rng(5)
    a = simulate_task("SHIFT", rng)
    b = simulate_task("SHIFT", rng)  # the generator moved on
    assert not (len(a) == len(b) and np.allclose(a.hand, b.hand))


def test_a_sequence_does_not_depend_on_what_else_is_simulated():
    alone = simulate_trajectories(reps=2, seed=4, tasks=["DRINK"])["drink_02"]
    full = simulate_trajectories(reps=2, seed=4)["drink_02"]
    assert np.array_equal(alone.hand, full.hand) and alone.primitive == full.primitive


# ------------------------------------------------------------------------- labels


def test_labels_are_valid(dataset):
    for traj in dataset:
        assert traj.task in TASKS and traj.object_class in OBJECT_CLASSES
        assert traj.object_class in TASK_OBJECTS[traj.task]
        assert set(traj.primitive) <= set(PRIMITIVES)
        assert traj.hand.shape == (len(traj), 27) and traj.object_pose.shape == (len(traj), 7)
        assert len(traj.primitive) == len(traj) and traj.fps == 30.0
        assert traj.meta["grasp"] in TASK_GRASPS[traj.task][traj.object_class]


def test_every_task_follows_its_grammar(dataset):
    seen = set()
    for traj in dataset:
        sequence = " ".join(runs(traj.primitive))
        assert re.fullmatch(EXPECTED[traj.task], sequence), (traj.task, sequence)
        assert traj.meta["grasp"] in runs(traj.primitive)
        seen.add(traj.task)
    assert seen == set(TASKS)


def test_grammar_enumeration_matches_the_written_grammars():
    for task in TASKS:
        for seq in task_sequences(task):
            assert re.fullmatch(EXPECTED[task], " ".join(seq)), (task, seq)


def test_grammar_transitions():
    pour = grammar_transitions("POUR")
    assert pour["start"] == ("APPRH",) and pour["end"] == ("RETRT",)
    assert pour["next"]["APPRH"] == ("GRBOT", "GRHDL", "GRMID")
    assert pour["next"]["TILT"] == ("UNTLT",)
    tool = grammar_transitions("TLUSE", independent=False)
    assert tool["start"] == ("GRTUE",) and tool["end"] == ("RELSE",)
    assert tool["next"]["LWRTL"] == ("PUTBK", "RAITL") and tool["next"]["RAITL"] == ("LWRTL",)
    assert "APPRH" not in tool["next"]
    assert grammar_transitions("DSHWSH", independent=False)["start"] == ("APTWH",)


def test_repetition_grasps_and_objects_vary():
    trajs = simulate_trajectories(reps=4, seed=0, tasks=["POUR", "TLUSE"])
    pours = [trajs[f"pour_0{k}"] for k in range(1, 5)]
    assert {t.object_class for t in pours} == {"MUG", "BOTTLE"}
    assert {t.meta["grasp"] for t in pours} == {"GRHDL", "GRMID", "GRBOT"}
    strokes = [runs(trajs[f"tluse_0{k}"].primitive).count("RAITL") for k in range(1, 5)]
    lengths = [len(t) for t in pours]
    assert min(strokes) >= 2 and len(set(lengths)) > 1


def test_task_durations_are_realistic(dataset):
    seconds = [len(t) / t.fps for t in dataset]
    assert 4.0 <= min(seconds) and max(seconds) <= 12.0
    assert 5.0 <= np.median(seconds) <= 9.0


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="unknown task 'BAKE'"):
        simulate_task("BAKE", 0)
    with pytest.raises(ValueError, match="TLUSE is performed with HAMMER, not 'MUG'"):
        simulate_task("TLUSE", 0, "MUG")
    with pytest.raises(ValueError, match="grasp: 'GRHDL' is not allowed"):
        simulate_task("POUR", 0, "BOTTLE", grasp="GRHDL")
    with pytest.raises(ValueError, match="reps must be a positive integer"):
        simulate_trajectories(reps=0)


# --------------------------------------------------------------------- kinematics


def test_minimum_jerk_closed_form():
    t = np.linspace(0, 1, 1001)
    s = minimum_jerk(t)
    assert s[0] == 0 and s[-1] == 1 and np.all(np.diff(s) >= 0)
    assert np.allclose(minimum_jerk(1 - t), 1 - s)  # symmetric about the midpoint
    velocity = 30 * t**2 * (1 - t) ** 2  # ds/dtau, analytic
    assert np.allclose(np.gradient(s, t), velocity, atol=1e-5)
    assert velocity.max() == pytest.approx(1.875, abs=1e-6)  # peak at tau = 1/2
    accel = 60 * t * (1 - t) * (1 - 2 * t)
    assert accel[0] == accel[-1] == 0
    assert np.all(minimum_jerk([-1.0, 2.0]) == [0.0, 1.0])  # clipped


@pytest.mark.parametrize("name", ["APPRH", "RETRT", "LIFT", "PUTBK", "MVTOU"])
def test_moves_start_and_end_at_rest(dataset, name):
    for traj in dataset:
        if name not in traj.primitive:
            continue
        _, a, b = segment(traj, name)
        # include the frame before the segment: its first step starts from rest
        p = traj.hand[max(a - 1, 0) : b, :3]
        speed = np.linalg.norm(np.diff(p, axis=0), axis=1)
        assert speed.max() > 1e-3
        # (the first segment has no frame before it: its first step is the second, at
        # most ~7% of the peak for a min-jerk move of 25+ frames)
        assert speed[0] < 0.1 * speed.max() and speed[-1] < 0.05 * speed.max()


def test_quaternions_unit_and_sign_continuous(dataset):
    for traj in dataset:
        for q in (traj.hand[:, 3:7], traj.object_pose[:, 3:7]):
            assert np.allclose(np.linalg.norm(q, axis=1), 1, atol=1e-12)
            assert np.all(np.sum(q[1:] * q[:-1], axis=1) > 0)
            assert q[0, 0] >= 0


def test_noisy_quaternions_unit_and_continuous(dataset):
    for traj in dataset[:6]:
        f = trajectory_features(traj, 0)
        for cols in (FEATURE_COLUMNS[3:7], FEATURE_COLUMNS[-4:]):
            q = np.stack([f[c] for c in cols], axis=1)
            ok = np.all(np.isfinite(q), axis=1)
            assert np.allclose(np.linalg.norm(q[ok], axis=1), 1, atol=1e-12)
            v = q[ok]
            assert np.all(np.sum(v[1:] * v[:-1], axis=1) > 0)


def test_object_rigidly_held_between_grasp_and_release(dataset):
    for traj in dataset:
        held = traj.meta["held"]
        _, _, grasp_end = segment(traj, traj.meta["grasp"])
        _, release, _ = segment(traj, "RELSE")
        assert np.array_equal(np.flatnonzero(held), np.arange(grasp_end, release))
        # the last grasp frame belongs to the hold too: the grip closes there
        span = slice(grasp_end - 1, release)
        pos, rot = relative_pose(traj.hand[span], traj.object_pose[span])
        assert np.allclose(pos, pos[0], atol=1e-9)
        assert np.all((rot * rot[0].inv()).magnitude() < 1e-9)
        # the hand really moves the object meanwhile
        assert np.ptp(traj.object_pose[span, :3], axis=0).max() > 0.05


def test_object_rests_while_not_held(dataset):
    for traj in dataset:
        _, _, grasp_end = segment(traj, traj.meta["grasp"])
        before = traj.object_pose[:grasp_end]
        assert np.allclose(before, before[0])
        assert np.ptp(traj.hand[:grasp_end, :3], axis=0).max() > 0.1
        _, release, _ = segment(traj, "RELSE")
        after = traj.object_pose[release:]
        if traj.task == "HNDOVR":  # the other person takes it away
            assert np.linalg.norm(after[-1, :3] - after[0, :3]) > 0.1
        else:
            assert np.allclose(after, after[0])


def test_held_pose_is_rigid_within_noise():
    traj = simulate_task("POUR", 11, "MUG", grasp="GRHDL")
    quiet = SensorModel(object_dropouts=0, finger_dropouts=0, hand_dropouts=0, glitches=0)
    f = trajectory_features(traj, 2, sensor=quiet)
    hand = np.stack([f[c] for c in FEATURE_COLUMNS[:7]], axis=1)
    obj = np.stack([f[c] for c in FEATURE_COLUMNS[-7:]], axis=1)
    held = traj.meta["held"]
    pos, rot = relative_pose(hand[held], obj[held])
    true_pos, _ = relative_pose(traj.hand[held], traj.object_pose[held])
    assert np.abs(pos - true_pos).std(axis=0).max() < 0.01  # within the noise
    assert np.degrees((rot * rot[0].inv()).magnitude()).max() < 15
    # while not held, the relation changes by far more than the noise
    pos_all, _ = relative_pose(hand, obj)
    assert np.ptp(pos_all[~held], axis=0).max() > 0.1


def test_objects_never_go_through_the_table(dataset):
    for traj in dataset:
        lowest = traj.object_pose[:, 2] - support_height(traj.object_class, traj.object_pose[:, 3:])
        assert lowest.min() > -1e-9, traj.task
        assert traj.hand[:, 2].min() > 0.03  # the palm stays above the table


def test_support_height_of_standing_objects_is_the_rest_height():
    for name, model in OBJECTS.items():
        yaw = Rotation.from_euler("z", 0.7).as_quat(scalar_first=True)
        assert support_height(name, yaw) == pytest.approx(model.rest_height, abs=1e-3), name


def test_putback_leaves_the_object_resting(dataset):
    up = np.array([0, 0, 1.0])
    for traj in dataset:
        _, _, end = segment(traj, "PUTBK", -1) if "PUTBK" in traj.primitive else (0, 0, 0)
        if not end:
            continue
        pose = traj.object_pose[end - 1]
        assert pose[2] == pytest.approx(support_height(traj.object_class, pose[3:]), abs=1e-9)
        z_axis = rotations(pose[3:]).apply(up)
        expected = -1.0 if traj.task == "DSHWSH" else 1.0  # into the rack upside down
        assert z_axis @ up == pytest.approx(expected, abs=1e-6)


def angle_between(q0, q1):
    return np.degrees((rotations(q1) * rotations(q0).inv()).magnitude())


def test_mirror_primitives_move_in_opposite_directions(dataset):
    for traj in dataset:
        p, q = traj.object_pose[:, :3], traj.object_pose[:, 3:]
        _, a, b = segment(traj, "LIFT")
        assert p[b - 1, 2] - p[a - 1, 2] > 0.04
        if traj.task not in ("HNDOVR",):
            _, a, b = segment(traj, "PUTBK")
            assert p[b - 1, 2] - p[a - 1, 2] < -0.04
        if "TILT" in traj.primitive:
            _, a, b = segment(traj, "TILT")
            tilt = angle_between(q[a - 1], q[b - 1])
            lo, hi = (70, 110) if traj.task == "POUR" else (35, 60)
            assert lo - 1e-6 <= tilt <= hi + 1e-6, (traj.task, tilt)
            _, c, d = segment(traj, "UNTLT")
            assert angle_between(q[c - 1], q[d - 1]) == pytest.approx(tilt, abs=1e-6)
            assert angle_between(q[a - 1], q[d - 1]) < 1e-6  # back where it started
            # the object's axis leans from the vertical during TILT, back during UNTLT
            lean = np.degrees(np.arccos(np.clip(rotations(q).apply([0, 0, 1])[:, 2], -1, 1)))
            assert np.all(np.diff(lean[a:b]) >= -1e-6)
            assert np.all(np.diff(lean[c:d]) <= 1e-6)


def test_inversion_turns_by_180_degrees(dataset):
    for traj in dataset:
        if "INVRT" not in traj.primitive:
            continue
        q = traj.object_pose[:, 3:]
        _, a, b = segment(traj, "INVRT")
        assert angle_between(q[a - 1], q[b - 1]) == pytest.approx(180, abs=1e-6)
        assert rotations(q[b - 1]).apply([0, 0, 1])[2] == pytest.approx(-1, abs=1e-6)


def test_hammering_alternates_up_and_down():
    traj = simulate_task("TLUSE", 2)
    head = traj.object_pose[:, :3] + rotations(traj.object_pose[:, 3:]).apply([0.15, 0, 0])
    strokes = [s for s in traj.meta["segments"] if s[0] in ("RAITL", "LWRTL")]
    assert len(strokes) >= 4
    for name, a, b in strokes:
        rise = head[b - 1, 2] - head[a - 1, 2]
        assert rise > 0.05 if name == "RAITL" else rise < -0.05


def test_trigger_presses_flex_the_index_finger_repeatedly():
    traj = simulate_task("SPRAY", 4)
    _, a, b = segment(traj, "PERLTGR")
    index = traj.hand[a - 1 : b, 7 + 4 * 3]  # FINGERS[3] = index, mcp_pitch
    middle = traj.hand[a - 1 : b, 7 + 4 * 4]
    peaks = np.sum((index[1:-1] > index[:-2]) & (index[1:-1] >= index[2:]))
    assert peaks >= 2 and np.ptp(index) > 0.25
    assert np.ptp(middle) == 0  # only the index presses
    assert np.ptp(traj.object_pose[a:b, :3], axis=0).max() < 0.01  # the bottle stays put


def test_shaking_is_a_small_fast_oscillation():
    traj = simulate_task("SPRINKLE", 6)
    _, a, b = segment(traj, "SHAKE")
    z = traj.hand[a - 1 : b, 2]
    turns = np.sum(np.diff(np.sign(np.diff(z))) != 0)
    assert turns >= 6  # several up-down cycles
    assert 0.01 < np.ptp(z) < 0.06


def test_twisted_approach_arrives_thumb_down():
    for seed in range(3):
        traj = simulate_task("DSHWSH", seed)
        _, _, end = segment(traj, "APTWH")
        thumb = rotations(traj.hand[end - 1, 3:7]).apply([0, 1, 0])  # palm y = thumb side
        assert thumb[2] < -0.9
        _, _, end = segment(traj, "INVRT")
        assert rotations(traj.hand[end - 1, 3:7]).apply([0, 1, 0])[2] > 0.9  # untwisted


def test_grasps_differ_in_posture_and_place():
    def at_grasp(task, obj, grasp, seed):
        traj = simulate_task(task, seed, obj, grasp=grasp)
        _, _, end = segment(traj, grasp)
        return traj.hand[end - 1, 7:], traj.hand[end - 1, 2] - traj.object_pose[end - 1, 2]

    mid = [at_grasp("POUR", "BOTTLE", "GRMID", s) for s in range(4)]
    bot = [at_grasp("POUR", "BOTTLE", "GRBOT", s) for s in range(4)]
    # GRBOT holds lower than GRMID (close, as in the paper's confusion)
    assert max(h for _, h in bot) < min(h for _, h in mid)
    assert min(h for _, h in mid) - max(h for _, h in bot) < 0.08
    hook = at_grasp("POUR", "MUG", "GRHDL", 0)[0]
    wrap = at_grasp("TLUSE", "HAMMER", "GRTUE", 0)[0]
    ring_pip = 4 * 2 + 2  # FINGERS[2] = ring, JOINTS[2] = pip_pitch
    assert hook[ring_pip] > 1.2 and wrap[ring_pip] > 1.2  # curled / tight around the handle
    top = at_grasp("SPRINKLE", "SALT_SHAKER", "GRTOP", 0)[0]
    index_yaw = 4 * 3 + 1  # FINGERS[3] = index, JOINTS[1] = mcp_yaw
    assert top[index_yaw] > 2 * abs(wrap[index_yaw])  # spread over the top


def test_hand_stays_within_the_hand_model_joint_limits(dataset):
    from tracking.hand_model import LOWER, UPPER

    for traj in dataset:
        assert np.all(traj.hand[:, 7:] >= LOWER[7:]) and np.all(traj.hand[:, 7:] <= UPPER[7:])


def test_fingers_flex_during_the_grasp_and_open_on_release(dataset):
    for traj in dataset:
        name, a, b = segment(traj, traj.meta["grasp"])
        flex = traj.hand[:, 7:].reshape(-1, 5, 4)[:, :, [0, 2, 3]].sum(axis=(1, 2))
        assert flex[b - 1] > flex[a - 1] + 1.0, name
        _, c, d = segment(traj, "RELSE")
        assert flex[d - 1] < flex[c - 1] - 1.0


# ------------------------------------------------------------------------- sensor


def test_without_noise_features_are_the_truth(dataset):
    traj = dataset[0]
    f = trajectory_features(traj, noise=False)
    assert np.array_equal(f["hand_x"], traj.hand[:, 0])
    assert np.array_equal(f["object_qz"], traj.object_pose[:, 6])
    assert np.array_equal(f["index_mcp_pitch"], traj.hand[:, 7 + 4 * 3])
    assert np.array_equal(f["ring_dip_pitch"], traj.hand[:, 7 + 4 * 2 + 3])
    assert not any(np.isnan(f[c]).any() for c in FEATURE_COLUMNS)
    assert list(f["primitive"]) == traj.primitive and set(f["task"]) == {traj.task}
    assert np.array_equal(f["frame"], np.arange(len(traj)))


def test_noise_has_the_configured_size():
    traj = simulate_task("POUR", 1)
    quiet = SensorModel(object_dropouts=0, finger_dropouts=0, hand_dropouts=0, glitches=0)
    errors = []
    for seed in range(5):
        f = trajectory_features(traj, seed, sensor=quiet)
        errors.append(f["hand_x"] - traj.hand[:, 0])
    assert np.std(errors) == pytest.approx(quiet.hand_position, rel=0.2)
    lag1 = np.mean([np.corrcoef(e[1:], e[:-1])[0, 1] for e in errors])
    assert lag1 == pytest.approx(quiet.correlation, abs=0.15)  # correlated like a tracker


def nan_runs(mask):
    """(start, length) of the True runs of a boolean mask."""
    edges = np.diff(np.r_[0, mask.astype(int), 0])
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return list(zip(starts, stops - starts, strict=True))


def test_dropouts_are_runs_of_nan_over_whole_groups():
    traj = simulate_task("DRINK", 2)
    busy = SensorModel(object_dropouts=1.0, finger_dropouts=1.0, hand_dropouts=0.5)
    f = trajectory_features(traj, 3, sensor=busy)
    obj = np.isnan(np.stack([f[c] for c in FEATURE_COLUMNS[-7:]], axis=1))
    fingers = np.isnan(np.stack([f[c] for c in FEATURE_COLUMNS[7:19]], axis=1))
    hand = np.isnan(np.stack([f[c] for c in FEATURE_COLUMNS[:7]], axis=1))
    for group in (obj, fingers, hand):
        assert np.all(group.all(axis=1) == group.any(axis=1))  # a group is lost as a whole
    assert np.all(fingers[hand.any(axis=1)])  # losing the hand loses its fingers
    t = len(traj)
    for mask, (lo, _) in (
        (obj[:, 0], busy.object_dropout_frames),
        (hand[:, 0], busy.hand_dropout_frames),
    ):
        found = nan_runs(mask)
        assert len(found) >= 2
        assert all(n >= lo for s, n in found if s + n < t)  # runs, not scattered frames


def test_glitches_are_single_frame_jumps():
    traj = simulate_task("SHIFT", 2)
    jumpy = SensorModel(object_dropouts=0, finger_dropouts=0, hand_dropouts=0, glitches=1.0)
    f = trajectory_features(traj, 4, sensor=jumpy)
    err = np.linalg.norm(
        np.stack([f[c] for c in FEATURE_COLUMNS[:3]], 1) - traj.hand[:, :3], axis=1
    )
    big = err > 0.025
    assert big.sum() >= 1
    assert all(n <= 2 for _, n in nan_runs(big))  # one frame (two if two fall together)


# ------------------------------------------------------------------------ datasets


def test_simulate_dataset_writes_a_readable_labelled_folder(tmp_path):
    paths = simulate_dataset(tmp_path / "ds", reps=4, seed=0)
    assert len(paths) == 32 and paths[0].name == "pour_01.csv"
    assert {p.name for p in paths} == {f"{t.lower()}_0{r}.csv" for t in TASKS for r in range(1, 5)}
    assert read_metadata(tmp_path / "ds")["fps"] == 30.0
    seqs = read_dataset(tmp_path / "ds")
    assert len(seqs) == 32
    by_name = {s.name: s for s in seqs}
    assert by_name["tluse_03"].object_class == "HAMMER"
    assert by_name["pour_01"].sequence_task == "POUR"
    assert any(np.isnan(s.as_array()).any() for s in seqs)  # dropouts made it to disk
    with pytest.raises(FileExistsError):
        simulate_dataset(tmp_path / "ds", reps=1, seed=1)


def test_simulate_dataset_npz_without_noise(tmp_path):
    paths = simulate_dataset(tmp_path, reps=1, seed=2, tasks=["SPRAY"], noise=False, format="npz")
    seq = read_dataset(tmp_path)[0]
    truth = simulate_trajectories(reps=1, seed=2, tasks=["SPRAY"])["spray_01"]
    assert paths[0].suffix == ".npz" and np.array_equal(seq.features["hand_x"], truth.hand[:, 0])


def test_tracking_does_not_import_the_engine():
    code = (
        "import sys, tracking, tracking.world, tracking.io, tracking.stream\n"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('dbn', 'models', 'cv2')]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
