"""metrics_node: AGI, H_G and worst idleness live, and the run's results file.

It rebuilds the visits from /patrol/idleness alone (node v was visited at step t exactly when
its idleness at t is 0, t >= 1) and feeds them to `patrol_sim.metrics.IdlenessTracker`, the one
metrics implementation, so its numbers are the offline ones. Each message names its step
(layout label `t=<step>`) and must follow from the previous step (every entry 0 or one more than
before); anything else is dropped with a log line. At the end of the run (`end` on
/patrol/sim_status) or on SIGINT / SIGTERM it writes `output` atomically: the same JSON object as
one `runs.jsonl` line of `patrol eval` (RunResult.record()), for the steps done, with the attack
figures (`attacks`, patrol_sim.attacks) at the durations of parameter `attack_durations` (empty:
the map's default ones, as `patrol eval`); the last /patrol/metrics message, state `complete` or
`interrupted`, carries them too, as values `attack.<d>.<figure>`. A fleet node's counts (goals,
arrivals, faults: the `fleet` object of its `end` status) are added as "fleet".
With `exit_after_run` it exits (status 0) once a complete run's results are written: the launch
files make it their required node, so that a finite run ends the launch.
"""

from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from std_msgs.msg import Float32MultiArray, String

from patrol_msgs_py import names
from patrol_msgs_py.protocol import Counted, Ready, ReadyBoard, RunInfo, SimStatus, WireError, team_of
from patrol_msgs_py.ros import qos
from patrol_msgs_py.ros.codecs import (decode_idleness, decode_protocol, encode_protocol,
                                       metrics_msg, sim_time)
from patrol_msgs_py.ros.runtime import (EXIT_CRASH, ConfigError, DropLog, ParamSpec,
                                        declare_parameters, main_entry, steady_clock)
from patrol_sim.attacks import check_durations
from patrol_sim.engine import RunResult
from patrol_sim.evaluation import add_attacks, attack_durations_for
from patrol_sim.files import OutputError, prepare_output_file, write_json_atomic
from patrol_sim.ros_run import read_new_run
from patrol_sim.metrics import IdlenessTracker

def _durations_problem(durations: list[int]) -> str | None:
    try:
        if durations:
            check_durations(durations)
    except ValueError as exc:
        return str(exc)
    return None


PARAMS = [
    ParamSpec("entropy_bin", "int", 10, "bin width (steps) of the visit-time entropy H_G",
              lambda v: None if v >= 1 else "must be at least 1"),
    ParamSpec("output", "string", "", "results file (JSON, one runs.jsonl record); empty = none"),
    ParamSpec("publish_rate", "double", 10.0,
              "max wall-clock rate of /patrol/metrics; 0 = every step",
              lambda v: None if v >= 0 else "must be >= 0"),
    ParamSpec("attack_durations", "int_array", None,
              "attack lengths (steps) of the capture probabilities; empty = the map's default "
              "(R/2 and R, R = lap / N)", _durations_problem),
    ParamSpec("exit_after_run", "bool", False,
              "exit (status 0) once a complete run's results are written: a launch file ends with it"),
]

POLICY_LABEL_GRACE_S = 3.0  # seconds to wait after the end for missing ready announcements
END_GRACE_S = 3.0  # after `end`, how long to wait for the last idleness messages
# How often (in steps) the node tells the simulator how far it has counted (/patrol/counted): in
# lockstep the simulator stays within a few of these of it, far inside the idleness history.
COUNTED_EVERY = 100


class MetricsNode(Node):
    def __init__(self):
        super().__init__(names.METRICS_NODE, allow_undeclared_parameters=True,
                         automatically_declare_parameters_from_overrides=True)
        p = declare_parameters(self, PARAMS)
        self.bin = p["entropy_bin"]
        self.output = p["output"]
        self.attack_durations = p["attack_durations"]
        if self.output:
            try:
                prepare_output_file(self.output)
            except OutputError as exc:
                raise ConfigError(f"parameter 'output': {exc}") from None
        self.period = 1.0 / p["publish_rate"] if p["publish_rate"] > 0 else 0.0
        self.exit_after_run = p["exit_after_run"]
        self.exit_code = None
        self.drop = DropLog(self.get_logger())
        self.pub_metrics = self.create_publisher(DiagnosticArray, names.METRICS, qos.FINAL_STATE)
        self.pub_ready = self.create_publisher(String, names.READY, qos.LATCHED)
        self.pub_counted = self.create_publisher(String, names.COUNTED, qos.PROTOCOL)
        self.create_subscription(String, names.MAP, self._on_run, qos.LATCHED_READER)
        self.create_subscription(String, names.READY, self._on_ready, qos.LATCHED_READER)
        self.sub_idleness = self.create_subscription(Float32MultiArray, names.IDLENESS,
                                                     self._on_idleness, qos.STEP_STREAM)
        self.create_subscription(String, names.SIM_STATUS, self._on_status, qos.PROTOCOL)
        self.run: RunInfo | None = None
        self.board = ReadyBoard()
        self._reset()
        # steady, not the ROS clock: under use_sim_time, /clock only starts with the run
        self.steady = steady_clock()
        self.create_timer(0.1, self._watchdog, clock=self.steady)
        self.get_logger().info(f"entropy bin {self.bin}, results file "
                               f"{self.output or '(none)'}; waiting for the run description")

    def _reset(self):
        self.map = None
        self.tracker = None
        self.t = -1                  # last step processed
        self.idle: list[int] = []    # its idleness
        self.missed_steps = 0        # steps whose idleness never came (visits rebuilt after them)
        self.counted_sent = 0        # the last step reported on /patrol/counted
        self.decisions = 0
        self.end: SimStatus | None = None
        self.end_seen_at = 0.0
        self.done = False            # results of this run written
        self.announced = False
        self.told_waiting = False
        self.run_seen_at = 0.0
        self._last_pub = -1e9

    # -- inputs --------------------------------------------------------------------------------
    def _on_run(self, msg):
        new = read_new_run(msg, self.run, self.drop)
        if new is None:
            return
        run, patrol_map = new
        if self.run is not None and self.t > 0 and not self.done:
            self.get_logger().warning(f"a new run ({run.session}) replaces the unfinished run "
                                      f"{self.run.session} at t={self.t}: its results are not written")
        self._reset()
        self.run, self.map = run, patrol_map
        self.run_seen_at = time.monotonic()
        self.team = team_of(patrol_map, run.robots)
        self.tracker = IdlenessTracker(patrol_map.num_patrol, self.bin)
        self.get_logger().info(f"run {run.session}: map {patrol_map.name}, {run.robots} robots, "
                               f"T = {run.steps or 'unbounded'}")

    def _on_ready(self, msg):
        try:
            ready = decode_protocol(msg, Ready)
        except WireError as exc:
            self.drop(names.READY, str(exc))
            return
        self.board.add(ready)

    def _on_status(self, msg):
        try:
            if self.run is None:
                raise WireError("no run description yet")
            status = decode_protocol(msg, SimStatus, self.team, self.run.session)
            if (status.state == "end" and status.reason == "finished" and self.run.steps
                    and status.t != self.run.steps):  # else written as complete, short
                raise WireError(f"'finished' at t={status.t}, but the run's T is {self.run.steps}")
        except WireError as exc:
            self.drop(names.SIM_STATUS, str(exc))
            return
        self.decisions = max(self.decisions, status.decisions)
        if status.state == "end" and self.end is None:
            self.end, self.end_seen_at = status, time.monotonic()
            self._maybe_finish()

    def _on_idleness(self, msg):
        try:
            if self.run is None:
                raise WireError("no run description yet")
            t, idle = decode_idleness(msg, self.map.num_patrol)
            if self.run.steps and t > self.run.steps:  # one such step would end the count
                raise WireError(f"step {t} is past the run's horizon T = {self.run.steps}")
            if t <= self.t:
                raise WireError(f"stale step {t} (step {self.t} already counted)")
            if self.done:
                raise WireError(f"step {t} after the end of the run")
            if t == 0:
                if any(idle):
                    raise WireError("step 0 must have every idleness 0")
                self.t, self.idle = 0, idle
                return
            prev_t, prev = (self.t, self.idle) if self.t >= 0 else (0, [0] * len(idle))
            gap = t - prev_t
            visits = []
            for v, (a, b) in enumerate(zip(prev, idle)):
                if b == a + gap:
                    continue
                if gap == 1 and b != 0:
                    raise WireError(f"node {v}: idleness {b} at step {t} cannot follow {a} at step {prev_t}")
                if b >= gap:  # its last visit would be at or before prev_t
                    raise WireError(f"node {v}: idleness {b} at step {t} cannot follow {a} at step {prev_t}")
                visits.append((t - b, v))
        except WireError as exc:
            self.drop(names.IDLENESS, str(exc))
            return
        if gap > 1:
            self.missed_steps += gap - 1
            self.get_logger().warning(
                f"missed /patrol/idleness for steps {prev_t + 1}..{t - 1}: visits in between are "
                f"rebuilt from step {t} (a node visited twice in the gap counts once)")
        for when, v in sorted(visits):
            self.tracker.visit(v, when)
        self.t, self.idle = t, idle
        if t - self.counted_sent >= COUNTED_EVERY:
            self.counted_sent = t
            self.pub_counted.publish(encode_protocol(Counted(self.run.session, t)))
        now = time.monotonic()
        if now - self._last_pub >= self.period:
            self._last_pub = now
            self._publish("running")
        if self.end is not None:
            self._maybe_finish()

    # -- outputs -------------------------------------------------------------------------------
    def _publish(self, message: str, attacks: dict | None = None):
        m = self.tracker.metrics(max(self.t, 0))
        self.pub_metrics.publish(metrics_msg(max(self.t, 0), m.agi, m.entropy, m.worst_idleness,
                                             message, sim_time(max(self.t, 0), self.run.step_duration),
                                             hardware_id=self.map.name, attacks=attacks))

    def record(self) -> dict:
        """The results of the steps counted so far, as one runs.jsonl line."""
        run, steps = self.run, max(self.t, 0)
        policies = self.board.of(run.session, "policy")
        per_robot = [(policies[r].policy, policies[r].params) if r in policies else ("unknown", {})
                     for r in range(run.robots)]
        coordinator = self.board.of(run.session, "coordinator").get(-1)
        same = all(p == per_robot[0] for p in per_robot)
        result = RunResult(
            map=self.map.name, robots=run.robots,
            policy=per_robot[0][0] if same else "mixed",
            params=dict(per_robot[0][1]) if same else {str(r): dict(p[1]) for r, p in enumerate(per_robot)},
            seed=run.seed, steps=steps, start_nodes=list(run.start_nodes),
            order=coordinator.order if coordinator is not None and coordinator.order else "id",
            metrics=self.tracker.metrics(steps),
            intervals=[list(iv) for iv in self.tracker.intervals],
            decisions=self.end.decisions if self.end is not None else self.decisions,
            policies=None if same else [p[0] for p in per_robot],
        )
        if steps >= 1:
            add_attacks(result, attack_durations_for(self.map, run.robots, self.attack_durations))
        rec = result.record()
        stats = self.end.stats if self.end is not None else {}
        fleet = stats.get("fleet")
        if isinstance(fleet, dict):  # a fleet node's counts (goals, arrivals, faults)
            rec["fleet"] = fleet
        if self.missed_steps:  # the visits of those steps are rebuilt: not the run that was made
            rec["missed_steps"] = self.missed_steps
        fallbacks = stats.get("fallback_decisions")
        if isinstance(fallbacks, int) and not isinstance(fallbacks, bool) and fallbacks > 0:
            # only then: a run whose every decision came from its policy nodes keeps the keys of
            # an offline run, which it equals in lockstep
            rec["fallback_decisions"] = fallbacks
        return rec

    def _write(self, state: str):
        self.done = True
        rec = self.record()
        if state == "interrupted":  # else it reads as a complete run of fewer steps
            rec["interrupted"] = True
            rec["planned_steps"] = self.run.steps
        if self.output:
            try:
                write_json_atomic(self.output, rec)
            except OSError as exc:  # checked at start-up, but the path may have changed since
                self.get_logger().error(f"parameter 'output': {exc}; the run's results are lost")
                self.exit_code = EXIT_CRASH
                self.output = ""
        self.get_logger().info(
            f"run {state} at t={rec['steps']}: AGI {rec['agi']:.3f}, H_G {rec['entropy']:.3f}, "
            f"worst idleness {rec['worst_idleness']}"
            + (f"; results in {self.output}" if self.output else ""))
        self._publish(state, rec.get("attacks"))

    def _maybe_finish(self):
        if self.done or self.end is None:
            return
        if self.t >= self.end.t:
            # Which policy each robot ran comes from its latched /patrol/ready announcement. This
            # node announces itself (and the run starts) only once it has them all, unless it
            # joined a run already under way: then give a missing one a moment to arrive.
            known = self.board.of(self.run.session, "policy")
            if (len(known) < self.run.robots
                    and time.monotonic() - self.end_seen_at < POLICY_LABEL_GRACE_S):
                return
            complete = self.end.reason == "finished"
            self._write("complete" if complete else "interrupted")
            if complete and self.exit_after_run and self.exit_code is None:
                self.get_logger().info("the run is complete: exiting (exit_after_run)")
                self.exit_code = 0
        elif time.monotonic() - self.end_seen_at >= END_GRACE_S:
            self.get_logger().warning(f"the run ended at t={self.end.t} but idleness arrived only "
                                      f"up to t={self.t}: writing what was counted")
            self._write("interrupted")

    def _watchdog(self):
        if self.run is None:
            return
        if not self.announced and self.sub_idleness.get_publisher_count() >= 1:
            missing = self._labels_missing()
            if not missing:
                self.announced = True
                self.pub_ready.publish(encode_protocol(Ready(self.run.session, "metrics")))
            elif time.monotonic() - self.run_seen_at >= 5.0 and not self.told_waiting:
                self.told_waiting = True
                self.get_logger().info(f"waiting for the announcements of {', '.join(missing)} "
                                       f"(the results name their policies) before announcing")
        if self.end is not None:
            self._maybe_finish()

    def _labels_missing(self) -> list[str]:
        """Whose /patrol/ready announcement this node still lacks. The results name every robot's
        policy and the coordinator's order from them, and a short run can end before discovery
        brings them (a re-announcement can take 3 s): so this node announces itself, which the
        simulator waits for, only once it has them all."""
        policies = self.board.of(self.run.session, "policy")
        out = [f"robot_{r}/policy_node" for r in range(self.run.robots) if r not in policies]
        if not self.board.of(self.run.session, "coordinator"):
            out.append("coordinator_node")
        return out

    def awaiting_peers(self) -> bool:
        """Stopping mid-run, the simulator's or fleet's end status is still to come: it carries
        the decisions and a fleet's counts, which the results file keeps (runtime.run spins a
        moment for it)."""
        return self.run is not None and not self.done and self.t >= 1 and self.end is None

    def stop(self, reason: str):
        if self.run is not None and not self.done and self.t >= 1:
            self._write("interrupted")


def main():
    main_entry(MetricsNode, names.METRICS_NODE)


if __name__ == "__main__":
    main()
