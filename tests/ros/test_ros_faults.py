"""Start order, bad messages, a killed policy node, SIGINT mid-run and a live policy swap — each
with real node processes over DDS, checked against the offline run where the run must equal it."""

from __future__ import annotations

import json
import re
import signal
import time

import pytest

from ros_support import (BIN, assert_same_run, offline, read_results, wait_for)

from patrol_msgs_py import names
from patrol_msgs_py.protocol import (Decision, DecisionRequest, JointAction, Ready, RoundRequest,
                                     RunInfo, Snapshot, WireError, decode, encode, map_document,
                                     team_of)


@pytest.mark.timeout(120)
def test_any_start_order_gives_the_offline_run(stack, tmp_path):
    """Policy nodes first, then the coordinator, the simulator, and the metrics node last: the run
    still starts only when everyone is there, and equals the offline one (asynchronous map)."""
    out = tmp_path / "run.json"
    stack.team(4, policy="cbls")
    time.sleep(1.0)
    stack.node("coordinator")
    time.sleep(0.5)
    sim = stack.node("sim", map="irregular", robots=4, steps=600, seed=5)
    time.sleep(2.0)
    assert "starting the run" not in sim.output()  # it waits for the metrics node
    stack.node("metrics", output=str(out))
    wait_for(out.exists, 60, "the results file", stack)
    assert_same_run(read_results(out), offline("irregular", 4, "cbls", 5, 600))


class Injector:
    """Publishes only invalid messages on every topic the nodes subscribe to: malformed JSON,
    wrong schema version, wrong sizes, NaN, unknown robots, non-neighbour targets, stale rounds
    and steps. On each round it sees it fires one volley aimed at that round."""

    def __init__(self, peer, patrol_map, robots):
        from std_msgs.msg import Float32MultiArray, String

        from patrol_msgs_py.ros import qos
        from patrol_msgs_py.ros.codecs import idleness_msg

        self.String, self.idleness_msg = String, idleness_msg
        self.map, self.n = patrol_map, robots
        self.team = team_of(patrol_map, robots)
        node = peer.node
        self.pubs = {t: node.create_publisher(String, t, qos.PROTOCOL)
                     for t in (names.ROUND, names.DECISIONS, names.JOINT_ACTION, names.SIM_STATUS)}
        for t in (names.MAP, names.READY):
            self.pubs[t] = node.create_publisher(String, t, qos.LATCHED)
        for r in range(robots):
            t = names.decision_request_topic(r)
            self.pubs[t] = node.create_publisher(String, t, qos.PROTOCOL)
        self.pub_idle = node.create_publisher(Float32MultiArray, names.IDLENESS, qos.STEP_STREAM)
        node.create_subscription(String, names.ROUND, self.on_round, qos.PROTOCOL)
        node.create_subscription(Float32MultiArray, names.IDLENESS, self.on_idleness, qos.STEP_STREAM)
        self.last_step = -1
        self.volleys = 0
        self.rounds_seen = 0
        self.horizon = None  # the run's T, once the test knows it

    def text(self, topic, data):
        self.pubs[topic].publish(self.String(data=data))

    def generic(self):
        """Garbage every String topic gets."""
        for topic in self.pubs:
            self.text(topic, "{not json")
            self.text(topic, json.dumps({"v": 99, "kind": "round", "session": "x"}))
            self.text(topic, "[1, 2, 3]")
        self.text(names.READY, json.dumps({"v": 1, "kind": "ready", "session": "s", "role": "pilot"}))
        self.text(names.READY, json.dumps({"v": 1, "kind": "ready", "session": "s", "role": "policy",
                                           "robot": 99, "policy": "x", "params": {}, "order": ""}))
        bad_map = {"name": "bad", "nodes": {"0": [0, 0], "1": [1, 0]}, "edges": [[0, 0]]}
        self.text(names.MAP, json.dumps({"v": 1, "kind": "run", "session": "bad", "map": bad_map,
                                         "robots": 1, "seed": 0, "steps": 5, "start_nodes": [0],
                                         "rate": 0.0, "step_duration": 1.0}))
        self.text(names.SIM_STATUS, json.dumps({"v": 1, "kind": "sim_status", "session": "x",
                                                "state": "exploded", "t": 1, "decisions": 0}))
        m = self.map.num_patrol
        for vals, label_t in (([1.0] * (m + 3), 5), ([float("nan")] * m, 5), ([-1.0] * m, 5),
                              ([0.5] * m, 5)):
            self.pub_idle.publish(self.idleness_msg(label_t, vals))
        msg = self.idleness_msg(5, [0.0] * m)
        msg.layout.dim[0].label = "step five"
        self.pub_idle.publish(msg)

    def on_idleness(self, msg):
        try:
            step = int(msg.layout.dim[0].label[2:])
        except (ValueError, IndexError):
            return
        if self.horizon is None or step <= self.horizon:  # not its own step past T
            self.last_step = max(self.last_step, step)

    def on_round(self, msg):
        try:
            req = decode(msg.data, RoundRequest, self.team)
        except WireError:
            return  # one of ours
        self.rounds_seen += 1
        if req.round < 2 or req.round % 7:
            return
        self.volleys += 1
        s, sess, k = req.snapshot, req.session, req.round
        deciding = s.deciding
        r0 = deciding[0]
        # rounds: stale id, wrong sizes
        self.text(names.ROUND, encode(RoundRequest(sess, k - 1, s)))
        bad = Snapshot(s.t, s.last_visit[:-1], s.visit_counts, s.robot_node, s.robot_target,
                       s.robot_remaining)
        self.text(names.ROUND, encode(RoundRequest(sess, k + 1, bad)))
        # a snapshot whose travelling robot heads for a node that is not a neighbour of its own
        far = next(v for v in range(self.map.num_patrol)
                   if v != s.robot_node[r0] and not self.map.is_neighbour(s.robot_node[r0], v))
        astray = Snapshot(s.t, s.last_visit, s.visit_counts, s.robot_node,
                          [far if r == r0 else g for r, g in enumerate(s.robot_target)],
                          [3 if r == r0 else x for r, x in enumerate(s.robot_remaining)])
        self.text(names.ROUND, encode(RoundRequest(sess, k + 1, astray)))
        if len(deciding) > 1:
            self.text(names.decision_request_topic(deciding[1]),
                      encode(DecisionRequest(sess, k + 1, deciding[1], astray, [])))
        # decisions: unknown robot, non-neighbour target, stale round, NaN target
        self.text(names.DECISIONS, encode(Decision(sess, k, 99, 0)))
        self.text(names.DECISIONS, encode(Decision(sess, k, r0, s.robot_node[r0])))
        self.text(names.DECISIONS, encode(Decision(sess, k - 1, r0, self.map.neighbours[s.robot_node[r0]][0])))
        self.text(names.DECISIONS, encode(Decision(sess, k, r0, 0)).replace('"target":0', '"target":NaN'))
        # joint actions: non-neighbour targets for this round, stale round
        self.text(names.JOINT_ACTION, encode(JointAction(sess, k, s.t, [(r, s.robot_node[r]) for r in deciding])))
        self.text(names.JOINT_ACTION, encode(JointAction(
            sess, k - 1, s.t, [(r, self.map.neighbours[s.robot_node[r]][0]) for r in deciding])))
        # requests: another robot's request on robot r0's topic, a travelling robot, round 0 again
        topic = names.decision_request_topic(r0)
        other = (r0 + 1) % self.n
        self.text(topic, encode(DecisionRequest(sess, k, other, s, [])))
        travelling = [r for r in range(self.n) if s.robot_target[r] >= 0]
        if travelling:
            self.text(topic, encode(DecisionRequest(sess, k, travelling[0], s, [])))
        self.text(topic, encode(DecisionRequest(sess, 0, r0, s, [])))
        wrong = json.loads(encode(DecisionRequest(sess, k, r0, s, [])))
        wrong["obs"]["robot_node"] = wrong["obs"]["robot_node"] + [0]
        self.text(topic, json.dumps(wrong))
        # ready and status of this run with unknown robots / states
        self.text(names.READY, encode(Ready(sess, "policy", 99, "greedy")))
        self.text(names.SIM_STATUS, json.dumps({"v": 1, "kind": "sim_status", "session": sess,
                                                "state": "running", "t": -4, "decisions": 0}))
        # idleness: a stale step, wrong size, NaN
        m = self.map.num_patrol
        if self.last_step > 1:
            self.pub_idle.publish(self.idleness_msg(self.last_step - 1, [1.0] * m))
        self.pub_idle.publish(self.idleness_msg(s.t, [1.0] * (m - 1)))
        self.pub_idle.publish(self.idleness_msg(s.t, [float("nan")] * m))
        if self.horizon:  # a well-formed step past T: counted, it would end the run's count
            self.pub_idle.publish(self.idleness_msg(self.horizon + 1, [0.0] * m))
        self.generic()


@pytest.mark.timeout(150)
def test_bad_messages_are_dropped_and_the_run_is_unchanged(stack, tmp_path, peer):
    from patrol_sim.maps import load_map

    steps = 12000
    out = tmp_path / "run.json"
    inj = Injector(peer, load_map("grid"), 3)
    inj.horizon = steps
    peer.spin(1.0)
    own_idleness_readers = inj.pub_idle.get_subscription_count()  # the injector's own, if counted
    inj.generic()  # before the run: every node sees garbage first
    team = stack.team(3, policy="cbls")
    coord = stack.node("coordinator")
    metrics = stack.node("metrics", output=str(out))
    # Wait until discovery has matched the injector with every node it must reach (3 policy
    # nodes, coordinator and metrics on the map topic, each policy node on its request topic,
    # metrics on idleness), or its volleys may land nowhere on a slow machine. Its round
    # subscription can only match the sim once the sim is up, and the run starts at once, so
    # the run must outlast that: 12000 steps, a few seconds (5000, 1.5–2.5 s, were once all over
    # before the injector saw a round; starting the sim first instead let the metrics node miss
    # the injector for a whole run once).
    requests = [inj.pubs[names.decision_request_topic(r)] for r in range(3)]
    peer.spin_until(lambda: inj.pubs[names.MAP].get_subscription_count() >= 5
                    and all(p.get_subscription_count() >= 1 for p in requests)
                    and inj.pub_idle.get_subscription_count() > own_idleness_readers, 60,
                    "the nodes to match the injector", stack)
    inj.generic()
    sim = stack.node("sim", map="grid", robots=3, steps=steps, seed=2)
    peer.spin_until(out.exists, 90, "the results file", stack)
    assert inj.volleys >= 5, f"only {inj.volleys} volleys were fired ({inj.rounds_seen} rounds seen)"
    assert_same_run(read_results(out), offline("grid", 3, "cbls", 2, steps))
    for proc, topics in [(sim, [names.READY, names.JOINT_ACTION]),
                         (coord, [names.MAP, names.READY, names.ROUND, names.DECISIONS]),
                         (metrics, [names.MAP, names.READY, names.IDLENESS, names.SIM_STATUS]),
                         (team[0], [names.MAP, names.decision_request_topic(0)])]:
        log = proc.output()
        for topic in topics:
            assert f"dropped a message on {topic}:" in log, f"{proc.label}: no drop logged on {topic}\n{log[-3000:]}"
        assert "Traceback" not in log
    # reasons that do not depend on when a volley lands in a round
    coord_log, sim_log, metrics_log = coord.output(), sim.output(), metrics.output()
    assert "not a neighbour of node" in coord_log and "stale round" in coord_log
    assert "'robot' = 99 out of range" in coord_log and "schema version 99" in coord_log
    assert any("not a neighbour of node" in p.output() for p in team)
    assert "stale round" in sim_log or "not a neighbour" in sim_log
    for reason in ("layout size", "is not an integer in", "stale step", "'t=<step>'",
                   f"step {steps + 1} is past the run's horizon T = {steps}"):
        assert reason in metrics_log, reason
    assert all(p.alive() for p in stack.procs)


@pytest.mark.timeout(150)
def test_latched_runs_no_node_could_follow_and_odd_step_labels_are_dropped(stack, tmp_path, peer):
    """Run descriptions latched on /patrol/map before any node starts (a negative seed, which
    numpy refuses; more robots than patrol nodes; start nodes off the map) reach every node that
    starts later: each drops them, and the real run that follows equals the offline one. An
    idleness label whose step is not ASCII digits ('t=²') sent during the run is dropped."""
    from std_msgs.msg import Float32MultiArray, String

    from patrol_msgs_py.ros import qos
    from patrol_msgs_py.ros.codecs import idleness_msg
    from patrol_sim.maps import load_map

    grid = load_map("grid")
    base = json.loads(encode(RunInfo("x", map_document(grid), 3, 4, 100, [0, 5, 9], 0.0, 1.0)))
    bad = {"'seed' = -1 out of range": dict(base, session="negative", seed=-1),
           "30 robots on a map of 25 patrol nodes": dict(base, session="crowd", robots=30,
                                                         start_nodes=list(range(30))),
           "'start_nodes'[0] = -7 is not an integer in 0..24": dict(base, session="off",
                                                                   start_nodes=[-7, 99, 5])}
    pubs = []
    for body in bad.values():  # one writer each: a writer keeps only its last message
        pub = peer.node.create_publisher(String, names.MAP, qos.LATCHED)
        pub.publish(String(data=json.dumps(body)))
        pubs.append(pub)
    out = tmp_path / "run.json"
    team = stack.team(3)
    coord = stack.node("coordinator")
    metrics = stack.node("metrics", output=str(out))
    nodes = team + [coord, metrics]
    peer.spin_until(lambda: all(all(r in p.output() for r in bad) or not p.alive() for p in nodes),
                    60, "every node to drop the latched run descriptions", stack)
    for p in nodes:
        assert p.alive() and "Traceback" not in p.output(), p.output()
        assert all(f"dropped a message on {names.MAP}: " in line
                   for line in p.output().splitlines() if any(r in line for r in bad))
    pub_idle = peer.node.create_publisher(Float32MultiArray, names.IDLENESS, qos.STEP_STREAM)
    odd = idleness_msg(1, [0.0] * grid.num_patrol)
    odd.layout.dim[0].label = "t=²"
    stack.node("sim", map="grid", robots=3, steps=3000, seed=4)
    while not out.exists():
        peer.spin_until(lambda: out.exists() or "run " in metrics.output(), 60, "the run", stack)
        pub_idle.publish(odd)
        peer.spin(0.05)
        assert metrics.alive(), metrics.output()
    assert "dropped a message on /patrol/idleness: layout label 't=²'" in metrics.output(), metrics.output()
    assert_same_run(read_results(out), offline("grid", 3, "greedy", 4, 3000))
    assert all(p.alive() for p in nodes) and "Traceback" not in metrics.output()


@pytest.mark.timeout(150)
def test_killed_policy_node_gets_fallback_and_comes_back(stack, tmp_path, peer):
    from std_msgs.msg import String

    from patrol_msgs_py.ros import qos

    out = tmp_path / "run.json"
    answers = []  # (time, robot, policy)

    def on_decision(msg):
        d = json.loads(msg.data)
        answers.append((time.monotonic(), d["robot"], d["policy"]))

    peer.node.create_subscription(String, names.DECISIONS, on_decision, qos.PROTOCOL)
    team = stack.team(3)
    coord = stack.node("coordinator", decision_timeout=0.3)
    stack.node("metrics", output=str(out))
    # 3000 steps at 250 steps/s: 12 s, room for the restarted node to start up on a busy machine
    stack.node("sim", map="grid", robots=3, steps=3000, seed=4, rate=250.0)
    peer.spin_until(lambda: len(answers) >= 6, 60, "the first decisions")
    team[1].p.kill()  # no clean shutdown: a crash
    team[1].p.wait()
    killed_at = time.monotonic()
    peer.spin_until(lambda: "did not answer" in coord.output(), 20, "the fallback warning")
    peer.spin(0.5)
    stack.node("policy", robot_id=1, policy="greedy", __ns="/robot_1")  # it comes back
    peer.spin_until(out.exists, 60, "the results file")
    rec = read_results(out)
    assert rec["steps"] == 3000
    log = coord.output()
    assert "robot 1 did not answer within 0.3 s" in log and "fallback greedy" in log
    # the coordinator learns it is back from its ready announcement or from an answer, whichever
    # comes first (under load its answer to a request can beat its announcement)
    assert "robot 1 is back" in log or "robot 1 answers again" in log, log
    assert any(r == 1 and t > killed_at + 0.5 for t, r, _ in answers), "robot 1 never answered again"
    from patrol_sim.metrics import metrics_from_intervals

    m = metrics_from_intervals(rec["intervals"], rec["steps"])
    assert (m.agi, m.entropy, m.worst_idleness) == (rec["agi"], rec["entropy"], rec["worst_idleness"])
    # The results say the run is not the offline one: the simulator's count of the fallback
    # decisions it applied, at most the coordinator's own (a round it abandoned never lands).
    assert coord.stop() == 0
    made = re.search(r"(\d+) decisions were made by the fallback", coord.output())
    assert made, coord.output()[-2000:]
    assert 1 <= rec["fallback_decisions"] <= int(made.group(1)) < rec["decisions"]


@pytest.mark.timeout(150)
def test_sigint_mid_run_writes_the_steps_done(stack, tmp_path):
    """Ctrl-C on `patrol launch` (SIGINT to its whole process group, so every node gets it twice:
    from the terminal and from the launcher): exit 130, every node gone, and run.json holds the
    steps done, equal to an offline run of that many steps."""
    import os

    out = tmp_path / "out"
    launch = stack.command("launch", [BIN / "patrol", "launch", "--map", "grid", "--robots", 3,
                                      "--policy", "greedy", "--steps", 400000, "--seed", 0,
                                      "--out", out, "--no-progress", "--verbose"])
    wait_for(lambda: "starting the run" in launch.output(), 90, "the run to start", stack)
    time.sleep(1.5)
    children = [int(x) for x in open(f"/proc/{launch.pid}/task/{launch.pid}/children").read().split()]
    assert len(children) == 6
    os.killpg(launch.pid, signal.SIGINT)
    rc = launch.wait(timeout=30)
    text = launch.output()
    assert rc == 130, text
    assert all(not os.path.exists(f"/proc/{c}") or open(f"/proc/{c}/stat").read().split()[2] == "Z"
               for c in children), "a node outlived the launcher"
    rec = read_results(out / "run.json")
    assert 0 < rec["steps"] < 400000
    assert rec["interrupted"] is True and rec["planned_steps"] == 400000  # (a complete run: neither)
    assert_same_run(rec, offline("grid", 3, "greedy", 0, rec["steps"]), extra=("intervals", "steps"))
    assert f"metrics of the {rec['steps']} steps done (interrupted)" in text
    assert "Traceback" not in text


@pytest.mark.timeout(150)
def test_live_policy_swap_takes_effect_at_the_next_decision(stack, tmp_path, peer):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    from std_msgs.msg import String

    from patrol_msgs_py.ros import qos

    out = tmp_path / "run.json"
    answers = []  # (time, robot, policy)
    peer.node.create_subscription(
        String, names.DECISIONS,
        lambda msg: answers.append((time.monotonic(), *(lambda d: (d["robot"], d["policy"]))(json.loads(msg.data)))),
        qos.PROTOCOL)
    topics = _Watch(peer)
    stack.node("policy", robot_id=0, policy="greedy", __ns="/robot_0")
    stack.node("policy", robot_id=1, policy="greedy", __ns="/robot_1")
    stack.node("coordinator")
    stack.node("metrics", output=str(out))
    stack.node("sim", map="grid", robots=3, steps=2000, seed=1, rate=250.0, step_duration=0.5)
    # /patrol/idleness is volatile, as for any late subscriber: this watcher must be matched to
    # the simulator before the run starts, so the last robot joins only then.
    topics.wait_for_simulator(peer)
    stack.node("policy", robot_id=2, policy="greedy", __ns="/robot_2")
    client = peer.node.create_client(SetParameters, "/robot_0/policy_node/set_parameters")
    peer.spin_until(lambda: len([a for a in answers if a[1] == 0]) >= 3, 60, "robot 0's first decisions")

    def set_params(**values):
        req = SetParameters.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        future = client.call_async(req)
        peer.spin_until(future.done, 10, "the parameter service")
        return future.result().results[0]

    bad = set_params(policy="no_such_policy")
    assert not bad.successful and "unknown policy 'no_such_policy'" in bad.reason
    bad = set_params(**{"cbls.lookahead_weight": 5.0})
    assert not bad.successful and "lookahead_weight" in bad.reason
    bad = set_params(robot_id=2)
    assert not bad.successful
    ok = set_params(policy="cbls")
    assert ok.successful, ok.reason
    swapped_at = time.monotonic()
    peer.spin_until(out.exists, 60, "the results file")
    mine = [(t, p) for t, r, p in answers if r == 0]
    before = [p for t, p in mine if t < swapped_at]
    after = [p for t, p in mine if t > swapped_at]
    assert before and set(before) == {"greedy"}
    # the answer to a request already in flight may still be greedy; from then on only cbls
    assert after and set(after[1:]) == {"cbls"}, after[:5]
    assert {p for t, r, p in answers if r != 0} == {"greedy"}
    rec = read_results(out)
    assert rec["policy"] == "mixed" and rec["policies"] == ["cbls", "greedy", "greedy"]
    peer.spin(1.0)
    topics.check(peer, rec, steps=2000, step_duration=0.5)


class _Watch:
    """The public topics of a real-time run, as a user's node (or RViz) sees them."""

    def __init__(self, peer):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseArray
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import Float32MultiArray
        from visualization_msgs.msg import MarkerArray

        from patrol_msgs_py.ros import qos

        self.idleness, self.poses, self.markers, self.clock, self.metrics = [], [], [], [], []
        n = peer.node
        n.create_subscription(Float32MultiArray, names.IDLENESS, self.idleness.append, qos.STEP_STREAM)
        n.create_subscription(PoseArray, names.ROBOT_POSES, self.poses.append, 100)
        n.create_subscription(MarkerArray, names.MARKERS, self.markers.append, 100)
        n.create_subscription(Clock, names.CLOCK, self.clock.append, 100)
        n.create_subscription(DiagnosticArray, names.METRICS, self.metrics.append, 100)

    def wait_for_simulator(self, peer) -> None:
        peer.spin_until(lambda: peer.node.count_publishers(names.IDLENESS) >= 1, 60,
                        "the simulator's /patrol/idleness publisher")
        peer.spin(1.0)  # discovery is symmetric but not simultaneous: let the writer match us too

    def check(self, peer, rec, steps, step_duration):
        from std_msgs.msg import String

        from patrol_msgs_py.protocol import RunInfo
        from patrol_msgs_py.ros import qos
        from patrol_msgs_py.ros.codecs import decode_idleness, decode_metrics
        from patrol_sim.maps import load_map
        from patrol_sim.metrics import IdlenessTracker

        m = load_map("grid")
        # every step 0..T, in order, and the visits they imply are the metrics node's
        decoded = [decode_idleness(msg, m.num_patrol) for msg in self.idleness]
        assert [t for t, _ in decoded] == list(range(steps + 1))
        tracker = IdlenessTracker(m.num_patrol)
        for t, idle in decoded[1:]:
            for v, x in enumerate(idle):
                if x == 0:
                    tracker.visit(v, t)
        mine = tracker.metrics(steps)
        assert (mine.agi, mine.entropy, mine.worst_idleness) == (rec["agi"], rec["entropy"], rec["worst_idleness"])
        # poses: frame map, one per robot, stamped with sim time, on the map's extent
        last = self.poses[-1]
        assert last.header.frame_id == "map" and len(last.poses) == 3
        assert last.header.stamp.sec + last.header.stamp.nanosec * 1e-9 == steps * step_duration
        xs = [p.position.x for msg in self.poses for p in msg.poses]
        assert min(xs) >= m.coords[:, 0].min() and max(xs) <= m.coords[:, 0].max()
        assert len({round(x, 3) for x in xs}) > m.num_patrol  # interpolated along the edges
        ns = {mk.ns: mk for mk in self.markers[-1].markers}
        assert len(ns["patrol_nodes"].colors) == m.num_patrol and len(ns["robots"].points) == 3
        ticks = [c.clock.sec + c.clock.nanosec * 1e-9 for c in self.clock]
        assert ticks == sorted(ticks) and ticks[-1] == steps * step_duration
        final = decode_metrics(self.metrics[-1])
        assert final["message"] == "complete" and final["step"] == steps
        assert (final["agi"], final["worst_idleness"]) == (rec["agi"], rec["worst_idleness"])
        # the final status carries the results file's attack figures (map default durations)
        assert final["attacks"] == rec["attacks"] and list(rec["attacks"]) == ["39", "78"]
        assert all("attacks" not in decode_metrics(msg) for msg in self.metrics[:-1])
        # the map is latched: a node that joins after the run still gets it
        got = []
        peer.node.create_subscription(String, names.MAP, got.append, qos.LATCHED)
        peer.spin_until(lambda: got, 10, "the latched run description")
        from patrol_msgs_py.protocol import decode

        info = decode(got[0].data, RunInfo)
        assert info.robots == 3 and info.steps == steps and info.map_doc["name"] == "grid"


def _children(pid: int) -> dict[int, str]:
    """pid -> command line of a process's children."""
    out = {}
    for c in open(f"/proc/{pid}/task/{pid}/children").read().split():
        try:
            out[int(c)] = open(f"/proc/{c}/cmdline").read().replace("\0", " ")
        except FileNotFoundError:
            pass
    return out


@pytest.mark.timeout(150)
def test_launch_exits_nonzero_when_a_node_fails(stack, tmp_path):
    """A policy node that dies mid-run: the run completes on fallback decisions, the launcher
    names the node and exits 1. The simulator dying: the launcher stops everything and exits 1."""
    import os

    out = tmp_path / "out"
    launch = stack.command("launch", [BIN / "patrol", "launch", "--map", "grid", "--robots", 3,
                                      "--steps", 1500, "--rate", 500, "--decision-timeout", 0.2,
                                      "--out", out, "--no-progress", "--verbose"])
    wait_for(lambda: "starting the run" in launch.output(), 90, "the run to start", stack)
    victim = next(p for p, cmd in _children(launch.pid).items() if "robot_id:=1" in cmd)
    os.kill(victim, signal.SIGKILL)
    assert launch.wait(timeout=60) == 1
    text = launch.output()
    assert "robot_1/policy_node exited with status -9 before the run ended" in text
    rec = read_results(out / "run.json")
    assert "final metrics:" in text and rec["steps"] == 1500
    assert (f"{rec['fallback_decisions']} of {rec['decisions']} decisions were made by the "
            f"coordinator's fallback (greedy)") in text and rec["fallback_decisions"] >= 1

    launch = stack.command("launch2", [BIN / "patrol", "launch", "--map", "grid", "--robots", 3,
                                       "--steps", 100000, "--rate", 200, "--no-progress", "--verbose"])
    wait_for(lambda: "starting the run" in launch.output(), 90, "the second run to start", stack)
    kids = _children(launch.pid)
    sim = next(p for p, cmd in kids.items() if "patrol_sim_node" in cmd)
    os.kill(sim, signal.SIGKILL)
    t0 = time.monotonic()
    assert launch.wait(timeout=30) == 1
    assert time.monotonic() - t0 < 15
    assert "sim_node exited with status -9 before the run ended" in launch.output()
    assert not any(os.path.exists(f"/proc/{p}") and open(f"/proc/{p}/stat").read().split()[2] != "Z"
                   for p in kids), "a node outlived the launcher"


@pytest.mark.timeout(120)
def test_a_late_joiner_sees_the_final_state(stack, tmp_path, peer):
    """RViz opened after a run ended, or `ros2 topic echo /patrol/metrics` then, gets the last
    markers, poses and metrics (the `complete` message with the attack figures): they are
    published transient local, so a transient-local reader that joins late gets them."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseArray
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from visualization_msgs.msg import MarkerArray

    from patrol_msgs_py.ros.codecs import decode_metrics

    out = tmp_path / "run.json"
    stack.team(3)
    stack.node("coordinator")
    stack.node("metrics", output=str(out))
    stack.node("sim", map="grid", robots=3, steps=300, seed=2, step_duration=0.5)
    wait_for(out.exists, 60, "the results file", stack)
    time.sleep(0.5)
    late = QoSProfile(depth=5, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)  # as RViz's config asks
    got = {names.MARKERS: [], names.ROBOT_POSES: [], names.METRICS: []}
    for topic, kind in ((names.MARKERS, MarkerArray), (names.ROBOT_POSES, PoseArray),
                        (names.METRICS, DiagnosticArray)):
        peer.node.create_subscription(kind, topic, got[topic].append, late)
    peer.spin_until(lambda: all(got.values()), 30, f"the final state ({ {k: len(v) for k, v in got.items()} })", stack)
    final = decode_metrics(got[names.METRICS][-1])
    rec = read_results(out)
    assert final["message"] == "complete" and final["step"] == 300 and final["agi"] == rec["agi"]
    assert set(final["attacks"]) == set(rec["attacks"])
    pose = got[names.ROBOT_POSES][-1]
    assert len(pose.poses) == 3 and pose.header.stamp.sec == 150
    assert {m.ns for m in got[names.MARKERS][-1].markers} >= {"patrol_nodes", "robots"}


@pytest.mark.timeout(120)
def test_a_finished_end_before_T_is_dropped_by_the_metrics_node(stack, tmp_path, peer):
    """An `end` status with reason `finished` whose t is below the run's T would have the run
    written as complete with fewer steps: the metrics node drops it; a `stopped` end at the
    same t writes the steps done as an interrupted run."""
    from std_msgs.msg import Float32MultiArray, String

    from patrol_msgs_py.protocol import SimStatus
    from patrol_msgs_py.ros import qos
    from patrol_msgs_py.ros.codecs import idleness_msg
    from patrol_sim.maps import load_map

    grid = load_map("grid")
    out = tmp_path / "run.json"
    pub_map = peer.node.create_publisher(String, names.MAP, qos.LATCHED)
    pub_idle = peer.node.create_publisher(Float32MultiArray, names.IDLENESS, qos.STEP_STREAM)
    pub_status = peer.node.create_publisher(String, names.SIM_STATUS, qos.STATUS)
    pub_map.publish(String(data=encode(RunInfo("s1", map_document(grid), 1, 0, 100, [0], 0.0, 1.0))))
    metrics = stack.node("metrics", output=str(out))
    peer.spin_until(lambda: "run s1" in metrics.output() and pub_idle.get_subscription_count() >= 1,
                    60, "the metrics node to take the run", stack)
    for t in range(51):
        pub_idle.publish(idleness_msg(t, [0.0] * grid.num_patrol))
    pub_status.publish(String(data=encode(SimStatus("s1", "end", 50, 7, "finished"))))
    peer.spin_until(lambda: "dropped a message on /patrol/sim_status" in metrics.output(), 30,
                    "the early 'finished' to be dropped", stack)
    assert "'finished' at t=50, but the run's T is 100" in metrics.output(), metrics.output()
    peer.spin(4.0)  # past the policy-label grace: nothing written
    assert not out.exists(), metrics.output()
    pub_status.publish(String(data=encode(SimStatus("s1", "end", 50, 7, "stopped"))))
    peer.spin_until(out.exists, 30, "the results file", stack)
    rec = read_results(out)
    assert rec["steps"] == 50 and rec["interrupted"] and rec["planned_steps"] == 100
    assert metrics.alive() and "Traceback" not in metrics.output()


@pytest.mark.timeout(120)
def test_the_metrics_node_reports_its_count_and_records_what_it_missed(stack, tmp_path, peer):
    """The metrics node says on /patrol/counted how far it has counted (every 100 steps), and a
    results file whose idleness stream had a gap says how many steps it missed (their visits are
    rebuilt, so the metrics are not the run's own); the fallback's decisions in the end status
    are recorded, and a count of 0 adds no key."""
    from std_msgs.msg import Float32MultiArray, String

    from patrol_msgs_py.protocol import Counted, SimStatus
    from patrol_msgs_py.ros import qos
    from patrol_msgs_py.ros.codecs import decode_protocol, idleness_msg
    from patrol_sim.maps import load_map

    grid = load_map("grid")
    team = team_of(grid, 1)
    pub_map = peer.node.create_publisher(String, names.MAP, qos.LATCHED)
    pub_idle = peer.node.create_publisher(Float32MultiArray, names.IDLENESS, qos.STEP_STREAM)
    pub_status = peer.node.create_publisher(String, names.SIM_STATUS, qos.STATUS)
    counted = []  # (session, t)
    peer.node.create_subscription(
        String, names.COUNTED,
        lambda m: counted.append((lambda c: (c.session, c.t))(decode_protocol(m, Counted, team))),
        qos.PROTOCOL)
    zeros = [0.0] * grid.num_patrol  # every node visited at every step
    for session, fallbacks, gap in (("s1", 4, range(121, 160)), ("s2", 0, range(0))):
        out = tmp_path / f"{session}.json"
        pub_map.publish(String(data=encode(RunInfo(session, map_document(grid), 1, 0, 300, [0], 0.0, 1.0))))
        metrics = stack.node("metrics", output=str(out))
        peer.spin_until(lambda: f"run {session}" in metrics.output()
                        and pub_idle.get_subscription_count() >= 1, 60, "the metrics node", stack)
        for t in range(301):
            if t not in gap:
                pub_idle.publish(idleness_msg(t, zeros))
        pub_status.publish(String(data=encode(SimStatus(session, "end", 300, 300, "finished",
                                                        {"fallback_decisions": fallbacks}))))
        peer.spin_until(out.exists, 30, "the results file", stack)
        rec = read_results(out)
        assert rec["steps"] == 300 and "interrupted" not in rec
        if session == "s1":
            assert rec["missed_steps"] == 39 and rec["fallback_decisions"] == 4
            assert "missed /patrol/idleness for steps 121..159" in metrics.output()
            peer.spin_until(lambda: len(counted) >= 3, 10, "the counts", stack)
            assert counted == [("s1", 100), ("s1", 200), ("s1", 300)]  # 160 is 60 past 100
        else:
            assert "missed_steps" not in rec and "fallback_decisions" not in rec
        assert metrics.stop() == 0
        # the next node must not take the stopped one's match for its own
        peer.spin_until(lambda: pub_idle.get_subscription_count() == 0, 30, "the node to leave", stack)


@pytest.mark.timeout(180)
def test_lockstep_waits_for_a_stalled_metrics_node(stack, tmp_path, peer):
    """A metrics node stopped (SIGSTOP) for 4 s in a lockstep run: without pacing the simulator
    would publish thousands of steps past the idleness history's depth (2000) and the metrics node
    would lose them; the simulator holds its rounds until the metrics node has caught up, so the
    results are the offline run's."""
    import os

    from std_msgs.msg import String

    from patrol_msgs_py.ros import qos

    out = tmp_path / "run.json"
    counted = []
    peer.node.create_subscription(String, names.COUNTED, counted.append, qos.PROTOCOL)
    stack.team(3)
    stack.node("coordinator")
    metrics = stack.node("metrics", output=str(out))
    steps = 40000
    sim = stack.node("sim", map="grid", robots=3, steps=steps, seed=6)
    peer.spin_until(lambda: len(counted) >= 3, 90, "the run to be counted", stack)
    os.kill(metrics.pid, signal.SIGSTOP)
    try:
        time.sleep(4.0)
    finally:
        os.kill(metrics.pid, signal.SIGCONT)
    peer.spin_until(out.exists, 120, "the results file", stack)
    assert_same_run(read_results(out), offline("grid", 3, "greedy", 6, steps))
    assert "waiting for the metrics node to count up to" in sim.output(), sim.output()[-3000:]
