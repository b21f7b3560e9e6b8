"""Read and write manipulation sequences in the format of DATA_FORMAT.md.

A *sequence* is one recorded (or simulated) performance: one row per frame, any
number of named columns.  A column is numeric (a feature: float64, NaN where a value
was lost) or a label column (strings per frame, None where the cell is empty); a CSV
column is numeric when every non-empty cell is a number, and an NPZ column by its
dtype.  Which columns a sequence needs and which label values are allowed is the
model's business (the spec says it: ``models.activity.Recognizer.check``), not this
reader's: nothing here knows a vocabulary.  A sequence is stored as one CSV file (the
default: people open it in a spreadsheet) or one NPZ archive (same column names as
keys, string columns as unicode arrays, read with ``allow_pickle=False``).  A
*dataset* is a folder of such files plus an optional ``dataset.yaml`` (``fps``,
default 30).

Every file that breaks the contract (unreadable, ragged, infinite values, a bad
``frame`` column, ...) raises one :class:`DataFormatError` that names the file, the
row or line, the column, and what was expected.  Rows are counted from 1 for the
first data row; CSV messages also give the line of the file (the header is line 1),
which is what a spreadsheet or an editor shows.  NPZ messages give the 0-based array
index.

Writers validate their input with the same rules as the readers (a file this module
writes always reads back), write to a temporary file in the destination folder and
rename it into place, so a failure never leaves a partial file over a good one, and
refuse to replace an existing file unless ``overwrite=True``.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
import tempfile
import zipfile
import zlib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

__all__ = [
    "DataFormatError",
    "DataFormatWarning",
    "Sequence",
    "SEQUENCE_SUFFIXES",
    "DEFAULT_FPS",
    "sequence_from_columns",
    "read_sequence",
    "read_dataset",
    "read_metadata",
    "write_sequence",
    "write_dataset",
]

DEFAULT_FPS = 30.0
SEQUENCE_SUFFIXES = (".csv", ".npz")
#: the one column name the reader interprets: 0-based consecutive frame indices
FRAME = "frame"
#: an integer as CSV cells spell it: ASCII digits only (str.isdigit also accepts '²')
_INTEGER = re.compile(r"[+-]?[0-9]+", re.ASCII)
#: frame rates outside this range are not a camera's (1e-300 would make every time
#: stamp infinite)
FPS_RANGE = (1e-3, 1e5)
#: the most values one column of an NPZ sequence may declare (checked before loading)
MAX_FRAMES = 10**8


class DataFormatError(ValueError):
    """A sequence file, dataset folder or in-memory table breaks DATA_FORMAT.md.

    The message reads ``<file>: column '<name>' row <r> (line <l>): <what>``, with the
    parts that apply; the parts are also kept as attributes.

    Attributes
    ----------
    file : str or None
    column : str or None
    row : int or None
        1-based data row of a CSV file.
    line : int or None
        Line of the CSV file (the header is line 1).
    index : int or None
        0-based array index (NPZ archives and in-memory tables).
    """

    def __init__(
        self,
        message: str,
        *,
        file: str | os.PathLike | None = None,
        column: str | None = None,
        row: int | None = None,
        line: int | None = None,
        index: int | None = None,
    ):
        self.file = None if file is None else str(file)
        self.column, self.row, self.line, self.index = column, row, line, index
        where = []
        if column is not None:
            where.append(f"column {column!r}")
        if row is not None:
            where.append(f"row {row}" + (f" (line {line})" if line is not None else ""))
        elif line is not None:
            where.append(f"line {line}")
        if index is not None:
            where.append(f"index {index}")
        head = ": ".join(p for p in (self.file, " ".join(where)) if p)
        super().__init__(f"{head}: {message}" if head else message)


class DataFormatWarning(UserWarning):
    """Something in a sequence file was ignored."""


@dataclass(frozen=True, eq=False)
class Sequence:
    """One validated sequence: numeric columns and label columns, per frame.

    Attributes
    ----------
    name : str
        The file name without its suffix (``pour_01``).
    features : dict of str -> ndarray, shape (T,)
        The numeric columns as float64, in file order; NaN where a value was lost (a
        column whose cells are all empty is numeric too: it has nothing to say).
    labels : dict of str -> list of (str or None), length T
        The string columns (``object``, ``task``, a user's ``chore`` ...), in file
        order; None where the cell is empty.
    length : int
        Number of frames T.
    fps : float
    path : Path or None
        The file it was read from.
    """

    name: str
    features: dict[str, np.ndarray]
    labels: dict[str, list[str | None]]
    length: int
    fps: float = DEFAULT_FPS
    path: Path | None = None

    def __len__(self) -> int:
        return self.length

    def label(self, column: str) -> list[str | None]:
        """The strings of a column per frame (None where empty; all None if absent).

        A column whose every non-empty cell is a number was read as numeric; its
        values are given back as the numbers' shortest text (``3`` for 3.0), so that
        state names like ``1`` and ``2`` work as labels too.
        """
        if column in self.labels:
            return list(self.labels[column])
        if column in self.features:
            return [_number_text(x) for x in self.features[column].tolist()]
        return [None] * self.length

    # the label columns of the paper's files (DATA_FORMAT.md); any other is ``label(name)``
    @property
    def object(self) -> list[str | None]:
        """The ``object`` column per frame."""
        return self.label("object")

    @property
    def task(self) -> list[str | None]:
        """The ``task`` column per frame."""
        return self.label("task")

    @property
    def primitive(self) -> list[str | None]:
        """The ``primitive`` column per frame."""
        return self.label("primitive")

    def as_array(self, columns: Iterable[str] | None = None) -> np.ndarray:
        """The features of ``columns`` stacked as a matrix.

        Parameters
        ----------
        columns : iterable of str, optional
            Numeric column names (default: every numeric column, in file order).

        Returns
        -------
        ndarray, shape (T, D)
            A new float64 array; NaN where values are missing.

        Raises
        ------
        KeyError
            If a name is not a numeric column.
        """
        columns = list(self.features if columns is None else columns)
        unknown = [c for c in columns if c not in self.features]
        if unknown:
            raise KeyError(
                f"{self.name}: no numeric column(s) {unknown}; have {list(self.features)}"
            )
        if not columns:
            return np.empty((self.length, 0))
        return np.stack([self.features[c] for c in columns], axis=1)

    @property
    def object_class(self) -> str | None:
        """The object class if one class labels every labelled frame, else None."""
        return _constant(self.object)

    @property
    def sequence_task(self) -> str | None:
        """The task if one task labels every labelled frame, else None."""
        return _constant(self.task)

    def columns(self) -> dict[str, np.ndarray]:
        """All columns as arrays (``frame``, features, labels as unicode with '' for
        missing), the form :func:`write_sequence` and :func:`sequence_from_columns` take.
        """
        out: dict[str, np.ndarray] = {FRAME: np.arange(self.length)}
        out.update({c: v.copy() for c, v in self.features.items()})
        for name, values in self.labels.items():
            out[name] = np.array(["" if v is None else v for v in values], dtype=str)
        return out


def _number_text(x: float) -> str | None:
    if x != x:
        return None
    return str(int(x)) if float(x).is_integer() and abs(x) < 2**53 else repr(x)


def _constant(values: list[str | None]) -> str | None:
    present = {v for v in values if v is not None}
    return present.pop() if len(present) == 1 else None


# ---------------------------------------------------------------- validation (shared)


class _Where:
    """How to name a position in the source in error messages (CSV rows or NPZ index)."""

    def __init__(self, file: str, lines: list[int] | None = None):
        self.file, self.lines = file, lines

    def error(self, message: str, column: str | None = None, i: int | None = None):
        if i is None:
            return DataFormatError(message, file=self.file, column=column)
        if self.lines is None:
            return DataFormatError(message, file=self.file, column=column, index=i)
        return DataFormatError(
            message, file=self.file, column=column, row=i + 1, line=self.lines[i]
        )


def _check_finite(values: np.ndarray, column: str, where: _Where, raw=None) -> np.ndarray:
    bad = np.isinf(values)
    if bad.any():
        i = int(np.argmax(bad))
        shown = repr(raw[i]) if raw is not None else str(float(values[i]))
        raise where.error(
            f"{shown} is infinite (a lost value must be an empty cell or nan)", column, i
        )
    return values


def _check_frames(frames: np.ndarray, where: _Where) -> None:
    expected = np.arange(len(frames))
    wrong = frames != expected
    if wrong.any():
        i = int(np.argmax(wrong))
        raise where.error(
            f"frame {int(frames[i])} where {i} was expected (frames are 0-based and "
            f"consecutive, one row per frame)",
            "frame",
            i,
        )


def _strings(values: Iterable[str]) -> list[str | None]:
    """A label column: blanks stripped, '' mapped to None."""
    return [v.strip() or None for v in values]


def _assemble(
    name: str,
    features: dict[str, np.ndarray],
    labels: dict[str, list[str]],
    length: int,
    fps: float,
    path: Path | None,
) -> Sequence:
    return Sequence(
        name=name,
        features=features,
        labels={c: _strings(v) for c, v in labels.items()},
        length=length,
        fps=fps,
        path=path,
    )


def _check_fps(fps: Any, source: str) -> float:
    ok = isinstance(fps, int | float) and not isinstance(fps, bool)
    if not ok or not math.isfinite(fps) or fps <= 0:
        raise DataFormatError(f"fps must be a positive number, got {fps!r}", file=source)
    low, high = FPS_RANGE
    if not low <= fps <= high:
        raise DataFormatError(
            f"fps must be a positive number of frames per second between {low:g} and "
            f"{high:g}, got {fps!r}",
            file=source,
        )
    return float(fps)


# ---------------------------------------------------------------------------- CSV


def _parse_floats(cells: list[str], column: str, where: _Where) -> np.ndarray | None:
    """The cells as float64 (NaN where empty), or None if some cell is not a number
    (then the column holds labels)."""
    try:
        # fast path: float() accepts 'nan'/'NaN' and surrounding blanks; '' is missing
        values = np.array([float(s) if s else math.nan for s in cells])
    except ValueError:
        values = np.empty(len(cells))
        for i, s in enumerate(cells):
            if not s.strip():
                values[i] = math.nan
                continue
            try:
                values[i] = float(s)
            except ValueError:
                return None
    return _check_finite(values, column, where, cells)


def _parse_frames(cells: list[str], where: _Where) -> np.ndarray:
    """The frame column as 0..T-1, or an error at the first cell that is not its row's
    index (checked on the text, so a 30-digit number never reaches an int64)."""
    for i, s in enumerate(cells):
        t = s.strip()
        if not _INTEGER.fullmatch(t):
            raise where.error(f"{s!r} is not an integer frame index", "frame", i)
        if t.lstrip("+") != str(i) and int(t) != i:
            raise where.error(
                f"frame {t} where {i} was expected (frames are 0-based and "
                f"consecutive, one row per frame)",
                "frame",
                i,
            )
    return np.arange(len(cells))


def _read_csv(path: Path, name: str, fps: float) -> Sequence:
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as e:
        raise DataFormatError(
            f"not UTF-8 text (byte 0x{e.object[e.start]:02x} at offset {e.start})", file=source
        ) from None
    rows: list[list[str]] = []
    lines: list[int] = []
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        for row in reader:
            rows.append(row)
            lines.append(reader.line_num)
    except csv.Error as e:
        raise DataFormatError(f"unreadable CSV ({e})", file=source, line=reader.line_num) from None
    # blank lines at the end are harmless; anywhere else they would shift frames
    while rows and not rows[-1]:
        rows.pop()
        lines.pop()
    if not rows:
        raise DataFormatError("empty file (expected a header row naming the columns)", file=source)
    header = [h.strip() for h in rows[0]]
    seen: dict[str, int] = {}
    for k, h in enumerate(header):
        if h in seen:
            raise DataFormatError(
                f"column {h!r} appears twice in the header (columns {seen[h] + 1} and {k + 1})",
                file=source,
                line=1,
            )
        seen[h] = k
    body, body_lines = rows[1:], lines[1:]
    if not body:
        raise DataFormatError(
            "no data rows (expected one row per frame after the header)", file=source
        )
    for row, line in zip(body, body_lines, strict=True):
        if len(row) != len(header):
            raise DataFormatError(
                f"{len(row)} cells where the header has {len(header)}", file=source, line=line
            )
    where = _Where(source, body_lines)
    cols = dict(zip(header, (list(c) for c in zip(*body, strict=True)), strict=True))
    if FRAME in cols:
        _parse_frames(cols.pop(FRAME), where)
    features, labels = {}, {}
    for c, cells in cols.items():
        values = _parse_floats(cells, c, where)
        if values is None:
            labels[c] = cells
        else:
            features[c] = values
    return _assemble(name, features, labels, len(body), fps, path)


# ---------------------------------------------------------------------------- NPZ


def _validate_arrays(
    arrays: Mapping[str, Any], name: str, fps: float, path: Path | None, where: _Where
) -> Sequence:
    """Validate columns given as arrays (an NPZ archive or an in-memory table)."""
    columns = {k: np.asarray(v) for k, v in arrays.items()}
    for k, v in columns.items():
        if v.ndim != 1:
            raise where.error(f"expected a 1-D array of length T, got shape {v.shape}", k)
    if not columns:
        raise where.error("no columns")
    first = next(iter(columns))
    length = len(columns[first])
    for k, v in columns.items():
        if len(v) != length:
            raise where.error(f"has {len(v)} values where {first!r} has {length}", k)
    if length == 0:
        raise where.error("no frames (every column has length 0)")
    if FRAME in columns:
        frames = columns.pop(FRAME)
        if frames.dtype.kind not in "iu":
            raise where.error(f"expected integer frame indices, got dtype {frames.dtype}", FRAME)
        _check_frames(frames, where)
    features, labels = {}, {}
    for c, v in columns.items():
        if v.dtype.kind in "fiu":
            features[c] = _check_finite(v.astype(np.float64), c, where)
        elif v.dtype.kind == "U":
            labels[c] = v.tolist()
        else:
            raise where.error(
                f"expected a numeric or a unicode string array, got dtype {v.dtype}", c
            )
    return _assemble(name, features, labels, length, fps, path)


def _npz_member(zf: zipfile.ZipFile, info: zipfile.ZipInfo, key: str, source: str) -> np.ndarray:
    """One column of an NPZ archive, its declared shape and dtype checked first."""
    with zf.open(info) as fh:
        version = np.lib.format.read_magic(fh)
        if version not in ((1, 0), (2, 0)):
            raise DataFormatError(f"unsupported .npy version {version}", file=source, column=key)
        read_header = (
            np.lib.format.read_array_header_1_0
            if version == (1, 0)
            else np.lib.format.read_array_header_2_0
        )
        shape, _, dtype = read_header(fh)
        if dtype.hasobject:
            raise DataFormatError(
                f"array {key!r} cannot be loaded safely (it holds Python objects, which "
                "only pickle could read)",
                file=source,
            )
        size = math.prod(shape)
        if size > MAX_FRAMES or size * dtype.itemsize > 2**31:
            raise DataFormatError(
                f"declares shape {shape} of {dtype} ({size} values; at most {MAX_FRAMES} "
                "frames are read)",
                file=source,
                column=key,
            )
        fh.seek(0)
        return np.lib.format.read_array(fh, allow_pickle=False)


def _read_npz(path: Path, name: str, fps: float) -> Sequence:
    source = str(path)
    with open(path, "rb") as fh:
        magic = fh.read(6)
    if magic == b"\x93NUMPY":
        raise DataFormatError("a single .npy array, not an .npz archive", file=source)
    arrays = {}
    try:
        with zipfile.ZipFile(path) as zf:
            members = {i.filename[:-4]: i for i in zf.infolist() if i.filename.endswith(".npy")}
            if not members:
                raise DataFormatError("empty archive (no arrays)", file=source)
            for key, info in members.items():
                arrays[key] = _npz_member(zf, info, key, source)
    except DataFormatError:
        raise
    except (
        OSError,
        ValueError,
        EOFError,
        zipfile.BadZipFile,
        zlib.error,
        NotImplementedError,  # a compression method zipfile does not support
    ) as e:
        raise DataFormatError(f"not a readable .npz archive ({e})", file=source) from None
    return _validate_arrays(arrays, name, fps, path, _Where(source))


# ---------------------------------------------------------------------- public read


def sequence_from_columns(
    columns: Mapping[str, Any], *, name: str = "sequence", fps: float = DEFAULT_FPS
) -> Sequence:
    """Validate an in-memory table (column -> array or list) as a :class:`Sequence`.

    Parameters
    ----------
    columns : mapping of str -> array_like, each of length T
        Numeric columns (NaN = missing) and label columns as strings ('' or None =
        missing); ``frame`` optional integers 0..T-1.
    name : str
        Used in error messages and as the sequence name.
    fps : float

    Returns
    -------
    Sequence

    Raises
    ------
    DataFormatError
        With the same rules and messages as the file readers.
    """
    fixed = {}
    for k, v in columns.items():
        if not isinstance(v, np.ndarray) and any(isinstance(x, str) or x is None for x in v):
            # a list of names (None = unlabelled) is a label column
            v = np.array(["" if x is None else x for x in v], dtype=str)
        fixed[k] = v
    return _validate_arrays(fixed, name, _check_fps(fps, name), None, _Where(name))


def read_metadata(folder: str | os.PathLike) -> dict[str, Any]:
    """The dataset's ``dataset.yaml`` as a dict with ``fps`` filled in (default 30).

    Parameters
    ----------
    folder : path
        A dataset folder; a missing ``dataset.yaml`` gives ``{'fps': 30.0}``.

    Returns
    -------
    dict

    Raises
    ------
    DataFormatError
        If the YAML is malformed, not a mapping, or ``fps`` is not a positive number.
    """
    path = Path(folder) / "dataset.yaml"
    if not path.is_file():
        return {"fps": DEFAULT_FPS}
    try:
        meta = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        line = None if mark is None else mark.line + 1
        raise DataFormatError(f"invalid YAML ({e})", file=path, line=line) from None
    except UnicodeDecodeError:
        raise DataFormatError("not UTF-8 text", file=path) from None
    if meta is None:
        meta = {}
    if not isinstance(meta, dict):
        raise DataFormatError(
            f"expected a mapping (fps: ...), got {type(meta).__name__}", file=path
        )
    meta = dict(meta)
    meta["fps"] = _check_fps(meta.get("fps", DEFAULT_FPS), str(path))
    return meta


def read_sequence(path: str | os.PathLike, *, fps: float | None = None) -> Sequence:
    """Read one sequence file (``.csv`` or ``.npz``).

    Parameters
    ----------
    path : path
    fps : float, optional
        Frame rate; default: the ``fps`` of a ``dataset.yaml`` next to the file, else 30.

    Returns
    -------
    Sequence

    Raises
    ------
    DataFormatError
        If the file is missing, empty or breaks DATA_FORMAT.md; the message names the
        file, the row/line and column, and what was expected.
    """
    path = Path(path)
    if path.suffix.lower() not in SEQUENCE_SUFFIXES:
        raise DataFormatError(
            f"unknown file type {path.suffix!r} (expected one of {', '.join(SEQUENCE_SUFFIXES)})",
            file=path,
        )
    if not path.is_file():
        raise DataFormatError("no such file", file=path)
    fps = read_metadata(path.parent)["fps"] if fps is None else _check_fps(fps, str(path))
    reader = _read_csv if path.suffix.lower() == ".csv" else _read_npz
    return reader(path, path.stem, fps)


def read_dataset(path: str | os.PathLike) -> list[Sequence]:
    """Read a dataset folder (every ``.csv`` / ``.npz`` in it, by name) or one file.

    Parameters
    ----------
    path : path
        A folder (its ``dataset.yaml`` gives fps, default 30; hidden files are skipped)
        or a single sequence file.

    Returns
    -------
    list of Sequence
        Sorted by file name.

    Raises
    ------
    DataFormatError
        If the folder does not exist, holds no sequence file, two files share a name,
        or any file is invalid (the first invalid file is reported).
    """
    path = Path(path)
    if path.is_file():
        return [read_sequence(path)]
    if not path.is_dir():
        raise DataFormatError("no such file or folder", file=path)
    fps = read_metadata(path)["fps"]
    files = sorted(
        p
        for p in path.iterdir()
        if p.suffix.lower() in SEQUENCE_SUFFIXES and not p.name.startswith(".") and p.is_file()
    )
    if not files:
        raise DataFormatError("no sequence files (expected *.csv or *.npz)", file=path)
    stems: dict[str, Path] = {}
    for p in files:
        if p.stem in stems:
            raise DataFormatError(
                f"two files hold sequence {p.stem!r}: {stems[p.stem].name} and {p.name}",
                file=path,
            )
        stems[p.stem] = p
    return [read_sequence(p, fps=fps) for p in files]


# --------------------------------------------------------------------------- write


def _write_csv(seq: Sequence, fh) -> None:
    cols = seq.columns()
    names = list(cols)
    cells = []
    for k in names:
        v = cols[k]
        if k in seq.features:
            # repr: the shortest string that reads back to the same double (exact
            # round trip); NaN (x != x) becomes an empty cell
            cells.append([repr(x) if x == x else "" for x in v.tolist()])
        else:
            cells.append([str(x) for x in v.tolist()])
    text = io.StringIO(newline="")
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(names)
    writer.writerows(zip(*cells, strict=True))
    fh.write(text.getvalue().encode("utf-8"))


def _write_npz(seq: Sequence, fh) -> None:
    np.savez(fh, **seq.columns())


def _umask() -> int:
    """The process's umask (reading it means setting it; it is put back at once)."""
    current = os.umask(0o022)
    os.umask(current)
    return current


def _atomic_write(path: Path, write: Callable, overwrite: bool) -> None:
    """Write via a temporary file in the same folder, then rename into place."""
    if not path.parent.is_dir():
        raise DataFormatError(f"folder {str(path.parent)!r} does not exist", file=path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path}: exists; pass overwrite=True to replace it")
    replacing = path.exists()
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        # mkstemp makes an owner-only (0600) file: give it the mode of the file it
        # replaces, or that of any new file of the user (0666 less the umask)
        os.chmod(tmp, path.stat().st_mode & 0o777 if replacing else 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            if replacing:  # on disk before the rename, so a crash cannot lose the old file
                fh.flush()
                os.fsync(fh.fileno())
        if overwrite:
            os.replace(tmp, path)
        else:
            try:
                # a hard link fails if the name was taken meanwhile: no clobbering race
                os.link(tmp, path)
            except FileExistsError:
                raise FileExistsError(
                    f"{path}: exists; pass overwrite=True to replace it"
                ) from None
            except OSError:  # no hard links on this file system
                os.replace(tmp, path)
            else:
                os.unlink(tmp)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _as_sequence(data: Sequence | Mapping[str, Any], name: str, fps: float | None) -> Sequence:
    if isinstance(data, Sequence):
        return data
    return sequence_from_columns(data, name=name, fps=DEFAULT_FPS if fps is None else fps)


def write_sequence(
    path: str | os.PathLike,
    data: Sequence | Mapping[str, Any],
    *,
    overwrite: bool = False,
) -> Path:
    """Write one sequence as CSV or NPZ (by the suffix of ``path``).

    Parameters
    ----------
    path : path
        Ending in ``.csv`` or ``.npz``; its folder must exist.
    data : Sequence or mapping of str -> array_like
        A table is validated exactly as a file would be, so nothing invalid is written.
    overwrite : bool
        Replace an existing file (atomically); default False raises FileExistsError.

    Returns
    -------
    Path

    Raises
    ------
    DataFormatError
        If ``data`` breaks the format or the suffix is unknown.
    FileExistsError
        If ``path`` exists and ``overwrite`` is False.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SEQUENCE_SUFFIXES:
        raise DataFormatError(
            f"unknown file type {path.suffix!r} (expected one of {', '.join(SEQUENCE_SUFFIXES)})",
            file=path,
        )
    seq = _as_sequence(data, path.stem, None)
    writer = _write_csv if suffix == ".csv" else _write_npz
    _atomic_write(path, lambda fh: writer(seq, fh), overwrite)
    return path


def write_dataset(
    folder: str | os.PathLike,
    sequences: Mapping[str, Sequence | Mapping[str, Any]] | Iterable[Sequence],
    *,
    fps: float = DEFAULT_FPS,
    format: str = "csv",
    overwrite: bool = False,
    metadata: Mapping[str, Any] | None = None,
) -> list[Path]:
    """Write a dataset folder: one file per sequence plus ``dataset.yaml``.

    Everything is validated, and every target name checked, before the first file is
    written, so a bad sequence or an existing file leaves the folder untouched.

    Parameters
    ----------
    folder : path
        Created if missing.
    sequences : mapping name -> (Sequence or table), or iterable of Sequence
        Names become file names (``pour_01`` -> ``pour_01.csv``).
    fps : float
        Written to ``dataset.yaml``.
    format : {"csv", "npz"}
    overwrite : bool
        Replace existing files of the same names; default False raises FileExistsError.
    metadata : mapping, optional
        Extra keys for ``dataset.yaml`` (``description``, ``units``, ...).

    Returns
    -------
    list of Path
        The sequence files, in the order given.
    """
    if format not in ("csv", "npz"):
        raise ValueError(f"format must be 'csv' or 'npz', got {format!r}")
    fps = _check_fps(fps, "fps")
    folder = Path(folder)
    if isinstance(sequences, Mapping):
        items = [(n, _as_sequence(d, n, fps)) for n, d in sequences.items()]
    else:
        items = [(s.name, s) for s in sequences]
    names = [n for n, _ in items]
    if len(set(names)) != len(names):
        raise ValueError(f"duplicate sequence names in {names}")
    targets = [folder / f"{n}.{format}" for n in names]
    meta_path = folder / "dataset.yaml"
    if not overwrite:
        taken = [str(p) for p in targets + [meta_path] if p.exists()]
        if taken:
            raise FileExistsError(
                f"{folder}: would overwrite {', '.join(taken)}; pass overwrite=True to replace"
            )
    folder.mkdir(parents=True, exist_ok=True)
    for target, (_, seq) in zip(targets, items, strict=True):
        write_sequence(target, seq, overwrite=overwrite)
    meta = {"fps": fps, **dict(metadata or {})}
    text = yaml.safe_dump(meta, sort_keys=False).encode("utf-8")
    _atomic_write(meta_path, lambda fh: fh.write(text), overwrite)
    return targets
