"""What a gat_mat policy process pays to start: a bundled model read from its inference file
(.npz, no torch), against the same model read from its model file (.pt, through torch), and
greedy as the floor. Every sample is a fresh interpreter, as a ROS policy node is.

    .venv/bin/python benchmarks/bench_policy_start.py [--repeats 5] [--map grid --robots 3]

Each child imports the simulator, builds the policy for robot 0 and takes one decision; it
reports the wall seconds from before its first import to after that decision, and its peak
resident memory (ru_maxrss). Prints the medians and the ratios to the .pt path.

With `--ros`, the same three policies through the whole ROS 2 stack instead: one `patrol
launch` of 300 steps each (ROS discovery on this machine, a log folder and a domain of its own:
ROS_DOMAIN_ID and the two after it, drawn from the process id when it is unset), and the peak
resident memory (VmHWM) of its policy nodes, sampled from /proc (Linux).
"""

import argparse
import json
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

from patrol_sim.cli import Parser, run_reporting
from patrol_sim.commands import positive_int

CHILD = textwrap.dedent("""
    import time
    start = time.perf_counter()
    import json, resource, sys
    from patrol_sim.engine import Engine
    from patrol_sim.maps import load_map
    from patrol_sim.policy import make_policy, parse_policy_spec
    m = load_map(sys.argv[1])
    robots = int(sys.argv[2])
    name, params = parse_policy_spec(sys.argv[3])
    policy = make_policy(name, m, 0, robots, 0, params)
    engine = Engine(m, robots, seed=0, steps=0)
    policy.decide(engine.observation(), [])
    print(json.dumps({"seconds": time.perf_counter() - start, "torch": "torch" in sys.modules,
                      "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
""")


def sample(spec: str, map_name: str, robots: int) -> dict:
    proc = subprocess.run([sys.executable, "-c", CHILD, map_name, str(robots), spec],
                          capture_output=True, text=True, check=True)
    return json.loads(proc.stdout.splitlines()[-1])


def ros_peaks(spec: str, map_name: str, robots: int, domain: int) -> list[int]:
    """Peak MB of each policy node of one `patrol launch` in ROS domain `domain`."""
    with tempfile.TemporaryDirectory() as out, tempfile.TemporaryDirectory() as log:
        env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                   ROS_DOMAIN_ID=str(domain), ROS_LOG_DIR=log)
        launch = subprocess.Popen([str(Path(sys.executable).parent / "patrol"), "launch", "--map",
                                   map_name, "--robots", str(robots), "--policy", spec,
                                   "--steps", "300", "--out", out],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
        try:
            peak = policy_node_peaks(launch)
        finally:  # interrupted: the launch stops its nodes before its folders go
            stop(launch)
    if launch.returncode != 0:
        raise SystemExit(f"patrol launch with {spec} failed ({launch.returncode})")
    return sorted(peak.values())


def policy_node_peaks(launch: subprocess.Popen) -> dict[str, int]:
    """Peak MB (VmHWM) of every policy node seen while `launch` runs, by pid."""
    peak: dict[str, int] = {}
    while launch.poll() is None:
        for pid in filter(str.isdigit, os.listdir("/proc")):
            try:
                if "policy_node" not in Path(f"/proc/{pid}/cmdline").read_text():
                    continue
                for line in Path(f"/proc/{pid}/status").read_text().splitlines():
                    if line.startswith("VmHWM:"):
                        peak[pid] = max(peak.get(pid, 0), int(line.split()[1]) // 1024)
            except OSError:  # the process ended between the listing and the read
                pass
        time.sleep(0.1)
    return peak


def stop(launch: subprocess.Popen) -> None:
    """Ctrl-C for a launch still running (it stops its nodes), SIGKILL if that is not enough."""
    if launch.poll() is not None:
        return
    launch.send_signal(signal.SIGINT)
    try:
        launch.wait(timeout=20)
    except subprocess.TimeoutExpired:
        launch.kill()
        launch.wait()


def main() -> int:
    ap = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=positive_int, default=5)
    ap.add_argument("--map", default="grid")
    ap.add_argument("--robots", type=positive_int, default=3)
    ap.add_argument("--ros", action="store_true",
                    help="peak memory of the policy nodes of one patrol launch per policy")
    args = ap.parse_args()
    from patrol_sim.maps import load_map

    from patrol_policy.plugin import resolve_model

    model, _ = resolve_model("", load_map(args.map), args.robots)
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / model.name  # outside the bundle: gat_mat reads the .pt itself
        shutil.copy(model, copy)
        specs = {"greedy": "greedy", f"gat_mat ({model.stem}.npz)": "gat_mat",
                 f"gat_mat ({model.stem}.pt)": f"gat_mat:model={copy}"}
        if args.ros:
            from _ros_domains import launch_domains

            for (label, spec), domain in zip(specs.items(), launch_domains(len(specs))):
                print(f"{label:28s} policy nodes' peak memory (MB): "
                      f"{ros_peaks(spec, args.map, args.robots, domain)}")
            return 0
        runs = {label: [] for label in specs}
        for _ in range(args.repeats):  # interleaved, so a slow spell of the machine hits all
            for label, spec in specs.items():
                runs[label].append(sample(spec, args.map, args.robots))
    pt = list(specs)[-1]
    base_s = statistics.median(r["seconds"] for r in runs[pt])
    base_mb = statistics.median(r["rss_mb"] for r in runs[pt])
    print(f"map {args.map}, {args.robots} robots; {args.repeats} fresh processes each "
          f"(median; ratio to the .pt path)")
    for label, rs in runs.items():
        s = statistics.median(r["seconds"] for r in rs)
        mb = statistics.median(r["rss_mb"] for r in rs)
        print(f"{label:28s} start {s:6.2f} s ({s / base_s:4.2f})  peak memory {mb:6.0f} MB "
              f"({mb / base_mb:4.2f})  torch imported: {rs[0]['torch']}")
    return 0


if __name__ == "__main__":
    sys.exit(run_reporting(main, "bench_policy_start.py"))
