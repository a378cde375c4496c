"""experiments/universal/loop_corridor_probe/loop_corridor.py: its maps are valid patrol maps
with the stated shape (a corridor ring with chords, rooms as dead ends), the same for a seed;
and summary.py pairs runs by seed, as zero_shot.py's tables do."""

import json
from pathlib import Path

from policy_support import script_module

FOLDER = Path(__file__).resolve().parents[2] / "experiments" / "universal" / "loop_corridor_probe"


def test_a_loop_corridor_map_has_the_shape_it_says_and_repeats_for_its_seed():
    from patrol_sim.maps import map_from_dict

    lc = script_module(FOLDER / "loop_corridor.py", "loop_corridor")
    doc = lc.loop_corridor(20, 4, 0.85, 7)
    assert doc == lc.loop_corridor(20, 4, 0.85, 7)
    assert doc != lc.loop_corridor(20, 4, 0.85, 8)
    m = map_from_dict(doc, source="probe")
    rooms = m.num_patrol - 20
    assert 0 < rooms <= 20
    # every room is a dead end off a corridor node; the corridor nodes keep the ring and chords
    dead = [v for v in range(m.num_patrol) if len(m.neighbours[v]) == 1]
    assert sorted(dead) == list(range(20, m.num_patrol))
    corridor_edges = sum(1 for e in doc["edges"] if e[0] < 20 and e[1] < 20)
    assert corridor_edges == 20 + 4  # the ring and the chords: 1 + 4 loops
    assert all(e[2] >= 2 for e in doc["edges"])
    assert lc.loop_corridor(20, 4, 0.0, 7)["nodes"].keys() == set(range(20))  # no rooms


def test_the_summary_pairs_runs_by_seed(tmp_path):
    summary = script_module(FOLDER / "summary.py", "lc_summary")
    rows = [("greedy", {}, 1, 10.0, 5.0), ("greedy", {}, 2, 20.0, 5.0),
            ("gat_mat", {"model": "universal", "temperature": 0.0}, 1, 11.0, 7.0),
            ("gat_mat", {"model": "universal", "temperature": 0.0}, 2, 20.0, 8.0)]
    (tmp_path / "runs.jsonl").write_text("".join(
        json.dumps({"policy": p, "params": q, "seed": s, "agi": a, "entropy": h}) + "\n"
        for p, q, s, a, h in rows))
    by = summary.runs(tmp_path)
    assert set(by) == {"greedy", "gat_mat:model=universal"}
    # the ratio of the means, 31 / 30 (not the mean of the ratios, 1.05); the paired differences
    # 1 and 0 have a standard error of 0.5, over greedy's mean 15: 0.033
    assert summary.cell(by["gat_mat:model=universal"], by["greedy"]) == "1.033 ± 0.033, +2.50"
