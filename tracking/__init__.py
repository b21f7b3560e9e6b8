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

#: names served lazily from the OpenCV-backed modules (importing ``tracking`` stays
#: light; ``tracking.track_recording`` imports OpenCV on first use)
_LAZY = {
    "Intrinsics": "camera",
    "KINECT": "camera",
    "KINECT_QVGA": "camera",
    "CameraPose": "camera",
    "HandGeometry": "hand_model",
    "TableFrame": "calibration",
    "calibrate_table": "calibration",
    "CalibrationError": "calibration",
    "Renderer": "render",
    "default_camera": "render",
    "write_recording": "render",
    "RecordingError": "rgbd",
    "track_recording": "rgbd",
    "write_features_csv": "rgbd",
}
__all__ += sorted(_LAZY)


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'tracking' has no attribute '{name}'")
