"""Write docs/api.md, the API reference, from the public objects' numpydoc docstrings.

``python docs/make_api.py`` rewrites docs/api.md; ``python docs/make_api.py --check``
exits 1 if it is out of date.  The public API is what ``__all__`` exports from
:mod:`dbn` (and the packages it exports: ``dbn.cpds``, ``dbn.errors``, ``dbn.hmm``,
...) and from :mod:`models.hhmm`: its functions, and its classes with their public
methods and properties.  Each entry shows the signature and the docstring, its numpydoc
sections (Parameters, Returns, Raises, ...) as definition lists.

:func:`missing_sections` says which public functions lack the sections numpydoc asks
for (``tests/test_api_docs.py`` holds the library to it).
"""

from __future__ import annotations

import ast
import importlib
import inspect
import re
import sys
import textwrap
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "api.md"
#: the packages whose ``__all__`` is the public API, in the order documented
PACKAGES = ("dbn", "models.hhmm")
#: numpydoc's section headers (a header line, then a line of dashes)
SECTIONS = (
    "Parameters",
    "Returns",
    "Yields",
    "Raises",
    "Warns",
    "Attributes",
    "Methods",
    "See Also",
    "Notes",
    "References",
    "Examples",
)
_HEADER = re.compile(r"^(" + "|".join(SECTIONS) + r")\n-{3,}$", re.M)
#: sections whose entries are ``name : type`` lines with indented descriptions
_LISTS = {"Parameters", "Returns", "Yields", "Raises", "Warns", "Attributes"}


@dataclass(frozen=True)
class Entry:
    """One documented object: ``name`` as exported, the object, its kind
    (``function``, ``class``, ``method``, ``property``) and the class it belongs to."""

    name: str
    obj: Any
    kind: str
    owner: type | None = None


def _exported(package: str) -> Iterator[tuple[str, Any]]:
    """(qualified name, object) of ``package.__all__``, into exported subpackages."""
    mod = importlib.import_module(package)
    for name in getattr(mod, "__all__", []):
        obj = getattr(mod, name)
        if inspect.ismodule(obj):
            if obj.__name__.startswith(package + ".") and hasattr(obj, "__all__"):
                yield from _exported(obj.__name__)
            continue
        yield f"{package}.{name}", obj


def public_entries() -> list[Entry]:
    """Every public function, class, method and property, once each (under the
    shortest name it is exported as), modules in :data:`PACKAGES` order.

    Returns
    -------
    list of Entry
    """
    best: dict[int, tuple[str, Any]] = {}
    order: list[int] = []
    for package in PACKAGES:
        for name, obj in _exported(package):
            if not (inspect.isclass(obj) or inspect.isfunction(obj)):
                continue  # constants
            key = id(obj)
            if key not in best:
                order.append(key)
                best[key] = (name, obj)
            elif len(name) < len(best[key][0]):
                best[key] = (name, obj)
    out: list[Entry] = []
    for key in order:
        name, obj = best[key]
        if inspect.isfunction(obj):
            out.append(Entry(name, obj, "function"))
            continue
        out.append(Entry(name, obj, "class"))
        if issubclass(obj, BaseException):
            continue
        members = dict(vars(obj))
        for base in obj.__mro__[1:]:  # the networks' shared base's public methods
            if base.__module__ == "dbn._base":
                for attr, raw in vars(base).items():
                    members.setdefault(attr, raw)
        for attr, raw in members.items():
            if attr.startswith("_"):
                continue
            if isinstance(raw, property):
                out.append(Entry(f"{name}.{attr}", raw, "property", obj))
            elif isinstance(raw, staticmethod | classmethod) or inspect.isfunction(raw):
                out.append(Entry(f"{name}.{attr}", getattr(obj, attr), "method", obj))
    return out


def _base_doc(entry: Entry) -> tuple[str, str] | None:
    """(qualified name, docstring) of the nearest base-class method ``entry``
    overrides whose docstring has sections, or None."""
    if entry.kind != "method":
        return None
    attr = entry.name.rsplit(".", 1)[1]
    for base in entry.owner.__mro__[1:]:
        raw = vars(base).get(attr)
        if raw is None:
            continue
        doc = inspect.getdoc(getattr(base, attr)) or ""
        if sections_of(doc):
            return f"{base.__module__}.{base.__qualname__}.{attr}", doc
    return None


def _doc(entry: Entry) -> str:
    if entry.kind == "method":
        # an override without its own docstring documents itself through its base's
        return inspect.getdoc(getattr(entry.owner, entry.name.rsplit(".", 1)[1])) or ""
    return inspect.getdoc(entry.obj) or ""


def sections_of(doc: str) -> set[str]:
    """The numpydoc section headers of a (dedented) docstring.

    Parameters
    ----------
    doc : str

    Returns
    -------
    set of str
    """
    return set(_HEADER.findall(doc))


def _params(fn: Callable) -> list[str]:
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return []
    return [p for p in sig.parameters if p not in ("self", "cls")]


def _returns_value(fn: Callable) -> bool:
    """True if ``fn`` gives a value: a return annotation other than None or, without
    one, a ``return <value>`` in its own body (not in a nested function)."""
    try:
        ann = inspect.signature(fn).return_annotation
    except (TypeError, ValueError):
        return False
    if ann is not inspect.Signature.empty:
        return ann not in (None, "None")
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(inspect.unwrap(fn))))
    except (OSError, TypeError, SyntaxError):
        return False
    body = tree.body[0]
    stack = list(ast.iter_child_nodes(body))
    while stack:
        node = stack.pop()
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda | ast.ClassDef):
            continue
        if isinstance(node, ast.Return) and node.value is not None:
            if not (isinstance(node.value, ast.Constant) and node.value.value is None):
                return True
        stack.extend(ast.iter_child_nodes(node))
    return False


def missing_sections() -> dict[str, list[str]]:
    """Public functions and methods whose docstrings lack a section numpydoc asks for.

    A callable that takes arguments needs ``Parameters``; one that gives a value (a
    return annotation other than None, or a ``return <value>``) needs ``Returns``
    (``Yields`` for a generator); a class whose constructor takes arguments needs
    ``Parameters`` or ``Attributes`` in its own docstring.  An override may leave to
    the base-class method it overrides the sections that method's docstring has (a
    CPD type's ``sample`` is documented by :meth:`dbn.cpds.CPD.sample`).
    Properties and exceptions are exempt.

    Returns
    -------
    dict str -> list of str
        Exported name -> the missing sections, for every public callable lacking any.
    """
    out: dict[str, list[str]] = {}
    for e in public_entries():
        if e.kind == "property" or (e.kind == "class" and issubclass(e.obj, BaseException)):
            continue
        have = sections_of(_doc(e))
        base = _base_doc(e)
        if base is not None:  # an override: the contract's sections stand
            have |= sections_of(base[1])
        need: list[str] = []
        if e.kind == "class":
            if _params(e.obj) and not have & {"Parameters", "Attributes"}:
                need.append("Parameters")
        else:
            fn = e.obj
            if _params(fn) and "Parameters" not in have:
                need.append("Parameters")
            generator = inspect.isgeneratorfunction(inspect.unwrap(fn))
            wanted = "Yields" if generator else "Returns"
            if _returns_value(fn) and wanted not in have:
                need.append(wanted)
        if need:
            out[e.name] = need
    return out


# ---------------------------------------------------------------------------- Markdown


def _signature(e: Entry) -> str:
    short = e.name.rsplit(".", 1)[1]
    if e.kind == "property":
        return f"{short}  (property)"
    try:
        sig = str(inspect.signature(e.obj))
    except (TypeError, ValueError):
        sig = "(...)"
    sig = sig.replace("(self, ", "(").replace("(self)", "()").replace("(cls, ", "(")
    return f"{'class ' if e.kind == 'class' else ''}{short}{sig}"


def _definition_list(body: str, title: str) -> list[str]:
    """``name : type`` entries with indented descriptions -> Markdown bullets (an entry
    without ``" : "`` is a name, or in Returns / Yields a bare type)."""
    lines, out = body.splitlines(), []
    for line in lines:
        if not line.strip():
            continue
        if not line.startswith((" ", "\t")):
            name, _, kind = line.partition(" : ")
            if kind:
                head = f"`{name.strip()}` : *{kind.strip()}*"
            elif title in ("Returns", "Yields"):
                head = f"*{name.strip()}*"
            else:
                head = f"`{name.strip()}`"
            out.append(f"- {head}")
        elif out:
            out[-1] += (" — " if out[-1].endswith(("`", "*")) else " ") + line.strip()
        else:
            out.append(line.strip())
    return out


def _markdown_doc(doc: str) -> list[str]:
    parts = _HEADER.split(doc)
    out = [parts[0].strip(), ""] if parts[0].strip() else []
    for title, body in zip(parts[1::2], parts[2::2], strict=True):
        out.append(f"**{title}**")
        out.append("")
        if title in _LISTS:
            out += _definition_list(body.strip("\n"), title)
        else:
            out.append(body.strip())
        out.append("")
    return out


def render() -> str:
    """The whole of docs/api.md.

    Returns
    -------
    str
    """
    entries = public_entries()
    lines = [
        "# API reference",
        "",
        "Generated by `python docs/make_api.py` from the docstrings of what `dbn` and "
        "`models.hhmm` export (`__all__`); do not edit by hand.",
        "",
    ]
    top = [e for e in entries if e.kind in ("function", "class")]
    groups: dict[str, list[Entry]] = {}
    for e in top:
        groups.setdefault(e.name.rsplit(".", 1)[0], []).append(e)
    for module, members in groups.items():
        anchors = ", ".join(f"[{e.name.rsplit('.', 1)[1]}](#{_anchor(e.name)})" for e in members)
        lines.append(f"- `{module}`: {anchors}")
    lines.append("")
    for e in entries:
        depth = "###" if e.kind in ("function", "class") else "####"
        lines += [f"{depth} {e.name}", "", "```text", _signature(e), "```", ""]
        doc = _doc(e)
        lines += _markdown_doc(doc)
        base = _base_doc(e)
        if base is not None and sections_of(base[1]) - sections_of(doc):
            lines += [f"*Overrides `{base[0]}`: see it for the arguments and result.*", ""]
    return "\n".join(lines).rstrip() + "\n"


def _anchor(name: str) -> str:
    return re.sub(r"[^a-z0-9_-]", "", name.lower())


def main(argv: list[str]) -> int:
    text = render()
    if "--check" in argv:
        if not OUT.is_file() or OUT.read_text() != text:
            print(f"{OUT} is out of date: run python docs/make_api.py", file=sys.stderr)
            return 1
        return 0
    OUT.write_text(text)
    print(f"wrote {OUT} ({len(text.splitlines())} lines)")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    raise SystemExit(main(sys.argv[1:]))
