"""Spec loading: every bad spec raises one SpecError quoting the YAML path."""

from __future__ import annotations

import copy

import pytest
from dbn_helpers import UMBRELLA

import dbn
from dbn.errors import DBNError, SpecError

GOOD = copy.deepcopy(UMBRELLA)
GOOD["nodes"]["Reading"] = {
    "type": "gaussian",
    "dim": 2,
    "parents": ["Rain"],
    "covariance": "full",
    "cpd": {"mean": [[0, 0], [1, 1]], "cov": [[[1, 0], [0, 1]], [[2, 0], [0, 2]]]},
}


def _with(path, value, base=GOOD):
    spec = copy.deepcopy(base)
    node = spec
    for key in path[:-1]:
        node = node[key]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return spec


def test_the_design_example_loads():
    model = dbn.load(GOOD)
    assert model.interface == ["Rain"]
    assert set(model.predict_proba({"Umbrella": [1, 0, 1]})) == {"Rain", "Umbrella"}


@pytest.mark.parametrize(
    "path, value, where, what",
    [
        (
            ("nodes", "Umbrella", "parents"),
            ["Rian"],
            "nodes.Umbrella.parents[0]",
            "unknown node 'Rian'",
        ),
        (("nodes", "Rain", "previous"), ["Snow"], "nodes.Rain.previous[0]", "unknown node 'Snow'"),
        (("nodes", "Umbrella", "type"), "poisson", "nodes.Umbrella.type", "unknown type 'poisson'"),
        (("nodes", "Umbrella", "cpd", "table"), [[0.8, 0.2]], "nodes.Umbrella.cpd", "shape"),
        (
            ("nodes", "Umbrella", "cpd", "table"),
            [[0.8, 0.3], [0.1, 0.9]],
            "nodes.Umbrella.cpd",
            "sum to 1",
        ),
        (
            ("nodes", "Umbrella", "cpd", "table"),
            [[1.2, -0.2], [0.1, 0.9]],
            "nodes.Umbrella.cpd",
            "probabilit",
        ),
        (
            ("nodes", "Reading", "cpd", "cov"),
            [[[1, 2], [2, 1]], [[2, 0], [0, 2]]],
            "nodes.Reading.cpd",
            "definite",
        ),
        (
            ("nodes", "Reading", "cpd", "cov"),
            [[[1, 0], [0, -1]], [[2, 0], [0, 2]]],
            "nodes.Reading.cpd",
            "negative variance",
        ),
        (("nodes", "Reading", "covariance"), "diag", "nodes.Reading", ""),
        (("nodes", "Reading", "dim"), 0, "nodes.Reading.dim", "positive integer"),
        (("nodes", "Rain", "states"), [], "nodes.Rain.states", "non-empty"),
        (("nodes", "Rain", "initial"), KeyError, "nodes.Rain.initial", "slice-0"),
        (("kind",), "markov_chain", "kind", "unknown kind"),
        (("nodes", "Rain", "colour"), "blue", "nodes.Rain", "unknown keys"),
        (("nodes", "Umbrella", "parents"), ["Reading"], "nodes.Umbrella.parents[0]", "continuous"),
    ],
)
def test_bad_specs_name_the_yaml_path(path, value, where, what):
    spec = _with(path, value)
    if path == ("nodes", "Reading", "covariance"):
        # variances as (P, D) are the diag form: the full matrices given are then wrong
        spec["nodes"]["Reading"]["cpd"]["cov"] = [[1, -1], [2, 2]]
    with pytest.raises(SpecError) as err:
        dbn.load(spec)
    assert str(err.value).startswith(where), str(err.value)
    assert what in str(err.value)


def test_cycle_is_reported():
    spec = copy.deepcopy(GOOD)
    spec["nodes"]["Rain"]["parents"] = ["Umbrella"]
    spec["nodes"]["Rain"]["cpd"] = {"table": [[0.5, 0.5]] * 4}
    spec["nodes"]["Rain"]["initial"] = {"table": [[0.5, 0.5]] * 2}
    with pytest.raises(SpecError, match="cycle"):
        dbn.load(spec)


def test_yaml_syntax_error_names_file_and_line(tmp_path):
    f = tmp_path / "broken.yaml"
    f.write_text("kind: dbn\nnodes:\n  Rain: {type: discrete, states: [no, yes]\n  Umbrella: 3\n")
    with pytest.raises(SpecError) as err:
        dbn.load(f)
    msg = str(err.value)
    assert str(f) in msg and "line" in msg and "YAML" in msg


def test_missing_file_and_non_mapping(tmp_path):
    with pytest.raises(SpecError, match="not found"):
        dbn.load(tmp_path / "nope.yaml")
    f = tmp_path / "list.yaml"
    f.write_text("- 1\n- 2\n")
    with pytest.raises(SpecError, match="mapping"):
        dbn.load(f)


def test_yaml_tags_are_not_executed(tmp_path):
    f = tmp_path / "evil.yaml"
    f.write_text("kind: !!python/object/apply:os.system ['echo pwned']\nnodes: {}\n")
    with pytest.raises(SpecError):
        dbn.load(f)


def test_every_spec_error_is_a_dbn_error():
    assert issubclass(SpecError, DBNError) and issubclass(SpecError, ValueError)


def test_yes_no_state_names_stay_names(tmp_path):
    """YAML 1.1 reads `no`/`yes` as booleans; specs read them as the state names they are."""
    f = tmp_path / "u.yaml"
    f.write_text(
        "kind: bayesian_network\nnodes:\n  Rain:\n    type: discrete\n    states: [no, yes]\n"
        "    cpd: {table: [0.4, 0.6]}\n  Flag:\n    states: [a, b]\n    parents: [Rain]\n"
        "    cpd: {table: [[0.5, 0.5], [0.1, 0.9]], frozen: true}\n"
    )
    bn = dbn.load(f)
    assert bn.variables["Rain"].states == ("no", "yes")
    assert bn.cpds["Flag"].frozen is True
    assert bn.marginals({"Rain": "yes"})["Flag"][1] == pytest.approx(0.9)
