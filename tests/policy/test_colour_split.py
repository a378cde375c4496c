"""experiments/colour_split.py: runs split by start colour and re-weighted, worked by hand."""

from pathlib import Path

import pytest


def test_split_and_reweighting_by_hand(run_experiment_script):
    # grid's 5 x 5 nodes: node (r, c) = 5r + c has colour (r + c) % 2, so 0, 2, 4 are one colour
    # (13 nodes) and 0, 1, 2 mixed. Three distinct uniform start nodes all fall on one colour
    # with probability (C(13, 3) + C(12, 3)) / C(25, 3) = (286 + 220) / 2300 = 0.22.
    base = {"map": "grid", "robots": 3, "policy": "p", "params": {}, "seed": 0}
    runs = [dict(base, start_nodes=[0, 2, 4], agi=40.0, entropy=50.0),
            dict(base, start_nodes=[0, 1, 2], agi=44.0, entropy=60.0),
            dict(base, start_nodes=[6, 7, 8], agi=46.0, entropy=62.0),
            dict(base, robots=2, start_nodes=[0, 1], agi=99.0, entropy=9.0)]  # other team: left out
    proc = run_experiment_script("colour_split.py", runs, "--map", "grid", "--robots", "3")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].endswith("0.220")
    row = lines[2].split()
    assert row[0] == "p"
    assert row[1:6] == ["1", "runs", "40.00", "/", "50.00"]
    assert row[6:11] == ["2", "runs", "45.00", "/", "61.00"]
    share = 506 / 2300
    assert float(row[11]) == pytest.approx(share * 40 + (1 - share) * 45, abs=0.01)
    assert float(row[13]) == pytest.approx(share * 50 + (1 - share) * 61, abs=0.01)


def test_labels_leave_out_unset_parameters():
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "experiments"))
    from colour_split import label

    # what gat_mat records for model=universal with nothing else given
    unset = {"model": "universal", "temperature": 0.0, "targets": "", "idleness_weight": -1.0,
             "hg_weight": 0.0}
    assert label({"policy": "gat_mat", "params": unset}) == "gat_mat:model=universal"
    given = dict(unset, model="/runs/ft/p4b.pt", temperature=1.0, targets="exclusive")
    assert label({"policy": "gat_mat", "params": given}) == \
        "gat_mat:model=p4b.pt,targets=exclusive,temperature=1.0"
    assert label({"policy": "greedy", "params": {}}) == "greedy"


GRID_RUN = {"map": "grid", "robots": 3, "policy": "p", "params": {}, "seed": 0,
            "start_nodes": [0, 1, 2], "agi": 44.0, "entropy": 60.0}


@pytest.mark.parametrize("args", [
    ["--map", "nosuch", "--robots", "3", "{runs}"],
    ["--map", "grid", "--robots", "0", "{runs}"],
    ["--map", "grid", "--robots", "x", "{runs}"],
    ["--map", "strip", "--robots", "3", "{runs}"],  # no run on strip: an empty table
    ["--map", "grid", "--robots", "2", "{runs}"],  # no run with 2 robots
    ["--map", "grid", "--robots", "3", "{missing}"],
    ["--map", "grid", "--robots", "3", "{not_json}"],
    ["--map", "grid", "--robots", "3", "{no_start}"],
    ["--map", "irregular", "--robots", "3", "{runs}"],  # not bipartite: nothing to split
])
def test_bad_input_is_refused_in_one_line(tmp_path, args):
    import json
    import subprocess
    import sys

    from policy_support import assert_refused

    experiments = Path(__file__).resolve().parents[2] / "experiments"

    places = {"runs": tmp_path / "runs.jsonl", "missing": tmp_path / "missing.jsonl",
              "not_json": tmp_path / "notes.txt", "no_start": tmp_path / "no_start.jsonl"}
    places["runs"].write_text(json.dumps(GRID_RUN) + "\n")
    places["not_json"].write_text("runs of 2026-12-24\n")
    places["no_start"].write_text(json.dumps({k: v for k, v in GRID_RUN.items()
                                              if k != "start_nodes"}) + "\n")
    proc = subprocess.run([sys.executable, str(experiments / "colour_split.py"),
                           *(a.format(**{k: str(v) for k, v in places.items()}) for a in args)],
                          capture_output=True, text=True)
    assert_refused(proc)
