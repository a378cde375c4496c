"""experiments/interval_shape.py: per-node H, its Miller–Madow estimate and the best entropy
for the same moments, on runs made up so that the first two can be worked by hand."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "experiments" / "interval_shape.py"


def _rows(stdout):
    return {tuple(line.split()[1:3]): [float(x) for x in line.split()[3:]]
            for line in stdout.splitlines()[1:]}


def test_hand_worked_nodes(run_experiment_script):
    # grid starts 0 and 1 are neighbours, so of two colours: "mixed"; node 0 after its first
    # interval: 9, 9, 18, 18 -> bins {0: 2, 1: 2}: H = ln 2, K = 2, n = 4; node 1: always 10
    run = {"map": "grid", "robots": 2, "policy": "p", "params": {}, "seed": 0,
           "start_nodes": [0, 1], "intervals": [[3, 9, 9, 18, 18], [4, 10, 10, 10], [7]]}
    proc = run_experiment_script("interval_shape.py", [run])
    assert proc.returncode == 0, proc.stderr
    nodes, h, mm, best = _rows(proc.stdout)[("p", "mixed")]
    assert nodes == 2  # node 2 has too few intervals to count
    assert h == pytest.approx(math.log(2) / 2, abs=1e-3)
    assert mm == pytest.approx((math.log(2) + 1 / 8) / 2, abs=1e-3)
    # node 1 has no spread (H* = 0); node 0's H* is at least the entropy of its own intervals,
    # which have the same moments on the same lattice
    assert best >= math.log(2) / 2 - 1e-3


def test_best_distribution_has_the_moments_and_the_maximum_entropy_form():
    """Given mean and second moment, the maximum-entropy distribution on a lattice is the one
    with those moments and ln p quadratic in x (and only that one)."""
    sys.path.insert(0, str(SCRIPT.parent))
    from entropy_limit import max_entropy_distribution

    support = 9.0 * np.arange(1, 60)
    p = max_entropy_distribution(75.0, 75.0 ** 2 + 30.0 ** 2, support)
    assert p.sum() == pytest.approx(1.0)
    assert p @ support == pytest.approx(75.0, rel=1e-6)
    assert p @ support ** 2 == pytest.approx(75.0 ** 2 + 30.0 ** 2, rel=1e-6)
    coeffs, residual, *_ = np.polyfit(support, np.log(p), 2, full=True)
    assert coeffs[0] < 0 and residual[0] < 1e-12


def test_a_run_without_intervals_is_refused(run_experiment_script):
    proc = run_experiment_script("interval_shape.py", [{"map": "grid", "robots": 2, "policy": "p", "params": {}, "seed": 0,
                            "start_nodes": [0, 1]}])
    assert proc.returncode != 0 and "no 'intervals'" in proc.stderr


@pytest.mark.parametrize("args", [["--bin", "0"], ["--bin", "-3"], ["--bin", "x"],
                                  ["{missing}"], ["--map-file", "{missing}"]])
def test_bad_input_is_refused_in_one_line(run_experiment_script, tmp_path, args):
    from policy_support import assert_refused

    run = {"map": "grid", "robots": 2, "policy": "p", "params": {}, "seed": 0,
           "start_nodes": [0, 1], "intervals": [[3, 9, 9, 18, 18], [4, 10, 10, 10], [7]]}
    missing = str(tmp_path / "missing.jsonl")
    assert_refused(run_experiment_script("interval_shape.py", [run],
                                         *(a.format(missing=missing) for a in args)))
