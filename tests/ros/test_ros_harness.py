"""The ROS test harness itself: the domain slices of parallel workers, and the ROS tests kept on
one worker (so that two stacks never compete for the cores' start-up deadlines)."""

from __future__ import annotations

import pytest

from ros_support import worker_domains


def test_worker_domain_slices_are_disjoint_and_inside_the_range():
    assert worker_domains((1, 100), 0, 2) == (1, 50)
    assert worker_domains((1, 100), 1, 2) == (51, 100)
    assert worker_domains((1, 100), 2, 3) == (67, 99)  # domain 100 left unused
    assert worker_domains((40, 49), 0, 1) == (40, 49)
    for workers in range(1, 101):
        slices = [worker_domains((1, 100), w, workers) for w in range(workers)]
        taken = [d for low, high in slices for d in range(low, high + 1)]
        assert len(taken) == len(set(taken)) and min(taken) >= 1 and max(taken) <= 100
        assert len(taken) > 100 - workers  # at most workers - 1 domains unused
    with pytest.raises(ValueError, match="no domain slice 0 of 101 in 1-100"):
        worker_domains((1, 100), 0, 101)
    with pytest.raises(ValueError, match="no domain slice 2 of 2"):
        worker_domains((1, 100), 2, 2)


def test_ros_tests_are_grouped_onto_one_worker(request):
    marker = request.node.get_closest_marker("xdist_group")
    assert marker is not None and marker.args == ("ros",)
