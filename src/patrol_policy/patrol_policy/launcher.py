"""`patrol launch`: the whole ROS 2 stack as separate processes, supervised.

    patrol launch --map grid --robots 3 --policy greedy --steps 5000 --seed 0 [--rate 0] [--out DIR]
    patrol launch --world fleet --fake-robots --map grid --robots 3 --policy gat_mat --duration 120

Starts one policy node per robot, the coordinator, the metrics node and the simulator (in that
order; any order works), shows progress from /patrol/metrics, and when the metrics node reports
the run complete prints the final metrics and stops every node with SIGINT (SIGKILL after a
deadline). `--world fleet` puts the fleet node in the simulator's place: it drives robots that
move by themselves (Nav2 robots, or with `--fake-robots` kinematic stand-ins it starts too) for
`--duration` seconds of the ROS clock, and the report adds the fleet's counts. `--policy` once applies to every robot; given N times it is per robot. `--out DIR`
keeps the metrics node's results file as DIR/run.json. Exit status: 0 when the run completed
and every node stopped cleanly, 1 when a node failed, 2 for bad arguments, 130 when interrupted
(the results of the steps done are still written and printed).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import tempfile
import time
from pathlib import Path

from patrol_msgs_py.protocol import FLOAT32_EXACT, SEED_MAX

from patrol_sim.cli import CLIError
from patrol_sim.commands import (add_attack_argument, add_run_arguments, int_in, int_list,
                                 load_team_map, output_path)
from patrol_sim.fleet import POSE_SOURCES
from patrol_sim.kinematics import POSE_MODES


def _float_at_least(lo: float, strict: bool):
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got '{text}'") from None
        if v != v or v in (float("inf"), float("-inf")) or v < lo or (strict and v == lo):
            raise argparse.ArgumentTypeError(f"must be {'>' if strict else '>='} {lo:g}, got {text}")
        return v
    return parse


SIM_STEPS = 5000  # --steps of the simulated world
# what the nodes' parameters hold, checked here so that a bad value ends with one line before
# any node starts: an int64, and the steps whose idleness a float32 carries exactly
INT64 = " (2^63 - 1, a ROS integer parameter)"
STEPS_LIMIT = " (2^24: idleness travels as float32)"
# the flags of --world fleet; None in the parsed arguments = not given, which --world sim refuses
# (it would ignore them). Their defaults are the nodes' own parameter defaults (fleet_node's and
# fake_robots'), but for these three of patrol launch's own:
LAUNCH_FLEET_DEFAULTS = {"fake_robots": False, "duration": 120.0, "use_sim_time": False}
FLEET_NODE_FLAGS = ("arrival_radius", "pose_timeout", "goal_timeout_factor", "namespace_pattern",
                    "namespace_first", "pose_topic", "pose_type", "pose_source", "goal_topic",
                    "frame_id")
FAKE_ROBOTS_FLAGS = ("speed", "noise", "pose_mode")


def launch_command(sub, name):
    # the examples as written, a line each (argparse would run them into one paragraph)
    p = sub.add_parser(name, help="run the ROS 2 node stack (sim, coordinator, metrics, policy nodes)",
                       description="examples:\n" + __doc__.split("\n\n")[1] if __doc__ else None,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_arguments(p)
    for action in p._actions:  # the shared flag means something else here
        if action.dest == "policy":
            action.help = "policy with plugin parameters: once for every robot, or once per robot (default greedy)"
        elif action.dest == "seed":
            action.type = int_in(0, SEED_MAX, "non-negative", INT64)
            action.help = "run seed (start nodes, decision order, each robot's random stream)"
        elif action.dest == "steps":  # None: not given, which --world fleet needs to know
            action.default = None
            action.type = int_in(1, FLOAT32_EXACT, "positive", STEPS_LIMIT)
            action.help = (f"horizon T, at most {FLOAT32_EXACT} (default {SIM_STEPS}; --world "
                           f"fleet: from --duration)")
    p.add_argument("--rate", type=_float_at_least(0.0, False), default=None,
                   help="steps per second; 0 = lockstep, deterministic (default 0; not with "
                        "--world fleet)")
    p.add_argument("--out", type=output_path,
                   help="directory for run.json (the metrics node's results file)")
    p.add_argument("--start-nodes", type=int_list, default=None,
                   help="fixed start nodes (patrol indices), e.g. 0,5,10; default: drawn from the seed")
    p.add_argument("--entropy-bin", type=int_in(1, SEED_MAX, "positive", INT64), default=10,
                   help="H_G bin width (default 10)")
    add_attack_argument(p)
    p.add_argument("--step-duration", type=_float_at_least(0.0, True), default=None,
                   help="seconds per step (default 1.0; --world fleet: 0.25)")
    p.add_argument("--decision-timeout", type=_float_at_least(0.0, True), default=1.0,
                   help="seconds before the coordinator decides for a silent robot (default 1.0)")
    p.add_argument("--fallback", default="greedy",
                   help="built-in policy the coordinator uses for a silent robot (default greedy)")
    p.add_argument("--start-timeout", type=_float_at_least(0.0, True), default=120.0,
                   help="seconds the stack may take to come up (default 120)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    fleet = p.add_argument_group("--world fleet (robots that drive themselves; docs/fleet.md)")
    fleet.add_argument("--world", choices=("sim", "fleet"), default="sim",
                       help="sim: the simulator node; fleet: the fleet node drives real, Nav2 or stand-in robots")
    fleet.add_argument("--fake-robots", action="store_true", default=None, help="also start kinematic stand-in robots")
    fleet.add_argument("--duration", type=_float_at_least(0.0, True), default=None,
                       help="run length in seconds of the ROS clock (default 120)")
    fleet.add_argument("--arrival-radius", type=_float_at_least(0.0, True), default=None,
                       help="metres: a robot this close to its target has visited it (default 0.5)")
    fleet.add_argument("--pose-timeout", type=_float_at_least(0.0, True), default=None,
                       help="seconds without a pose before a robot is left out (default 2)")
    fleet.add_argument("--goal-timeout-factor", type=_float_at_least(1.0, False), default=None,
                       help="a goal is resent, then dropped, after this x its expected time (default 3)")
    fleet.add_argument("--namespace-pattern", default=None,
                       help="robot namespace, {i} = robot number (default /robot_{i})")
    fleet.add_argument("--namespace-first", type=int_in(0, SEED_MAX, "non-negative", INT64), default=None,
                       help="the number of robot 0 (1 for Nav2's robot1, robot2, ...; default 0)")
    fleet.add_argument("--pose-topic", default=None, help="pose topic per robot (default amcl_pose)")
    fleet.add_argument("--pose-type", default=None,
                       choices=("PoseWithCovarianceStamped", "Odometry", "PoseStamped"),
                       help="pose message type (default PoseWithCovarianceStamped)")
    fleet.add_argument("--pose-source", default=None, choices=POSE_SOURCES,
                       help="what a robot's silence means: continuous (lost after --pose-timeout), "
                            "on_motion (AMCL: lost only with no pose publisher left), auto (on_motion "
                            "for latched poses; default)")
    fleet.add_argument("--goal-topic", default=None, help="goal topic per robot (default goal_pose)")
    fleet.add_argument("--frame-id", default=None, help="frame of goals and poses (default: the map's)")
    fleet.add_argument("--use-sim-time", action="store_true", default=None, help="follow /clock (Gazebo)")
    fleet.add_argument("--speed", type=_float_at_least(0.0, False), default=None,
                       help="stand-ins: m/s (default 0 = the map's pace: an edge of w steps takes w steps)")
    fleet.add_argument("--noise", type=_float_at_least(0.0, False), default=None,
                       help="stand-ins: standard deviation (m) of their poses (default 0)")
    fleet.add_argument("--pose-mode", default=None, choices=POSE_MODES,
                       help="stand-ins: continuous (20 Hz; default) or amcl (latched, on motion, as AMCL)")
    p.add_argument("--verbose", action="store_true", help="show every log line of every node")
    p.set_defaults(run=run_launch)


def fleet_defaults(args) -> None:
    """Refuse the --world fleet flags with --world sim, and the stand-ins' flags without
    --fake-robots, which would ignore them; then fill in their defaults."""
    names = (*LAUNCH_FLEET_DEFAULTS, *FLEET_NODE_FLAGS, *FAKE_ROBOTS_FLAGS)
    needs = ({name: "--world fleet" for name in names} if args.world != "fleet" else
             {} if args.fake_robots else {name: "--fake-robots" for name in FAKE_ROBOTS_FLAGS})
    for name, what in needs.items():
        if getattr(args, name) is not None:
            raise CLIError(f"--{name.replace('_', '-')} needs {what}")
    if args.world != "fleet":
        return
    from patrol_sim import fake_robots_node, fleet_node

    defaults = {**{s.name: s.default for s in fleet_node.PARAMS if s.name in FLEET_NODE_FLAGS},
                **{s.name: s.default for s in fake_robots_node.PARAMS if s.name in FAKE_ROBOTS_FLAGS},
                **LAUNCH_FLEET_DEFAULTS}
    for name in names:
        if getattr(args, name) is None:
            setattr(args, name, defaults[name])


def check_world(args) -> None:
    """The flags of the world chosen (--world), checked and completed with its defaults."""
    if args.step_duration is None:
        args.step_duration = 0.25 if args.world == "fleet" else 1.0
    fleet_defaults(args)
    if args.world == "fleet":
        # the robots' own motion sets the pace, and --duration the length
        given = [flag for flag, v in (("--steps", args.steps), ("--rate", args.rate)) if v is not None]
        if given:
            raise CLIError(f"{' and '.join(given)}: not with --world fleet, whose run lasts "
                           f"--duration seconds of the robots' own motion")
        args.rate = 0.0
        from patrol_sim.fleet_node import ROBOT_TOPIC_PARAMS

        for spec in ROBOT_TOPIC_PARAMS:  # the nodes' own checks, before any node starts
            value = getattr(args, spec.name)
            problem = spec.check(value) if spec.check is not None else None
            if problem:
                raise CLIError(f"--{spec.name.replace('_', '-')} {value}: {problem}")
        args.steps = fleet_steps(args.duration, args.step_duration)
        if args.steps < 1:
            raise CLIError(f"--duration {args.duration:g} is less than one step of {args.step_duration:g} s")
        if args.steps > FLOAT32_EXACT:
            raise CLIError(f"--duration {args.duration:g} is {args.steps} steps of "
                           f"{args.step_duration:g} s, over the limit of {FLOAT32_EXACT}{STEPS_LIMIT}")
    else:
        args.steps = SIM_STEPS if args.steps is None else args.steps
        args.rate = 0.0 if args.rate is None else args.rate
        from patrol_msgs_py.ros.runtime import rate_problem

        problem = rate_problem(args.rate, "lockstep")  # the sim node's own check
        if problem:
            raise CLIError(f"--rate: {problem}, got {args.rate:g}")


# -- arguments -> node command lines ---------------------------------------------------------------
def robot_policies(specs: list[str] | None, patrol_map, robots: int, seed: int) -> list[tuple[str, dict]]:
    """--policy given once (every robot) or once per robot -> (name, raw params) per robot,
    each built once here (a missing model file, say, fails now with one line, not in a node)."""
    from patrol_sim.policy import make_policy, parse_policy_spec

    specs = specs or ["greedy"]
    if len(specs) not in (1, robots):
        raise CLIError(f"give --policy once (every robot) or once per robot ({robots}), got {len(specs)}")
    out = [parse_policy_spec(spec) for spec in specs]
    out = out * robots if len(out) == 1 else out
    notes = []
    for r, (name, raw) in enumerate(out):
        note = make_policy(name, patrol_map, r, robots, seed, raw).note
        if note and note not in notes:
            notes.append(note)
            print(note, file=sys.stderr)
    return out


def plan_nodes(args, results_path: str, robots: list[tuple[str, dict]]):
    from patrol_policy.ros_processes import NodeProcess, find_executable, ros_args

    nodes = []
    for r, (name, raw) in enumerate(robots):
        params = {"robot_id": r, "policy": name, **{f"{name}.{k}": v for k, v in raw.items()}}
        nodes.append(NodeProcess(f"robot_{r}/policy_node",
                                 [find_executable("patrol_policy", "policy_node"),
                                  *ros_args(params, {"__ns": f"/robot_{r}"})], "policy"))
    nodes.append(NodeProcess("coordinator_node", [
        find_executable("patrol_policy", "coordinator_node"),
        *ros_args({"order": args.order, "decision_timeout": args.decision_timeout,
                   "fallback": args.fallback})], "coordinator"))
    nodes.append(NodeProcess("metrics_node", [
        find_executable("patrol_sim", "metrics_node"),
        *ros_args({"entropy_bin": args.entropy_bin, "output": results_path,
                   **({"attack_durations": args.attack_durations} if args.attack_durations else {})})],
        "metrics"))
    map_arg = str(Path(args.map).resolve()) if os.sep in args.map or Path(args.map).is_file() else args.map
    if args.world == "fleet":
        return nodes + fleet_nodes(args, map_arg)
    sim = {"map": map_arg, "robots": args.robots, "steps": args.steps, "seed": args.seed, "rate": args.rate,
           "step_duration": args.step_duration}
    if args.start_nodes:
        sim["start_nodes"] = args.start_nodes
    nodes.append(NodeProcess("sim_node", [find_executable("patrol_sim", "sim_node"),
                                          *ros_args(sim)], "sim"))
    return nodes


def fleet_nodes(args, map_arg: str):
    """The fleet node (in the simulator's place, role "sim") and, with --fake-robots, the
    stand-in robots."""
    from patrol_policy.ros_processes import NodeProcess, find_executable, ros_args

    shared = {"map": map_arg, "robots": args.robots, "seed": args.seed,
              "step_duration": args.step_duration, "arrival_radius": args.arrival_radius,
              "namespace_pattern": args.namespace_pattern, "namespace_first": args.namespace_first,
              "goal_topic": args.goal_topic, "pose_topic": args.pose_topic, "pose_type": args.pose_type,
              "use_sim_time": args.use_sim_time}
    if args.frame_id:  # (an empty -p value would not be a string)
        shared["frame_id"] = args.frame_id
    nodes = []
    if args.fake_robots:
        fake = {**shared, "speed": args.speed, "noise": args.noise, "pose_mode": args.pose_mode}
        if args.start_nodes:
            fake["start_nodes"] = args.start_nodes
        nodes.append(NodeProcess("fake_robots", [find_executable("patrol_sim", "fake_robots"),
                                                 *ros_args(fake)], "robots"))
    fleet = {**shared, "duration": args.duration, "pose_timeout": args.pose_timeout,
             "goal_timeout_factor": args.goal_timeout_factor, "pose_source": args.pose_source}
    nodes.append(NodeProcess("fleet_node", [find_executable("patrol_sim", "fleet_node"),
                                            *ros_args(fleet)], "sim"))
    return nodes


def fleet_steps(duration: float, step_duration: float) -> int:
    """T of a fleet run: its duration in whole steps (the fleet node's rule)."""
    return round(duration / step_duration)


# -- supervision -----------------------------------------------------------------------------------
class _Signals:
    def __init__(self):
        self.count = 0
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, self._on)

    def _on(self, signum, frame):
        self.count += 1

    def ignore_rest(self):
        # Every node is stopped and only the report is left; a late Ctrl-C must not turn a clean
        # end into a KeyboardInterrupt, nor (during interpreter exit, when Python restores the
        # default action) into death by SIGINT.
        from patrol_msgs_py.ros.runtime import ignore_stop_signals

        ignore_stop_signals()


def _file_id(path: Path):
    try:
        st = path.stat()
    except FileNotFoundError:
        return None
    return (st.st_ino, st.st_mtime_ns, st.st_size)


def run_launch(args) -> int:
    from patrol_sim.engine import check_start_nodes
    from patrol_sim.files import prepare_output_dir
    from patrol_sim.policy import check_policy

    from patrol_msgs_py.ros.runtime import domain_id_problem

    problem = domain_id_problem()
    if problem is not None:
        raise CLIError(problem)
    check_world(args)  # the flags alone first: a policy's note comes after them
    check_policy(args.fallback, {})
    m = load_team_map(args)
    robots = robot_policies(args.policy, m, args.robots, args.seed)
    if args.start_nodes is not None:
        check_start_nodes(m, args.robots, args.start_nodes)
    tmp = None
    if args.out:
        out_dir = prepare_output_dir(args.out, ["run.json"])
    else:
        tmp = tempfile.TemporaryDirectory(prefix="patrol-launch-")
        out_dir = Path(tmp.name)
    results = out_dir / "run.json"
    try:
        nodes = plan_nodes(args, str(results.resolve()), robots)
    except FileNotFoundError as exc:
        raise CLIError(str(exc)) from None
    try:
        return _supervise(args, m, robots, nodes, results)
    finally:
        if tmp is not None:
            tmp.cleanup()


def _supervise(args, m, robots, nodes, results: Path) -> int:
    from tqdm import tqdm

    from patrol_policy import ros_processes as rp

    names = sorted({n for n, _ in robots})
    label = names[0] if len(names) == 1 else "per robot: " + ", ".join(n for n, _ in robots)
    if args.world == "fleet":
        mode = (f"fleet: {args.duration:g} s in steps of {args.step_duration:g} s, "
                + ("stand-in robots" if args.fake_robots else f"robots at {args.namespace_pattern}"))
    else:
        mode = "lockstep" if args.rate == 0 else f"{args.rate:g} steps/s"
    print(f"patrol launch: map {m.name}, {args.robots} robots, policy {label}, T = {args.steps}, "
          f"seed {args.seed}, {mode}", flush=True)
    before = _file_id(results)
    env = rp.node_env()
    signals = _Signals()
    bar = tqdm(total=args.steps, desc="run", unit="step", file=sys.stderr, dynamic_ncols=True,
               disable=args.no_progress or None)

    started = False  # the simulator has said it is starting the run

    def on_line(node, line):
        nonlocal started
        if node.role == "sim" and "starting the run" in line:
            # Our own monitor may not have joined discovery yet: the sim's word is the start.
            started = True
        if args.verbose or "[WARN]" in line or "[ERROR]" in line or "Traceback" in line:
            bar.write(f"[{node.label}] {line}", file=sys.stderr)

    monitor = None
    failed: list[str] = []
    outcome = "failed"
    try:
        monitor = _Monitor()  # first, so that it has joined the graph when the run starts
        for n in nodes:
            rp.start(n, env)
            rp.read_output(n, on_line)
        t_start = time.monotonic()
        shown_tenth = 0
        while True:
            monitor.spin(0.1)
            if monitor.step is not None:
                bar.n = min(monitor.step, args.steps)
                bar.set_postfix_str(f"AGI {monitor.agi:.2f} H_G {monitor.entropy:.2f}", refresh=True)
                tenth = 10 * monitor.step // args.steps
                if bar.disable and not args.no_progress and tenth > shown_tenth:
                    shown_tenth = tenth  # no terminal for a bar: a line per tenth of the run
                    print(f"  t = {monitor.step}/{args.steps}  AGI {monitor.agi:.2f}  "
                          f"H_G {monitor.entropy:.2f}", file=sys.stderr, flush=True)
            if signals.count:
                outcome = "interrupted"
                break
            if monitor.final or _file_id(results) != before:
                outcome = "complete"
                break
            for n in nodes:
                code = n.returncode
                if code is None or n.label in failed:
                    continue
                failed.append(n.label)
                bar.write(f"patrol launch: {n.label} exited with status {code} before the run ended",
                          file=sys.stderr)
                for line in list(n.tail)[-8:]:
                    bar.write(f"  | {line}", file=sys.stderr)
            running = started or monitor.step is not None
            if failed and (not running or any(n.role != "policy" and n.label in failed
                                              for n in nodes)):
                break  # before the start every node is needed; after it, all but policy nodes
            if monitor.step is None and time.monotonic() - t_start > args.start_timeout:
                bar.write(f"patrol launch: the stack did not start within {args.start_timeout:g} s",
                          file=sys.stderr)
                failed.append("start-up")
                break
        if outcome == "complete":  # give the results file its last moment
            deadline = time.monotonic() + 5.0
            while _file_id(results) == before and time.monotonic() < deadline:
                monitor.spin(0.05)
            monitor.spin_for(4.0)  # latched end status; DDS may need a re-announcement (<= 3 s) to match us
    except BaseException:
        if monitor is not None:
            monitor.close()
        raise
    finally:
        bar.close()
        sim_first = sorted(nodes, key=lambda n: {"sim": 0, "coordinator": 1, "policy": 2, "metrics": 3,
                                                 "robots": 4}[n.role])
        rp.stop(sim_first, deadline_s=10.0)
        stats = monitor.end_stats if monitor is not None else None
        signals.ignore_rest()
    code = 1
    try:
        code = _finish(args, nodes, failed, results, before, stats, outcome)
        return code
    finally:
        if monitor is not None:
            _close_monitor(monitor, code)


def _close_monitor(monitor, code: int) -> None:
    """Last, once the report is out: our own DDS teardown can block like a node's (see
    patrol_msgs_py.ros.runtime._StopWatchdog), so it gets STOP_GRACE_S, then the process ends
    with `code` (an ExitTimer: that works even if the teardown holds the GIL)."""
    from patrol_msgs_py.ros.exit_timer import ExitTimer
    from patrol_msgs_py.ros.runtime import STOP_GRACE_S

    sys.stdout.flush()  # an ExitTimer's _exit would drop what is still buffered
    sys.stderr.flush()
    timer = ExitTimer.start(STOP_GRACE_S, code)
    monitor.close()
    if timer is not None:
        timer.cancel()


def _finish(args, nodes, failed, results: Path, before, stats, outcome) -> int:
    """Report the nodes that failed and the results. -> the exit status."""
    for n in nodes:
        if n.returncode not in (0, None) and n.label not in failed:
            failed.append(n.label)
            print(f"patrol launch: {n.label} exited with status {n.returncode}", file=sys.stderr)
            # one we SIGKILLed printed its threads' stacks first (rp.stop): show all we kept
            shown = len(n.tail) if n.returncode == -signal.SIGKILL else 8
            for line in list(n.tail)[-shown:]:
                print(f"  | {line}", file=sys.stderr)
    record = None
    if _file_id(results) != before:
        record = json.loads(results.read_text())
    _report(args, record, stats, results if args.out else None, outcome)
    if failed:
        return 1
    if outcome == "interrupted":
        return 130
    return 0 if record is not None else 1


def _report(args, record, stats, path, outcome):
    if record is None:
        print("patrol launch: no results were written", file=sys.stderr)
        return
    head = "final metrics" if outcome == "complete" and record["steps"] == args.steps else \
        f"metrics of the {record['steps']} steps done ({outcome})"
    print(f"{head}: AGI {record['agi']:.3f}  H_G {record['entropy']:.3f}  "
          f"worst idleness {record['worst_idleness']}  ({record['decisions']} decisions, "
          f"T = {record['steps']})")
    for d, fig in (record.get("attacks") or {}).items():
        print(f"attack of {d} steps caught: "
              + "  ".join(f"{k} {'null' if v is None else f'{v:.3f}'}" for k, v in fig.items()))
    missed = record.get("missed_steps", 0)
    if missed:
        print(f"the metrics node missed the idleness of {missed} steps and rebuilt the visits "
              f"after them: these metrics are not the run's own")
    fallbacks = record.get("fallback_decisions", 0)
    if fallbacks:
        print(f"{fallbacks} of {record['decisions']} decisions were made by the coordinator's "
              f"fallback ({args.fallback}), not by the policy nodes: this run is not the offline "
              f"one (a node that died, declined or was slower than --decision-timeout "
              f"{args.decision_timeout:g} s)")
    fleet = record.get("fleet")
    if isinstance(fleet, dict):
        print(fleet_summary(fleet))
    if stats:
        lat = stats.get("round_latency_ms") or {}
        sps = stats.get("steps_per_s")
        line = f"{'fleet' if fleet else 'simulator'}: {record['steps']} steps in {stats.get('wall_s', 0):.2f} s"
        if sps:
            line += f" ({sps:.0f} steps/s)"
        if lat:
            line += f"; decision round p50 {lat['p50']:.2f} ms, p99 {lat['p99']:.2f} ms"
        print(line)
    if path is not None:
        print(f"results in {path}")


def fleet_summary(fleet: dict) -> str:
    poses = fleet.get("dropped_poses", {})
    return (f"fleet: {fleet.get('goals_sent', 0)} goals sent, {fleet.get('arrivals', 0)} arrivals, "
            f"{fleet.get('resends', 0)} resent, {fleet.get('dropped_goals', 0)} dropped goals, "
            f"{fleet.get('lost', 0)} lost, {fleet.get('rejoined', 0)} rejoined; dropped poses: "
            + ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in poses.items()))


class _Monitor:
    """The launcher's own ROS node: progress from /patrol/metrics, timings from /patrol/sim_status."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        from std_msgs.msg import String

        from patrol_msgs_py import names
        from patrol_msgs_py.ros import qos

        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("patrol_launch", context=self.context,
                                      start_parameter_services=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.step = None
        self.agi = self.entropy = 0.0
        self.final = None
        self.end_stats = None
        self.node.create_subscription(DiagnosticArray, names.METRICS, self._on_metrics, qos.FINAL_STATE)
        self.node.create_subscription(String, names.SIM_STATUS, self._on_status, qos.STATUS)

    def _on_metrics(self, msg):
        from patrol_msgs_py.protocol import WireError
        from patrol_msgs_py.ros.codecs import decode_metrics

        try:
            m = decode_metrics(msg)
        except WireError:
            return
        self.step, self.agi, self.entropy = m["step"], m["agi"], m["entropy"]
        if m["message"] in ("complete", "interrupted"):
            self.final = m

    def _on_status(self, msg):
        from patrol_msgs_py import protocol

        try:
            kind, body = protocol.parse(msg.data)
        except protocol.WireError:
            return
        if kind == "sim_status" and body.get("state") == "end" and isinstance(body.get("stats"), dict):
            self.end_stats = body["stats"]

    def spin(self, timeout: float):
        self.executor.spin_once(timeout_sec=timeout)

    def spin_for(self, seconds: float):
        end = time.monotonic() + seconds
        while time.monotonic() < end and self.end_stats is None:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self):
        try:
            self.node.destroy_node()
        finally:
            self.rclpy.try_shutdown(context=self.context)
