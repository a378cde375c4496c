"""Starting and stopping the stack's node processes (used by `patrol launch`).

Children get PATROL_SUPERVISOR_PID, so they stop cleanly by themselves if the launcher is
killed (see patrol_msgs_py.ros.runtime); `stop` sends SIGINT, waits, and SIGKILLs whatever is
left after the deadline, once it has printed where it hung.
"""

from __future__ import annotations

import collections
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from patrol_msgs_py.names import EXECUTABLES

def find_executable(package: str, exe: str) -> str:
    """The console script of `ros2 run <package> <exe>`: next to this Python, else on PATH."""
    script = EXECUTABLES[(package, exe)]
    path = os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])
    found = shutil.which(script, path=path)
    if found is None:
        raise FileNotFoundError(f"cannot find the node executable '{script}' (is the patrol stack installed?)")
    return found


def ros_args(params: dict, remaps: dict | None = None) -> list[str]:
    """`--ros-args -r a:=b -p k:=v ...` (values as ROS parses them from YAML)."""
    out = ["--ros-args"]
    for k, v in (remaps or {}).items():
        out += ["-r", f"{k}:={v}"]
    for k, v in params.items():
        if isinstance(v, bool):
            text = "true" if v else "false"
        elif isinstance(v, (list, tuple)):
            text = "[" + ",".join(str(int(x)) for x in v) + "]"
        else:
            text = str(v)
        out += ["-p", f"{k}:={text}"]
    return out


@dataclass
class NodeProcess:
    label: str           # e.g. "sim_node", "robot_1/policy_node"
    argv: list[str]
    role: str            # "sim" | "coordinator" | "metrics" | "policy"
    proc: subprocess.Popen | None = None
    tail: collections.deque = field(default_factory=lambda: collections.deque(maxlen=30))
    stopping: bool = False

    @property
    def returncode(self):
        return None if self.proc is None else self.proc.poll()


def start(node: NodeProcess, env: dict) -> NodeProcess:
    """Start a node with its stdout and stderr merged into one pipe (see `read_output`)."""
    node.proc = subprocess.Popen(node.argv, env=env, stdin=subprocess.DEVNULL,
                                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                 bufsize=1, errors="replace")
    return node


def read_output(node: NodeProcess, on_line=None) -> threading.Thread:
    """A thread that reads the node's output lines into `tail` and passes them to `on_line`."""
    def pump():
        for line in node.proc.stdout:
            line = line.rstrip("\n")
            node.tail.append(line)
            if on_line is not None:
                on_line(node, line)

    th = threading.Thread(target=pump, name=f"out-{node.label}", daemon=True)
    th.start()
    return th


STACK_DUMP_WAIT_S = 0.5


def stop(nodes: list[NodeProcess], deadline_s: float = 10.0) -> None:
    """SIGINT every running node, wait until `deadline_s`, then SIGKILL the rest (each after a
    SIGUSR1 that makes it print its stacks)."""
    for n in nodes:
        if n.proc is not None and n.proc.poll() is None:
            n.stopping = True
            try:
                n.proc.send_signal(signal.SIGINT)
            except ProcessLookupError:
                pass
    end = time.monotonic() + deadline_s
    for n in nodes:
        if n.proc is None:
            continue
        try:
            n.proc.wait(timeout=max(0.0, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            # every node prints its threads' stacks on SIGUSR1 (faulthandler, so even while a
            # call into rclpy holds the GIL): where it hung goes into its output before it dies
            n.proc.send_signal(signal.SIGUSR1)
            time.sleep(STACK_DUMP_WAIT_S)
            n.proc.kill()
            n.proc.wait()


def node_env(base: dict | None = None) -> dict:
    """The children's environment: the caller's, discovery on this machine unless it says
    otherwise, and plain (uncoloured, unbuffered) log lines for the pipes."""
    env = dict(os.environ if base is None else base)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
    env.setdefault("PYTHONUNBUFFERED", "1")
    env["PATROL_SUPERVISOR_PID"] = str(os.getpid())
    return env
