"""Metrics (issue 2 item 4, DESIGN.md §5) on small examples worked out by hand."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from patrol_sim.metrics import IdlenessTracker, metrics_from_intervals, node_entropy


def tracker_with(visits, num_nodes, bin_width=10):
    tr = IdlenessTracker(num_nodes, bin_width)
    for t, v in sorted(visits):
        tr.visit(v, t)
    return tr


def test_agi_and_worst_by_hand():
    # 2 nodes, T = 10; node 0 visited at 3 and 7, node 1 at 10.
    # node 0: I after reset = 1,2,0,1,2,3,0,1,2,3 -> 15; node 1: 1..9, 0 -> 45
    m = tracker_with([(3, 0), (7, 0), (10, 1)], 2).metrics(10)
    assert m.agi == pytest.approx(60 / 20, abs=1e-12)
    assert m.worst_idleness == 10          # node 1's interval of 10 at t = 10
    assert m.visits_per_node == [2, 1]
    assert m.mean_interval == pytest.approx((3 + 4 + 10) / 3)


def test_worst_idleness_final_open_idleness_beats_intervals():
    # node 0 visited every 2 steps, node 1 never: its open idleness 8 at T = 8 is the worst
    m = tracker_with([(2, 0), (4, 0), (6, 0), (8, 0)], 2).metrics(8)
    assert m.worst_idleness == 8
    # node 0: 1,0 x4 -> 4; node 1: 1..8 -> 36
    assert m.agi == pytest.approx(40 / 16)
    assert m.entropy == 0.0 and m.visits_per_node == [4, 0]


def test_worst_idleness_largest_interval_beats_open_idleness():
    # node 0: visits at 9 and 10, T = 12 -> interval 9 beats its open 2; node 1 at 11 -> open 1
    m = tracker_with([(9, 0), (10, 0), (11, 1)], 2).metrics(12)
    assert m.worst_idleness == 11  # node 1's interval 11
    m = tracker_with([(9, 0), (10, 0), (2, 1), (4, 1), (6, 1), (8, 1), (10, 1), (12, 1)], 2).metrics(12)
    assert m.worst_idleness == 9


def test_entropy_bin_width_10_by_hand():
    # intervals 3, 12, 15, 27 -> bins 0, 1, 1, 2 -> p = 1/4, 1/2, 1/4
    visits = [(3, 0), (15, 0), (30, 0), (57, 0)]
    h = -(0.25 * math.log(0.25) * 2 + 0.5 * math.log(0.5))
    assert tracker_with(visits, 1).metrics(57).entropy == pytest.approx(h, abs=1e-12)
    # width 5: bins 0, 2, 3, 5 -> four bins of 1/4 -> ln 4
    assert tracker_with(visits, 1, bin_width=5).metrics(57).entropy == pytest.approx(math.log(4))
    # width 30: everything in bin 0
    assert tracker_with(visits, 1, bin_width=30).metrics(57).entropy == 0.0
    assert node_entropy([3, 12, 15, 27]) == pytest.approx(h)
    assert node_entropy([3, 12, 15, 27], 5) == pytest.approx(math.log(4))


def test_entropy_fewer_than_two_intervals_is_zero_and_h_g_sums_nodes():
    assert node_entropy([]) == 0.0 and node_entropy([25]) == 0.0
    # node 0: intervals 5, 15 (bins 0, 1) -> ln 2; node 1: one interval -> 0; node 2: 4, 4 -> 0
    m = tracker_with([(5, 0), (20, 0), (30, 1), (4, 2), (8, 2)], 3).metrics(30)
    assert m.entropy == pytest.approx(math.log(2), abs=1e-12)


def test_two_visits_in_one_step_are_one():
    tr = IdlenessTracker(2)
    assert tr.visit(0, 4) == 4
    assert tr.visit(0, 4) == 0
    assert tr.intervals == [[4], []]
    with pytest.raises(ValueError):
        tr.visit(0, 3)


def test_metrics_from_intervals_by_hand_and_round_trip():
    # the 3-node path of test_core_engine: intervals [4], [1,2,2], [2,4] at T = 6 -> 19/18
    m = metrics_from_intervals([[4], [1, 2, 2], [2, 4]], 6)
    assert m.agi == pytest.approx(19 / 18) and m.worst_idleness == 4
    assert metrics_from_intervals([[4], [1, 2, 2], [2, 4]], 6, bin_width=2).entropy == pytest.approx(
        -(1 / 3 * math.log(1 / 3) + 2 / 3 * math.log(2 / 3)) + math.log(2))


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.lists(st.lists(st.integers(1, 30), max_size=6), min_size=1, max_size=5),
       st.integers(0, 20), st.sampled_from([1, 3, 10]))
def test_metrics_from_intervals_matches_step_by_step_sums(intervals, extra, bin_width):
    steps = max(sum(iv) for iv in intervals) + extra
    if steps == 0:
        steps = 1
    m = metrics_from_intervals(intervals, steps, bin_width)
    # step-by-step: idleness after the reset, summed over t = 1..T
    total, worst = 0, 0
    for ivs in intervals:
        visit_times = set()
        t = 0
        for d in ivs:
            t += d
            visit_times.add(t)
        idle = 0
        for t in range(1, steps + 1):
            idle += 1
            worst = max(worst, idle)
            if t in visit_times:
                idle = 0
            total += idle
    assert m.agi == pytest.approx(total / (len(intervals) * steps), abs=1e-9)
    assert m.worst_idleness == worst
    assert m.visits_per_node == [len(iv) for iv in intervals]
    # a tracker fed the same visits round-trips its own intervals
    tr = IdlenessTracker(len(intervals), bin_width)
    for v, ivs in enumerate(intervals):
        t = 0
        for d in ivs:
            t += d
            tr.visit(v, t)
    assert tr.intervals == [list(iv) for iv in intervals]
    assert tr.metrics(steps) == m


@pytest.mark.parametrize("bad", [0, -1, -10, 2.5, "10", True, None])
def test_bad_bin_width_rejected(bad):
    with pytest.raises(ValueError, match="bin width"):
        IdlenessTracker(3, bad)
    with pytest.raises(ValueError, match="bin width"):
        metrics_from_intervals([[1]], 2, bad)


@pytest.mark.parametrize("intervals, steps, word", [([], 10, "no patrol nodes"),
                                                    ([[2.5, 2.5]], 10, "positive integers"),
                                                    ([[0, 3]], 10, "positive integers"),
                                                    ([[3]], 0, "steps"), ([[3]], 2.5, "steps")])
def test_metrics_from_bad_intervals_are_refused(intervals, steps, word):
    with pytest.raises(ValueError, match=word):
        metrics_from_intervals(intervals, steps)
