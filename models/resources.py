"""The specs shipped with the library, found the same way in a checkout and a wheel.

A wheel carries the repository's ``specs/`` folder as the package ``models.specs``
(pyproject's package data), read with :mod:`importlib.resources`; a checkout or an
editable install, where that package may not be importable, has it beside ``models/``.
"""

from __future__ import annotations

import importlib.util
import os
from importlib.resources import files
from pathlib import Path

__all__ = ["spec_folders", "builtin_spec"]

#: the spec of the paper's recogniser
DEFAULT_SPEC_NAME = "activity"

#: the repository's specs/ folder (a checkout or an editable install)
_CHECKOUT_SPECS = Path(__file__).resolve().parents[1] / "specs"


def spec_folders() -> list[Path]:
    """Where built-in specs may be, in order: the folders of the installed
    ``models.specs`` package, then the repository's ``specs/`` folder."""
    folders = []
    try:
        found = importlib.util.find_spec("models.specs")
    except (ImportError, ValueError):  # not packaged as models.specs
        found = None
    # specs/ has no __init__.py: models.specs is a namespace package, whose folders are
    # its search locations (importlib.resources gives a MultiplexedPath over them)
    if found is not None and found.submodule_search_locations:
        folders += [Path(p) for p in found.submodule_search_locations]
    if _CHECKOUT_SPECS not in folders:
        folders.append(_CHECKOUT_SPECS)
    return folders


def _packaged(stem: str, package: str = "models.specs") -> Path | None:
    """``package``'s ``<stem>.yaml`` through importlib.resources, if installed as a file
    on disk (a spec is read by path)."""
    try:
        resource = files(package) / f"{stem}.yaml"
    except (ImportError, TypeError, ValueError):  # not packaged as models.specs
        return None
    if not resource.is_file():
        return None
    try:
        return Path(os.fspath(resource))
    except TypeError:  # inside a zip archive: not a file of its own
        return None


def builtin_spec(name: str = DEFAULT_SPEC_NAME) -> Path:
    """The path of a spec shipped with the library (``activity``: the paper's model).

    Raises FileNotFoundError naming the folders searched."""
    stem = Path(name).stem
    packaged = _packaged(stem)
    if packaged is not None:
        return packaged
    for folder in spec_folders():
        path = folder / f"{stem}.yaml"
        if path.is_file():
            return path
    looked = ", ".join(str(f) for f in spec_folders())
    raise FileNotFoundError(f"built-in spec '{stem}' not found (looked in {looked})")
