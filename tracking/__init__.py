"""Observation providers: the synthetic world, recorded-data readers and writers, the
replay stream, and (in their own modules) the RGB-D renderer and tracker.

Nothing here imports from :mod:`dbn` or :mod:`models`; OpenCV is imported only by the
modules that need it, not by this package.
"""

from .io import (
    DataFormatError,
    Sequence,
    read_dataset,
    read_sequence,
    write_dataset,
    write_sequence,
)
from .stream import replay
from .world import simulate_dataset, simulate_task, simulate_trajectories, trajectory_features

__all__ = [
    "DataFormatError",
    "Sequence",
    "read_dataset",
    "read_sequence",
    "write_dataset",
    "write_sequence",
    "replay",
    "simulate_dataset",
    "simulate_task",
    "simulate_trajectories",
    "trajectory_features",
]
