"""Model files: round trip, one-line errors, plugin loading and determinism."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

PATROL = str(Path(sys.executable).parent / "patrol")  # the console script
import torch

from patrol_sim.evaluation import resolve_policies, run_one
from patrol_sim.policy import PolicyError

from patrol_policy.checkpoint import CheckpointError, load_model, save_checkpoint
from patrol_policy.features import decision_inputs, map_context
from patrol_policy.network import GraphTensors, InputTensors
from patrol_policy.plugin import bundled_model_path

from policy_support import make_net, random_decisions


@pytest.mark.parametrize("global_blocks", [0, 1])
def test_round_trip_gives_the_same_network(tmp_path, grid, global_blocks):
    net = make_net("paper", seed=4, gat_blocks=2, global_blocks=global_blocks)
    with torch.no_grad():
        for p in net.parameters():
            p.add_(torch.randn_like(p) * 0.1)
    path = tmp_path / "model.pt"
    save_checkpoint(path, net, {"map": "grid", "robots": 3})
    loaded, meta = load_model(path)
    assert meta == {"map": "grid", "robots": 3}
    assert loaded.cfg == net.cfg
    ctx = map_context(grid, 3)
    inp = InputTensors.from_numpy(decision_inputs(ctx, "paper", 3, random_decisions(grid, 3, 20, 5)))
    graph = GraphTensors.from_context(ctx)
    with torch.no_grad():
        a = net(inp, graph)
        b = loaded(inp, graph)
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])
    assert not list(tmp_path.glob(".*tmp"))  # no temporary file left behind


def test_bad_files_give_one_line_errors(tmp_path):
    cases = {}
    cases["missing"] = tmp_path / "nope.pt"
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"\x00not a checkpoint at all" * 10)
    cases["junk"] = junk
    other = tmp_path / "other.pt"
    torch.save({"hello": 1}, other)
    cases["other"] = other
    truncated = tmp_path / "truncated.pt"
    save_checkpoint(truncated, make_net(), {})
    truncated.write_bytes(truncated.read_bytes()[:500])
    cases["truncated"] = truncated
    wrong_shape = tmp_path / "wrong.pt"
    save_checkpoint(wrong_shape, make_net(d_model=16), {})
    data = torch.load(wrong_shape, weights_only=True)
    data["net"]["d_model"] = 32
    torch.save(data, wrong_shape)
    cases["wrong_shape"] = wrong_shape
    version = tmp_path / "version.pt"
    save_checkpoint(version, make_net(), {})
    data = torch.load(version, weights_only=True)
    data["version"] = 99
    torch.save(data, version)
    cases["version"] = version
    for name, path in cases.items():
        with pytest.raises(CheckpointError) as err:
            load_model(path)
        msg = str(err.value)
        assert "\n" not in msg and str(path) in msg, (name, msg)


def test_eval_with_a_bad_model_exits_2_with_one_line(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_text("garbage")
    proc = subprocess.run([PATROL, "eval", "--map", "grid",
                           "--robots", "3", "--runs", "1", "--steps", "50",
                           "--policy", f"gat_mat:model={bad}"], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "bad.pt" in proc.stderr
    assert "is not a readable checkpoint (not a file that torch.save wrote)" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_a_model_whose_weights_are_not_finite_is_refused_wherever_it_is_read(tmp_path):
    """What a diverged training leaves: NaN weights. gat_mat would act on NaN logits (robots
    that never move, exit 0); eval, export and --init refuse the file in one line instead."""
    from patrol_policy.inference_model import InferenceModelError, read_inference_model, save_inference_model

    net = make_net(seed=1)
    with torch.no_grad():
        next(net.parameters()).fill_(float("nan"))
    bad = tmp_path / "nan.pt"
    save_checkpoint(bad, net, {"map": "grid", "robots": 3})
    with pytest.raises(CheckpointError, match="has weights that are not finite"):
        load_model(bad)
    for args in (["eval", "--map", "grid", "--robots", "3", "--runs", "1", "--steps", "50",
                  "--policy", f"gat_mat:model={bad}"],
                 ["export", "--model", str(bad), "--out", str(tmp_path / "nan.npz")],
                 ["train", "--init", str(bad), "--map", "grid", "--robots", "3", "--episodes", "2",
                  "--envs", "2", "--steps", "20", "--out", str(tmp_path / "tuned.pt")]):
        proc = subprocess.run([PATROL, *args], capture_output=True, text=True)
        assert proc.returncode == 2, (args[0], proc.stderr)
        assert proc.stderr.strip().count("\n") == 0 and "weights that are not finite" in proc.stderr
    assert not (tmp_path / "nan.npz").exists() and not (tmp_path / "tuned.pt").exists()
    weights = {k: v.detach().numpy() for k, v in net.state_dict().items()}
    save_inference_model(tmp_path / "nan_direct.npz", net.cfg, weights, {})
    with pytest.raises(InferenceModelError, match="has weights that are not finite"):
        read_inference_model(tmp_path / "nan_direct.npz")


def test_a_per_map_model_on_another_map_says_what_it_was_trained_for(grid, irregular):
    spec = resolve_policies(["gat_mat:model=grid_n3"])[0]
    assert spec.build(grid, 3, 0)[0].note == ""
    assert "trained on map 'grid' with 3 robots, not 'irregular' with 4" in spec.build(
        irregular, 4, 0)[0].note
    assert spec.build(grid, 4, 0)[0].note.endswith(
        "not 'grid' with 4 (it runs on any map; model=universal was trained for maps it never saw)")
    universal = resolve_policies(["gat_mat:model=universal"])[0]
    assert universal.build(irregular, 4, 0)[0].note == ""  # trained over map distributions


def test_a_team_without_its_per_map_model_gets_the_universal_one(grid):
    spec = resolve_policies(["gat_mat"])[0]
    team = spec.build(grid, 5, 0)
    assert {p.model_path.name for p in team} == {"universal.pt"}
    assert "no per-map model for map 'grid' with 5 robots" in team[0].note


@pytest.mark.parametrize("mapname,robots", [("strip", 2), ("grid", 3), ("irregular", 4)])
def test_bundled_models_load_by_name_and_are_deterministic(mapname, robots):
    from patrol_sim.maps import load_map

    assert bundled_model_path(mapname, robots).is_file()
    m = load_map(mapname)
    spec = resolve_policies(["gat_mat"])[0]
    a = run_one(m, robots, spec, 5, 300, trace=True)
    b = run_one(m, robots, spec, 5, 300, trace=True)
    c = run_one(m, robots, spec, 6, 300, trace=True)
    assert a.visits == b.visits and a.metrics == b.metrics
    assert a.visits != c.visits
    _, meta = load_model(bundled_model_path(mapname, robots))
    # a per-map model was trained on its map and team, or calibrated for them (patrol calibrate)
    made_for = meta.get("calibration", meta)
    assert made_for["map"] == mapname and made_for["robots"] == robots
