"""Recognition through rendered-and-tracked frames against the direct features (issue 15).

The model is trained as ``hhmm train`` trains it on the world's training sequences:
the paper's spec (``activity``) on the simulator's direct features (the sensor-model
CSVs of :func:`tracking.world.simulate_dataset`), the first half of every task's
repetitions.  The test sequences are then recognised twice:

- from their direct features (what ``hhmm evaluate`` scores), and
- from the features the tracker recovers from RGB-D frames of the same performances
  rendered in a render setting's scene (:mod:`tracking.testbed`: the drawn hand of
  its size and skin, the camera, light and Kinect-like sensor), calibrated from the
  chessboard in the first second and tracked by :class:`tracking.rgbd.FrameTracker`
  as :func:`tracking.rgbd.track_recording` does, then turned into the recorder's
  columns (:func:`tracking.rgbd.features_from_poses`).

The world performs with the right hand, on which the model is trained, so the
settings' scenes are used with the right hand (a left hand's features are the
mirror image, which a right-handed model is not trained on).

Run ``python -m tracking.recognition_check`` (``--help``): it prints both levels'
accuracies for both feature sets and their difference (the acceptance asks for
within 3 points).  Rendering and tracking take about 15-40 s of CPU per sequence.
"""

from __future__ import annotations

import argparse
import itertools
import tempfile
import time
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

__all__ = ["CheckResult", "tracked_features", "recognition_check", "main"]

#: Report settings whose scenes are used by default: the right-handed ones of the
#: first fresh group (:data:`tracking.testbed.SEEN_FRESH_SETTINGS`), both resolutions.
DEFAULT_SETTINGS = ("fresh1", "fresh4", "fresh5", "fresh8")


@dataclass
class CheckResult:
    """What :func:`recognition_check` measured.

    Attributes
    ----------
    sequences : list of str
        The test sequences recognised (names).
    settings : list of str
        The render setting of each.
    direct, tracked : dict
        ``{"task": accuracy, "primitive": accuracy}`` (frame-wise, 0-1) on the direct
        and on the tracked features of those sequences.
    lost : dict
        Share of frames whose hand and whose object the tracker marked lost.
    """

    sequences: list
    settings: list
    direct: dict
    tracked: dict
    lost: dict

    def gap(self) -> dict:
        """Direct minus tracked accuracy per level, in points (percent)."""
        return {k: 100 * (self.direct[k] - self.tracked[k]) for k in self.direct}


def tracked_features(traj, setting) -> tuple[dict, float, float]:
    """Render ``traj`` in ``setting``'s scene, track it and return the recorder's columns.

    Parameters
    ----------
    traj : tracking.scene.Trajectory
        A right-handed performance.
    setting : tracking.testbed.RenderSetting
        The scene (its ``side`` is replaced by ``"right"``).

    Returns
    -------
    columns : dict of str -> ndarray
        :func:`tracking.rgbd.features_from_poses` plus ``task`` and ``primitive``.
    hand_lost, object_lost : float
        Shares of frames marked lost.
    """
    from .calibration import CalibrationError, TableFrame, calibrate_from_frames
    from .rgbd import HAND_BUDGETS, FrameTracker, features_from_poses
    from .testbed import render_setting

    setting = replace(setting, side="right")
    frames = render_setting(setting, traj)
    intr = setting.intrinsics
    first = []
    n_first = max(1, round(traj.fps))
    for f in frames:  # the first second for calibration, as track_recording reads it
        first.append(f)
        if len(first) == n_first:
            break
    try:
        table = calibrate_from_frames([f.color for f in first], intr, (9, 6), 0.025)
    except CalibrationError:
        warnings.warn(
            f"{setting.name}: no chessboard in the first second; the true camera pose is used",
            stacklevel=2,
        )
        table = TableFrame(setting.camera)
    trk = FrameTracker(intr, table, traj.object_class, "right", HAND_BUDGETS["default"], "auto")
    hand, obj = [], []
    for f in itertools.chain(first, frames):
        h, o = trk.step(f.color, f.depth * 0.001)
        hand.append(h)
        obj.append(o)
    hand, obj = np.array(hand), np.array(obj)
    cols = features_from_poses(hand, obj, traj.object_class)
    cols["task"] = np.array([traj.task] * len(traj))
    cols["primitive"] = np.array(traj.primitive)
    return cols, float(np.isnan(hand[:, 0]).mean()), float(np.isnan(obj[:, 0]).mean())


def _accuracies(rec, seqs) -> dict:
    ev = rec.evaluate(seqs)
    return {"task": float(ev.task_accuracy), "primitive": float(ev.primitive_accuracy)}


def recognition_check(
    n_sequences: int = 8,
    settings: tuple[str, ...] = DEFAULT_SETTINGS,
    reps: int = 4,
    seed: int = 0,
    max_iter: int | None = None,
    progress=None,
) -> CheckResult:
    """Train on direct features, test on the direct and the tracked features.

    Parameters
    ----------
    n_sequences : int
        Test sequences recognised (the first of each task's test repetitions first,
        so that 8 cover the 8 tasks).
    settings : tuple of str
        Names in :data:`tracking.testbed.SETTINGS`, used in turn per sequence.
    reps, seed : int
        The simulated dataset (as ``hhmm simulate --reps --seed``); training on the
        first half of every task's repetitions.
    max_iter : int, optional
        EM iterations (default ``hhmm train``'s).
    progress : callable(str), optional
        Called with a line per tracked sequence.

    Returns
    -------
    CheckResult
    """
    from models.activity.recognizer import Recognizer, split_by_repetition
    from models.cli.common import EM_ITERATIONS, _read_data, builtin_spec

    from .testbed import SETTINGS
    from .world import simulate_dataset, simulate_trajectories

    if not settings:
        raise ValueError("settings must name at least one render setting")
    for name in settings:
        if name not in SETTINGS:
            raise ValueError(f"unknown render setting {name!r}; known: {', '.join(SETTINGS)}")
    if n_sequences < 1:
        raise ValueError(f"n_sequences must be at least 1, got {n_sequences}")
    with tempfile.TemporaryDirectory() as tmp:
        simulate_dataset(Path(tmp) / "data", reps=reps, seed=seed)
        seqs = _read_data(Path(tmp) / "data")
    train, test = split_by_repetition(seqs)
    rec = Recognizer(builtin_spec())
    rec.fit(train, max_iter=max_iter or EM_ITERATIONS, seed=seed, progress=False)
    # one test repetition of every task before the second of any
    by_rep: dict[str, list] = {}
    for s in test:
        by_rep.setdefault(str(s["task"][0]), []).append(s)
    order = [s for k in range(reps) for group in by_rep.values() for s in group[k : k + 1]]
    chosen = order[:n_sequences]
    trajs = simulate_trajectories(reps, seed)
    tracked, used, hand_lost, obj_lost = [], [], [], []
    for k, s in enumerate(chosen):
        setting = SETTINGS[settings[k % len(settings)]]
        t0 = time.process_time()
        cols, hl, ol = tracked_features(trajs[s["name"]], setting)
        cols["name"], cols["fps"] = s["name"], s.get("fps")
        tracked.append(cols)
        used.append(setting.name)
        hand_lost.append(hl)
        obj_lost.append(ol)
        if progress is not None:
            progress(
                f"{s['name']} in {setting.name}: hand lost {hl:.0%}, object lost {ol:.0%}, "
                f"{time.process_time() - t0:.0f} s"
            )
    return CheckResult(
        [s["name"] for s in chosen],
        used,
        _accuracies(rec, chosen),
        _accuracies(rec, tracked),
        {"hand": float(np.mean(hand_lost)), "object": float(np.mean(obj_lost))},
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequences", type=int, default=8, help="test sequences tracked (8)")
    ap.add_argument(
        "--settings",
        default=",".join(DEFAULT_SETTINGS),
        help=f"render settings' scenes, comma-separated ({','.join(DEFAULT_SETTINGS)})",
    )
    ap.add_argument("--reps", type=int, default=4, help="repetitions per task (4)")
    ap.add_argument("--seed", type=int, default=0, help="simulation and EM seed (0)")
    ap.add_argument("--max-iter", type=int, default=None, help="EM iterations (hhmm train's)")
    args = ap.parse_args(argv)
    try:
        res = recognition_check(
            args.sequences,
            tuple(s for s in args.settings.split(",") if s),
            args.reps,
            args.seed,
            args.max_iter,
            progress=lambda line: print("  " + line, flush=True),
        )
    except ValueError as e:
        ap.exit(2, f"{ap.prog}: error: {e}\n")
    gap = res.gap()
    print(
        f"recognition on {len(res.sequences)} test sequences ({', '.join(res.sequences)}), "
        f"tracked in {', '.join(sorted(set(res.settings)))}; model trained on direct features"
    )
    for level in ("task", "primitive"):
        print(
            f"  {level:9s}: direct {res.direct[level]:.1%}, tracked {res.tracked[level]:.1%}, "
            f"gap {gap[level]:+.1f} points ({'within' if abs(gap[level]) <= 3 else 'beyond'} 3)"
        )
    print(f"  lost: hand {res.lost['hand']:.1%}, object {res.lost['object']:.1%} of frames")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
