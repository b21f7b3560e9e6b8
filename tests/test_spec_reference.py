"""docs/spec_reference.md lists exactly the keys the spec parser accepts.

The keys the parser accepts at each place are asked of the parser itself, through its
public behaviour (an unknown key is refused with the list of the keys allowed there),
so the check survives a reorganisation of the parser's modules; the documented keys
are the backticked names in the first column of each table marked
``<!-- keys: PLACE -->``.
"""

from __future__ import annotations

import copy
import re
from pathlib import Path

import pytest
import yaml

import dbn
import dbn.cpds
from models.activity.recognizer import Recognizer

REPO = Path(__file__).resolve().parents[1]
REFERENCE = REPO / "docs" / "spec_reference.md"

_MARK = re.compile(r"<!-- keys: ([\w ]+) -->\n((?:\|.*\n)+)")
_ALLOWED = re.compile(r"unknown key \(expected one of \[(.*?)\]\)")

BASE = {
    "kind": "hhmm",
    "levels": [
        {"name": "top", "states": ["a", "b"]},
        {"name": "low", "states": ["x", "y"], "models": {"a": {"children": ["x"]}, "b": {}}},
    ],
    "observations": {"o": {"type": "gaussian", "columns": ["c1", "c2"]}},
    "sequence_observations": {"s": {"states": ["u", "v"]}},
}


def documented() -> dict[str, list[list[str]]]:
    """Place -> the rows of its table (cells), header and rule left out."""
    out = {}
    for m in _MARK.finditer(REFERENCE.read_text()):
        rows = [line.strip().strip("|").split("|") for line in m.group(2).splitlines()]
        out[m.group(1)] = [[c.strip() for c in r] for r in rows[2:]]
    return out


def keys_in(rows: list[list[str]], column: int = 0) -> set[str]:
    names = [re.fullmatch(r"`(\w+)`", r[column]) for r in rows]
    assert all(names), [r[column] for r, n in zip(rows, names, strict=True) if not n]
    return {n.group(1) for n in names}


def accepted(edit, load=dbn.load) -> set[str]:
    """The keys the parser lists when the spec edited by ``edit`` has an unknown key."""
    spec = copy.deepcopy(BASE)
    edit(spec)
    with pytest.raises(dbn.errors.SpecError, match="unknown key") as info:
        load(spec)
    (listed,) = _ALLOWED.findall(str(info.value))
    return {k.strip().strip("'") for k in listed.split(",")}


def test_the_base_spec_loads():
    Recognizer(copy.deepcopy(BASE))


def test_level_keys():
    got = accepted(lambda s: s["levels"][0].update(zzz=1))
    assert got == accepted(lambda s: s["levels"][1].update(zzz=1))  # one set for every level
    assert keys_in(documented()["level"]) == got


def test_sub_model_keys():
    got = accepted(lambda s: s["levels"][1]["models"]["a"].update(zzz=1))
    assert keys_in(documented()["model"]) == got


def test_grammar_keys():
    got = accepted(lambda s: s["levels"][1]["models"]["a"].update(grammar={"zzz": 1}))
    assert got == accepted(lambda s: s["levels"][0].update(grammar={"zzz": 1}))
    assert keys_in(documented()["grammar"]) == got
    got = accepted(
        lambda s: s["levels"][1]["models"]["a"].update(grammar={"from_labels": True, "zzz": 1})
    )
    assert keys_in(documented()["from_labels"]) == got


def test_observation_keys_and_every_registered_types_options():
    doc = documented()
    common = keys_in(doc["observation"])
    options: dict[str, set[str]] = {}
    for row in doc["observation options"]:
        options.setdefault(row[0].strip("`"), set()).add(row[1].strip("`"))
    for typ in dbn.cpds.node_types():
        got = accepted(lambda s, t=typ: s["observations"].update(o={"type": t, "zzz": 1}))
        own = set(dbn.cpds.cpd_class(typ).node_options)
        assert got - own == common, typ
        assert options.get(typ, set()) == own, typ
    # the types named in the table are registered
    assert set(options) <= set(dbn.cpds.node_types())


def test_sequence_observation_keys():
    got = accepted(lambda s: s["sequence_observations"]["s"].update(zzz=1), load=Recognizer)
    assert keys_in(documented()["sequence observation"]) == got


def test_top_level_keys_are_the_ones_read():
    # the parser refuses an unknown top-level key and keeps only the recogniser's
    # sequence_observations and the live inference's online in `extra`: the other
    # documented keys are read
    documented_keys = keys_in(documented()["spec"])
    assert accepted(lambda s: s.update(zzz=1)) == documented_keys
    spec = copy.deepcopy(BASE)
    spec.update(name="n", description="d", online={"weight_scale": 2})
    assert set(spec) == documented_keys
    assert set(dbn.load(spec).structure.extra) == {"sequence_observations", "online"}


def test_online_keys():
    got = accepted(lambda s: s.update(online={"zzz": 1}))
    assert keys_in(documented()["online"]) == got


def test_a_misspelt_top_level_key_is_refused_at_that_key():
    spec = copy.deepcopy(BASE)
    spec["sequence_observation"] = spec.pop("sequence_observations")
    with pytest.raises(dbn.errors.SpecError, match="unknown key") as info:
        Recognizer(spec)
    assert info.value.path == "sequence_observation"
    assert "'sequence_observations'" in str(info.value)


def test_the_complete_example_loads():
    text = REFERENCE.read_text()
    block = text.split("## A complete example", 1)[1].split("```yaml\n", 1)[1].split("```", 1)[0]
    spec = yaml.safe_load(block)
    model = Recognizer(spec).model
    assert model.levels == ["chore", "motion"]
    assert model.structure.level("chore").independent == ("idle",)


def test_the_docs_link_each_other_and_every_link_resolves():
    docs = REPO / "docs"
    pages = {p: p.read_text() for p in (docs / "spec_reference.md", docs / "hhmm_spec.md")}
    pages[REPO / "README.md"] = (REPO / "README.md").read_text()
    pages[docs / "tutorial_own_hierarchy.md"] = (docs / "tutorial_own_hierarchy.md").read_text()
    assert "(hhmm_spec.md)" in pages[docs / "spec_reference.md"]
    assert "(spec_reference.md)" in pages[docs / "hhmm_spec.md"]
    for target in ("spec_reference.md", "hhmm_spec.md", "tutorial_own_hierarchy.md"):
        assert f"(docs/{target})" in pages[REPO / "README.md"], target
    for page, text in pages.items():
        for link in re.findall(r"\]\(([^)#]+\.(?:md|yaml))\)", text):
            assert (page.parent / link).is_file(), (page.name, link)
