"""A bounded fuzz suite of spec reading (issue 10): mutated specs through ``dbn.load``.

Starting points: ``specs/umbrella.yaml``, a small ``kind: dbn`` spec with a GMM node,
``specs/activity.yaml`` and ``specs/three_level_example.yaml``.  Each example applies
a few mutations (a value replaced by a hostile one, a number perturbed, a type
changed, a key removed or added, a subtree nested or moved, a YAML alias to another
subtree or to an ancestor) and loads the result, from the dict and from YAML text.

Properties:

* every exception is a ``dbn.errors.DBNError`` (no TypeError, KeyError,
  RecursionError, OverflowError ... escapes);
* nothing takes more than a few seconds (hypothesis' deadline, 5 s);
* a spec that is accepted writes a spec (``to_spec``) that loads again, so a model
  that was trained can always be saved and read back.

Derandomised, so CI runs the same examples every time; the module runs in well under
30 s.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import dbn
import models  # noqa: F401  (registers kind: hhmm)

SPECS = Path(__file__).resolve().parents[1] / "specs"

GMM_SPEC = {
    "kind": "dbn",
    "nodes": {
        "Q": {
            "type": "discrete",
            "states": ["a", "b"],
            "previous": ["Q"],
            "initial": {"table": [0.6, 0.4]},
            "cpd": {"table": [[0.9, 0.1], [0.2, 0.8]], "frozen": False},
        },
        "X": {
            "type": "gmm",
            "dim": 2,
            "components": 2,
            "covariance": "diag",
            "parents": ["Q"],
            "weight": 0.5,
            "cpd": {
                "weights": [[0.5, 0.5], [0.3, 0.7]],
                "mean": [[[0, 0], [1, 1]], [[2, 2], [3, 3]]],
                "cov": [[[1, 1], [1, 1]], [[2, 2], [2, 2]]],
            },
        },
    },
}

#: values that broke, or could break, a reader that trusts its input
HOSTILE = st.one_of(
    st.none(),
    st.booleans(),
    st.sampled_from(
        ["no", "yes", "off", "maybe", "", "abc", "F_primitive", "F_task", "discrete", "gmm"]
    ),
    st.sampled_from([0, 1, -1, 2, 2**63, 2**64, 10**12, 10**400, 1_000_000_000]),
    st.sampled_from([0.0, -0.5, 2.5, 2.7, 1e-300, 1e300, math.inf, -math.inf, math.nan]),
    st.integers(min_value=-3, max_value=30),
    st.floats(allow_nan=True, allow_infinity=True),
    st.lists(st.integers(min_value=-2, max_value=3), max_size=3),
    st.lists(st.sampled_from(["no", "yes", "LIFT", "a"]), max_size=3),
    st.dictionaries(st.sampled_from(["a", "no", "mean", "table"]), st.integers(0, 2), max_size=2),
    st.text(max_size=4),
)

MUTATIONS = ("replace", "perturb", "delete", "add_key", "nest", "move", "alias", "recurse")


def _paths(node: Any, prefix: tuple = (), seen: set | None = None) -> list[tuple]:
    """Every path into the spec tree (keys and list indices), the root excluded; a
    shared or recursive subtree is entered once."""
    seen = set() if seen is None else seen
    if not isinstance(node, dict | list) or id(node) in seen:
        return []
    seen.add(id(node))
    items = list(node.items()) if isinstance(node, dict) else list(enumerate(node))
    out = []
    for key, child in items:
        out.append(prefix + (key,))
        out.extend(_paths(child, prefix + (key,), seen))
    return out


def _get(node: Any, path: tuple) -> Any:
    for key in path:
        node = node[key]
    return node


def _perturb(value: Any, draw) -> Any:
    if isinstance(value, bool):
        return draw(st.sampled_from(["no", "yes", 1, "true", None]))
    if isinstance(value, int):
        return draw(st.sampled_from([value + 1, -value, value * 10**20, float(value), str(value)]))
    if isinstance(value, float):
        return draw(st.sampled_from([value * 1e300, -value, value + 0.5, int(value), str(value)]))
    if isinstance(value, str):
        return draw(st.sampled_from([value + "x", value.upper(), [value], {value: 1}, ""]))
    if isinstance(value, list):
        return draw(st.sampled_from([value[:-1], value + value[-1:], value[::-1], [value]]))
    return draw(HOSTILE)


def _mutate(spec: dict, data) -> tuple[dict, bool]:
    """Apply 1-3 mutations; returns the spec and whether it now holds aliases (then it
    is loaded from YAML text only, as a user's file would be)."""
    spec = copy.deepcopy(spec)
    aliased = False
    for _ in range(data.draw(st.integers(1, 3), label="n_mutations")):
        paths = _paths(spec)
        if not paths:
            break
        path = data.draw(st.sampled_from(paths), label="path")
        parent, key = _get(spec, path[:-1]), path[-1]
        kind = data.draw(st.sampled_from(MUTATIONS), label="mutation")
        if kind == "replace":
            parent[key] = data.draw(HOSTILE, label="value")
        elif kind == "perturb":
            parent[key] = _perturb(parent[key], data.draw)
        elif kind == "delete":
            del parent[key]
        elif kind == "add_key":
            target = parent[key] if isinstance(parent[key], dict) else parent
            if isinstance(target, dict):
                name = data.draw(st.sampled_from(["extra", "frozen", "standardize", "kind"]))
                target[name] = data.draw(HOSTILE, label="value")
        elif kind == "nest":
            parent[key] = data.draw(st.sampled_from([[parent[key]], {"x": parent[key]}]))
        elif kind == "move":
            other = data.draw(st.sampled_from(paths), label="from")
            parent[key] = copy.deepcopy(_get(spec, other))
        elif kind == "alias":  # a shared subtree: an anchor and an alias in YAML
            other = data.draw(st.sampled_from(paths), label="from")
            if other[: len(path)] != path:
                parent[key] = _get(spec, other)
                aliased = True
        elif kind == "recurse":  # a subtree that contains itself: a recursive alias
            target = parent[key]
            if isinstance(target, list):
                target.append(target)
                aliased = True
            elif isinstance(target, dict):
                target["self"] = target
                aliased = True
    return spec, aliased


def _load_and_reload(load, spec) -> None:
    """``load(spec)``; if accepted, its ``to_spec`` must load again."""
    try:
        model = load(spec)
    except dbn.errors.DBNError:
        return
    dbn.load(model.to_spec())


def _check(spec: dict, data, tmp_path_factory) -> None:
    mutated, aliased = _mutate(spec, data)
    if not aliased:
        _load_and_reload(dbn.load, copy.deepcopy(mutated))
    path = tmp_path_factory.mktemp("fuzz") / "spec.yaml"
    try:
        text = yaml.safe_dump(mutated, allow_unicode=True)
    except (yaml.YAMLError, ValueError, OverflowError, RecursionError):
        return  # not representable as YAML: nothing a user's file could hold
    path.write_text(text, encoding="utf-8")
    _load_and_reload(dbn.load, path)


_SETTINGS = dict(
    deadline=5000,  # milliseconds: nothing may hang (with room for a loaded CI machine)
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


@pytest.fixture(scope="module")
def seeds() -> dict[str, dict]:
    return {
        "umbrella": dbn.read_spec(SPECS / "umbrella.yaml"),
        "gmm": GMM_SPEC,
        "activity": dbn.read_spec(SPECS / "activity.yaml"),
        "three_level": dbn.read_spec(SPECS / "three_level_example.yaml"),
    }


@settings(max_examples=100, **_SETTINGS)
@given(data=st.data())
def test_fuzz_umbrella(seeds, data, tmp_path_factory):
    _check(seeds["umbrella"], data, tmp_path_factory)


@settings(max_examples=100, **_SETTINGS)
@given(data=st.data())
def test_fuzz_gmm_dbn(seeds, data, tmp_path_factory):
    _check(seeds["gmm"], data, tmp_path_factory)


@settings(max_examples=60, **_SETTINGS)
@given(data=st.data())
def test_fuzz_three_level_hhmm(seeds, data, tmp_path_factory):
    _check(seeds["three_level"], data, tmp_path_factory)


@settings(max_examples=12, **_SETTINGS)
@given(data=st.data())
def test_fuzz_activity_hhmm(seeds, data, tmp_path_factory):
    _check(seeds["activity"], data, tmp_path_factory)


@settings(max_examples=40, **_SETTINGS)
@given(data=st.data())
def test_fuzz_compiled_hhmm_loads(seeds, data, tmp_path_factory):
    """An accepted hhmm spec also compiles to the engine's DBN (or refuses, typed)."""
    mutated, aliased = _mutate(seeds["three_level"], data)
    if aliased:
        return
    frame = {"hand_x": [0.0, 0.1], "hand_y": [0.0, 0.1], "hand_z": [0.0, 0.1]}
    try:
        model = dbn.load(mutated)
        model.dbn  # noqa: B018  (compiles the hierarchy)
        model.features.fit([frame])
        log_p = model.log_probability(frame)
    except dbn.errors.DBNError:
        return
    assert np.isfinite(log_p)
