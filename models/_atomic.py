"""Write outputs under a temporary name and rename them into place.

The command line never leaves a half-written file or folder over a good one: a file
is written next to its target and moved over it with :func:`os.replace` once it is
complete; a folder (a report) is built in a temporary sibling folder and swapped in
at the end.  A folder is only ever replaced if it is empty or carries the
:data:`MARKER` file that this package writes into every folder it creates, so that
``--out ~/my-data`` can never delete someone's files.

(``tracking.io`` and ``dbn.modelfile`` each keep a private writer for their own file
types; this module serves the report and inference folders and the CLI's CSV files.)
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

__all__ = ["MARKER", "atomic_file", "atomic_directory", "check_replaceable_directory"]

#: written into every folder this package creates; marks it as safe to replace
MARKER = ".hhmm-output"


def _umask() -> int:
    # mkstemp/mkdtemp create private (0600/0700) entries; outputs should get the
    # permissions any other new file of the user gets
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike, mode: str = "w") -> Iterator[IO]:
    """Open a temporary file next to ``path``; on success it replaces ``path``.

    Parameters
    ----------
    path : path
        The target; its folder must exist.
    mode : {'w', 'wb'}
        Text (UTF-8, ``\\n`` line ends) or binary.

    Yields
    ------
    file object
        Write the whole content to it.  If the block raises, the temporary file is
        deleted and ``path`` is left as it was.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        if "b" in mode:
            fh = os.fdopen(fd, mode)
        else:
            fh = os.fdopen(fd, mode, encoding="utf-8", newline="")
        with fh:
            yield fh
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def check_replaceable_directory(path: str | os.PathLike) -> Path:
    """Refuse to replace a folder this package did not write.

    Parameters
    ----------
    path : path

    Returns
    -------
    Path
        ``path``, which does not exist, is an empty folder, or holds :data:`MARKER`.

    Raises
    ------
    NotADirectoryError
        If ``path`` is a file.
    FileExistsError
        If ``path`` is a folder with other content (someone's files).
    """
    path = Path(path)
    if not path.exists() and not path.is_symlink():
        return path
    if not path.is_dir() or path.is_symlink():
        raise NotADirectoryError(f"{path}: exists and is not a folder; not replacing it")
    if any(path.iterdir()) and not (path / MARKER).is_file():
        raise FileExistsError(
            f"{path}: the folder exists and was not written by hhmm; not replacing it "
            "(choose a new or empty folder)"
        )
    return path


@contextlib.contextmanager
def atomic_directory(path: str | os.PathLike) -> Iterator[Path]:
    """Build a folder under a temporary name, then swap it in for ``path``.

    Parameters
    ----------
    path : path
        The target folder; checked with :func:`check_replaceable_directory` first.
        Its parent is created if missing.

    Yields
    ------
    Path
        The temporary folder (already holding :data:`MARKER`) to fill.  If the block
        raises, it is deleted and ``path`` is left as it was.

    Notes
    -----
    POSIX cannot rename a folder over a non-empty one, so an old ``path`` is first
    renamed aside and deleted only after the new folder is in place: at no moment is
    there a half-written folder under the name ``path``.
    """
    path = check_replaceable_directory(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    try:
        os.chmod(tmp, 0o777 & ~_umask())
        (tmp / MARKER).write_text("written by the hhmm command line; safe to replace\n")
        yield tmp
        check_replaceable_directory(path)  # it may have been filled meanwhile
        old = None
        if path.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".old", dir=path.parent))
            os.replace(path, old / path.name)
        try:
            os.replace(tmp, path)
        except BaseException:
            if old is not None:  # put the previous folder back
                os.replace(old / path.name, path)
            raise
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
