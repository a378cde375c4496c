"""Start-up validation (one clear log line, exit status 2), signals (SIGTERM, SIGINT twice),
`patrol launch` argument errors, use_sim_time, empty arrays and the parameters as the ROS tools
see them (rclpy's parameter client, as `ros2 param` uses it) — real node processes, started all
at once to save time."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from ros_support import BIN, SCRIPTS, assert_same_run, gat_mat_installed, offline, read_results, wait_for

BAD = [
    # (node kind, parameters, text the one error line must contain)
    ("sim", {"map": "atlantis"}, "unknown map 'atlantis'"),
    ("sim", {"robots": 0}, "parameter 'robots': must be at least 1"),
    ("sim", {"robots": 30}, "fewer patrol nodes (25) than robots (30)"),
    ("sim", {"rate": -1.0}, "parameter 'rate': must be >= 0"),
    ("sim", {"steps": "many"}, "parameter 'steps': expected int"),
    ("sim", {"start_nodes": [0, 0, 1]}, "start nodes must be distinct"),
    ("sim", {"mapp": "grid"}, "unknown parameter 'mapp'"),
    ("sim", {"map": []}, "parameter 'map': expected string, got []"),  # empty = default: arrays only
    ("policy", {"policy": "greedy"}, "parameter 'robot_id': must be set"),
    ("policy", {"robot_id": 0, "policy": "telepathy"}, "unknown policy 'telepathy'"),
    ("policy", {"robot_id": 0, "policy": "cbls", "cbls.lookahead_weight": 5.0}, "'lookahead_weight': 5.0 is not in [0, 1]"),
    ("policy", {"robot_id": 0, "greedy.speed": 2}, "policy 'greedy': unknown parameter 'speed'"),
    ("policy", {"robot_id": 0, "warp.x": 1}, "no policy 'warp' is installed"),
    ("policy", {"robot_id": 0, "policy": "cbls", "cbls.min_count": []}, "'min_count': expected float, got []"),
    ("coordinator", {"order": "alphabetical"}, "parameter 'order': must be one of id, random"),
    ("coordinator", {"decision_timeout": 0.0}, "parameter 'decision_timeout': must be > 0"),
    ("coordinator", {"fallback": "telepathy"}, "unknown policy 'telepathy'"),
    ("metrics", {"entropy_bin": 0}, "parameter 'entropy_bin': must be at least 1"),
    ("metrics", {"output": "/proc/no/such/dir/run.json"},
     "parameter 'output': cannot write /proc/no/such/dir/run.json: its directory"),
    ("metrics", {"output": "/tmp"}, "parameter 'output': cannot write /tmp: it is a directory"),
    ("metrics", {"attack_durations": [20, 0]},
     "parameter 'attack_durations': attack durations must be integers >= 1"),
    ("metrics", {"attack_durations": [20, 20]}, "attack duration 20 given twice"),
    ("metrics", {"exit_after_run": 1}, "parameter 'exit_after_run': expected bool"),
    ("fleet", {"map": "atlantis"}, "unknown map 'atlantis'"),
    ("fleet", {"step_duration": 0.0}, "parameter 'step_duration': must be > 0"),
    ("fleet", {"duration": 0.2, "step_duration": 1.0}, "parameter 'duration': 0.2 s is 0 steps of 1 s"),
    ("fleet", {"pose_type": "Twist"}, "parameter 'pose_type': must be one of PoseWithCovarianceStamped"),
    ("fleet", {"namespace_pattern": "/robot"}, "parameter 'namespace_pattern': must contain '{i}' exactly once"),
    ("fleet", {"arrival_radius": -1.0}, "parameter 'arrival_radius': must be > 0"),
    ("fleet", {"goal_timeout_factor": 0.5}, "parameter 'goal_timeout_factor': must be >= 1"),
    ("fleet", {"pose_source": "sometimes"},
     "parameter 'pose_source': must be one of auto, continuous, on_motion"),
    ("fake", {"pose_mode": "odom"}, "parameter 'pose_mode': must be one of continuous, amcl"),
    ("fake", {"faults": "1:explode:2:0"}, "kind must be silent, stall or abort, got 'explode'"),
    ("fake", {"robots": 2, "faults": "2:silent:1:0"}, "robot 2 is not in 0..1"),
    ("fake", {"start_nodes": [0, 0, 1]}, "start nodes must be distinct"),
    ("fake", {"arrivals_output": "/tmp"},
     "parameter 'arrivals_output': cannot write /tmp: it is a directory"),
    # names the nodes' own patterns let through and rclpy refused at create_publisher (rc 1)
    ("fleet", {"goal_topic": "goal//pose"},
     "parameter 'goal_topic': must be a relative ROS topic name (must not contain repeated '/')"),
    ("fake", {"pose_topic": "amcl_pose/"},
     "parameter 'pose_topic': must be a relative ROS topic name (must not end with a '/')"),
    ("fleet", {"pose_topic": "posé"}, "parameter 'pose_topic': must be a relative ROS topic name"),
    ("fake", {"namespace_pattern": "/robots//{i}"},
     "parameter 'namespace_pattern': is not a ROS namespace once '{i}' is filled in"),
    # periods a timer cannot hold (rclpy's TypeError / OverflowError)
    # QoS overrides would be ignored (no topic takes them): refused as any unknown name
    ("sim", {"qos_overrides./patrol/idleness.publisher.depth": 5},
     "unknown parameter 'qos_overrides./patrol/idleness.publisher.depth'"),
    ("policy", {"robot_id": 0, "qos_overrides./patrol/decisions.publisher.depth": 5},
     "unknown parameter 'qos_overrides./patrol/decisions.publisher.depth'"),
    ("sim", {"rate": 1e-12}, "parameter 'rate': must be 0 (lockstep) or at least 1e-06"),
    ("fake", {"pose_rate": 1e-300}, "parameter 'pose_rate': must be at least 1e-06"),
]


def _error_lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if "[ERROR]" in line]


@pytest.mark.timeout(180)
def test_bad_parameters_exit_2_with_one_line(stack):
    cases = [(kind, params, expect) for kind, params, expect in BAD]
    if gat_mat_installed():  # a model file given is read at start-up, not at the first run
        cases.append(("policy", {"robot_id": 0, "policy": "greedy", "__ns": "/robot_0",
                                 "gat_mat.model": "/nonexistent/m.pt"},
                      "gat_mat: model file '/nonexistent/m.pt' does not exist"))
    # a few at a time: some thirty Python processes starting at once on two loaded cores had
    # kept one inside rclpy's start-up past the deadline
    for first in range(0, len(cases), 8):
        procs = [(stack.node(kind, **params), expect) for kind, params, expect in cases[first:first + 8]]
        for proc, expect in procs:
            _check_refused(proc, expect)
    # Those refused at start-up are gone before the ones that need a run to be refused join the
    # domain: some thirty participants discovering each other at once on two loaded cores could
    # keep a late node from matching the sim's run description within the deadline.
    # robot_id out of range: only the run description (robots: 3) can tell
    late = [(stack.node("policy", robot_id=5, __ns="/robot_5"),
             "'robot_id': 5 is out of range for a team of 3 robots")]
    if gat_mat_installed():  # the bundled grid model has no λ input: refused once it is loaded
        late.append((stack.node("policy", robot_id=1, policy="gat_mat", __ns="/robot_1",
                                **{"gat_mat.hg_weight": 0.3}), "this model has no λ input"))
        late.append((stack.node("policy", robot_id=2, policy="gat_mat", __ns="/robot_2",
                                **{"gat_mat.targets": "sometimes"}),
                     "parameter 'targets': 'sometimes' is not '', shared or exclusive"))
    stack.node("sim", map="grid", robots=3, wait_for_metrics=False)
    for proc, expect in late:
        _check_refused(proc, expect)


def _check_refused(proc, expect: str) -> None:
    """The node exits with status 2 and exactly one [ERROR] line, which says `expect`."""
    try:
        rc = proc.wait(timeout=90)
    except subprocess.TimeoutExpired:  # say where it is stuck (the nodes dump their stacks)
        proc.signal(signal.SIGUSR1)
        time.sleep(1.0)
        pytest.fail(f"{proc.argv}: still running after 90 s; its output:\n{proc.output()}")
    text = proc.output()
    errors = _error_lines(text)
    assert rc == 2, f"{proc.argv}: rc {rc}\n{text}"
    assert len(errors) == 1 and expect in errors[0], f"{proc.argv}:\n{text}"
    assert "Traceback" not in text


def _loading_rclpy(pid: int) -> bool:
    """Whether the process has mapped rclpy's extension: its node module is loading, behind
    the entry's quiet start (which is in place before it imports anything heavy)."""
    try:
        return "_rclpy_pybind11" in Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False


@pytest.mark.timeout(120)
@pytest.mark.parametrize("kind", ["sim", "policy", "metrics"])
def test_a_stop_while_a_node_loads_ends_it_quietly(ros_env, tmp_path, kind):
    """`ros2 launch` forwards a Ctrl-C to every node at once, some still importing rclpy,
    numpy or torch: each ends with status 0 and no KeyboardInterrupt traceback."""
    log = tmp_path / f"{kind}.log"
    with open(log, "w") as out:
        proc = subprocess.Popen([str(BIN / SCRIPTS[kind]), "--ros-args", "-p", "robot_id:=0"]
                                if kind == "policy" else [str(BIN / SCRIPTS[kind])],
                                env=ros_env, stdout=out, stderr=subprocess.STDOUT)
        try:
            wait_for(lambda: _loading_rclpy(proc.pid) or proc.poll() is not None, 60,
                     "rclpy to load")
            proc.send_signal(signal.SIGINT)
            rc = proc.wait(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    text = log.read_text()
    assert rc == 0 and "Traceback" not in text and "KeyboardInterrupt" not in text, (rc, text)


@pytest.mark.timeout(120)
def test_signals_stop_nodes_cleanly(stack):
    """SIGTERM, and SIGINT twice in a row (a launcher forwarding the terminal's Ctrl-C), end every
    node with status 0 and no traceback; integer-valued doubles (`rate:=20`) and doubles for
    ints (`robots:=3.0`) are accepted."""
    sim = stack.node("sim", map="grid", robots=3.0, rate=20, step_duration=1, wait_for_metrics=False)
    others = [stack.node("coordinator", decision_timeout=2), stack.node("metrics"),
              stack.node("policy", robot_id=0, __ns="/robot_0")]
    wait_for(lambda: all("waiting for" in p.output() for p in [sim] + others), 60, "start-up", stack)
    sim.signal(signal.SIGTERM)
    for p in others:
        p.signal(signal.SIGINT)
        p.signal(signal.SIGINT)
    for p in [sim] + others:
        assert p.wait(timeout=20) == 0, p.output()
        assert "Traceback" not in p.output() and "[ERROR]" not in p.output()
    assert "stopped before the run started" in sim.output()


def _patrol(*args, timeout=120):
    return subprocess.run([str(BIN / "patrol"), *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.parametrize("domain", ["233", "-1", "abc"])
def test_launch_refuses_a_domain_id_dds_cannot_use(domain):
    """Above 232 Fast DDS's ports run out: the nodes would fail with a raw RTPS error."""
    result = subprocess.run([str(BIN / "patrol"), "launch", "--map", "grid", "--robots", "2",
                             "--steps", "10"], capture_output=True, text=True, timeout=60,
                            env={**os.environ, "ROS_DOMAIN_ID": domain})
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2 and len(lines) == 1, result.stderr
    assert f"ROS_DOMAIN_ID={domain}: must be an integer from 0 to 232" in lines[0]


@pytest.mark.timeout(120)
@pytest.mark.parametrize("kind,domain,extra,expect", [
    ("sim", "233", [], "ROS_DOMAIN_ID=233: must be an integer from 0 to 232"),
    ("policy", "abc", [], "ROS_DOMAIN_ID=abc: must be an integer from 0 to 232"),
    ("metrics", None, ["-p", "steps"], "bad --ros-args: Couldn't parse parameter override rule: '-p steps'"),
    ("coordinator", None, ["-r", "foo"], "bad --ros-args: Couldn't parse remap rule: '-r foo'"),
    ("fleet", None, ["--params-file", "/nonexistent/p.yaml"],
     "bad --ros-args: Couldn't parse params file: '--params-file /nonexistent/p.yaml'. Error: Error opening YAML file"),
])
def test_nodes_refuse_a_bad_domain_id_or_ros_args_in_one_line(ros_env, kind, domain, extra, expect):
    """Under `ros2 run` nothing checks the environment first: the node itself refuses a domain id
    Fast DDS cannot use, and a --ros-args rule rcl cannot parse, with one line and status 2
    (they had ended with a raw RTPS error or rcl's traceback, status 1)."""
    env = dict(ros_env) if domain is None else {**ros_env, "ROS_DOMAIN_ID": domain}
    result = subprocess.run([str(BIN / SCRIPTS[kind]), "--ros-args", *extra], env=env,
                            capture_output=True, text=True, timeout=60)
    text = result.stdout + result.stderr
    lines = [line for line in text.splitlines() if line.strip()]
    assert result.returncode == 2 and len(lines) == 1, text
    assert "[ERROR]" in lines[0] and expect in lines[0], text
    assert "Error: Expected lexeme" not in text and "/project/src" not in text


@pytest.mark.timeout(120)
@pytest.mark.parametrize("args,expect", [
    (["--policy", "telepathy"], "unknown policy 'telepathy'"),
    (["--policy", "greedy", "--policy", "cbls"], "give --policy once (every robot) or once per robot (3), got 2"),
    (["--policy", "cbls:lookahead_weight=7"], "'lookahead_weight': '7' is not in [0, 1]"),
    (["--rate", "-2"], "--rate: must be >= 0"),
    (["--start-nodes", "1,1,2"], "start nodes must be distinct"),
    (["--map", "atlantis"], "unknown map 'atlantis'"),
    (["--fake-robots"], "--fake-robots needs --world fleet"),
    (["--world", "fleet", "--namespace-pattern", "/robot"], "must contain '{i}' exactly once"),
    (["--world", "fleet", "--duration", "0.1"], "--duration 0.1 is less than one step of 0.25 s"),
    (["--world", "fleet", "--pose-type", "Twist"], "--pose-type: invalid choice: 'Twist'"),
    (["--world", "fleet", "--pose-source", "sometimes"], "--pose-source: invalid choice: 'sometimes'"),
    # the nodes' own checks of their topic names, made before any node starts
    (["--world", "fleet", "--goal-topic", "bad topic!"], "--goal-topic bad topic!: must be a relative ROS topic name"),
    (["--world", "fleet", "--pose-topic", "/abs"], "--pose-topic /abs: must be a relative ROS topic name"),
    (["--world", "fleet", "--goal-topic", "goal//pose"],
     "--goal-topic goal//pose: must be a relative ROS topic name (must not contain repeated '/')"),
    (["--rate", "1e-12"], "--rate: must be 0 (lockstep) or at least 1e-06"),
    (["--world", "fleet", "--namespace-first", "-1"], "--namespace-first: must be at least 0, got -1"),
    (["--world", "fleet", "--fake-robots", "--pose-mode", "gps"], "--pose-mode: invalid choice: 'gps'"),
    # a fleet run lasts --duration: a horizon or a rate given with it would be ignored
    (["--world", "fleet", "--steps", "100"], "--steps: not with --world fleet"),
    (["--world", "fleet", "--rate", "5"], "--rate: not with --world fleet"),
    (["--out", "{tmp}"], "cannot write {tmp}/run.json: it is a directory"),
    # what the nodes' parameters hold, an int64, checked before they start (they would crash)
    (["--seed", "99999999999999999999"], "--seed: 99999999999999999999 is over the limit of 9223372036854775807"),
    (["--entropy-bin", "9223372036854775808"], "over the limit of 9223372036854775807"),
    (["--world", "fleet", "--namespace-first", "99999999999999999999"], "over the limit of 9223372036854775807"),
    # and the 2^24 steps whose idleness a float32 carries exactly
    (["--steps", "16777217"], "--steps: 16777217 is over the limit of 16777216"),
    (["--world", "fleet", "--fake-robots", "--duration", "1e30"], "over the limit of 16777216"),
    # the fleet's flags, which --world sim would ignore
    (["--duration", "10"], "--duration needs --world fleet"),
    (["--arrival-radius", "2"], "--arrival-radius needs --world fleet"),
    (["--pose-topic", "odom"], "--pose-topic needs --world fleet"),
    (["--speed", "3"], "--speed needs --world fleet"),
    (["--use-sim-time"], "--use-sim-time needs --world fleet"),
    # the stand-ins' flags, which a fleet of real robots would ignore
    (["--world", "fleet", "--speed", "3"], "--speed needs --fake-robots"),
    (["--world", "fleet", "--noise", "0.1"], "--noise needs --fake-robots"),
    (["--world", "fleet", "--pose-mode", "amcl"], "--pose-mode needs --fake-robots"),
    # checked before a policy's note (gat_mat names its model on stderr)
    (["--policy", "gat_mat", "--duration", "10"], "--duration needs --world fleet"),
])
def test_launch_rejects_bad_arguments_with_one_line(args, expect, tmp_path):
    (tmp_path / "run.json").mkdir()  # what --out {tmp} would be written in
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    expect = expect.replace("{tmp}", str(tmp_path))
    base = {"--map": "grid", "--robots": "3", **({} if "fleet" in args else {"--steps": "100"})}
    for k in list(base):
        if k in args:
            base.pop(k)
    flat = [x for kv in base.items() for x in kv] + args
    t0 = time.monotonic()
    result = _patrol("launch", *flat)
    assert result.returncode == 2, result
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and expect in lines[0], result.stderr
    assert time.monotonic() - t0 < 60  # nothing was started


class Params:
    """`ros2 param get/describe/list/set` on one node, through rclpy's parameter client."""

    def __init__(self, peer, node: str, stack):
        from rclpy.parameter_client import AsyncParameterClient

        self.peer, self.stack = peer, stack
        self.client = AsyncParameterClient(peer.node, node)
        peer.spin_until(lambda: self.client.services_are_ready(), 30, f"{node}'s parameter services", stack)

    def _wait(self, future):
        self.peer.spin_until(future.done, 10, "a parameter service's answer", self.stack)
        return future.result()

    def get(self, name: str):
        from rclpy.parameter import parameter_value_to_python

        value = self._wait(self.client.get_parameters([name])).values[0]
        return value.type, parameter_value_to_python(value)

    def describe(self, name: str):
        return self._wait(self.client.describe_parameters([name])).descriptors[0]

    def names(self) -> list[str]:
        return list(self._wait(self.client.list_parameters()).result.names)

    def set(self, name: str, value):
        from rclpy.parameter import Parameter

        return self._wait(self.client.set_parameters([Parameter(name, value=value)])).results[0]


@pytest.mark.timeout(180)
def test_sim_time_empty_arrays_and_live_plugin_parameters(stack, peer, tmp_path):
    """use_sim_time:=true on every node (the simulator is the /clock source): the lockstep run
    completes and equals the offline one, since the nodes' timers run on the steady clock. An
    empty array (`start_nodes: []` in a params file, `-p attack_durations:=[]`, `-p
    start_nodes:=[]`) is the documented default, shown as an empty integer array. A plugin
    parameter given as an integer takes decimals live and back; the current plugin's parameters
    are declared with their descriptions, after a live switch too; an undeclared parameter is
    refused at runtime as at start-up."""
    from rcl_interfaces.msg import ParameterType

    out = tmp_path / "run.json"
    params = tmp_path / "sim.yaml"
    params.write_text("/**:\n  ros__parameters:\n    map: grid\n    robots: 3\n    steps: 200\n"
                      "    seed: 5\n    start_nodes: []  # drawn from the seed\n    use_sim_time: true\n")
    sim_time = {"use_sim_time": True}
    robot2 = tmp_path / "robot2.yaml"
    robot2.write_text("/**:\n  ros__parameters:\n    robot_id: 2\n    use_sim_time: true\n")
    team = [stack.node("policy", robot_id=0, policy="cbls", __ns="/robot_0", **sim_time,
                       **{"cbls.lookahead_weight": 1}),
            stack.node("policy", robot_id=1, __ns="/robot_1", **sim_time),
            # robot_id from a params file: it decides for robot 2, at /policy_node, and says
            # how to put it in /robot_2
            stack.command("policy2", [BIN / "patrol_policy_node", "--ros-args", "--params-file", robot2],
                          new_session=False)]
    others = [stack.node("coordinator", **sim_time),
              stack.node("metrics", output=str(out), attack_durations=[], **sim_time),
              stack.command("sim", [BIN / "patrol_sim_node", "--ros-args", "--params-file", params],
                            new_session=False),
              stack.node("fake", start_nodes=[])]
    wait_for(out.exists, 120, "the results file", stack)
    ros = read_results(out)
    ref = offline("grid", 3, ["cbls:lookahead_weight=1", "greedy", "greedy"], 5, 200)
    assert_same_run(ros, ref)  # the drawn start nodes and the map's default attacks included
    assert ros["steps"] == 200 and ros["params"]["0"]["lookahead_weight"] == 1.0

    empty = (ParameterType.PARAMETER_INTEGER_ARRAY, [])
    for node in ("/sim_node", "/metrics_node", "/fake_robots"):
        p = Params(peer, node, stack)
        name = "attack_durations" if node == "/metrics_node" else "start_nodes"
        assert p.get(name) == empty, node
        d = p.describe(name)
        assert d.type == ParameterType.PARAMETER_INTEGER_ARRAY and d.read_only and d.description
        assert not p.set(name, [1, 2, 3]).successful

    robot0 = Params(peer, "/robot_0/policy_node", stack)
    assert {f"cbls.{k}" for k in ("lookahead_weight", "min_count", "learning_rate")} <= set(robot0.names())
    d = robot0.describe("cbls.min_count")  # not given: declared with the plugin's words
    assert "lower clip of the pseudo-counts" in d.description and not d.read_only
    assert robot0.get("cbls.min_count") == (ParameterType.PARAMETER_DOUBLE, 0.5)
    assert robot0.get("cbls.lookahead_weight") == (ParameterType.PARAMETER_DOUBLE, 1.0)
    for value in (0.5, 1, 0.75):  # an integer start, decimals live, an integer again
        result = robot0.set("cbls.lookahead_weight", value)
        assert result.successful, result.reason
        assert robot0.get("cbls.lookahead_weight") == (ParameterType.PARAMETER_DOUBLE, float(value))
    result = robot0.set("cbls.lookahead_weight", 5)
    assert not result.successful and "5.0 is not in [0, 1]" in result.reason
    result = robot0.set("bogus", 1)
    assert not result.successful and "unknown parameter 'bogus' (known: policy, robot_id)" in result.reason
    assert "bogus" not in robot0.names()

    assert ("robot 2: this node is /policy_node; give it -r __ns:=/robot_2" in team[2].output()
            and "[WARN]" in team[2].output()), team[2].output()

    robot1 = Params(peer, "/robot_1/policy_node", stack)
    assert not any(n.startswith("cbls.") for n in robot1.names())
    assert robot1.set("policy", "cbls").successful
    assert "cbls.lookahead_weight" in robot1.names()
    assert "weight of the best neighbour" in robot1.describe("cbls.lookahead_weight").description
    wait_for(lambda: "policy greedy -> cbls" in team[1].output(), 10, "the live switch", stack)
    assert all(p.alive() for p in team + others), stack.logs()
    # (cbls's parameters in its order: 'prior' comes first)
    assert any("robot 0: policy cbls -> cbls {" in line and "'lookahead_weight': 0.75," in line
               for line in team[0].output().splitlines()), team[0].output()


@pytest.mark.timeout(120)
def test_params_files_of_any_yaml_style_and_undeclared_names_refused_live(stack, peer, tmp_path):
    """`start_nodes: []` / `attack_durations: []` in a params file in flow style, or with the
    `[]` on the next line, or under a node name nested in a namespace (rcl reads each as a
    parameter without a value, which had been a ValueError traceback), is the empty default as
    in block style; every node refuses a
    parameter nobody declared at runtime with the start-up reason."""
    from rcl_interfaces.msg import ParameterType

    flow = tmp_path / "metrics.yaml"
    flow.write_text("/**: {ros__parameters: {entropy_bin: 7, attack_durations: [], "
                    "publish_rate: 2}}\n")
    next_line = tmp_path / "fake.yaml"
    next_line.write_text("# stand-ins\n/**:\n  ros__parameters:\n    robots: 2\n    start_nodes:\n"
                         "      []\n    seed: 3\n")
    sim = tmp_path / "sim.yaml"
    sim.write_text("/**:\n  sim_node:\n    ros__parameters: {start_nodes: [ ], robots: 2, map: 'grid',\n"
                   "      wait_for_metrics: false, seed: 9}\n")  # node names nested in a namespace
    procs = {"/metrics_node": stack.command("metrics", [BIN / "patrol_metrics_node", "--ros-args",
                                                        "--params-file", flow], new_session=False),
             "/fake_robots": stack.command("fake", [BIN / "patrol_fake_robots", "--ros-args",
                                                    "--params-file", next_line], new_session=False),
             "/sim_node": stack.command("sim", [BIN / "patrol_sim_node", "--ros-args",
                                                "--params-file", sim], new_session=False)}
    empty = (ParameterType.PARAMETER_INTEGER_ARRAY, [])
    given = {"/metrics_node": ("entropy_bin", 7), "/fake_robots": ("robots", 2),
             "/sim_node": ("seed", 9)}
    for node in ("/metrics_node", "/fake_robots", "/sim_node", "/coordinator_node"):
        if node == "/coordinator_node":
            procs[node] = stack.node("coordinator")
        p = Params(peer, node, stack)
        if node in given:
            name, value = given[node]
            assert p.get(name)[1] == value, node
            array = "attack_durations" if node == "/metrics_node" else "start_nodes"
            assert p.get(array) == empty, node
        result = p.set("bogus", 1)
        assert not result.successful and "unknown parameter 'bogus' (known: " in result.reason, \
            (node, result.reason)
        assert "bogus" not in p.names()
    for proc in procs.values():
        assert proc.alive() and "Traceback" not in proc.output(), proc.output()
