"""Lockstep throughput and decision-round latency of the ROS 2 node stack.

    .venv/bin/python benchmarks/bench_ros.py [--steps 5000] [--repeats 1] [--skip-gat-mat]

For greedy on grid with 3 robots (and gat_mat, if that policy is installed) it runs
`patrol launch --rate 0` (sim, coordinator, metrics and one policy node per robot as separate
processes over DDS) and prints:

- steps/s of the simulator, from its first round to its end status (start-up excluded);
- decision-round latency p50 / p99 (round request published -> joint action applied, in the sim);
- the same run offline in this process (Engine + run_episode, without attack figures, as the
  simulator's run) as the baseline, and the ratio.

Each launch gets a ROS domain of its own, ROS_DOMAIN_ID and the ones after it (drawn from the
process id when ROS_DOMAIN_ID is unset), with discovery kept on this machine.

The machine is shared: run it when nothing else is heavy, and read figures of one run together.
Target (issue 4): >= 500 steps/s for greedy on grid (T = 5000 in <= 10 s).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _ros_domains import launch_domains

from patrol_sim.cli import Parser, run_reporting
from patrol_sim.commands import nonnegative_int, positive_int

BIN = Path(sys.executable).parent
LINE = re.compile(r"simulator: (\d+) steps in ([\d.]+) s \((\d+) steps/s\); "
                  r"decision round p50 ([\d.]+) ms, p99 ([\d.]+) ms")


def offline_seconds(patrol_map, robots, spec, seed, steps) -> float:
    """The same run offline, without attack figures: what the simulator's run s covers."""
    from patrol_sim.evaluation import resolve_policies, run_one

    ps = resolve_policies([spec])[0]
    t0 = time.perf_counter()
    run_one(patrol_map, robots, ps, seed, steps, attacks=False)
    return time.perf_counter() - t0


def ros_run(map_name, robots, spec, seed, steps, domain: int, log_dir: str) -> dict:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain),
               ROS_LOG_DIR=log_dir)
    with tempfile.TemporaryDirectory(prefix="bench-ros-") as out:
        t0 = time.perf_counter()
        res = subprocess.run([str(BIN / "patrol"), "launch", "--map", map_name, "--robots", str(robots),
                              "--policy", spec, "--steps", str(steps), "--seed", str(seed),
                              "--rate", "0", "--out", out, "--no-progress"],
                             env=env, capture_output=True, text=True, timeout=600)
        total = time.perf_counter() - t0
    m = LINE.search(res.stdout)
    if res.returncode != 0 or m is None:
        raise SystemExit(f"patrol launch failed (rc {res.returncode}):\n{res.stdout}\n{res.stderr[-3000:]}")
    return {"steps": int(m[1]), "wall_s": float(m[2]), "steps_per_s": float(m[3]),
            "p50_ms": float(m[4]), "p99_ms": float(m[5]), "total_s": total}


def gat_mat_spec(tmp: Path, map_name: str, robots: int) -> str | None:
    from patrol_sim.policy import available_policies

    if "gat_mat" not in available_policies():
        return None
    from patrol_policy import plugin

    if plugin.bundled_model_path(map_name, robots).is_file():
        return "gat_mat"
    import torch

    from patrol_policy.checkpoint import save_checkpoint
    from patrol_policy.network import GatMatNet, NetConfig

    torch.manual_seed(0)  # no bundled model: time an untrained network of the default size
    path = tmp / f"untrained_{map_name}_n{robots}.pt"
    save_checkpoint(path, GatMatNet(NetConfig()), {"map": map_name, "robots": robots})
    print(f"(gat_mat: no bundled model for {map_name} n{robots}; timing an untrained default-size network)")
    return f"gat_mat:model={path}"


def main() -> int:
    ap = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=positive_int, default=5000)
    ap.add_argument("--seed", type=nonnegative_int, default=0)
    ap.add_argument("--repeats", type=positive_int, default=1)
    ap.add_argument("--skip-gat-mat", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-ros-") as tmp:  # logs, an untrained model
        return benchmark(args, Path(tmp))


def benchmark(args, tmp: Path) -> int:
    cases = [("grid", 3, "greedy")]
    if not args.skip_gat_mat:
        spec = gat_mat_spec(tmp, "grid", 3)
        if spec is not None:
            cases.append(("grid", 3, spec))
    domains = iter(launch_domains(len(cases) * args.repeats))
    print(f"ROS lockstep benchmark: T = {args.steps}, seed {args.seed}, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.1f}")
    header = f"{'policy':<10} {'run':>3} {'steps/s':>8} {'run s':>6} {'p50 ms':>7} {'p99 ms':>7} " \
             f"{'total s':>7} {'offline s':>9} {'ROS/offline':>11}"
    print(header)
    print("-" * len(header))
    from patrol_sim.maps import load_map

    for map_name, robots, spec in cases:
        patrol_map = load_map(map_name)
        for k in range(args.repeats):
            offline_seconds(patrol_map, robots, spec, args.seed, 10)  # warm: imports, model load
            base = offline_seconds(patrol_map, robots, spec, args.seed, args.steps)
            r = ros_run(map_name, robots, spec, args.seed, args.steps, next(domains),
                        str(tmp / "log"))
            label = spec.split(":")[0]
            print(f"{label:<10} {k:>3} {r['steps_per_s']:>8.0f} {r['wall_s']:>6.2f} {r['p50_ms']:>7.2f} "
                  f"{r['p99_ms']:>7.2f} {r['total_s']:>7.1f} {base:>9.3f} {r['wall_s'] / base:>10.0f}x")
    print("run s: first round to end (start-up excluded); total s: the whole `patrol launch` "
          "(start-up, run, shutdown); p50/p99: one decision round, sim-side")
    return 0


if __name__ == "__main__":
    sys.exit(run_reporting(main, "bench_ros.py"))
