"""The benchmark scripts the docs give still run: each, shrunk to seconds, exits 0 and prints
its figures. (What they measure is not asserted here: timings belong to the scripts, not to
tests. Three of them had stopped running after the trainer's rollout became a list of parts.)
And they refuse bad input as the `patrol` command does, in one line."""

import re
import subprocess
import sys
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
