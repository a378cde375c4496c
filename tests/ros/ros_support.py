"""Helpers of the ROS tests: node processes started through their installed console scripts,
an in-process rclpy peer on the test's own domain, and the offline reference runs."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

BIN = Path(sys.executable).parent  # the venv's bin/, where pip installed the console scripts
SCRIPTS = {"sim": "patrol_sim_node", "metrics": "patrol_metrics_node",
           "coordinator": "patrol_coordinator_node", "policy": "patrol_policy_node",
           "fleet": "patrol_fleet_node", "fake": "patrol_fake_robots"}
STOP_DEADLINE_S = 10.0
# The coordinator's decision_timeout in these tests unless a test sets its own (the fallback
# tests do). Under its 1 s default the fallback decides for a policy node that a loaded CI
# machine starves for a second, and the lockstep run is no longer the offline one (the one
# cause found of a parity failure in CI, whose run's AGI differed).
DECISION_TIMEOUT_S = 30.0


def worker_domains(domains: tuple[int, int], worker: int, workers: int) -> tuple[int, int]:
    """Worker `worker`'s slice (low, high) of the domain range `domains`, out of `workers`
    equal slices that never overlap (a remainder of the range goes unused)."""
    low, high = domains
    size = (high - low + 1) // workers
    if size < 1 or not 0 <= worker < workers:
        raise ValueError(f"no domain slice {worker} of {workers} in {low}-{high}")
    return low + worker * size, low + (worker + 1) * size - 1


def ros_params(params: dict) -> list[str]:
    out = ["--ros-args"]
    for k, v in params.items():
        if k == "__ns":
            out += ["-r", f"__ns:={v}"]
            continue
        if isinstance(v, bool):
            v = "true" if v else "false"
        elif isinstance(v, (list, tuple)):
            v = "[" + ",".join(map(str, v)) + "]"
        out += ["-p", f"{k}:={v}"]
    return out


class Proc:
    """A started process with its output in a file (pipes could fill up and block it)."""

    def __init__(self, label: str, argv: list[str], env: dict, log: Path, new_session=False):
        self.label, self.argv, self.log = label, argv, log
        self.new_session = new_session  # its own process group (pgid = pid): a launcher
        self._f = open(log, "w")
        self.p = subprocess.Popen(argv, env=env, stdin=subprocess.DEVNULL, stdout=self._f,
                                  stderr=subprocess.STDOUT, start_new_session=new_session)
        self.pid = self.p.pid

    def output(self) -> str:
        if not self._f.closed:  # closed once stopped
            self._f.flush()
        return self.log.read_text(errors="replace")

    def alive(self) -> bool:
        return self.p.poll() is None

    def wait(self, timeout: float) -> int:
        return self.p.wait(timeout=timeout)

    def signal(self, sig) -> None:
        if self.alive():
            self.p.send_signal(sig)

    def stop(self, deadline: float = STOP_DEADLINE_S) -> int:
        """SIGINT, then SIGKILL after the deadline. -> exit status."""
        self.signal(signal.SIGINT)
        try:
            return self.p.wait(timeout=deadline)
        except subprocess.TimeoutExpired:
            self.p.kill()
            return self.p.wait()
        finally:
            self._f.close()


class Stack:
    """Starts nodes of one test (on its domain) and stops every one of them at the end."""

    def __init__(self, env: dict, tmp: Path):
        self.env, self.tmp = env, tmp
        self.procs: list[Proc] = []

    def node(self, kind: str, **params) -> Proc:
        label = kind if kind != "policy" else f"policy{params.get('robot_id', '')}"
        label += f"-{len(self.procs)}"
        if kind == "coordinator":
            params.setdefault("decision_timeout", DECISION_TIMEOUT_S)
        argv = [str(BIN / SCRIPTS[kind]), *ros_params(params)]
        proc = Proc(label, argv, self.env, self.tmp / f"{label}.log")
        self.procs.append(proc)
        return proc

    def command(self, label: str, argv: list[str], new_session: bool = True) -> Proc:
        argv = [str(a) for a in argv]
        if argv[1:2] == ["launch"] and "--decision-timeout" not in argv:  # `patrol launch`
            argv += ["--decision-timeout", str(DECISION_TIMEOUT_S)]
        proc = Proc(label, argv, self.env, self.tmp / f"{label}.log", new_session)
        self.procs.append(proc)
        return proc

    def team(self, robots: int, policy="greedy", **plugin) -> list[Proc]:
        return [self.node("policy", robot_id=r, policy=policy, __ns=f"/robot_{r}", **plugin)
                for r in range(robots)]

    def stop_all(self) -> None:
        for p in self.procs:
            p.signal(signal.SIGINT)
        end = time.monotonic() + STOP_DEADLINE_S
        for p in self.procs:
            try:
                p.p.wait(timeout=max(0.1, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.p.kill()
                p.p.wait()
            if p.new_session:  # a launcher's children that outlived it, if any
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            p._f.close()

    def logs(self) -> str:
        return "\n".join(f"----- {p.label} (rc {p.p.poll()})\n{p.output()[-4000:]}" for p in self.procs)


def wait_for(predicate, timeout: float, what: str, stack: Stack | None = None, poll: float = 0.1):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(poll)
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}"
                         + (f"\n{stack.logs()}" if stack is not None else ""))


def read_results(path: Path) -> dict:
    return json.loads(Path(path).read_text())


# -- offline reference -------------------------------------------------------------------------
def offline(map_name: str, robots: int, policies, seed: int, steps: int, order: str = "id",
            start_nodes=None, attack_durations=None) -> dict:
    """`patrol eval --runs 1` for one policy spec, or `patrol eval --team` for per-robot specs
    (a list), as a record (attack figures at `attack_durations`, default: the map's)."""
    from patrol_sim.evaluation import resolve_policies, resolve_team, run_one
    from patrol_sim.maps import load_map

    m = load_map(map_name)
    spec = (resolve_policies([policies])[0] if isinstance(policies, str)
            else resolve_team(";".join(policies), robots))
    return run_one(m, robots, spec, seed, steps, order, start_nodes,
                   attack_durations=attack_durations).record()


METRIC_KEYS = ("agi", "entropy", "worst_idleness")


def assert_same_run(ros: dict, ref: dict,
                    extra=("intervals", "start_nodes", "decisions", "steps", "attacks")):
    assert "missed_steps" not in ros, f"the metrics node missed {ros['missed_steps']} steps"
    assert "fallback_decisions" not in ros, \
        f"the coordinator's fallback made {ros['fallback_decisions']} of the ROS run's decisions"
    for k in METRIC_KEYS + tuple(extra):
        assert ros[k] == ref[k], f"{k}: ROS {ros[k]!r} != offline {ref[k]!r}"


def gat_mat_installed() -> bool:
    from patrol_sim.policy import available_policies

    return "gat_mat" in available_policies()
