"""The fleet's ROS-free logic (patrol_sim.fleet, patrol_sim.kinematics) and the protocol's
`absent` robots, on small maps worked by hand."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from patrol_msgs_py.protocol import (DecisionRequest, RoundRequest, Snapshot, WireError, decode,
                                     encode, team_of)
from patrol_sim.fleet import (ACTIVE, APPROACH, LOST, Fleet, StepClock, arrival_heading,
                              nearest_node, pose_problem)
from patrol_sim.kinematics import CorridorGraph, KinematicRobot, parse_faults
from patrol_sim.maps import load_map, map_from_dict


def line_map():
    """Patrol nodes 0 - 1 - 2 on the x axis, 10 m and 10 steps apart."""
    return map_from_dict({"name": "line", "nodes": {0: [0, 0], 1: [10, 0], 2: [20, 0]},
                          "edges": [[0, 1], [1, 2]]})


# -- time ----------------------------------------------------------------------------------------
def test_step_clock_cuts_seconds_into_steps():
    c = StepClock(0.1)
    assert c.step_at(5.0) == 0  # not started
    c.start(100.0)
    assert [c.step_at(x) for x in (100.0, 100.0999, 100.1, 100.25, 130.0)] == [0, 0, 1, 2, 300]
    assert c.step_at(99.0) == 0  # a clock that went back holds still
    with pytest.raises(ValueError):
        StepClock(0.0)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.01, 5.0), st.floats(0.0, 1e4), st.integers(0, 10**5))
def test_step_k_starts_exactly_at_k_step_durations(d, t0, k):
    c = StepClock(d)
    c.start(t0)
    assert c.step_at(t0 + k * d) == k
    assert c.step_at(t0 + (k + 0.5) * d) == k


# -- geometry ------------------------------------------------------------------------------------
def test_nearest_node_and_arrival_heading():
    grid = load_map("grid")
    k, dist = nearest_node(grid, 14.2, 0.3)  # node id 1 is at (14, 0)
    assert grid.patrol_ids[k] == 1 and math.isclose(dist, math.hypot(0.2, 0.3))
    irregular = load_map("irregular")
    # patrol ids 1 (20, 0) and 6 (13, 12) are joined through waypoint 7 (20, 12): the robot
    # arrives at 6 heading west, at 1 heading south
    u, v = irregular.index_of[1], irregular.index_of[6]
    assert irregular.action_edges[(u, v)].corridor == (1, 7, 6)
    assert math.isclose(arrival_heading(irregular, u, v), math.pi)
    assert math.isclose(arrival_heading(irregular, v, u), -math.pi / 2)
    assert pose_problem("map", "map", [1.0, 2.0, 0, 0, 0, 0, 1]) is None
    assert pose_problem("map", "map", [1.0, math.nan]) == "non_finite"
    assert pose_problem("map", "map", [math.inf, 0.0]) == "non_finite"
    assert pose_problem("odom", "map", [1.0, 2.0]) == "wrong_frame"


# -- the fleet, worked by hand ---------------------------------------------------------------------
def test_fleet_start_arrival_lost_rejoin_and_goal_timeouts():
    m = line_map()
    f = Fleet(m, 2, step_duration=0.1, steps=0, arrival_radius=0.5, pose_timeout=1.0,
              goal_timeout_factor=2.0, goal_timeout_min=0.5, trace=True)
    # start: robot 0 is 0.2 m from node 0 (there); robot 1 is 3 m off node 2 (sent there first)
    f.pose(0, 0.2, 0.0, now=9.0)
    f.pose(1, 20.0, 3.0, now=9.0)
    assert f.robots[0].status == ACTIVE and f.robots[1].status == APPROACH
    (g,) = f.take_goals()
    assert (g.robot, g.node, g.x, g.y, g.kind) == (1, 2, 20.0, 0.0, "approach")
    assert math.isclose(g.yaw, -math.pi / 2)
    assert f.missing_at_start() == ["robot 1: driving to its start node 2"]
    f.pose(1, 20.0, 0.4, now=9.5)
    assert f.missing_at_start() == [] and f.counts.arrivals == 0  # no visit before t = 0
    assert f.start(now=10.0) == [0, 2] and f.deciding() == [0, 1]

    # decisions at t = 0: both to node 1 (10 steps = 1 s away; goals due in 2 x 1 s)
    assert f.assign(0, 1, now=10.0) is None and f.assign(1, 1, now=10.0) is None
    g0, g1 = f.take_goals()
    assert (g0.node, g0.x, g0.yaw, g1.yaw) == (1, 10.0, 0.0, math.pi)
    assert f.robots[0].deadline == 12.0 and f.assign(0, 2, 10.0) == "robot 0 is no longer deciding (active)"
    # robot 0 comes within 0.5 m of node 1 at 10.95 s: a visit in step 10 (9.5 steps in)
    f.pose(0, 9.6, 0.0, now=10.95)
    f.pose(1, 15.0, 0.0, now=10.95)
    steps = f.tick(10.95)
    assert [t for t, _ in steps] == list(range(1, 10)) and steps[-1][1] == [9, 9, 9]
    assert f.tick(11.0) == [(10, [10, 0, 10])]
    assert f.visits == [[10, 0, 1]] and f.visit_counts == [0, 1, 0]
    snap = f.snapshot()
    assert (snap.t, snap.robot_node, snap.robot_target, snap.robot_remaining, snap.absent) == \
        (10, [1, 2], [-1, 1], [0, 1], [])
    assert snap.deciding == [0]

    # robot 1's poses stop (last at 10.95 s): lost after 1 s, out of the rounds and the buffer
    f.assign(0, 0, now=11.0)          # robot 0's next goal, due at 11.0 + 2.0
    f.take_goals()
    f.pose(0, 10.0, 0.0, now=12.0)    # robot 0 stalls at node 1 but keeps reporting
    f.tick(12.0)
    assert f.robots[1].status == LOST and f.counts.lost == 1
    assert f.events[-1] == {"t": 20, "robot": 1, "event": "lost"}
    snap = f.snapshot()
    assert snap.absent == [1] and snap.robot_target == [0, -1] and snap.deciding == []
    assert snap.travelling_buffer() == [(0, 0)]

    # robot 0's goal is overdue at 13.0 s: resent once (due again in 2 s), then dropped
    f.pose(0, 10.0, 0.0, now=13.1)
    f.tick(13.1)
    (resend,) = f.take_goals()
    assert (resend.kind, resend.node, f.counts.resends) == ("resend", 0, 1)
    f.pose(0, 10.0, 0.0, now=15.0)
    f.tick(15.0)
    assert f.counts.dropped_goals == 0  # 13.1 + 2.0 not passed yet
    f.pose(0, 10.2, 0.0, now=15.2)
    f.tick(15.2)
    assert f.counts.dropped_goals == 1 and f.deciding() == [0]
    assert f.robots[0].node == 1  # it decides again from its nearest node
    assert [e["event"] for e in f.events] == ["lost", "resent", "dropped_goal"]

    # robot 1 reports again 1 m from node 2: it rejoins there, driving to it first (a visit)
    f.pose(1, 19.0, 0.0, now=15.5)
    assert f.counts.rejoined == 1 and f.robots[1].status == APPROACH
    assert f.take_goals()[0].kind == "approach" and 1 in f.snapshot().absent
    f.pose(1, 20.0, 0.1, now=15.61)
    f.tick(15.75)
    assert f.visits[-1] == [57, 1, 2] and f.robots[1].status == ACTIVE
    assert f.counts.as_dict() == {"goals_sent": 5, "arrivals": 2, "resends": 1, "dropped_goals": 1,
                                  "lost": 1, "rejoined": 1, "dropped_poses": {"non_finite": 0,
                                                                              "wrong_frame": 0,
                                                                              "unknown_robot": 0}}


def test_fleet_ends_at_T_and_merges_simultaneous_arrivals():
    m = line_map()
    f = Fleet(m, 2, step_duration=1.0, steps=12, arrival_radius=0.5)
    f.pose(0, 0.0, 0.0, 0.0)
    f.pose(1, 20.0, 0.0, 0.0)
    f.start(0.0)
    f.assign(0, 1, 0.0)
    f.assign(1, 1, 0.0)
    f.pose(0, 9.9, 0.0, 9.5)   # both reach node 1 within step 10: one visit
    f.pose(1, 10.1, 0.0, 9.7)
    f.tick(10.0)
    assert f.tracker.intervals[1] == [10] and f.counts.arrivals == 2
    f.pose(0, 9.9, 0.0, 30.0)
    f.pose(1, 10.1, 0.0, 30.0)
    f.tick(30.0)
    assert f.t == 12 and f.done


def test_fleet_rejects_decisions_it_cannot_apply():
    f = Fleet(line_map(), 1, 0.1)
    f.pose(0, 0.0, 0.0, 1.0)
    f.start(1.0)
    assert f.assign(0, 2, 1.0) == "robot 0: node 2 is not a neighbour of node 0"
    assert f.take_goals() == [] and f.decisions == 0


# -- protocol: absent robots -----------------------------------------------------------------------
def test_snapshot_absent_robots_travel_and_are_checked():
    m = line_map()
    team = team_of(m, 3)
    snap = Snapshot(4, [0, 1, 2], [0, 1, 1], [0, 1, 2], [1, -1, -1], [3, 0, 0], absent=[2])
    back = decode(encode(RoundRequest("s", 1, snap)), RoundRequest, team).snapshot
    assert back == snap and back.deciding == [1] and back.travelling_buffer() == [(0, 1)]
    plain = Snapshot(4, [0, 1, 2], [0, 1, 1], [0, 1, 2], [1, -1, -1], [3, 0, 0])
    assert '"absent"' not in encode(RoundRequest("s", 1, plain))  # the simulator's, unchanged
    assert plain.deciding == [1, 2]
    for absent, why in (([0], "robot 0 is absent but travels to 1"), ([1, 1], "distinct"),
                        ([3], "distinct robot ids 0..2"), ("2", "distinct")):
        text = encode(RoundRequest("s", 1, plain)).replace('"robot_remaining"', f'"absent":{absent!r},"robot_remaining"'.replace("'", '"'))
        with pytest.raises(WireError, match=why):
            decode(text, RoundRequest, team)
    with pytest.raises(WireError, match="robot 2 is absent"):
        decode(encode(DecisionRequest("s", 1, 2, snap, [(0, 1)])), DecisionRequest, team)


# -- stand-in kinematics --------------------------------------------------------------------------
def drive(robot, dt=0.01, limit=100.0):
    t = 0.0
    while robot.moving and t < limit:
        robot.advance(dt)
        t += dt
    return t


def test_stand_ins_drive_corridors_at_the_maps_pace():
    irregular = load_map("irregular")
    c = CorridorGraph(irregular, step_duration=0.1)
    # 1 -> 6 through waypoint 7: 12 + 7 = 19 steps = 1.9 s; it passes (20, 12)
    r = KinematicRobot(c, 20.0, 0.0)
    r.set_goal(6)
    r.advance(1.2)  # the first corridor edge, 12 steps
    assert r.xy == pytest.approx((20.0, 12.0)) and r.moving
    assert drive(r) == pytest.approx(0.7, abs=0.011) and r.xy == (13.0, 12.0)
    # a fixed speed instead: 19 m at 2 m/s
    r = KinematicRobot(CorridorGraph(irregular, 0.1, speed=2.0), 20.0, 0.0)
    r.set_goal(6)
    assert drive(r) == pytest.approx(9.5, abs=0.011)


def test_stand_ins_turn_back_when_that_is_faster_and_start_off_the_graph():
    m = line_map()
    c = CorridorGraph(m, step_duration=0.1)  # 10 m per second
    r = KinematicRobot(c, 0.0, 0.0)
    r.set_goal(2)
    r.advance(0.3)
    assert r.xy == pytest.approx((3.0, 0.0))
    r.set_goal(0)                 # back is 3 m, on is 7 m + 20 m
    assert drive(r) == pytest.approx(0.3, abs=0.011) and r.xy == (0.0, 0.0)
    r = KinematicRobot(c, 13.0, 4.0)  # off the graph: straight to the nearest node first
    assert r.prev is None
    r.set_goal(2)
    assert drive(r) == pytest.approx((5.0 + 10.0) / 10.0, abs=0.011) and r.xy == (20.0, 0.0)


def test_fault_specs():
    assert parse_faults("1:silent:2:3.5; 0:stall:0:0", 2) == [(1, "silent", 2, 3.5), (0, "stall", 0, 0.0)]
    assert parse_faults("", 3) == []
    for text, why in (("1:silent:2", "ROBOT:KIND:AFTER:SECONDS"), ("x:silent:2:1", "ROBOT:KIND"),
                      ("5:silent:1:0", "robot 5 is not in 0..1"), ("0:explode:1:0", "silent or stall"),
                      ("0:stall:-1:0", ">= 0"), ("0:stall:1:inf", ">= 0")):
        with pytest.raises(ValueError, match=why):
            parse_faults(text, 2)
