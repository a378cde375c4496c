"""Independent PPO with shared parameters (IPPO), CleanRL-style in one file, on the strip map
through the PettingZoo AEC environment `patrol_env` (docs/env.md).

    .venv/bin/python examples/ippo_strip.py --out results/ippo_strip            # full (~5 min CPU)
    .venv/bin/python examples/ippo_strip.py --quick --out /tmp/ippo_quick      # CI (seconds)

Every robot runs the same actor-critic (parameter sharing) on its own observation and samples a
masked action: the actor scores each action slot from that slot's features in the observation
(neighbour idleness, claimed by another robot, travel time), the critic reads the whole vector. Decisions
are a semi-MDP: the reward of a decision is what `env.last()` has accumulated for that robot
until its next decision (the env's -IGI reward, discounted within the segment with the env's
gamma), and the next value is discounted by gamma ** elapsed (`info["elapsed"]`, steps since
the robot's previous decision). GAE and the clipped PPO loss are the usual ones.

Writes to --out: curve.csv (per update: decisions so far, mean AGI of its training episodes,
losses), eval.json (on the same held-out seeds: the policy before and after training, sampling as
in training, the trained policy's argmax, greedy and random: AGI mean, standard error, per seed) and curve.png (the learning curve with the two baselines).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import statistics
import time

import numpy as np
import torch
import torch.nn as nn

import patrol_env
from patrol_sim.evaluation import resolve_policies, run_one
from patrol_sim.files import StagedFiles, prepare_output_dir


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="output folder (curve.csv, eval.json, curve.png)")
    p.add_argument("--quick", action="store_true", help="reduced run for CI (well under a minute)")
    p.add_argument("--map", default="strip")
    p.add_argument("--robots", type=int, default=2)
    p.add_argument("--steps", type=int, default=None, help="episode length T (default 1000; quick 400)")
    p.add_argument("--updates", type=int, default=None, help="PPO updates (default 60; quick 20)")
    p.add_argument("--episodes", type=int, default=None, help="episodes per update (default 8)")
    p.add_argument("--eval-seeds", type=int, default=None, help="held-out episodes (default 20; quick 5)")
    p.add_argument("--eval-steps", type=int, default=None, help="T of the evaluation (default 1000; quick 400)")
    p.add_argument("--seed", type=int, default=1, help="torch seed; training episodes use seeds 10000+")
    p.add_argument("--eval-seed", type=int, default=500, help="first held-out episode seed")
    p.add_argument("--gamma", type=float, default=0.95, help="discount per step")
    p.add_argument("--gae-lambda", type=float, default=0.95)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--epochs", type=int, default=4)
    p.add_argument("--minibatch", type=int, default=512)
    p.add_argument("--clip", type=float, default=0.2)
    p.add_argument("--ent-coef", type=float, default=0.03)
    p.add_argument("--vf-coef", type=float, default=0.5)
    p.add_argument("--hidden", type=int, default=64)
    a = p.parse_args(argv)
    defaults = dict(steps=(400, 1000), updates=(20, 60), episodes=(8, 8), eval_seeds=(5, 20),
                    eval_steps=(400, 1000))
    for k, (quick, full) in defaults.items():
        if getattr(a, k) is None:
            setattr(a, k, quick if a.quick else full)
    return a


class ActorCritic(nn.Module):
    """Actor: one small MLP scores every action slot from that slot's own features (its
    neighbour's idleness, whether another robot has claimed it, its travel time), so the same
    weights serve every node and slot; masked slots get no probability. Critic: an MLP on the
    whole observation vector (every robot's position, the buffer, all idleness, t)."""

    def __init__(self, obs_size: int, slot_parts: list[slice], hidden: int):
        super().__init__()
        self.slot_parts = slot_parts
        self.actor = nn.Sequential(nn.Linear(len(slot_parts), hidden), nn.Tanh(),
                                   nn.Linear(hidden, hidden), nn.Tanh(), nn.Linear(hidden, 1))
        self.critic = nn.Sequential(nn.Linear(obs_size, hidden), nn.Tanh(), nn.Linear(hidden, hidden),
                                    nn.Tanh(), nn.Linear(hidden, 1))
        nn.init.orthogonal_(self.actor[-1].weight, 0.01)
        nn.init.zeros_(self.actor[-1].bias)

    def dist(self, x, mask):
        slots = torch.stack([x[..., part] for part in self.slot_parts], dim=-1)  # (..., K, 3)
        logits = self.actor(slots).squeeze(-1).masked_fill(~mask, -1e9)
        return torch.distributions.Categorical(logits=logits)

    def value(self, x):
        return self.critic(x).squeeze(-1)


def obs_scale(env) -> np.ndarray:
    """Divide the observation by this: idleness and time in units of 100 steps, travel times
    in units of the longest edge, the rest (one-hots, buffer positions) as they are."""
    raw = env.unwrapped
    high = raw.observation_space(raw.possible_agents[0])["observation"].high
    scale = np.ones_like(high)
    for part in ("idleness", "slot_idleness", "time"):
        scale[raw.layout[part]] = 100.0
    for part in ("remaining", "slot_travel", "buffer_position"):
        scale[raw.layout[part]] = high[raw.layout[part]].max()
    return scale


def play(env, net, scale, seed, mode="sample", gamma=0.99, record=False):
    """One episode. mode: "sample" (as in training) or "argmax". With record, per robot
    the decisions' (obs, mask, action, logp, value) and the segment rewards / discounts."""
    env.reset(seed=seed)
    trajs = {a: {"obs": [], "mask": [], "act": [], "logp": [], "val": [], "rew": [], "disc": []}
             for a in env.possible_agents}
    final = None
    for agent in env.agent_iter():
        obs, reward, term, trunc, info = env.last()
        tr = trajs[agent]
        if record and tr["act"]:  # the segment that ended here belongs to its last decision
            tr["rew"].append(reward)
            tr["disc"].append(0.0 if (term or trunc) else gamma ** info["elapsed"])
        if term or trunc:
            final = info["metrics"]
            env.step(None)
            continue
        x = torch.as_tensor(obs["observation"] / scale, dtype=torch.float32)
        mask = torch.as_tensor(obs["action_mask"], dtype=torch.bool)
        with torch.no_grad():
            d = net.dist(x, mask)
            act = d.probs.argmax() if mode == "argmax" else d.sample()
            if record:
                tr["obs"].append(x)
                tr["mask"].append(mask)
                tr["act"].append(act)
                tr["logp"].append(d.log_prob(act))
                tr["val"].append(net.value(x))
        env.step(int(act))
    return final, trajs


def advantages(tr, lam):
    """GAE over one robot's decisions; disc[i] = gamma ** (steps to the next decision), 0 at
    the episode's end (its time limit is the task's horizon)."""
    n = len(tr["act"])
    val = torch.stack(tr["val"]).numpy()
    adv = np.zeros(n)
    nxt_adv, nxt_val = 0.0, 0.0
    for i in reversed(range(n)):
        delta = tr["rew"][i] + tr["disc"][i] * nxt_val - val[i]
        nxt_adv = delta + tr["disc"][i] * lam * nxt_adv
        adv[i] = nxt_adv
        nxt_val = val[i]
    return adv, adv + val


def evaluate(env, net, scale, seeds, mode="sample"):
    """AGI on held-out seeds; mode "sample" acts as in training, "argmax" takes the likeliest
    slot (the first of equals)."""
    return [play(env, net, scale, s, mode=mode)[0]["agi"] for s in seeds]


def mean_se(values):
    m = statistics.fmean(values)
    return m, (statistics.stdev(values) / math.sqrt(len(values)) if len(values) > 1 else 0.0)


def main(argv=None):
    args = parse_args(argv)
    out = prepare_output_dir(args.out)
    torch.manual_seed(args.seed)
    torch.set_num_threads(1)
    # -IGI per step, scaled so that values are of order 1 (IGI ~ 40 on strip with 2 robots)
    env = patrol_env.env(map=args.map, robots=args.robots, steps=args.steps, gamma=args.gamma,
                         reward_scale=(1.0 - args.gamma) / 40.0)
    eval_env = patrol_env.env(map=args.map, robots=args.robots, steps=args.eval_steps)
    raw = env.unwrapped
    scale = obs_scale(env)
    net = ActorCritic(scale.size, [raw.layout[p] for p in ("slot_idleness", "slot_claimed",
                                                            "slot_travel")], args.hidden)
    opt = torch.optim.Adam(net.parameters(), lr=args.lr, eps=1e-5)
    eval_seeds = list(range(args.eval_seed, args.eval_seed + args.eval_seeds))
    start_agi = evaluate(eval_env, net, scale, eval_seeds)

    rows, decisions, t_start = [], 0, time.perf_counter()
    episode_seed = 10000
    for update in range(1, args.updates + 1):
        batch = {k: [] for k in ("obs", "mask", "act", "logp", "adv", "ret")}
        agis = []
        for _ in range(args.episodes):
            final, trajs = play(env, net, scale, episode_seed, gamma=args.gamma, record=True)
            episode_seed += 1
            agis.append(final["agi"])
            for tr in trajs.values():
                if not tr["act"]:
                    continue
                adv, ret = advantages(tr, args.gae_lambda)
                for k in ("obs", "mask", "act", "logp"):
                    batch[k].extend(tr[k])
                batch["adv"].extend(adv)
                batch["ret"].extend(ret)
        obs = torch.stack(batch["obs"])
        mask = torch.stack(batch["mask"])
        act = torch.stack(batch["act"])
        old_logp = torch.stack(batch["logp"])
        adv = torch.as_tensor(np.array(batch["adv"]), dtype=torch.float32)
        ret = torch.as_tensor(np.array(batch["ret"]), dtype=torch.float32)
        decisions += len(act)
        n = len(act)
        for _ in range(args.epochs):
            perm = torch.randperm(n)
            for i in range(0, n, args.minibatch):
                idx = perm[i:i + args.minibatch]
                d = net.dist(obs[idx], mask[idx])
                logp = d.log_prob(act[idx])
                ratio = (logp - old_logp[idx]).exp()
                a = adv[idx]
                a = (a - a.mean()) / (a.std() + 1e-8)
                pg = torch.max(-a * ratio, -a * ratio.clamp(1 - args.clip, 1 + args.clip)).mean()
                vf = 0.5 * ((net.value(obs[idx]) - ret[idx]) ** 2).mean()
                ent = d.entropy().mean()
                loss = pg + args.vf_coef * vf - args.ent_coef * ent
                opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(net.parameters(), 0.5)
                opt.step()
        rows.append({"update": update, "decisions": decisions, "train_agi": statistics.fmean(agis),
                     "policy_loss": pg.item(), "value_loss": vf.item(), "entropy": ent.item(),
                     "seconds": round(time.perf_counter() - t_start, 2)})
        print(f"update {update:4d}  decisions {decisions:8d}  train AGI {rows[-1]['train_agi']:7.2f}"
              f"  entropy {ent.item():.3f}", flush=True)

    final_agi = evaluate(eval_env, net, scale, eval_seeds)
    argmax_agi = evaluate(eval_env, net, scale, eval_seeds, mode="argmax")
    baselines = {}
    for name in ("greedy", "random"):
        spec = resolve_policies([name])[0]
        baselines[name] = [run_one(raw.map, args.robots, spec, s, args.eval_steps).metrics.agi
                           for s in eval_seeds]
    summary = {"map": args.map, "robots": args.robots, "eval_steps": args.eval_steps,
               "eval_seeds": eval_seeds, "train_steps": args.steps, "updates": args.updates,
               "episodes_per_update": args.episodes, "torch_seed": args.seed,
               "decisions": decisions, "seconds": round(time.perf_counter() - t_start, 1)}
    for name, values in (("learned_start", start_agi), ("learned", final_agi),
                         ("learned_argmax", argmax_agi), *baselines.items()):
        m, se = mean_se(values)
        summary[name] = {"agi_mean": m, "agi_se": se, "agi": values}
    print(json.dumps({k: v["agi_mean"] if isinstance(v, dict) else v for k, v in summary.items()
                      if k in ("learned_start", "learned", "learned_argmax", "greedy", "random")}))

    with StagedFiles(out) as staged:
        text = io.StringIO()
        w = csv.DictWriter(text, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
        staged.write_text("curve.csv", text.getvalue())
        staged.write_text("eval.json", json.dumps(summary, indent=2) + "\n")
        plot_curve(rows, summary, staged.path_for("curve.png"))
    return summary


def plot_curve(rows, summary, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    x = [r["decisions"] for r in rows]
    ax.plot(x, [r["train_agi"] for r in rows], color="tab:blue", label="IPPO (training episodes)")
    for name, colour in (("greedy", "tab:green"), ("random", "tab:red")):
        ax.axhline(summary[name]["agi_mean"], linestyle="--", color=colour,
                   label=f"{name} ({summary[name]['agi_mean']:.1f})")
    ax.axhline(summary["learned"]["agi_mean"], linestyle=":", color="tab:blue",
               label=f"IPPO, held-out seeds ({summary['learned']['agi_mean']:.1f})")
    ax.set_xlabel("decisions (env steps)")
    ax.set_ylabel("AGI (steps; lower is better)")
    ax.set_title(f"IPPO on {summary['map']}, {summary['robots']} robots (patrol_env)")
    ax.set_ylim(0, None)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, format="png", dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
