"""The tracker's input errors: one small hierarchy, so that a caller (the ``hhmm``
command line) maps every one of them to "bad input" (exit 2).

Each error carries the file and, where there is one, the field it is about, as
attributes, besides naming them in its message (so that no caller parses messages).
"""

from __future__ import annotations

import os

__all__ = ["RecordingError", "MeshError"]


class RecordingError(ValueError):
    """A recording folder breaks DATA_FORMAT.md; the message names the file and frame
    or field.

    Attributes
    ----------
    path : str or None
        The offending file or folder.
    field : str or None
        The ``recording.yaml`` field (``camera.fx``), a PLY element, or None.
    """

    def __init__(
        self, message: str, path: str | os.PathLike | None = None, field: str | None = None
    ):
        super().__init__(message)
        self.path = None if path is None else str(path)
        self.field = field


class MeshError(RecordingError):
    """A malformed or unusable ``object.ply``; the message names the file and what is
    wrong in it."""
