"""experiments/trade_off_ceiling.py: the H_G ceiling at a given AGI, with dead ends' forced
returns; worked by hand on single nodes, and checked against real runs on a map with dead ends."""

import math
import sys
from pathlib import Path

import pytest

from patrol_sim.evaluation import evaluate, resolve_policies
from patrol_sim.maps import load_map

EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"
CUMBERLAND = Path(__file__).resolve().parents[1] / "data" / "patrolling_sim_maps" / "cumberland.graph"
sys.path.insert(0, str(EXPERIMENTS))
from trade_off_ceiling import dead_ends, node_ceiling  # noqa: E402


def test_a_node_without_spread_or_forced_returns():
    # 4 intervals of 10: cost 4 * 10 * 9 / 2 = 180 (Σ Δ(Δ − 1)/2), one bin, no entropy
    costs, entropy, sampled = node_ceiling(4, 10.0, {}, 10)
    assert costs[0] == pytest.approx(180.0)
    assert entropy[0] == 0.0 and sampled[0] == 0.0


def test_forced_returns_by_hand():
    # n = 4 of mean 20 (80 steps in all), 2 forced returns of 6 steps (bin 0): the other 2 cover
    # 80 - 12 = 68 steps, mean 34. Without spread: H = ln 2 (forced or not), cost
    # 2 * 6 * 5 / 2 + 2 * 34 * 33 / 2 = 30 + 1122
    costs, entropy, _ = node_ceiling(4, 20.0, {6: 2}, 10)
    assert costs[0] == pytest.approx(1152.0)
    assert entropy[0] == pytest.approx(math.log(2))
    # forced returns of 12 steps may fall in bin 0 or 1 (a robot passing meanwhile splits them):
    # the ceiling spreads them over both, ln 2 + 1/2 ln 2
    costs, entropy, _ = node_ceiling(4, 20.0, {12: 2}, 10)
    assert costs[0] == pytest.approx(2 * 12 * 11 / 2 + 2 * 28 * 27 / 2)
    assert entropy[0] == pytest.approx(1.5 * math.log(2))
    # a node whose every interval is forced has no free one to vary: what is left is the forced
    # returns' own spread over their bins (one bin for 6 steps, two for 12)
    costs, entropy, _ = node_ceiling(2, 6.0, {6: 2}, 10)
    assert list(entropy) == [0.0] and costs[0] == pytest.approx(30.0)
    costs, entropy, _ = node_ceiling(2, 12.0, {12: 2}, 10)
    assert entropy[0] == pytest.approx(math.log(2)) and costs[0] == pytest.approx(132.0)


def test_the_ceiling_grows_with_the_cost_and_approaches_the_gaussian():
    costs, entropy, sampled = node_ceiling(60, 75.0, {}, 10)
    assert (costs[1:] > costs[:-1]).all() and (entropy[1:] >= entropy[:-1] - 1e-9).all()
    assert (sampled <= entropy).all()
    # near σ = 30 a wide max-entropy law on the integers is about a Gaussian, whose entropy in
    # 10-step bins is ½ ln(2πe σ²) − ln 10; cost = 60 (E[Δ²] − 75) / 2 gives σ back
    variance = 2 * costs / 60 + 75.0 - 75.0 ** 2
    k = int(abs(variance - 900.0).argmin())
    assert 25 < math.sqrt(variance[k]) < 35
    assert entropy[k] == pytest.approx(0.5 * math.log(2 * math.pi * math.e * variance[k]) - math.log(10), abs=0.03)


def test_dead_ends_of_cumberland():
    m = load_map(str(CUMBERLAND))
    ends = dead_ends(m)
    assert sum(len(v) for v in ends.values()) == sum(len(n) == 1 for n in m.neighbours) > 0
    for c, nodes in ends.items():
        assert all(m.neighbours[d] == [c] for d in nodes) and len(m.neighbours[c]) > 1


def test_real_runs_stay_under_their_ceiling(tmp_path, run_experiment_script):
    m = load_map(str(CUMBERLAND))
    results = evaluate(m, 4, resolve_policies(["greedy", "random"]), runs=2, steps=2000, seed=3,
                       attacks=False)
    runs = [r.record() for batch in results.values() for r in batch]
    proc = run_experiment_script("trade_off_ceiling.py", runs, "--map-file", str(CUMBERLAND),
                                 "--agi", "20,60,1000")
    assert proc.returncode == 0, proc.stderr
    rows = {line.split("|")[2].strip(): [c.strip() for c in line.split("|")[3:-1]]
            for line in proc.stdout.splitlines()[2:]}
    assert set(rows) == {"greedy", "random"}
    for policy, cells in rows.items():
        entropy = float(cells[2])
        forced_share = float(cells[4])
        own, own_sampled = (float(x.strip("()")) for x in cells[5].split())
        assert 0.1 < forced_share < 0.5  # cumberland: 18 of its 40 nodes are dead ends
        assert own >= own_sampled >= entropy  # no policy beats the ceiling at its own AGI
        at_1000 = float(cells[8].split()[0])
        assert at_1000 >= own
        # the runs' visit rates leave no AGI as low as 20, whatever the spread
        assert cells[6].startswith("none below")


def test_runs_without_intervals_are_refused(run_experiment_script):
    proc = run_experiment_script("trade_off_ceiling.py", [{"map": "grid", "robots": 2, "policy": "p",
                                                          "params": {}, "seed": 0, "steps": 10}])
    assert proc.returncode != 0 and "no 'intervals'" in proc.stderr


@pytest.mark.parametrize("args", [["--bin", "-1"], ["--bin", "0"], ["--agi", "40,x"],
                                  ["--agi", "40,,45"], ["--agi", "-5"], ["{missing}"]])
def test_bad_input_is_refused_in_one_line(run_experiment_script, tmp_path, args):
    from policy_support import assert_refused

    run = {"map": "grid", "robots": 2, "policy": "p", "params": {}, "seed": 0, "steps": 100,
           "agi": 20.0, "entropy": 1.0, "start_nodes": [0, 1], "intervals": [[5, 9]] * 25}
    missing = str(tmp_path / "missing.jsonl")
    assert_refused(run_experiment_script("trade_off_ceiling.py", [run],
                                         *(a.format(missing=missing) for a in args)))
