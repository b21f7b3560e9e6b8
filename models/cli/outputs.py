"""Write outputs under a temporary name and rename them into place.

The command line never leaves a half-written file or folder over a good one: a file
is written next to its target and moved over it with :func:`os.replace` once it is
complete; a folder (a report) is built in a temporary sibling folder and swapped in
at the end.  A folder is only ever replaced if it is empty or carries the
:data:`MARKER` file that this package writes into every folder it creates, so that
``--out ~/my-data`` can never delete someone's files.

One rule for every output of the command line: an existing output is replaced only
if this package wrote it (a model file, a folder holding :data:`MARKER`, a picture
carrying :data:`PICTURE_MARK`) and it holds none of the command's inputs; anything
else is refused unless the user passes ``--force``, and an output that is, holds or
lies inside one of the command's inputs is refused even then (:func:`refuse_inputs`).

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

__all__ = [
    "MARKER",
    "PICTURE_MARK",
    "OutputRefused",
    "atomic_file",
    "atomic_directory",
    "check_replaceable_directory",
    "give_user_mode",
    "is_our_picture",
    "refuse_inputs",
]

#: written into every folder this package creates; marks it as safe to replace
MARKER = ".hhmm-output"
#: written into the metadata of every picture this package draws (PNG ``Software``,
#: SVG and PDF ``Creator``), so that a drawing can be redrawn but a user's picture is kept
PICTURE_MARK = "hhmm-manipulation (hhmm draw)"


class OutputRefused(FileExistsError):
    """An output would replace something the user owns or one of the command's inputs."""


def _umask() -> int:
    # mkstemp/mkdtemp create private (0600/0700) entries; outputs should get the
    # permissions any other new file of the user gets
    mask = os.umask(0)
    os.umask(mask)
    return mask


def give_user_mode(path: str | os.PathLike) -> None:
    """Give ``path`` (made private by mkstemp/mkdtemp) the mode of any new file or
    folder of the user: 0666 or 0777 less the umask."""
    full = 0o777 if Path(path).is_dir() else 0o666
    os.chmod(path, full & ~_umask())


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
        give_user_mode(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def refuse_inputs(out: str | os.PathLike, inputs, *, inside: bool = True) -> None:
    """Refuse an output that is one of the command's inputs, or holds one.

    Parameters
    ----------
    out : path
        The output (file or folder) the command would write or replace.
    inputs : iterable of path or None
        The files and folders the command reads (None entries are skipped).
    inside : bool
        Also refuse an ``out`` inside an input folder (a report inside the data folder
        would be read as data next time).

    Raises
    ------
    OutputRefused
        Whatever ``--force`` says: replacing it would destroy the command's own input.
    """
    target = Path(out).resolve()
    for given in inputs:
        if given is None:
            continue
        source = Path(given).resolve()
        if target == source:
            relation = "is"
        elif target in source.parents:
            relation = "holds"
        elif inside and source.is_dir() and source in target.parents:
            relation = "is inside"
        else:
            continue
        raise OutputRefused(
            f"{out}: the output {relation} the command's input {given}; not writing there "
            "(choose another output; --force does not change this)"
        )


def check_replaceable_directory(path: str | os.PathLike, force: bool = False) -> Path:
    """Refuse to replace a folder this package did not write.

    Parameters
    ----------
    path : path
    force : bool
        Replace a non-empty folder without :data:`MARKER` too (the user said so).

    Returns
    -------
    Path
        ``path``, which does not exist, is an empty folder, holds :data:`MARKER`, or
        is a folder and ``force`` is given.

    Raises
    ------
    NotADirectoryError
        If ``path`` is a file.
    OutputRefused
        If ``path`` is a folder with other content (someone's files) and not ``force``.
    """
    path = Path(path)
    if not path.exists() and not path.is_symlink():
        return path
    if not path.is_dir() or path.is_symlink():
        raise NotADirectoryError(f"{path}: exists and is not a folder; not replacing it")
    if not force and any(path.iterdir()) and not (path / MARKER).is_file():
        raise OutputRefused(
            f"{path}: the folder exists and was not written by hhmm; not replacing it "
            "(choose a new or empty folder, or --force to replace it)"
        )
    return path


def is_our_picture(path: str | os.PathLike, limit: int = 2**26) -> bool:
    """Whether the file at ``path`` is a picture this package drew (carries
    :data:`PICTURE_MARK` within its first ``limit`` bytes)."""
    try:
        with open(path, "rb") as fh:
            return PICTURE_MARK.encode() in fh.read(limit)
    except OSError:
        return False


@contextlib.contextmanager
def atomic_directory(path: str | os.PathLike, force: bool = False) -> Iterator[Path]:
    """Build a folder under a temporary name, then swap it in for ``path``.

    Parameters
    ----------
    path : path
        The target folder; checked with :func:`check_replaceable_directory` first.
        Its parent is created if missing.
    force : bool
        Passed to :func:`check_replaceable_directory`.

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
    path = check_replaceable_directory(path, force)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    try:
        give_user_mode(tmp)
        (tmp / MARKER).write_text("written by the hhmm command line; safe to replace\n")
        yield tmp
        check_replaceable_directory(path, force)  # it may have been filled meanwhile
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
