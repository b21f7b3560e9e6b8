"""Replay a recorded sequence frame by frame, as a live tracker would deliver it.

The online recogniser (``hhmm stream``) consumes frames one at a time; this module
plays a sequence file (or an already loaded :class:`~tracking.io.Sequence`) back at
its frame rate, or as fast as possible for tests and batch runs.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator

from .io import Sequence, read_sequence

__all__ = ["replay"]

Frame = dict[str, float | str | None]


def replay(
    source: str | os.PathLike | Sequence,
    *,
    realtime: bool = True,
    speed: float = 1.0,
    fps: float | None = None,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> Iterator[tuple[int, Frame]]:
    """Yield the frames of a sequence in order, paced at its frame rate.

    Parameters
    ----------
    source : path or Sequence
        A ``.csv`` / ``.npz`` sequence file (validated on open, before the first frame)
        or a loaded sequence.
    realtime : bool
        Pace frames at ``fps * speed`` (default); False yields them as fast as possible.
    speed : float
        Playback speed factor (2.0 = twice as fast as recorded).
    fps : float, optional
        Frame rate; default the sequence's own (``dataset.yaml`` next to the file, or 30).
    clock, sleep : callables
        Time source and sleeper (injectable for tests).

    Yields
    ------
    frame_index : int
        0-based.
    frame : dict
        Every numeric column (float, NaN where lost) and every label column (str, or
        None where the cell is empty) of the sequence.

    Raises
    ------
    tracking.io.DataFormatError
        If the file is invalid (raised by the first ``next()``).
    ValueError
        If ``speed`` or ``fps`` is not positive.

    Notes
    -----
    Frame i is due at ``start + i / (fps * speed)``: the schedule does not drift, and a
    slow consumer gets the overdue frames at once rather than losing them (frames are
    never dropped).
    """
    for name, value in (("speed", speed), ("fps", fps)):
        if value is not None and not value > 0:
            raise ValueError(f"{name} must be positive, got {value!r}")
    return _frames(source, realtime, speed, fps, clock, sleep)


def _frames(source, realtime, speed, fps, clock, sleep) -> Iterator[tuple[int, Frame]]:
    seq = source if isinstance(source, Sequence) else read_sequence(source)
    period = 1.0 / ((fps or seq.fps) * speed)
    # plain Python values per frame: consumers index them without numpy scalars
    columns = {c: v.tolist() for c, v in seq.features.items()}
    columns.update(seq.labels)
    start = clock()
    for i in range(seq.length):
        if realtime:
            wait = start + i * period - clock()
            if wait > 0:
                sleep(wait)
        frame: Frame = {c: v[i] for c, v in columns.items()}
        yield i, frame
