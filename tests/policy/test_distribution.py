"""Training over a distribution of maps and teams (issue 24 items 3 and 5) and starting from
given weights (item 4): draws reproducible from the seed and the episode index, rollouts and
minibatches that mix maps and team sizes, resume, per-family log columns, --init."""

import csv
import math
import statistics
from pathlib import Path

import numpy as np
import pytest
import torch

from patrol_sim.evaluation import resolve_policies, run_one
from patrol_sim.generator import generate_map
from patrol_sim.maps import load_map, map_from_dict, map_yaml
from patrol_sim.policy import PolicyError
from patrol_sim.tour import ideal_revisit_interval

from patrol_policy.checkpoint import load_model, read_checkpoint
from patrol_policy.distribution import MapDistribution
from patrol_policy.features import DecisionInputs
from patrol_policy.network import InputTensors
from patrol_policy.plugin import resolve_model
from patrol_policy.ppo import PPOConfig, RolloutPart, Trainer
from patrol_policy.vec_env import Rollout

from policy_support import patrol_here


SMALL = dict(map="", families="office,tree", nodes_min=10, nodes_max=20, robots=2, robots_max=3,
             map_pool=4, seed=3, num_envs=4, steps=100, threads=1)


def _same_weights(a_path, b_path):
    a, _ = load_model(a_path)
    b, _ = load_model(b_path)
    for (ka, va), (kb, vb) in zip(a.state_dict().items(), b.state_dict().items()):
        assert ka == kb and (va - vb).abs().max().item() < 1e-5, ka


def test_draws_follow_the_seed_and_the_episode_index_and_stay_in_range():
    a = MapDistribution(5, 2, 6, ("office", "ring"), 12, 30, pool=10)
    b = MapDistribution(5, 2, 6, ("office", "ring"), 12, 30, pool=10)
    draws = [a.draw(i) for i in range(200)]
    # another instance, asked out of order, draws the same maps and teams
    for i in (150, 3, 77):
        d = b.draw(i)
        assert (d.label, d.map.name, d.robots) == (draws[i].label, draws[i].map.name, draws[i].robots)
    assert {d.label for d in draws} == {"office", "ring"}
    assert all(12 <= d.map.num_patrol <= 30 and d.map.name.startswith(d.label) for d in draws)
    assert all(2 <= d.robots <= min(6, d.map.num_patrol // 2) for d in draws)
    assert len({d.robots for d in draws}) == 5  # 2..6 all drawn
    # a pool of 10 maps per family: at most 20 maps, each built once and kept
    assert len({d.map.name for d in draws}) <= 20
    assert len({id(d.map) for d in draws}) == len({d.map.name for d in draws})
    other = MapDistribution(6, 2, 6, ("office", "ring"), 12, 30, pool=10)
    assert [other.draw(i).map.name for i in range(20)] != [d.map.name for d in draws[:20]]


def test_a_rollout_mixes_maps_and_teams_and_records_each_maps_network_numbers():
    tr = Trainer(PPOConfig(**{**SMALL, "num_envs": 8, "feature_set": "history"}))
    parts = tr.collect()
    shapes = {(p.rollout.inputs.x.shape[1], p.rollout.inputs.buf_target.shape[1]) for p in parts}
    assert len(parts) > 1 and len(shapes) > 1  # several maps and team sizes in one batch
    assert sum(len(p.rollout.episodes) for p in parts) == 8
    for p in parts:  # the sampled log-probabilities are the torch network's on that map
        with torch.no_grad():
            logits, value = tr.net(InputTensors.from_numpy(p.rollout.inputs), p.graph)
        logp = torch.log_softmax(logits, -1).gather(1, torch.from_numpy(p.rollout.action)[:, None])
        np.testing.assert_allclose(p.rollout.logp, logp.squeeze(-1).numpy(), atol=1e-4)
        np.testing.assert_allclose(p.rollout.value, value.numpy(), atol=1e-4)
    before = [q.detach().clone() for q in tr.net.parameters()]
    stats = tr.update(parts)
    assert all(math.isfinite(v) for v in stats.values())
    assert any((q - b).abs().max() > 0 for q, b in zip(tr.net.parameters(), before))


def test_one_part_update_is_the_whole_minibatch_loss():
    """Splitting a minibatch by map and concatenating is the plain loss over the minibatch:
    one rollout on one map, updated as one part or as that part cut in two (two parts with
    the same graph), gives the same weights."""
    cfg = PPOConfig(map="grid", robots=3, seed=1, episodes=2, num_envs=2, steps=80, threads=1,
                    update_epochs=1, minibatches=1)
    one, two = Trainer(cfg), Trainer(cfg)
    parts = one.collect()
    two.collect()  # the same draws, so both samplers stay in step
    whole = parts[0]
    ro = whole.rollout
    cut = len(ro) // 2
    # a robot's next decision lies later; cutting the chains makes the second half's decisions
    # bootstrap across the cut, so compare against the same cut made on both sides
    halves = []
    for sl in (slice(0, cut), slice(cut, len(ro))):
        idx = np.arange(len(ro))[sl]
        nxt = np.where((ro.nxt[sl] >= sl.start) & (ro.nxt[sl] < idx[-1] + 1), ro.nxt[sl] - sl.start, -1)
        inp = ro.inputs
        sub = DecisionInputs(inp.x[sl], inp.own[sl], inp.buf_target[sl], inp.buf_feat[sl],
                             inp.buf_len[sl], inp.time[sl])
        halves.append(Rollout(sub, ro.action[sl], ro.logp[sl], ro.value[sl], nxt,
                              ro.seg_return[sl], ro.seg_steps[sl]))
    joined = Rollout(
        DecisionInputs(*(np.concatenate([getattr(h.inputs, f) for h in halves])
                         for f in ("x", "own", "buf_target", "buf_feat", "buf_len", "time"))),
        np.concatenate([h.action for h in halves]), np.concatenate([h.logp for h in halves]),
        np.concatenate([h.value for h in halves]),
        np.concatenate([halves[0].nxt, np.where(halves[1].nxt >= 0, halves[1].nxt + cut, -1)]),
        np.concatenate([h.seg_return for h in halves]), np.concatenate([h.seg_steps for h in halves]))
    one.update([RolloutPart("grid", whole.time_scale, whole.graph, joined)])
    two.update([RolloutPart("grid", whole.time_scale, whole.graph, h) for h in halves])
    for a, b in zip(one.net.parameters(), two.net.parameters()):
        assert (a - b).abs().max().item() < 1e-5


def test_episodes_share_draws_in_groups_of_envs_per_map():
    tr = Trainer(PPOConfig(**{**SMALL, "num_envs": 8, "envs_per_map": 4, "map_pool": 8}))
    parts = tr.collect()
    assert len(parts) <= 2 and all(len(p.rollout.episodes) % 4 == 0 for p in parts)
    d = tr.dist
    assert [(p.label, p.rollout.inputs.x.shape[1]) for p in parts][0] == \
        (d.draw(0).label, d.draw(0).map.num_patrol)
    with pytest.raises(ValueError, match="envs_per_map"):
        PPOConfig(**{**SMALL, "num_envs": 6, "envs_per_map": 4}).check()


@pytest.mark.parametrize("steps, rollout_steps, envs_per_map", [(100, 0, 1), (320, 160, 1),
                                                                (100, 0, 2)])
def test_a_split_distribution_training_equals_one_run(tmp_path, steps, rollout_steps,
                                                      envs_per_map):
    """Also with updates inside the episodes (rollout_steps: at least 4 × the generator's
    longest edge, 40 steps) and with episodes sharing draws."""
    cfg = dict(SMALL, episodes=12 if not rollout_steps else 8, steps=steps,
               rollout_steps=rollout_steps, envs_per_map=envs_per_map)
    full = tmp_path / "full.pt"
    Trainer(PPOConfig(**cfg)).train(full, progress=False)
    part = tmp_path / "part.pt"
    tr = Trainer(PPOConfig(**cfg, stop_after=4))
    tr.train(part, progress=False)
    assert tr.episodes_done == 4
    Trainer(PPOConfig(**cfg), resume=str(part)).train(part, progress=False)
    _same_weights(part, full)
    rows_full = list(csv.DictReader(open(full.with_suffix(".csv"))))
    rows_part = list(csv.DictReader(open(part.with_suffix(".csv"))))
    assert rows_part == [{**r, "wall_s": p["wall_s"], "rollout_s": p["rollout_s"],
                          "update_s": p["update_s"]} for r, p in zip(rows_full, rows_part)]
    # a resume with another distribution is refused
    with pytest.raises(ValueError, match="families"):
        Trainer(PPOConfig(**{**cfg, "families": "office,grid"}), resume=str(part))


def test_the_log_shows_each_family_and_map(tmp_path):
    """With a maps folder, each map file is a family of its own; with a fixed team size its
    normalised AGI is its AGI over that map's ideal revisit interval."""
    maps = tmp_path / "maps"
    maps.mkdir()
    for name, fam, n in (("a", "ring", 12), ("b", "grid", 16)):
        (maps / f"{name}.yaml").write_text(map_yaml(generate_map(fam, n, 8)))
    cfg = PPOConfig(map="", maps_dir=str(maps), robots=2, seed=2, episodes=12, num_envs=6,
                    steps=100, threads=1)
    out = tmp_path / "m.pt"
    Trainer(cfg).train(out, progress=False)
    rows = list(csv.DictReader(open(out.with_suffix(".csv"))))
    assert {"agi:a", "agi_norm:a", "agi:b", "agi_norm:b", "agi_norm"} <= set(rows[0])
    R = {k: ideal_revisit_interval(load_map(maps / f"{k}.yaml"), 2) for k in "ab"}
    seen = set()
    for r in rows:
        for k in "ab":
            if r[f"agi:{k}"] != "nan":
                seen.add(k)
                assert float(r[f"agi_norm:{k}"]) == pytest.approx(float(r[f"agi:{k}"]) / R[k])
    assert seen == {"a", "b"}
    _, meta = load_model(out)
    assert meta["distribution"].startswith(str(maps)) and "N = 2" in meta["distribution"]


def test_init_starts_from_the_given_weights(tmp_path):
    base = tmp_path / "base.pt"
    Trainer(PPOConfig(map="grid", robots=3, seed=1, episodes=2, num_envs=2, steps=60,
                      threads=1)).train(base, progress=False)
    tr = Trainer(PPOConfig(map="strip", robots=2, seed=9, episodes=2, num_envs=2, steps=60,
                           threads=1, init=str(base)))
    net, _ = load_model(base)
    for (k, a), b in zip(net.state_dict().items(), tr.net.state_dict().values()):
        assert torch.equal(a, b), k
    assert all(torch.equal(a, b) for a, b in zip(tr.target.parameters(), tr.net.parameters()))
    out = tmp_path / "tuned.pt"
    tr.train(out, progress=False)
    assert load_model(out)[1]["init"] == str(base)
    with pytest.raises(ValueError, match="d_model"):
        Trainer(PPOConfig(map="strip", robots=2, d_model=16, init=str(base)))


def test_bundled_models_load_by_name_and_an_unknown_name_is_one_line():
    assert resolve_model("grid_n3", "strip", 2)[0].name == "grid_n3.pt"
    spec = resolve_policies(["gat_mat:model=grid_n3"])[0]
    assert run_one(load_map("strip"), 2, spec, 0, 200).metrics.agi > 0
    with pytest.raises(PolicyError) as info:
        resolve_model("office_n9", "grid", 3)
    assert "no bundled model named 'office_n9'" in str(info.value)
    assert "universal" in str(info.value) and "\n" not in str(info.value)  # the list of names


def _patrol(*args, cwd):
    return patrol_here(*args, cwd=cwd)


def test_train_command_over_families_with_init(tmp_path):
    first = tmp_path / "first.pt"
    proc = _patrol("train", "--families", "ring,tree", "--nodes", "10-14", "--robots", "2-3",
                   "--episodes", "4", "--envs", "2", "--steps", "60", "--d-model", "16",
                   "--out", first, "--no-progress", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    config = read_checkpoint(first)["train"]["config"]
    assert (config["families"], config["nodes_min"], config["nodes_max"], config["robots"],
            config["robots_max"]) == ("ring,tree", 10, 14, 2, 3)
    header = open(first.with_suffix(".csv")).readline()
    assert "agi_norm:ring" in header and "agi_norm:tree" in header
    tuned = tmp_path / "tuned.pt"
    proc = _patrol("train", "--map", "grid", "--robots", "3", "--init", first, "--episodes", "2",
                   "--envs", "2", "--steps", "60", "--out", tuned, "--no-progress", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert load_model(tuned)[0].cfg.d_model == 16  # the shape came from the model


@pytest.mark.parametrize("args", [
    ["--robots", "2"],
    ["--map", "grid", "--families", "tree", "--robots", "2"],
    ["--families", "tree,castle", "--robots", "2"],
    ["--families", "tree,tree", "--robots", "2"],
    ["--families", "tree", "--nodes", "5-20", "--robots", "2"],
    ["--families", "tree", "--nodes", "30-20", "--robots", "2"],
    ["--families", "tree", "--nodes", "10-20", "--robots", "6"],
    ["--families", "tree", "--robots", "3-2"],
    ["--families", "tree", "--robots", "two"],
    ["--maps-dir", "nowhere", "--robots", "2"],
    ["--map", "grid", "--robots", "3", "--init", "office_n9"],
    ["--map", "grid", "--robots", "3", "--init", "missing.pt"],
    ["--map", "grid", "--robots", "3", "--init", "grid_n3", "--d-model", "64"],
    ["--map", "grid", "--robots", "3", "--init", "grid_n3", "--resume", "x.pt"],
])
def test_bad_distribution_flags_exit_2_with_one_line(tmp_path, args):
    proc = _patrol("train", *args, "--out", "x.pt", "--episodes", "2", cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().count("\n") == 0 and "Traceback" not in proc.stderr, proc.stderr
    assert not (tmp_path / "x.pt").exists()


def test_a_short_training_over_two_families_beats_the_untrained_model_on_held_out_maps(tmp_path):
    """96 episodes over office and tree maps of 10-20 nodes with 2-3 robots (about 15 s of CPU).
    Held out: a grid map (a family it never saw) and an office map outside its pool (seed 999).
    Criterion, fixed before the deciding run: mean AGI of 6 runs at most 0.75 × the untrained
    model's on both. (Training seeds 1, 2, 3 gave 0.51, 0.35, 0.49 on grid and 0.43, 0.41, 0.63
    on office.)"""
    cfg = PPOConfig(**{**SMALL, "map_pool": 8, "seed": 1, "episodes": 96, "num_envs": 8,
                       "steps": 300})
    tr = Trainer(cfg)
    untrained = tmp_path / "untrained.pt"
    tr.save(untrained)
    trained = tmp_path / "trained.pt"
    tr.train(trained, progress=False)
    for family, nodes in (("grid", 16), ("office", 18)):
        m = map_from_dict(generate_map(family, nodes, 999))
        agi = {}
        for name, path in (("untrained", untrained), ("trained", trained)):
            spec = resolve_policies([f"gat_mat:model={path}"])[0]
            agi[name] = statistics.fmean(run_one(m, 2, spec, s, 1000).metrics.agi
                                         for s in range(600, 606))
        assert agi["trained"] <= 0.75 * agi["untrained"], (family, agi)


def test_init_can_fine_tune_a_shared_rule_model_under_the_exclusive_rule(tmp_path):
    path = resolve_model("strip_n2_trained", "strip", 2)[0]
    base, _ = load_model(path)
    assert not base.cfg.exclusive_targets  # trained with the paper's shared rule
    # and written before the rule was a network field: its missing fields read as defaults
    assert "exclusive_targets" not in read_checkpoint(path)["net"]
    out = tmp_path / "tuned.pt"
    proc = _patrol("train", "--map", "strip", "--robots", "2", "--init", "strip_n2_trained",
                   "--targets", "exclusive", "--episodes", "2", "--envs", "2", "--steps", "60",
                   "--out", out, "--no-progress", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    net, _ = load_model(out)
    # the rule masks the logits and has no weights: the rest of the network is the model's
    assert net.cfg.exclusive_targets
    assert {**net.cfg.as_dict(), "exclusive_targets": False} == base.cfg.as_dict()


def test_init_universal_fine_tunes_from_the_bundled_weights(tmp_path):
    out = tmp_path / "tuned.pt"
    proc = _patrol("train", "--map", "grid", "--robots", "3", "--init", "universal",
                   "--episodes", "2", "--envs", "2", "--steps", "60", "--out", out,
                   "--no-progress", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    net, meta = load_model(out)
    base, _ = load_model(resolve_model("universal", "grid", 3)[0])
    assert Path(meta["init"]).name == "universal.pt" and net.cfg == base.cfg
    changed = [k for k, v in net.state_dict().items() if not torch.equal(v, base.state_dict()[k])]
    assert changed  # one update moved the weights away from the universal ones


def test_a_fine_tuned_model_records_the_training_its_weights_came_from(tmp_path):
    universal = read_checkpoint(resolve_model("universal", "grid", 3)[0])["meta"]
    flags = ["--map", "grid", "--robots", "3", "--episodes", "6", "--envs", "2", "--steps", "60",
             "--no-progress"]
    whole, split = tmp_path / "whole.pt", tmp_path / "split.pt"
    assert _patrol("train", "--init", "universal", *flags, "--out", whole,
                   cwd=tmp_path).returncode == 0
    proc = _patrol("train", "--init", "universal", *flags, "--out", split, "--stop-after", "2",
                   cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    record = read_checkpoint(split)["meta"]["init_training"]
    assert record["command"] == universal["command"]  # the universal training's own sittings
    assert (record["seed"], record["wall_s"]) == (universal["seed"], universal["wall_s"])
    assert record["distribution"] == universal["distribution"]
    # resumed twice without the shape flags, which came from the --init model
    for stop in ("4", "0"):
        proc = _patrol("train", "--resume", split, *flags, "--out", split, "--stop-after", stop,
                       cwd=tmp_path)
        assert proc.returncode == 0, proc.stderr
    data = read_checkpoint(split)
    meta = data["meta"]
    assert meta["episodes"] == 6 and meta["init_training"] == record
    assert Path(meta["init"]).name == "universal.pt"
    assert meta["command"].count("patrol train") == 3
    unbroken = read_checkpoint(whole)["weights"]
    assert all(torch.equal(v, unbroken[k]) for k, v in data["weights"].items())
    # a shape flag with another value than the model's is still one line, exit status 2
    proc = _patrol("train", "--resume", split, *flags, "--out", split, "--d-model", "64",
                   cwd=tmp_path)
    assert proc.returncode == 2 and "--d-model 64 differs" in proc.stderr, proc.stderr
    assert proc.stderr.strip().count("\n") == 0
