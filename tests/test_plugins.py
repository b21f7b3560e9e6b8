"""How the engine is extended without being edited: plugin kinds found through the
``dbn.kinds`` entry-point group, CPD types found through the CPD registry by every spec
reader (the hhmm plugin's included), and the rule that ``dbn/`` knows no plugin.

References are independent of the code under test: the import rule reads the syntax
tree of ``dbn/``; a Poisson CPD written here is checked against counts computed with
numpy from the sampled sequences; the wheel test installs a real wheel in a fresh
virtual environment (opt-in: HHMM_RUN_SLOW=1).
"""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
import textwrap
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest
from scipy.special import gammaln

import dbn
import dbn.spec
from dbn.cpds import base as cpd_base
from dbn.errors import ParameterError, SpecError
from models.hhmm.model import HHMM, from_spec

ROOT = Path(__file__).resolve().parents[1]
ENGINE = ROOT / "dbn"


# ---------------------------------------------------------------------- entry points
def test_the_distribution_names_the_hhmm_kind_in_its_entry_points():
    found = {ep.name: ep.value for ep in metadata.entry_points(group="dbn.kinds")}
    assert found.get("hhmm") == "models.hhmm.model:from_spec", (
        f"dbn.kinds entry points {found}: re-run `pip install -e .` to register them"
    )


def test_dbn_load_finds_the_hhmm_kind_through_its_entry_point_alone(tmp_path):
    code = (
        "import sys, dbn\n"
        f"m = dbn.load({str(ROOT / 'specs' / 'hhmm_bnt_reference.yaml')!r})\n"
        "assert type(m).__name__ == 'HHMM' and type(m).__module__ == 'models.hhmm.model'\n"
        "assert dbn.spec._KINDS['hhmm'].__module__ == 'models.hhmm.model'\n"
    )
    # from outside the checkout, so that only the installed metadata can find models
    subprocess.run([sys.executable, "-c", code], check=True, cwd=tmp_path)


@pytest.fixture
def entry_points(monkeypatch):
    """Replace the group's entry points with ``{kind: "module:attribute"}``; kinds the
    test registers are removed afterwards."""
    kinds = dict(dbn.spec._KINDS)
    monkeypatch.setattr(dbn.spec, "_ENTRY_POINTS", None)

    def install(values: dict[str, str]) -> None:
        eps = {k: metadata.EntryPoint(k, v, "dbn.kinds") for k, v in values.items()}
        monkeypatch.setattr(dbn.spec, "_ENTRY_POINTS", eps)

    yield install
    dbn.spec._KINDS.clear()
    dbn.spec._KINDS.update(kinds)


def _toy_plugin(tmp_path, monkeypatch, name: str) -> None:
    """A module ``name`` whose from_spec returns the spec and counts its imports."""
    (tmp_path / f"{name}.py").write_text(
        textwrap.dedent(
            """
            import builtins
            builtins.toy_plugin_imports = getattr(builtins, "toy_plugin_imports", 0) + 1

            def from_spec(spec, source=None):
                return ("toy model", spec["size"], source)
            """
        )
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, name, raising=False)


def test_a_plugin_kind_is_loaded_when_first_read_and_then_registered(
    tmp_path, monkeypatch, entry_points
):
    import builtins

    monkeypatch.setattr(builtins, "toy_plugin_imports", 0, raising=False)
    _toy_plugin(tmp_path, monkeypatch, "toy_plugin_a")
    entry_points({"toy": "toy_plugin_a:from_spec"})
    assert "toy" in dbn.spec.known_kinds() and builtins.toy_plugin_imports == 0  # lazily
    assert dbn.load({"kind": "toy", "size": 3}) == ("toy model", 3, None)
    assert builtins.toy_plugin_imports == 1
    entry_points({})  # registered now: the entry points are not asked again
    assert dbn.load({"kind": "toy", "size": 4}) == ("toy model", 4, None)
    assert builtins.toy_plugin_imports == 1


def test_the_entry_points_are_read_once(monkeypatch, entry_points):
    calls = []
    real = metadata.entry_points

    def counting(**kwargs):
        calls.append(kwargs)
        return real(**kwargs)

    monkeypatch.setattr(dbn.spec.metadata, "entry_points", counting)
    for _ in range(3):
        with pytest.raises(SpecError, match="unknown kind 'nope'"):
            dbn.load({"kind": "nope"})
    assert calls == [{"group": "dbn.kinds"}]


def test_a_registered_kind_takes_precedence_over_an_entry_point(entry_points):
    entry_points({"toy": "no_such_plugin_module:from_spec"})
    dbn.register_kind("toy", lambda spec, source: "registered")
    assert dbn.load({"kind": "toy"}) == "registered"


@pytest.mark.parametrize(
    "value, match",
    [
        (
            "no_such_plugin_module:from_spec",
            r"kind: the plugin for kind 'broken' \(dbn\.kinds entry point "
            r"'broken = no_such_plugin_module:from_spec'\) failed to load: "
            r"ModuleNotFoundError: No module named 'no_such_plugin_module'",
        ),
        ("math:no_such_function", r"'broken = math:no_such_function'\) failed to load: "),
        ("math:pi", r"'broken = math:pi'\) is a float, not a callable from_spec"),
    ],
)
def test_a_broken_plugin_is_a_spec_error_naming_the_plugin_and_the_kind(
    tmp_path, entry_points, value, match
):
    entry_points({"broken": value})
    spec = tmp_path / "broken.yaml"
    spec.write_text("kind: broken\n")
    with pytest.raises(SpecError, match=match) as info:
        dbn.load(spec)
    assert str(spec) in str(info.value)
    assert "broken" not in dbn.spec._KINDS  # a later fix of the plugin is picked up


def test_a_plugin_that_raises_on_import_names_its_exception(tmp_path, monkeypatch, entry_points):
    (tmp_path / "toy_plugin_raises.py").write_text("raise RuntimeError('half installed')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    entry_points({"toy": "toy_plugin_raises:from_spec"})
    with pytest.raises(SpecError, match="failed to load: RuntimeError: half installed"):
        dbn.load({"kind": "toy"})


def test_an_unknown_kind_lists_the_plugin_kinds():
    with pytest.raises(SpecError, match=r"unknown kind 'nope' \(known: \[.*'hhmm'"):
        dbn.load({"kind": "nope"})


# ---------------------------------------------------------------------- import rule
def _docstrings(tree: ast.AST) -> set[int]:
    """ids of the docstring nodes of a module, its classes and functions."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                if isinstance(body[0].value.value, str):
                    out.add(id(body[0].value))
    return out


#: string constants of dbn/ allowed to contain a kind's name: the format name model
#: files were written under before the engine named the format after itself
LEGACY_NAMES = {"hhmm-dbn-model"}


def engine_violations(source: str, where: str, kinds: set[str]) -> list[str]:
    """What in ``source`` (a module of dbn/) imports ``models`` or names a plugin kind:
    imports in any form (``import models.x``, ``from models import``, ``__import__`` /
    ``importlib.import_module`` of a constant), identifiers, and string constants of
    code (docstrings and comments are prose, not code)."""
    tree = ast.parse(source, where)
    docs = _docstrings(tree)
    bad = []

    def names_kind(text: str) -> bool:
        return any(k in text.lower() for k in kinds)

    for node in ast.walk(tree):
        line = f"{where}:{getattr(node, 'lineno', '?')}"
        if isinstance(node, ast.Import):
            bad += [
                f"{line}: import {a.name}" for a in node.names if a.name.split(".")[0] == "models"
            ]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            if node.module.split(".")[0] == "models":
                bad.append(f"{line}: from {node.module} import ...")
        elif isinstance(node, ast.Call):
            func = node.func
            called = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            if called in ("import_module", "__import__") and node.args:
                arg = node.args[0]
                if isinstance(arg, ast.Constant) and str(arg.value).split(".")[0] == "models":
                    bad.append(f"{line}: {called}({arg.value!r})")
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            if id(node) not in docs and node.value not in LEGACY_NAMES and names_kind(node.value):
                bad.append(f"{line}: string {node.value!r}")
        identifier = (
            node.id
            if isinstance(node, ast.Name)
            else node.attr
            if isinstance(node, ast.Attribute)
            else node.name
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))
            else node.arg
            if isinstance(node, ast.arg)
            else None
        )
        if identifier and names_kind(identifier):
            bad.append(f"{line}: name {identifier}")
    return bad


def _plugin_kinds() -> set[str]:
    return {"hhmm"} | {ep.name.lower() for ep in metadata.entry_points(group="dbn.kinds")}


def test_the_import_rule_check_finds_what_it_looks_for():
    source = textwrap.dedent(
        '''
        """Docstrings may say hhmm."""
        import importlib
        import models.hhmm
        from models import HHMM
        mod = importlib.import_module("models.cli")
        KIND = "hhmm"
        def to_hhmm(x):
            # comments may say hhmm too
            return f"an {x} hhmm"
        FORMATS = ("hhmm-dbn-model",)
        '''
    )
    found = engine_violations(source, "example.py", {"hhmm"})
    assert sorted(f.split(": ", 1)[1] for f in found) == sorted(
        [
            "import models.hhmm",
            "from models import ...",
            "import_module('models.cli')",
            "string 'hhmm'",
            "name to_hhmm",
            "string ' hhmm'",
        ]
    ), found


def test_the_engine_imports_nothing_from_models_and_names_no_plugin_kind():
    files = sorted(ENGINE.rglob("*.py"))
    assert len(files) > 20  # the whole engine, sub-packages included
    kinds = _plugin_kinds()
    bad = [
        v
        for path in files
        for v in engine_violations(
            path.read_text(encoding="utf-8"), str(path.relative_to(ROOT)), kinds
        )
    ]
    assert not bad, "\n".join(bad)


def test_the_engine_runs_without_models_importable(tmp_path):
    """At run time too: with a ``models`` package that fails on import first on the
    path, the engine loads, builds and saves its own kinds."""
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "__init__.py").write_text("raise ImportError('not for the engine')\n")
    code = textwrap.dedent(
        f"""
        import sys
        sys.path.insert(0, {str(tmp_path)!r})
        import dbn, dbn.cpds, dbn.hmm, dbn.readwrite
        m = dbn.load({{"kind": "bayesian_network", "nodes": {{"A": {{"states": ["x", "y"],
            "cpd": {{"table": [0.5, 0.5]}}}}}}}})
        m.save({str(tmp_path / "bn.npz")!r})
        dbn.load_model({str(tmp_path / "bn.npz")!r})
        assert not [k for k in sys.modules if k.split(".")[0] == "models"]
        """
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=tmp_path)


# ---------------------------------------------------------------------- CPD types
class PoissonCPD(dbn.CPD):
    """p(x | parents = p) = Poisson(x; rate[p]) for a count x (a 1-D continuous node:
    NaN is missing).  ``floor``, a node option, bounds the learned rates from below."""

    type_name = "test_poisson"
    discrete = False
    node_options = ("floor",)

    def __init__(self, child, rate, parents=(), parent_cards=(), floor=1e-3, frozen=False):
        super().__init__(child, parents, parent_cards, frozen)
        self.rate = np.asarray(rate, dtype=float).reshape(self.n_parent_configs)
        if not np.all(self.rate > 0):
            raise ParameterError(f"rates of '{child}' must be > 0, got {self.rate.tolist()}")
        self.floor = float(floor)
        self.dim = 1

    @classmethod
    def check_options(cls, options, child):
        out = dict(options)
        floor = out.get("floor", 1e-3)
        if isinstance(floor, bool) or not isinstance(floor, (int, float)) or not floor > 0:
            raise ParameterError(f"expected a number > 0, got {floor!r}", key="floor")
        return out

    @staticmethod
    def _counts(values) -> np.ndarray:
        x = np.asarray(values, dtype=float)
        return x.reshape(len(x), -1)[:, 0]  # (N,)

    def log_likelihood(self, values):
        x = self._counts(values)
        seen = ~np.isnan(x)
        xs = np.where(seen, x, 0.0)[:, None]
        ll = xs * np.log(self.rate)[None] - self.rate[None] - gammaln(xs + 1)
        return np.where(seen[:, None], ll, 0.0)  # (N, P)

    def sample(self, parent_config, rng):
        return rng.poisson(self.rate[np.asarray(parent_config)]).astype(float)[:, None]

    def init_stats(self):
        return {"w": np.zeros(self.n_parent_configs), "x": np.zeros(self.n_parent_configs)}

    def accumulate(self, stats, family_marginal, values=None, weight=None):
        if values is None:
            return dict(stats)
        x = self._counts(values)
        q = np.asarray(family_marginal, dtype=float).reshape(len(x), -1)
        if weight is not None:
            q = q * np.broadcast_to(np.asarray(weight, dtype=float), (len(x),))[:, None]
        seen = ~np.isnan(x)
        q, x = q[seen], x[seen]
        return {"w": stats["w"] + q.sum(axis=0), "x": stats["x"] + x @ q}

    def maximize(self, stats, prior=None):
        if self.frozen:
            return self
        w = np.asarray(stats["w"])
        rate = np.where(w > 1e-10, stats["x"] / np.maximum(w, 1e-300), self.rate)
        rate = np.maximum(rate, self.floor)
        return PoissonCPD(self.child, rate, self.parents, self.parent_cards, self.floor)

    def to_dict(self):
        out = {"rate": self.rate.tolist()}
        if self.frozen:
            out["frozen"] = True
        return out

    @classmethod
    def from_dict(cls, data, child, parents=(), parent_cards=(), **node):
        frozen = bool(data.get("frozen", node.get("frozen", False)))
        floor = node.get("floor", 1e-3)
        return cls(child, data["rate"], parents, parent_cards, floor=floor, frozen=frozen)

    @classmethod
    def initialize(cls, child, parents, parent_cards, rng, values=None, **node):
        P = int(np.prod(parent_cards, dtype=np.int64)) if len(parent_cards) else 1
        x = None if values is None else cls._counts(values)
        level = 1.0 if x is None or not np.isfinite(x).any() else float(np.nanmean(x)) + 0.5
        rate = level * rng.uniform(0.5, 1.5, P)
        return cls(child, rate, parents, parent_cards, floor=node.get("floor", 1e-3))


@pytest.fixture
def poisson_type():
    """``test_poisson`` in the registry for one test."""
    dbn.register_cpd(PoissonCPD)
    yield PoissonCPD
    cpd_base._REGISTRY.pop(PoissonCPD.type_name, None)


RATES = {"lo": 1.0, "mid": 8.0, "hi": 25.0}


def _counts_spec(with_cpd: bool, floor=0.5) -> dict:
    """A 2-level HHMM (calm, busy over lo, mid, hi) with a Poisson count per frame."""
    count: dict = {"type": "test_poisson", "column": "count", "depends_on": ["activity"]}
    if floor is not None:
        count["floor"] = floor
    if with_cpd:
        count["cpd"] = {"rate": list(RATES.values())}
    return {
        "kind": "hhmm",
        "levels": [
            {
                "name": "mood",
                "states": ["calm", "busy"],
                "start": [0.5, 0.5],
                "transitions": [[0.5, 0.5], [0.5, 0.5]],
            },
            {
                "name": "activity",
                "states": list(RATES),
                "models": {
                    "calm": {
                        "children": ["lo", "mid"],
                        "start": [0.7, 0.3],
                        "transitions": [[0.9, 0.1], [0.2, 0.8]],
                        "end": [0.05, 0.1],
                    },
                    "busy": {
                        "children": ["mid", "hi"],
                        "start": [0.3, 0.7],
                        "transitions": [[0.8, 0.2], [0.1, 0.9]],
                        "end": [0.1, 0.05],
                    },
                },
            },
        ],
        "observations": {"count": count},
    }


def test_a_cpd_type_registered_in_the_engine_is_an_hhmm_observation_type(tmp_path, poisson_type):
    truth = dbn.load(_counts_spec(with_cpd=True))
    assert isinstance(truth, HHMM)
    assert isinstance(truth.dbn.cpds["count"], PoissonCPD)  # built by the registry's class
    samples = truth.sample(12, 120, seed=3)
    states = truth.states("activity")
    moods = truth.states("mood")
    train = [
        {
            "mood": [moods[i] for i in s["mood"]],
            "activity": [states[i] for i in s["activity"]],
            "count": s["count"][:, 0],
        }
        for s in samples[:8]
    ]
    # fully labelled: the learned rate of each activity is its mean count, computed here
    model = from_spec(_counts_spec(with_cpd=False))
    model.fit(train, max_iter=5, seed=0)
    counts = np.concatenate([s["count"][:, 0] for s in samples[:8]])
    labels = np.concatenate([s["activity"] for s in samples[:8]])
    expected = [counts[labels == k].mean() for k in range(len(states))]
    learned = model.dbn.cpds["count"]
    assert isinstance(learned, PoissonCPD)
    np.testing.assert_allclose(learned.rate, expected, rtol=1e-9)
    np.testing.assert_allclose(learned.rate, list(RATES.values()), rtol=0.2)

    # inference on held-out sequences with every label hidden
    test = [{"count": s["count"][:, 0]} for s in samples[8:]]
    predicted = model.predict(test)
    right = [
        np.mean(p["activity"] == s["activity"]) for p, s in zip(predicted, samples[8:], strict=True)
    ]
    assert np.mean(right) > 0.9, right

    # the type and its option survive a model file
    model.save(tmp_path / "counts.npz")
    back = dbn.load_model(tmp_path / "counts.npz")
    np.testing.assert_array_equal(back.dbn.cpds["count"].rate, learned.rate)
    assert back.dbn.cpds["count"].floor == 0.5
    ll = model.log_probability(test)
    np.testing.assert_allclose(back.log_probability(test), ll)


@pytest.mark.filterwarnings("ignore::dbn.em.EMDecreaseWarning")
def test_a_registered_type_node_option_reaches_the_cpd(poisson_type):
    """``floor`` is the Poisson type's own option: the plugin passes it to the CPD,
    whose M-step holds the rates above it (a constrained M-step: EM may decrease)."""
    spec = _counts_spec(with_cpd=True, floor=30.0)
    model = dbn.load(spec)
    seqs = [{"count": s["count"][:, 0]} for s in model.sample(3, 60, seed=1)]
    model.fit(seqs, max_iter=2, seed=0)
    assert np.all(model.dbn.cpds["count"].rate >= 30.0)


def test_a_registered_type_options_are_checked_with_the_yaml_path(poisson_type):
    with pytest.raises(SpecError, match=r"observations\.count\.floor: expected a number > 0"):
        from_spec(_counts_spec(with_cpd=True, floor=-1))
    spec = _counts_spec(with_cpd=True)
    spec["observations"]["count"]["covariance"] = "diag"  # a Gaussian's option
    with pytest.raises(SpecError, match=r"observations\.count\.covariance: unknown key"):
        from_spec(spec)
    spec = _counts_spec(with_cpd=True)
    spec["observations"]["count"]["cpd"] = {"rate": [1.0, -2.0, 3.0]}
    with pytest.raises(SpecError, match=r"observations\.count\.cpd: rates of 'count' must be > 0"):
        from_spec(spec)


def test_an_unregistered_observation_type_lists_the_registry():
    spec = _counts_spec(with_cpd=True)
    with pytest.raises(SpecError, match=r"observations\.count\.type: expected one of \[.*'gmm'"):
        from_spec(spec)  # test_poisson is not registered outside the fixture
    spec["observations"]["count"] = {"type": "gaussian", "column": "count", "floor": 1}
    with pytest.raises(SpecError, match=r"observations\.count\.floor: unknown key"):
        from_spec(spec)


# ---------------------------------------------------------------------- a wheel install
def test_packaged_specs_are_found_in_a_namespace_package(tmp_path, monkeypatch):
    """A wheel installs specs/ as models/specs without an __init__.py: importlib.resources
    gives a MultiplexedPath for it, whose str is no path (Recognizer() failed so in a
    wheel install).  The same layout, built here: a package with a data-only folder."""
    from models import resources

    (tmp_path / "pkg_with_specs" / "specs").mkdir(parents=True)
    (tmp_path / "pkg_with_specs" / "__init__.py").write_text("")
    spec = tmp_path / "pkg_with_specs" / "specs" / "mine.yaml"
    spec.write_text("kind: hhmm\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    found = resources._packaged("mine", package="pkg_with_specs.specs")
    assert found is not None and found.samefile(spec)
    assert resources._packaged("absent", package="pkg_with_specs.specs") is None
    assert resources._packaged("mine", package="no_such_package_here.specs") is None


def test_builtin_specs_in_a_checkout():
    from models import resources

    assert resources.builtin_spec("activity.yaml").samefile(ROOT / "specs" / "activity.yaml")
    assert all(f.is_dir() for f in resources.spec_folders()), resources.spec_folders()
    with pytest.raises(FileNotFoundError, match="built-in spec 'nope' not found .*specs"):
        resources.builtin_spec("nope")


@pytest.mark.skipif(
    not os.environ.get("HHMM_RUN_SLOW"),
    reason="builds a wheel and installs it with its dependencies in a new venv; HHMM_RUN_SLOW=1",
)
def test_a_wheel_install_finds_its_specs_and_its_plugin(tmp_path):
    wheels = tmp_path / "wheels"
    run = lambda *cmd, **kw: subprocess.run(cmd, check=True, **kw)  # noqa: E731
    # built from a copy: setuptools leaves build/ in the source tree, and a stale build/
    # could put files in the wheel that the checkout no longer has
    source = tmp_path / "source"
    junk = shutil.ignore_patterns(".*", "build", "dist", "*.egg-info", "__pycache__", "tests")
    shutil.copytree(ROOT, source, ignore=junk)
    run(sys.executable, "-m", "pip", "wheel", str(source), "-w", str(wheels), "--no-deps", "-q")
    run(sys.executable, "-m", "venv", str(tmp_path / "venv"))
    bin_ = tmp_path / "venv" / "bin"
    (wheel,) = wheels.glob("*.whl")
    run(str(bin_ / "python"), "-m", "pip", "install", "-q", f"{wheel}[plot]")  # draw: matplotlib
    away = tmp_path / "elsewhere"  # no checkout on the path: only the wheel's files
    away.mkdir()
    (away / "own.yaml").write_text((ROOT / "specs" / "hhmm_bnt_reference.yaml").read_text())
    code = textwrap.dedent(
        """
        import sys, dbn
        m = dbn.load("own.yaml")              # the plugin through its entry point
        assert type(m).__name__ == "HHMM", type(m)
        from models.activity import Recognizer
        from models import resources
        r = Recognizer()                      # the built-in spec from the wheel
        assert "site-packages" in str(resources.builtin_spec()), resources.builtin_spec()
        import models
        assert "site-packages" in models.__file__, models.__file__
        """
    )
    run(str(bin_ / "python"), "-c", code, cwd=away)
    run(str(bin_ / "hhmm"), "draw", "-o", str(away / "x.png"), cwd=away)
    assert (away / "x.png").stat().st_size > 1000
