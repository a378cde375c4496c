"""experiments/entropy_limit.py: its refusals of bad input, and an AGI no policy can reach."""

import subprocess
import sys
from pathlib import Path

import pytest

from policy_support import assert_refused

SCRIPT = Path(__file__).resolve().parents[2] / "experiments" / "entropy_limit.py"


def _script(*args):
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True,
                          timeout=120)


@pytest.mark.parametrize("args", [
    ["--robots", "0"], ["--steps", "-5"], ["--seeds", "0"], ["--agi", "x"], ["--agi", "-1"],
    ["--map", "nosuch"],
    ["--robots", "26"],  # grid has 25 patrol nodes
    ["--steps", "5"],  # grid's edges take 9 steps: no arrival before T
    ["--map", "irregular"],  # edges of many lengths
])
def test_bad_input_is_refused_in_one_line(args):
    assert_refused(_script(*args))


def test_an_agi_below_the_least_the_visits_allow_is_said_so():
    # grid, N = 3, T = 5000, edges of 9 steps: 3 * 555 visits over 25 nodes, 66.6 each, a mean
    # interval of 5000 / 66.6 = 75.08; evenly spaced intervals give the least AGI, half of it
    proc = _script("--agi", "30", "--seeds", "2")
    assert proc.returncode == 0, proc.stderr
    assert "  mean AGI 30.00: below the least these visits allow (37.54)" in proc.stdout
