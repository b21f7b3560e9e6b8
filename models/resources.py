"""The specs shipped with the library, found the same way in a checkout and a wheel.

A wheel carries the repository's ``specs/`` folder as the package ``models.specs``
(pyproject's package data), read with :mod:`importlib.resources`; a checkout or an
editable install, where that package may not be importable, has it beside ``models/``.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["spec_folders", "builtin_spec"]

#: the spec of the paper's recogniser
DEFAULT_SPEC_NAME = "activity"


def spec_folders() -> list[Path]:
    """Where built-in specs may be, in order: the installed ``models.specs`` package,
    then the repository's ``specs/`` folder."""
    folders = []
    try:
        from importlib.resources import files

        folders.append(Path(str(files("models.specs"))))
    except (ImportError, TypeError, ValueError):  # not packaged as models.specs
        pass
    folders.append(Path(__file__).resolve().parents[1] / "specs")
    return folders


def builtin_spec(name: str = DEFAULT_SPEC_NAME) -> Path:
    """The path of a spec shipped with the library (``activity``: the paper's model).

    Raises FileNotFoundError naming the folders searched."""
    stem = Path(name).stem
    for folder in spec_folders():
        path = folder / f"{stem}.yaml"
        if path.is_file():
            return path
    looked = ", ".join(str(f) for f in spec_folders())
    raise FileNotFoundError(f"built-in spec '{stem}' not found (looked in {looked})")
