"""The `softmax` baseline (issue 24 item 1): P(v) ∝ exp(I(v) / (temperature · R)) over the
unclaimed neighbours, R = lap / N; greedy in the low-temperature limit."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from patrol_sim.generator import generate_map
from patrol_sim.maps import load_map, map_from_dict
from patrol_sim.policy import Observation, PolicyError, check_policy, make_policy
from patrol_sim.tour import ideal_revisit_interval


def star_map():
    """Patrol node 0 joined to 1, 2, 3; 1-2 and 2-3 also joined; every edge 1 step. The shortest
    closed walk through all four is 0-1-2-3-0, 4 steps."""
    return map_from_dict({"nodes": {0: [0, 0], 1: [1, 0], 2: [0, 1], 3: [-1, 0]},
                          "edges": [[0, 1, 1], [0, 2, 1], [0, 3, 1], [1, 2, 1], [2, 3, 1]]})


def observe(m, idleness, robot_node, robot_target=None):
    n = len(robot_node)
    return Observation.from_idleness(100, idleness, robot_node, robot_target or [-1] * n, [0] * n,
                                     [0] * m.num_patrol, m)


# softmax of (1, 2, 3) and of (1, 2), worked out by hand: e^k / Σ e^j
SOFTMAX_123 = (0.09003057, 0.24472847, 0.66524096)
SOFTMAX_12 = (0.26894142, 0.73105858)


def test_probabilities_follow_the_formula_on_a_hand_worked_state():
    m = star_map()
    assert ideal_revisit_interval(m, 2) == 2.0  # lap 4, two robots
    p = make_policy("softmax", m, 0, 2, seed=0, params={"temperature": 1.0})
    # robot 0 at node 0, neighbours 1, 2, 3 with idleness 2, 4, 6: exponents 1, 2, 3
    cand, probs = p.probabilities(observe(m, [0, 2, 4, 6], [0, 2]), [])
    assert cand == [1, 2, 3]
    np.testing.assert_allclose(probs, SOFTMAX_123, atol=1e-7)
    # temperature 2: exponents 0.5, 1, 1.5, the same differences halved
    p2 = make_policy("softmax", m, 0, 2, seed=0, params={"temperature": 2.0})
    _, probs2 = p2.probabilities(observe(m, [0, 2, 4, 6], [0, 2]), [])
    w = [math.exp(0.5 * k) for k in (1, 2, 3)]
    np.testing.assert_allclose(probs2, [x / sum(w) for x in w], atol=1e-12)


def test_claimed_neighbours_are_skipped_unless_all_are_claimed():
    m = star_map()
    p = make_policy("softmax", m, 0, 2, seed=0, params={"temperature": 1.0})
    # robot 1 is heading to node 3: robot 0 chooses between 1 and 2 (exponents 1, 2)
    obs = observe(m, [0, 2, 4, 6], [0, 2], [-1, 3])
    cand, probs = p.probabilities(obs, [(1, 3)])
    assert cand == [1, 2]
    np.testing.assert_allclose(probs, SOFTMAX_12, atol=1e-7)
    assert all(p.decide(obs, [(1, 3)]) != 3 for _ in range(200))
    # four robots (R = 1): robots 1-3 claim nodes 1, 2, 3, so robot 0 draws from all of them
    p4 = make_policy("softmax", m, 0, 4, seed=0, params={"temperature": 1.0})
    assert p4.revisit_interval == 1.0
    buffer = [(1, 1), (2, 2), (3, 3)]
    cand, probs = p4.probabilities(observe(m, [0, 1, 2, 3], [0, 1, 2, 3], [-1, 1, 2, 3]), buffer)
    assert cand == [1, 2, 3]
    np.testing.assert_allclose(probs, SOFTMAX_123, atol=1e-7)
    # its own entry in the buffer does not count as a claim
    cand, _ = p.probabilities(obs, [(0, 3)])
    assert cand == [1, 2, 3]


def test_draws_have_the_stated_frequencies():
    m = star_map()
    p = make_policy("softmax", m, 0, 2, seed=5, params={"temperature": 1.0})
    obs = observe(m, [0, 2, 4, 6], [0, 2])
    counts = Counter(p.decide(obs, []) for _ in range(20000))
    for v, q in zip((1, 2, 3), SOFTMAX_123):
        # 4.5 standard errors of a binomial frequency
        assert abs(counts[v] / 20000 - q) < 4.5 * math.sqrt(q * (1 - q) / 20000), (v, counts)


def _maps():
    return [load_map("grid"), load_map("irregular"),
            map_from_dict(generate_map("office", 30, 1)), map_from_dict(generate_map("geometric", 25, 2))]


MAPS = _maps()


@settings(max_examples=150, deadline=None)
@given(k=st.integers(0, len(MAPS) - 1), robots=st.integers(2, 5), seed=st.integers(0, 10**6))
def test_at_a_tiny_temperature_it_decides_like_greedy(k, robots, seed):
    """Same state, same choice; where greedy has a tie, softmax picks one of the tied nodes,
    each with probability 1/ties (greedy draws uniformly among them too)."""
    m = MAPS[k]
    rng = np.random.default_rng(seed)
    nodes = [int(v) for v in rng.choice(m.num_patrol, robots, replace=False)]
    # idleness from a small range, so that some states have ties among the best neighbours
    idle = rng.integers(0, 6 if seed % 2 else 10_000, m.num_patrol)
    targets = [-1] + [int(rng.choice(m.neighbours[u])) for u in nodes[1:]]
    buffer = [(r, targets[r]) for r in range(1, robots) if rng.random() < 0.6]
    obs = observe(m, idle, nodes, [t if (r, t) in buffer else -1 for r, t in enumerate(targets)])
    greedy = make_policy("greedy", m, 0, robots, seed=seed)
    soft = make_policy("softmax", m, 0, robots, seed=seed, params={"temperature": 1e-6})
    cand, probs = soft.probabilities(obs, buffer)
    best = max(obs.idleness[v] for v in cand)
    ties = [v for v in cand if obs.idleness[v] == best]
    np.testing.assert_allclose(probs, [1 / len(ties) if v in ties else 0.0 for v in cand],
                               atol=1e-12)
    choice = soft.decide(obs, buffer)
    assert choice in ties
    if len(ties) == 1:
        assert choice == greedy.decide(obs, buffer)


def test_a_huge_temperature_is_a_uniform_draw_over_the_candidates():
    m = load_map("grid")
    p = make_policy("softmax", m, 0, 3, seed=0, params={"temperature": 1e9})
    u = 12  # an inner node of grid: four neighbours
    cand, probs = p.probabilities(observe(m, np.arange(m.num_patrol) * 50, [u, 0, 1]), [])
    assert len(cand) == len(m.neighbours[u]) and np.allclose(probs, 1 / len(cand), atol=1e-6)


@pytest.mark.parametrize("temperature", [1e-300, 1e-310, 5e-324])
def test_a_temperature_whose_exponents_overflow_is_the_argmax(temperature):
    # I / (temperature * R) is inf here: the limit is greedy's choice, ties shared evenly
    m = load_map("grid")
    u = 12  # neighbours 7, 11, 17
    p = make_policy("softmax", m, 0, 3, seed=0, params={"temperature": temperature})
    idle = np.zeros(m.num_patrol)
    idle[[7, 17]] = 500
    cand, probs = p.probabilities(observe(m, idle, [u, 0, 1]), [])
    assert np.isfinite(probs).all()
    assert dict(zip(cand, probs.tolist())) == {7: 0.5, 11: 0.0, 17: 0.5}
    idle[17] = 499
    assert p.decide(observe(m, idle, [u, 0, 1]), []) == 7


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf", "hot"])
def test_bad_temperatures_are_refused(value):
    with pytest.raises(PolicyError, match="temperature"):
        check_policy("softmax", {"temperature": value})


def test_softmax_runs_in_patrol_eval(patrol, tmp_path):
    proc = patrol("eval", "--map", "strip", "--robots", "2", "--policy", "softmax",
                  "--policy", "softmax:temperature=1e-6", "--policy", "greedy", "--runs", "3",
                  "--steps", "600", "--no-progress", "--out", tmp_path / "o")
    assert proc.returncode == 0, proc.stderr
    import json

    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert list(summary["policies"]) == ["softmax", "softmax:temperature=1e-6", "greedy"]
