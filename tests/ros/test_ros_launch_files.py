"""The installed launch files: what they start, with which parameters, and that a finite run ends
them. ROS's `launch` is not installed here, so the files run against small stand-ins of the
launch API that record the actions; the end-of-run logic itself (the metrics node exits once the
results of a complete run are written, and is the launch's required node) runs for real."""

from __future__ import annotations

import importlib.util
import sys
import types
from pathlib import Path

import pytest

from ros_support import read_results, wait_for

# this checkout's launch files (installed verbatim to share/patrol_sim/launch: test_ros_wire.py
# checks that), so that a worktree tests its own
SHARE = Path(__file__).resolve().parents[2] / "src" / "patrol_sim" / "launch"


class Recorded:
    """An action of the stand-in launch API: its class name and keyword arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def fake_launch_modules(monkeypatch, values: dict):
    def action(name):
        return type(name, (Recorded,), {})

    class LaunchConfiguration:
        def __init__(self, name):
            self.name = name

        def perform(self, context):
            return context[self.name]

    mods = {
        "launch": {"LaunchDescription": action("LaunchDescription")},
        "launch.actions": {k: action(k) for k in ("DeclareLaunchArgument", "OpaqueFunction",
                                                 "ExecuteProcess", "Shutdown")},
        "launch.substitutions": {"LaunchConfiguration": LaunchConfiguration},
        "launch_ros": {},
        "launch_ros.actions": {"Node": action("Node")},
        "ament_index_python.packages": {"get_package_share_directory": lambda pkg: f"/share/{pkg}"},
    }
    for name, attrs in mods.items():
        m = types.ModuleType(name)
        for k, v in attrs.items():
            setattr(m, k, v)
        monkeypatch.setitem(sys.modules, name, m)
    return values


def run_launch_file(monkeypatch, name: str, **overrides):
    """Import the installed launch file and run it with its defaults and `overrides`. -> the
    nodes it starts, by executable."""
    path = SHARE / name
    spec = importlib.util.spec_from_file_location(name.replace(".", "_"), path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # imports nothing from `launch` at module level
    fake_launch_modules(monkeypatch, {})
    ld = mod.generate_launch_description()
    (actions,) = ld.args
    declared = {a.args[0]: a.kwargs["default_value"] for a in actions if type(a).__name__ == "DeclareLaunchArgument"}
    assert set(declared) == set(mod.ARGUMENTS)
    context = {**declared, **{k: str(v) for k, v in overrides.items()}}
    opaque = [a for a in actions if type(a).__name__ == "OpaqueFunction"]
    nodes = opaque[0].kwargs["function"](context)
    out: dict[str, list] = {}
    for n in nodes:
        key = n.kwargs.get("executable") or n.kwargs["cmd"][0]
        out.setdefault(key, []).append(n)
    return mod, out


def params(node) -> dict:
    (p,) = node.kwargs["parameters"]
    return p


def test_patrol_launch_ends_a_finite_run(monkeypatch):
    mod, nodes = run_launch_file(monkeypatch, "patrol.launch.py", steps=2000, robots=2,
                                 policy="greedy;cbls:lookahead_weight=0.5")
    assert mod.robot_specs("greedy;cbls:lookahead_weight=0.5;random", 3) == \
        [("greedy", {}), ("cbls", {"lookahead_weight": "0.5"}), ("random", {})]
    assert sorted(nodes) == ["coordinator_node", "metrics_node", "policy_node", "sim_node"]
    (metrics,) = nodes["metrics_node"]
    assert params(metrics)["exit_after_run"] is True
    assert type(metrics.kwargs["on_exit"]).__name__ == "Shutdown"  # the launch's required node
    assert [params(p) for p in nodes["policy_node"]] == [
        {"robot_id": 0, "policy": "greedy"}, {"robot_id": 1, "policy": "cbls", "cbls.lookahead_weight": "0.5"}]
    assert params(nodes["sim_node"][0])["steps"] == 2000
    # a run until stopped: the launch runs until Ctrl-C, or until a node it needs exits
    _, nodes = run_launch_file(monkeypatch, "patrol.launch.py", steps=0)
    assert params(nodes["metrics_node"][0])["exit_after_run"] is False
    for name in ("metrics_node", "sim_node", "coordinator_node"):
        assert type(nodes[name][0].kwargs["on_exit"]).__name__ == "Shutdown", name


def test_a_policy_node_that_refuses_its_parameters_ends_the_launch(monkeypatch):
    _, nodes = run_launch_file(monkeypatch, "patrol.launch.py", robots=2, policy="nosuch")
    on_exit = nodes["policy_node"][0].kwargs["on_exit"]
    refused, died = types.SimpleNamespace(returncode=2), types.SimpleNamespace(returncode=-9)
    (shutdown,) = on_exit(refused, None)
    assert type(shutdown).__name__ == "Shutdown" and "refused" in shutdown.kwargs["reason"]
    assert on_exit(died, None) is None  # killed: its robot is left to the fallback


@pytest.mark.parametrize("name, overrides, words", [
    ("patrol.launch.py", {"rviz": "ture"}, ["'rviz'", "true or false", "ture"]),
    ("patrol.launch.py", {"robots": "abc"}, ["'robots'", "integer"]),
    ("patrol.launch.py", {"robots": "2.5"}, ["'robots'", "integer"]),
    ("patrol.launch.py", {"rate": "fast"}, ["'rate'", "number"]),
    ("fleet.launch.py", {"fake_robots": "yes"}, ["'fake_robots'", "true or false"]),
    ("fleet.launch.py", {"use_sim_time": "on"}, ["'use_sim_time'", "true or false"]),
    ("fleet.launch.py", {"duration": "nan"}, ["'duration'", "number"]),
    ("fleet.launch.py", {"pose_source": "sometimes"}, ["'pose_source'", "auto, continuous, on_motion"]),
    ("fleet.launch.py", {"pose_mode": "gps"}, ["'pose_mode'", "continuous, amcl", "gps"]),
    ("patrol.launch.py", {"order": "alphabetical"}, ["'order'", "id, random"]),
    ("patrol.launch.py", {"robots": "1_0"}, ["'robots'", "integer"]),
    ("patrol.launch.py", {"robots": "\u0663"}, ["'robots'", "integer"]),  # an Arabic-Indic 3
])
def test_a_bad_launch_argument_is_an_error_naming_it(monkeypatch, name, overrides, words):
    with pytest.raises(ValueError) as info:
        run_launch_file(monkeypatch, name, **overrides)
    for w in words:
        assert w in str(info.value), str(info.value)


def test_launch_arguments_read_as_launch_reads_them(monkeypatch):
    _, nodes = run_launch_file(monkeypatch, "patrol.launch.py", robots="3.0", rviz="TRUE", rate="10")
    assert params(nodes["sim_node"][0])["robots"] == 3 and len(nodes["policy_node"]) == 3
    assert params(nodes["sim_node"][0])["rate"] == 10.0 and "rviz2" in nodes
    # an integer keeps every digit (through a float, 2**53 + 1 would read as 2**53)
    _, nodes = run_launch_file(monkeypatch, "patrol.launch.py", seed="9007199254740993")
    assert params(nodes["sim_node"][0])["seed"] == 9007199254740993
    _, nodes = run_launch_file(monkeypatch, "fleet.launch.py", fake_robots="0", use_sim_time="1")
    assert "fake_robots" not in nodes and params(nodes["fleet_node"][0])["use_sim_time"] is True


def test_fleet_launch_starts_fleet_node_and_stand_ins_or_points_at_nav2_robots(monkeypatch):
    mod, nodes = run_launch_file(monkeypatch, "fleet.launch.py", duration=60, robots=3, policy="gat_mat")
    _, amcl = run_launch_file(monkeypatch, "fleet.launch.py", pose_mode="amcl")
    assert params(amcl["fake_robots"][0])["pose_mode"] == "amcl"
    assert sorted(nodes) == ["coordinator_node", "fake_robots", "fleet_node", "metrics_node", "policy_node"]
    fleet, fake = params(nodes["fleet_node"][0]), params(nodes["fake_robots"][0])
    assert fleet["duration"] == 60.0 and fleet["robots"] == 3 and fleet["use_sim_time"] is False
    assert fleet["step_duration"] == fake["step_duration"] == 0.25
    assert fleet["namespace_pattern"] == fake["namespace_pattern"] == "/robot_{i}"
    assert fleet["pose_source"] == "auto" and fake["pose_mode"] == "continuous"
    for name in ("metrics_node", "fleet_node", "fake_robots", "coordinator_node"):
        assert type(nodes[name][0].kwargs["on_exit"]).__name__ == "Shutdown", name
    # Nav2 robots: no stand-ins; namespaces /robot1.., the simulated clock
    _, nodes = run_launch_file(monkeypatch, "fleet.launch.py", fake_robots="false", robots=2,
                               namespace_pattern="/robot{i}", namespace_first=1, use_sim_time="true",
                               pose_type="Odometry", pose_topic="odom", pose_source="on_motion", rviz="true")
    assert "fake_robots" not in nodes and "sim_node" not in nodes
    fleet = params(nodes["fleet_node"][0])
    assert (fleet["namespace_pattern"], fleet["namespace_first"], fleet["use_sim_time"], fleet["pose_type"],
            fleet["pose_topic"], fleet["pose_source"]) == ("/robot{i}", 1, True, "Odometry", "odom", "on_motion")
    assert nodes["rviz2"][0].kwargs["cmd"] == ["rviz2", "-d", "/share/patrol_sim/config/patrol.rviz",
                                               "--ros-args", "-p", "use_sim_time:=true"]
    for name in ("coordinator_node", "metrics_node", "policy_node"):  # every node, as Nav2 does
        assert all(params(n)["use_sim_time"] is True for n in nodes[name]), name


@pytest.mark.timeout(90)
def test_metrics_node_exits_after_a_complete_run_with_exit_after_run(stack, tmp_path):
    """What ends a launch: with exit_after_run the metrics node exits with status 0 right after
    it wrote a complete run's results; without it, it stays (as before)."""
    out, out2 = tmp_path / "run.json", tmp_path / "run2.json"
    stack.team(2)
    stack.node("coordinator")
    ending = stack.node("metrics", output=str(out), exit_after_run=True)
    staying = stack.node("metrics", output=str(out2))
    sim = stack.node("sim", map="grid", robots=2, steps=300, seed=1)
    assert ending.wait(timeout=60) == 0, stack.logs()
    assert read_results(out)["steps"] == 300  # written, complete, before it exited
    text = ending.output()
    assert "run complete at t=300" in text and "exiting (exit_after_run)" in text
    wait_for(out2.exists, 10, "the second results file", stack)
    assert staying.alive() and sim.alive()


def test_launch_files_take_the_run_flags_of_patrol_launch(monkeypatch):
    """Arguments named as the flags of `patrol launch` (fleet.md): fallback, entropy_bin,
    start_nodes and attack_durations reach their nodes, and use_sim_time:=true reaches every
    node of patrol.launch.py as of fleet.launch.py (ros.md: it works on all nodes)."""
    given = dict(fallback="cbls", entropy_bin=5, start_nodes="0,5,10", attack_durations="20, 40",
                 use_sim_time="true", rviz="true")
    for name, world in (("patrol.launch.py", "sim_node"), ("fleet.launch.py", "fake_robots")):
        _, nodes = run_launch_file(monkeypatch, name, **given)
        assert params(nodes["coordinator_node"][0])["fallback"] == "cbls", name
        metrics = params(nodes["metrics_node"][0])
        assert metrics["entropy_bin"] == 5 and metrics["attack_durations"] == [20, 40], name
        assert params(nodes[world][0])["start_nodes"] == [0, 5, 10], name
        for exe, group in nodes.items():
            if exe != "rviz2":
                assert all(params(n)["use_sim_time"] is True for n in group), (name, exe)
        assert "use_sim_time:=true" in nodes["rviz2"][0].kwargs["cmd"]
        # not given: the nodes' own defaults
        _, nodes = run_launch_file(monkeypatch, name)
        assert "start_nodes" not in params(nodes[world][0])
        assert "attack_durations" not in params(nodes["metrics_node"][0])
        assert params(nodes["coordinator_node"][0])["fallback"] == "greedy"
    with pytest.raises(ValueError, match="launch argument 'start_nodes': expected comma-separated integers"):
        run_launch_file(monkeypatch, "patrol.launch.py", start_nodes="0,x")
