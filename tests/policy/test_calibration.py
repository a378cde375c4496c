"""`patrol calibrate`: a model's temperature chosen for one map and team by simulation against
a baseline, written into a model file that then runs at it."""

import subprocess
import sys
from pathlib import Path

import pytest

from patrol_sim.evaluation import resolve_policies, run_one
from patrol_sim.maps import load_map
from patrol_sim.policy import make_policy

from patrol_policy.calibration import Candidate, calibrate, calibration_markdown, choose
from patrol_policy.checkpoint import read_checkpoint
from patrol_policy.plugin import bundled_model_named

PATROL = str(Path(sys.executable).parent / "patrol")


def cand(t, agi, h, ok, rule="exclusive"):
    return Candidate(t, rule, agi, h, ok)


def test_the_most_entropy_within_the_budget_wins_and_ties_keep_the_sweep_order():
    a, b, c = cand(0.1, 10.0, 5.0, True), cand(1, 10.5, 7.0, True), cand(4, 12.0, 9.0, False)
    assert choose([a, b, c]) is b  # c has more H_G but spends more AGI than the budget
    d = cand(2, 10.9, 7.0, True)
    assert choose([a, b, d]) is b  # equal H_G: the one earlier in the sweep
    assert choose([a, d, b]) is d


def test_with_none_within_the_budget_the_lowest_agi_wins_ties_the_lower_temperature():
    a, b, c = cand(0.5, 11.0, 9.0, False), cand(0.1, 11.0, 5.0, False), cand(1, 12.0, 9.5, False)
    assert choose([a, b, c]) is b
    with pytest.raises(ValueError):
        choose([])


def test_calibrate_measures_what_eval_measures_and_applies_the_rule():
    strip = load_map("strip")
    # strip_n2: the universal weights without the universal model's idleness prior, so that a
    # high temperature means a near-uniform walk
    c = calibrate(strip, 2, "strip_n2", temperatures=(0.1, 8.0), runs=2, steps=400, seed=7)
    greedy = resolve_policies(["greedy"])[0]
    base = [run_one(strip, 2, greedy, 7 + k, 400).metrics.agi for k in range(2)]
    assert c.baseline_agi == pytest.approx(sum(base) / 2)
    for k in c.candidates:  # each candidate is gat_mat at that temperature, on the same seeds
        spec = resolve_policies([f"gat_mat:model=strip_n2,temperature={k.temperature:g},"
                                 f"targets={k.targets}"])[0]
        runs = [run_one(strip, 2, spec, 7 + s, 400).metrics for s in range(2)]
        assert k.agi == pytest.approx(sum(r.agi for r in runs) / 2)
        assert k.entropy == pytest.approx(sum(r.entropy for r in runs) / 2)
        assert k.within_budget == (k.agi <= c.baseline_agi)
        assert k.targets == "exclusive"  # the model's own rule when none is given
    assert c.candidates[1].agi > c.candidates[0].agi  # T = 8 is far less efficient
    assert c.chosen is choose(c.candidates)
    text = calibration_markdown(c)
    assert "chosen: temperature" in text and text.count("**yes**") == 1


def test_calibrate_in_worker_processes_gives_the_serial_result():
    strip = load_map("strip")
    kwargs = dict(temperatures=(0.1, 1.0, 8.0), runs=2, steps=300, seed=11)
    serial = calibrate(strip, 2, "universal", **kwargs)
    seen = []
    parallel = calibrate(strip, 2, "universal", jobs=2, progress=lambda label, run: seen.append(label), **kwargs)
    assert parallel == serial
    assert len(seen) == 2 * (1 + 3)  # every run of the baseline and of each candidate
    with pytest.raises(ValueError, match="jobs"):
        calibrate(strip, 2, "universal", jobs=0, **kwargs)


def test_a_wide_budget_admits_every_candidate_and_a_tight_one_none():
    strip = load_map("strip")
    wide = calibrate(strip, 2, "universal", temperatures=(0.1, 8.0), runs=1, steps=300,
                     budget=100.0)
    assert all(k.within_budget for k in wide.candidates)
    assert wide.chosen.entropy == max(k.entropy for k in wide.candidates)
    tight = calibrate(strip, 2, "universal", temperatures=(0.1, 8.0), runs=1, steps=300,
                      budget=0.01)
    assert not any(k.within_budget for k in tight.candidates)
    assert tight.chosen.agi == min(k.agi for k in tight.candidates)


def test_the_command_writes_a_model_that_runs_at_the_chosen_temperature(tmp_path):
    out = tmp_path / "strip_calibrated.pt"
    proc = subprocess.run([PATROL, "calibrate", "--map", "strip", "--robots", "2", "--model",
                           "universal", "--temperature", "0.2,4", "--targets",
                           "shared,exclusive", "--runs", "1", "--steps", "300", "--out",
                           str(out), "--no-progress"], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    meta = read_checkpoint(out)["meta"]
    record = meta["calibration"]
    assert (record["map"], record["robots"], record["model"]) == ("strip", 2, "universal")
    # the candidates ran at the universal model's idleness prior, which the file keeps
    universal_meta = read_checkpoint(bundled_model_named("universal"))["meta"]
    assert record["idleness_weight"] == meta["idleness_weight"] == universal_meta["idleness_weight"]
    assert f"idleness weight {universal_meta['idleness_weight']:g}" in proc.stdout
    assert [(k["targets"], k["temperature"]) for k in record["candidates"]] == [
        ("shared", 0.2), ("shared", 4.0), ("exclusive", 0.2), ("exclusive", 4.0)]
    chosen = record["chosen"]
    assert (meta["temperature"], meta["targets"]) == (chosen["temperature"], chosen["targets"])
    assert "patrol calibrate --map strip" in record["command"]
    assert f"temperature {chosen['temperature']:g}" in proc.stdout
    strip = load_map("strip")
    policy = make_policy("gat_mat", strip, 0, 2, 0, {"model": str(out)})
    assert policy.temperature == chosen["temperature"] and policy.note == ""
    assert policy.exclusive == (chosen["targets"] == "exclusive")
    # the same weights as the model it calibrated
    source = read_checkpoint(out)["weights"]
    universal = make_policy("gat_mat", strip, 0, 2, 0, {"model": "universal"})
    for name, tensor in read_checkpoint(universal.model_path)["weights"].items():
        assert (source[name] == tensor).all()
    other = make_policy("gat_mat", load_map("grid"), 0, 3, 0, {"model": str(out)})
    assert "calibrated for map 'strip' with 2 robots" in other.note
    assert "'grid' with 3" in other.note
    again = subprocess.run([PATROL, "calibrate", "--map", "strip", "--robots", "2", "--model",
                            str(out), "--out", str(out)], capture_output=True, text=True,
                           timeout=120)
    assert again.returncode == 2 and "is the model being calibrated" in again.stderr
    assert read_checkpoint(out)["meta"] == meta  # left as it was


def test_a_swept_idleness_weight_runs_as_asked_and_the_file_keeps_the_chosen_one(tmp_path):
    """`--idleness-weights`: every (κ, temperature) is gat_mat at that κ on the same seeds, and
    the written model runs at the chosen κ; κ = 0 at T = 8 (near-uniform) and a huge κ
    (greedy-like) are far apart in AGI, so a tight budget must pick the greedy-like one."""
    strip = load_map("strip")
    c = calibrate(strip, 2, "universal", temperatures=(8.0,), runs=2, steps=400, seed=7,
                  idleness_weights=(0.0, 1000.0), budget=1.02)
    assert [k.idleness_weight for k in c.candidates] == [0.0, 1000.0]
    for k in c.candidates:
        spec = resolve_policies([f"gat_mat:model=universal,temperature=8,"
                                 f"idleness_weight={k.idleness_weight:g}"])[0]
        runs = [run_one(strip, 2, spec, 7 + s, 400).metrics for s in range(2)]
        assert k.agi == pytest.approx(sum(r.agi for r in runs) / 2)
    uniform, greedy_like = c.candidates
    assert greedy_like.agi < 0.8 * uniform.agi and greedy_like.within_budget
    assert c.chosen is greedy_like
    assert "| idleness weight |" in calibration_markdown(c)
    out = tmp_path / "k.pt"
    proc = subprocess.run([PATROL, "calibrate", "--map", "strip", "--robots", "2", "--model",
                           "universal", "--temperature", "8", "--idleness-weights", "0,1000",
                           "--budget", "1.02", "--runs", "2", "--steps", "400", "--seed", "7",
                           "--out", str(out), "--no-progress"], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    meta = read_checkpoint(out)["meta"]
    assert meta["idleness_weight"] == meta["calibration"]["idleness_weight"] == 1000.0
    assert "idleness weight 1000" in proc.stdout
    assert make_policy("gat_mat", strip, 0, 2, 0, {"model": str(out)}).idleness_weight == 1000.0
    with pytest.raises(ValueError, match="idleness weights"):
        calibrate(strip, 2, "universal", idleness_weights=(-1.0,), runs=1, steps=100)


@pytest.mark.parametrize("args, message", [
    (["--out", "x.yaml"], "--out must name a .pt or .npz file"),
    (["--out", "x.pt", "--budget", "0"], "--budget"),
    (["--out", "x.pt", "--targets", "both"], "target rules"),
    # an empty or repeated rule, which used to be dropped without a word
    (["--out", "x.pt", "--targets", "shared,,exclusive"], "item 2 of 'shared,,exclusive' is empty"),
    (["--out", "x.pt", "--targets", "shared,shared"], "target rule shared given twice"),
    (["--out", "x.pt", "--temperature", "0,1"], "temperatures must be positive"),
    (["--out", "x.pt", "--temperature", "1,,2"], "item 2 of '1,,2' is empty"),
    (["--out", "x.pt", "--temperature", "1,2,1"], "temperature 1 given twice"),
    (["--out", "x.pt", "--idleness-weights", "16,-1"], "idleness weights must be numbers >= 0"),
    (["--out", "x.pt", "--idleness-weights", "16,16"], "idleness weight 16 given twice"),
    # checked before the model is loaded and its note printed
    (["--out", "x.pt", "--baseline", "nosuch"], "unknown policy 'nosuch'"),
    (["--out", "x.pt", "--seed", "-1"], "--seed: must be at least 0"),
    (["--out", "x.pt", "--model", "no_such_model"], "no bundled model named 'no_such_model'"),
    (["--out", "x.pt", "--jobs", "0"], "--jobs"),
    # before the runs (at the defaults, minutes of them), not after
    (["--out", "taken.pt"], "cannot write taken.pt: it is a directory"),
])
def test_bad_arguments_exit_2_with_one_line(tmp_path, args, message):
    (tmp_path / "taken.pt").mkdir()
    proc = subprocess.run([PATROL, "calibrate", "--map", "strip", "--robots", "2", *args],
                          capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert proc.returncode == 2
    assert message in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr  # the error alone
    assert not (tmp_path / "x.pt").exists() and not (tmp_path / "x.yaml").exists()


def test_a_calibrated_file_runs_at_its_chosen_temperature_not_a_dense_team_one(tmp_path):
    """The source model carries a dense-team temperature that applies to grid with 3 robots
    (R = 78 < 80); the calibrated file runs at the temperature chosen for that team."""
    from policy_support import model_file

    source = model_file(tmp_path, "dense.pt", temperature=0.5, temperature_below=[[80, 4]])
    grid = load_map("grid")
    assert make_policy("gat_mat", grid, 0, 3, 0, {"model": source}).temperature == 4.0
    out = tmp_path / "grid_calibrated.pt"
    proc = subprocess.run([PATROL, "calibrate", "--map", "grid", "--robots", "3", "--model",
                           source, "--temperature", "0.2", "--runs", "1", "--steps", "200",
                           "--out", str(out), "--no-progress"], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    meta = read_checkpoint(out)["meta"]
    assert meta["temperature"] == 0.2 and "temperature_below" not in meta
    policy = make_policy("gat_mat", grid, 0, 3, 0, {"model": str(out)})
    assert policy.temperature == 0.2 and policy.note == ""
