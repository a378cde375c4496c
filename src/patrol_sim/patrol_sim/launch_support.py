"""What the launch files (share/patrol_sim/launch/*.launch.py) share: the policy nodes, the
coordinator and the metrics node of a run, and RViz. The `launch` packages are imported inside
the functions, so this module (and the launch files) can be imported where they are missing.

A finite run ends the launch: the metrics node runs with `exit_after_run` and is the launch's
required node (`on_exit=Shutdown()`): once it has written the results of a complete run it exits
with status 0, and `ros2 launch` stops every other node (SIGINT) and ends with status 0.
"""

from __future__ import annotations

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


def is_true(text: str) -> bool:
    return text.strip().lower() in ("true", "1", "yes")


def stack_nodes(arg: Callable[[str], str], finite: bool) -> list:
    """Policy nodes (one per robot, namespace /robot_<i>), coordinator and metrics node, plus RViz
    when asked. `arg(name)` is a launch argument's value; `finite`: the run has an end, so the
    launch ends with it."""
    from launch.actions import ExecuteProcess, Shutdown
    from launch_ros.actions import Node

    robots = int(arg("robots"))
    actions = []
    for r, (name, params) in enumerate(robot_specs(arg("policy"), robots)):
        plugin = {f"{name}.{k}": v for k, v in params.items()}
        actions.append(Node(package="patrol_policy", executable="policy_node", name="policy_node",
                            namespace=f"robot_{r}", output="screen",
                            parameters=[{"robot_id": r, "policy": name, **plugin}]))
    actions.append(Node(package="patrol_policy", executable="coordinator_node", output="screen",
                        parameters=[{"order": arg("order"),
                                     "decision_timeout": float(arg("decision_timeout"))}]))
    actions.append(Node(package="patrol_sim", executable="metrics_node", output="screen",
                        parameters=[{"output": arg("output"), "exit_after_run": finite}],
                        on_exit=Shutdown(reason="the run is complete") if finite else None))
    if is_true(arg("rviz")):
        from ament_index_python.packages import get_package_share_directory

        config = f"{get_package_share_directory('patrol_sim')}/config/patrol.rviz"
        actions.append(ExecuteProcess(cmd=["rviz2", "-d", config], output="screen"))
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
