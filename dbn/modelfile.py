"""Safe model files: a ``.npz`` archive of arrays plus a JSON header, no pickle.

The header holds the model's spec (its ``to_spec()``, plain data) with every large
numeric list replaced by a reference to an array of the archive.  Loading uses
``np.load(..., allow_pickle=False)`` and ``json``: a model file from a stranger can
hold data, never code.  Writes go to a temporary file that replaces the target only
once complete.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from .errors import DBNError, ModelFileError

__all__ = ["save_model", "load_model", "FORMAT", "VERSION"]

FORMAT = "hhmm-dbn-model"
VERSION = 1
_INLINE_LIMIT = 32  # numeric lists with more entries than this go to arrays


def _is_numeric_list(value: Any) -> bool:
    if not isinstance(value, list) or not value:
        return False
    try:
        arr = np.asarray(value)
    except (ValueError, TypeError):
        return False
    return arr.dtype.kind in "biuf" and arr.size > _INLINE_LIMIT


def _extract(node: Any, arrays: dict, path: str) -> Any:
    if isinstance(node, dict):
        return {k: _extract(v, arrays, f"{path}/{k}") for k, v in node.items()}
    if _is_numeric_list(node):
        key = f"a{len(arrays)}"
        arrays[key] = np.asarray(node)
        return {"__array__": key}
    if isinstance(node, list):
        return [_extract(v, arrays, f"{path}/{i}") for i, v in enumerate(node)]
    return node


def _restore(node: Any, arrays: Any) -> Any:
    if isinstance(node, dict):
        if set(node) == {"__array__"}:
            key = node["__array__"]
            if key not in arrays:
                raise ModelFileError(f"the header refers to a missing array '{key}'")
            return arrays[key].tolist()
        return {k: _restore(v, arrays) for k, v in node.items()}
    if isinstance(node, list):
        return [_restore(v, arrays) for v in node]
    return node


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def save_model(model, path: str | os.PathLike, extra: dict | None = None) -> Path:
    """Write ``model`` (anything with ``to_spec()``) to ``path`` atomically."""
    path = Path(path)
    arrays: dict[str, np.ndarray] = {}
    header = {
        "format": FORMAT,
        "version": VERSION,
        "kind": getattr(model, "kind", None),
        "spec": _extract(model.to_spec(), arrays, ""),
        "extra": extra or {},
    }
    arrays["__header__"] = np.frombuffer(json.dumps(header).encode("utf-8"), dtype=np.uint8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes owner-only files
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def read_model_file(path: str | os.PathLike) -> tuple[dict, dict]:
    """The (header, spec) of a model file, validated; raises ModelFileError."""
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"{path}: model file not found")
    if not zipfile.is_zipfile(path):
        raise ModelFileError(
            f"{path}: not a model file (expected a .npz archive written by save())"
        )
    try:
        with np.load(path, allow_pickle=False) as data:
            if "__header__" not in data.files:
                raise ModelFileError(f"{path}: not a model file (no header)")
            header = json.loads(bytes(data["__header__"]).decode("utf-8"))
            arrays = {k: data[k] for k in data.files if k != "__header__"}
    except ModelFileError:
        raise
    except (
        ValueError,
        OSError,
        zipfile.BadZipFile,
        json.JSONDecodeError,
        UnicodeDecodeError,
    ) as exc:
        raise ModelFileError(f"{path}: corrupted model file ({exc})") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise ModelFileError(
            f"{path}: not a model file of this library (format {header.get('format')!r})"
        )
    if header.get("version") != VERSION:
        raise ModelFileError(
            f"{path}: model file version {header.get('version')} (this library reads {VERSION})"
        )
    spec = _restore(header.get("spec"), arrays)
    if not isinstance(spec, dict):
        raise ModelFileError(f"{path}: the header holds no spec")
    return header, spec


def load_model(path: str | os.PathLike):
    """Load a model written by ``model.save(path)``."""
    from .spec import load

    header, spec = read_model_file(path)
    try:
        model = load(spec)
    except DBNError as exc:
        raise ModelFileError(f"{path}: the stored model is invalid ({exc})") from None
    if header.get("extra") and hasattr(model, "_restore_extra"):
        model._restore_extra(header["extra"])
    return model
