"""Observation nodes of a ``kind: hhmm`` spec: the node's type and options from the
engine's CPD registry (a CPD type registered in ``dbn.cpds`` is an observation type
here), its data columns and the observation-layer options (:mod:`models.hhmm.features`),
checked by the CPD class at load time with the YAML path.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

import dbn

from ._levels import Level
from ._reader import _Ctx
from .features import FEATURE_OPTIONS, ObservationFeatures, OptionError

_OBS_KEYS = {
    "type",
    "states",
    "columns",
    "column",
    "depends_on",
    "cpd",
    "prior",
    "frozen",
    "derive",
    "lag",
    "lag_seconds",
    "difference",
    "quaternion",
    "standardize",
    "standardise",
    "scaler",
    "weight",
    "every",
    "relative_to",
    "transform",
    "origin",
    "facing",
    "description",
}


@dataclass
class Observation:
    """An observation node: its distribution, data columns and the levels it reads.

    Attributes
    ----------
    name : str
    type : str
        A node type of the engine's CPD registry (``dbn.cpds.node_types()``: discrete,
        gaussian, gmm, or any type registered with :func:`dbn.register_cpd`).
    columns : tuple of str
        Data columns (one for a discrete node; D for a continuous one, before
        derivation).
    depends_on : tuple of str
        Level names (the node's parents), in table order.
    node : dict
        Remaining node keys passed to the compiled DBN (``states``, ``components``,
        ``covariance``, ``cpd``, ``prior``, ``frozen``).
    features : dict
        Observation-layer options (``derive``, ``lag``, ``quaternion``,
        ``standardize``, ``scaler``, ``weight``, ``every``) read by
        :mod:`models.hhmm.features`.
    """

    name: str
    type: str
    columns: tuple[str, ...]
    depends_on: tuple[str, ...]
    node: dict[str, Any] = field(default_factory=dict)
    features: dict[str, Any] = field(default_factory=dict)

    @property
    def discrete(self) -> bool:
        """Whether the node's CPD type is discrete (one column of state names)."""
        return dbn.cpds.cpd_class(self.type).discrete


def _parse_observation(ctx: _Ctx, name: str, raw, path: str, levels: list[Level]) -> Observation:
    ob = ctx.mapping(raw, path)
    # the type, its options and their checks come from the engine's CPD registry, so a
    # CPD type registered there is an observation type here
    typ = ob.get("type")
    types = dbn.cpds.node_types()
    if not isinstance(typ, str) or typ not in types:
        ctx.fail(f"{path}.type", f"expected one of {types}, got {typ!r}")
    cls = dbn.cpds.cpd_class(typ)
    ctx.unknown_keys(ob, _OBS_KEYS | set(cls.node_options), path)
    level_names = [lv.name for lv in levels]
    depends = ctx.names(ob.get("depends_on", [levels[-1].name]), f"{path}.depends_on", level_names)
    if not depends:
        ctx.fail(f"{path}.depends_on", "an observation depends on at least one level")
    if "columns" in ob and "column" in ob:
        ctx.fail(f"{path}.column", "give 'column' or 'columns', not both")
    cols = ob.get("columns", ob.get("column", [name]))
    columns = ctx.names(cols, f"{path}.columns")
    node: dict[str, Any] = {"type": typ}
    if cls.discrete:
        if len(columns) != 1:
            ctx.fail(f"{path}.columns", "a discrete observation reads exactly one column")
        if "states" not in ob:
            ctx.fail(f"{path}.states", "a discrete observation needs its state names")
        node["states"] = ctx.names(ob["states"], f"{path}.states")
    elif "states" in ob:
        ctx.fail(f"{path}.states", f"a {typ} observation has no states")
    try:
        node.update(cls.check_options({k: ob[k] for k in cls.node_options if k in ob}, name))
    except dbn.errors.ParameterError as exc:
        message = exc.message if isinstance(exc, dbn.errors.SpecError) else str(exc)
        ctx.fail(f"{path}.{exc.key}" if exc.key in cls.node_options else path, message)
    for key in ("cpd", "prior", "frozen"):
        if key in ob:
            node[key] = ob[key]
    if "frozen" in node:
        node["frozen"] = ctx.boolean(node["frozen"], f"{path}.frozen")
    if "cpd" in node:
        ctx.mapping(node["cpd"], f"{path}.cpd")
    feats = {k: ob[k] for k in FEATURE_OPTIONS if k != "standardize" and k in ob}
    if "standardise" in ob and "standardize" in ob:
        ctx.fail(f"{path}.standardise", "give 'standardize' or 'standardise', not both")
    for key in ("standardize", "standardise"):
        if key in ob:
            feats["standardize"] = ctx.boolean(ob[key], f"{path}.{key}")
    if feats.get("quaternion") is not None:  # null: inferred from the column names
        feats["quaternion"] = ctx.boolean(feats["quaternion"], f"{path}.quaternion")
    if cls.discrete and (
        {"derive", "quaternion", "standardize", "transform", "origin", "relative_to", "facing"}
        & set(feats)
    ):
        ctx.fail(path, "derived features, quaternions and standardisation are for continuous nodes")
    if "lag" in feats and "lag_seconds" in feats:
        ctx.fail(f"{path}.lag_seconds", "give lag (frames) or lag_seconds, not both")
    for key in ("lag", "every"):  # numbers of frames
        if key in feats:
            feats[key] = ctx.count(feats[key], f"{path}.{key}")
    if "weight" in ob:
        # tempering: the engine multiplies the node's log-likelihood by the weight in
        # inference (speech recognisers scale their acoustic model the same way)
        w = ctx.number(ob["weight"], f"{path}.weight", positive=True)
        if cls.discrete:
            ctx.fail(f"{path}.weight", "emission weights apply to continuous nodes")
        node["weight"] = w
    if "derive" in feats and not isinstance(feats["derive"], str):
        feats["derive"] = list(ctx.names(feats["derive"], f"{path}.derive"))
    if "relative_to" in feats:
        feats["relative_to"] = list(ctx.names(feats["relative_to"], f"{path}.relative_to"))
    if not cls.discrete:
        # the observation layer checks derive, transform and origin against the columns
        # and gives the node's dimension; its message is quoted with the YAML path
        try:
            layer = ObservationFeatures.from_options(name, columns, feats)
        except OptionError as exc:  # the key and the bare message carried, not parsed
            if exc.key in ob:
                ctx.fail(f"{path}.{exc.key}", exc.detail)
            ctx.fail(path, f"{exc.key}: {exc.detail}")
        except dbn.errors.ParameterError as exc:
            ctx.fail(path, str(exc))
        node["dim"] = layer.dim
    _check_node(ctx, name, node, [lv.card for lv in levels if lv.name in depends], path)
    return Observation(name, typ, tuple(columns), tuple(depends), node, feats)


def _check_node(ctx: _Ctx, name: str, node: dict[str, Any], cards: list[int], path: str) -> None:
    """Let the engine's CPD class check the node's parameters now (its ``cpd``, else its
    ``prior`` and options through a throw-away initialisation), so that a bad value is
    reported with the spec's file and YAML path at load time, not deep inside ``fit``."""
    configs = int(np.prod(cards, dtype=object))
    dim = node.get("dim", 1)
    entries = configs * (len(node["states"]) if "states" in node else dim * (dim + 1))
    dbn.validate.check_entries(entries * node.get("components", 1), path, "its CPD", ctx.source)
    cls = dbn.cpds.cpd_class(node["type"])
    decl = {k: v for k, v in node.items() if k not in ("type", "cpd", "weight", "frozen")}
    parents = [f"parent{i}" for i in range(len(cards))]
    try:
        if "cpd" in node:
            cls.from_dict(node["cpd"], name, parents, cards, **decl)
        else:
            cls.initialize(name, parents, cards, np.random.default_rng(0), **decl)
    except dbn.errors.ParameterError as exc:
        ctx.fail(f"{path}.cpd" if "cpd" in node else path, str(exc))
    except (TypeError, ValueError, OverflowError) as exc:
        ctx.fail(f"{path}.cpd" if "cpd" in node else path, f"invalid parameters ({exc})")
