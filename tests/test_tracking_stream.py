"""Tests of tracking.stream: replaying a sequence file frame by frame."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from tracking.io import DataFormatError, read_sequence, write_sequence
from tracking.scene import FEATURE_COLUMNS
from tracking.stream import replay
from tracking.world import simulate_task, trajectory_features


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A noisy simulated sequence (with lost values) written as CSV."""
    folder = tmp_path_factory.mktemp("stream")
    table = trajectory_features(simulate_task("SPRAY", 1), 2)
    table["object_x"][10:14] = np.nan
    table["primitive"][5] = ""
    return write_sequence(folder / "spray_01.csv", table)


class FakeClock:
    """A clock that only advances when the replay sleeps (or the consumer works)."""

    def __init__(self):
        self.now, self.sleeps = 100.0, []

    def __call__(self):
        return self.now

    def sleep(self, seconds):
        self.sleeps.append(seconds)
        self.now += seconds


def test_fast_replay_yields_every_frame_in_order(recording):
    seq = read_sequence(recording)
    frames = list(replay(recording, realtime=False))
    assert [i for i, _ in frames] == list(range(seq.length))
    for i, frame in frames[::17]:
        for c in FEATURE_COLUMNS:
            v = seq.features[c][i]
            assert (math.isnan(frame[c]) and math.isnan(v)) or frame[c] == v
        assert frame["task"] == "SPRAY" and frame["object"] == "SPRAY_BOTTLE"
        assert frame["primitive"] == seq.primitive[i]
    assert math.isnan(frames[11][1]["object_x"]) and frames[5][1]["primitive"] is None
    assert all(type(f["hand_x"]) is float for _, f in frames)


def test_realtime_replay_is_paced_at_the_frame_rate(recording):
    clock = FakeClock()
    n = sum(1 for _ in replay(recording, clock=clock, sleep=clock.sleep))
    assert len(clock.sleeps) == n - 1  # frame 0 is due at once
    assert clock.now - 100.0 == pytest.approx((n - 1) / 30.0)
    assert np.allclose(clock.sleeps, 1 / 30.0)


def test_speed_factor_and_fps_override(recording):
    clock = FakeClock()
    n = sum(1 for _ in replay(recording, speed=2.0, clock=clock, sleep=clock.sleep))
    assert clock.now - 100.0 == pytest.approx((n - 1) / 60.0)
    clock = FakeClock()
    sum(1 for _ in replay(recording, fps=10.0, clock=clock, sleep=clock.sleep))
    assert clock.now - 100.0 == pytest.approx((n - 1) / 10.0)


def test_a_slow_consumer_gets_overdue_frames_without_drift(recording):
    clock = FakeClock()
    stream = replay(recording, clock=clock, sleep=clock.sleep)
    next(stream)
    clock.now += 0.5  # the consumer spent 15 frames' worth of time
    indices = [next(stream)[0] for _ in range(20)]
    assert indices == list(range(1, 21))  # nothing dropped
    assert len(clock.sleeps) == 20 - 15  # the overdue frames came at once
    assert clock.now - 100.0 == pytest.approx(20 / 30.0)  # back on schedule


def test_realtime_with_the_real_clock(tmp_path):
    table = trajectory_features(simulate_task("SHIFT", 0), noise=False)
    short = {k: v[:7] for k, v in table.items()}
    path = write_sequence(tmp_path / "s.csv", short)
    start = time.perf_counter()
    assert len(list(replay(path, speed=2.0))) == 7
    elapsed = time.perf_counter() - start
    assert 6 / 60.0 - 0.01 <= elapsed < 1.0


def test_replay_of_a_loaded_sequence(recording):
    seq = read_sequence(recording)
    assert len(list(replay(seq, realtime=False))) == seq.length


def test_bad_input(tmp_path, recording):
    with pytest.raises(ValueError, match="speed must be positive"):
        replay(recording, speed=0)
    with pytest.raises(ValueError, match="fps must be positive"):
        replay(recording, fps=-30)
    bad = tmp_path / "bad.csv"
    lines = recording.read_text().splitlines()
    k = lines[0].split(",").index("hand_x")
    cells = lines[1].split(",")
    cells[k] = "inf"
    bad.write_text("\n".join([lines[0], ",".join(cells), *lines[2:]]) + "\n")
    stream = replay(bad, realtime=False)
    with pytest.raises(DataFormatError, match=r"bad\.csv: column 'hand_x' row 1 \(line 2\)"):
        next(stream)
