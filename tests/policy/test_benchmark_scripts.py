"""The benchmark scripts the docs give still run: each, shrunk to seconds, exits 0 and prints
its figures. (What they measure is not asserted here: timings belong to the scripts, not to
tests. Three of them had stopped running after the trainer's rollout became a list of parts.)
And they refuse bad input as the `patrol` command does, in one line."""

import importlib.util
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"


@pytest.mark.parametrize("script, args, expect", [
    ("bench_train.py", ["--updates", "1", "--envs", "2"],
     r"2 episodes of 1000 steps.*\n.*rollout [\d.]+ s/episode, update [\d.]+ s/episode"),
    ("bench_attention.py", ["--repeats", "1", "--envs", "2", "--steps", "200"],
     r"2 episodes per update(.|\n)*update: [\d.]+x as fast with the network's attention"),
    ("bench_rollout.py", ["--repeats", "1", "--envs", "2", "--steps", "200"],
     r"numpy act \(now\) +[\d.]+ s +[\d.]+x as fast as the first"),
    ("bench_inference.py", ["--decisions", "20"], r"gat_mat \(plugin, numpy path\) +[\d.]+ ms wall"),
    ("bench_policy_start.py", ["--repeats", "1"], r"gat_mat \(grid_n3\.npz\) +start +[\d.]+ s"),
    ("bench_env.py", ["--runs", "1", "--steps", "100", "--repeat", "1"],
     r"patrol_env\.env\(\) +[\d.]+ +\d+"),
    # another env.py timed in the same passes (here the env's own file: the same code)
    ("bench_env.py", ["--runs", "1", "--steps", "100", "--repeat", "1", "--compare-with",
                      str(BENCHMARKS.parent / "src/patrol_env/patrol_env/env.py")],
     r"patrol_env\.env\(\) / env\.py: [\d.]+ \(median of the passes\)"),
    ("bench_jobs.py", ["--runs", "2", "--steps", "100", "--repeat", "1"], r"\(the same runs\)"),
    ("bench_attacks.py", ["--runs", "1", "--steps", "200", "--repeat", "1"],
     r"attack time / run time = [\d.]+"),
    ("bench_strategies_agi.py", ["--runs", "2", "--steps", "200", "--policy", "greedy"],
     r"\| grid\.graph \| 4 \|"),
    ("bench_strategies_agi.py", ["--packs", "--runs", "1", "--steps", "200", "--policy", "hcr"],
     r"\| irregular \| 4 \| [\d.]+ % of \d+ \| [\d.]+ % of \d+ \|"),
])
def test_benchmark_script_runs(tmp_path, script, args, expect):
    done = subprocess.run([sys.executable, str(BENCHMARKS / script), *args], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert re.search(expect, done.stdout), done.stdout[-2000:]


SCRIPTS = sorted(p.name for p in BENCHMARKS.glob("bench_*.py"))
assert len(SCRIPTS) == 13, SCRIPTS


@pytest.mark.parametrize("script, args", [
    ("bench_eval.py", ["--repeat", "0"]),
    ("bench_scale.py", ["--repeat", "0"]),
    ("bench_scale.py", ["--policy", "nosuch"]),
    ("bench_attacks.py", ["--runs", "0"]),
    ("bench_attacks.py", ["--repeat", "0"]),
    ("bench_env.py", ["--runs", "0"]),
    ("bench_env.py", ["--map", "nosuch"]),
    ("bench_env.py", ["--compare-with", "nosuch.py"]),
    ("bench_inference.py", ["--decisions", "0"]),
    ("bench_inference.py", ["--map", "nosuch"]),
    ("bench_inference.py", ["--model", "nosuch", "--decisions", "1"]),
    ("bench_jobs.py", ["--jobs", "0"]),
    ("bench_distribution.py", ["--groups", "x"]),
    ("bench_distribution.py", ["--groups", "4,4"]),
    ("bench_distribution.py", ["--repeats", "0"]),
    ("bench_policy_start.py", ["--repeats", "0"]),
    ("bench_policy_start.py", ["--map", "nosuch"]),
    ("bench_train.py", ["--updates", "0"]),
    ("bench_train.py", ["--envs", "0"]),
    ("bench_attention.py", ["--envs", "0"]),
    ("bench_rollout.py", ["--threads", "0"]),
    ("bench_strategies_agi.py", ["--runs", "0"]),
    ("bench_strategies_agi.py", ["--runs", "1"]),  # a standard error needs two runs
    ("bench_strategies_agi.py", ["--policy", "nosuch"]),
    ("bench_ros.py", ["--repeats", "0"]),
    ("bench_ros.py", ["--seed", "-1"]),
] + [(script, ["--bogus"]) for script in SCRIPTS])
def test_benchmark_script_refuses_bad_input_in_one_line(tmp_path, script, args):
    """Refused before anything is timed (or launched): status 2 and one line naming the
    script, as the `patrol` command refuses bad input; never a traceback nor figures."""
    done = subprocess.run([sys.executable, str(BENCHMARKS / script), *args], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, (done.returncode, done.stdout[-1000:], done.stderr[-2000:])
    lines = done.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{script}: error: "), done.stderr[-2000:]
    assert done.stdout == ""


def load_script(monkeypatch, name):
    """A benchmark script as a module (its own folder on the path, as when it is run)."""
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    spec = importlib.util.spec_from_file_location(name, BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# what the simulator of a `patrol launch` prints at its end (bench_ros reads its figures)
LAUNCH_OUTPUT = ("simulator: 10 steps in 0.01 s (1000 steps/s); "
                 "decision round p50 1.00 ms, p99 2.00 ms\n")


@pytest.fixture
def ros_benchmark(monkeypatch, tmp_path):
    """Launches recorded instead of run (their ROS_DOMAIN_ID and discovery range), and the
    temporary files of the benchmark in tmp_path, to see that none is left."""
    pytest.importorskip("rclpy")  # the domain check is the nodes' own (patrol_msgs_py.ros)
    launched = []

    def run(cmd, env, **kwargs):  # bench_ros
        launched.append((env["ROS_DOMAIN_ID"], env["ROS_AUTOMATIC_DISCOVERY_RANGE"]))
        return subprocess.CompletedProcess(cmd, 0, LAUNCH_OUTPUT, "")

    class Launch:  # bench_policy_start: a launch that has already ended
        returncode = 0

        def __init__(self, cmd, env, **kwargs):
            launched.append((env["ROS_DOMAIN_ID"], env["ROS_AUTOMATIC_DISCOVERY_RANGE"]))

        def poll(self):
            return 0

    monkeypatch.setattr(subprocess, "run", run)
    monkeypatch.setattr(subprocess, "Popen", Launch)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    return launched


@pytest.mark.parametrize("script, args, domain", [
    ("bench_ros", ["--steps", "10", "--repeats", "3", "--skip-gat-mat"], 190),
    ("bench_policy_start", ["--ros"], 7),  # one launch for each of its three policies
])
def test_ros_benchmarks_launch_in_the_callers_domain(monkeypatch, tmp_path, ros_benchmark,
                                                    script, args, domain):
    """ROS_DOMAIN_ID, when set, is the first launch's domain and the next launches take the
    next ones (a shared machine's users each keep to their own domains); discovery stays on
    this machine; the benchmark's temporary folders (launch logs, model copies) are gone
    after it."""
    bench = load_script(monkeypatch, script)
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    monkeypatch.setattr(sys, "argv", [f"{script}.py", *args])
    assert bench.main() == 0
    assert ros_benchmark == [(str(domain + k), "LOCALHOST") for k in range(3)]
    assert list(tmp_path.iterdir()) == []


def test_ros_benchmark_refuses_domains_past_the_last(monkeypatch, capsys, ros_benchmark):
    """Three launches from ROS_DOMAIN_ID=231 would need domain 233, past the 232 the nodes
    accept: refused in one line before any launch."""
    bench = load_script(monkeypatch, "bench_ros")
    monkeypatch.setenv("ROS_DOMAIN_ID", "231")
    monkeypatch.setattr(sys, "argv", ["bench_ros.py", "--steps", "10", "--repeats", "3",
                                      "--skip-gat-mat"])
    assert bench.run_reporting(bench.main, "bench_ros.py") == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "ROS_DOMAIN_ID=231" in err[0] and "233" in err[0], err
    assert ros_benchmark == []


def test_launch_domains_drawn_when_unset_and_checked_when_set(monkeypatch):
    pytest.importorskip("rclpy")
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    from _ros_domains import launch_domains

    from patrol_sim.cli import CLIError

    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    drawn = launch_domains(3)
    assert drawn == list(range(drawn[0], drawn[0] + 3)) and 1 <= drawn[0] and drawn[-1] <= 232
    monkeypatch.setenv("ROS_DOMAIN_ID", "230")
    assert launch_domains(3) == [230, 231, 232]  # the last one Fast DDS has ports for
    monkeypatch.setenv("ROS_DOMAIN_ID", "seven")
    with pytest.raises(CLIError, match="ROS_DOMAIN_ID=seven"):
        launch_domains(1)
