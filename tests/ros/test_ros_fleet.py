"""The fleet node with stand-in robots: real processes over DDS (fake_robots, fleet_node,
coordinator, policy nodes, metrics node), checked against the offline run, the stand-ins' own
arrival logs and what a test peer hears on the robots' topics. Fast steps (0.1 s) and robots at
the map's pace keep each run to seconds."""

from __future__ import annotations

import json
import math
import re
import signal
import time

import numpy as np
import pytest

from ros_support import read_results, wait_for

from patrol_sim.fleet import arrival_heading, nearest_node
from patrol_sim.maps import load_map

STEP = 0.1   # seconds per step


def start_fleet(stack, tmp_path, robots, duration, policy="greedy", fleet=None, fake=None,
                exit_after_run=True, goal_log=None):
    """Stand-ins + fleet node + coordinator + policy nodes + metrics node. -> (results path,
    arrivals path, metrics process, fleet process). With a GoalLog the metrics node, which the
    run waits for, starts only once the log hears the fleet node's goal topics: goals are not
    latched, so a log matched late would miss the first ones."""
    out, arrivals = tmp_path / "run.json", tmp_path / "arrivals.json"
    stack.team(robots, policy=policy)
    stack.node("coordinator")
    stack.node("fake", **{"map": "grid", "robots": robots, "step_duration": STEP, "pose_rate": 50.0,
                          "arrivals_output": str(arrivals), **(fake or {})})
    node = stack.node("fleet", **{"map": "grid", "robots": robots, "step_duration": STEP,
                                  "duration": duration, "trace": True, **(fleet or {})})
    if goal_log is not None:
        goal_log.wait_matched(stack)
    metrics = stack.node("metrics", output=str(out), exit_after_run=exit_after_run)
    return out, arrivals, metrics, node


def stop_and_read_arrivals(stack, arrivals_path) -> dict[int, list[int]]:
    """Stop the stand-ins (they write their arrival log on the way out) -> robot -> node list."""
    fake = next(p for p in stack.procs if p.label.startswith("fake"))
    assert fake.stop() == 0, fake.output()
    per_robot: dict[int, list[int]] = {}
    for r, node, _t in json.loads(arrivals_path.read_text())["arrivals"]:
        per_robot.setdefault(r, []).append(node)
    return per_robot


def visits_by_robot(visits) -> dict[int, list[int]]:
    out: dict[int, list[int]] = {}
    for _t, r, v in visits:
        out.setdefault(r, []).append(v)
    return out


def visit_times_from_intervals(intervals) -> set[tuple[int, int]]:
    """(t, node) of every visit the metrics node counted (its intervals are the gaps)."""
    return {(int(t), v) for v, iv in enumerate(intervals) for t in np.cumsum(iv)}


class GoalLog:
    """Every goal the fleet node sends, per robot, as (patrol node, yaw)."""

    def __init__(self, peer, patrol_map, robots):
        from geometry_msgs.msg import PoseStamped

        from patrol_msgs_py.ros import qos

        self.map, self.peer = patrol_map, peer
        self.goals: dict[int, list[tuple[int, float, float]]] = {r: [] for r in range(robots)}
        self.subscriptions = [
            peer.node.create_subscription(PoseStamped, f"/robot_{r}/goal_pose",
                                          lambda m, r=r: self._on(r, m), qos.LATCHED_READER)
            for r in range(robots)]

    def wait_matched(self, stack, timeout: float = 60.0):
        """Until every goal subscription is matched with a publisher (the fleet node's)."""
        self.peer.spin_until(lambda: all(s.get_publisher_count() >= 1 for s in self.subscriptions),
                             timeout, "the fleet node's goal topics", stack)

    def _on(self, r, msg):
        k, dist = nearest_node(self.map, msg.pose.position.x, msg.pose.position.y)
        assert dist < 1e-6 and msg.header.frame_id == "map", (msg.pose.position, msg.header.frame_id)
        q = msg.pose.orientation
        self.goals[r].append((k, 2 * math.atan2(q.z, q.w), time.monotonic()))


@pytest.mark.timeout(150)
def test_fleet_run_goals_visits_and_agi_against_offline(stack, tmp_path, peer):
    """cyclic on grid, 3 stand-ins at the map's pace: every goal is an action-graph neighbour of
    the node before it and faces along the corridor; the visits in the results are the stand-ins'
    arrivals, robot by robot; each robot's sequence of nodes is the offline run's; AGI is the
    offline run's plus the time lost to reporting and deciding at each node (a few %)."""
    from patrol_sim.engine import Engine, draw_start_nodes, run_episode
    from patrol_sim.policy import make_policy

    grid, n, steps = load_map("grid"), 3, 150
    goals = GoalLog(peer, grid, n)
    out, arrivals, metrics, _fleet = start_fleet(stack, tmp_path, n, steps * STEP, policy="cyclic",
                                                 goal_log=goals)
    peer.spin_until(out.exists, 90, "the results file", stack)
    peer.spin(0.5)
    assert metrics.wait(timeout=15) == 0, metrics.output()  # exit_after_run: it ends by itself
    res = read_results(out)
    fake = stop_and_read_arrivals(stack, arrivals)
    fleet = res["fleet"]
    start = res["start_nodes"]
    assert start == draw_start_nodes(grid.num_patrol, n, 0)  # the stand-ins' own start nodes
    assert res["steps"] == steps and fleet["resends"] == fleet["dropped_goals"] == fleet["lost"] == 0

    # goals: from the start node on, each one a neighbour of the one before, facing along the
    # corridor's last segment
    for r in range(n):
        nodes = [start[r]] + [k for k, _, _ in goals.goals[r]]
        assert len(nodes) > 5
        for (u, v), (_, yaw, _) in zip(zip(nodes, nodes[1:]), goals.goals[r]):
            assert grid.is_neighbour(u, v), (r, u, v)
            assert math.isclose(math.cos(yaw - arrival_heading(grid, u, v)), 1.0, abs_tol=1e-6)
    assert sum(len(g) for g in goals.goals.values()) == fleet["goals_sent"]

    # visits = the stand-ins' arrivals, robot by robot (one more at the end: after T)
    by_robot = visits_by_robot(fleet["visits"])
    for r in range(n):
        assert fake[r][:len(by_robot[r])] == by_robot[r] and len(fake[r]) - len(by_robot[r]) <= 1
    assert fleet["arrivals"] == len(fleet["visits"])
    # ... and the metrics node counted exactly those (t, node) visits
    assert visit_times_from_intervals(res["intervals"]) == {(t, v) for t, _, v in fleet["visits"]}

    # cyclic decides the same whatever the timing: each robot's nodes are the offline run's
    engine = Engine(grid, n, seed=0, steps=steps, start_nodes=start, trace=True)
    ref = run_episode(engine, [make_policy("cyclic", grid, r, n, 0, {}) for r in range(n)])
    offline = visits_by_robot(ref.visits)
    for r in range(n):
        k = min(len(offline[r]), len(by_robot[r]))
        assert k >= len(offline[r]) - 2 and by_robot[r][:k] == offline[r][:k]
    # AGI: finite, never below the offline run's (a real robot only loses time: at each node it
    # waits for its pose to be seen and its decision to come), and within 15 % of it
    assert math.isfinite(res["agi"])
    print(f"fleet AGI {res['agi']:.3f}, offline {ref.metrics.agi:.3f} "
          f"({100 * (res['agi'] / ref.metrics.agi - 1):+.1f} %)")
    assert ref.metrics.agi - 0.5 <= res["agi"] <= 1.15 * ref.metrics.agi, (res["agi"], ref.metrics.agi)


@pytest.mark.timeout(150)
def test_silent_robot_is_left_out_and_rejoins(stack, tmp_path, peer):
    """Robot 1 stops publishing poses for 3 s after its 2nd arrival: after pose_timeout it leaves
    the rounds and the buffer (rounds list it absent, nobody asks it), the others go on visiting,
    and it rejoins at its nearest node when its poses return."""
    from std_msgs.msg import String

    from patrol_msgs_py import names
    from patrol_msgs_py.protocol import parse
    from patrol_msgs_py.ros import qos

    rounds, asked = [], []

    def on_round(msg):
        kind, body = parse(msg.data)
        rounds.append(body["obs"])

    def on_request(msg):
        asked.append(json.loads(msg.data)["obs"]["t"])

    peer.node.create_subscription(String, names.ROUND, on_round, qos.PROTOCOL)
    peer.node.create_subscription(String, names.decision_request_topic(1), on_request, qos.PROTOCOL)
    out, arrivals, _metrics, _fleet = start_fleet(
        stack, tmp_path, 3, 10.0, fleet={"pose_timeout": 0.5}, fake={"faults": "1:silent:2:3.0"})
    peer.spin_until(out.exists, 90, "the results file", stack)
    res = read_results(out)
    fleet = res["fleet"]
    assert (fleet["lost"], fleet["rejoined"]) == (1, 1), fleet
    events = {(e["robot"], e["event"]): e["t"] for e in fleet["events"]}
    lost, back = events[(1, "lost")], events[(1, "rejoined")]
    # 3 s of silence minus the 0.5 s timeout, in steps of 0.1 s (timer and pose-rate slack)
    assert 20 <= back - lost <= 32, (lost, back)
    visits = fleet["visits"]
    assert not [v for v in visits if v[1] == 1 and lost < v[0] < back]
    others = [v for v in visits if v[1] != 1 and lost < v[0] < back]
    assert len(others) >= 3  # the others kept patrolling
    assert [v for v in visits if v[1] == 1 and v[0] > back]  # and robot 1 patrols again
    during = [o for o in rounds if lost < o["t"] < back]
    assert during and all(o.get("absent") == [1] for o in during)
    assert not [t for t in asked if lost < t < back]
    assert all("absent" not in o for o in rounds if o["t"] < lost)


@pytest.mark.timeout(150)
def test_stalled_robot_goal_is_resent_then_dropped_and_it_decides_again(stack, tmp_path, peer):
    """Robot 0 stops moving (it still reports its pose) after its first arrival: its next goal
    is resent once after goal_timeout_factor x its edge's 0.9 s, then dropped, and the robot
    decides again from its nearest node (where it stands): a new goal, a neighbour of that node."""
    grid = load_map("grid")
    goals = GoalLog(peer, grid, 3)
    out, arrivals, _metrics, _fleet = start_fleet(
        stack, tmp_path, 3, 8.0, fleet={"goal_timeout_factor": 1.5, "goal_timeout_min": 0.2},
        fake={"faults": "0:stall:1:0"}, goal_log=goals)
    peer.spin_until(out.exists, 90, "the results file", stack)
    fleet = read_results(out)["fleet"]
    assert fleet["resends"] >= 1 and fleet["dropped_goals"] >= 1, fleet
    ev = [e for e in fleet["events"] if e["robot"] == 0]
    first_resend = next(i for i, e in enumerate(ev) if e["event"] == "resent")
    drop = ev[first_resend + 1]
    assert drop["event"] == "dropped_goal" and drop["node"] == ev[first_resend]["node"]
    assert drop["t"] - ev[first_resend]["t"] >= 13  # 1.5 x 0.9 s, in steps of 0.1 s
    # the goal log: the stalled goal twice (sent, resent), then a new goal from where it stands
    g0 = [k for k, _, _ in goals.goals[0]]
    stuck_at = [v for _, r, v in fleet["visits"] if r == 0][0]
    i = g0.index(drop["node"])
    assert g0[i + 1] == drop["node"]  # the resend: the same goal
    assert len(g0) > i + 2 and grid.is_neighbour(stuck_at, g0[i + 2])
    assert [v for v in fleet["visits"] if v[1] != 0]  # the others went on


@pytest.mark.timeout(150)
def test_bad_poses_are_dropped_and_counted(stack, tmp_path, peer):
    """Odometry poses: NaN, another frame, and a robot outside the team (/robot_5) are dropped
    and counted, and the run completes with the stand-ins' arrivals only."""
    from nav_msgs.msg import Odometry

    from patrol_msgs_py.ros import qos

    pubs = {t: peer.node.create_publisher(Odometry, t, qos.LATEST)
            for t in ("/robot_0/odom", "/robot_1/odom", "/robot_5/odom")}
    grid = load_map("grid")
    out, arrivals, _metrics, _fleet = start_fleet(
        stack, tmp_path, 2, 8.0, fleet={"pose_type": "Odometry", "pose_topic": "odom"},
        fake={"pose_type": "Odometry", "pose_topic": "odom"})
    fleet_proc = next(p for p in stack.procs if p.label.startswith("fleet"))
    wait_for(lambda: "starting the run" in fleet_proc.output(), 60, "the run to start", stack)

    def odom(frame, x, y):
        m = Odometry()
        m.header.frame_id = frame
        m.pose.pose.position.x, m.pose.pose.position.y = x, y
        m.pose.pose.orientation.w = 1.0
        return m

    x, y = grid.coords[5]  # a patrol node: were these applied, they could count as visits
    sent = 5
    peer.spin_until(lambda: all(pubs[t].get_subscription_count() >= 1 for t in ("/robot_0/odom", "/robot_1/odom")),
                    20, "the fleet node's pose readers", stack)
    peer.spin(0.5)
    for _ in range(sent):
        pubs["/robot_0/odom"].publish(odom("map", math.nan, y))
        pubs["/robot_1/odom"].publish(odom("odom", x, y))
        peer.spin(0.05)
    end = time.monotonic() + 3.0   # the fleet node finds /robot_5 by a graph scan every 2 s
    while time.monotonic() < end:
        pubs["/robot_5/odom"].publish(odom("map", x, y))
        peer.spin(0.1)
    peer.spin_until(out.exists, 60, "the results file", stack)
    res = read_results(out)
    dropped = res["fleet"]["dropped_poses"]
    assert dropped["non_finite"] == sent and dropped["wrong_frame"] == sent, dropped
    assert dropped["unknown_robot"] >= 1
    assert res["steps"] == 80 and res["fleet"]["lost"] == 0
    fake = stop_and_read_arrivals(stack, arrivals)
    by_robot = visits_by_robot(res["fleet"]["visits"])
    for r in range(2):
        assert fake[r][:len(by_robot[r])] == by_robot[r] and len(fake[r]) - len(by_robot[r]) <= 1
    text = fleet_proc.output()
    assert "dropped a message on /robot_0/odom: robot 0: a value is NaN or infinite" in text
    assert "robot 1: frame 'odom', expected 'map'" in text and "/robot_5/odom: unknown robot" in text


@pytest.mark.timeout(150)
def test_use_sim_time_idleness_follows_the_simulated_clock(stack, tmp_path, peer):
    """With use_sim_time the fleet node's steps come from /clock: published here at 4x real time
    from t = 1000 s, then held still for 1.5 s, then on again. Steps advance 4x faster than the
    wall clock, not at all while the clock is held, and T = duration / step_duration exactly."""
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float32MultiArray

    from patrol_msgs_py import names
    from patrol_msgs_py.protocol import parse_idleness_label
    from patrol_msgs_py.ros import qos

    from geometry_msgs.msg import PoseArray

    steps_seen: list[tuple[float, int, float]] = []  # (wall, step, sim time when it arrived)
    sim = [1000.0]
    pose_stamps: list[tuple[float, float]] = []  # (stamp, sim time when it arrived)
    pub_clock = peer.node.create_publisher(Clock, names.CLOCK, qos.LATEST)
    peer.node.create_subscription(
        Float32MultiArray, names.IDLENESS,
        lambda m: steps_seen.append((time.monotonic(), parse_idleness_label(m.layout.dim[0].label), sim[0])),
        qos.STEP_STREAM)
    peer.node.create_subscription(
        PoseArray, names.ROBOT_POSES,
        lambda m: pose_stamps.append((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, sim[0])),
        qos.LATEST)

    def clock_for(wall_s: float, speed: float):
        end = time.monotonic() + wall_s
        while time.monotonic() < end:
            sim[0] += 0.01 * speed
            s = int(round(sim[0] * 1e9))
            pub_clock.publish(Clock(clock=Time(sec=s // 10**9, nanosec=s % 10**9)))
            peer.spin(0.01)

    out, arrivals, _metrics, _fleet = start_fleet(
        stack, tmp_path, 1, 12.0, fleet={"use_sim_time": True}, fake={"use_sim_time": True})
    fleet_proc = next(p for p in stack.procs if p.label.startswith("fleet"))
    deadline = time.monotonic() + 60
    while "starting the run" not in fleet_proc.output():
        assert time.monotonic() < deadline, stack.logs()
        clock_for(0.2, 1.0)   # real time until the run starts
    clock_for(1.0, 4.0)
    hold = time.monotonic()
    clock_for(1.5, 0.0)       # the simulated clock stands still
    held = [s for s in steps_seen if hold + 0.3 < s[0] < hold + 1.5]
    clock_for(3.0, 4.0)
    peer.spin_until(out.exists, 30, "the results file", stack)
    assert not held, held[:3]
    fast = [(w, t) for w, t, _ in steps_seen if t > 5]
    (w0, t0), (w1, t1) = fast[0], fast[-1]
    wall = (w1 - w0) - 1.5  # minus the hold
    assert (t1 - t0) * STEP >= 2.5 * wall, (t1 - t0, wall)  # 4x real time, with slack for load
    # each step arrived no earlier than the simulated clock reached it (t0 + t x 0.1 s)
    start_sim = next(s for w, t, s in steps_seen if t == 0)
    assert all(t * STEP <= s - start_sim + 0.2 for _, t, s in steps_seen)
    assert read_results(out)["steps"] == 120
    # the poses for RViz carry the ROS clock's time (here /clock's, from 1000 s), not sim time
    assert pose_stamps and all(1000.0 <= stamp <= arrived + 0.05 for stamp, arrived in pose_stamps)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("poses", [[], ["--pose-mode", "amcl", "--pose-source", "on_motion", "--verbose"]],
                         ids=["continuous", "amcl"])
def test_patrol_launch_world_fleet_with_stand_ins(stack, tmp_path, poses):
    """The one command: stand-ins, fleet node and the rest; progress, final metrics and the
    fleet's counts; run.json with them; exit status 0. Also with stand-ins that publish as AMCL
    does and a fleet node told so: nobody lost, nothing resent."""
    from ros_support import BIN

    out = tmp_path / "out"
    proc = stack.command("launch", [BIN / "patrol", "launch", "--world", "fleet", "--fake-robots",
                                    "--map", "grid", "--robots", "2", "--duration", "6",
                                    "--step-duration", "0.1", "--out", out, *poses])
    assert proc.wait(timeout=90) == 0, proc.output()
    text = proc.output()
    res = read_results(out / "run.json")
    visits = sum(len(iv) for iv in res["intervals"])  # (two robots arriving together: one visit)
    assert res["steps"] == 60 and res["fleet"]["arrivals"] >= visits >= 6
    assert "fleet: 6 s in steps of 0.1 s, stand-in robots" in text
    if poses:  # the nodes were given them (their start-up lines, shown by --verbose)
        assert "poses amcl;" in text and "source on_motion) on /robot_0/amcl_pose" in text, text
    assert f"final metrics: AGI {res['agi']:.3f}" in text
    f = res["fleet"]
    assert (f"fleet: {f['goals_sent']} goals sent, {f['arrivals']} arrivals, 0 resent, 0 dropped goals, "
            "0 lost, 0 rejoined; dropped poses: non finite 0, wrong frame 0, unknown robot 0") in text


@pytest.mark.timeout(120)
def test_an_interrupted_fleet_run_keeps_the_fleets_counts(stack, tmp_path):
    """Ctrl-C mid-run stops every node at once; the metrics node waits a moment for the fleet
    node's end status, so the results of the steps done keep the fleet's counts. (Before it
    did, about one run in four lost them: 1 of 4 here, 0 of 8 since.)"""
    from ros_support import BIN

    out = tmp_path / "out"
    proc = stack.command("launch", [BIN / "patrol", "launch", "--world", "fleet", "--fake-robots",
                                    "--map", "grid", "--robots", "2", "--duration", "60",
                                    "--step-duration", "0.1", "--out", out])
    wait_for(lambda: re.search(r"t = \d+/600", proc.output()), 90, "a tenth of the run", stack)
    proc.signal(signal.SIGINT)
    assert proc.wait(timeout=30) == 130, proc.output()
    res = read_results(out / "run.json")
    assert 60 <= res["steps"] < 600
    assert res["fleet"]["goals_sent"] >= 2, res.get("fleet")
    assert "fleet: " in proc.output() and "goals sent" in proc.output()


def start_amcl_like_fakes(stack, tmp_path, peer, robots, **fake):
    """fake_robots in pose_mode amcl (as Nav2 robots: latched amcl_pose, published on motion
    only; goal_pose read volatile, as bt_navigator reads it), waited for until every robot is
    localised, i.e. its latched first pose is there. -> (arrivals path, poses heard per robot)."""
    from geometry_msgs.msg import PoseWithCovarianceStamped

    from patrol_msgs_py.ros import qos

    arrivals = tmp_path / "arrivals.json"
    heard: dict[int, list[tuple[float, float]]] = {r: [] for r in range(robots)}
    for r in range(robots):
        peer.node.create_subscription(
            PoseWithCovarianceStamped, f"/robot_{r}/amcl_pose",
            lambda m, r=r: heard[r].append((m.pose.pose.position.x, m.pose.pose.position.y)),
            qos.POSE_LATCHED)
    proc = stack.node("fake", **{"map": "grid", "robots": robots, "step_duration": STEP, "pose_rate": 50.0,
                                 "pose_mode": "amcl", "arrivals_output": str(arrivals), **fake})
    peer.spin_until(lambda: all(heard.values()) or not proc.alive(), 60, "the stand-ins' first poses", stack)
    assert proc.alive(), proc.output()
    return arrivals, heard


@pytest.mark.timeout(150)
def test_amcl_like_robots_localised_before_the_fleet_node_and_policy_nodes_late(stack, tmp_path, peer):
    """Nav2's usual order: the robots are up and localised (AMCL has published its one latched
    pose each; standing, they publish no more) before the fleet node starts, 1 m off their start
    nodes; the policy nodes come after several pose_timeouts. The fleet node gets each latched
    pose, sends each robot to its start node through the volatile goal readers, starts, and the
    run completes: every goal got through (no resend), nobody was lost, the visits are the
    stand-ins' arrivals robot by robot."""
    from patrol_sim.engine import draw_start_nodes

    grid, n, steps = load_map("grid"), 2, 30
    out = tmp_path / "run.json"
    stack.node("coordinator")
    metrics = stack.node("metrics", output=str(out), exit_after_run=True)
    arrivals, heard = start_amcl_like_fakes(stack, tmp_path, peer, n, start_offset=1.0)
    start = draw_start_nodes(grid.num_patrol, n, 0)
    peer.spin(0.5)
    for r in range(n):  # one pose each, and nothing more while they stand
        assert heard[r] == [pytest.approx((grid.coords[start[r]][0] + 1.0, grid.coords[start[r]][1]))], heard
    fleet_proc = stack.node("fleet", map="grid", robots=n, step_duration=STEP, duration=steps * STEP,
                            trace=True, pose_timeout=0.5)
    wait_for(lambda: "every robot is at its start node" in fleet_proc.output(), 60,
             "the robots at their start nodes", stack)
    time.sleep(1.2)  # more than two pose_timeouts of standing robots before any policy node
    stack.team(n, policy="cyclic")
    peer.spin_until(out.exists, 90, "the results file", stack)
    assert metrics.wait(timeout=15) == 0, metrics.output()
    res = read_results(out)
    fake = stop_and_read_arrivals(stack, arrivals)
    fleet = res["fleet"]
    assert res["steps"] == steps and res["start_nodes"] == start
    assert (fleet["lost"], fleet["resends"], fleet["dropped_goals"]) == (0, 0, 0), fleet
    assert fleet["goals_sent"] == fleet["decisions"] + n  # the approaches, then one per decision
    by_robot = visits_by_robot(fleet["visits"])
    for r in range(n):
        assert fake[r][0] == start[r]  # the approach, before t = 0: no visit
        assert len(by_robot[r]) >= 2 and fake[r][1:1 + len(by_robot[r])] == by_robot[r], (fake, by_robot)
    text = fleet_proc.output()
    assert all(f"robot {r}: latched poses (AMCL-like" in text for r in range(n))
    assert "no pose for" not in text


@pytest.mark.timeout(150)
def test_amcl_like_robot_whose_goals_are_aborted_is_recovered_by_the_goal_timeouts(stack, tmp_path, peer):
    """AMCL-like stand-ins, every node started at once (whether the robots are localised before
    or after the fleet node is up is left to chance); robot 1 aborts every goal it gets in the
    2 s after its 1st arrival, standing at that node and so publishing nothing. It is not lost:
    its goal is resent after 1.5 x the edge's 0.9 s (aborted again), dropped after as long
    again, and the robot decides again from the node it stands at; that goal is taken and it
    patrols on."""
    grid, n = load_map("grid"), 3
    out, arrivals, _metrics, _fleet = start_fleet(
        stack, tmp_path, n, 6.0, policy="cyclic", fleet={"goal_timeout_factor": 1.5, "goal_timeout_min": 0.2},
        fake={"pose_mode": "amcl", "faults": "1:abort:1:2.0"})
    peer.spin_until(out.exists, 90, "the results file", stack)
    fleet = read_results(out)["fleet"]
    fake_proc = next(p for p in stack.procs if p.label.startswith("fake"))
    assert fake_proc.stop() == 0, fake_proc.output()
    aborted = json.loads(arrivals.read_text())["aborted"]
    assert (fleet["lost"], fleet["rejoined"]) == (0, 0), fleet
    ev = [e for e in fleet["events"] if e["robot"] == 1]
    assert [e["event"] for e in ev] == ["resent", "dropped_goal"], fleet["events"]
    resent, drop = ev
    assert drop["node"] == resent["node"] and drop["t"] - resent["t"] >= 13  # 1.5 x 0.9 s
    # the stand-in aborted exactly that goal and its resend
    assert [(r, k) for r, k, _ in aborted] == [(1, drop["node"])] * 2, aborted
    visits1 = [(t, v) for t, r, v in fleet["visits"] if r == 1]
    stood_at = visits1[0][1]
    after = [v for t, v in visits1 if t > drop["t"]]
    assert after and grid.is_neighbour(stood_at, after[0])  # it decided again from where it stood
    assert [v for v in fleet["visits"] if v[1] != 1 and v[0] > resent["t"]]  # the others went on


class PeerRobots:
    """Robots played by the test peer: a latched pose on /robot_<r>/amcl_pose (as AMCL publishes
    it), and a goal reader on /robot_<r>/goal_pose that answers each goal with a latched pose at
    the goal (the robot got there at once)."""

    def __init__(self, peer, robots):
        from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped

        from patrol_msgs_py.ros import qos

        self.goals: dict[int, list[tuple[float, float]]] = {r: [] for r in range(robots)}
        self.pubs = [peer.node.create_publisher(PoseWithCovarianceStamped, f"/robot_{r}/amcl_pose",
                                                qos.AMCL_POSE) for r in range(robots)]
        self.subs = [peer.node.create_subscription(PoseStamped, f"/robot_{r}/goal_pose",
                                                   lambda m, r=r: self._on_goal(r, m), qos.PROTOCOL)
                     for r in range(robots)]

    def publish(self, r, x, y):
        from geometry_msgs.msg import PoseWithCovarianceStamped

        m = PoseWithCovarianceStamped()
        m.header.frame_id = "map"
        m.pose.pose.position.x, m.pose.pose.position.y = float(x), float(y)
        m.pose.pose.orientation.w = 1.0
        self.pubs[r].publish(m)

    def _on_goal(self, r, msg):
        self.goals[r].append((msg.pose.position.x, msg.pose.position.y))
        self.publish(r, msg.pose.position.x, msg.pose.position.y)

    def matched(self) -> bool:
        """Every pose topic has the fleet node's readers (two: volatile and latched)."""
        return all(p.get_subscription_count() >= 2 for p in self.pubs)


@pytest.mark.timeout(120)
def test_latched_pose_heard_before_the_first_clock_is_placed_once_the_clock_starts(stack, peer):
    """use_sim_time, robot 0 localised before anything else: AMCL's one latched pose reaches the
    fleet node while /clock has not started. The fleet node keeps it: once /clock starts, the
    robot is at its start node and the run description goes out."""
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock

    from patrol_msgs_py import names
    from patrol_msgs_py.ros import qos

    grid = load_map("grid")
    robots = PeerRobots(peer, 1)
    robots.publish(0, *grid.coords[3])  # once
    fleet = stack.node("fleet", map="grid", robots=1, step_duration=STEP, use_sim_time=True,
                       wait_for_metrics=False)
    peer.spin_until(robots.matched, 30, "the fleet node's pose readers", stack)
    peer.spin(1.5)                      # the latched pose is in; still no /clock
    assert "every robot is at its start node" not in fleet.output()
    pub_clock = peer.node.create_publisher(Clock, names.CLOCK, qos.LATEST)
    sim, end = 1000.0, time.monotonic() + 15
    while "every robot is at its start node" not in fleet.output():
        assert time.monotonic() < end, fleet.output()
        sim += 0.05
        pub_clock.publish(Clock(clock=Time(sec=int(sim), nanosec=int(round(sim % 1 * 1e9)) % 10**9)))
        peer.spin(0.05)
    assert "every robot is at its start node [3]" in fleet.output()
    assert robots.goals[0] == []        # it stood at node 3: no approach


@pytest.mark.timeout(120)
def test_robots_nearest_the_same_patrol_node_start_at_distinct_ones(stack, peer):
    """Robots 0 and 1 localised 0.3 m either side of patrol node 0 (both within arrival_radius
    of it): robot 0 (the tie goes to the lower id) starts there, robot 1 is sent to the nearest
    other patrol node, and the run description names two distinct start nodes."""
    grid = load_map("grid")
    x, y = grid.coords[0]
    robots = PeerRobots(peer, 2)
    robots.publish(0, x - 0.3, y)
    robots.publish(1, x + 0.3, y)
    fleet = stack.node("fleet", map="grid", robots=2, step_duration=STEP, wait_for_metrics=False)
    peer.spin_until(lambda: "every robot is at its start node" in fleet.output(), 60,
                    "the robots at their start nodes", stack)
    d = np.hypot(grid.coords[:, 0] - (x + 0.3), grid.coords[:, 1] - y)
    d[0] = np.inf
    other = int(np.argmin(d))
    assert f"every robot is at its start node [0, {other}]" in fleet.output(), fleet.output()
    assert robots.goals[0] == [] and robots.goals[1] == [pytest.approx(tuple(grid.coords[other]))]


@pytest.mark.timeout(150)
def test_a_fast_robot_visits_and_decides_once_per_step_at_its_boundary(stack, tmp_path, peer):
    """A stand-in at 45 m/s reaches its next node well within a step of 0.5 s: it waits there for
    the step's boundary, where its visit is applied, and decides in that step's round, which
    sees the visit (DESIGN.md section 4). One round per step, one visit per step."""
    from std_msgs.msg import String

    from patrol_msgs_py import names
    from patrol_msgs_py.protocol import parse
    from patrol_msgs_py.ros import qos

    rounds = []
    peer.node.create_subscription(String, names.ROUND, lambda m: rounds.append(parse(m.data)[1]["obs"]),
                                  qos.PROTOCOL)
    steps = 16
    out, _arrivals, metrics, _fleet = start_fleet(stack, tmp_path, 1, steps * 0.5, policy="cyclic",
                                                  fleet={"step_duration": 0.5}, fake={"speed": 45.0})
    peer.spin_until(out.exists, 90, "the results file", stack)
    peer.spin(0.5)
    res = read_results(out)
    fleet = res["fleet"]
    visits = fleet["visits"]
    assert res["steps"] == steps and len(visits) >= steps - 2, visits
    times = [t for t, _, _ in visits]
    assert times == sorted(set(times)), visits          # at most one visit per step
    assert fleet["decisions"] <= steps and fleet["arrivals"] == len(visits)
    by_t = {o["t"]: o for o in rounds}
    assert len(by_t) == len(rounds), [o["t"] for o in rounds]  # one round per step
    # this test's subscriber misses the rounds sent before discovery matched it (they are
    # volatile; a second or two on a loaded machine): from the first round it heard on, it hears
    # every one, and each visit of those steps is checked
    first = min(by_t)
    heard = [(t, r, v) for t, r, v in visits if first <= t < steps]
    assert len(heard) >= 6 and all(t in by_t for t, _, _ in heard), (visits, sorted(by_t))
    for t, r, v in heard:
        o = by_t[t]                                    # it decided in the round of its step ...
        assert o["robot_node"][r] == v and o["robot_target"][r] == -1
        assert o["last_visit"][v] == t                 # ... seeing its visit
