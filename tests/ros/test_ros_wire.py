"""The wire schema without DDS: every protocol message survives encode/decode unchanged, the
decoders refuse what the nodes must drop, and the ROS message codecs keep their meaning."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from patrol_msgs_py import SCHEMA_VERSION
from patrol_msgs_py.protocol import (Counted, Decision, DecisionRequest, JointAction, Ready,
                                     ReadyBoard, RoundRequest, RunInfo, SimStatus, Snapshot,
                                     WireError, decode, encode, map_document, team_of)
from patrol_sim.engine import Engine, decide_round
from patrol_sim.maps import load_map, map_from_dict
from patrol_sim.policy import make_policy


@pytest.fixture(scope="module")
def irregular():
    return load_map("irregular")


def _snapshot(engine) -> Snapshot:
    o = engine.observation()
    return Snapshot(o.t, o.last_visit.tolist(), list(o.visit_counts), list(o.robot_node),
                    list(o.robot_target), list(o.robot_remaining))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), rounds=st.integers(0, 30))
def test_snapshots_of_real_runs_round_trip(irregular, seed, rounds):
    """Mid-run (asynchronous) snapshots, requests and answers decode to what was encoded."""
    m = irregular
    team = team_of(m, 4)
    e = Engine(m, 4, seed=seed, steps=10_000)
    pol = [make_policy("random", m, r, 4, seed) for r in range(4)]
    decide_round(e, pol)
    for _ in range(rounds):
        e.advance()
        decide_round(e, pol)
    e.advance()
    s = _snapshot(e)
    for msg in (RoundRequest("s1", 7, s),
                DecisionRequest("s1", 7, s.deciding[0], s, s.travelling_buffer()),
                Decision("s1", 7, 2, m.neighbours[0][0], "cbls"),
                JointAction("s1", 7, s.t, [(r, m.neighbours[s.robot_node[r]][0]) for r in s.deciding], [1]),
                SimStatus("s1", "end", s.t, e.decisions, "finished", {"wall_s": 1.5}),
                Counted("s1", s.t)):
        assert decode(encode(msg), type(msg), team, "s1") == msg


@pytest.mark.parametrize("t,session,reason", [
    (-1, "s1", "'t' = -1 out of range 0.."),
    (2.5, "s1", "'t' must be an integer, got 2.5"),
    (True, "s1", "'t' must be an integer, got True"),
    (10, "s0", "message of another run (session s0, current s1)"),
])
def test_counted_decoder_refuses(irregular, t, session, reason):
    """The simulator paces lockstep on these counts: a bad one is dropped, never believed."""
    text = json.dumps({"v": SCHEMA_VERSION, "kind": "counted", "session": session, "t": t})
    with pytest.raises(WireError) as err:
        decode(text, Counted, team_of(irregular, 4), "s1")
    assert str(err.value) == reason


def test_run_info_carries_the_map_exactly(irregular):
    doc = map_document(irregular)
    info = RunInfo("abc", doc, 4, 3, 500, [0, 5, 9, 2], 0.0, 1.0)
    back = decode(encode(info), RunInfo)
    assert back == info
    m2 = map_from_dict(back.map_doc)
    assert m2.neighbours == irregular.neighbours and m2.travel == irregular.travel
    assert {k: e.corridor for k, e in m2.action_edges.items()} == \
        {k: e.corridor for k, e in irregular.action_edges.items()}
    assert m2.name == "irregular" and m2.patrol_ids == irregular.patrol_ids


def _mutated(text: str, path: list, value) -> str:
    body = json.loads(text)
    obj = body
    for key in path[:-1]:
        obj = obj[key]
    obj[path[-1]] = value
    return json.dumps(body)


@pytest.mark.parametrize("path,value,reason", [
    (["v"], SCHEMA_VERSION + 1, "schema version"),
    (["kind"], "decision", "expected a 'decide' message"),
    (["session"], "other", "another run"),
    (["robot"], 4, "'robot' = 4 out of range"),
    (["round"], -1, "'round' = -1 out of range"),
    (["obs", "last_visit"], [0] * 19, "'last_visit' has 19 entries, expected 20"),
    (["obs", "robot_node"], [0, 1, 2, 20], "'robot_node'[3] = 20"),
    (["obs", "robot_target"], [-1, -1, -1, 2.5], "'robot_target'[3] = 2.5"),
    (["obs", "t"], True, "'t' must be an integer"),
    (["obs", "last_visit"], [5] + [0] * 19, "'last_visit'[0] = 5"),
    (["buffer"], [[0, 3]], "the buffer already holds robot 0"),
    (["buffer"], [[7, 3]], "is not a [robot 0..3"),
])
def test_decision_request_decoder_refuses(irregular, path, value, reason):
    team = team_of(irregular, 4)
    e = Engine(irregular, 4, seed=1, steps=100)
    text = encode(DecisionRequest("s", 0, 0, _snapshot(e), []))
    decode(text, DecisionRequest, team, "s")
    with pytest.raises(WireError) as err:
        decode(_mutated(text, path, value), DecisionRequest, team, "s")
    assert reason in str(err.value)


def test_snapshot_rules_and_garbage(irregular):
    team = team_of(irregular, 4)
    e = Engine(irregular, 4, seed=1, steps=100)
    good = encode(RoundRequest("s", 0, _snapshot(e)))
    far = next(v for v in range(20) if v not in irregular.neighbours[e.robot_node[0]])
    travelling = _mutated(good, ["obs", "robot_remaining"], [3, 0, 0, 0])
    for text, reason in [
        (_mutated(travelling, ["obs", "robot_target"], [far, -1, -1, -1]), "not a neighbour"),
        (travelling, "is deciding but has 3 steps remaining"),
        (_mutated(good, ["obs", "robot_target"], [irregular.neighbours[e.robot_node[0]][0], -1, -1, -1]),
         "with no remaining time"),
    ]:
        with pytest.raises(WireError) as err:
            decode(text, RoundRequest, team, "s")
        assert reason in str(err.value)
    for text in ("", "{", "[1]", '{"v": 1}', json.dumps({"v": 1, "kind": "round"}),
                 good.replace('"t":0', '"t":NaN')):
        with pytest.raises(WireError):
            decode(text, RoundRequest, team, "s")


def test_ready_board_keeps_announcements_by_session():
    board = ReadyBoard(keep_sessions=2)
    board.add(Ready("a", "policy", 0, "greedy"))
    board.add(Ready("a", "policy", 0, "cbls"))  # the latest wins
    board.add(Ready("a", "coordinator", order="random"))
    board.add(Ready("b", "policy", 1, "greedy"))
    assert board.of("a", "policy")[0].policy == "cbls"
    assert board.of("a", "coordinator")[-1].order == "random"
    board.add(Ready("c", "metrics"))
    assert board.of("a", "policy") == {}  # only the two latest sessions are kept
    with pytest.raises(WireError):
        decode(encode(Ready("a", "policy", -1, "greedy")), Ready)


def test_ros_codecs_idleness_metrics_poses(irregular):
    from patrol_msgs_py.ros.codecs import (MarkerBuilder, decode_idleness, decode_metrics,
                                           idleness_msg, metrics_msg, poses_msg, sim_time)

    vals = [float(x) for x in range(20)]
    msg = idleness_msg(42, vals)
    assert decode_idleness(msg, 20) == (42, list(range(20)))
    assert list(msg.data) == vals and msg.layout.dim[0].label == "t=42"
    for bad, reason in [(idleness_msg(3, vals), "is not an integer in 0..3"),
                        (idleness_msg(42, vals[:-1]), "layout size 19, expected 20"),
                        (idleness_msg(42, [math.nan] * 20), "nan")]:
        with pytest.raises(WireError) as err:
            decode_idleness(bad, 20)
        assert reason in str(err.value)
    stamp = sim_time(7, 0.5)
    assert (stamp.sec, stamp.nanosec) == (3, 500_000_000)
    back = decode_metrics(metrics_msg(7, 12.25, 3.5, 40, "running", stamp))
    assert back == {"step": 7, "agi": 12.25, "entropy": 3.5, "worst_idleness": 40, "message": "running"}
    attacks = {"20": {"random": 0.1 + 0.2, "random_worst": 0.0, "timing": None},
               "45": {"random": 1 / 3, "random_worst": 0.25, "timing": 2 / 3}}
    final = metrics_msg(7, 12.25, 3.5, 40, "complete", stamp, attacks=attacks)
    assert {kv.key for kv in final.status[0].values} >= {"attack.20.timing", "attack.45.random"}
    assert decode_metrics(final)["attacks"] == attacks  # exact: repr round-trips floats
    final.status[0].values[-1].key = "attack.x.timing"
    with pytest.raises(WireError, match="not numbers"):
        decode_metrics(final)
    poses = poses_msg([(1.0, 2.0, math.pi / 2)], "map", stamp)
    q = poses.poses[0].orientation
    assert poses.header.frame_id == "map" and math.isclose(2 * math.atan2(q.z, q.w), math.pi / 2)
    markers = MarkerBuilder(irregular, 4).build(list(range(20)), [(0.0, 0.0, 0.0)] * 4, stamp)
    by_ns = {m.ns: m for m in markers.markers}
    nodes = by_ns["patrol_nodes"]
    assert len(nodes.points) == 20 and nodes.colors[19].r == 1.0 and nodes.colors[0].g == 1.0
    assert len(by_ns["robots"].points) == 4 and len(by_ns["patrol_waypoints"].points) == 14


def test_sim_edge_geometry_follows_corridors(irregular):
    from patrol_sim.run_host import percentile
    from patrol_sim.sim_node import EdgeGeometry

    geo = EdgeGeometry(irregular)
    (u, v), edge = next((k, e) for k, e in irregular.action_edges.items() if len(e.corridor) > 2)
    x0, y0, _ = geo.pose(u, v, edge.length)      # just left u
    x1, y1, _ = geo.pose(u, v, 0)                # arrived at v
    assert (x0, y0) == tuple(irregular.coords[u]) and (x1, y1) == tuple(irregular.coords[v])
    first = irregular.nodes[edge.corridor[1]].xy  # the first waypoint, passed on the way
    w = next(w for a, b, w in irregular.edges if {a, b} == {edge.corridor[0], edge.corridor[1]})
    x, y, _ = geo.pose(u, v, edge.length - w)
    assert math.isclose(x, first[0]) and math.isclose(y, first[1])
    assert percentile([5.0, 1.0, 3.0, 2.0, 4.0], 50) == 3.0 and percentile([1.0, 9.0], 99) == 9.0


def test_launch_file_rviz_config_and_wrappers_are_installed():
    import ast
    import importlib.util
    import os
    import re
    import sys
    from pathlib import Path

    import yaml

    prefix = Path(sys.executable).parent.parent  # the venv: pip installs data_files under it
    launch = prefix / "share" / "patrol_sim" / "launch" / "patrol.launch.py"
    rviz = prefix / "share" / "patrol_sim" / "config" / "patrol.rviz"
    assert launch.is_file() and rviz.is_file()
    ast.parse(launch.read_text())
    spec = importlib.util.spec_from_file_location("patrol_launch_file", launch)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # imports nothing from `launch` at module level
    assert mod.robot_specs("greedy;cbls:lookahead_weight=0.5;random", 3) == \
        [("greedy", {}), ("cbls", {"lookahead_weight": "0.5"}), ("random", {})]
    assert set(mod.ARGUMENTS) >= {"map", "robots", "policy", "steps", "seed", "rate", "output"}
    view = yaml.safe_load(rviz.read_text())["Visualization Manager"]
    topics = {d["Topic"]["Value"] for d in view["Displays"] if "Topic" in d}
    assert topics == {"/patrol/markers", "/patrol/robot_poses"}
    assert view["Global Options"]["Fixed Frame"] == "map"
    assert (launch.parent / "fleet.launch.py").is_file()
    for pkg, exe in [("patrol_sim", "sim_node"), ("patrol_sim", "metrics_node"),
                     ("patrol_sim", "fleet_node"), ("patrol_sim", "fake_robots"),
                     ("patrol_policy", "coordinator_node"), ("patrol_policy", "policy_node")]:
        wrapper = prefix / "lib" / pkg / exe
        assert wrapper.is_file() and os.access(wrapper, os.X_OK), wrapper
        script = re.search(r'"\$\(dirname "\$0"\)/\.\./\.\./bin/(patrol_\w+)"', wrapper.read_text())
        assert script, wrapper.read_text()
        assert (wrapper.parent / "../../bin" / script[1]).resolve().is_file(), script[1]


def _run_text(patrol_map, **changes) -> str:
    body = json.loads(encode(RunInfo("s", map_document(patrol_map), 3, 4, 100, [0, 5, 9], 0.0, 1.0)))
    body.update(changes)
    return json.dumps(body)


@pytest.mark.parametrize("changes,reason", [
    ({"seed": -1}, "'seed' = -1 out of range 0.."),
    ({"seed": 2 ** 63}, f"'seed' = {2 ** 63} out of range 0..{2 ** 63 - 1}"),
    ({"robots": 30, "start_nodes": list(range(30))}, "30 robots on a map of 25 patrol nodes"),
    ({"start_nodes": [-7, 99, 5]}, "'start_nodes'[0] = -7 is not an integer in 0..24"),
    ({"start_nodes": [0, 99, 5]}, "'start_nodes'[1] = 99 is not an integer in 0..24"),
    ({"start_nodes": [5, 1, 5]}, "'start_nodes' names patrol node 5 twice"),
    ({"start_nodes": [0, 1]}, "'start_nodes' must list 3 patrol indices"),
])
def test_run_info_reader_drops_a_run_no_node_could_follow(changes, reason):
    """A latched run description that would crash every node that makes a policy or a decision
    order from it (numpy refuses a negative seed) or that names robots and start nodes the map
    has not, is dropped with its reason."""
    from std_msgs.msg import String

    from patrol_sim.ros_run import read_new_run

    grid = load_map("grid")
    drops = []
    good = read_new_run(String(data=_run_text(grid)), None, lambda *a: drops.append(a))
    assert good is not None and good[0].seed == 4 and not drops
    assert read_new_run(String(data=_run_text(grid, **changes)), None,
                        lambda *a: drops.append(a)) is None
    assert len(drops) == 1 and drops[0][0] == "/patrol/map" and reason in drops[0][1], drops


@pytest.mark.parametrize("label", ["t=²", "t=١٢", "t=1_0", "t= 1", "t=-1", "t=", "t=+3", "t=３"])
def test_idleness_label_is_ascii_digits(label):
    from patrol_msgs_py.ros.codecs import decode_idleness, idleness_msg

    msg = idleness_msg(1, [0.0] * 4)
    assert decode_idleness(msg, 4) == (1, [0] * 4)
    msg.layout.dim[0].label = label
    with pytest.raises(WireError, match="is not 't=<step>'"):
        decode_idleness(msg, 4)


@pytest.mark.parametrize("key", ["²", "1_0", " 3", "٣"])
def test_map_node_ids_are_ascii_integers(key):
    doc = map_document(load_map("grid"))
    body = json.loads(encode(RunInfo("s", doc, 1, 0, 10, [0], 0.0, 1.0)))
    body["map"]["nodes"][key] = body["map"]["nodes"].pop("0")
    with pytest.raises(WireError, match="is not an integer"):
        decode(json.dumps(body), RunInfo)


def test_metrics_values_are_ascii_numbers():
    from patrol_msgs_py.ros.codecs import decode_metrics, metrics_msg, sim_time

    msg = metrics_msg(7, 1.0, 2.0, 3, "running", sim_time(7, 1.0))
    for kv in msg.status[0].values:
        if kv.key == "step":
            kv.value = "7_0"
    with pytest.raises(WireError, match="not numbers"):
        decode_metrics(msg)


def test_the_launcher_says_when_a_run_is_not_the_offline_one(capsys):
    """A results file with missed steps or fallback decisions is reported as such under the final
    metrics; a clean one gets neither line."""
    from argparse import Namespace

    from patrol_policy.launcher import _report

    args = Namespace(steps=300, fallback="greedy", decision_timeout=1.0)
    clean = {"steps": 300, "agi": 40.0, "entropy": 50.0, "worst_idleness": 90, "decisions": 120}
    _report(args, clean, None, None, "complete")
    text = capsys.readouterr().out
    assert text.startswith("final metrics: AGI 40.000") and "not the" not in text
    _report(args, {**clean, "missed_steps": 39, "fallback_decisions": 4}, None, None, "complete")
    text = capsys.readouterr().out
    assert ("the metrics node missed the idleness of 39 steps and rebuilt the visits after them: "
            "these metrics are not the run's own") in text
    assert ("4 of 120 decisions were made by the coordinator's fallback (greedy), not by the policy "
            "nodes: this run is not the offline one") in text
    assert "--decision-timeout 1 s" in text
