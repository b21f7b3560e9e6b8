"""tracking.recognition_check: rendered-and-tracked features of a performance match its
truth, the check recognises the same sequences from both feature sets, and its command
line refuses bad settings."""

import numpy as np
import pytest

from tracking import recognition_check as rc
from tracking.scene import HAND_POSITION, OBJECT_POSITION
from tracking.testbed import SETTINGS, offset_errors
from tracking.world import simulate_trajectories


def _short(traj, n):
    traj.hand, traj.object_pose, traj.primitive = (
        traj.hand[:n],
        traj.object_pose[:n],
        traj.primitive[:n],
    )
    return traj


def test_tracked_features_follow_the_truth():
    """30 frames of a performance rendered in report1's scene (its own drawn hand) and
    tracked: the palm within 15 mm and the object within 5 mm of the simulator's
    truth (after the constant palm-centre offset), labels carried over."""
    traj = _short(simulate_trajectories(1, 0, ["SHIFT"])["shift_01"], 30)
    cols, hand_lost, obj_lost = rc.tracked_features(traj, SETTINGS["report1"])
    assert len(cols["hand_x"]) == 30 and list(cols["primitive"]) == list(traj.primitive)
    assert set(cols["task"]) == {"SHIFT"}
    hand = np.full((30, 27), np.nan)
    hand[:, :3] = np.column_stack([cols[c] for c in HAND_POSITION])
    hand[:, 3:7] = np.column_stack([cols[c] for c in ("hand_qw", "hand_qx", "hand_qy", "hand_qz")])
    hand[:, 7:] = traj.hand[:, 7:]
    obj = np.column_stack(
        [cols[c] for c in OBJECT_POSITION + ("object_qw", "object_qx", "object_qy", "object_qz")]
    )
    e = offset_errors(hand, obj, traj)
    assert hand_lost <= 0.1 and obj_lost == 0.0
    assert np.nanmedian(e["palm_mm"]) < 15 and np.nanmedian(e["object_mm"]) < 5


def test_check_scores_the_same_sequences(monkeypatch):
    """With the tracker replaced by the direct features themselves, both feature sets
    score the same: the check compares the same sequences, frames and labels."""
    from models.cli.common import _read_data

    direct = {}

    real_read = _read_data

    def spy(path):
        seqs = real_read(path)
        direct.update({s["name"]: s for s in seqs})
        return seqs

    monkeypatch.setattr("models.cli.common._read_data", spy)

    def tracked(traj, setting):
        name = next(
            n
            for n, s in direct.items()
            if len(s["task"]) == len(traj)
            and s["task"][0] == traj.task
            and list(s["primitive"]) == list(traj.primitive)
        )
        cols = {k: v for k, v in direct[name].items() if k not in ("name", "fps", "path")}
        return cols, 0.0, 0.0

    monkeypatch.setattr(rc, "tracked_features", tracked)
    res = rc.recognition_check(n_sequences=3, reps=2, max_iter=2)
    assert len(res.sequences) == 3 and len(set(res.sequences)) == 3
    assert res.direct == res.tracked and res.gap() == {"task": 0.0, "primitive": 0.0}


@pytest.mark.parametrize(
    "argv, says",
    [
        (["--settings", "report99"], "report99"),
        (["--settings", ","], "at least one"),
        (["--sequences", "0"], "n_sequences"),
    ],
)
def test_command_line_refuses_bad_input(argv, says, capsys):
    with pytest.raises(SystemExit) as e:
        rc.main(argv)
    assert e.value.code == 2
    assert says in capsys.readouterr().err
