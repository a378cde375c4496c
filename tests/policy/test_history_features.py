"""The `history` and `spread` features: what visiting a node next would do to its H(v), and H(v)
itself (features.py)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from patrol_sim.metrics import node_entropy

from patrol_policy.features import VisitMemory


def test_worked_example():
    mem = VisitMemory(2)
    mem.update([10, 0])           # node 0: interval 10 (bin 1)
    mem.update([35, 0])           # node 0: interval 25 (bin 2); H = ln 2
    g = mem.gains(np.array([15, 7]))
    # node 0 + 15 (bin 1): bins {1: 2, 2: 1}, H' = ln 3 - (2 ln 2) / 3
    assert g[0] == pytest.approx(3 * (math.log(3) - 2 * math.log(2) / 3 - math.log(2)))
    assert g[1] == 0.0            # node 1 has no interval yet; one interval has H = 0
    assert mem.gains(np.array([30, 7]))[0] == pytest.approx(3 * (math.log(3) - math.log(2)))
    assert mem.entropy() == pytest.approx([math.log(2), 0.0])


def test_update_is_idempotent_and_merges_unseen_visits():
    mem = VisitMemory(1)
    mem.update([5])
    mem.update([5])               # the same observation again: nothing new
    assert mem.n[0] == 1
    mem.update([40])              # visits at 20 and 40 seen only as one interval of 35
    assert mem.n[0] == 2 and mem.counts[0, 0] == 1 and mem.counts[0, 3] == 1
    mem.update([30])              # an older observation never adds an interval
    assert mem.n[0] == 2


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 2), st.integers(1, 1500)), max_size=40),
       st.lists(st.integers(1, 2000), min_size=3, max_size=3))
def test_gains_are_the_change_of_h_as_the_metrics_module_computes_it(visits, probe):
    mem = VisitMemory(3)
    last = np.zeros(3, dtype=np.int64)
    intervals = [[], [], []]
    for v, d in visits:
        last[v] += d
        intervals[v].append(d)
        mem.update(last)
    g = mem.gains(np.array(probe))
    for v in range(3):
        expected = (len(intervals[v]) + 1) * (node_entropy(intervals[v] + [probe[v]])
                                              - node_entropy(intervals[v]))
        assert g[v] == pytest.approx(expected, abs=1e-9)
        assert mem.entropy()[v] == pytest.approx(node_entropy(intervals[v]), abs=1e-9)


def test_spread_feature_is_the_robots_view_of_each_nodes_entropy(grid):
    """Column 8 of `spread` is H(v) / HISTORY_SCALE of the robot's own memory; the first eight
    columns are the `history` set's."""
    from patrol_policy.features import HISTORY_SCALE, decision_inputs, map_context

    ctx = map_context(grid, 3)
    mem = VisitMemory(grid.num_patrol)
    last = np.zeros(grid.num_patrol, dtype=np.int64)
    for t, v in [(9, 0), (18, 0), (45, 0), (9, 1), (27, 1), (36, 1), (54, 1)]:
        last[v] = t
        mem.update(last)
    idleness = 60 - last
    decision = (idleness, [0, 5, 10], [-1, -1, -1], [0, 0, 0], 0, [], mem)
    spread = decision_inputs(ctx, "spread", 3, [decision]).x[0]
    history = decision_inputs(ctx, "history", 3, [decision]).x[0]
    np.testing.assert_array_equal(spread[:, :8], history)
    # node 0: intervals 9, 9, 27 -> bins {0: 2, 2: 1}; node 1: 9, 18, 9, 18 -> bins {0: 2, 1: 2}
    h0 = -(2 / 3) * math.log(2 / 3) - (1 / 3) * math.log(1 / 3)
    assert spread[0, 8] == pytest.approx(h0 / HISTORY_SCALE)
    assert spread[1, 8] == pytest.approx(math.log(2) / HISTORY_SCALE)
    assert np.all(spread[2:, 8] == 0.0)
