"""The patrol stack for `ros2 launch patrol_sim patrol.launch.py` (same set as `patrol launch`).

    ros2 launch patrol_sim patrol.launch.py map:=grid robots:=3 policy:=greedy steps:=5000 seed:=0
    ros2 launch patrol_sim patrol.launch.py robots:=3 policy:="greedy;cbls:lookahead_weight=0.5;random"
    ros2 launch patrol_sim patrol.launch.py rate:=10 rviz:=true

`policy` is one spec NAME[:key=value,...] for every robot, or one per robot separated by ';'.
Starts sim_node, coordinator_node, metrics_node and one policy_node per robot (namespace
/robot_<i>); `rviz:=true` also opens RViz with share/patrol_sim/config/patrol.rviz.
The launch packages are imported inside the functions, so this file can be imported (and
checked) where ROS's `launch` is not installed.
"""

ARGUMENTS = {
    "map": ("grid", "bundled map name or a .yaml/.graph path"),
    "robots": ("3", "team size N"),
    "policy": ("greedy", "NAME[:k=v,...] for every robot, or one per robot separated by ';'"),
    "steps": ("5000", "horizon T; 0 = until stopped"),
    "seed": ("0", "run seed"),
    "rate": ("0.0", "steps per second; 0 = lockstep"),
    "order": ("id", "decision order: id or random"),
    "decision_timeout": ("1.0", "seconds before the fallback decides for a silent robot"),
    "output": ("", "results file of the metrics node (JSON); empty = none"),
    "step_duration": ("1.0", "sim seconds per step"),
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


def _nodes(context, *args, **kwargs):
    from launch.actions import ExecuteProcess
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    def arg(name):
        return LaunchConfiguration(name).perform(context)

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
                        parameters=[{"output": arg("output")}]))
    actions.append(Node(package="patrol_sim", executable="sim_node", output="screen",
                        parameters=[{"map": arg("map"), "robots": robots, "steps": int(arg("steps")),
                                     "seed": int(arg("seed")), "rate": float(arg("rate")),
                                     "step_duration": float(arg("step_duration"))}]))
    if arg("rviz").lower() in ("true", "1", "yes"):
        from ament_index_python.packages import get_package_share_directory

        config = f"{get_package_share_directory('patrol_sim')}/config/patrol.rviz"
        actions.append(ExecuteProcess(cmd=["rviz2", "-d", config], output="screen"))
    return actions


def generate_launch_description():
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    return LaunchDescription(
        [DeclareLaunchArgument(k, default_value=v, description=d) for k, (v, d) in ARGUMENTS.items()]
        + [OpaqueFunction(function=_nodes)])
