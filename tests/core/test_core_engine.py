"""Engine semantics (issue 2 item 3, DESIGN.md §4): hand-worked runs, decision rounds and the
action buffer, start nodes, order, determinism, no stay action; and a hypothesis property test
against the naive step-by-step reference simulator of core_support.py."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from core_support import Recorder, naive_run, path_map, ring_map, scripted
from patrol_sim.engine import DecisionOrder, Engine, EngineError, draw_start_nodes, run_episode
from patrol_sim.maps import MapError, load_map, map_from_dict
from patrol_sim.policy import make_policy


def run_script(m, scripts, steps, start_nodes, trace=True, bin_width=10, order="id", seed=0):
    policies = scripted(m, scripts)
    engine = Engine(m, len(scripts), seed=seed, steps=steps, start_nodes=start_nodes,
                    trace=trace, bin_width=bin_width, order=order)
    return run_episode(engine, policies, "script"), policies, engine


# -- hand-worked examples -----------------------------------------------------------------------
def test_three_node_path_one_robot_by_hand():
    # 0 - 1 - 2, unit edges; the robot starts at 0 and sweeps 1, 2, 1, 0, 1, 2 (T = 6).
    m = path_map([1, 1])
    res, (pol,), _ = run_script(m, [[1, 2, 1, 0, 1, 2]], steps=6, start_nodes=[0])
    # visits: node 0 at 4; node 1 at 1, 3, 5; node 2 at 2, 6
    assert res.intervals == [[4], [1, 2, 2], [2, 4]]
    # I(v) after step 3 for t = 1..6:  (1,0,1) (2,1,0) (3,0,1) (0,1,2) (1,0,3) (2,1,0)
    # sums 2+3+4+3+4+3 = 19 over 3 nodes and 6 steps
    assert res.metrics.agi == pytest.approx(19 / 18, abs=1e-12)
    assert res.metrics.worst_idleness == 4          # node 0 at t=4 and node 2 at t=6
    assert res.metrics.entropy == 0.0               # every interval in bin 0 of width 10
    assert res.metrics.mean_interval == pytest.approx(15 / 6)
    assert res.metrics.visits_per_node == [1, 3, 2]
    assert res.visits == [[1, 0, 1], [2, 0, 2], [3, 0, 1], [4, 0, 0], [5, 0, 1], [6, 0, 2]]
    # decisions at t = 0..5; none at T = 6
    assert [s[0] for s in pol.seen] == [0, 1, 2, 3, 4, 5] and res.decisions == 6
    assert res.start_nodes == [0]


def test_three_node_path_entropy_with_bin_width_2():
    m = path_map([1, 1])
    res, _, _ = run_script(m, [[1, 2, 1, 0, 1, 2]], steps=6, start_nodes=[0], bin_width=2)
    # node 1: [1,2,2] -> bins 0,1,1; node 2: [2,4] -> bins 1,2; node 0: one interval -> 0
    h1 = -(1 / 3 * np.log(1 / 3) + 2 / 3 * np.log(2 / 3))
    assert res.metrics.entropy == pytest.approx(h1 + np.log(2), abs=1e-12)


def test_node_never_visited_sets_worst_idleness():
    # 0 - 1 - 2; the robot shuttles 0 <-> 1 and never reaches 2 (T = 5).
    m = path_map([1, 1])
    res, _, _ = run_script(m, [[1, 0, 1, 0, 1]], steps=5, start_nodes=[0])
    assert res.intervals == [[2, 2], [1, 2, 2], []]
    # I: (1,0,1) (0,1,2) (1,0,3) (0,1,4) (1,0,5): 2+3+4+5+6 = 20
    assert res.metrics.agi == pytest.approx(20 / 15, abs=1e-12)
    assert res.metrics.worst_idleness == 5          # the open idleness of node 2, not an interval
    assert res.metrics.visits_per_node == [2, 3, 0]
    assert res.metrics.mean_interval == pytest.approx(9 / 5)


def test_two_robots_arriving_together_make_one_visit():
    m = path_map([1, 1])
    # both head for node 1 and arrive at t = 1; then robot 0 -> 0, robot 1 -> 2 (T = 2)
    res, pols, _ = run_script(m, [[1, 0], [1, 2]], steps=2, start_nodes=[0, 2])
    assert res.intervals == [[2], [1], [2]]
    assert res.metrics.visits_per_node == [1, 1, 1]
    # I: t=1 (1,0,1) -> 2/3; t=2 (0,1,0) -> 1/3
    assert res.metrics.agi == pytest.approx(0.5, abs=1e-12)
    assert res.metrics.worst_idleness == 2
    # the trace has every robot's arrival
    assert res.visits == [[1, 0, 1], [1, 1, 1], [2, 0, 0], [2, 1, 2]]
    # synchronous round at t = 1: robot 1 sees robot 0's fresh choice
    assert pols[0].seen[1] == (1, 1, [])
    assert pols[1].seen[1] == (1, 1, [(0, 0)])


def test_asynchronous_unequal_edges_by_hand():
    # 0 -2- 1 -3- 2; robot 0 shuttles 0 <-> 1, robot 1 shuttles 2 <-> 1; T = 9.
    m = path_map([2, 3])
    res, (p0, p1), _ = run_script(m, [[1, 0, 1, 0, 1], [1, 2, 1, 2]], steps=9, start_nodes=[0, 2])
    # robot 0 arrives 1@2, 0@4, 1@6, 0@8; robot 1 arrives 1@3, 2@6, 1@9
    assert res.visits == [[2, 0, 1], [3, 1, 1], [4, 0, 0], [6, 0, 1], [6, 1, 2], [8, 0, 0],
                          [9, 1, 1]]
    assert res.intervals == [[4, 4], [2, 1, 3, 3], [6]]
    # I after step 3, t=1..9: (1,1,1) (2,0,2) (3,0,3) (0,1,4) (1,2,5) (2,0,0) (3,1,1) (0,2,2)
    # (1,0,3): sums 3+4+6+5+8+2+5+4+4 = 41
    assert res.metrics.agi == pytest.approx(41 / 27, abs=1e-12)
    assert res.metrics.worst_idleness == 6
    assert res.metrics.mean_interval == pytest.approx(23 / 7)
    # asynchronous rounds: the buffer starts with the travelling robot and its target
    assert p0.seen == [(0, 0, []), (2, 1, [(1, 1)]), (4, 0, [(1, 2)]), (6, 1, []), (8, 0, [(1, 1)])]
    assert p1.seen == [(0, 2, [(0, 1)]), (3, 1, [(0, 0)]), (6, 2, [(0, 0)])]
    assert res.decisions == 8


def test_step_mode_waits_for_a_robot_without_a_target():
    # real-time stepping: the robot sits at its node until it gets a target
    m = path_map([2, 3])
    e = Engine(m, 1, steps=10, start_nodes=[0])
    assert e.step() == [] and e.step() == [] and e.t == 2
    e.assign(0, 1)
    assert e.step() == [] and e.step() == [0] and e.t == 4
    assert e.robot_node == [1] and e.deciding() == [0]
    metrics = e.metrics()
    assert metrics.visits_per_node == [0, 1, 0] and e.tracker.intervals[1] == [4]
    # I at t=1..4: (1,1,1) (2,2,2) (3,3,3) (4,0,4): 3+6+9+8 = 26 over 3 nodes, 4 steps
    assert metrics.agi == pytest.approx(26 / 12)


# -- no stay action, bad actions ----------------------------------------------------------------
@pytest.mark.parametrize("bad", [0, 2, 7, -1])
def test_decide_must_return_a_neighbour(bad):
    m = path_map([1, 1, 1])  # 0-1-2-3; the robot is at 0, whose only neighbour is 1
    e = Engine(m, 1, steps=5, start_nodes=[0])
    with pytest.raises(EngineError, match="not a neighbour"):
        run_episode(e, scripted(m, [[bad]]))


@pytest.mark.parametrize("bad", [1.7, 1.0, "1", True, None])
def test_decide_must_return_an_integer_node(bad):
    # not cast to an index: 1.7 had been taken as node 1, and None had been a TypeError
    m = path_map([1, 1, 1])
    e = Engine(m, 1, steps=5, start_nodes=[1])
    with pytest.raises(EngineError, match="not a patrol node index"):
        run_episode(e, scripted(m, [[bad]]))
    e.assign(0, np.int64(2))  # a numpy integer is an integer
    assert e.robot_target == [2]


@pytest.mark.parametrize("kwargs, word", [({"steps": 2.5}, "steps"), ({"steps": float("nan")}, "steps"),
                                          ({"steps": True}, "steps"), ({"seed": 1.5}, "seed"),
                                          ({"seed": "3"}, "seed")])
def test_engine_refuses_steps_and_seeds_that_are_not_integers(kwargs, word):
    with pytest.raises(EngineError, match=word):
        Engine(path_map([1]), 1, **{"steps": 5, **kwargs})


@pytest.mark.parametrize("robots", [1.0, True, "2"])
def test_a_team_size_that_is_not_an_integer_is_refused(robots):
    with pytest.raises(MapError, match="robots must be an integer"):
        Engine(path_map([1, 1]), robots, steps=5)


def test_travelling_robot_cannot_decide_and_lockstep_needs_every_decision():
    m = path_map([1, 1])
    e = Engine(m, 2, steps=5, start_nodes=[0, 2])
    e.assign(0, 1)
    with pytest.raises(EngineError, match="travelling"):
        e.assign(0, 1)
    with pytest.raises(EngineError, match="not decided"):
        e.advance()
    with pytest.raises(EngineError):
        e.assign(5, 1)


# -- start nodes --------------------------------------------------------------------------------
def test_given_start_nodes_are_used():
    m = load_map("grid")
    e = Engine(m, 3, seed=1, steps=10, start_nodes=[24, 0, 7])
    assert e.start_nodes == [24, 0, 7] and e.robot_node == [24, 0, 7]


@pytest.mark.parametrize("nodes, word", [([0, 0, 1], "distinct"), ([0, 1, 25], "patrol index"),
                                         ([0, -1, 2], "patrol index"), ([0, 1], "entries"),
                                         ([0, 1.7, 2], "integer"), ([0, True, 2], "integer")])
def test_bad_start_nodes(nodes, word):
    with pytest.raises(EngineError, match=word):
        Engine(load_map("grid"), 3, steps=10, start_nodes=nodes)


def test_seeded_start_nodes_distinct_in_range_deterministic_and_uniform():
    m = path_map([1] * 4)  # 5 patrol nodes
    draws = [Engine(m, 3, seed=s, steps=5).start_nodes for s in range(1500)]
    for d in draws:
        assert len(set(d)) == 3 and all(0 <= x < 5 for x in d)
    assert draws[:20] == [Engine(m, 3, seed=s, steps=5).start_nodes for s in range(20)]
    # uniform without replacement: every node is robot 0's start w.p. 1/5, in every set w.p. 3/5
    first = Counter(d[0] for d in draws)
    anywhere = Counter(x for d in draws for x in d)
    for v in range(5):
        assert abs(first[v] - 300) < 5 * np.sqrt(1500 * 0.2 * 0.8)
        assert abs(anywhere[v] - 900) < 5 * np.sqrt(1500 * 0.6 * 0.4)
    assert len({tuple(d) for d in draws}) == 60  # every ordered triple 5*4*3 shows up


def test_negative_seed_rejected():
    with pytest.raises(EngineError, match="seed"):
        Engine(path_map([1]), 1, seed=-1, steps=5)


def test_too_many_robots_rejected():
    with pytest.raises(MapError, match="fewer patrol nodes"):
        Engine(path_map([1]), 3, steps=5)


# -- decision order and the buffer ----------------------------------------------------------------
def recorded_run(m, robots, policy, seed, steps, order):
    log = []
    policies = [Recorder(make_policy(policy, m, r, robots, seed), log) for r in range(robots)]
    engine = Engine(m, robots, seed=seed, steps=steps, order=order)
    return run_episode(engine, policies, policy), log, engine


def rounds(log):
    out = {}
    for t, r, buf, target in log:
        out.setdefault(t, []).append((r, buf, target))
    return out


@pytest.mark.parametrize("order", ["id", "random"])
def test_buffer_is_travelling_robots_then_deciders_in_order(order):
    # irregular is asynchronous: most rounds have travelling robots in the buffer
    m = load_map("irregular")
    res, log, engine = recorded_run(m, 4, "greedy", seed=3, steps=400, order=order)
    targets = {}  # robot -> target it is heading to, as of the decisions seen so far
    saw_async = saw_unsorted = False
    for t, calls in sorted(rounds(log).items()):
        deciding = [r for r, _, _ in calls]
        if order == "id":
            assert deciding == sorted(deciding)
        saw_unsorted |= deciding != sorted(deciding)
        travelling = sorted(r for r in targets if r not in deciding)
        head = [(r, targets[r]) for r in travelling]
        for k, (r, buf, target) in enumerate(calls):
            # the fixed head, then the earlier deciders of this round with their choices
            assert buf == head + [(q, g) for q, _, g in calls[:k]]
        saw_async |= bool(head)
        for r, _, g in calls:
            targets[r] = g
    assert saw_async
    assert saw_unsorted == (order == "random")


def test_deciders_arrive_at_their_decision_time():
    m = load_map("irregular")
    log = []
    policies = [Recorder(make_policy("greedy", m, r, 4, 5), log) for r in range(4)]
    engine = Engine(m, 4, seed=5, steps=300, trace=True)
    res = run_episode(engine, policies)
    arrivals = Counter((t, r) for t, r, _ in res.visits)
    decisions = Counter((t, r) for t, r, _, _ in log if t > 0)
    # every arrival before T is followed by exactly one decision of that robot, and vice versa
    assert decisions == Counter({k: 1 for k in arrivals if k[0] < 300})


def test_random_order_is_a_seeded_permutation():
    a, b = DecisionOrder("random", 7), DecisionOrder("random", 7)
    seqs = [a.arrange([3, 0, 2, 1]) for _ in range(50)]
    assert seqs == [b.arrange([0, 1, 2, 3]) for _ in range(50)]
    assert all(sorted(s) == [0, 1, 2, 3] for s in seqs)
    assert len({tuple(s) for s in seqs}) > 10
    assert DecisionOrder("id", 7).arrange([3, 0, 2]) == [0, 2, 3]
    with pytest.raises(EngineError, match="order"):
        DecisionOrder("fifo", 0)


# -- determinism ----------------------------------------------------------------------------------
@pytest.mark.parametrize("policy", ["random", "greedy", "cbls", "cyclic"])
def test_same_seed_same_trajectory(policy):
    m = load_map("grid")

    def go(seed):
        e = Engine(m, 3, seed=seed, steps=600, trace=True, order="random")
        return run_episode(e, [make_policy(policy, m, r, 3, seed) for r in range(3)]).record()

    assert go(11) == go(11)
    assert go(11)["visits"] != go(12)["visits"]


# -- property test against the naive reference simulator -------------------------------------------
@st.composite
def small_maps(draw):
    """A random connected corridor graph: 2-6 patrol nodes, sometimes up to 3 waypoints,
    random lengths, a random spanning tree plus a few extra edges."""
    patrol = draw(st.integers(2, 6))
    waypoints = draw(st.integers(0, 3)) if draw(st.booleans()) else 0
    n = patrol + waypoints
    ids = draw(st.permutations(range(n)))
    is_patrol = {ids[i]: i < patrol for i in range(n)}
    edges = {}
    for i in range(1, n):  # random tree over the nodes
        j = draw(st.integers(0, i - 1))
        edges[frozenset((ids[i], ids[j]))] = draw(st.integers(1, 6))
    for _ in range(draw(st.integers(0, 4))):
        a, b = draw(st.integers(0, n - 1)), draw(st.integers(0, n - 1))
        if a != b:
            edges[frozenset((ids[a], ids[b]))] = draw(st.integers(1, 6))
    doc = {"nodes": {i: {"xy": [float(i), float(i % 3)], "patrol": is_patrol[i]} for i in range(n)},
           "edges": [[*sorted(k), w] for k, w in edges.items()]}
    try:
        return map_from_dict(doc)
    except MapError:  # a waypoint-only stub can leave a patrol node without action edges
        assume(False)


@settings(max_examples=120, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(m=small_maps(), data=st.data())
def test_engine_matches_naive_reference(m, data):
    robots = data.draw(st.integers(1, m.num_patrol), label="robots")
    steps = data.draw(st.integers(1, 60), label="steps")
    seed = data.draw(st.integers(0, 10_000), label="seed")
    policy = data.draw(st.sampled_from(["random", "greedy", "cbls"]), label="policy")
    order = data.draw(st.sampled_from(["id", "random"]), label="order")
    bin_width = data.draw(st.sampled_from([1, 2, 3, 10]), label="bin_width")
    given_starts = data.draw(st.booleans(), label="given_starts")
    starts = (data.draw(st.permutations(range(m.num_patrol)), label="starts")[:robots]
              if given_starts else None)

    engine = Engine(m, robots, seed=seed, steps=steps, start_nodes=starts, order=order,
                    trace=True, bin_width=bin_width)
    res = run_episode(engine, [make_policy(policy, m, r, robots, seed) for r in range(robots)])

    ref_starts = starts if given_starts else draw_start_nodes(m.num_patrol, robots, seed)
    ref_order = DecisionOrder(order, seed)
    ref = naive_run(m, [make_policy(policy, m, r, robots, seed) for r in range(robots)], steps,
                    ref_starts, ref_order.arrange, bin_width)

    assert res.start_nodes == list(ref_starts)
    assert res.visits == ref.visits
    assert res.intervals == ref.intervals
    assert res.metrics.agi == pytest.approx(ref.agi, abs=1e-9)
    assert res.metrics.entropy == pytest.approx(ref.entropy, abs=1e-9)
    assert res.metrics.worst_idleness == ref.worst_idleness
    assert res.metrics.visits_per_node == ref.visits_per_node
    if ref.mean_interval is None:
        assert res.metrics.mean_interval is None
    else:
        assert res.metrics.mean_interval == pytest.approx(ref.mean_interval, abs=1e-12)
    assert res.decisions == ref.decisions
