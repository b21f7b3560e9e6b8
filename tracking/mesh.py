"""Triangle meshes from PLY files (``object.ply`` of DATA_FORMAT.md), read with numpy.

A small reader rather than a dependency: the tracker needs vertex positions and faces
only, which the PLY header describes completely (Turk 1994, "The PLY polygon file
format"); plyfile would add a package for ~150 lines, trimesh a large one.

Supported: ``format ascii 1.0``, ``binary_little_endian 1.0`` and
``binary_big_endian 1.0``; any elements and properties (those other than the
vertices' ``x``, ``y``, ``z`` and the faces' ``vertex_indices`` / ``vertex_index``
list are read past and ignored); polygons of more than three vertices are split into
triangle fans. Everything else (a truncated body, an index past the vertices, a count
the file cannot hold, NaN coordinates) is a :class:`tracking.errors.MeshError` that
names the file and the element.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import MeshError

__all__ = ["TriangleMesh", "read_ply"]

_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}
_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}
_FACE_LISTS = ("vertex_indices", "vertex_index")
_MAX_HEADER = 1 << 16


@dataclass(frozen=True)
class TriangleMesh:
    """A triangle mesh.

    Attributes
    ----------
    vertices : ndarray, shape (V, 3), float
    faces : ndarray, shape (F, 3), int
        Vertex indices of each triangle.
    """

    vertices: np.ndarray
    faces: np.ndarray

    def areas(self) -> np.ndarray:
        """Triangle areas, shape (F,)."""
        a, b, c = (self.vertices[self.faces[:, k]] for k in range(3))
        return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


@dataclass(frozen=True)
class _Property:
    name: str
    dtype: str
    count_dtype: str | None = None  # set for a list property


@dataclass(frozen=True)
class _Element:
    name: str
    count: int
    properties: tuple[_Property, ...]


def _header(data: bytes, path: Path) -> tuple[str | None, list[_Element], int]:
    end = data.find(b"end_header", 0, _MAX_HEADER)
    if not data.startswith(b"ply") or end < 0:
        raise MeshError(f"{path}: not a PLY file (expected 'ply' ... 'end_header')", path)
    stop = data.find(b"\n", end)
    stop = len(data) if stop < 0 else stop + 1
    try:
        lines = data[:end].decode("ascii").splitlines()[1:]
    except UnicodeDecodeError:
        raise MeshError(f"{path}: the PLY header is not ASCII text", path) from None
    fmt, elements = "", []
    for number, line in enumerate(lines, start=2):
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue

        def bad(what: str, number=number, line=line) -> MeshError:
            return MeshError(f"{path}: header line {number} ({line.strip()!r}): {what}", path)

        if words[0] == "format":
            if len(words) != 3 or words[1] not in _FORMATS or words[2] != "1.0":
                raise bad(f"expected 'format' one of {list(_FORMATS)} '1.0'")
            fmt = words[1]
        elif words[0] == "element":
            if len(words) != 3 or not words[2].isascii() or not words[2].isdigit():
                raise bad("expected 'element NAME COUNT'")
            elements.append(_Element(words[1], int(words[2]), ()))
        elif words[0] == "property":
            if not elements:
                raise bad("a property before any element")
            if len(words) == 5 and words[1] == "list":
                if words[2] not in _TYPES or words[3] not in _TYPES or words[2][0] == "f":
                    raise bad("expected 'property list COUNT_TYPE ITEM_TYPE NAME'")
                prop = _Property(words[4], _TYPES[words[3]], _TYPES[words[2]])
            elif len(words) == 3 and words[1] in _TYPES:
                prop = _Property(words[2], _TYPES[words[1]])
            else:
                raise bad(f"expected 'property TYPE NAME' with a TYPE of {sorted(_TYPES)}")
            last = elements[-1]
            elements[-1] = _Element(last.name, last.count, (*last.properties, prop))
        else:
            raise bad("unknown header keyword")
    if not fmt:
        raise MeshError(f"{path}: the PLY header has no 'format' line", path)
    return _FORMATS[fmt], elements, stop


class _Reader:
    """Reads the elements of a PLY body one after the other."""

    def __init__(self, data: bytes, start: int, order: str | None, path: Path):
        self.data, self.pos, self.order, self.path = data, start, order, path
        if order is None:
            self.lines = data[start:].decode("ascii", errors="replace").splitlines()
            self.line = 0

    def error(self, element: _Element, what: str) -> MeshError:
        return MeshError(f"{self.path}: element '{element.name}': {what}", self.path, element.name)

    def read(self, element: _Element) -> dict[str, object]:
        """``{property: values}``: an array (count,) for a scalar property, a list of
        arrays for a list property."""
        if self.order is None:
            return self._ascii(element)
        return self._binary(element)

    def _ascii(self, element: _Element) -> dict[str, object]:
        n = element.count
        if self.line + n > len(self.lines):
            raise self.error(
                element, f"{n} rows declared, the file ends after {len(self.lines) - self.line}"
            )
        rows = self.lines[self.line : self.line + n]
        self.line += n
        props = element.properties
        try:
            if all(p.count_dtype is None for p in props):
                table = np.array(" ".join(rows).split(), dtype=float)
                if table.size != n * len(props):
                    raise ValueError
                table = table.reshape(n, len(props))
                return {p.name: table[:, i] for i, p in enumerate(props)}
            out: dict[str, list] = {p.name: [] for p in props}
            for row in rows:
                words = row.split()
                k = 0
                for p in props:
                    if p.count_dtype is None:
                        out[p.name].append(float(words[k]))
                        k += 1
                    else:
                        m = int(words[k])
                        out[p.name].append(np.array(words[k + 1 : k + 1 + m], dtype=np.int64))
                        if len(out[p.name][-1]) != m:
                            raise ValueError
                        k += 1 + m
                if k != len(words):
                    raise ValueError
            return {
                p.name: np.array(out[p.name]) if p.count_dtype is None else out[p.name]
                for p in props
            }
        except (ValueError, IndexError):
            raise self.error(
                element, f"a row that does not match its properties {[p.name for p in props]}"
            ) from None

    def _take(self, element: _Element, nbytes: int) -> bytes:
        if self.pos + nbytes > len(self.data):
            raise self.error(element, f"{element.count} rows declared, the file ends before them")
        chunk = self.data[self.pos : self.pos + nbytes]
        self.pos += nbytes
        return chunk

    def _binary(self, element: _Element) -> dict[str, object]:
        o, n, props = self.order, element.count, element.properties
        if all(p.count_dtype is None for p in props):
            dtype = np.dtype([(f"p{i}", o + p.dtype) for i, p in enumerate(props)])
            rows = np.frombuffer(self._take(element, dtype.itemsize * n), dtype)
            return {p.name: rows[f"p{i}"].astype(float) for i, p in enumerate(props)}
        if len(props) == 1:
            # one list property (a face element): if every row has the first row's
            # count, the element is one fixed-size record per row
            p = props[0]
            cdt, idt = np.dtype(o + p.count_dtype), np.dtype(o + p.dtype)
            if n == 0:
                return {p.name: []}
            first = np.frombuffer(self._take(element, cdt.itemsize), cdt)[0]
            self.pos -= cdt.itemsize
            dtype = np.dtype([("n", cdt), ("i", idt, (int(first),))])
            if self.pos + dtype.itemsize * n <= len(self.data):
                rows = np.frombuffer(self.data, dtype, n, self.pos)
                if np.all(rows["n"] == first):
                    self.pos += dtype.itemsize * n
                    return {p.name: rows["i"].astype(np.int64)}
        return self._binary_rows(element)

    def _binary_rows(self, element: _Element) -> dict[str, object]:
        """Row by row: elements whose lists vary in length (rare, small)."""
        o = self.order
        out: dict[str, list] = {p.name: [] for p in element.properties}
        for _ in range(element.count):
            for p in element.properties:
                if p.count_dtype is None:
                    dt = np.dtype(o + p.dtype)
                    out[p.name].append(
                        float(np.frombuffer(self._take(element, dt.itemsize), dt)[0])
                    )
                else:
                    cdt, idt = np.dtype(o + p.count_dtype), np.dtype(o + p.dtype)
                    m = int(np.frombuffer(self._take(element, cdt.itemsize), cdt)[0])
                    if m < 0:
                        raise self.error(element, f"a list of {m} items")
                    items = np.frombuffer(self._take(element, idt.itemsize * m), idt)
                    out[p.name].append(items.astype(np.int64))
        return {
            p.name: np.array(out[p.name]) if p.count_dtype is None else out[p.name]
            for p in element.properties
        }


def _triangles(indices, element: _Element, reader: _Reader) -> np.ndarray:
    """Triangle fans of the faces' vertex-index lists, shape (F, 3)."""
    if isinstance(indices, np.ndarray):  # fixed-size rows
        if indices.shape[1] < 3:
            raise reader.error(element, f"faces of {indices.shape[1]} vertices")
        k = indices.shape[1]
        fans = [indices[:, [0, j, j + 1]] for j in range(1, k - 1)]
        return np.concatenate(fans) if fans else np.zeros((0, 3), np.int64)
    tris = []
    for face in indices:
        if len(face) < 3:
            raise reader.error(element, f"a face of {len(face)} vertices")
        tris.extend((face[0], face[j], face[j + 1]) for j in range(1, len(face) - 1))
    return np.array(tris, np.int64).reshape(-1, 3)


def read_ply(path: str | os.PathLike, max_bytes: int = 1 << 30) -> TriangleMesh:
    """Read a triangle mesh from a PLY file.

    Parameters
    ----------
    path : path
    max_bytes : int
        Larger files are refused (an object's mesh is a few MB).

    Returns
    -------
    TriangleMesh
        Vertices as given (no unit conversion), faces as triangles.

    Raises
    ------
    MeshError
        Not a PLY file, an unsupported or malformed header, a body that does not
        match the header, no ``vertex`` element with ``x``, ``y``, ``z``, no ``face``
        element with a vertex-index list, an index outside the vertices, non-finite
        coordinates, or no triangle of non-zero area.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise MeshError(f"{path}: {size} bytes; more than {max_bytes} for one object", path)
        data = path.read_bytes()
    except OSError as e:
        raise MeshError(f"{path}: cannot read ({e.strerror or e})", path) from None
    order, elements, start = _header(data, path)
    reader = _Reader(data, start, order, path)
    vertices = faces = None
    for element in elements:
        # a row takes at least one byte (binary) or two characters (ASCII): a count
        # the rest of the file cannot hold is refused before anything is allocated
        if element.count > len(data) - start:
            raise reader.error(element, f"{element.count} rows declared in a {size}-byte file")
        if element.count and not element.properties:
            raise reader.error(element, "rows without properties")
        values = reader.read(element)
        if element.name == "vertex":
            missing = [c for c in "xyz" if c not in values]
            if missing:
                raise reader.error(element, f"no {' '.join(missing)} propert(ies)")
            vertices = np.stack([np.asarray(values[c], float) for c in "xyz"], axis=1)
        elif element.name == "face":
            name = next((k for k in _FACE_LISTS if k in values), None)
            if name is None:
                raise reader.error(element, f"no vertex-index list ({' or '.join(_FACE_LISTS)})")
            faces = _triangles(values[name], element, reader)
    vertex = next((e for e in elements if e.name == "vertex"), None)
    if vertices is None or vertex is None:
        raise MeshError(f"{path}: no 'vertex' element", path, "vertex")
    if faces is None:
        raise MeshError(
            f"{path}: no 'face' element (a point cloud; a triangle mesh is expected)", path, "face"
        )
    if not np.all(np.isfinite(vertices)):
        raise reader.error(vertex, "non-finite coordinates")
    if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
        bad = faces[(faces < 0) | (faces >= len(vertices))].flat[0]
        raise MeshError(
            f"{path}: element 'face': vertex index {bad} outside 0..{len(vertices) - 1}",
            path,
            "face",
        )
    mesh = TriangleMesh(vertices, faces)
    if not len(faces) or not np.any(mesh.areas() > 0):
        raise MeshError(f"{path}: element 'face': no triangle of non-zero area", path, "face")
    return mesh
