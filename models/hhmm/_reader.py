"""The walk over a ``kind: hhmm`` mapping: typed reads that fail with the YAML path.

Every check of the spec readers (:mod:`models.hhmm._levels`, :mod:`models.hhmm._grammar`,
:mod:`models.hhmm._observations`) goes through :class:`_Ctx`, so that every error is a
:class:`dbn.errors.SpecError` carrying the spec's file (``source``) and the YAML path
(``path``) of the value at fault.
"""

from __future__ import annotations

import itertools
from collections.abc import Collection, Mapping, Sequence

import numpy as np

import dbn


class _Ctx:
    """Raises SpecError with the YAML path and the spec's source file."""

    def __init__(self, source: str | None):
        self.source = source

    def fail(self, path: str, message: str):
        raise dbn.errors.SpecError(path, message, self.source)

    def mapping(self, value, path: str) -> Mapping:
        if not isinstance(value, Mapping):
            self.fail(path, f"expected a mapping, got {type(value).__name__}")
        return value

    def names(self, value, path: str, allowed: Collection[str] | None = None) -> list[str]:
        """Distinct names; ``allowed`` (a dict or set for long lists: it is searched per
        name) restricts them."""
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, Sequence):
            self.fail(path, f"expected a list of names, got {type(value).__name__}")
        out = []
        for i, v in enumerate(value):
            if not isinstance(v, str | int) or isinstance(v, bool):
                self.fail(f"{path}[{i}]", f"expected a name, got {v!r}")
            v = str(v)
            if allowed is not None and v not in allowed:
                self.fail(f"{path}[{i}]", f"unknown state {v!r} (expected one of {_some(allowed)})")
            out.append(v)
        if len(set(out)) != len(out):
            dup = next(v for v in out if out.count(v) > 1)
            self.fail(path, f"{dup!r} is listed twice")
        return out

    def unknown_keys(self, value: Mapping, allowed: set[str], path: str) -> None:
        extra = sorted(set(value) - allowed)
        if extra:
            self.fail(f"{path}.{extra[0]}", f"unknown key (expected one of {sorted(allowed)})")

    def vector(
        self,
        value,
        labels: Sequence[str],
        path: str,
        what: str,
        index: Mapping[str, int] | None = None,
    ) -> np.ndarray:
        """A probability vector over ``labels``: a list or a {label: p} mapping
        (``index``: label -> position, given by callers that read many vectors)."""
        n = len(labels)
        if isinstance(value, Mapping):
            index = _positions(labels) if index is None else index
            vec = np.zeros(n)
            for key, p in value.items():
                if str(key) not in index:
                    self.fail(f"{path}.{key}", f"unknown state (expected one of {_some(labels)})")
                vec[index[str(key)]] = self.number(p, f"{path}.{key}")
            return vec
        try:
            vec = np.asarray(value, dtype=float)
        except (TypeError, ValueError, OverflowError):
            self.fail(path, f"{what} must be numbers, got {value!r}"[:300])
        if vec.shape != (n,):
            self.fail(path, f"{what} has shape {vec.shape}, expected ({n},) over {_some(labels)}")
        if not np.all(np.isfinite(vec)) or np.any(vec < 0):
            self.fail(path, f"{what} must be non-negative numbers, got {vec.tolist()}"[:300])
        return vec

    def number(self, value, path: str, positive: bool = False) -> float:
        """A finite number >= 0 (> 0 with ``positive``)."""
        return dbn.validate.number(value, path, self.source, minimum=0.0, positive=positive)

    def boolean(self, value, path: str) -> bool:
        """true/false, or YAML's yes/no/on/off (the loader keeps those as strings)."""
        return dbn.validate.boolean(value, path, self.source)

    def count(self, value, path: str) -> int:
        """A positive integer (not a float, a string or a bool)."""
        return dbn.validate.count(value, path, self.source)

    def distribution(self, vec: np.ndarray, path: str, what: str, atol: float = 1e-6):
        total = vec.sum()
        if abs(total - 1.0) > atol:
            self.fail(path, f"{what} must sum to 1 (got {total:.6g})")
        return vec / total

    def matrix(self, value, labels: Sequence[str], path: str) -> np.ndarray:
        """A row-stochastic matrix over ``labels``: nested lists or {i: {j: p}}."""
        n = len(labels)
        if isinstance(value, Mapping):
            index = _positions(labels)
            mat = np.zeros((n, n))
            for key, row in value.items():
                if str(key) not in index:
                    self.fail(f"{path}.{key}", f"unknown state (expected one of {_some(labels)})")
                i = index[str(key)]
                mat[i] = self.vector(row, labels, f"{path}.{key}", "a transition row", index)
            missing = np.flatnonzero(mat.sum(axis=1) == 0)
            if missing.size:
                self.fail(path, f"no transition row for {labels[missing[0]]!r}")
        else:
            try:
                mat = np.asarray(value, dtype=float)
            except (TypeError, ValueError, OverflowError):
                self.fail(path, f"transitions must be numbers, got {value!r}"[:300])
            if mat.shape != (n, n):
                self.fail(path, f"transitions have shape {mat.shape}, expected ({n}, {n})")
            if not np.all(np.isfinite(mat)) or np.any(mat < 0):
                self.fail(path, "transitions must be non-negative numbers")
        for i in range(n):
            mat[i] = self.distribution(mat[i], f"{path}[{i}]", f"transition row {labels[i]!r}")
        return mat


def _positions(labels: Sequence[str]) -> dict[str, int]:
    """label -> its position (a dict: searched once per key, not once per list)."""
    return {label: i for i, label in enumerate(labels)}


def _some(labels: Collection[str], limit: int = 20) -> str:
    """The labels for a message, the first ``limit`` of a long list."""
    shown = list(itertools.islice(labels, limit))
    more = f" ... ({len(labels)} in all)" if len(labels) > limit else ""
    return f"{shown}{more}"
