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


def _decision_at_60(grid, visits, t=60):
    """Robot 0 of 3 (at node 0) deciding at t (60) after the (t, node) visits, its memory
    updated after each of them."""
    mem = VisitMemory(grid.num_patrol)
    last = np.zeros(grid.num_patrol, dtype=np.int64)
    for when, v in visits:
        last[v] = when
        mem.update(last)
    return (t - last, [0, 5, 10], [-1, -1, -1], [0, 0, 0], 0, [], mem)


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
    the soonest one (docs/learned.md; worked by hand for node 1, whose bins hold 1, 2, 3 and 4
    intervals, so each of the four arrivals gives another gain); the first eight columns are
    `history`'s."""
    from patrol_policy.features import decision_inputs, map_context

    ctx = map_context(grid, 3)
    # node 1: intervals 15 | 25 25 | 35 35 35 | 45 45 45 45 (bins 1, 2, 3, 4), the last at 350
    intervals = [15, 25, 25, 35, 35, 35, 45, 45, 45, 45]
    visits = [(int(t), 1) for t in np.cumsum(intervals)]
    decision = _decision_at_60(grid, visits, t=356)
    look = decision_inputs(ctx, "lookahead", 3, [decision]).x[0]
    history = decision_inputs(ctx, "history", 3, [decision]).x[0]
    np.testing.assert_array_equal(look[:, :8], history)

    def entropy(counts):
        n = sum(counts)
        return -sum(c / n * math.log(c / n) for c in counts if c)

    base = [0, 1, 2, 3, 4, 0, 0]  # intervals per bin 0..6
    assert int(grid.distances[0][1]) == 9
    arrival = 6 + 9  # idleness 356 - 350, then the robot's travel from 0: bin 1
    for k, offset in enumerate((0, 10, 20, 30)):
        counts = list(base)
        counts[(arrival + offset) // 10] += 1
        expected = 11 * (entropy(counts) - entropy(base)) / 4  # (n + 1)(H' - H) / 4
        assert look[1, 7 + k] == pytest.approx(expected, rel=1e-5), offset
    assert len({round(float(v), 6) for v in look[1, 7:11]}) == 4
    # a node never visited has n = 0: one interval is no entropy yet, whatever its bin
    assert np.all(look[2:, 8:] == 0.0)


def test_visits_feature_is_how_far_each_node_lags_behind_the_mean(grid):
    """Column 8 of `visits` is (mean n − n(v)) / 2, clipped to ±3 (docs/learned.md); the first
    eight columns are `history`'s."""
    from patrol_policy.features import decision_inputs, map_context

    ctx = map_context(grid, 3)
    # node 0: 3 intervals, node 1: 4, the other 23 nodes none: mean n = 7 / 25
    decision = _decision_at_60(grid, [(9, 0), (18, 0), (45, 0), (9, 1), (27, 1), (36, 1), (54, 1)])
    visits = decision_inputs(ctx, "visits", 3, [decision]).x[0]
    history = decision_inputs(ctx, "history", 3, [decision]).x[0]
    np.testing.assert_array_equal(visits[:, :8], history)
    mean = 7 / 25
    assert visits[0, 8] == pytest.approx((mean - 3) / 2)
    assert visits[1, 8] == pytest.approx((mean - 4) / 2)
    assert np.all(visits[2:, 8] == pytest.approx(mean / 2))
    # a node far behind is capped: 59 intervals at node 1, mean 59 / 25
    decision = _decision_at_60(grid, [(t, 1) for t in range(1, 60)])
    visits = decision_inputs(ctx, "visits", 3, [decision]).x[0]
    assert visits[1, 8] == pytest.approx(-3.0)
    assert visits[0, 8] == pytest.approx((59 / 25) / 2)
    # and from above: 59 intervals at each of nodes 1, 2, 3, mean 177 / 25 = 7.08, so a node
    # never visited is 3.54 behind, capped at 3; node 1 is 51.92 ahead, capped at -3
    decision = _decision_at_60(grid, [(t, v) for t in range(1, 60) for v in (1, 2, 3)], t=60)
    visits = decision_inputs(ctx, "visits", 3, [decision]).x[0]
    assert visits[0, 8] == pytest.approx(3.0) and visits[1, 8] == pytest.approx(-3.0)


def test_the_eta_column_is_capped_at_three_intervals():
    """Column 6 of `extended` is the soonest arrival of another robot in ideal revisit
    intervals, capped at 3 (docs/learned.md), and 3 everywhere for a robot alone. A ring of 16
    nodes, every edge 5 steps: lap 80, with 8 robots R = 10; robot 0 at 0, the other seven still
    deciding at 0 too, so the arrival at node m is min(m, 16 - m) · 5 / 10."""
    from patrol_sim.maps import map_from_dict

    from patrol_policy.features import decision_inputs, map_context

    ring = map_from_dict({"nodes": {i: [math.cos(i * math.pi / 8), math.sin(i * math.pi / 8)]
                                    for i in range(16)},
                          "edges": [[i, (i + 1) % 16, 5] for i in range(16)]})
    ctx = map_context(ring, 8)
    assert ctx.time_scale == pytest.approx(10.0)
    decision = (np.zeros(16), [0] * 8, [-1] * 8, [0] * 8, 0, [], VisitMemory(16))
    eta = decision_inputs(ctx, "extended", 8, [decision]).x[0][:, 6]
    expected = [min(min(m, 16 - m) * 0.5, 3.0) for m in range(16)]
    np.testing.assert_allclose(eta, expected, rtol=1e-6)
    assert eta[8] == pytest.approx(3.0) and eta[4] == pytest.approx(2.0)  # capped, not capped
    alone = decision_inputs(map_context(ring, 1), "extended", 1,
                            [(np.zeros(16), [0], [-1], [0], 0, [], VisitMemory(16))]).x[0][:, 6]
    assert np.all(alone == 3.0)
