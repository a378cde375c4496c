"""gat_mat's frontier against softmax's: hand-worked cases of the comparison."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from patrol_policy.frontier_comparison import (compare_frontiers, comparison_markdown,
                                               interpolate_entropy)

# gat_mat: AGI 40 -> H_G 30, AGI 50 -> H_G 50, AGI 60 -> H_G 40 (non-monotone: a dip after 50)
GAT = [(50.0, 50.0), (40.0, 30.0), (60.0, 40.0)]  # deliberately not in AGI order


def test_interpolation_is_piecewise_linear_through_points_sorted_by_agi():
    assert interpolate_entropy(GAT, 40.0) == 30.0
    assert interpolate_entropy(GAT, 45.0) == pytest.approx(40.0)  # halfway 30 -> 50
    assert interpolate_entropy(GAT, 42.5) == pytest.approx(35.0)
    assert interpolate_entropy(GAT, 50.0) == 50.0
    # the dip is taken as it is, not the upper envelope (which would stay at 50)
    assert interpolate_entropy(GAT, 55.0) == pytest.approx(45.0)
    assert interpolate_entropy(GAT, 60.0) == 40.0
    assert interpolate_entropy(GAT, 39.99) is None and interpolate_entropy(GAT, 60.01) is None


def test_equal_agi_takes_the_highest_entropy_and_one_point_is_its_own_range():
    assert interpolate_entropy([(40.0, 10.0), (40.0, 20.0), (50.0, 30.0)], 45.0) == pytest.approx(25.0)
    assert interpolate_entropy([(40.0, 10.0)], 40.0) == 10.0
    assert interpolate_entropy([(40.0, 10.0)], 41.0) is None


def test_points_inside_above_a_tie_and_a_fail_under_the_dip():
    soft = [(0.1, 45.0, 39.0),   # inside: gat 40 there, margin +1
            (0.2, 50.0, 50.0),   # inside, a tie: margin 0 still holds
            (0.5, 70.0, 80.0)]   # above gat_mat's highest AGI: not judged
    c = compare_frontiers(GAT, soft)
    assert c.gat_agi_range == (40.0, 60.0)
    p1, p2, p3 = c.points
    assert p1.inside and p1.gat_entropy == pytest.approx(40.0) and p1.margin == pytest.approx(1.0)
    assert p2.inside and p2.margin == 0.0
    assert not p3.inside and not p3.below_range and p3.margin is None and p3.gat_entropy is None
    assert c.holds
    # a softmax point under the dip at AGI 55: gat_mat's 45 there is below its 46, although
    # gat_mat reaches H_G 50 at a lower AGI (the upper envelope would have passed it)
    c = compare_frontiers(GAT, soft + [(0.3, 55.0, 46.0)])
    assert c.points[-1].margin == pytest.approx(-1.0) and not c.holds


def test_a_point_below_gat_mats_lowest_agi_fails_whatever_its_entropy():
    c = compare_frontiers(GAT, [(0.02, 39.5, 0.0), (0.1, 45.0, 39.0)])
    assert c.points[0].below_range and not c.points[0].inside and c.points[0].margin is None
    assert not c.holds
    # exactly at gat_mat's lowest AGI is inside the range
    c = compare_frontiers(GAT, [(0.02, 40.0, 30.0)])
    assert c.points[0].inside and c.points[0].margin == 0.0 and c.holds


def test_record_and_markdown_name_each_point_and_the_verdict():
    c = compare_frontiers(GAT, [(0.02, 39.5, 0.0), (0.1, 45.0, 39.0), (1.0, 70.0, 1.0)])
    rec = c.record()
    assert rec["holds"] is False and rec["gat_agi_range"] == [40.0, 60.0]
    assert [p["temperature"] for p in rec["points"]] == [0.02, 0.1, 1.0]
    assert rec["points"][1]["margin"] == pytest.approx(1.0)
    md = comparison_markdown(c)
    assert "| 0.02 | 39.50 | 0.00 | below (fails) |  |  |" in md
    assert "| 0.1 | 45.00 | 39.00 | yes | 40.00 | +1.00 |" in md
    assert "| 1 | 70.00 | 1.00 | above |  |  |" in md
    assert "verdict: fails" in md
    assert "verdict: holds" in comparison_markdown(compare_frontiers(GAT, [(0.1, 45.0, 39.0)]))


def test_an_empty_gat_frontier_is_refused():
    with pytest.raises(ValueError, match="no points"):
        compare_frontiers([], [(0.1, 1.0, 1.0)])


@given(st.lists(st.tuples(st.floats(1, 100), st.floats(0, 100)), min_size=2, max_size=8,
                unique_by=lambda p: p[0]),
       st.floats(0, 1))
def test_interpolation_is_the_straight_line_between_its_neighbouring_points(points, frac):
    """At a fraction f of the way from one AGI point to the next, H_G is f of the way from that
    point's H_G to the next one's (a piecewise-linear curve), whatever the points' order."""
    xs = sorted(x for x, _ in points)
    y_of = dict(points)
    k = min(int(frac * (len(xs) - 1)), len(xs) - 2)  # frac = 1: the last segment's end
    x0, x1 = xs[k], xs[k + 1]
    agi = x0 + frac * (x1 - x0)
    y = interpolate_entropy(points, agi)
    assert y == pytest.approx(y_of[x0] + frac * (y_of[x1] - y_of[x0]), abs=1e-6)
    assert interpolate_entropy(points, x1) == pytest.approx(y_of[x1], abs=1e-9)
