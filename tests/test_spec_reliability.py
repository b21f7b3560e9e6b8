"""Spec reading under hostile input (issue 10): booleans, counts, sizes, aliases.

Every case names the YAML path in one ``dbn.errors.SpecError``; nothing hangs, no
foreign exception escapes, nothing is coerced silently.
"""

from __future__ import annotations

import copy
import signal
from contextlib import contextmanager

import pytest

import dbn
from dbn.errors import SpecError
from dbn.validate import boolean, count, number


@contextmanager
def _within(seconds: int):
    """Fail (rather than hang the suite) if the block runs longer than ``seconds``."""

    def _timeout(signum, frame):
        raise TimeoutError(f"did not finish within {seconds} s")

    old = signal.signal(signal.SIGALRM, _timeout)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _dbn_spec() -> dict:
    return {
        "kind": "dbn",
        "nodes": {
            "Rain": {
                "type": "discrete",
                "states": ["no", "yes"],
                "previous": ["Rain"],
                "initial": {"table": [0.5, 0.5]},
                "cpd": {"table": [[0.7, 0.3], [0.3, 0.7]]},
            },
            "Umbrella": {
                "type": "discrete",
                "states": ["no", "yes"],
                "parents": ["Rain"],
                "cpd": {"table": [[0.8, 0.2], [0.1, 0.9]]},
            },
            "Reading": {"type": "gmm", "dim": 1, "components": 2, "parents": ["Rain"]},
        },
    }


def _refused(spec, path: str, match: str | None = None) -> SpecError:
    with pytest.raises(SpecError) as info:
        dbn.load(spec)
    assert info.value.path == path, str(info.value)
    if match is not None:
        assert match in str(info.value), str(info.value)
    return info.value


# ---------------------------------------------------------------------- the helpers
@pytest.mark.parametrize(
    "value, expected",
    [(True, True), (False, False), ("yes", True), ("no", False), ("On", True), ("OFF", False)],
)
def test_boolean_reads_yaml_words(value, expected):
    assert boolean(value, "x") is expected


@pytest.mark.parametrize("value", ["maybe", {"a": 1}, 2, 0, None, 1.0, [True]])
def test_boolean_refuses_anything_else(value):
    with pytest.raises(SpecError, match="a.b: expected true or false"):
        boolean(value, "a.b")


@pytest.mark.parametrize("value", [0, -1, 2.5, 2.0, "2", True, None, [2], 10**9, 10**400])
def test_count_refuses_what_is_not_a_count(value):
    with pytest.raises(SpecError, match="^k: expected"):
        count(value, "k")


@pytest.mark.parametrize("value", [float("inf"), float("nan"), 10**400, "1", True, None])
def test_number_refuses_non_finite_and_non_numbers(value):
    with pytest.raises(SpecError, match="^w: expected"):
        number(value, "w")


# ---------------------------------------------------------------------- A: booleans
@pytest.mark.parametrize("word, frozen", [("no", False), ("off", False), ("yes", True)])
def test_frozen_reads_yaml_booleans(word, frozen):
    spec = _dbn_spec()
    spec["nodes"]["Umbrella"]["cpd"]["frozen"] = word
    assert dbn.load(spec).cpds["Umbrella"].frozen is frozen


@pytest.mark.parametrize("value", ["maybe", {"a": 1}, 2])
def test_frozen_refuses_non_booleans(value):
    spec = _dbn_spec()
    spec["nodes"]["Umbrella"]["cpd"]["frozen"] = value
    _refused(spec, "nodes.Umbrella.cpd.frozen", "expected true or false")


def test_node_level_frozen_word_reaches_the_cpd():
    spec = _dbn_spec()
    spec["nodes"]["Umbrella"]["frozen"] = "no"
    assert dbn.load(spec).cpds["Umbrella"].frozen is False
    spec["nodes"]["Umbrella"]["frozen"] = "perhaps"
    _refused(spec, "nodes.Umbrella.frozen")


def test_yaml_no_is_false_for_frozen_but_a_name_for_states(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(
        "kind: bayesian_network\nnodes:\n  A:\n    states: [no, yes]\n"
        "    cpd: {table: [0.5, 0.5], frozen: no}\n"
    )
    bn = dbn.load(path)
    assert bn.variables["A"].states == ("no", "yes")
    assert bn.cpds["A"].frozen is False


# ---------------------------------------------------------------------- B: sizes, aliases
def test_huge_card_is_refused_at_once():
    spec = _dbn_spec()
    node = spec["nodes"]["Umbrella"]
    del node["states"], node["cpd"]
    node["card"] = 1_000_000_000_000
    with _within(5):
        _refused(spec, "nodes.Umbrella.card", "<= 100000000")


def test_table_over_the_size_limit_is_refused_before_it_is_built():
    names = [f"s{i}" for i in range(20_000)]
    spec = {
        "kind": "bayesian_network",
        "nodes": {"A": {"states": names}, "B": {"states": names[:10_000], "parents": ["A"]}},
    }
    with _within(5):
        _refused(spec, "nodes.B", "200,000,000 entries")


def test_gmm_over_the_size_limit_is_refused():
    spec = _dbn_spec()
    spec["nodes"]["Reading"].update(components=60_000_000)
    _refused(spec, "nodes.Reading", "entries")


@pytest.mark.parametrize(
    "text",
    ["kind: dbn\nx: &r [*r]\n", "kind: dbn\nx: &r {a: *r}\n", "kind: dbn\nx: &r [1, [2, *r]]\n"],
)
def test_recursive_aliases_are_refused_at_read_time(tmp_path, text):
    path = tmp_path / "r.yaml"
    path.write_text(text)
    with pytest.raises(SpecError, match="recursive alias") as info:
        dbn.read_spec(path)
    assert info.value.source == str(path)


def _billion_laughs(levels: int = 9) -> str:
    lines = ["kind: dbn", "l0: &l0 [lol, lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    for i in range(1, levels):
        lines.append(f"l{i}: &l{i} [" + ", ".join([f"*l{i - 1}"] * 10) + "]")
    return "\n".join(lines) + "\n"


def test_billion_laughs_is_refused_at_read_time(tmp_path):
    path = tmp_path / "lol.yaml"
    path.write_text(_billion_laughs())
    with _within(5), pytest.raises(SpecError, match="billion laughs"):
        dbn.load(path)


def test_modest_aliases_still_work(tmp_path):
    path = tmp_path / "ok.yaml"
    path.write_text(
        "kind: bayesian_network\nrow: &row [0.5, 0.5]\nnodes:\n"
        "  A: {states: [a, b], cpd: {table: *row}}\n"
        "  B: {states: [a, b], parents: [A], cpd: {table: [*row, *row]}}\n"
    )
    assert dbn.load(path).cpds["B"].table.shape == (2, 2)


# ---------------------------------------------------------------------- C: internal errors
@pytest.mark.parametrize(
    "mutate, path",
    [
        (lambda s: s.update(kind=["dbn"]), "kind"),
        (lambda s: s["nodes"]["Umbrella"].update(type=["discrete"]), "nodes.Umbrella.type"),
        (lambda s: s["nodes"]["Umbrella"].update(type={"a": 1}), "nodes.Umbrella.type"),
    ],
)
def test_unhashable_kind_and_type(mutate, path):
    spec = _dbn_spec()
    mutate(spec)
    _refused(spec, path)


@pytest.mark.parametrize("card", ["abc", None, [2], 2.7, True, 0, "2"])
def test_card_must_be_a_positive_integer(card):
    spec = _dbn_spec()
    node = spec["nodes"]["Umbrella"]
    del node["states"], node["cpd"]
    node["card"] = card
    _refused(spec, "nodes.Umbrella.card", "positive integer")


def test_400_digit_integer_in_a_table():
    spec = _dbn_spec()
    spec["nodes"]["Umbrella"]["cpd"]["table"] = [[10**400, 0.2], [0.1, 0.9]]
    _refused(spec, "nodes.Umbrella.cpd", "not numeric")


@pytest.mark.parametrize("components", [[2], 1_000_000_000, 0, "2", 2.5, True])
def test_gmm_components_must_be_a_count(components):
    spec = _dbn_spec()
    spec["nodes"]["Reading"]["components"] = components
    _refused(spec, "nodes.Reading.components")


def test_gmm_components_zero_is_not_one():
    spec = _dbn_spec()
    spec["nodes"]["Reading"]["components"] = 0
    _refused(spec, "nodes.Reading.components", "positive integer")


# ---------------------------------------------------------------------- D: coercion
@pytest.mark.parametrize("weight", [float("inf"), float("nan"), 0, -1, "1", True])
def test_dbn_weight_must_be_a_finite_positive_number(weight):
    spec = _dbn_spec()
    spec["nodes"]["Reading"]["weight"] = weight
    _refused(spec, "nodes.Reading.weight")


def test_tabular_prior_that_is_not_a_number():
    spec = _dbn_spec()
    spec["nodes"]["Umbrella"]["cpd"]["prior"] = "abc"
    _refused(spec, "nodes.Umbrella.cpd", "prior")


def test_specs_are_not_modified_by_loading():
    spec = _dbn_spec()
    before = copy.deepcopy(spec)
    dbn.load(spec)
    assert spec == before
