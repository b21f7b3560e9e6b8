"""YAML/dict specs: reading, validation with YAML paths, and the registry of kinds.

``load(path_or_dict)`` dispatches on the spec's ``kind``: ``bayesian_network`` and
``dbn`` are built in; plugins (``models`` adds ``hhmm``) call :func:`register_kind`.
Every error is a :class:`~dbn.errors.SpecError` quoting the YAML path, e.g.
``nodes.Umbrella.parents[0]: unknown node 'Rian'``.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .cpds import CPD, cpd_class, cpd_types
from .errors import ParameterError, SpecError
from .variables import Variable

__all__ = [
    "load",
    "register_kind",
    "read_spec_file",
    "NodeDecl",
    "parse_nodes",
    "build_cpd",
    "node_spec",
    "model_spec",
]

_KINDS: dict[str, Callable[[dict, str | None], Any]] = {}

#: node ``type`` aliases: the YAML type of a discrete node with a table is ``discrete``
_TYPE_ALIASES = {"discrete": "tabular"}
_NODE_KEYS = {
    "type",
    "states",
    "card",
    "dim",
    "parents",
    "previous",
    "cpd",
    "initial",
    "components",
    "covariance",
    "prior",
    "frozen",
    "description",
    "weight",
}


def register_kind(kind: str, from_spec: Callable[[dict, str | None], Any]) -> None:
    """Register a plugin model kind: ``from_spec(spec_dict, source) -> model``."""
    _KINDS[kind] = from_spec


def _builtin_kinds() -> None:
    if "bayesian_network" not in _KINDS:
        from .network import BayesianNetwork

        _KINDS["bayesian_network"] = BayesianNetwork.from_spec
    if "dbn" not in _KINDS:
        try:
            from .dynamic import DynamicBayesianNetwork
        except ImportError:  # pragma: no cover - bootstrap
            return
        _KINDS["dbn"] = DynamicBayesianNetwork.from_spec


class _SpecLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` with YAML 1.2 booleans: only true/false are booleans, so
    ``states: [no, yes]`` (DESIGN.md's own example) stays a list of names rather than
    turning into [False, True] as YAML 1.1 would."""


_SpecLoader.yaml_implicit_resolvers = {
    key: [(tag, regexp) for tag, regexp in resolvers if tag != "tag:yaml.org,2002:bool"]
    for key, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_SpecLoader.add_implicit_resolver(
    "tag:yaml.org,2002:bool",
    re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"),
    list("tTfF"),
)


def safe_load_yaml(text: str):
    """Parse YAML safely (no tags that build objects) with YAML 1.2 booleans."""
    loader = _SpecLoader(text)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def read_spec_file(path: str | os.PathLike) -> dict:
    """Read a YAML spec safely (a ``yaml.SafeLoader``); errors name the file and line."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SpecError("", "file not found", source=str(path)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError("", f"cannot read the file ({exc})", source=str(path)) from None
    try:
        data = safe_load_yaml(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise SpecError("", f"YAML syntax error at {where}{problem}", source=str(path)) from None
    if not isinstance(data, dict):
        raise SpecError(
            "", "a spec must be a YAML mapping with 'kind' and 'nodes'", source=str(path)
        )
    return data


def load(spec: str | os.PathLike | Mapping) -> Any:
    """Build a model from a YAML file or a spec dict.

    Parameters
    ----------
    spec : path or mapping
        A YAML file (read with ``yaml.safe_load``) or an already-parsed spec.

    Returns
    -------
    BayesianNetwork, DynamicBayesianNetwork, or a plugin model.

    Raises
    ------
    SpecError
        With the YAML path of the first problem found.
    """
    source = None
    if isinstance(spec, (str, os.PathLike)):
        source = str(spec)
        spec = read_spec_file(spec)
    if not isinstance(spec, Mapping):
        raise SpecError("", f"a spec must be a mapping, got {type(spec).__name__}", source)
    _builtin_kinds()
    kind = spec.get("kind")
    if kind is None:
        raise SpecError("kind", f"missing; one of {sorted(_KINDS)}", source)
    if kind not in _KINDS:
        if kind == "hhmm":  # the plugin registers itself on import
            try:
                import models  # noqa: F401
            except ImportError:
                pass
        if kind not in _KINDS:
            raise SpecError("kind", f"unknown kind '{kind}' (known: {sorted(_KINDS)})", source)
    return _KINDS[kind](dict(spec), source)


# ---------------------------------------------------------------------- nodes
@dataclass
class NodeDecl:
    """One node of a spec, validated."""

    var: Variable
    parents: list[str]
    previous: list[str] = field(default_factory=list)
    cpd: dict | None = None
    initial: dict | None = None
    extra: dict = field(default_factory=dict)

    @property
    def cpd_type(self) -> str:
        return _TYPE_ALIASES.get(self.var.type, self.var.type)


def _name_list(value, path: str, source) -> list[str]:
    if value is None:
        return []
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise SpecError(path, f"must be a list of node names, got {value!r}", source)
    if len(set(value)) != len(value):
        raise SpecError(path, f"lists a node twice: {value}", source)
    return list(value)


def parse_nodes(spec: Mapping, dynamic: bool, source: str | None) -> dict[str, NodeDecl]:
    """Validate ``spec['nodes']`` (names, types, states/dim, parents) into declarations."""
    nodes = spec.get("nodes")
    if not isinstance(nodes, Mapping) or not nodes:
        raise SpecError("nodes", "must be a non-empty mapping of node name -> declaration", source)
    known_types = {"discrete", *cpd_types()}
    decls: dict[str, NodeDecl] = {}
    for name, body in nodes.items():
        path = f"nodes.{name}"
        if not isinstance(body, Mapping):
            raise SpecError(path, "must be a mapping (type, states/dim, parents, cpd)", source)
        unknown = set(body) - _NODE_KEYS
        if unknown:
            raise SpecError(
                path, f"unknown keys {sorted(unknown)} (allowed: {sorted(_NODE_KEYS)})", source
            )
        if not dynamic:
            for key in ("previous", "initial"):
                if key in body:
                    raise SpecError(f"{path}.{key}", "only allowed in 'kind: dbn' specs", source)
        ntype = body.get("type", "discrete")
        if ntype not in known_types:
            raise SpecError(
                f"{path}.type", f"unknown type '{ntype}' (known: {sorted(known_types)})", source
            )
        discrete = cpd_class(_TYPE_ALIASES.get(ntype, ntype)).discrete
        if discrete:
            states = body.get("states")
            if states is None and "card" in body:
                states = [str(i) for i in range(int(body["card"]))]
            if (
                not isinstance(states, list)
                or not states
                or len({str(s) for s in states}) != len(states)
            ):
                raise SpecError(
                    f"{path}.states", "must be a non-empty list of distinct state names", source
                )
            var = Variable(str(name), states=tuple(str(s) for s in states), type=ntype)
        else:
            dim = body.get("dim")
            if not isinstance(dim, int) or isinstance(dim, bool) or dim < 1:
                raise SpecError(f"{path}.dim", f"must be a positive integer, got {dim!r}", source)
            var = Variable(str(name), dim=dim, type=ntype)
        extra = {
            k: body[k]
            for k in ("components", "covariance", "prior", "frozen", "weight")
            if k in body
        }
        cpd = body.get("cpd")
        initial = body.get("initial")
        for key, val in (("cpd", cpd), ("initial", initial)):
            if val is not None and not isinstance(val, Mapping):
                raise SpecError(f"{path}.{key}", "must be a mapping of CPD parameters", source)
        decls[str(name)] = NodeDecl(
            var,
            _name_list(body.get("parents"), f"{path}.parents", source),
            _name_list(body.get("previous"), f"{path}.previous", source),
            dict(cpd) if cpd is not None else None,
            dict(initial) if initial is not None else None,
            extra,
        )
    for name, d in decls.items():
        for key, plist in (("parents", d.parents), ("previous", d.previous)):
            for i, p in enumerate(plist):
                if p not in decls:
                    raise SpecError(f"nodes.{name}.{key}[{i}]", f"unknown node '{p}'", source)
                if not decls[p].var.discrete:
                    raise SpecError(
                        f"nodes.{name}.{key}[{i}]",
                        f"'{p}' is continuous; parents must be discrete nodes",
                        source,
                    )
    return decls


def build_cpd(
    decl: NodeDecl,
    parents: list[str],
    parent_cards: list[int],
    mapping: Mapping | None,
    path: str,
    source: str | None,
) -> CPD | None:
    """The CPD of a node from its spec mapping (None when the spec gives no parameters)."""
    if mapping is None:
        return None
    cls = cpd_class(decl.cpd_type)
    node = _cpd_arguments(decl)
    data = dict(mapping)
    for key in ("prior", "frozen", "covariance"):
        if key in decl.extra and key not in data:
            data[key] = decl.extra[key]
    try:
        return cls.from_dict(data, decl.var.name, parents, parent_cards, **node)
    except ParameterError as exc:
        raise SpecError(path, str(exc), source) from None
    except (TypeError, ValueError) as exc:
        raise SpecError(path, f"invalid parameters ({exc})", source) from None


def initial_cpd(decl: NodeDecl, parents, parent_cards, rng, values=None) -> CPD:
    """A starting CPD for a node the spec left without parameters."""
    cls = cpd_class(decl.cpd_type)
    return cls.initialize(
        decl.var.name, parents, parent_cards, rng, values=values, **_cpd_arguments(decl)
    )


def _cpd_arguments(decl: NodeDecl) -> dict[str, Any]:
    """The node keywords a CPD class takes: states, dim and the declaration's extra keys
    except ``weight`` (an inference setting of the network, not a CPD parameter)."""
    node = {"states": list(decl.var.states) if decl.var.states else None, "dim": decl.var.dim}
    node.update({k: v for k, v in decl.extra.items() if k != "weight"})
    return node


def node_spec(
    var: Variable,
    parents: Sequence[str],
    extra: Mapping | None,
    cpd: CPD | None,
    previous: Sequence[str] = (),
    initial: CPD | None = None,
) -> dict[str, Any]:
    """One node's declaration as plain spec data (the inverse of :func:`parse_nodes`)."""
    body: dict[str, Any] = {"type": var.type}
    if var.discrete:
        body["states"] = list(var.states)
    else:
        body["dim"] = var.dim
    body["parents"] = list(parents)
    if previous:
        body["previous"] = list(previous)
    body.update(dict(extra or {}))
    if initial is not None:
        body["initial"] = initial.to_dict()
    if cpd is not None:
        body["cpd"] = cpd.to_dict()
    return body


def model_spec(kind: str, name: str | None, extra: Mapping, nodes: dict) -> dict[str, Any]:
    """A whole spec dict: kind, the spec's other top-level keys, name and nodes."""
    out = {"kind": kind, **extra, "nodes": nodes}
    if name:
        out["name"] = name
    return out
