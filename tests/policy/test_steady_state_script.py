"""experiments/universal/two_robot_dead_ends/steady_state.py: a node's idleness summed over a
window, worked by hand, and the whole run's mean idleness is the run's AGI."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from policy_support import script_module

SCRIPT = (Path(__file__).resolve().parents[2] / "experiments" / "universal"
          / "two_robot_dead_ends" / "steady_state.py")


def _module():
    return script_module(SCRIPT, "steady_state")


def test_idleness_over_a_window_worked_by_hand():
    ss = _module()
    # visits at t = 3 and t = 5, horizon 7: the idleness after steps 1 … 7 is 1 2 0 1 0 1 2
    # (a visit records the interval and resets the idleness before IGI is taken)
    assert ss.idleness_sum([3, 2], 7, 0, 7) == 7
    assert ss.idleness_sum([3, 2], 7, 2, 6) == 0 + 1 + 0 + 1  # steps 3, 4, 5, 6
    assert ss.idleness_sum([3, 2], 7, 5, 7) == 1 + 2  # only the open interval
    assert ss.idleness_sum([], 4, 0, 4) == 1 + 2 + 3 + 4  # never visited


def test_the_whole_run_gives_its_agi_and_the_script_compares_two_policies(tmp_path):
    from policy_support import patrol_here

    out = tmp_path / "trace"
    proc = patrol_here("eval", "--map", "grid", "--robots", "2", "--steps", "400", "--runs", "2",
                       "--seed", "3", "--policy", "greedy", "--policy", "random", "--trace",
                       "--no-progress", "--out", out)
    assert proc.returncode == 0, proc.stderr
    ss = _module()
    rows = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    for row in rows:
        assert ss.mean_idleness(row, 0, row["steps"]) == pytest.approx(row["agi"], rel=1e-9)
    proc = subprocess.run([sys.executable, str(SCRIPT), str(out / "runs.jsonl"), "--policy",
                           "random", "--split", "100"], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert [line.split(":")[0] for line in lines] == ["seed 3", "seed 4"]
    proc = subprocess.run([sys.executable, str(SCRIPT), str(out / "runs.jsonl"), "--policy",
                           "nosuch"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "no runs of policy 'nosuch'" in proc.stderr
    assert "Traceback" not in proc.stderr
    proc = subprocess.run([sys.executable, str(SCRIPT), str(out / "runs.jsonl"), "--policy",
                           "random", "--split", "400"], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2 and "not inside the runs' horizon" in proc.stderr
