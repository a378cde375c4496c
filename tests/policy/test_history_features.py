"""The `history`, `spread`, `lookahead` and `visits` features: what visiting a node next would do
to its H(v), H(v) itself, later arrivals, visits behind the mean (features.py)."""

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


def _decision_at_60(grid, visits):
    """Robot 0 of 3 (at node 0) deciding at t = 60 after the (t, node) visits, its memory
    updated after each of them."""
    mem = VisitMemory(grid.num_patrol)
    last = np.zeros(grid.num_patrol, dtype=np.int64)
    for t, v in visits:
        last[v] = t
        mem.update(last)
    return (60 - last, [0, 5, 10], [-1, -1, -1], [0, 0, 0], 0, [], mem)


def test_spread_feature_is_the_robots_view_of_each_nodes_entropy(grid):
    """Column 8 of `spread` is H(v) / HISTORY_SCALE of the robot's own memory; the first eight
    columns are the `history` set's."""
    from patrol_policy.features import HISTORY_SCALE, decision_inputs, map_context

    ctx = map_context(grid, 3)
    decision = _decision_at_60(grid, [(9, 0), (18, 0), (45, 0), (9, 1), (27, 1), (36, 1), (54, 1)])
    spread = decision_inputs(ctx, "spread", 3, [decision]).x[0]
    history = decision_inputs(ctx, "history", 3, [decision]).x[0]
    np.testing.assert_array_equal(spread[:, :8], history)
    # node 0: intervals 9, 9, 27 -> bins {0: 2, 2: 1}; node 1: 9, 18, 9, 18 -> bins {0: 2, 1: 2}
    h0 = -(2 / 3) * math.log(2 / 3) - (1 / 3) * math.log(1 / 3)
    assert spread[0, 8] == pytest.approx(h0 / HISTORY_SCALE)
    assert spread[1, 8] == pytest.approx(math.log(2) / HISTORY_SCALE)
    assert np.all(spread[2:, 8] == 0.0)


def test_lookahead_features_are_the_gains_of_later_arrivals(grid):
    """Columns 8-10 of `lookahead` are the history gain for an arrival 10, 20 and 30 steps after
    the soonest one (worked by hand for node 1); the first eight columns are `history`'s."""
    from patrol_policy.features import HISTORY_SCALE, decision_inputs, map_context

    ctx = map_context(grid, 3)
    decision = _decision_at_60(grid, [(9, 1), (27, 1), (36, 1), (54, 1)])
    look = decision_inputs(ctx, "lookahead", 3, [decision]).x[0]
    history = decision_inputs(ctx, "history", 3, [decision]).x[0]
    np.testing.assert_array_equal(look[:, :8], history)

    def entropy(counts):
        n = sum(counts)
        return -sum(c / n * math.log(c / n) for c in counts)

    # node 1: intervals 9, 18, 9, 18 -> bins {0: 2, 1: 2}, H = ln 2, n = 4
    arrival = 6 + int(grid.distances[0][1])  # idleness 60 - 54, then the robot's travel from 0
    for k, offset in enumerate((0, 10, 20, 30)):
        b = (arrival + offset) // 10
        counts = [2, 3] if b == 1 else [3, 2] if b == 0 else [2, 2, 1]
        expected = 5 * (entropy(counts) - math.log(2)) / HISTORY_SCALE
        assert look[1, 7 + k] == pytest.approx(expected), offset
    # a node never visited has n = 0: one interval is no entropy yet, whatever its bin
    assert np.all(look[2:, 8:] == 0.0)


def test_visits_feature_is_how_far_each_node_lags_behind_the_mean(grid):
    """Column 8 of `visits` is (mean n − n(v)) / VISIT_DEFICIT_SCALE, clipped at the cap; the
    first eight columns are `history`'s."""
    from patrol_policy.features import (VISIT_DEFICIT_CAP, VISIT_DEFICIT_SCALE, decision_inputs,
                                        map_context)

    ctx = map_context(grid, 3)
    # node 0: 3 intervals, node 1: 4, the other 23 nodes none: mean n = 7 / 25
    decision = _decision_at_60(grid, [(9, 0), (18, 0), (45, 0), (9, 1), (27, 1), (36, 1), (54, 1)])
    visits = decision_inputs(ctx, "visits", 3, [decision]).x[0]
    history = decision_inputs(ctx, "history", 3, [decision]).x[0]
    np.testing.assert_array_equal(visits[:, :8], history)
    mean = 7 / 25
    assert visits[0, 8] == pytest.approx((mean - 3) / VISIT_DEFICIT_SCALE)
    assert visits[1, 8] == pytest.approx((mean - 4) / VISIT_DEFICIT_SCALE)
    assert np.all(visits[2:, 8] == pytest.approx(mean / VISIT_DEFICIT_SCALE))
    # a node far behind is capped
    decision = _decision_at_60(grid, [(t, 1) for t in range(1, 60)])
    visits = decision_inputs(ctx, "visits", 3, [decision]).x[0]
    assert visits[1, 8] == pytest.approx(-VISIT_DEFICIT_CAP)
    assert visits[0, 8] == pytest.approx((59 / 25) / VISIT_DEFICIT_SCALE)
