"""Parsing and validation of ``kind: hhmm`` specs into plain parameter arrays.

A parsed spec is an :class:`HHMMStructure`: the levels top to bottom, each with its
sub-HMM parameters stacked over the states of the level above, and the observation
nodes.  Grammars (allowed starts, successors and exits) are turned into tables here,
with their structural zeros recorded in masks so that the compiler can keep them fixed.

Notation (Murphy & Paskin 2001; DESIGN.md "models/"): levels d = 1..D top to bottom,
code index ``l = d - 1``.  Level l's sub-HMM given parent state k (a state of level l-1;
the top level has one virtual root parent, k = 0) has

* ``initial[k]`` (N,): pi^d_k at slice 1;
* ``restart[k]`` (N,): pi^d_k when the parent starts it anew at t > 1 (BNT keeps the
  two apart: different parameter objects, learned from different counts);
* ``trans[k]`` (N, N): A^d_k(i, j), the transition given that the level does not end;
* ``end[k]`` (N,): A^d_k(i, end) = P(F^d_t = true | Q^d_t = i, k, F^{d+1}_t = true);
  ``None`` for a top level without a finish flag (it never ends).

States of level l that are not children of k have zero probability in ``initial[k]``,
``restart[k]`` and every ``trans[k][i]``; their own rows are unreachable.

The reader is split by what it reads; this module is its public face:

* :mod:`models.hhmm._reader`: the walk over the mapping (typed reads whose errors are
  :class:`dbn.errors.SpecError` with the file and the YAML path);
* :mod:`models.hhmm._grammar`: grammar tables (starts, successors, exits, durations,
  ``from_labels``);
* :mod:`models.hhmm._levels`: :class:`Level`, a level's sub-models and its
  ``independent`` states;
* :mod:`models.hhmm._observations`: :class:`Observation`, through the CPD registry.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from ._levels import Level, _parse_level
from ._observations import Observation, _parse_observation
from ._reader import _Ctx

__all__ = [
    "Level",
    "Observation",
    "HHMMStructure",
    "parse_spec",
    "FLAG_STATES",
    "finish_node",
    "duration_node",
]

#: the two states of a finish flag F^d_t; index 1 = true ("the level finished at t")
FLAG_STATES = ("false", "true")


def finish_node(level: str) -> str:
    """Name of the finish flag node F^d of ``level`` in the compiled DBN."""
    return f"F_{level}"


def duration_node(level: str) -> str:
    """Name of the duration counter D of ``level`` in the compiled DBN (a level with
    ``min_frames``): frames its current segment has lasted, minus one, capped at the
    state's minimum minus one."""
    return f"D_{level}"


# The top-level keys parse_spec reads, and those it keeps unread in ``extra`` for
# the layers above it (the recogniser's and the sampler's sequence observations).
_TOP_KEYS = ("kind", "name", "description", "levels", "observations")
PASS_THROUGH = ("sequence_observations", "online")
#: the keys of ``online`` (live inference: :meth:`models.hhmm.HHMM.online`)
_ONLINE_KEYS = ("weight_scale",)


@dataclass
class HHMMStructure:
    """A validated ``kind: hhmm`` spec.

    Attributes
    ----------
    levels : list of Level, top to bottom (D >= 2)
    observations : list of Observation
    top_finish : bool
        Whether the top level has a finish flag F^1 (then ``levels[0].end`` is set).
    name, description : str or None
    extra : dict
        The pass-through top-level keys (``PASS_THROUGH``: ``sequence_observations``),
        kept verbatim for the recogniser and the sampler; other unknown keys are refused.
    """

    levels: list[Level]
    observations: list[Observation]
    top_finish: bool
    name: str | None = None
    description: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def depth(self) -> int:
        return len(self.levels)

    def level(self, name: str) -> Level:
        for lv in self.levels:
            if lv.name == name:
                return lv
        raise KeyError(name)

    def level_index(self, name: str) -> int:
        return [lv.name for lv in self.levels].index(name)


def parse_spec(spec: Mapping[str, Any], source: str | None = None) -> HHMMStructure:
    """Validate a ``kind: hhmm`` spec and turn it into parameter arrays.

    Parameters
    ----------
    spec : mapping
        The spec, as read by ``yaml.safe_load`` (see docs/hhmm_spec.md).
    source : str, optional
        File the spec came from, quoted in errors.

    Returns
    -------
    HHMMStructure

    Raises
    ------
    dbn.errors.SpecError
        With the YAML path of the first problem (``levels[1].models.POUR.grammar.exits[0]:
        unknown state 'RELEASE'``).
    """
    ctx = _Ctx(source)
    spec = ctx.mapping(spec, "")
    # a misspelt key (``sequence_observation:``) must not be dropped silently;
    # sequence_observations is read by the recogniser, not here (it stays in ``extra``)
    allowed = sorted({*_TOP_KEYS, *PASS_THROUGH})
    for key in spec:
        if str(key) not in allowed:
            ctx.fail(str(key), f"unknown key (expected one of {allowed})")
    if spec.get("kind", "hhmm") != "hhmm":
        ctx.fail("kind", f"expected 'hhmm', got {spec.get('kind')!r}")
    raw_levels = spec.get("levels")
    if not isinstance(raw_levels, Sequence) or isinstance(raw_levels, str) or len(raw_levels) < 2:
        ctx.fail("levels", "an HHMM needs a list of at least two levels, top to bottom")
    top = ctx.mapping(raw_levels[0], "levels[0]")
    finish = ctx.boolean(top.get("finish", False), "levels[0].finish")
    levels: list[Level] = []
    for i, raw in enumerate(raw_levels):
        parent = levels[-1] if levels else None
        levels.append(
            _parse_level(ctx, raw, f"levels[{i}]", parent, i == len(raw_levels) - 1, finish)
        )
    names = [lv.name for lv in levels]
    flags = {finish_node(n): n for n in names} | {duration_node(n): n for n in names}
    for i, n in enumerate(names):
        if names.index(n) != i:
            ctx.fail(f"levels[{i}].name", f"level name {n!r} is used twice")
        if n in flags:
            ctx.fail(
                f"levels[{i}].name",
                f"{n!r} is the name of level {flags[n]!r}'s "
                f"{'finish flag' if n == finish_node(flags[n]) else 'duration counter'} "
                "in the compiled DBN",
            )
    obs_raw = ctx.mapping(spec.get("observations", {}), "observations")
    if not obs_raw:
        ctx.fail("observations", "an HHMM needs at least one observation node")
    observations = []
    taken = set(names) | set(flags)
    for key, raw in obs_raw.items():
        key = str(key)
        if key in taken:
            ctx.fail(
                f"observations.{key}",
                "name already used by a level, a finish flag or a duration counter",
            )
        observations.append(_parse_observation(ctx, key, raw, f"observations.{key}", levels))
    extra = {k: v for k, v in spec.items() if k in PASS_THROUGH}
    if "online" in extra:
        online = ctx.mapping(extra["online"], "online")
        ctx.unknown_keys(online, set(_ONLINE_KEYS), "online")
        scale = online.get("weight_scale", 1.0)
        if isinstance(scale, Mapping):  # per node: continuous observation nodes only
            continuous = [ob.name for ob in observations if not ob.discrete]
            for name, c in scale.items():
                path = f"online.weight_scale.{name}"
                if name not in continuous:
                    ctx.fail(path, f"expected a continuous observation node (one of {continuous})")
                ctx.number(c, path, positive=True)
        else:
            ctx.number(scale, "online.weight_scale", positive=True)
    return HHMMStructure(
        levels, observations, finish, spec.get("name"), spec.get("description"), extra
    )
