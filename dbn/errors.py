"""One hierarchy of typed errors for every public entry point of the engine.

Every message names the parameter, file or YAML path at fault and what was expected,
so that the command line can print it as one line and exit 2.
"""

from __future__ import annotations

__all__ = [
    "DBNError",
    "SpecError",
    "EvidenceError",
    "ZeroProbabilityError",
    "ModelFileError",
    "ParameterError",
]


class DBNError(Exception):
    """Base class of every error the library raises on bad input."""


class ParameterError(DBNError, ValueError):
    """A CPD or model parameter is invalid (shape, normalisation, definiteness).

    Attributes
    ----------
    key : str or None
        The option at fault (``derive``, ``transform`` ...), when the raiser knows it,
        so that a spec reader can extend its YAML path without parsing the message.
    """

    def __init__(self, message: str = "", key: str | None = None):
        self.key = key
        super().__init__(message)


class SpecError(ParameterError):
    """A YAML/dict spec is invalid; the message starts with the YAML path.

    Attributes
    ----------
    path, source : str or None
        The YAML path and the file at fault.
    line, variable : int or str or None
        Set by the readers of text formats (BIF): the line and the variable at fault.
    """

    line: int | None = None
    variable: str | None = None

    def __init__(self, path: str, message: str, source: str | None = None):
        self.path = path
        self.source = source
        self.message = message
        where = f"{source}: " if source else ""
        at = f"{path}: " if path else ""
        super().__init__(f"{where}{at}{message}", key=path or None)


class EvidenceError(DBNError, ValueError):
    """Evidence (observed values, sequences, batches) does not fit the model."""


class ZeroProbabilityError(EvidenceError):
    """The evidence has probability zero under the model.

    Attributes
    ----------
    node : str or None
        A node whose evidence is impossible, when it can be identified.
    frame : int or None
        The time step (0-based) at which the probability vanished.
    sequence : int or None
        Index of the sequence in the batch.
    """

    def __init__(
        self,
        message: str,
        node: str | None = None,
        frame: int | None = None,
        sequence: int | None = None,
    ):
        self.node, self.frame, self.sequence = node, frame, sequence
        super().__init__(message)


class ModelFileError(DBNError, ValueError):
    """A model file is missing, corrupted, of a wrong version, or not a model file."""
