"""Spec reading under hostile input (issue 10): booleans, counts, sizes, aliases.

Every case names the YAML path in one ``dbn.errors.SpecError``; nothing hangs, no
foreign exception escapes, nothing is coerced silently.
"""

from __future__ import annotations

import copy
import signal
import warnings
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from dbn_helpers import UMBRELLA

import dbn
from dbn.errors import SpecError
from models.activity.recognizer import Recognizer
from models.hhmm.features import ObservationFeatures
from models.hhmm.model import from_spec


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
    """The umbrella world with a GMM reading on Rain."""
    spec = copy.deepcopy(UMBRELLA)
    spec["nodes"]["Reading"] = {"type": "gmm", "dim": 1, "components": 2, "parents": ["Rain"]}
    return spec


def _refused(spec, path: str, match: str | None = None, load=dbn.load) -> SpecError:
    """Assert that ``load(spec)`` raises one SpecError at ``path`` (and no warning)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy warning may leak either
        with pytest.raises(SpecError) as info:
            load(spec)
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
    from dbn.validate import boolean

    assert boolean(value, "x") is expected


@pytest.mark.parametrize("value", ["maybe", {"a": 1}, 2, 0, None, 1.0, [True]])
def test_boolean_refuses_anything_else(value):
    from dbn.validate import boolean

    with pytest.raises(SpecError, match="a.b: expected true or false"):
        boolean(value, "a.b")


@pytest.mark.parametrize("value", [0, -1, 2.5, 2.0, "2", True, None, [2], 10**9, 10**400])
def test_count_refuses_what_is_not_a_count(value):
    from dbn.validate import count

    with pytest.raises(SpecError, match="^k: expected"):
        count(value, "k")


@pytest.mark.parametrize("value", [float("inf"), float("nan"), 10**400, "1", True, None])
def test_number_refuses_non_finite_and_non_numbers(value):
    from dbn.validate import number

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


def test_fixed_mask_reads_yaml_words_and_refuses_numbers():
    spec = _dbn_spec()
    cpd = spec["nodes"]["Umbrella"]["cpd"]
    cpd["fixed"] = ["no", "yes"]  # was: both rows fixed ("no" is a non-empty string)
    fixed = dbn.load(spec).cpds["Umbrella"].fixed
    np.testing.assert_array_equal(fixed, [[False, False], [True, True]])
    cpd["fixed"] = [0.5, 2]
    _refused(spec, "nodes.Umbrella.cpd.fixed", "true/false")
    cpd["fixed"] = ["maybe", True]
    _refused(spec, "nodes.Umbrella.cpd.fixed", "true or false")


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


def test_table_over_the_available_memory_is_refused(monkeypatch):
    import dbn.validate

    monkeypatch.setattr(dbn.validate, "_available_bytes", lambda: 8 * 1000)
    names = [f"s{i}" for i in range(50)]
    spec = {"kind": "bayesian_network", "nodes": {"A": {"states": names}}}
    dbn.load(spec)  # 50 entries
    spec["nodes"]["B"] = {"states": names, "parents": ["A"]}
    _refused(spec, "nodes.B", "the limit is 1,000")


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


# ---------------------------------------------------------------------- kind: hhmm
_THREE = Path(__file__).resolve().parents[1] / "specs" / "three_level_example.yaml"


def _hhmm_spec() -> dict:
    return dbn.read_spec(_THREE)


def _hhmm_refused(spec, path: str, match: str | None = None) -> SpecError:
    return _refused(spec, path, match, load=from_spec)


@pytest.mark.parametrize(
    "key, word, attribute, expected",
    [
        ("standardize", "no", "standardize", False),
        ("standardise", "off", "standardize", False),
        ("standardize", "yes", "standardize", True),
        ("quaternion", "no", "quaternion", False),
        ("quaternion", "on", "quaternion", True),
    ],
)
def test_observation_booleans_read_yaml_words(key, word, attribute, expected):
    spec = _hhmm_spec()
    del spec["observations"]["hand"]["standardize"]
    spec["observations"]["hand"][key] = word
    model = from_spec(spec)
    assert getattr(model.features.features["hand"], attribute) is expected


def test_quaternion_no_keeps_a_position_as_it_is(tmp_path):
    """``quaternion: no`` on four ``_q*`` columns: their signs are left alone."""
    path = tmp_path / "q.yaml"
    text = _THREE.read_text().replace(
        "columns: [hand_x, hand_y, hand_z]", "columns: [o_qw, o_qx, o_qy, o_qz]\n    quaternion: no"
    )
    path.write_text(text)
    f = from_spec(path).features.features["hand"]
    assert f.quaternion is False
    q = {"o_qw": [-1.0, 1.0], "o_qx": [0.0, 0.0], "o_qy": [0.0, 0.0], "o_qz": [0.0, 0.0]}
    np.testing.assert_array_equal(f.unscaled(q)[:, 0], [-1.0, 1.0])


@pytest.mark.parametrize(
    "edit, path",
    [
        (
            lambda s: s["observations"]["hand"].update(standardize={"a": 1}),
            "observations.hand.standardize",
        ),
        (
            lambda s: s["observations"]["hand"].update(standardize="maybe"),
            "observations.hand.standardize",
        ),
        (lambda s: s["observations"]["hand"].update(quaternion=2), "observations.hand.quaternion"),
        (lambda s: s["observations"]["hand"].update(frozen="maybe"), "observations.hand.frozen"),
        (lambda s: s["levels"][0].update(finish="perhaps"), "levels[0].finish"),
        (
            lambda s: s["levels"][2]["models"]["DRINK"]["grammar"].update(self_loops="sometimes"),
            "levels[2].models.DRINK.grammar.self_loops",
        ),
    ],
)
def test_hhmm_booleans_refuse_non_booleans(edit, path):
    spec = _hhmm_spec()
    edit(spec)
    _hhmm_refused(spec, path, "expected true or false")


def test_hhmm_boolean_words_are_booleans():
    spec = _hhmm_spec()
    spec["levels"][0]["finish"] = "yes"
    spec["levels"][2]["models"]["DRINK"]["grammar"]["self_loops"] = "no"
    spec["observations"]["hand"]["frozen"] = "no"
    model = from_spec(spec)
    assert model.structure.top_finish is True
    assert model.to_dbn_spec()["nodes"]["hand"]["frozen"] is False


def test_recognizer_backoff_is_a_boolean():
    assert Recognizer(_THREE, backoff="no").backoff is False
    with pytest.raises(SpecError, match="backoff"):
        Recognizer(_THREE, backoff="maybe")


def test_recursive_alias_is_refused_before_training(tmp_path):
    """The spec is refused when it is read, so ``hhmm train`` never trains a model it
    then cannot save."""
    path = tmp_path / "r.yaml"
    path.write_text(_THREE.read_text() + "notes: &r [*r]\n")
    with pytest.raises(SpecError, match="recursive alias"):
        Recognizer(path)
    with pytest.raises(SpecError, match="recursive alias"):
        dbn.load(path)


def test_hhmm_train_refuses_a_recursive_alias_before_training(tmp_path, capsys):
    """``hhmm train`` exits 2 naming the file and the alias, and writes no model."""
    from models.cli import main

    spec = tmp_path / "r.yaml"
    spec.write_text(_THREE.read_text() + "notes: &r [*r]\n")
    (tmp_path / "data").mkdir()
    out = tmp_path / "m.npz"
    code = main(["train", "--spec", str(spec), "--data", str(tmp_path / "data"), "--out", str(out)])
    assert code == 2
    assert "recursive alias" in capsys.readouterr().err
    assert not out.exists()


def test_hhmm_billion_laughs_is_refused(tmp_path):
    path = tmp_path / "lol.yaml"
    path.write_text(_THREE.read_text() + _billion_laughs().replace("kind: dbn\n", ""))
    with _within(5), pytest.raises(SpecError, match="billion laughs"):
        from_spec(path)


@pytest.mark.parametrize(
    "edit, path",
    [
        (lambda s: s["levels"][1].update(prior=10**400), "levels[1].prior"),
        (
            lambda s: s["levels"][2]["models"]["DRINK"]["grammar"].update(duration=10**400),
            "levels[2].models.DRINK.grammar.duration",
        ),
        (
            lambda s: s["levels"][2]["models"]["DRINK"]["grammar"].update(
                duration={"LIFT": 10**400}
            ),
            "levels[2].models.DRINK.grammar.duration.LIFT",
        ),
        (lambda s: s["observations"]["hand"].update(weight=10**400), "observations.hand.weight"),
        (
            lambda s: s["levels"][0].update(start={"breakfast": 10**400}),
            "levels[0].start.breakfast",
        ),
        (lambda s: s["levels"][0].update(start=[10**400, 0]), "levels[0].start"),
    ],
)
def test_huge_integers_in_number_fields(edit, path):
    spec = _hhmm_spec()
    edit(spec)
    _hhmm_refused(spec, path)


@pytest.mark.parametrize("value", [2**64, 2**64 + 1, 3 * 2**70])
def test_integers_beyond_int64_are_numbers(value):
    spec = _hhmm_spec()
    spec["levels"][1]["prior"] = value
    spec["observations"]["hand"]["weight"] = value
    spec["levels"][2]["models"]["DRINK"]["grammar"]["duration"] = {"LIFT": value}
    model = from_spec(spec)
    assert model.structure.levels[1].prior == float(value)


def test_start_mapping_beyond_int64_is_normalised_or_refused():
    spec = _hhmm_spec()
    spec["levels"][0]["start"] = {"breakfast": 2**64}
    _hhmm_refused(spec, "levels[0].start", "must sum to 1")


def test_restart_after_child_with_a_grammar_that_is_not_a_mapping():
    spec = _hhmm_spec()
    top = spec["levels"][0]
    for key in ("start", "initial", "transitions", "end"):
        top.pop(key)
    top.update(restart_after_child=True, grammar=5)
    _hhmm_refused(spec, "levels[0].grammar", "expected a mapping")


@pytest.mark.parametrize(
    "edit, path, match",
    [
        ({"transform": ["planar"]}, "observations.hand.transform", "expected one of"),
        ({"transform": {"a": 1}}, "observations.hand.transform", "expected one of"),
        ({"scaler": "x"}, "observations.hand.scaler", "mean"),
        ({"scaler": {"mean": [0.0], "scale": [1.0]}}, "observations.hand.scaler", "6 finite"),
        (
            {"scaler": {"mean": [0.0] * 6, "scale": [0.0] * 6}},
            "observations.hand.scaler",
            "> 0",
        ),
        ({"derive": [{"a": 1}]}, "observations.hand.derive[0]", "expected a name"),
        ({"lag": 2.0}, "observations.hand.lag", "positive integer"),
        ({"every": "2"}, "observations.hand.every", "positive integer"),
        ({"weight": float("inf")}, "observations.hand.weight", "> 0"),
    ],
)
def test_observation_options_that_used_to_crash_or_coerce(edit, path, match):
    spec = _hhmm_spec()
    spec["observations"]["hand"].update(edit)
    _hhmm_refused(spec, path, match)


@pytest.mark.parametrize("components", [0, "2", 2.5, True, [2]])
def test_hhmm_gmm_components_are_counts(components):
    spec = _hhmm_spec()
    spec["observations"]["hand"].update(type="gmm", components=components)
    _hhmm_refused(spec, "observations.hand.components", "positive integer")


def test_scaler_round_trips():
    spec = _hhmm_spec()
    spec["observations"]["hand"].update(
        standardize=True, scaler={"mean": [1.0] * 6, "scale": [2.0] * 6}
    )
    model = from_spec(spec)
    assert model.to_spec()["observations"]["hand"]["scaler"] == {
        "mean": [1.0] * 6,
        "scale": [2.0] * 6,
    }


def test_empty_starts_names_the_grammar_and_leaks_no_warning():
    spec = _hhmm_spec()
    spec["levels"][1]["models"]["breakfast"]["grammar"]["starts"] = []
    _hhmm_refused(spec, "levels[1].models.breakfast.grammar.starts", "at least one start")


def test_empty_starts_in_the_paper_spec_names_pour():
    spec = dbn.read_spec(Path(__file__).resolve().parents[1] / "specs" / "activity.yaml")
    spec["levels"][1]["models"]["POUR"]["grammar"]["starts"] = []
    _hhmm_refused(spec, "levels[1].models.POUR.grammar.starts")


@pytest.mark.parametrize("name", ["F_primitive", "F_task"])
def test_level_named_like_a_finish_flag(name):
    """A level called F_<another level> would share the compiled flag node's name."""
    spec = _hhmm_spec()
    spec["levels"][0]["name"] = name
    _hhmm_refused(spec, "levels[0].name", "finish flag")


def test_observation_prior_error_names_the_spec_file(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text(_THREE.read_text() + "    prior: abc\n")
    err = _hhmm_refused(path, "observations.hand", "prior")
    assert str(path) in str(err)


def test_observation_cpd_is_checked_at_load_time(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text(_THREE.read_text() + "    cpd: {mean: [[0, 0]], cov: [[1, 0], [0, 1]]}\n")
    err = _hhmm_refused(path, "observations.hand.cpd")
    assert str(path) in str(err)


def test_observation_layer_errors_carry_their_key():
    with pytest.raises(dbn.errors.ParameterError) as info:
        ObservationFeatures("o", ["a", "b", "c"], transform="up")
    assert info.value.key == "transform"
    with pytest.raises(dbn.errors.ParameterError) as info:
        ObservationFeatures("o", ["a"], derive=["raw", "jerk"])
    assert info.value.key == "derive"


# ---------------------------------------------------------------------- B: linear cost
def _chain_spec(n: int) -> dict:
    """An HHMM whose bottom level has n states in one cycle (one parent state)."""
    states = [f"s{i}" for i in range(n)]
    successors = {s: [states[(i + 1) % n]] for i, s in enumerate(states)}
    return {
        "kind": "hhmm",
        "levels": [
            {"name": "task", "states": ["A"], "grammar": {}},
            {
                "name": "prim",
                "states": states,
                "models": {"A": {"grammar": {"starts": [states[0]], "successors": successors}}},
            },
        ],
        "observations": {"x": {"type": "gaussian", "columns": ["x"]}},
    }


def _count_numbers(obj) -> int:
    if isinstance(obj, dict):
        return sum(_count_numbers(v) for v in obj.values())
    if isinstance(obj, list):
        return sum(_count_numbers(v) for v in obj)
    return int(isinstance(obj, float))


def test_many_bottom_states_load_and_save_linearly(tmp_path):
    """3,000 bottom states: the saved spec holds O(N) numbers (the allowed moves), not
    N^2, and the model comes back with the same tables (before: minutes to save)."""
    n = 3000
    with _within(60):
        model = from_spec(_chain_spec(n))
        spec = model.to_spec()
        assert _count_numbers(spec["levels"][1]) < 10 * n
        model.save(tmp_path / "big.npz")
        back = dbn.load_model(tmp_path / "big.npz")
    for a, b in zip(model.structure.levels, back.structure.levels, strict=True):
        for key in ("initial", "restart", "trans", "end", "zero_trans", "zero_end"):
            np.testing.assert_array_equal(getattr(a, key), getattr(b, key))


def test_level_over_the_size_limit_is_refused_before_it_is_built():
    spec = _chain_spec(3)
    spec["levels"][0]["states"] = [f"t{i}" for i in range(2)]
    spec["levels"][1]["states"] = [f"s{i}" for i in range(8000)]
    with _within(5):
        _hhmm_refused(spec, "levels[1].states", "transition tables would have")


def _reference_grammar(children, starts, exits, successors, self_loops, dur):
    """The grammar automaton row by row (the loop the parser had before it was
    vectorised): stay 1 - 1/duration, the rest shared between successors and end."""
    n = len(children)
    allowed = np.zeros((n, n), dtype=bool)
    for c, nxt in successors.items():
        for j in nxt:
            allowed[children.index(c), children.index(j)] = True
    np.fill_diagonal(allowed, allowed.diagonal() | self_loops)
    full = np.zeros((n, n + 1))
    for i in range(n):
        others = allowed[i].copy()
        stay = others[i]
        others[i] = False
        n_leave = int(others.sum()) + int(children[i] in exits)
        if n_leave == 0:
            full[i, i] = 1.0
            continue
        p_stay = 1.0 - 1.0 / dur[i] if stay else 0.0
        full[i, i] = p_stay
        full[i, :n][others] = (1.0 - p_stay) / n_leave
        if children[i] in exits:
            full[i, n] = (1.0 - p_stay) / n_leave
    end = full[:, n]
    trans = np.zeros((n, n))
    for i in range(n):
        if end[i] < 1.0:
            trans[i] = full[i, :n] / (1.0 - end[i])
        else:
            trans[i, i] = 1.0
    start = np.array([c in starts for c in children], dtype=float)
    return start / start.sum(), trans, end


@pytest.mark.parametrize("seed", range(12))
def test_grammar_tables_equal_the_row_by_row_automaton(seed):
    """Sparse and dense grammars, with and without self loops: identical numbers."""
    from models.hhmm._grammar import _grammar_tables
    from models.hhmm._reader import _Ctx

    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 12))
    children = [f"c{i}" for i in range(n)]
    density = rng.choice([0.1, 0.5, 1.0])
    successors = {c: [d for d in children if rng.random() < density and d != c] for c in children}
    exits = [c for c in children if rng.random() < 0.4] or [children[-1]]
    starts = [c for c in children if rng.random() < 0.5] or [children[0]]
    dur = {c: float(rng.choice([1.0, 2.5, 10.0, 2.0**64])) for c in children}
    grammar = {
        "starts": starts,
        "exits": exits,
        "successors": successors,
        "self_loops": True,
        "duration": dur,
    }
    start, trans, end, zs, zt, ze = _grammar_tables(_Ctx(None), grammar, children, "g", True)
    ref = _reference_grammar(children, starts, exits, successors, True, [dur[c] for c in children])
    for got, want in zip((start, trans, end), ref, strict=True):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(zt, trans == 0)
