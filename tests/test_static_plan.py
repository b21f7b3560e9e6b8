"""Static networks: all node marginals through one compiled plan per pattern of
evidence (nodes grouped by clique), equal to the per-node beliefs (the engine's
marginals against pgmpy and enumeration: tests/test_bif.py; the level-batched query
path: tests/test_static_levels.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

import dbn
from dbn.readwrite import read_bif

ALARM = Path(__file__).parent / "data" / "bif" / "alarm.bif"


def test_node_beliefs_equal_one_at_a_time_and_the_plan_is_reused():
    bn = dbn.load(read_bif(ALARM))
    sets = [{"HRBP": "HIGH", "CO": "LOW"}, {"HRBP": "LOW", "CO": "HIGH"}]
    nodes = tuple(bn.layout.table_of)
    for evidence in sets:
        factors, _, _, n = bn._prepare([evidence, {}], None)
        cal = bn.tree.calibrate(factors, n)
        together = cal.node_beliefs(nodes)
        for v, m in zip(nodes, together, strict=True):
            np.testing.assert_allclose(m, cal.belief((v,)), rtol=0, atol=1e-14, err_msg=v)
            np.testing.assert_allclose(m.sum(axis=1), 1.0, rtol=0, atol=1e-14)
    plans = len(bn.tree._belief_plans)
    factors, _, _, n = bn._prepare([{"HRBP": "NORMAL", "CO": "NORMAL"}, {}], None)
    cal = bn.tree.calibrate(factors, n)
    cal.node_beliefs(nodes)  # same pattern: no new plan
    assert len(bn.tree._belief_plans) == plans
    # the query path (tests/test_static_levels.py): one level plan per pattern too
    bn.marginals(sets)
    levels = len(bn.tree._level_plans)
    bn.marginals([{"HRBP": "NORMAL", "CO": "NORMAL"}, {}])
    assert len(bn.tree._level_plans) == levels == 1
