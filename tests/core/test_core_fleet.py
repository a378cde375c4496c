"""The fleet's ROS-free logic (patrol_sim.fleet, patrol_sim.kinematics) and the protocol's
`absent` robots, on small maps worked by hand."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from patrol_msgs_py.protocol import (DecisionRequest, RoundRequest, Snapshot, WireError, decode,
                                     encode, team_of)
from patrol_sim.fleet import (ACTIVE, APPROACH, LOST, WAITING, Fleet, StepClock, arrival_heading,
                              distinct_nearest_nodes, nearest_node, pose_problem)
from patrol_sim.kinematics import CorridorGraph, KinematicRobot, MotionGate, parse_faults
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


def test_on_motion_robots_stay_through_silence_and_recover_by_goal_timeouts():
    """AMCL-like robots: one latched pose each and then silence. Robot 0 (latched, auto) is never
    lost by silence, before the start or after; its goal, aborted by its navigator (it stands
    where it was), is resent after 2 x 1 s, then dropped after 2 x 1 s more, and it decides again
    from its last known node. Robot 1 streams (not latched): silence for 1 s loses it."""
    m = line_map()
    f = Fleet(m, 2, step_duration=0.1, steps=0, arrival_radius=0.5, pose_timeout=1.0,
              goal_timeout_factor=2.0, goal_timeout_min=0.5)
    f.pose(0, 0.1, 0.0, now=5.0, latched=True)   # localised before the fleet node started
    f.pose(1, 20.0, 0.0, now=5.0)
    assert f.robots[0].on_motion and not f.robots[1].on_motion
    assert f.take_log() == [("info", "robot 0: latched poses (AMCL-like, published on motion only): "
                                     "silence does not make it lost")]
    f.pose(1, 20.0, 0.0, now=9.5)   # robot 1 keeps streaming; robot 0 says nothing for 5 s
    f.tick(10.0)
    assert f.missing_at_start() == [] and f.counts.lost == 0
    f.start(now=10.0)               # policy nodes came late: still a full team
    assert f.deciding() == [0, 1]
    assert f.assign(0, 1, now=10.0) is None  # 10 steps = 1 s: due at 12.0
    f.take_goals()
    f.tick(11.5)                    # robot 1 silent since 9.5 s: lost at 10.5 s+; robot 0 not
    assert [s.status for s in f.robots] == [ACTIVE, LOST]
    f.tick(12.0)
    assert f.counts.resends == 0    # due at 12.0, not yet overdue
    f.tick(12.05)
    (g,) = f.take_goals()
    assert (g.kind, g.node, f.robots[0].deadline) == ("resend", 1, pytest.approx(14.05))
    f.tick(14.0)
    assert f.counts.dropped_goals == 0
    f.tick(14.1)                    # still no pose: the resend was aborted too
    assert f.counts.dropped_goals == 1 and f.deciding() == [0] and f.robots[0].node == 0
    assert [e["event"] for e in f.events] == ["lost", "resent", "dropped_goal"]
    assert f.counts.lost == 1 and f.snapshot().absent == [1]
    # its next goal is taken: it moves, AMCL publishes, the arrival is seen
    assert f.assign(0, 1, now=14.1) is None
    f.pose(0, 5.0, 0.0, now=14.6, latched=True)
    f.pose(0, 9.8, 0.0, now=15.1, latched=True)
    f.tick(15.2)
    assert f.counts.arrivals == 1 and f.robots[0].node == 1 and f.deciding() == [0]


def test_pose_sources_continuous_on_motion_and_lose():
    m = line_map()
    # continuous: a latched pose changes nothing, silence loses the robot (before the start too)
    f = Fleet(m, 1, 0.1, pose_timeout=1.0, pose_source="continuous")
    f.pose(0, 0.0, 0.0, now=1.0, latched=True)
    f.tick(2.01)
    assert not f.robots[0].on_motion and f.robots[0].status == LOST
    assert f.missing_at_start() == ["robot 0: poses stopped"]
    # on_motion: every robot, latched or not
    f = Fleet(m, 2, 0.1, pose_timeout=1.0, pose_source="on_motion")
    f.pose(0, 0.0, 0.0, now=1.0)
    f.pose(1, 20.0, 0.0, now=1.0)
    f.tick(100.0)
    assert [s.status for s in f.robots] == [ACTIVE, ACTIVE] and f.counts.lost == 0
    # the adapter's word: robot 1's pose publisher left; it rejoins with its next pose
    f.lose(1, "no publisher of its poses is left in the ROS graph")
    f.lose(1, "again")              # lost already: nothing more
    assert f.robots[1].status == LOST and f.counts.lost == 1
    assert f.missing_at_start() == ["robot 1: lost, waiting for its next pose"]
    assert f.take_log()[-1] == ("warn", "robot 1: no publisher of its poses is left in the ROS graph "
                                        "at t=0: it leaves the team until its poses return")
    f.pose(1, 19.8, 0.0, now=101.0)
    assert f.robots[1].status == ACTIVE and f.counts.rejoined == 1
    g = Fleet(m, 1, 0.1)
    g.lose(0, "gone")               # no pose yet: nothing to lose
    assert g.robots[0].status == WAITING and g.counts.lost == 0
    with pytest.raises(ValueError, match="pose_source must be one of auto, continuous, on_motion"):
        Fleet(m, 1, 0.1, pose_source="sometimes")


def test_motion_gate_publishes_like_amcl():
    gate = MotionGate()              # 0.25 m, 0.2 rad
    assert gate.due(0.0, 0.0, 0.0)   # the first pose
    assert not gate.due(0.0, 0.0, 0.0) and not gate.due(0.2, 0.1, 0.15)  # 0.22 m, 0.15 rad
    assert gate.due(0.26, 0.0, 0.0)  # 0.26 m from the last one published
    assert not gate.due(0.45, 0.0, 0.0)  # 0.19 m from (0.26, 0): the counting restarts there
    assert gate.due(0.26, 0.0, 0.21)  # a turn of 0.21 rad in place
    gate = MotionGate()
    gate.due(5.0, 5.0, 3.1)
    assert not gate.due(5.0, 5.0, -3.1)  # 0.083 rad across +-pi
    assert gate.due(5.0, 5.0, -2.9)      # 0.28 rad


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


def test_an_arrival_is_a_visit_and_a_decision_at_its_steps_boundary():
    """DESIGN.md section 4: a robot that arrives during step t is applied at t's boundary and
    decides in t's round, seeing its visit; one round per step. Steps of 1 s from 10.0 s."""
    f = Fleet(line_map(), 1, step_duration=1.0, trace=True)
    f.pose(0, 0.0, 0.0, now=9.0)
    f.start(now=10.0)
    first = f.take_round()
    assert (first.t, first.deciding) == (0, [0]) and f.take_round() is None  # one round in step 0
    assert f.assign(0, 1, now=10.0) is None
    f.take_goals()
    f.pose(0, 10.0, 0.0, now=10.3)   # at node 1 0.3 s into step 1
    assert f.deciding() == [] and f.counts.arrivals == 0
    assert f.assign(0, 2, now=10.3) == "robot 0 is no longer deciding (active)"
    snap = f.snapshot()              # until the boundary it is still on its way to node 1
    assert (snap.robot_target, snap.last_visit[1]) == ([1], 0) and snap.robot_remaining[0] >= 1
    f.pose(0, 10.1, 0.0, now=10.6)   # more poses at the node: the same arrival, not a second one
    assert f.tick(10.5) == [] and f.visits == []  # still step 0
    assert f.tick(11.0) == [(1, [1, 0, 1])]  # the boundary of step 1: the visit is in its idleness
    assert f.visits == [[1, 0, 1]] and f.counts.arrivals == 1
    snap = f.take_round()
    assert (snap.t, snap.deciding, snap.robot_node, snap.last_visit[1]) == (1, [0], [1], 1)
    assert f.assign(0, 2, now=11.0) is None and f.robots[0].depart_step == 1
    assert f.take_round() is None    # step 1 had its round
    # a fast robot: at node 2 0.1 s later, still in step 2 -- it waits for step 2's boundary
    f.pose(0, 20.0, 0.0, now=11.1)
    assert f.deciding() == [] and f.tick(11.9) == [] and f.take_round() is None
    assert f.tick(12.0) == [(2, [2, 1, 0])] and f.take_round().deciding == [0]
    # seen just after a boundary its tick has published already: the next step's visit
    assert f.assign(0, 1, now=12.0) is None
    f.pose(0, 10.0, 0.0, now=12.0)
    assert f.tick(12.5) == [] and f.tick(13.0) == [(3, [3, 0, 1])] and f.visits[-1] == [3, 0, 1]


def test_start_nodes_are_distinct_closest_pairs_first():
    """Robots whose nearest patrol node is the same one get distinct start nodes, once every
    robot has a pose: the closest (robot, node) pair first, ties in robot-id order."""
    m = line_map()                   # patrol nodes at x = 0, 10, 20
    # robot 1 stands 0.2 m from node 1; robots 0 and 2 are 1 m from it and 9 m from nodes 0, 2
    assert distinct_nearest_nodes(m, [(9.0, 0.0), (10.2, 0.0), (11.0, 0.0)]) == [0, 1, 2]
    # equally far from nodes 0 and 1: robot 0 first
    assert distinct_nearest_nodes(m, [(5.0, 0.0), (5.0, 0.0)]) == [0, 1]
    f = Fleet(m, 2, step_duration=0.1, pose_timeout=1.0)
    f.pose(0, 0.4, 0.0, now=1.0)     # nearest node 0 ...
    assert f.take_goals() == [] and f.missing_at_start() == ["robot 1: no pose yet"]
    f.pose(1, 0.1, 0.0, now=1.2)     # ... but robot 1 is closer to it: robot 0 goes to node 1
    assert [s.status for s in f.robots] == [APPROACH, ACTIVE] and [s.node for s in f.robots] == [1, 0]
    (g,) = f.take_goals()
    assert (g.robot, g.node, g.kind) == (0, 1, "approach")
    # lost before the start, robot 0 comes back where it started: still sent to node 1, not 0
    f.pose(1, 0.1, 0.0, now=2.1)
    f.tick(2.3)
    assert f.robots[0].status == LOST
    f.pose(0, 0.4, 0.0, now=2.5)
    f.pose(1, 0.1, 0.0, now=2.5)
    assert f.robots[0].status == APPROACH and f.take_goals()[0].node == 1
    # its approach not reached after a resend: it is sent to node 1 again
    for now in (4.0, 6.5, 9.4):      # due at 2.5 + 3 x 0.96 s, then 6.5 + 2.88 s
        f.pose(0, 0.4, 0.0, now=now)
        f.pose(1, 0.1, 0.0, now=now)
        f.tick(now)
    assert f.counts.dropped_goals == 1 and [g.node for g in f.take_goals()] == [1, 1]
    f.pose(0, 9.8, 0.0, now=9.5)
    assert f.missing_at_start() == [] and f.start(now=10.0) == [1, 0]


def test_nothing_is_counted_after_the_run():
    """T = 1 step of 1 s: an arrival seen 20 ms after T, a robot that goes silent and a goal
    overdue after T are none of the run's: no arrival, no loss, no resend."""
    f = Fleet(line_map(), 1, step_duration=1.0, steps=1, pose_timeout=2.0, trace=True)
    f.pose(0, 0.0, 0.0, now=0.0)
    f.start(now=0.0)
    assert f.assign(0, 1, now=0.0) is None   # due in 3 x 10 s
    f.take_goals()
    f.pose(0, 10.0, 0.0, now=1.02)           # in step 2, after T
    f.tick(30.0)
    assert f.done and f.t == 1
    f.tick(100.0)                            # silent for 99 s, goal overdue since 30 s
    f.pose(0, 10.0, 0.0, now=100.5)
    f.drop_pose("wrong_frame")
    assert f.take_goals() == [] and f.events == [] and f.visits == []
    assert f.counts.as_dict() == {"goals_sent": 1, "arrivals": 0, "resends": 0, "dropped_goals": 0,
                                  "lost": 0, "rejoined": 0, "dropped_poses": {"non_finite": 0,
                                                                              "wrong_frame": 0,
                                                                              "unknown_robot": 0}}
    # an arrival just before T is the run's; a stopped (unbounded) run counts nothing after stop
    f = Fleet(line_map(), 1, step_duration=1.0, steps=1, trace=True)
    f.pose(0, 0.0, 0.0, now=0.0)
    f.start(now=0.0)
    f.assign(0, 1, now=0.0)
    f.pose(0, 10.0, 0.0, now=0.98)
    f.tick(1.0)
    assert f.visits == [[1, 0, 1]] and f.counts.arrivals == 1
    f = Fleet(line_map(), 1, step_duration=1.0, pose_timeout=2.0)
    f.pose(0, 0.0, 0.0, now=0.0)
    f.start(now=0.0)
    f.tick(1.0)
    f.stop()
    assert f.done and f.tick(10.0) == [] and f.counts.lost == 0 and f.take_round() is None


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
    assert parse_faults("1:abort:2:2", 2) == [(1, "abort", 2, 2.0)]
    assert parse_faults("", 3) == []
    for text, why in (("1:silent:2", "ROBOT:KIND:AFTER:SECONDS"), ("x:silent:2:1", "ROBOT:KIND"),
                      ("5:silent:1:0", "robot 5 is not in 0..1"), ("0:explode:1:0", "silent, stall or abort"),
                      ("0:stall:-1:0", ">= 0"), ("0:stall:1:inf", ">= 0")):
        with pytest.raises(ValueError, match=why):
            parse_faults(text, 2)
