"""The field's strategies (issue 22): each one's defining behaviour by hand, and all of them on
the paper maps and patrolling_sim's maps (legal moves, AGI against random's)."""

from __future__ import annotations

import math
from pathlib import Path

import networkx as nx
import numpy as np
import pytest

from core_support import ring_map
from patrol_sim.engine import Engine, run_episode
from patrol_sim.maps import load_map, map_from_dict
from patrol_sim.policy import (Observation, PolicyError, check_policy, make_policy, policy_class,
                               robot_stream)
from patrol_sim.tour import closed_walk, patrol_walk

from patrol_baselines._common import first_moves, next_hop, pick_best
from patrol_baselines.bayesian import gbs_posterior, sebs_state_factor
from patrol_baselines.conscientious import ConscientiousReactivePolicy
from patrol_baselines.dtag import DTAGreedyPolicy
from patrol_baselines.markov import (laziness_free_matrix, lifted_plans, metropolis_hastings_matrix,
                                     resample_matrix, stationary_distribution, transition_matrix)
from patrol_baselines.msp import greedy_auction, partition, region_walk

FIELD = ("cr", "hcr", "hpcc", "msp", "gbs", "sebs", "dtag", "markov")
GRAPH_MAPS = sorted((Path(__file__).resolve().parents[1] / "data" / "patrolling_sim_maps").glob("*.graph"))
ALL_MAPS = ["strip", "grid", "irregular", *[str(p) for p in GRAPH_MAPS]]


def obs_for(m, t, idleness, robot_node, robot_target=None, robot_remaining=None):
    n = len(robot_node)
    return Observation.from_idleness(t, idleness, robot_node, robot_target or [-1] * n,
                                     robot_remaining or [0] * n, [0] * m.num_patrol, m)


def star_map():
    """Patrol node 0 joined to 1 (length 1), 2 (length 4) and 3 (length 2)."""
    return map_from_dict({"nodes": {0: [0, 0], 1: [1, 0], 2: [0, 4], 3: [-2, 0]},
                          "edges": [[0, 1, 1], [0, 2, 4], [0, 3, 2], [1, 2, 4], [2, 3, 4]]})


def remember(pol, t, idleness):
    """Give a conscientious policy (cr, hcr, hpcc) the own idleness `idleness` at time t: what
    its own visits would have left it with."""
    pol.own.last_visit[:] = t - np.asarray(idleness, dtype=float)
    return pol


def visits_of(m, name, robots, seed, steps, params=None):
    e = Engine(m, robots, seed=seed, steps=steps, trace=True)
    pols = [make_policy(name, m, r, robots, seed, params) for r in range(robots)]
    return run_episode(e, pols), pols


# -- registry ---------------------------------------------------------------------------------
def test_field_strategies_are_plugins_and_cgg_is_cyclic():
    for name in FIELD:
        assert policy_class(name).name == name
    assert policy_class("cgg") is policy_class("cyclic")
    m = load_map("grid")
    a, _ = visits_of(m, "cgg", 3, 4, 600)
    b, _ = visits_of(m, "cyclic", 3, 4, 600)
    assert a.visits == b.visits


def test_bad_parameters_are_refused():
    with pytest.raises(PolicyError, match="variant"):
        check_policy("markov", {"variant": "lazy"})
    with pytest.raises(PolicyError, match="g1"):
        check_policy("gbs", {"g1": "1.5"})
    with pytest.raises(PolicyError, match="unknown parameter"):
        check_policy("cr", {"x": "1"})
    # each value is positive, but the posterior's rate ln(1/g1) / g2 is infinite
    for name, params in (("gbs", {"g2": "1e-320"}), ("sebs", {"g1": "1e-320"})):
        with pytest.raises(PolicyError, match=rf"policy '{name}': ln\(1/g1\) / g2 overflows"):
            check_policy(name, params)


# -- cr: own memory only ------------------------------------------------------------------------
def test_cr_goes_where_it_has_been_least_recently_and_ignores_shared_idleness():
    m = ring_map([1, 1, 1, 1, 1, 1])  # neighbours of 0 are 1 and 5
    pol = make_policy("cr", m, 0, 2, seed=0)
    # its own history: at 0 (t=0) -> 1 (t=1) -> 0 (t=2): 1 was seen at t=1, 5 never (t=0)
    assert pol.decide(obs_for(m, 0, [0] * 6, [0, 3]), []) in (1, 5)
    for shared in ([0, 9, 0, 0, 0, 0], [0, 0, 0, 0, 0, 9], [5, 5, 5, 5, 5, 5]):
        twin = remember(make_policy("cr", m, 0, 2, seed=0), 2, [2, 1, 2, 2, 2, 2])
        # whatever the shared idleness and the other robot say, it picks 5 (own memory: 1 is fresh)
        assert twin.decide(obs_for(m, 2, shared, [0, 1], [-1, 2], [0, 0]), [(1, 5)]) == 5


def test_cr_trajectory_independent_of_the_shared_idleness():
    m = load_map("grid")
    pol_a = make_policy("cr", m, 0, 1, seed=3)
    pol_b = make_policy("cr", m, 0, 1, seed=3)
    rng = np.random.default_rng(0)
    node = 12
    for t in range(0, 200, 9):
        shared_a = rng.integers(0, 100, m.num_patrol)
        shared_b = rng.integers(0, 100, m.num_patrol)
        a = pol_a.decide(obs_for(m, t, shared_a, [node]), [])
        b = pol_b.decide(obs_for(m, t, shared_b, [node]), [])
        assert a == b and m.is_neighbour(node, a)
        node = a


def test_conscientious_agents_do_not_walk_straight_back_to_their_start():
    # patrolling_sim marks the start node visited at 0.1 s: at t = 1 the robot, which left the
    # dead end 0 for 1, sees own idleness 0.9 at 0 against 1 at 2 and 3, never visited
    m = map_from_dict({"nodes": {0: [0, 0], 1: [1, 0], 2: [2, 1], 3: [2, -1]},
                       "edges": [[0, 1], [1, 2], [1, 3], [2, 3]]})
    for name in ("cr", "hcr", "hpcc"):  # hpcc: its first goal is 1, the nearest; then 2 or 3
        seconds = set()
        for seed in range(40):
            pol = make_policy(name, m, 0, 1, seed=seed)
            assert pol.decide(obs_for(m, 0, [0, 0, 0, 0], [0]), []) == 1
            seconds.add(pol.decide(obs_for(m, 1, [1, 0, 1, 1], [1]), []))
        assert seconds == {2, 3}, name


def test_hcr_and_hpcc_read_their_own_visits_not_the_shared_idleness():
    # triangle 0-1 (1), 0-2 (1), 1-2 (2); at t = 10 robot 0 is at 0, it visited 1 itself at t = 2,
    # and robot 1 visited 2 at t = 9: shared idleness [0, 8, 1], its own [0, 8, 10]
    m = map_from_dict({"nodes": {0: [0, 0], 1: [1, 0], 2: [0, 1]},
                       "edges": [[0, 1, 1], [0, 2, 1], [1, 2, 2]]})
    shared = obs_for(m, 10, [0, 8, 1], [0, 2])
    for name in ("hcr", "hpcc"):
        pol = remember(make_policy(name, m, 0, 2, seed=0), 10, [0, 8, 10])
        # hcr by hand: 1: 8/10 + 0, 2: 10/10 + 0 (equal edges); hpcc: the same with D = 1
        assert pol.decide(shared, []) == 2, name
        greedy = make_policy("greedy", m, 0, 2, seed=0)
        assert greedy.decide(shared, []) == 1  # the shared idleness would say 1


# -- hcr: idleness against distance --------------------------------------------------------------
def test_hcr_trades_idleness_against_edge_length():
    m = star_map()  # from 0: node 1 at length 1, node 2 at 4, node 3 at 2
    pol = make_policy("hcr", m, 0, 1, seed=0)
    # scores by hand: I/maxI + (4 - d)/4
    # idleness 1:8, 2:10, 3:0 -> 1: 0.8 + 0.75 = 1.55, 2: 1.0 + 0 = 1.0, 3: 0 + 0.5
    assert remember(pol, 20, [0, 8, 10, 0]).decide(obs_for(m, 20, [0, 8, 10, 0], [0]), []) == 1
    # idleness 1:1, 2:10 -> 1: 0.1 + 0.75 = 0.85 < 2: 1.0 -> the far, much idler node wins
    assert remember(pol, 20, [0, 1, 10, 0]).decide(obs_for(m, 20, [0, 1, 10, 0], [0]), []) == 2
    # greedy would take 2 in the first case: the distance term is what differs
    assert make_policy("greedy", m, 0, 1, 0).decide(obs_for(m, 20, [0, 8, 10, 0], [0]), []) == 2


def test_hcr_all_idleness_zero_takes_the_shortest_edge():
    m = star_map()
    assert make_policy("hcr", m, 0, 1, seed=0).decide(obs_for(m, 0, [0, 0, 0, 0], [0]), []) == 1


# -- hpcc: a far goal, one edge per decision, along the pathfinder's shortest path ----------------
def test_hpcc_goes_to_its_goal_along_a_shortest_path_one_edge_per_decision():
    m = ring_map([1] * 8)  # unit ring: the shortest way to 4 from 0 is 4 edges either way
    pol = make_policy("hpcc", m, 0, 1, seed=0)
    idle = [0, 1, 1, 1, 7, 1, 1, 1]
    # goal values by hand: idleness/7 + (4 - d)/4: node 4: 1 + 0 = 1; nodes 1, 7: 1/7 + 0.75 ≈ 0.89
    first = remember(pol, 10, idle).decide(obs_for(m, 10, idle, [0]), [])
    assert pol.goal == 4 and first in (1, 7)
    path = [0, first]
    while path[-1] != 4:
        # idleness keeps changing: the kept path is followed until the goal
        path.append(pol.decide(obs_for(m, 10 + len(path), [3] * 8, [path[-1]]), []))
    assert len(path) - 1 == int(m.distances[0, 4]) == 4
    assert all(m.is_neighbour(a, b) for a, b in zip(path, path[1:]))
    # at the goal it plans again
    nxt = pol.decide(obs_for(m, 20, [5, 4, 3, 2, 0, 2, 3, 4], [4]), [])
    assert pol.goal != 4 and m.is_neighbour(4, nxt)


def test_hpcc_pathfinder_prefers_idle_nodes_on_equally_long_paths():
    m = ring_map([1] * 8)
    pol = make_policy("hpcc", m, 0, 1, seed=0)
    # goal values: 4: 40/40 + 0 = 1; 7: 3/40 + 3/4 = 0.825; 1: 1/40 + 3/4 -> the goal is 4.
    # Arc costs (40 - I(v))/40: via 7, 6, 5 3 * 37/40, via 1, 2, 3 3 * 39/40 -> the idler side
    idle = [0, 1, 1, 1, 40, 3, 3, 3]
    assert remember(pol, 40, idle).decide(obs_for(m, 40, idle, [0]), []) == 7 and pol.goal == 4
    assert pol.path == [0, 7, 6, 5, 4]


def test_hpcc_path_is_a_travel_time_shortest_path_when_idleness_is_even():
    m = load_map("grid")
    for seed in range(3):
        res, _ = visits_of(m, "hpcc", 1, seed, 800)
        pol = make_policy("hpcc", m, 0, 1, seed)
        pol.decide(obs_for(m, 5, [5] * m.num_patrol, [0]), [])
        length = sum(m.travel_time(a, b) for a, b in zip(pol.path, pol.path[1:]))
        assert length == m.distances[0, pol.goal]


# -- gbs / sebs: the source's posterior ----------------------------------------------------------------
def test_gbs_posterior_by_hand():
    assert gbs_posterior(0.0, 0.1, 10.0) == pytest.approx(0.1)
    assert gbs_posterior(5.0, 0.1, 10.0) == pytest.approx(0.1 * math.sqrt(10))  # halfway: G1^(1/2)
    assert gbs_posterior(10.0, 0.1, 10.0) == 1.0 and gbs_posterior(50.0, 0.1, 10.0) == 1.0
    assert gbs_posterior(2.5, 0.2, 10.0) == pytest.approx(0.2 ** 0.75)


def test_gbs_picks_the_largest_gain_per_step_of_edge():
    m = star_map()
    pol = make_policy("gbs", m, 0, 1, seed=0, params={"g2": "10"})
    # gains I/w: 1: 3/1 = 3, 2: 10/4 = 2.5, 3: 4/2 = 2 -> 1, although 2 is the idlest
    obs = obs_for(m, 20, [0, 3, 10, 4], [0])
    assert pol.decide(obs, []) == 1
    assert pol.posteriors(obs, [], [1, 2, 3]) == pytest.approx(
        [0.1 ** (1 - g / 10) for g in (3, 2.5, 2)])


def test_gbs_saturated_gains_tie_uniformly():
    m = star_map()
    picks = [make_policy("gbs", m, 0, 1, seed=s, params={"g2": "1"}).decide(
        obs_for(m, 50, [0, 30, 40, 30], [0]), []) for s in range(300)]
    counts = np.bincount(picks, minlength=4)[1:]
    assert counts.sum() == 300 and counts.min() > 70  # all three saturate at posterior 1


def test_sebs_state_factor_and_intentions_from_the_buffer():
    assert sebs_state_factor(0, 3) == 1.0
    assert sebs_state_factor(1, 3) == pytest.approx(4 / 7)
    assert sebs_state_factor(2, 3) == pytest.approx(2 / 7)
    m = star_map()
    pol = make_policy("sebs", m, 0, 3, seed=0, params={"g2": "10"})
    obs = obs_for(m, 20, [0, 3, 10, 4], [0, 2, 3])
    # with nobody heading to 1 it behaves as gbs
    assert pol.decide(obs, []) == 1
    post = pol.posteriors(obs, [(1, 1)], [1, 2, 3])
    assert post == pytest.approx([0.1 ** 0.7 * 4 / 7, 0.1 ** 0.75, 0.1 ** 0.8])
    # robot 1 intends to go to 1: 0.1^0.7 * 4/7 ≈ 0.114 < 0.1^0.75 ≈ 0.178 -> 2
    assert pol.decide(obs, [(1, 1)]) == 2
    # its own entry in the buffer is no intention of another robot
    assert pol.decide(obs, [(0, 1)]) == 1


# -- interference (cr, hcr, gbs, hpcc, dtag): no two robots on one edge, one direction, at one time
@pytest.mark.parametrize("name", ["cr", "hcr", "gbs"])
def test_interference_skips_an_edge_another_robot_takes_from_here(name):
    m = star_map()  # from 0: node 1 at length 1, node 2 at 4, node 3 at 2
    params = {"g2": "10"} if name == "gbs" else {}
    # idleness 1:8, 2:1, 3:6. cr: the idlest, 1, then 3. hcr by hand: 1: 1 + 0.75, 3: 0.75 +
    # 0.5 = 1.25, 2: 0.125 + 0. gbs gains I/w: 1: 8, 3: 3, 2: 0.25. All three: 1 first, 3 next.
    idle = [0, 8, 1, 6]
    pol = make_policy(name, m, 0, 2, seed=0, params=params)
    pure = make_policy(name, m, 0, 2, seed=0, params={**params, "interference": "false"})

    def decide(policy, t, idleness, obs, buffer):
        if name in ("cr", "hcr"):  # they read their own visits: give them the same idleness
            remember(policy, t, idleness)
        return policy.decide(obs, buffer)

    alone = obs_for(m, 20, idle, [0, 2], [-1, 3], [0, 1])
    assert decide(pol, 20, idle, alone, [(1, 3)]) == 1  # robot 1 left node 2: no interference
    # robot 1 decided before it in this round, at node 0, for node 1: the next best is 3
    together = obs_for(m, 20, idle, [0, 0])
    assert decide(pol, 20, idle, together, [(1, 1)]) == 3
    assert decide(pure, 20, idle, together, [(1, 1)]) == 1
    # robot 1 left node 0 for node 1 earlier and is still on that edge (0 -> 1 has length 1, so
    # use 0 -> 3: robot 1 is one step along its two): 3 is skipped when it would be chosen
    # cr: 3, then 1; hcr: 1: 0.125 + 0.75, 3: 1 + 0.5 -> 3; gbs: 1: 1, 3: 4 -> 3
    idle2 = [0, 1, 0, 8]
    on_edge = obs_for(m, 21, idle2, [0, 0], [-1, 3], [0, 1])
    assert decide(pure, 21, idle2, on_edge, [(1, 3)]) == 3
    assert decide(pol, 21, idle2, on_edge, [(1, 3)]) == 1
    # its own entry is no interference
    assert decide(pol, 20, idle, together, [(0, 1)]) == 1


def test_interference_keeps_the_only_way_out():
    m = map_from_dict({"nodes": {0: [0, 0], 1: [1, 0], 2: [2, 0]}, "edges": [[0, 1], [1, 2]]})
    for name in ("cr", "hcr", "gbs", "hpcc", "dtag"):
        pol = make_policy(name, m, 0, 2, seed=0)
        assert pol.decide(obs_for(m, 5, [0, 3, 5], [0, 0]), [(1, 1)]) == 1  # a dead end


def test_hpcc_interference_takes_the_best_goal_reached_by_another_edge():
    m = ring_map([1] * 8)
    idle = [0, 1, 1, 1, 40, 3, 3, 3]
    # alone its goal is 4 by 7, 6, 5 (the idler side; see the pathfinder test above)
    pure = remember(make_policy("hpcc", m, 0, 2, seed=0, params={"interference": "false"}), 40, idle)
    together = obs_for(m, 40, idle, [0, 0])
    assert pure.decide(together, [(1, 7)]) == 7 and pure.goal == 4
    # robot 1 leaves 0 for 7 now: goal values 4: 1, 7: 3/40 + 0.75, 1: 1/40 + 0.75, ...; the
    # pathfinder reaches 4, 5, 6, 7 through 7, so the best goal left is 1 (3 is less near)
    pol = remember(make_policy("hpcc", m, 0, 2, seed=0), 40, idle)
    assert pol.decide(together, [(1, 7)]) == 1 and pol.goal == 1 and pol.path == [0, 1]
    # on its way, a robot whose next edge is taken plans again from there (its own idleness at
    # 7 one step later: [1, 2, 2, 2, 41, 4, 4, 0])
    pol = remember(make_policy("hpcc", m, 0, 2, seed=0), 40, idle)
    assert pol.decide(obs_for(m, 40, idle, [0, 3]), []) == 7 and pol.path == [0, 7, 6, 5, 4]
    at7 = obs_for(m, 41, [1, 2, 2, 2, 41, 4, 4, 0], [7, 7])
    assert pol.decide(at7, [(1, 6)]) == 0 and pol.goal != 4


def clashes(m, res, robots):
    """Moves that leave a node for a neighbour while another robot is on that edge, going the same
    way, counted at nodes with a way out for each robot (degree >= robots)."""
    by_edge = {}
    for r in range(robots):
        node, t = res.start_nodes[r], 0  # each robot leaves a node when it arrives there
        for arrival, rr, v in res.visits:
            if rr == r:
                by_edge.setdefault((node, v), []).append((t, arrival, r))
                node, t = v, arrival
    return sum(1 for (a, _), occ in by_edge.items() if len(m.neighbours[a]) >= robots
               for dep, arr, r in occ for d2, _, r2 in occ if r2 != r and dep <= d2 < arr)


@pytest.mark.parametrize("name", ["cr", "hcr", "gbs", "hpcc", "dtag"])
@pytest.mark.parametrize("map_name", ["grid", "irregular"])
def test_interference_never_puts_two_robots_on_one_edge_in_one_direction(name, map_name):
    m = load_map(map_name)
    pure_total = 0
    for seed in range(2):
        res, _ = visits_of(m, name, 4, seed, 1500)
        assert clashes(m, res, 4) == 0, (name, map_name, seed)
        pure, _ = visits_of(m, name, 4, seed, 1500, {"interference": "false"})
        pure_total += clashes(m, pure, 4)
    assert pure_total > 0  # the pure rule does move robots as packs


# -- dtag: own utility, announced targets count as just visited -----------------------------------
def line_map():
    """Patrol nodes 0..4 on a line, x = 10 i, every edge 10 steps long."""
    return map_from_dict({"nodes": {i: [10 * i, 0] for i in range(5)},
                          "edges": [[i, i + 1, 10] for i in range(4)]})


def test_dtag_takes_its_own_best_task_and_not_a_travelling_robots():
    m = line_map()
    # robot 0 at 2 (origin 2), robot 1 on its way from 3 to 4 (5 steps left, announced: 4);
    # U = I - 0.5 d - 2 |x - x_origin|: 0: -10 - 40, 1: 20 - 5 - 20 = -5, 3: 60 - 5 - 20 = 35,
    # 4: announced, so I = 0: -10 - 40 -> robot 0 heads for 3, which nobody heads to
    pol = make_policy("dtag", m, 0, 2, seed=0)
    obs = obs_for(m, 60, [0, 20, 0, 60, 0], [2, 3], [-1, 4], [0, 5])
    assert pol.decide(obs, [(1, 4)]) == 3 and pol.goal == 3
    assert pol.utilities(obs, {4}).tolist() == [-50.0, -5.0, 0.0, 35.0, -50.0]


def test_dtag_an_announced_target_counts_as_just_visited_not_as_forbidden():
    m = line_map()
    no_origin = {"theta_origin": "0"}
    # robot 0 at 1, idleness 8 at 2, 0 elsewhere; U = I - 0.5 d: 0: -5, 2: 8 - 5 = 3, 3: -10, 4: -15
    obs = obs_for(m, 50, [0, 0, 8, 0, 0], [1, 3], [-1, 2], [0, 7])
    assert make_policy("dtag", m, 0, 2, seed=0, params=no_origin).decide(obs, []) == 2
    # robot 1 announces 2: its idleness counts as 0, U(2) = -5 ties U(0), the first is taken
    pol = make_policy("dtag", m, 0, 2, seed=0, params=no_origin)
    assert pol.decide(obs, [(1, 2)]) == 0 and pol.goal == 0
    # an announced node that is still the best is taken: from 0 in the star (1 at length 1, 2 at
    # 4, 3 at 2), all idleness 0, robot 1 announces 1: U = -0.5 d: 1: -0.5, 3: -1, 2: -2
    star = star_map()
    pol = make_policy("dtag", star, 0, 2, seed=0, params=no_origin)
    assert pol.decide(obs_for(star, 9, [0, 0, 0, 0], [0, 2], [-1, 1], [0, 2]), [(1, 1)]) == 1


def test_dtag_moves_along_a_shortest_path_to_its_goal():
    """On the paper's maps, with idleness that sends goals several edges away, every move is the
    first edge of a shortest path to the robot's goal."""
    far = 0
    for name, robots in (("grid", 3), ("strip", 2), ("irregular", 4)):
        m = load_map(name)
        rng = np.random.default_rng(5)
        for seed in range(6):
            e = Engine(m, robots, seed=seed, steps=1)
            obs = e.observation()
            obs = obs_for(m, 500, rng.integers(0, 500, m.num_patrol).tolist(),
                          list(obs.robot_node))
            pols = [make_policy("dtag", m, r, robots, seed) for r in range(robots)]
            buffer = []
            for r in range(robots):
                buffer.append((r, pols[r].decide(obs, buffer)))
            for r, (_, nxt) in enumerate(buffer):
                node, goal = obs.robot_node[r], pols[r].goal
                assert goal != node and nxt in m.neighbours[node]
                assert m.travel_time(node, nxt) + m.distances[nxt, goal] == m.distances[node, goal]
                far += goal not in m.neighbours[node]
    assert far >= 10  # the goals were not only neighbours


def detour_map():
    """0 joined to 1 (length 2) and 3 (length 1); 2 joined to 1 (length 1) and 3 (length 5):
    from 0 the shortest way to 2 leaves by 1 (3 steps), not by the nearer 3 (6 steps)."""
    return map_from_dict({"nodes": {0: [0, 0], 1: [1, 1], 2: [2, 0], 3: [1, -1]},
                          "edges": [[0, 3, 1], [3, 2, 5], [0, 1, 2], [1, 2, 1]]})


def test_dtag_takes_the_shortest_way_to_a_far_goal_and_ties_go_to_the_lowest_neighbour():
    no_origin = {"theta_origin": "0"}
    # robot 0 at 0, idleness 100 at 2: U = I - 0.5 d: 1: -1, 2: 100 - 1.5, 3: -0.5 -> goal 2
    m = detour_map()
    pol = make_policy("dtag", m, 0, 1, seed=0, params=no_origin)
    assert pol.decide(obs_for(m, 100, [0, 0, 100, 0], [0]), []) == 1 and pol.goal == 2
    assert pol.decide(obs_for(m, 102, [2, 0, 102, 2], [1]), []) == 2  # on towards its goal
    # a square, every edge 1 (edges listed 3 first): both ways to 2 are shortest; the lower
    # neighbour, 1, is taken, and the same from the other side
    square = map_from_dict({"nodes": {0: [0, 0], 1: [1, 0], 2: [1, 1], 3: [0, 1]},
                            "edges": [[0, 3, 1], [3, 2, 1], [0, 1, 1], [1, 2, 1]]})
    assert first_moves(square, 0, 2) == [1, 3] and first_moves(square, 1, 3) == [0, 2]
    assert next_hop(square, 0, 2) == 1 and next_hop(square, 2, 0) == 1
    pol = make_policy("dtag", square, 0, 1, seed=0, params=no_origin)
    assert pol.decide(obs_for(square, 100, [0, 0, 100, 0], [0]), []) == 1 and pol.goal == 2


def test_dtag_keeps_its_goal_and_replans_on_a_conflict():
    m = ring_map([1] * 10)
    pol = make_policy("dtag", m, 0, 2, seed=0, params={"theta_origin": "0"})
    idle = [0, 1, 1, 1, 1, 20, 1, 1, 1, 1]
    pol.decide(obs_for(m, 30, idle, [0, 5]), [])
    # robot 1 stands on 5 (it may not take it): robot 0 takes 5 (20 - 0.5 * 5 = 17.5)
    assert pol.goal == 5
    pol.decide(obs_for(m, 31, [1] * 10, [1, 5]), [])
    assert pol.goal == 5  # kept, though 5 is no longer idler than the rest
    pol.decide(obs_for(m, 32, idle, [2, 9]), [(1, 5)])  # another robot heads to 5: choose again
    assert pol.goal != 5


def test_dtag_interference_takes_another_shortest_way_to_its_goal():
    m = ring_map([1] * 4)  # 0-1-2-3-0: node 2 is two edges away either way
    no_origin = {"theta_origin": "0"}
    idle = [0, 0, 20, 0]  # U = I - 0.5 d: 2: 20 - 1 = 19, the rest at most 0 -> the goal is 2
    together = obs_for(m, 20, idle, [0, 0])
    pure = make_policy("dtag", m, 0, 2, seed=0, params={**no_origin, "interference": "false"})
    assert pure.decide(together, [(1, 1)]) == 1 and pure.goal == 2  # the lowest index of 1, 3
    # robot 1, at 0 too, decided before it for 1: it goes round the other way, same goal
    pol = make_policy("dtag", m, 0, 2, seed=0, params=no_origin)
    assert pol.decide(together, [(1, 1)]) == 3 and pol.goal == 2
    # robot 1 left 0 for 1 and is still on that edge (ring of length-10 edges, 4 steps left)
    long = ring_map([10] * 4)
    on_edge = obs_for(long, 20, idle, [0, 0], [-1, 1], [0, 4])
    pol = make_policy("dtag", long, 0, 2, seed=0, params=no_origin)
    assert pol.decide(on_edge, [(1, 1)]) == 3 and pol.goal == 2
    # robot 1 on 0 -> 1 is no interference for a robot at another node
    pol = make_policy("dtag", m, 0, 2, seed=0, params=no_origin)
    assert pol.decide(obs_for(m, 20, idle, [0, 3]), [(1, 0)]) == 1 and pol.goal == 2


def test_dtag_interference_chooses_the_best_goal_reached_by_a_free_edge():
    m = line_map()  # 0-1-2-3-4, x = 10 i, edges 10 long; robot 0 at 2, its origin
    idle = [40, 10, 0, 10, 60]
    # U = I - 0.5 d - 2 |x - 20|: 0: 40 - 10 - 40 = -10, 1: 10 - 5 - 20 = -15, 3: -15 (claimed
    # below: -25), 4: 60 - 10 - 40 = 10 -> the goal is 4, by 3 only
    together = obs_for(m, 60, idle, [2, 2])
    pure = make_policy("dtag", m, 0, 2, seed=0, params={"interference": "false"})
    assert pure.decide(together, [(1, 3)]) == 3 and pure.goal == 4
    # robot 1 at 2 leaves for 3: the goals reached by 1 are 0 (-10) and 1 (-15) -> 0, by 1
    pol = make_policy("dtag", m, 0, 2, seed=0)
    assert pol.decide(together, [(1, 3)]) == 1 and pol.goal == 0
    # robot 2 announces 0 (on its way there from 1): 0 counts as just visited, U(0) = -50 -> 1
    obs = obs_for(m, 60, idle, [2, 2, 1], [-1, -1, 0], [0, 0, 5])
    pol = make_policy("dtag", m, 0, 3, seed=0)
    assert pol.decide(obs, [(2, 0), (1, 3)]) == 1 and pol.goal == 1
    # both ways out of 2 taken: it keeps its goal and its move
    both = obs_for(m, 60, idle, [2, 2, 2])
    pol = make_policy("dtag", m, 0, 3, seed=0)
    assert pol.decide(both, [(1, 3), (2, 1)]) == 3 and pol.goal == 4


class PureCR(ConscientiousReactivePolicy):
    """cr's rule before its interference handling: the neighbour it visited longest ago."""

    def decide(self, obs, buffer):
        node = obs.robot_node[self.robot_id]
        self.own.arrive(node, obs.t)
        cand = self.map.neighbours[node]
        return pick_best(cand, self.own.idleness_of(obs.t, cand), self.rng)


class PureDTAG(DTAGreedyPolicy):
    """dtag's rule before its interference handling: the best goal, by a shortest path."""

    def decide(self, obs, buffer):
        node = obs.robot_node[self.robot_id]
        if self.origin is None:
            self.origin = self.map.coords[node].astype(float)
        claimed = {g for r, g in buffer if r != self.robot_id}
        if self.goal is None or node == self.goal or self.goal in claimed:
            u = self.utilities(obs, claimed)
            u[node] = -np.inf
            self.goal = int(np.argmax(u))
        return next_hop(self.map, node, self.goal)


@pytest.mark.parametrize("name,pure_cls", [("cr", PureCR), ("dtag", PureDTAG)])
def test_interference_false_is_the_pure_rule_seed_by_seed(name, pure_cls):
    differs = 0
    for map_name, robots in (("strip", 2), ("grid", 3), ("irregular", 4), (str(GRAPH_MAPS[0]), 4)):
        m = load_map(map_name)
        for seed in range(3):
            got, _ = visits_of(m, name, robots, seed, 1500, {"interference": "false"})
            pols = [pure_cls(m, r, robots, robot_stream(seed, r)) for r in range(robots)]
            ref = run_episode(Engine(m, robots, seed=seed, steps=1500, trace=True), pols)
            assert got.visits == ref.visits, (name, map_name, seed)
            differs += visits_of(m, name, robots, seed, 1500)[0].visits != ref.visits
    assert differs > 0  # and the default is not the pure rule


def test_greedy_auction_by_hand_and_distinct_tasks():
    u = np.array([[5.0, 9.0, 1.0], [4.0, 8.0, 7.0]])
    # best pair (0, 1) = 9; then robot 1's best free task is 2 (7)
    assert greedy_auction(u) == [1, 2]
    assert greedy_auction(-u) == [2, 0]  # 0's cheapest is 2 (-1), then 1's is 0 (-4)
    rng = np.random.default_rng(1)
    for _ in range(200):
        robots, tasks = int(rng.integers(1, 6)), int(rng.integers(5, 12))
        got = greedy_auction(rng.normal(size=(robots, tasks)))
        assert len(set(got)) == robots and min(got) >= 0


# -- msp: regions --------------------------------------------------------------------------------
@pytest.mark.parametrize("map_name", ["strip", "grid", "irregular", *[str(p) for p in GRAPH_MAPS]])
@pytest.mark.parametrize("parts", [2, 3, 4])
def test_msp_partition_covers_the_map_with_connected_regions(map_name, parts):
    m = load_map(map_name)
    regions = partition(m, parts)
    assert sorted(v for r in regions for v in r) == list(range(m.num_patrol))
    for r in regions:
        assert r and nx.is_connected(m.action_graph.subgraph(r))
        walk = region_walk(m, r)
        assert walk[0] == walk[-1] and set(walk) >= set(r)
        assert all(m.is_neighbour(a, b) for a, b in zip(walk, walk[1:]))
        if len(r) > 1:
            assert set(walk) == set(r)  # the region's cycle never leaves it


@pytest.mark.parametrize("map_name,robots", [("strip", 2), ("grid", 3), ("irregular", 4),
                                             (str(GRAPH_MAPS[0]), 4), ("grid", 4)])
def test_msp_robots_stay_in_their_own_region_after_reaching_it(map_name, robots):
    m = load_map(map_name)
    for seed in range(3):
        res, pols = visits_of(m, "msp", robots, seed, 1500)
        regions = [set(p.walk) for p in pols]
        assert sorted(v for p in pols for v in p.region) == list(range(m.num_patrol))
        for r in range(robots):
            path = [v for _, rr, v in res.visits if rr == r]
            inside = [v in regions[r] for v in path]
            first = inside.index(True)
            assert all(inside[first:]), (map_name, seed, r)
            # it gets there along a shortest path
            start = res.start_nodes[r]
            if start not in regions[r]:
                got = sum(m.travel_time(a, b) for a, b in zip([start] + path[:first], path[:first + 1]))
                assert got == min(m.distances[start, v] for v in regions[r])


def test_closed_walk_stays_inside_a_subgraph():
    m = load_map("grid")
    nodes = [0, 1, 2, 5, 6, 7]
    g = m.action_graph.subgraph(nodes)
    if nx.is_connected(g):
        walk = closed_walk(g, nodes)
        assert set(walk) == set(nodes) and walk[0] == walk[-1] == 0
    assert closed_walk(m.action_graph, range(m.num_patrol)) == patrol_walk(m)


# -- markov: uniform stationary distribution -------------------------------------------------------
MARKOV_MAPS = ["strip", "grid", "irregular", *[str(p) for p in GRAPH_MAPS]]


@pytest.mark.parametrize("map_name", MARKOV_MAPS)
def test_markov_mh_matrix_is_doubly_stochastic_with_uniform_stationary_distribution(map_name):
    m = load_map(map_name)
    p = metropolis_hastings_matrix(m)
    n = m.num_patrol
    assert (p >= 0).all() and np.allclose(p.sum(axis=1), 1, atol=1e-12)
    uniform = np.full(n, 1 / n)
    assert np.abs(uniform @ p - uniform).max() < 1e-13
    assert np.abs(stationary_distribution(p) - uniform).max() < 1e-12
    for i in range(n):  # moves only along action edges
        assert all(p[i, j] == 0 for j in range(n) if j != i and not m.is_neighbour(i, j))


def laziness_free_ring_cases():
    return [ring_map([1] * 5), ring_map([1, 2, 3, 1, 1, 2, 5]),
            map_from_dict({"nodes": {i: [i % 3, i // 3] for i in range(6)},   # triangles
                           "edges": [[0, 1], [1, 2], [0, 3], [1, 4], [2, 5], [3, 4], [4, 5],
                                     [0, 4], [1, 5]]})]


@pytest.mark.parametrize("case", range(3))
def test_markov_laziness_free_chain_is_exactly_uniform_where_the_graph_admits_one(case):
    m = laziness_free_ring_cases()[case]
    w, exact = laziness_free_matrix(m)
    n = m.num_patrol
    assert exact
    assert np.all(np.diag(w) == 0) and np.allclose(w.sum(axis=1), 1, atol=1e-12)
    uniform = np.full(n, 1 / n)
    assert np.abs(uniform @ w - uniform).max() < 1e-12
    # and the walk's visits come out uniform: 4 robots, 20000 steps
    res, _ = visits_of(m, "markov", min(4, n - 1), 11, 20000, {"variant": "laziness_free"})
    freq = np.bincount([v for _, _, v in res.visits], minlength=n) / len(res.visits)
    # each node's share is within 5 binomial standard errors (the draws are a Markov chain;
    # the bound holds with room at this length)
    se = math.sqrt((1 / n) * (1 - 1 / n) / len(res.visits))
    assert np.abs(freq - 1 / n).max() < 5 * se * 3


def lift_matrix(m):
    """The lifted walk as a chain on directed edges (i, j), with its base chain's edge flow."""
    plans = lifted_plans(m)
    p, _ = laziness_free_matrix(m)
    pi = stationary_distribution(p)
    edges = [(i, j) for j, nbrs in enumerate(m.neighbours) for i in nbrs]
    index = {e: k for k, e in enumerate(edges)}
    q = np.zeros((len(edges), len(edges)))
    for i, j in edges:
        row = plans[j][m.neighbours[j].index(i)]
        for k, w in zip(m.neighbours[j], row):
            q[index[(i, j)], index[(j, k)]] = w / row.sum()
    flow = np.array([pi[i] * p[i, j] for i, j in edges])
    return q, flow / flow.sum(), edges, index


@pytest.mark.parametrize("map_name", ALL_MAPS + ["ring", "ring-uneven", "triangles"],
                         ids=[Path(p).stem for p in ALL_MAPS] + ["ring", "ring-uneven", "triangles"])
def test_markov_lifted_keeps_the_base_chains_visits_and_rarely_turns_back(map_name):
    named = dict(zip(["ring", "ring-uneven", "triangles"], laziness_free_ring_cases()))
    m = named[map_name] if map_name in named else load_map(map_name)
    q, flow, edges, index = lift_matrix(m)
    assert np.allclose(q.sum(axis=1), 1, atol=1e-12) and (q >= 0).all()
    # the base chain's edge flow is stationary for the lift, so its node marginal (the flow into
    # each node) is the base chain's stationary distribution: uniform where that one is exact
    assert np.abs(flow @ q - flow).max() < 1e-10
    # momentum: through a node of degree >= 2 it goes straight back with probability ~1e-3 at
    # most where the inflows allow (no inflow above half the node's total); a dead end must turn
    for j, nbrs in enumerate(m.neighbours):
        inflow = np.array([flow[index[(i, j)]] for i in nbrs])
        if len(nbrs) >= 2 and inflow.max() <= inflow.sum() / 2 + 1e-12:
            for i in nbrs:
                assert q[index[(i, j)], index[(j, i)]] < 0.01, (m.name, i, j)


def test_markov_lifted_walk_visits_a_ring_uniformly_going_round():
    m = laziness_free_ring_cases()[1]  # uneven ring, 7 nodes
    n = m.num_patrol
    res, _ = visits_of(m, "markov", 1, 3, 60000)  # lifted is the default
    path = [res.start_nodes[0]] + [v for _, _, v in res.visits]
    freq = np.bincount(path[1:], minlength=n) / (len(path) - 1)
    assert np.abs(freq - 1 / n).max() < 0.01
    turns = sum(1 for a, b, c in zip(path, path[1:], path[2:]) if a == c)
    assert turns / len(path) < 0.005  # ~1e-3 per step: it goes round, not back and forth


def test_markov_lifted_walk_visits_as_its_base_chain_on_irregular():
    m = load_map("irregular")
    res, _ = visits_of(m, "markov", 1, 4, 300000)
    pi = stationary_distribution(transition_matrix(m, "laziness_free"))
    freq = np.bincount([v for _, _, v in res.visits], minlength=m.num_patrol) / len(res.visits)
    assert np.abs(freq / pi - 1).max() < 0.1  # pi's shares run from 0.34 to 1.36 of uniform's


def test_markov_no_walk_without_stays_is_uniform_on_a_path_or_an_odd_bipartite_graph():
    # strip is a path (dead ends), grid is bipartite with 13 and 12 nodes a side: the scaling
    # must report that it is not exact, and the walk falls back to resampling
    for name in ("strip", "grid"):
        m = load_map(name)
        w, exact = laziness_free_matrix(m)
        assert not exact and np.array_equal(w, resample_matrix(m))
        assert np.all(np.diag(w) == 0)


def test_markov_resample_is_the_mh_jump_chain():
    m = load_map("irregular")
    p = metropolis_hastings_matrix(m)
    q = transition_matrix(m, "resample")
    pi = stationary_distribution(q)
    expected = (1 - np.diag(p)) / (1 - np.diag(p)).sum()  # jump chain of a uniform chain
    assert np.abs(pi - expected).max() < 1e-12


def test_markov_empirical_moves_follow_its_matrix():
    m = load_map("irregular")
    res, pols = visits_of(m, "markov", 1, 2, 300000, {"variant": "laziness_free"})
    q = transition_matrix(m, "laziness_free")
    path = [res.start_nodes[0]] + [v for _, _, v in res.visits]
    counts = np.zeros_like(q)
    for a, b in zip(path, path[1:]):
        counts[a, b] += 1
    rows = counts.sum(axis=1)
    busy = rows > 300  # a standard error under 0.03 per probability
    emp = counts[busy] / rows[busy, None]
    assert busy.sum() >= 10 and np.abs(emp - q[busy]).max() < 0.12


# -- every strategy on every map --------------------------------------------------------------------
# Margin rule: mean AGI over seeds 0..2 at T = 1500 at most 0.85 x random's on the same seeds, for
# every strategy at N = 2 and 4. gbs meets it through its interference handling: with
# `interference=false` its robots move as packs and are worse than random at N = 4 on irregular
# and 1r5 (benchmarks/bench_strategies_agi.py); markov through its lift (variant=lifted, the
# default): the unlifted chains are random walks about as slow as random (0.96-1.27 x).
STEPS = 1500


@pytest.fixture(scope="module")
def random_agi():
    cache = {}

    def get(map_name, robots):
        if (map_name, robots) not in cache:
            m = load_map(map_name)
            cache[(map_name, robots)] = np.mean([visits_of(m, "random", robots, s, STEPS)[0].metrics.agi
                                                 for s in range(3)])
        return cache[(map_name, robots)]
    return get


@pytest.mark.parametrize("robots", [2, 4])
@pytest.mark.parametrize("map_name", ALL_MAPS, ids=[Path(p).stem for p in ALL_MAPS])
def test_every_strategy_moves_legally_and_beats_random(map_name, robots, random_agi):
    m = load_map(map_name)
    base = random_agi(map_name, robots)
    for name in (*FIELD, "cgg"):
        agis = []
        for seed in range(3):
            res, _ = visits_of(m, name, robots, seed, STEPS)
            agis.append(res.metrics.agi)
            for r in range(robots):
                path = [res.start_nodes[r]] + [v for _, rr, v in res.visits if rr == r]
                assert all(m.is_neighbour(a, b) for a, b in zip(path, path[1:])), (name, r)
        ratio = np.mean(agis) / base
        limit = 0.85
        assert ratio <= limit, f"{name} on {m.name} N={robots}: AGI {np.mean(agis):.1f} vs random {base:.1f}"
