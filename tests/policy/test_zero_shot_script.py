"""experiments/universal/zero_shot.py: the cases it fixes, its calibration rule and its table,
worked by hand."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "experiments" / "universal" / "zero_shot.py"
DATA = Path(__file__).resolve().parents[1] / "data" / "patrolling_sim_maps"


def _module():
    from policy_support import script_module

    return script_module(SCRIPT, "zero_shot")


def _runs(agi_hg_by_case):
    """{case: [(agi, hg) per seed]} -> read_runs' shape, seeds 0, 1, ..."""
    return {case: dict(enumerate(pairs)) for case, pairs in agi_hg_by_case.items()}


def test_test_cases_are_every_team_that_fits_and_two_sizes_per_family():
    zs = _module()
    labels = [label for label, _, _ in zs.cases("test", DATA)]
    # 1r5 has 12 patrol nodes: N = 2 and 4 fit (M >= 2N), 8 does not; the others take all three
    assert "1r5/4" in labels and "1r5/8" not in labels and "cumberland/8" in labels
    assert len([lab for lab in labels if "-" not in lab]) == 2 + 4 * 3
    assert {lab for lab in labels if "-" in lab} == {
        f"{f}-{n}/{r}" for f in ("office", "grid", "ring", "tree", "geometric")
        for n, r in ((40, 4), (120, 8))}


def test_the_small_diagnostic_set_has_the_sizes_and_teams_it_names():
    zs = _module()
    small = zs.cases("small", DATA)
    assert len(small) == 3 * 5
    for label, patrol_map, robots in small:
        nodes, team = label.split("-")[1].split("/")
        assert patrol_map.num_patrol == int(nodes) and robots == int(team)


def test_structure_counts_dead_ends_and_edge_travel(capsys):
    zs = _module()
    assert zs.main(["structure", "--reference", str(DATA)]) == 0
    rows = {line.split(" | ")[0].lstrip("| "): line for line in capsys.readouterr().out.splitlines()}
    # 1r5: nodes 0, 2, 3, 6, 8, 9 and 11 have one neighbour (7 of 12); its 11 edges take
    # 1 + 7 + 4 + 4 + 2 + 2 + 3 + 4 + 8 + 7 + 1 = 43 steps, 3.9 on average
    assert rows["1r5"] == "| 1r5 | 0.58 (0.58–0.58) | 3.9 |"
    assert rows["grid"].startswith("| grid | 0.00 ") and "| 6.0 |" in rows["grid"]
    assert rows["ring (generated)"].startswith("| ring (generated) | 0.00 (0.00–0.00)")


def test_calibration_takes_the_largest_temperature_meeting_the_target_on_every_case():
    zs = _module()
    greedy = _runs({"a": [(100.0, 10.0), (100.0, 10.0)], "b": [(50.0, 5.0), (50.0, 5.0)]})
    candidates = {
        ("shared", 0.2): _runs({"a": [(99.0, 11.0)] * 2, "b": [(50.0, 6.0)] * 2}),   # meets
        ("shared", 0.5): _runs({"a": [(102.0, 12.0)] * 2, "b": [(51.0, 7.0)] * 2}),  # 1.02, 1.02
        ("shared", 1.0): _runs({"a": [(101.0, 13.0)] * 2, "b": [(52.0, 8.0)] * 2}),  # b: 1.04
    }
    assert zs.choose_operating_point(candidates, greedy)[0] == ("shared", 0.5)
    # H_G at or below greedy's on one case disqualifies a temperature
    candidates["shared", 0.5]["b"] = {0: (51.0, 5.0), 1: (51.0, 5.0)}
    assert zs.choose_operating_point(candidates, greedy)[0] == ("shared", 0.2)
    # another target rule meeting it at a larger temperature wins; at an equal one, shared does
    candidates["exclusive", 1.0] = _runs({"a": [(103.0, 11.0)] * 2, "b": [(51.0, 6.0)] * 2})
    assert zs.choose_operating_point(candidates, greedy)[0] == ("exclusive", 1.0)
    candidates["shared", 1.0] = _runs({"a": [(100.0, 11.0)] * 2, "b": [(50.0, 6.0)] * 2})
    assert zs.choose_operating_point(candidates, greedy)[0] == ("shared", 1.0)
    # none meets it: the smallest worst-case ratio (0.7: 1.05; 1.0: 1.04; exclusive 0.7: 1.02
    # but with H_G below greedy's on b)
    none = {("shared", 0.7): _runs({"a": [(105.0, 11.0)] * 2, "b": [(50.0, 6.0)] * 2}),
            ("shared", 1.0): _runs({"a": [(100.0, 11.0)] * 2, "b": [(52.0, 6.0)] * 2}),
            ("exclusive", 0.7): _runs({"a": [(102.0, 11.0)] * 2, "b": [(50.0, 4.0)] * 2})}
    key, why = zs.choose_operating_point(none, greedy)
    assert key == ("exclusive", 0.7) and "none meets" in why


def test_table_ratio_its_paired_standard_error_and_the_verdict(tmp_path):
    def write(name, policy, rows):
        path = tmp_path / name
        path.write_text("".join(json.dumps({"case": c, "policy": policy, "seed": s, "steps": 10,
                                            "agi": a, "entropy": h}) + "\n"
                                for c, s, a, h in rows))
        return path

    mine = write("mine.jsonl", "mine", [("x/2", 0, 10.0, 5.0), ("x/2", 1, 12.0, 5.0),
                                        ("y/2", 0, 30.0, 1.0), ("y/2", 1, 30.0, 1.0)])
    base = write("base.jsonl", "greedy", [("x/2", 0, 10.0, 4.0), ("x/2", 1, 10.0, 4.0),
                                          ("y/2", 0, 20.0, 2.0), ("y/2", 1, 20.0, 2.0)])
    proc = subprocess.run([sys.executable, str(SCRIPT), "table", str(mine), str(base)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    rows = {line.split("|")[1].strip(): line for line in proc.stdout.splitlines()
            if line.startswith("| x") or line.startswith("| y")}
    # x: AGI 11 against 10 -> 1.100; differences 0 and 2: sd sqrt(2), se 1, / 10 -> 0.100
    assert "1.100 ± 0.100" in rows["x/2"] and rows["x/2"].rstrip().endswith("no |")
    assert "1.500 ± 0.000" in rows["y/2"]
    assert "mine: 0 of 2 cases meet" in proc.stdout
    assert "mean AGI ratio 1.3000" in proc.stdout  # (1.1 + 1.5) / 2
    # a second file of the same policy: both of its columns name their files
    again = write("again.jsonl", "mine", [("x/2", 0, 9.0, 5.0), ("x/2", 1, 9.0, 5.0),
                                          ("y/2", 0, 9.0, 5.0), ("y/2", 1, 9.0, 5.0)])
    proc = subprocess.run([sys.executable, str(SCRIPT), "table", str(mine), str(base), str(again)],
                          capture_output=True, text=True)
    head = proc.stdout.splitlines()[0]
    assert f"| mine ({mine}) AGI / H_G | greedy AGI / H_G | mine ({again}) AGI / H_G |" in head


def test_the_wing_sets_have_their_maps_and_a_comma_joins_sets():
    zs = _module()
    # the fixed sets keep the five families they were chosen with
    assert zs.SET_FAMILIES == ("office", "grid", "ring", "tree", "geometric")
    assert not any(label.startswith("wing") for label, _, _ in zs.cases("validation", DATA))
    both = zs.cases("validation,validation-wing", DATA)
    assert [label for label, _, _ in both] == [
        f"{f}-50/4" for f in zs.SET_FAMILIES] + ["wing-50/4", "wing-20/2"]
    for label, patrol_map, robots in both[5:] + zs.cases("wing", DATA):
        nodes, team = label.split("-")[1].split("/")
        assert patrol_map.name.startswith(f"wing-{nodes}-s")
        assert patrol_map.num_patrol == int(nodes) and robots == int(team)
    assert len(zs.cases("wing", DATA)) == 6


def _calibrated_run(tmp_path, *calibration):
    """One small case through `run --calibrate` with the given calibration flags: its line, the
    output, and the case."""
    out = tmp_path / "cal.jsonl"
    proc = subprocess.run([sys.executable, str(SCRIPT), "run", "--policy",
                           "gat_mat:model=universal", "--set", "small", "--shard", "0/15",
                           "--runs", "1", "--steps", "300", "--calibrate", *calibration,
                           "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    (row,) = [json.loads(line) for line in out.read_text().splitlines()]
    label, patrol_map, robots = _module().cases("small", DATA)[0]
    assert row["case"] == label and f"calibrated: T = {row['temperature']:g}" in proc.stdout
    return row, proc.stdout, patrol_map, robots


def test_run_with_cases_runs_only_those_and_the_same_runs_as_the_whole_set(tmp_path):
    from patrol_sim.evaluation import resolve_policies, run_one

    out = tmp_path / "two.jsonl"
    proc = _script("run", *QUICK, "--cases", "tree-50/4,grid-50/4", "--out", out)
    assert proc.returncode == 0, proc.stderr
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert [row["case"] for row in rows] == ["grid-50/4", "tree-50/4"]  # the set's order
    by_label = {label: (m, n) for label, m, n in _module().cases("validation", DATA)}
    greedy = resolve_policies(["greedy"])[0]
    for row in rows:  # each the run the whole set has for that case and seed
        patrol_map, robots = by_label[row["case"]]
        assert run_one(patrol_map, robots, greedy, row["seed"], 10).metrics.agi == row["agi"]


def test_run_with_calibrate_records_each_cases_temperature_and_runs_at_it(tmp_path):
    from patrol_sim.evaluation import run_one

    from patrol_policy.calibration import calibrate, gat_spec

    row, _, patrol_map, robots = _calibrated_run(tmp_path, "--calibration-runs", "2",
                                                 "--calibration-steps", "400", "--jobs", "2")
    assert "idleness_weight" not in row  # the model's own κ, not swept
    spec = gat_spec("universal", row["temperature"], row["targets"])
    assert run_one(patrol_map, robots, spec, row["seed"], 300).metrics.agi == row["agi"]
    # the calibration ran with the runs and horizon given
    chosen = calibrate(patrol_map, robots, "universal", runs=2, steps=400).chosen
    assert (chosen.temperature, chosen.targets) == (row["temperature"], row["targets"])
    refused = subprocess.run([sys.executable, str(SCRIPT), "run", "--policy", "greedy",
                              "--calibrate", "--out", str(tmp_path / "g.jsonl")],
                             capture_output=True, text=True, timeout=120)
    assert refused.returncode != 0 and "--calibrate is for gat_mat" in refused.stderr


def test_run_with_calibrated_idleness_weights_records_and_runs_at_the_chosen_one(tmp_path):
    from patrol_sim.evaluation import run_one

    from patrol_policy.calibration import calibrate, gat_spec

    row, stdout, patrol_map, robots = _calibrated_run(
        tmp_path, "--calibration-runs", "1", "--calibration-steps", "300",
        "--calibration-idleness-weights", "0,1000")
    chosen = calibrate(patrol_map, robots, "universal", runs=1, steps=300,
                       idleness_weights=(0.0, 1000.0)).chosen
    assert row["idleness_weight"] == chosen.idleness_weight in (0.0, 1000.0)
    assert f"idleness weight {chosen.idleness_weight:g})" in stdout
    assert (row["temperature"], row["targets"]) == (chosen.temperature, chosen.targets)
    spec = gat_spec("universal", row["temperature"], row["targets"], row["idleness_weight"])
    assert run_one(patrol_map, robots, spec, row["seed"], 300).metrics.agi == row["agi"]
    alone = subprocess.run([sys.executable, str(SCRIPT), "run", "--policy", "gat_mat",
                            "--calibration-idleness-weights", "16", "--out",
                            str(tmp_path / "x.jsonl")], capture_output=True, text=True,
                           timeout=120)
    assert alone.returncode == 2 and "needs --calibrate" in alone.stderr
    assert len(alone.stderr.strip().splitlines()) == 1


def test_the_idleness_weight_rule_takes_the_smallest_worst_case_of_those_meeting():
    zs = _module()
    greedy = _runs({"a": [(100.0, 10.0)] * 2, "b": [(50.0, 5.0)] * 2})
    candidates = {
        ("exclusive", 0.2, 0.0): _runs({"a": [(102.0, 11.0)] * 2, "b": [(50.0, 6.0)] * 2}),
        ("exclusive", 0.2, 8.0): _runs({"a": [(99.0, 11.0)] * 2, "b": [(50.5, 6.0)] * 2}),
        ("exclusive", 0.5, 16.0): _runs({"a": [(98.0, 11.0)] * 2, "b": [(50.0, 6.0)] * 2}),
        # the lowest AGI of all, but H_G at greedy's on b
        ("exclusive", 1.0, 32.0): _runs({"a": [(95.0, 11.0)] * 2, "b": [(48.0, 5.0)] * 2}),
    }
    # worst cases: 1.02, 1.01, 1.00 and (not meeting) 0.96
    key, why = zs.choose_with_idleness_weight(candidates, greedy)
    assert key == ("exclusive", 0.5, 16.0) and "of 3 meeting" in why
    # a tie in the worst case: the smaller weight, then the larger temperature
    candidates["exclusive", 0.2, 4.0] = _runs({"a": [(100.0, 11.0)] * 2, "b": [(49.0, 6.0)] * 2})
    candidates["exclusive", 0.5, 4.0] = _runs({"a": [(100.0, 12.0)] * 2, "b": [(49.0, 6.0)] * 2})
    assert zs.choose_with_idleness_weight(candidates, greedy)[0] == ("exclusive", 0.5, 4.0)
    none = {key: value for key, value in candidates.items() if key[2] in (0.0, 32.0)}
    none["exclusive", 0.2, 0.0] = _runs({"a": [(104.0, 11.0)] * 2, "b": [(50.0, 6.0)] * 2})
    key, why = zs.choose_with_idleness_weight(none, greedy)
    assert key == ("exclusive", 1.0, 32.0) and "none meets" in why


def test_the_dense_set_has_short_revisit_intervals_and_its_rule_is_worked_by_hand():
    from patrol_sim.tour import ideal_revisit_interval

    zs = _module()
    dense = zs.cases("validation-dense", DATA)
    assert len(dense) == 12 and {label.split("-")[0] for label, _, _ in dense} == {
        "office", "grid", "ring", "tree", "geometric", "wing"}
    assert all(ideal_revisit_interval(m, n) < 92 for _, m, n in dense)  # all below the old set's
    # four cases by R; at T = 0.5 only d (R 60) meets; at 2 a, b and c meet but d does not; at 8
    # a and b. Best: T = 2 below R0 = (40 + 60) / 2 = 50 (all four), not 8 (a, b, d: three)
    revisit = {"a": 10.0, "b": 20.0, "c": 40.0, "d": 60.0}
    met = {0.5: {"d"}, 2.0: {"a", "b", "c"}, 8.0: {"a", "b"}}
    assert zs.choose_dense_rule(revisit, met, 0.5, 92) == (2.0, 50.0, 4, 1)
    # with c meeting nowhere, T = 2 below 30 and T = 8 below 30 tie at three: the lower T wins,
    # and R0 = 30 beats R0 = 50, which gives the same three
    met = {0.5: {"d"}, 2.0: {"a", "b"}, 8.0: {"a", "b"}}
    assert zs.choose_dense_rule(revisit, met, 0.5, 92) == (2.0, 30.0, 3, 1)
    # a bound above max_bound is not allowed: below 61 (every case) only with max_bound >= 61
    met = {0.5: set(), 2.0: {"a", "b", "c", "d"}}
    assert zs.choose_dense_rule(revisit, met, 0.5, 92) == (2.0, 61.0, 4, 0)
    assert zs.choose_dense_rule(revisit, met, 0.5, 55) == (2.0, 50.0, 3, 0)
    # the margin tie-break: T = 2 and T = 8 below R0 = 30 both give three; at T = 2 the
    # switched cases a and b meet by 0.1 and 0.5 nats, at T = 8 by 0.3 and 0.4, so T = 8 (its
    # worst, 0.3, beats 0.1). R0 = 50 at T = 8 would switch c too (-1.0): worse, so R0 stays 30
    met = {0.5: {"d"}, 2.0: {"a", "b"}, 8.0: {"a", "b"}}
    margins = {0.5: {"a": -2.0, "b": -1.0, "c": -1.5, "d": 2.0},
               2.0: {"a": 0.1, "b": 0.5, "c": -0.5, "d": 1.0},
               8.0: {"a": 0.3, "b": 0.4, "c": -1.0, "d": 0.5}}
    assert zs.choose_dense_rule(revisit, met, 0.5, 92, margins) == (8.0, 30.0, 3, 1)
    # the count still comes first: with c meeting at T = 2, T = 2 below 50 (four) wins
    met[2.0] = {"a", "b", "c"}
    assert zs.choose_dense_rule(revisit, met, 0.5, 92, margins) == (2.0, 50.0, 4, 1)


def test_the_real_building_set_is_five_other_buildings_with_the_tests_teams():
    import hashlib

    zs = _module()
    real = zs.cases("validation-real", DATA)
    names = {label.split("/")[0] for label, _, _ in real}
    assert names == {"DIAG_floor1", "DISlabs", "broughton", "ctcv", "move_base_arena"}
    # none of them is a test building
    assert not names & {label.split("/")[0] for label, _, _ in zs.cases("test", DATA)}
    # N = 2, 4, 8 where the map has 2N patrol nodes: move_base_arena (14) has no team of 8
    assert len(real) == 14 and "move_base_arena/8" not in {label for label, _, _ in real}
    assert all(m.num_patrol >= 2 * n for _, m, n in real)
    # the files are the ones the folder's README names
    readme = (zs.REAL_BUILDINGS / "README.md").read_text()
    for path in zs.REAL_BUILDINGS.glob("*.graph"):
        assert hashlib.sha256(path.read_bytes()).hexdigest() in readme, path.name


def test_the_two_robot_set_is_dead_end_rich_and_its_rule_is_worked_by_hand():
    zs = _module()
    two = zs.cases("validation-two", DATA)
    assert len(two) == 12 and all(n == 2 for _, _, n in two)
    assert {label.split("-")[0] for label, _, _ in two} == {"tree", "wing"}
    assert all(zs.dead_end_share(m) >= 0.35 for _, m, _ in two)  # every one is switched
    # five cases; a and b are switched. The default meets c, d and e only; setting X meets a
    # and b (5 in all), Y a only (4). X wins on the count although Y's margins are larger
    cases_, switched = ["a", "b", "c", "d", "e"], {"a", "b"}
    met = {"default": {"c", "d", "e"}, "X": {"a", "b"}, "Y": {"a", "c", "d"}}
    margins = {"X": {"a": 0.1, "b": 0.2}, "Y": {"a": 3.0, "b": -1.0}}
    assert zs.choose_switched_setting(cases_, switched, met, "default", margins) == ("X", 5, 3)
    # Y's c and d do not count: they are not switched, so they keep the default either way
    met["Y"] = {"a", "b", "c", "d"}
    margins["Y"] = {"a": 0.5, "b": 0.3}
    assert zs.choose_switched_setting(cases_, switched, met, "default", margins) == ("Y", 5, 3)
    # equal counts and equal smallest margins: the earlier setting
    margins["Y"] = {"a": 0.1, "b": 0.9}
    assert zs.choose_switched_setting(cases_, switched, met, "default", margins) == ("X", 5, 3)


def test_meets_needs_both_the_agi_budget_and_more_entropy():
    zs = _module()
    base = {0: (10.0, 5.0), 1: (10.0, 5.0)}
    assert zs.meets({0: (10.3, 5.1), 1: (10.3, 5.1)}, base)
    assert not zs.meets({0: (10.4, 6.0), 1: (10.4, 6.0)}, base)  # 1.04 x the AGI
    assert not zs.meets({0: (9.0, 5.0), 1: (9.0, 5.0)}, base)  # equal H_G is not above


def _script(*args, **kw):
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], capture_output=True,
                          text=True, timeout=300, **kw)


def _run_file(path, policy, cases, seeds, agi, entropy):
    """A run file by hand: every case of `cases` at every seed of `seeds`, all with these
    metrics."""
    path.write_text("".join(json.dumps({"case": c, "policy": policy, "seed": s, "steps": 10,
                                        "agi": agi, "entropy": entropy}) + "\n"
                            for c in cases for s in seeds))
    return path


README = Path(__file__).resolve().parents[2] / "README.md"
# a short run on the validation set, so that a shard the old code took runs in a second
QUICK = ["--policy", "greedy", "--set", "validation", "--runs", "1", "--steps", "10"]


@pytest.mark.parametrize("args", [
    ["table", "{missing}", "{missing}"],
    ["table", README, README],  # not a run file
    ["run", "--policy", "nosuch", "--out", "{out}"],
    ["run", "--set", "nosuch", "--policy", "greedy", "--out", "{out}"],
    ["run", *QUICK, "--shard", "3/2", "--out", "{out}"],  # would overlap shard 1/2
    ["run", *QUICK, "--shard", "5/2", "--out", "{out}"],
    ["run", *QUICK, "--shard", "0/0", "--out", "{out}"],
    ["run", *QUICK, "--shard", "x", "--out", "{out}"],
    ["run", *QUICK, "--shard", "1", "--out", "{out}"],
    ["run", *QUICK, "--shard", "7/8", "--out", "{out}"],  # the set has 5 cases: none for it
    ["run", *QUICK, "--cases", "office-50/4,nosuch/2", "--out", "{out}"],
    ["calibrate", "--model", "universal", "--temperatures", "a", "--baseline", "{baseline}",
     "--out-dir", "{out_dir}"],
    ["calibrate", "--model", "universal", "--targets", "both", "--baseline", "{baseline}",
     "--out-dir", "{out_dir}"],
    ["calibrate", "--model", "universal", "--baseline", "{missing}", "--out-dir", "{out_dir}"],
    ["dense-rule", "--baseline", "{baseline}", "--runs-at", "0.5"],
    ["dead-end-rule", "--baseline", "{baseline}", "--default", "{baseline}", "--settings",
     "{missing}"],
    ["dead-end-rule", "--baseline", "{baseline}", "--default", "{baseline}", "--settings",
     "{baseline}"],  # no runs of the set's cases
    ["dead-end-rule", "--baseline", "{baseline}", "--default", "{baseline}", "--settings",
     "{baseline}", "--set", "validation", "--min-share", "0.9"],  # nothing switched
])
def test_bad_input_is_refused_in_one_line_and_writes_nothing(tmp_path, args):
    from policy_support import assert_refused

    places = {"missing": tmp_path / "missing.jsonl", "out": tmp_path / "out.jsonl",
              "out_dir": tmp_path / "val", "baseline": _run_file(
                  tmp_path / "greedy.jsonl", "greedy", ["office-50/4"], [60000], 10.0, 1.0)}
    proc = _script(*(str(a).format(**places) for a in args))
    assert_refused(proc)
    assert [p.name for p in tmp_path.iterdir()] == ["greedy.jsonl"]  # nothing written


def test_the_dead_end_rule_reads_run_files_and_adopts_a_setting_that_meets_more(tmp_path):
    labels = [label for label, _, _ in _module().cases("validation-two", DATA)]
    seeds = [60000, 60001]
    greedy = _run_file(tmp_path / "greedy.jsonl", "greedy", labels, seeds, 10.0, 5.0)
    default = _run_file(tmp_path / "default.jsonl", "gat_mat:model=universal", labels, seeds,
                        10.5, 6.0)  # 1.05 x greedy's AGI: misses everywhere
    hot = _run_file(tmp_path / "hot.jsonl", "gat_mat:model=universal,temperature=8", labels,
                    seeds, 10.2, 5.5)  # meets everywhere
    proc = _script("dead-end-rule", "--baseline", greedy, "--default", default, "--settings",
                   hot, "--set", "validation-two")
    assert proc.returncode == 0, proc.stderr
    last = proc.stdout.strip().splitlines()[-1]
    assert last.startswith("12 of 12 cases switched") and "0 of 12 meet" in last
    assert "temperature=8 on the switched cases: 12 of 12; adopted" in last
    # a setting that meets no more than the default is not adopted
    cold = _run_file(tmp_path / "cold.jsonl", "gat_mat:model=universal,temperature=0.1",
                     labels, seeds, 10.2, 4.0)
    proc = _script("dead-end-rule", "--baseline", greedy, "--default", default, "--settings",
                   cold, "--set", "validation-two")
    assert proc.returncode == 0 and proc.stdout.strip().endswith("not adopted (fewer than 2 more)")


def test_a_run_stopped_midway_adds_nothing_to_its_file(tmp_path):
    """A run's lines go into --out once all its cases are done: Ctrl-C after the first case
    leaves the file as it was (no part of a run to be taken for a whole one later) and ends in
    one line with status 130."""
    import signal

    from policy_support import sigint_as_at_a_terminal

    out = tmp_path / "runs.jsonl"
    out.write_text('{"case": "earlier"}\n')
    proc = subprocess.Popen([sys.executable, str(SCRIPT), "run", "--policy", "greedy", "--set",
                             "validation", "--runs", "1", "--steps", "20000", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=sigint_as_at_a_terminal)
    try:
        first = proc.stdout.readline()  # the first case is done
        proc.send_signal(signal.SIGINT)
        rest, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert first.startswith("office-50/4: AGI")
    assert proc.returncode == 130 and err.strip() == "zero_shot.py: interrupted", err
    assert out.read_text() == '{"case": "earlier"}\n'
    # a run that completes adds its lines after what was there
    done = _script("run", "--policy", "greedy", "--set", "validation", "--shard", "4/5",
                   "--runs", "2", "--steps", "50", "--out", out)
    assert done.returncode == 0, done.stderr
    lines = out.read_text().splitlines()
    assert lines[0] == '{"case": "earlier"}'
    assert [(json.loads(x)["case"], json.loads(x)["seed"]) for x in lines[1:]] == \
        [("geometric-50/4", 50000), ("geometric-50/4", 50001)]


def test_calibrate_refuses_a_kept_run_file_that_lacks_cases_of_its_set(tmp_path):
    """`calibrate` takes a run file already in --out-dir as that setting's runs; one with two
    of the five validation cases (a run cut short) is refused, not scored over the two."""
    from policy_support import assert_refused

    labels = [label for label, _, _ in _module().cases("validation", DATA)]
    seeds = [60000, 60001]
    baseline = _run_file(tmp_path / "greedy.jsonl", "greedy", labels, seeds, 10.0, 1.0)
    out_dir = tmp_path / "val"
    out_dir.mkdir()
    kept = _run_file(out_dir / "exclusive_T0.2.jsonl", "gat_mat", labels[:2], seeds, 11.0, 2.0)
    args = ["calibrate", "--model", "universal", "--targets", "exclusive", "--temperatures",
            "0.2", "--runs", "2", "--steps", "10", "--baseline", baseline, "--out-dir", out_dir]
    proc = _script(*args)
    assert_refused(proc)
    assert str(kept) in proc.stderr and labels[2] in proc.stderr and "worst-case" not in proc.stdout
    # other seeds than the calibration's (another --runs) are not its runs either
    _run_file(kept, "gat_mat", labels, [60000, 60001, 60002], 11.0, 2.0)
    assert_refused(_script(*args))
    # the whole set at its seeds is taken as it is, without running anything: AGI 11 against
    # greedy's 10 on every case, ratio 1.1
    _run_file(kept, "gat_mat", labels, seeds, 11.0, 2.0)
    proc = _script(*args)
    assert proc.returncode == 0, proc.stderr
    assert "targets exclusive, T = 0.2: worst-case AGI ratio to the baseline 1.100" in proc.stdout
    # a baseline without the set's cases is refused before any run
    _run_file(baseline, "greedy", labels[1:], seeds, 10.0, 1.0)
    proc = _script(*args)
    assert_refused(proc)
    assert "--baseline" in proc.stderr and labels[0] in proc.stderr
