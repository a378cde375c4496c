"""Rewards, the vectorised rollout and its agreement with `patrol eval`'s path."""

from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from patrol_sim.engine import Engine, run_episode
from patrol_sim.evaluation import resolve_policies, run_one
from patrol_sim.maps import load_map

from patrol_policy.checkpoint import save_checkpoint
from patrol_policy.features import map_context
from patrol_policy.network import GraphTensors, InputTensors
from patrol_policy.ppo import PPOConfig, semi_mdp_targets
from patrol_policy.vec_env import VecPatrolEnv, discounted_igi_sum

from policy_support import make_net


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), gamma=st.sampled_from([1.0, 0.99, 0.9]),
       mapname=st.sampled_from(["irregular", "grid"]))
def test_closed_form_reward_matches_step_by_step_sum(seed, gamma, mapname):
    """Jumps of `advance()` against a twin engine stepped one step at a time."""
    m = load_map(mapname)
    robots = 4 if mapname == "irregular" else 3
    jump = Engine(m, robots, seed=seed, steps=400)
    walk = Engine(m, robots, seed=seed, steps=400)
    rng = np.random.default_rng(seed)
    while True:
        for r in jump.deciding():
            nb = m.neighbours[jump.robot_node[r]]
            v = nb[int(rng.integers(len(nb)))]
            jump.assign(r, v)
            walk.assign(r, v)
        t0 = jump.t
        idle0 = t0 - jump.tracker.last_visit
        if not jump.advance():
            break
        delta = jump.t - t0
        closed = discounted_igi_sum(idle0, jump.t - jump.tracker.last_visit, delta, gamma)
        stepped = 0.0
        for k in range(1, delta + 1):
            walk.step()
            stepped += gamma ** (k - 1) * walk.tracker.igi(walk.t)
        assert walk.t == jump.t
        assert closed == pytest.approx(stepped, rel=1e-9, abs=1e-9)
        if jump.done:
            break


def test_rollout_rewards_add_up_to_the_idleness_integral(tmp_path, grid):
    """γ = 1: a robot's segment rewards over its chain of decisions are -scale · Σ IGI(t) from
    t = 1 to its last decision; the eval path run to that time gives Σ IGI = t · AGI."""
    net = make_net(seed=1)
    path = tmp_path / "m.pt"
    save_checkpoint(path, net, {"map": "grid", "robots": 3})
    ctx = map_context(grid, 3)
    graph = GraphTensors.from_context(ctx)
    env = VecPatrolEnv(grid, 3, 300, "extended", gamma=1.0, reward_scale=2.0)

    def act(inp):
        with torch.no_grad():
            logits, value = net(InputTensors.from_numpy(inp), graph)
        return logits.argmax(-1).numpy(), np.zeros(len(inp.own)), value.numpy()

    ro = env.run([11], act)
    valid = ro.nxt >= 0
    assert np.all(ro.nxt[valid] > np.flatnonzero(valid))  # a robot's next decision comes later
    assert (~valid).sum() == 3  # each robot's last decision has no successor before T
    assert set(ro.seg_steps[valid]) == {9}  # grid: every action edge is 9 steps
    spec = resolve_policies([f"gat_mat:model={path},temperature=0.0001"])[0]
    for first in range(3):  # samples 0..2: the t = 0 decisions of robots 0, 1, 2
        total, steps, i = 0.0, 0, first
        while ro.nxt[i] >= 0:
            total += ro.seg_return[i]
            steps += int(ro.seg_steps[i])
            i = ro.nxt[i]
        agi = run_one(grid, 3, spec, 11, steps).metrics.agi
        assert total == pytest.approx(-2.0 * agi * steps, rel=1e-9)


def test_targets_td0_and_gae():
    """Hand-worked chain of three decisions of one robot (the last one truncated)."""
    from patrol_policy.vec_env import Rollout

    ro = Rollout(inputs=None, action=np.zeros(3, dtype=np.int64), logp=np.zeros(3),
                 value=np.zeros(3), nxt=np.array([1, 2, -1]), seg_return=np.array([-1.0, -2.0, 0.0]),
                 seg_steps=np.array([1, 2, 0]))
    v_old = np.array([0.5, 0.25, 1.0])
    v_targ = np.array([0.0, 1.0, 2.0])
    g = 0.5
    adv, y, valid = semi_mdp_targets(ro, v_old, v_targ, g, 0.0)
    assert valid.tolist() == [True, True, False]
    # TD(0): δ_1 = -2 + 0.25·1 - 0.25, δ_0 = -1 + 0.5·0.25 - 0.5; y uses the target critic
    assert adv[:2] == pytest.approx([-1.375, -2.0])
    assert y[:2] == pytest.approx([-1 + 0.5 * 1.0, -2 + 0.25 * 2.0])
    adv, y, _ = semi_mdp_targets(ro, v_old, v_targ, g, 1.0)
    assert adv[0] == pytest.approx(-1.375 + 0.5 * -2.0)
    assert y[0] == pytest.approx(-1 + 0.5 * (-2 + 0.25 * 2.0))


@pytest.mark.parametrize("feature_set,exclusive", [
    ("extended", False), ("history", False), ("spread", False), ("lookahead", False),
    ("visits", False), ("history", True)])
def test_vectorised_rollout_is_the_eval_trajectory(tmp_path, irregular, feature_set, exclusive):
    """The trainer's batched rollout and `patrol eval`'s gat_mat (near-greedy temperature) make
    the same decisions under the engine's round semantics (asynchronous map, random order);
    with `history` each robot's visit memory is the same in both, and a model trained under
    the exclusive target rule runs under it in both."""
    net = make_net(feature_set, seed=2, exclusive_targets=exclusive)
    path = tmp_path / "m.pt"
    save_checkpoint(path, net, {"map": "irregular", "robots": 4})
    ctx = map_context(irregular, 4)
    graph = GraphTensors.from_context(ctx)
    for order in ("id", "random"):
        env = VecPatrolEnv(irregular, 4, 500, feature_set, gamma=0.99, reward_scale=1.0, order=order)

        def act(inp):
            with torch.no_grad():
                logits, value = net(InputTensors.from_numpy(inp), graph)
            return logits.argmax(-1).numpy(), np.zeros(len(inp.own)), value.numpy()

        ro = env.run([3, 4], act)
        spec = resolve_policies([f"gat_mat:model={path},temperature=0.0001"])[0]
        for k, seed in enumerate((3, 4)):
            res = run_one(irregular, 4, spec, seed, 500, order=order)
            assert res.metrics.agi == ro.episodes[k].agi
            assert res.metrics.entropy == ro.episodes[k].entropy


def test_rollouts_of_part_episodes_join_up_to_the_whole_one(grid):
    """`run_until` in pieces of 100 steps makes the decisions of one `run` of the whole episodes
    (same inputs, actions, rewards); only a robot's decision whose successor falls in the next
    piece loses it (nxt = -1), so each boundary cuts one transition per robot and episode."""
    net = make_net("history", seed=3)
    graph = GraphTensors.from_context(map_context(grid, 3))

    def act(inp):
        with torch.no_grad():
            logits, value = net(InputTensors.from_numpy(inp), graph)
        return logits.argmax(-1).numpy(), np.zeros(len(inp.own)), value.numpy()

    env = VecPatrolEnv(grid, 3, 400, "history", gamma=0.99, reward_scale=1.0, hg_weight=0.5)
    whole = env.run([5, 6], act)
    batch = env.start([5, 6])
    pieces = []
    for k in range(1, 5):
        assert not batch.done
        pieces.append(env.run_until(batch, 100 * k, act))
    assert batch.done
    assert [len(p.episodes) for p in pieces] == [0, 0, 0, 2]
    assert pieces[-1].episodes[0].agi == whole.episodes[0].agi
    assert pieces[-1].episodes[1].entropy == whole.episodes[1].entropy
    # within a piece, decisions come in the order of the whole rollout
    assert np.array_equal(np.concatenate([p.inputs.x for p in pieces]), whole.inputs.x)
    assert np.array_equal(np.concatenate([p.action for p in pieces]), whole.action)
    offset = 0
    for p in pieces:
        valid = p.nxt >= 0
        assert (~valid).sum() == 2 * 3  # one cut transition per robot and episode
        i = np.flatnonzero(valid)
        assert np.array_equal(p.nxt[i] + offset, whole.nxt[i + offset])
        assert np.allclose(p.seg_return[i], whole.seg_return[i + offset], rtol=1e-12, atol=0)
        assert np.array_equal(p.seg_steps[i], whole.seg_steps[i + offset])
        offset += len(p)


def test_batched_eval_script_makes_the_runs_of_patrol_eval(tmp_path, irregular):
    """experiments/batched_eval.py at a near-greedy temperature: the runs `patrol eval`
    makes from the same seeds (start nodes, metrics and intervals), under either target rule,
    written as colour_split.py and interval_shape.py read them. The two draw their moves from
    different random streams, so the test needs moves that no draw can change: irregular, whose
    lack of symmetry leaves no two moves with equal logits (on grid mirror-image moves tie), and
    a temperature at which logits 1e-4 apart (the exclusive rule's second-best moves came that
    close) still give one move all the probability."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    net = make_net("history", seed=4)
    path = tmp_path / "m.pt"
    save_checkpoint(path, net, {"map": "irregular", "robots": 4})
    script = Path(__file__).resolve().parents[2] / "experiments" / "batched_eval.py"
    out = tmp_path / "runs.jsonl"
    proc = subprocess.run([sys.executable, str(script), "--map", "irregular", "--robots", "4",
                           "--model", str(path), "--temperature", "1e-6", "--seed", "20",
                           "--runs", "3", "--steps", "400", "--targets", "shared,exclusive",
                           "--out", str(out)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    runs = [json.loads(line) for line in out.read_text().splitlines()]
    assert [(r["seed"], r["params"]["targets"]) for r in runs] == \
        [(s, "shared") for s in (20, 21, 22)] + [(s, "exclusive") for s in (20, 21, 22)]
    for r in runs:
        spec = resolve_policies([f"gat_mat:model={path},temperature=1e-6,"
                                 f"targets={r['params']['targets']}"])[0]
        res = run_one(irregular, 4, spec, r["seed"], 400)
        assert r["start_nodes"] == list(res.start_nodes)
        assert r["agi"] == res.metrics.agi and r["entropy"] == res.metrics.entropy
        assert r["intervals"] == res.intervals
    assert any(a["intervals"] != b["intervals"] for a, b in zip(runs[:3], runs[3:]))  # the rule acted


def test_batched_eval_script_refuses_a_model_with_an_idleness_prior(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "experiments" / "batched_eval.py"
    for name, meta in (("decodes.pt", {"idleness_weight": 16.0}),
                       ("trained.pt", {"trained_idleness_weight": 4.0})):
        path = tmp_path / name
        save_checkpoint(path, make_net("history", seed=4), {"map": "grid", "robots": 3, **meta})
        proc = subprocess.run([sys.executable, str(script), "--map", "grid", "--robots", "3",
                               "--model", str(path), "--runs", "1", "--steps", "50", "--out",
                               str(tmp_path / "runs.jsonl")], capture_output=True, text=True)
        assert proc.returncode != 0 and "idleness prior" in proc.stderr
        assert "Traceback" not in proc.stderr and not (tmp_path / "runs.jsonl").exists()


BATCHED_EVAL = Path(__file__).resolve().parents[2] / "experiments" / "batched_eval.py"


def _batched_eval(*args):
    import subprocess
    import sys

    return subprocess.run([sys.executable, str(BATCHED_EVAL), *map(str, args)],
                          capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("args", [
    ["--temperature", "abc"], ["--temperature", "0"], ["--temperature", "0.1,,0.5"],
    ["--robots", "0"], ["--robots", "26"], ["--runs", "0"], ["--steps", "-1"],
    ["--seed", "-1"], ["--targets", "both"], ["--map", "nosuch"], ["--model", "nosuch"],
    ["--out", "{blocked}/runs.jsonl"],  # its folder would be a file
])
def test_batched_eval_refuses_bad_input_in_one_line_and_writes_nothing(tmp_path, args):
    from policy_support import assert_refused

    blocked = tmp_path / "blocked"
    blocked.write_text("a file, not a folder\n")
    out = tmp_path / "runs.jsonl"
    given = {"--map": "grid", "--robots": "3", "--model": "grid_n3", "--runs": "1",
             "--steps": "20", "--out": str(out)}
    given.update(zip(args[::2], (a.format(blocked=blocked) for a in args[1::2])))
    assert_refused(_batched_eval(*(x for pair in given.items() for x in pair)))
    assert [p.name for p in tmp_path.iterdir()] == ["blocked"]  # no run file, no temporary one


def test_batched_eval_takes_a_bundled_models_name_as_gat_mat_does(tmp_path):
    import json

    out = tmp_path / "runs.jsonl"
    proc = _batched_eval("--map", "grid", "--robots", "3", "--model", "grid_n3", "--runs", "2",
                         "--steps", "30", "--out", out)
    assert proc.returncode == 0, proc.stderr
    runs = [json.loads(line) for line in out.read_text().splitlines()]
    assert [(r["seed"], r["params"]["model"]) for r in runs] == [(1000, "grid_n3"),
                                                                 (1001, "grid_n3")]
