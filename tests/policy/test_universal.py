"""The bundled universal model (issue 24 item 4): loaded by name, chosen by `gat_mat` with no
model given when no per-map model matches the map and team, and said so; and it patrols maps
it never saw far better than chance."""

import statistics
import subprocess
import sys
from pathlib import Path

import pytest

from patrol_sim.evaluation import resolve_policies, run_one
from patrol_sim.generator import generate_map
from patrol_sim.maps import load_map, map_from_dict
from patrol_sim.policy import PolicyError, make_policy

from patrol_policy import plugin
from patrol_policy.checkpoint import read_checkpoint

PATROL = str(Path(sys.executable).parent / "patrol")
DATA = Path(__file__).resolve().parents[1] / "data" / "patrolling_sim_maps"


def test_universal_is_bundled_and_records_its_training():
    path = plugin.bundled_model_named("universal")
    meta = read_checkpoint(path)["meta"]
    # trained over generated families and team sizes, not one map; its calibrated temperature
    assert meta["distribution"].startswith("office,grid,ring,tree,geometric")
    assert "N = 2..8" in meta["distribution"]
    assert "patrol train --families" in meta["command"]
    assert 0 < float(meta["temperature"]) <= 1 and meta["wall_s"] > 0
    assert meta["targets"] == "exclusive"  # calibrated on the validation maps, like temperature
    assert float(meta["idleness_weight"]) > 0  # and so was its idleness prior


def test_it_runs_with_its_stored_temperature_and_idleness_prior_unless_told_otherwise():
    meta = read_checkpoint(plugin.bundled_model_named("universal"))["meta"]
    cumberland = load_map(DATA / "cumberland.graph")
    default, explicit, plain = resolve_policies([
        "gat_mat:model=universal",
        f"gat_mat:model=universal,temperature={meta['temperature']},"
        f"idleness_weight={meta['idleness_weight']},targets=exclusive",
        "gat_mat:model=universal,idleness_weight=0"])
    policy = default.build(cumberland, 2, 0)[0]
    assert (policy.temperature, policy.idleness_weight) == (meta["temperature"],
                                                            meta["idleness_weight"])
    runs = [run_one(cumberland, 2, spec, 3, 300) for spec in (default, explicit, plain)]
    assert runs[0].intervals == runs[1].intervals
    assert runs[0].intervals != runs[2].intervals  # the prior changes decisions


def test_its_default_target_rule_is_exclusive_and_shared_can_be_asked_for():
    crowded = load_map(DATA / "1r5.graph")  # 12 patrol nodes, 4 robots: targets collide
    default, exclusive, shared = resolve_policies([
        "gat_mat:model=universal", "gat_mat:model=universal,targets=exclusive",
        "gat_mat:model=universal,targets=shared"])
    runs = [run_one(crowded, 4, spec, 3, 300) for spec in (default, exclusive, shared)]
    assert runs[0].intervals == runs[1].intervals
    assert runs[0].intervals != runs[2].intervals


def test_no_model_given_takes_the_per_map_model_when_one_matches_else_universal():
    grid, cumberland = load_map("grid"), load_map(DATA / "cumberland.graph")
    path, note = plugin.resolve_model("", grid, 3)
    assert path.name == "grid_n3.pt" and "per-map model grid_n3" in note
    path, note = plugin.resolve_model("", grid, 4)  # the map has a model, not for this team
    assert path.name == "universal.pt" and "universal" in note and "4 robots" in note
    path, note = plugin.resolve_model("", cumberland, 4)
    assert path.name == "universal.pt" and "'cumberland'" in note and "\n" not in note
    assert plugin.resolve_model("universal", grid, 3) == (plugin.MODELS_DIR / "universal.pt", "")
    assert plugin.resolve_model("grid_n3", cumberland, 4)[1] == ""  # given: no note


def test_a_per_map_model_is_chosen_for_the_bundled_graph_not_for_its_name(tmp_path):
    """strip's graph saved as grid.yaml, or named grid, is not the map grid_n3 was trained on:
    universal, and the note says why (the name alone used to pick grid_n3). The bundled grid
    read from a copy of its file is the same graph: its per-map model."""
    strip_text = Path(load_map("strip").source).read_text()
    (tmp_path / "grid.yaml").write_text(strip_text.replace("name: strip\n", ""))  # named by file
    (tmp_path / "named.yaml").write_text(strip_text.replace("name: strip", "name: grid"))
    for path in (tmp_path / "grid.yaml", tmp_path / "named.yaml"):
        m = load_map(path)
        assert m.name == "grid"
        policy = make_policy("gat_mat", m, 0, 3, 0)
        assert policy.model_path.name == "universal.pt", path
        assert ("map 'grid' is not the bundled map 'grid' (another graph); using the universal "
                "model (model=universal)") in policy.note, policy.note
    (tmp_path / "copy").mkdir()
    copy = tmp_path / "copy" / "grid.yaml"
    copy.write_text(Path(load_map("grid").source).read_text())
    policy = make_policy("gat_mat", load_map(copy), 0, 3, 0)
    assert policy.model_path.name == "grid_n3.pt" and "per-map model grid_n3" in policy.note


def test_strips_per_map_model_is_the_universal_weights_at_its_own_operating_point():
    """strip_n2 is the universal network as PPO trained it (universal_rl), tensor by tensor,
    with the strip temperature and rule chosen on held-out seeds (docs/universal.md); the model
    trained on strip alone stays bundled under its own name."""
    import torch

    strip = read_checkpoint(plugin.resolve_model("", load_map("strip"), 2)[0])
    universal = read_checkpoint(plugin.bundled_model_named("universal_rl"))
    assert strip["net"] == universal["net"]
    assert strip["weights"].keys() == universal["weights"].keys()
    assert all(torch.equal(w, universal["weights"][k]) for k, w in strip["weights"].items())
    meta = strip["meta"]
    assert (meta["temperature"], meta["targets"]) == (0.3, "exclusive")
    record = meta["calibration"]
    assert (record["map"], record["robots"], record["runs"], record["steps"], record["seed"]) == (
        "strip", 2, 20, 5000, 1000)
    trained = read_checkpoint(plugin.bundled_model_named("strip_n2_trained"))
    assert trained["meta"]["map"] == "strip" and trained["meta"]["robots"] == 2
    assert trained["meta"]["command"].startswith("patrol train --map strip --robots 2")
    strip_map = load_map("strip")
    chosen = make_policy("gat_mat", strip_map, 0, 2, 0)
    assert chosen.temperature == 0.3 and chosen.exclusive and "per-map model strip_n2" in chosen.note
    assert chosen.idleness_weight == 0  # chosen before the universal model had its prior
    # the same decisions as the universal model asked for at that temperature and rule
    named = resolve_policies(["gat_mat:model=universal_rl,temperature=0.3,targets=exclusive,"
                              "idleness_weight=0"])[0]
    default = resolve_policies(["gat_mat"])[0]
    a, b = run_one(strip_map, 2, default, 4, 400), run_one(strip_map, 2, named, 4, 400)
    assert a.intervals == b.intervals and a.metrics == b.metrics


def test_the_bundled_universal_model_is_the_ppo_network_distilled_and_decodes_as_it_did():
    """`universal` is universal_rl's network distilled toward calibrated teachers
    (docs/universal.md): its file names the weights it started from, which are universal_rl's,
    keeps universal_rl's decoding defaults, and its weights differ from them."""
    import numpy as np

    from patrol_policy.inference_model import weights_digest

    distilled = read_checkpoint(plugin.bundled_model_named("universal"))
    rl = read_checkpoint(plugin.bundled_model_named("universal_rl"))
    digest = weights_digest({k: v.numpy() for k, v in rl["weights"].items()})
    assert distilled["meta"]["distilled"]["from_weights_sha256"] == digest
    assert distilled["net"] == rl["net"]
    for key in ("temperature", "idleness_weight", "targets"):
        assert distilled["meta"][key] == rl["meta"][key], key
    assert any(not np.array_equal(w.numpy(), rl["weights"][k].numpy())
               for k, w in distilled["weights"].items())
    assert "train" in rl and "train" not in distilled  # only universal_rl's training resumes
    # its recorded command names no machine's absolute paths
    argv = distilled["meta"]["distilled"]["argv"]
    assert not any(part.startswith("/") for a in argv for part in a.split(":"))


def test_the_policy_says_which_model_it_chose_and_runs_like_the_named_one():
    cumberland = load_map(DATA / "cumberland.graph")
    policy = make_policy("gat_mat", cumberland, 0, 4, 0)
    assert policy.model_path.name == "universal.pt" and "universal" in policy.note
    assert make_policy("gat_mat", cumberland, 0, 4, 0, {"model": "universal"}).note == ""
    default, named = resolve_policies(["gat_mat", "gat_mat:model=universal"])
    a = run_one(cumberland, 4, default, 5, 300)
    b = run_one(cumberland, 4, named, 5, 300)
    assert a.metrics == b.metrics and a.intervals == b.intervals


def test_without_a_universal_model_the_error_names_both_missing(tmp_path, monkeypatch):
    monkeypatch.setattr(plugin, "MODELS_DIR", tmp_path)
    with pytest.raises(PolicyError) as info:
        plugin.resolve_model("", load_map(DATA / "cumberland.graph"), 4)
    text = str(info.value)
    assert "no bundled model for map 'cumberland' with 4 robots" in text
    assert "no universal model" in text and "\n" not in text


@pytest.mark.parametrize("case", ["cumberland/4", "1r5/2", "tree-120/8"])
def test_universal_patrols_unseen_maps_far_better_than_random(case):
    name, robots = case.split("/")
    robots = int(robots)
    if name == "tree-120":  # larger than any training map (10-80 nodes), a new seed
        m = map_from_dict(generate_map("tree", 120, 4242))
    else:
        m = load_map(DATA / f"{name}.graph")
    universal, rand = resolve_policies(["gat_mat:model=universal", "random"])
    seeds = range(3)
    agi_universal = statistics.fmean(run_one(m, robots, universal, s, 1500).metrics.agi
                                     for s in seeds)
    agi_random = statistics.fmean(run_one(m, robots, rand, s, 1500).metrics.agi for s in seeds)
    assert agi_universal < 0.7 * agi_random, (agi_universal, agi_random)


def test_patrol_eval_reports_the_choice(tmp_path):
    proc = subprocess.run([PATROL, "eval", "--map", str(DATA / "cumberland.graph"), "--robots",
                           "4", "--policy", "gat_mat", "--runs", "1", "--steps", "100",
                           "--no-progress"], capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "no per-map model for map 'cumberland' with 4 robots; using the universal model" \
        in proc.stderr
    proc = subprocess.run([PATROL, "eval", "--map", "grid", "--robots", "3", "--policy",
                           "gat_mat", "--runs", "1", "--steps", "100", "--no-progress"],
                          capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 0 and "its per-map model grid_n3" in proc.stderr


def test_patrol_eval_records_the_model_each_gat_mat_policy_chose(tmp_path):
    """summary.json's inputs name what gat_mat resolved with no model given (the model file,
    its temperature, target rule, idleness weight and the note), per policy; runs.jsonl keeps
    the parameters as given (they used to be the only record: model "", temperature 0)."""
    import json

    out = tmp_path / "res"
    proc = subprocess.run([PATROL, "eval", "--map", "strip", "--robots", "2", "--policy",
                           "gat_mat", "--policy", "gat_mat:model=universal,temperature=0.5",
                           "--policy", "greedy", "--runs", "1", "--steps", "60", "--out",
                           str(out), "--no-progress"], capture_output=True, text=True,
                          cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    inputs = json.loads((out / "summary.json").read_text())["inputs"]
    chosen = inputs["policy_setups"]
    strip_model = plugin.MODELS_DIR / "strip_n2.pt"
    meta = read_checkpoint(strip_model)["meta"]
    assert chosen["gat_mat"] == {
        "model": str(strip_model), "temperature": meta["temperature"],
        "targets": meta["targets"], "idleness_weight": 0.0,
        "note": "gat_mat: map 'strip' with 2 robots: its per-map model strip_n2"}
    universal = read_checkpoint(plugin.MODELS_DIR / "universal.pt")["meta"]
    assert chosen["gat_mat:model=universal,temperature=0.5"] == {
        "model": str(plugin.MODELS_DIR / "universal.pt"), "temperature": 0.5,
        "targets": universal["targets"], "idleness_weight": universal["idleness_weight"]}
    assert "greedy" not in chosen  # its parameters say it all
    runs = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    assert runs[0]["params"]["model"] == "" and "policy_setups" not in runs[0]
