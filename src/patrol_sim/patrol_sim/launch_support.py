"""What the launch files (share/patrol_sim/launch/*.launch.py) share: the policy nodes, the
coordinator and the metrics node of a run, and RViz. The `launch` packages are imported inside
the functions, so this module (and the launch files) can be imported where they are missing.

A finite run ends the launch: the metrics node runs with `exit_after_run` and is the launch's
required node (`on_exit=Shutdown()`): once it has written the results of a complete run it exits
with status 0, and `ros2 launch` stops every other node (SIGINT) and ends with status 0.

A node the run cannot go on without ends the launch too when it exits: the sim or fleet node, the
coordinator, the stand-in robots, and a policy node that refused its parameters (status 2). A
policy node that dies otherwise does not: the coordinator's fallback decides for its robot until
it is back, as it would for a robot on a flaky link.

Launch arguments are read as launch reads them: a boolean is true/false or 1/0 (any case) and
anything else is an error naming the argument; a number may be given as 3 or 3.0; a word with a
fixed set of values (`order`, `pose_source`, `pose_mode`) must be one of them.
"""

from __future__ import annotations

import math
from typing import Callable

# launch argument -> (default, description), shared by both launch files
COMMON_ARGUMENTS = {
    "map": ("grid", "bundled map name or a .yaml/.graph path"),
    "robots": ("3", "team size N"),
    "policy": ("greedy", "NAME[:k=v,...] for every robot, or one per robot separated by ';'"),
    "seed": ("0", "run seed"),
    "order": ("id", "decision order: id or random"),
    "decision_timeout": ("1.0", "seconds before the fallback decides for a silent robot"),
    "output": ("", "results file of the metrics node (JSON); empty = none"),
    "step_duration": ("1.0", "seconds per step"),
    "fallback": ("greedy", "built-in policy that decides for a silent robot"),
    "entropy_bin": ("10", "H_G bin width (steps)"),
    "start_nodes": ("", "start patrol indices, one per robot, e.g. 0,5,10; empty = drawn from the seed"),
    "attack_durations": ("", "attack lengths (steps), e.g. 20,40; empty = the map's default"),
    "use_sim_time": ("false", "every node follows /clock (Gazebo) instead of the system clock"),
    "rviz": ("false", "also start RViz with the patrol config"),
}


def robot_specs(text: str, robots: int):
    """'greedy' or 'greedy;cbls:k=v;random' -> [(name, {key: value})] per robot."""
    from patrol_sim.policy import parse_policy_spec

    specs = [s.strip() for s in text.split(";") if s.strip()] or ["greedy"]
    if len(specs) not in (1, robots):
        raise ValueError(f"policy: give one spec or one per robot ({robots}), got {len(specs)}")
    parsed = [parse_policy_spec(s) for s in specs]
    return parsed * robots if len(parsed) == 1 else parsed


def launch_bool(name: str, text: str) -> bool:
    """A boolean launch argument, as launch's own conditions read one."""
    value = text.strip().lower()
    if value not in ("true", "false", "1", "0"):
        raise ValueError(f"launch argument '{name}': expected true or false, got {text!r}")
    return value in ("true", "1")


def launch_number(name: str, text: str, kind: type):
    """An int or float launch argument; an int may be written 3.0, as the nodes accept it. ASCII
    only: float() would also take '1_0' and non-ASCII digits, and an int read through a float
    loses its digits past 2**53."""
    from patrol_msgs_py.protocol import decimal_int

    text = text.strip()
    if kind is int and decimal_int(text) is not None:
        return decimal_int(text)
    try:
        value = float(text) if text.isascii() and "_" not in text else math.nan
    except ValueError:
        value = math.nan
    if kind is int and value.is_integer():
        return int(value)
    if kind is float and math.isfinite(value):
        return value
    what = "an integer" if kind is int else "a number"
    raise ValueError(f"launch argument '{name}': expected {what}, got {text!r}")


def launch_int_list(name: str, text: str) -> list[int]:
    """A comma-separated list of integers ("0,5,10", or "0, 5, 10": a launch argument is often
    written with spaces), each item read as `patrol launch` reads its flag (`commands.int_list`:
    an empty item is refused); empty = []."""
    import argparse

    from patrol_sim.commands import int_list

    try:
        return int_list(",".join(item.strip() for item in text.split(",")) if text.strip() else "")
    except argparse.ArgumentTypeError as exc:
        raise ValueError(f"launch argument '{name}': {exc}") from None


def launch_choice(name: str, text: str, choices: tuple[str, ...]) -> str:
    """A launch argument that takes one of `choices`, checked before any node starts."""
    value = text.strip()
    if value not in choices:
        raise ValueError(f"launch argument '{name}': expected one of {', '.join(choices)}, got {text!r}")
    return value


def required(what: str):
    """on_exit for a node the run needs: its exit ends the launch."""
    from launch.actions import Shutdown

    return Shutdown(reason=f"{what} exited")


def _ends_the_launch_if_refused(event, context):
    """on_exit of a policy node: status 2 (it refused its parameters, at start-up) ends the
    launch; any other exit leaves its robot to the coordinator's fallback."""
    from launch.actions import Shutdown

    if event.returncode == 2:
        return [Shutdown(reason="a policy node refused its parameters")]
    return None


def sim_time(arg: Callable[[str], str]) -> dict:
    """The `use_sim_time` parameter of the simulator, fleet node and stand-ins (argument
    use_sim_time, which Nav2's launch files give to every node)."""
    return {"use_sim_time": launch_bool("use_sim_time", arg("use_sim_time"))}


def start_nodes(arg: Callable[[str], str]) -> dict:
    """The `start_nodes` parameter when the argument gives any (else the node draws them)."""
    nodes = launch_int_list("start_nodes", arg("start_nodes"))
    return {"start_nodes": nodes} if nodes else {}


def stack_nodes(arg: Callable[[str], str], finite: bool) -> list:
    """Policy nodes (one per robot, namespace /robot_<i>), coordinator and metrics node, plus RViz
    when asked. `arg(name)` is a launch argument's value; `finite`: the run has an end, so the
    launch ends with it; with use_sim_time:=true every one of them follows /clock."""
    from launch.actions import ExecuteProcess, Shutdown
    from launch_ros.actions import Node

    from patrol_sim.engine import ORDERS

    use_sim_time = sim_time(arg)["use_sim_time"]
    clock = {"use_sim_time": True} if use_sim_time else {}
    attacks = launch_int_list("attack_durations", arg("attack_durations"))
    robots = launch_number("robots", arg("robots"), int)
    actions = []
    for r, (name, params) in enumerate(robot_specs(arg("policy"), robots)):
        plugin = {f"{name}.{k}": v for k, v in params.items()}
        actions.append(Node(package="patrol_policy", executable="policy_node", name="policy_node",
                            namespace=f"robot_{r}", output="screen",
                            parameters=[{"robot_id": r, "policy": name, **plugin, **clock}],
                            on_exit=_ends_the_launch_if_refused))
    actions.append(Node(package="patrol_policy", executable="coordinator_node", output="screen",
                        parameters=[{"order": launch_choice("order", arg("order"), ORDERS), "decision_timeout": launch_number(
                            "decision_timeout", arg("decision_timeout"), float),
                            "fallback": arg("fallback"), **clock}],
                        on_exit=required("coordinator_node")))
    actions.append(Node(package="patrol_sim", executable="metrics_node", output="screen",
                        parameters=[{"output": arg("output"), "exit_after_run": finite,
                                     "entropy_bin": launch_number("entropy_bin", arg("entropy_bin"), int),
                                     **({"attack_durations": attacks} if attacks else {}), **clock}],
                        on_exit=Shutdown(reason="the run is complete") if finite
                        else required("metrics_node")))
    if launch_bool("rviz", arg("rviz")):
        from ament_index_python.packages import get_package_share_directory

        config = f"{get_package_share_directory('patrol_sim')}/config/patrol.rviz"
        sim_clock = ["--ros-args", "-p", "use_sim_time:=true"] if use_sim_time else []
        actions.append(ExecuteProcess(cmd=["rviz2", "-d", config, *sim_clock], output="screen"))
    return actions


def launch_description(arguments: dict, make_nodes: Callable) -> object:
    """A LaunchDescription declaring `arguments` and running `make_nodes(arg)` once they are
    known."""
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction
    from launch.substitutions import LaunchConfiguration

    def nodes(context, *args, **kwargs):
        return make_nodes(lambda name: LaunchConfiguration(name).perform(context))

    return LaunchDescription(
        [DeclareLaunchArgument(k, default_value=v, description=d) for k, (v, d) in arguments.items()]
        + [OpaqueFunction(function=nodes)])
