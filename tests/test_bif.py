"""BIF import/export, and the bundled literature networks against pgmpy's numbers.

The reference values in ``tests/data/pgmpy_<net>.json`` were computed by pgmpy's own
BIF reader and variable elimination (``benchmarks/make_pgmpy_reference.py``), so a
match checks our reader (state order, row order, the ``table`` layout), the
enumeration oracle and the junction tree against an independent implementation.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import dbn
from dbn.cpds import TabularCPD
from dbn.enumeration import Enumeration
from dbn.errors import SpecError
from dbn.readwrite import read_bif, write_bif

DATA = Path(__file__).parent / "data"
BIF = DATA / "bif"
NETWORKS = ["asia", "cancer", "earthquake", "survey", "sachs", "child", "insurance", "alarm"]
#: nodes, arcs and free parameters as the bnlearn repository lists them
SIZES = {
    "asia": (8, 8, 18),
    "sachs": (11, 17, 178),
    "child": (20, 25, 230),
    "insurance": (27, 52, 1008),
    "alarm": (37, 46, 509),
}
#: networks small enough for the enumeration oracle (joint <= 200k entries)
SMALL = ["asia", "cancer", "earthquake", "survey", "sachs"]


def cpds_of(spec):
    nodes = spec["nodes"]
    cards = {n: len(v["states"]) for n, v in nodes.items()}
    return [
        TabularCPD(n, v["cpd"]["table"], v["parents"], [cards[p] for p in v["parents"]])
        for n, v in nodes.items()
    ]


def load_reference(net):
    return json.loads((DATA / f"pgmpy_{net}.json").read_text())


def state_indices(spec, evidence):
    return {n: spec["nodes"][n]["states"].index(s) for n, s in evidence.items()}


def table(spec, node):
    v = spec["nodes"][node]
    return np.asarray(v["cpd"]["table"]).reshape(-1, len(v["states"]))


# ---------------------------------------------------------------------- the bundled files


def test_asia():
    spec = read_bif(BIF / "asia.bif")
    assert spec["kind"] == "bayesian_network" and spec["name"] == "unknown"
    nodes = spec["nodes"]
    assert list(nodes) == ["asia", "tub", "smoke", "lung", "bronc", "either", "xray", "dysp"]
    assert all(v["type"] == "discrete" and v["states"] == ["yes", "no"] for v in nodes.values())
    assert nodes["asia"]["parents"] == [] and nodes["asia"]["cpd"]["table"] == [0.01, 0.99]
    assert nodes["either"]["parents"] == ["lung", "tub"]
    # the file lists (no, yes) before (yes, no): rows must come out in row-major order
    np.testing.assert_array_equal(table(spec, "either"), [[1, 0], [1, 0], [1, 0], [0, 1]])
    np.testing.assert_array_equal(
        table(spec, "dysp"), [[0.9, 0.1], [0.8, 0.2], [0.7, 0.3], [0.1, 0.9]]
    )


@pytest.mark.parametrize("net", NETWORKS)
def test_bundled_networks_parse_and_are_normalised(net):
    spec = read_bif(BIF / f"{net}.bif")
    nodes = spec["nodes"]
    ref = load_reference(net)
    assert {n: v["states"] for n, v in nodes.items()} == ref["states"]
    arcs = params = 0
    for name, v in nodes.items():
        t = table(spec, name)
        n_configs = math.prod(len(nodes[p]["states"]) for p in v["parents"])
        assert t.shape == (n_configs, len(v["states"]))
        np.testing.assert_allclose(t.sum(axis=1), 1.0, atol=1e-6)
        assert np.all(t >= 0)
        arcs += len(v["parents"])
        params += n_configs * (len(v["states"]) - 1)
    if net in SIZES:
        assert (len(nodes), arcs, params) == SIZES[net]


@pytest.mark.parametrize("net", NETWORKS)
def test_round_trip(net):
    spec = read_bif(BIF / f"{net}.bif")
    text = write_bif(spec)
    again = read_bif(text)
    assert again["nodes"] == spec["nodes"]  # floats bit for bit
    assert write_bif(again) == text


def test_gzip_and_path_like(tmp_path):
    import gzip

    raw = (BIF / "asia.bif").read_bytes()
    (tmp_path / "asia.bif.gz").write_bytes(gzip.compress(raw))
    assert read_bif(tmp_path / "asia.bif.gz") == read_bif(str(BIF / "asia.bif"))


# ---------------------------------------------------------------------- the format

SMALL_NET = """
/* A comment before the network,
   over two lines */
network "tiny net" {
  property author = someone ;
}
variable A { type discrete [ 2 ] { a0, a1 }; property position = (1, 2) ; }
variable  B{type discrete[3]{b0 b1 b2};}   // no commas: they are optional
variable "C node" {
  type discrete [ 2 ] { "c 0", c1 };
}
probability ( A ) { table 0.3 0.7 ; }
probability ( B | A ) {
  (a1) 0.1, 0.2, 0.7;   // rows in any order
  (a0) 0.5, 0.25, 0.25;
}
probability ( "C node" | A, B ) {
  default 0.5, 0.5;
  (a0, b2) 0.9, 0.1;
  (a1, b0) 0.2, 0.8;
}
"""


def test_comments_properties_quotes_default_rows():
    spec = read_bif(SMALL_NET, include_properties=True)
    assert spec["name"] == "tiny net"
    assert spec["properties"] == ["author = someone"]
    nodes = spec["nodes"]
    assert nodes["A"]["properties"] == ["position = (1, 2)"]
    assert nodes["C node"]["states"] == ["c 0", "c1"]
    assert nodes["B"]["states"] == ["b0", "b1", "b2"]
    np.testing.assert_array_equal(table(spec, "B"), [[0.5, 0.25, 0.25], [0.1, 0.2, 0.7]])
    expected = np.full((6, 2), 0.5)
    expected[2], expected[3] = [0.9, 0.1], [0.2, 0.8]  # (a0, b2) is row 2, (a1, b0) row 3
    np.testing.assert_array_equal(table(spec, "C node"), expected)
    # without include_properties the spec holds nothing but the model
    plain = read_bif(SMALL_NET)
    assert "properties" not in plain and "properties" not in plain["nodes"]["A"]
    # quoted names survive a round trip
    again = read_bif(write_bif(spec), include_properties=True)
    assert again["nodes"] == spec["nodes"]


def test_table_form_orders_child_slowest():
    """``table`` lists values in the counting order of (child, parents...): the child
    varies slowest.  pgmpy's BIFReader reads this very text the same way (checked by
    hand against pgmpy 1.1.2 when writing this test: its CPD values, shape (card, P),
    are [[0.9, 0.8, 0.7, 0.1], [0.1, 0.2, 0.3, 0.9]])."""
    text = (BIF / "asia.bif").read_text()
    rows = text.split("probability ( dysp | bronc, either ) {")[1].split("}")[0]
    as_table = "\n  table 0.9, 0.8, 0.7, 0.1, 0.1, 0.2, 0.3, 0.9;\n"
    spec = read_bif(text.replace(rows, as_table))
    np.testing.assert_array_equal(table(spec, "dysp"), table(read_bif(text), "dysp"))
    # explicit rows take precedence over the table
    both = text.replace(rows, as_table + "  (no, no) 0.5, 0.5;\n")
    assert table(read_bif(both), "dysp")[3].tolist() == [0.5, 0.5]


def test_write_bif_from_a_hand_written_spec():
    spec = {
        "kind": "bayesian_network",
        "nodes": {
            "Rain": {"type": "discrete", "states": ["no", "yes"], "cpd": {"table": [0.8, 0.2]}},
            "Wet": {
                "type": "discrete",
                "card": 2,
                "parents": ["Rain"],
                "cpd": {"table": [[0.9, 0.1], [0.2, 0.8]]},
            },
        },
    }
    text = write_bif(spec)
    assert "network unknown {" in text
    assert "probability ( Wet | Rain ) {\n  (no) 0.9, 0.1;\n  (yes) 0.2, 0.8;\n}" in text
    back = read_bif(text)
    assert back["nodes"]["Wet"]["states"] == ["s0", "s1"]
    assert back["nodes"]["Wet"]["cpd"]["table"] == [[0.9, 0.1], [0.2, 0.8]]


@pytest.mark.parametrize(
    "spec, path",
    [
        ({"nodes": {}}, "nodes"),
        ({"kind": "dbn", "nodes": {"A": {"states": [0, 1]}}}, "kind"),
        ({"nodes": {"A": {"type": "gaussian", "dim": 1}}}, "nodes.A.type"),
        ({"nodes": {"A": {"type": "discrete"}}}, "nodes.A"),
        (
            {"nodes": {"A": {"states": ["x"], "parents": ["Z"], "cpd": {"table": [1]}}}},
            "parents[0]",
        ),
        ({"nodes": {"A": {"states": ["x", "y"]}}}, "nodes.A.cpd"),
        ({"nodes": {"A": {"states": ["x", "y"], "cpd": {"table": [1, 0, 0]}}}}, "cpd.table"),
    ],
)
def test_write_bif_rejects_bad_specs(spec, path):
    with pytest.raises(SpecError, match=path.replace("[", r"\[").replace("]", r"\]")):
        write_bif(spec)


# ---------------------------------------------------------------------- malformed files


def _asia_with(old: str, new: str) -> str:
    text = (BIF / "asia.bif").read_text()
    assert old in text
    return text.replace(old, new, 1)


def _line_of(text: str, fragment: str) -> int:
    return text[: text.index(fragment)].count("\n") + 1


MALFORMED = [
    # (old, new, variable named, fragment whose line is reported, words in the message)
    ("probability ( tub | asia )", "probability ( tub | asai )", "tub", "( tub | asai", "unknown"),
    ("probability ( xray | either )", "probability ( xrya | either )", "xrya", "xrya", "unknown"),
    (
        "  (no) 0.01, 0.99;\n}\nprobability ( smoke )",
        "}\nprobability ( smoke )",
        "tub",
        "probability ( tub",
        "no values for configuration (no)",
    ),
    ("(yes) 0.98, 0.02;", "(yes) 0.98, 0.01, 0.01;", "xray", "(yes) 0.98, 0.01", "3 values"),
    ("(yes) 0.98, 0.02;", "(yes) 0.98, 0.03;", "xray", "(yes) 0.98, 0.03", "sums to 1.01"),
    ("(yes) 0.98, 0.02;", "(yes) 0.98, -0.02;", "xray", "-0.02", "not a probability"),
    ("(yes) 0.98, 0.02;", "(yes) 0.98, abc;", "xray", "abc", "'abc' is not a probability"),
    ("(yes) 0.98, 0.02;", "(maybe) 0.98, 0.02;", "xray", "(maybe)", "unknown state 'maybe'"),
    ("(yes, no) 0.8, 0.2;", "(yes) 0.8, 0.2;", "dysp", "(yes) 0.8, 0.2;", "names 1 states"),
    ("(no, no) 0.1, 0.9;", "(no, yes) 0.1, 0.9;", "dysp", "(no, yes) 0.1, 0.9", "given twice"),
    ("table 0.5, 0.5;", "table 0.5, 0.25, 0.25;", "smoke", "0.5, 0.25", "3 values"),
    (
        "type discrete [ 2 ] { yes, no };\n}\nvariable smoke",
        "type discrete [ 3 ] { yes, no };\n}\nvariable smoke",
        "tub",
        "[ 3 ]",
        "declares 3 states",
    ),
    (
        "probability ( asia ) {\n  table 0.01, 0.99;\n}\n",
        "",
        "asia",
        "variable asia",
        "no probability block",
    ),
]


@pytest.mark.parametrize("old, new, variable, fragment, words", MALFORMED)
def test_malformed_bif_names_variable_and_line(old, new, variable, fragment, words):
    text = _asia_with(old, new)
    with pytest.raises(SpecError) as info:
        read_bif(text)
    err = info.value
    assert err.variable == variable
    assert f"'{variable}'" in str(err)
    assert words in str(err)
    assert err.line == _line_of(text, fragment), str(err)
    assert str(err).startswith(f"line {err.line}: ")


@pytest.mark.parametrize(
    "text, words",
    [
        ("network x { }\nvariable A { type discrete [ 2 ] { a, b }; }\n/* open", "unterminated"),
        ("network x { }\nvariable A { type discrete [ 2 ] { a, b }; ", "end of file"),
        ("network x { }\nnode A { }", "expected 'network', 'variable' or 'probability'"),
        ("network x { }\nvariable A { type continuous; }", "not supported"),
        ("network x { }\nvariable A { type discrete [ 2 ] { a, a }; }", "repeats"),
        (
            "network x { }\nvariable A { type discrete [ 1 ] { a }; }\n"
            "variable A { type discrete [ 1 ] { a }; }",
            "declared twice",
        ),
    ],
)
def test_syntax_errors(text, words):
    with pytest.raises(SpecError, match=words):
        read_bif(text)


def test_error_names_the_file(tmp_path):
    bad = tmp_path / "broken.bif"
    bad.write_text(_asia_with("(yes) 0.98, 0.02;", "(yes) 0.98, 0.03;"))
    with pytest.raises(SpecError, match=r"^broken\.bif: line \d+: probability of 'xray'"):
        read_bif(bad)


def test_missing_file():
    with pytest.raises(OSError):
        read_bif("no/such/file.bif")


# ---------------------------------------------------------------------- against pgmpy


@pytest.mark.parametrize("net", SMALL)
def test_oracle_matches_pgmpy(net):
    spec = read_bif(BIF / f"{net}.bif")
    oracle = Enumeration(cpds_of(spec))
    for case in load_reference(net)["cases"]:
        evidence = state_indices(spec, case["evidence"])
        assert oracle.log_probability(evidence) == pytest.approx(case["log_probability"], abs=1e-12)
        marginals = oracle.marginals(evidence)
        for node, ref in case["marginals"].items():
            np.testing.assert_allclose(marginals[node], ref, rtol=0, atol=1e-12, err_msg=node)


@pytest.mark.parametrize("net", NETWORKS)
def test_engine_matches_pgmpy(net):
    bn = dbn.load(read_bif(BIF / f"{net}.bif"))
    for case in load_reference(net)["cases"]:
        evidence = case["evidence"]  # state names, as the engine accepts them
        assert bn.log_probability(evidence) == pytest.approx(case["log_probability"], abs=1e-10)
        marginals = bn.marginals(evidence)
        for node, ref in case["marginals"].items():
            np.testing.assert_allclose(marginals[node], ref, rtol=0, atol=1e-10, err_msg=node)
