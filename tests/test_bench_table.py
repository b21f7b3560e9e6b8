"""README.md's "Measured figures" quotes benchmarks/bench_dbn.py's table as the benchmark
prints it now: the same header, every row label of the script (in its order) with its
target.  The script is read, not run (its labels are literals: ``ROWS``, ``TARGETS``)."""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BENCH = REPO / "benchmarks" / "bench_dbn.py"
HEADER = "| what | measured | target |"


def _literal(name: str):
    """The value of the module-level assignment ``name = <literal>`` in the script."""
    tree = ast.parse(BENCH.read_text())
    for node in tree.body:
        target = node.target if isinstance(node, ast.AnnAssign) else None
        if isinstance(node, ast.Assign) and len(node.targets) == 1:
            target = node.targets[0]
        if isinstance(target, ast.Name) and target.id == name and node.value is not None:
            return ast.literal_eval(node.value)
    raise AssertionError(f"{BENCH.name} has no literal {name}")


def _readme_table() -> list[list[str]]:
    """The cells of the table after the README's ``python benchmarks/bench_dbn.py``."""
    text = (REPO / "README.md").read_text()
    section = text.split("## Measured figures", 1)[1]
    after = section.split("`python benchmarks/bench_dbn.py`", 1)[1]
    lines = after.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("|"))
    rows = []
    for line in lines[start:]:
        if not line.startswith("|"):
            break
        rows.append(line)
    assert rows[0] == HEADER, rows[0]
    assert set(rows[1]) <= set("|-: "), rows[1]
    return [[c.strip() for c in r.strip().strip("|").split("|")] for r in rows[2:]]


def test_the_script_prints_the_readme_header():
    source = BENCH.read_text()
    assert f'"{HEADER}"' in source and '"|---|---|---|"' in source


def test_readme_quotes_every_row_of_the_benchmark_table():
    labels, targets = _literal("ROWS"), _literal("TARGETS")
    assert labels.keys() == targets.keys()
    rows = _readme_table()
    by_label = {label: key for key, label in labels.items()}
    shown = [r[0] for r in rows]
    unknown = [s for s in shown if s not in by_label]
    assert not unknown, f"README rows the benchmark does not print: {unknown}"
    assert shown == list(labels.values()), "README rows not the benchmark's, in its order"
    for label, measured, target in rows:
        assert target == targets[by_label[label]], label
        assert measured and any(ch.isdigit() for ch in measured), label
