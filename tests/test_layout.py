"""models/hhmm/layout.py: the rows the layout names hold what the spec gave.

The reference is the parsed spec's parameter arrays and the parents' values decoded
from the row index with numpy (row-major over the parents), not the layout's own
arithmetic."""

import numpy as np
import pytest
from test_hhmm import random_spec

from models.hhmm.layout import Row, f_layout, q_layout
from models.hhmm.model import from_spec


@pytest.mark.parametrize(
    "depth, top",
    [(2, {}), (2, {"finish": True}), (2, {"restart_after_child": True}), (3, {"finish": True})],
)
def test_rows_hold_the_spec_parameters(depth, top):
    m = from_spec(random_spec(depth, np.random.default_rng(7), **top))
    s = m.structure
    for l, lv in enumerate(s.levels):
        qa = q_layout(s, l)
        table = np.asarray(m.dbn.cpds[lv.name].table)
        assert qa.parents == m.dbn.family_parents(lv.name, 1)
        for r, (kind, k, i) in enumerate(qa.rows()):
            values = dict(zip(qa.parents, np.unravel_index(r, qa.cards), strict=True))
            assert values[lv.name] == i
            assert k == (values[s.levels[l - 1].name] if l > 0 else 0)
            below = values.get(f"F_{s.levels[l + 1].name}", 1) if l < depth - 1 else 1
            assert (kind is Row.COPY) == (below == 0)
            if kind is Row.COPY:
                np.testing.assert_array_equal(table[r], np.eye(lv.card)[i])
        for k in range(lv.n_parents):
            for i in lv.children[k]:
                row = table[qa.transition_row(k, int(i))]
                want = lv.restart[k] if qa.restart_after_child else lv.trans[k, i]
                np.testing.assert_allclose(row, want, atol=1e-12)
            r = qa.restart_row(k)
            assert (r is None) == (l == 0 and not (s.top_finish or lv.restart_after_child))
            if r is not None:
                np.testing.assert_allclose(table[r], lv.restart[k], atol=1e-12)
            init = np.asarray(m.dbn.initial_cpds[lv.name].table)[qa.initial_row(k)]
            np.testing.assert_allclose(init, lv.initial[k], atol=1e-12)
        if lv.end is None:
            continue
        fa = f_layout(s, l)
        ftable = np.asarray(m.dbn.cpds[fa.node].table)
        assert fa.parents == m.dbn.family_parents(fa.node, 1)
        kinds = [kind for kind, _, _ in fa.rows()]
        for r, kind in enumerate(kinds):
            if kind is not Row.END:
                np.testing.assert_array_equal(ftable[r], [1.0, 0.0])
        for k in range(lv.n_parents):
            for i in lv.children[k]:
                r = fa.end_row(k, int(i))
                assert kinds[r] is Row.END
                np.testing.assert_allclose(ftable[r], [1 - lv.end[k, i], lv.end[k, i]])
