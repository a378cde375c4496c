"""experiments/visit_rates.py: AGI's rate and spread terms per policy, worked by hand."""

from pathlib import Path

import pytest

from patrol_sim.maps import load_map


def test_hand_worked_terms(run_experiment_script):
    # after the first interval: node 0 has 10, 30 (μ 20, σ² 100), node 1 has 40, 40 (μ 40,
    # σ² 0), node 2 too few intervals. Rate term (20 + 40) / 2 / 2 = 15, spread term
    # (100 / 40 + 0) / 2 = 1.25, equal shares 2 / (1/20 + 1/40) / 2 = 40 / 3
    run = {"map": "grid", "robots": 2, "policy": "p", "params": {}, "seed": 0, "agi": 17.0,
           "entropy": 1.0, "start_nodes": [0, 1], "intervals": [[3, 10, 30], [4, 40, 40], [7, 9]]}
    proc = run_experiment_script("visit_rates.py", [run, dict(run, agi=19.0)])
    assert proc.returncode == 0, proc.stderr
    row = proc.stdout.splitlines()[1].split()
    assert row[1:3] == ["p", "mixed"]  # grid nodes 0 and 1 are neighbours: two colours
    runs, agi, rate, spread, equal = row[3:8]
    assert int(runs) == 2 and float(agi) == pytest.approx(18.0)
    assert float(rate) == pytest.approx(15.0, abs=0.01)
    assert float(spread) == pytest.approx(1.25, abs=0.01)
    assert float(equal) == pytest.approx(40 / 3, abs=0.01)
    degrees = [len(n) for n in load_map("grid").neighbours]
    assert degrees[:2] == [2, 2]  # grid's corner 0 and its neighbour 1: one cell, (20 + 40) / 2
    assert " ".join(row[8:]) == "2: 30.0"


def test_a_run_without_intervals_is_refused(run_experiment_script):
    proc = run_experiment_script("visit_rates.py", [{"map": "grid", "robots": 2, "policy": "p", "params": {}, "seed": 0,
                            "agi": 1.0, "entropy": 1.0, "start_nodes": [0, 1]}])
    assert proc.returncode != 0 and "no 'intervals'" in proc.stderr


@pytest.mark.parametrize("content", [None, "not a run\n", "[1, 2]\n", ""])
def test_a_missing_or_unreadable_run_file_is_refused_in_one_line(tmp_path, content):
    import subprocess
    import sys

    from policy_support import assert_refused

    experiments = Path(__file__).resolve().parents[2] / "experiments"

    path = tmp_path / "runs.jsonl"
    if content is not None:
        path.write_text(content)
    proc = subprocess.run([sys.executable, str(experiments / "visit_rates.py"), str(path)],
                          capture_output=True, text=True)
    assert_refused(proc)
    assert str(path) in proc.stderr
