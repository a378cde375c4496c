"""PPO for the gat_mat policy (paper §III-B), in one place, CleanRL style.

- Rollouts: `num_envs` episodes of `steps` steps at once (`vec_env.VecPatrolEnv`); with
  `rollout_steps` > 0 an update follows every `rollout_steps` steps of those episodes, so long
  episodes (the evaluation's T = 5000, whose visit memories hold ~5× more intervals than a
  1000-step episode's) get as many updates per step as short ones.
- Actor loss: PPO clip with the sequential per-robot importance ratios: every decision of a
  round is its own sample with ratio π_θ(a_n | o^n, a_{<n}) / π_old(a_n | o^n, a_{<n}), the
  robot conditioned on the buffer before it, exactly as it decided.
- Critic: per-robot semi-MDP Bellman targets against a target network (Polyak-averaged copy):
  y_i = G_i + γ^{Δ_i} [(1-λ) V_targ(o_{i'}) + λ y_{i'}], i' the robot's next decision, Δ_i the
  steps between them, G_i the discounted reward over those steps. λ = 0 is the paper's TD(0).
- Advantages: GAE over each robot's chain of decisions with the collecting critic,
  A_i = δ_i + γ^{Δ_i} λ A_{i'}, δ_i = G_i + γ^{Δ_i} V(o_{i'}) - V(o_i); λ = 0 gives TD(0).
- Reward per step r(t) = -IGI(t) · (1 - γ) / time_scale (time_scale = ideal revisit interval,
  features.py) so that values are O(1) on every map.
- Entropy bonus: fixed `ent_coef`, or with `target_entropy` > 0 an adaptive coefficient (as
  SAC's temperature tuning): after each update log(ent_coef) moves by ent_lr · (target − mean
  policy entropy), so the policy keeps about `target_entropy` nats per decision and learns to
  randomise among good moves instead of collapsing to a deterministic tour (unpredictability is
  half the goal).
- Weight-conditioned training (`hg_weight_max` > `hg_weight`): every episode draws its λ
  uniformly from [hg_weight, hg_weight_max] and the network reads it (features.py), so one
  model covers the range and `gat_mat`'s `hg_weight` picks the operating point at run time.
- Distribution training (`families` or `maps_dir`, and/or `robots_max` > `robots`): every
  rollout episode draws its own map and team (distribution.py, from the seed and the episode's
  index, so a resume draws the same); with `envs_per_map` = g, each g consecutive episodes
  share one draw. The network has no size of M or N in it, but one forward pass shares one
  map's graph, so episodes on the same (map, N) act together and the update splits each
  minibatch by map, runs one forward per map and takes the loss over the whole minibatch:
  every gradient step mixes maps and team sizes. Rewards are scaled per map (the map's own
  time scale), so returns are O(1) on every map. The log adds, per family (or map file), the
  mean AGI of its episodes and that AGI over the map's ideal revisit interval.
- `init`: the weights start from a model file (fine-tuning); the architecture is the model's.
- `idleness_weight` κ > 0: the policy trained is softmax of logits + κ · I(v) / R (the idleness
  prior of plugin.py), in the rollouts and in the update's ratios and entropy, so the network
  learns what to add to the prior. The model records κ as `trained_idleness_weight`: its
  weights mean that policy, so gat_mat adds the prior before the temperature divides.
Decisions whose robot has no next decision before T (each robot's last one) bootstrap from
nothing and are left out of the loss.
"""

from __future__ import annotations

import copy
import csv
import hashlib
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from threadpoolctl import threadpool_limits

from patrol_sim.cli import raise_if_interrupted
from patrol_sim.files import write_atomically
from patrol_sim.maps import check_team, load_map

from patrol_policy.checkpoint import (CheckpointError, non_finite_weights, read_checkpoint,
                                     save_checkpoint)
from patrol_policy.fast_forward import NumpyGatMat
from patrol_policy.features import idleness_prior, map_context
from patrol_policy.net_config import NetConfig
from patrol_policy.network import GatMatNet, GraphTensors, InputTensors
from patrol_policy.ppo_config import PPOConfig
from patrol_policy.vec_env import EpisodeBatch, Rollout, VecPatrolEnv

LOG_COLUMNS = (
    "update", "episodes", "wall_s", "lr",
    "agi",                # mean AGI of this update's training episodes
    "entropy_hg",         # mean H_G of those episodes
    "policy_entropy",     # mean entropy (nats) of the action distributions
    "ent_coef",           # entropy coefficient used in this update
    "policy_loss", "value_loss", "approx_kl", "clip_fraction", "explained_variance",
    "decisions",          # decisions collected in this update
    "rollout_s", "update_s",
)


@dataclass
class RolloutPart:
    """The decisions of a rollout's episodes on one (map, team): the rollout and what the update
    and the log need of that map."""

    label: str  # family or map (the log's columns)
    time_scale: float  # the map's ideal revisit interval for that team
    graph: GraphTensors
    rollout: Rollout
    logit_prior: np.ndarray | None = None  # (n, D) the idleness prior of each decision, or None


def masked_entropy(logits: torch.Tensor) -> torch.Tensor:
    # masked slots: p = 0 and log p = -inf; zero log p there first so no 0 * inf reaches the
    # gradient
    logp = torch.log_softmax(logits, -1)
    p = logp.exp()
    return -(p * logp.masked_fill(~torch.isfinite(logits), 0.0)).sum(-1)


def semi_mdp_targets(ro: Rollout, v_old: np.ndarray, v_targ: np.ndarray, gamma: float,
                     lam: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(advantages, critic targets, trainable mask) over each robot's chain of decisions."""
    n = len(ro)
    valid = ro.nxt >= 0
    disc = gamma ** ro.seg_steps.astype(np.float64)
    adv = np.zeros(n)
    y = np.zeros(n)
    for i in range(n - 1, -1, -1):  # a robot's next decision always comes later
        if not valid[i]:
            continue
        j = ro.nxt[i]
        delta = ro.seg_return[i] + disc[i] * v_old[j] - v_old[i]
        adv[i] = delta + disc[i] * lam * (adv[j] if valid[j] else 0.0)
        tail = y[j] if valid[j] else v_targ[j]
        y[i] = ro.seg_return[i] + disc[i] * ((1.0 - lam) * v_targ[j] + lam * tail)
    return adv, y, valid


def adapt_ent_coef(coef: float, entropy: float, cfg: PPOConfig) -> float:
    """One step of the entropy-coefficient controller: up when the policy is less random than
    the target, down when more; bounded to [ent_coef_min, ent_coef_max]."""
    new = coef * math.exp(cfg.ent_lr * (cfg.target_entropy - entropy))
    return float(min(max(new, cfg.ent_coef_min), cfg.ent_coef_max))


def last_batch_seconds(history: list[dict], updates_per_batch: int) -> float:
    """The training time of the last whole batch of episodes in the log (`wall_s` of its rows,
    one per update), 0 before the first: what the budget expects the next batch to take."""
    if len(history) < updates_per_batch:
        return 0.0
    before = history[-1 - updates_per_batch]["wall_s"] if len(history) > updates_per_batch else 0.0
    return history[-1]["wall_s"] - before


def budget_spent(wall_s: float, next_batch_s: float, max_minutes: float) -> bool:
    """Whether the wall-time budget stops the training before its next batch of episodes: the
    budget is spent, or the next batch, as long as the last one, would end past it (a batch
    cannot stop midway). Compared in minutes: 60 · (s / 60) can fall an ulp short of s, so a
    budget of exactly the time spent would not stop."""
    if max_minutes <= 0:
        return False
    return (wall_s / 60.0 >= max_minutes
            or (next_batch_s > 0 and (wall_s + next_batch_s) / 60.0 > max_minutes))


class Trainer:
    def __init__(self, cfg: PPOConfig, resume: str | None = None):
        self.cfg = cfg.check()
        torch.set_num_threads(cfg.threads)
        self.labels: tuple[str, ...] = ()  # the log's families (distribution training)
        if cfg.distributed:
            self.dist = cfg.distribution()
            self.labels = self.dist.labels
            self.map = None
            longest, where = self.dist.longest_edge, "the distribution's maps"
        else:
            self.dist = None
            self.map = load_map(cfg.map)
            check_team(self.map, cfg.robots)
            ctx = self.ctx = map_context(self.map, cfg.robots)
            self.time_scale = ctx.time_scale
            self.env = self._env(self.map, cfg.robots)
            self.graph = GraphTensors.from_context(ctx)
            longest, where = max(e.length for e in self.map.action_edges.values()), self.map.name
        if 0 < cfg.rollout_steps < 4 * longest:  # shorter ones would hold few full transitions
            raise ValueError(f"rollout_steps must be 0 or at least 4 × the longest edge of "
                             f"{where} ({4 * longest} steps), got {cfg.rollout_steps}")
        # episodes in progress (rollout_steps > 0): (env, batch, label) per (map, N) group
        self.batch: list[tuple[VecPatrolEnv, EpisodeBatch, str]] | None = None
        self.chunk = 0  # rollouts taken from them so far
        torch.manual_seed(cfg.seed)
        self.net = GatMatNet(cfg.net_config())
        if cfg.init and not resume:  # a resumed fine-tuning has its own weights
            self._load_init(cfg.init)
        self.target = copy.deepcopy(self.net)
        for p in self.target.parameters():
            p.requires_grad_(False)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=cfg.lr, eps=1e-5)
        self.gen = torch.Generator().manual_seed(cfg.seed)
        self.update_index = 0
        self.episodes_done = 0
        self.wall_s = 0.0
        self.ent_coef = float(cfg.ent_coef)
        self.history: list[dict] = []
        self._params = list(self.net.parameters())  # walked at every act: .parameters() is slow
        self._fast = None  # (weights version, NumpyGatMat) for acting
        if resume:
            self._resume(resume)

    def _env(self, m, robots: int) -> VecPatrolEnv:
        cfg = self.cfg
        # rewards in units of the map's time scale: returns are O(1) on every map
        reward_scale = max(1.0 - cfg.gamma, 1e-3) / map_context(m, robots).time_scale
        return VecPatrolEnv(m, robots, cfg.steps, cfg.feature_set, cfg.gamma, reward_scale,
                            cfg.order, cfg.hg_bonus, cfg.hg_weight, cfg.hg_credit,
                            cfg.weight_conditioned)

    def _load_init(self, path: str) -> None:
        data = read_checkpoint(path)
        # through NetConfig: an older model's missing fields read as defaults; the target rule
        # masks the logits and has no weights, so a fine-tuning may change it
        theirs = replace(NetConfig(**data["net"]),
                         exclusive_targets=self.net.cfg.exclusive_targets).as_dict()
        ours = self.net.cfg.as_dict()
        if theirs != ours:
            k = next(k for k in ours if theirs.get(k) != ours[k])
            raise CheckpointError(f"cannot start from '{path}': its network has {k}="
                                  f"{theirs.get(k)!r}, this training {ours[k]!r}")
        try:
            self.net.load_state_dict(data["weights"])
        except (RuntimeError, KeyError) as exc:
            first = str(exc).splitlines()[0][:120]
            raise CheckpointError(f"cannot start from '{path}': {first}") from None

    # -- state ---------------------------------------------------------------------------------
    def _resume(self, path: str) -> None:
        data = read_checkpoint(path)
        st = data.get("train")
        if not isinstance(st, dict):
            raise CheckpointError(f"model file '{path}' has no trainer state to resume from")
        old = PPOConfig.from_dict(st["config"])
        digest = st.get("map_digest")  # absent from checkpoints older than it: the path decides
        same_map = bool(digest) and digest == self._map_digest()
        # a path names the maps, their graphs are what the weights learnt: the same files by
        # another path are the maps, a file overwritten with another graph is not
        if digest and self.cfg.map and old.map and not same_map:
            raise CheckpointError(f"--resume {path}: --map {self.cfg.map} is not the map the "
                                  f"checkpoint was trained on ({old.map}, another graph); "
                                  f"resume with the flags of the first sitting")
        if digest and self.cfg.maps_dir and old.maps_dir and not same_map:
            raise CheckpointError(f"--resume {path}: --maps-dir {self.cfg.maps_dir} does not hold "
                                  f"the maps the checkpoint was trained on ({old.maps_dir}: other "
                                  f"files or graphs); resume with the flags of the first sitting")
        conflict = self.cfg.resume_conflict(old, same_map)
        if conflict:
            raise CheckpointError(f"--resume {path}: {conflict}; resume with the flags of the "
                                  f"first sitting")
        try:
            self.net.load_state_dict(data["weights"])
            self.target.load_state_dict(st["target"])
            self.opt.load_state_dict(st["optimizer"])
            self.gen.set_state(st["generator"])
        except (RuntimeError, KeyError, ValueError) as exc:
            raise CheckpointError(f"cannot resume '{path}': {str(exc).splitlines()[0][:120]}") from None
        self.update_index = int(st["update"])
        self.episodes_done = int(st["episodes"])
        self.wall_s = float(st["wall_s"])
        self.ent_coef = float(st.get("ent_coef", self.cfg.ent_coef))
        self.history = list(st.get("history", []))

    def _map_digest(self) -> str:
        """The graph digest of the one map the training names, or of a maps folder's files
        (their names, in the order episodes draw them, with their graphs); "" for generated
        maps."""
        if self.cfg.families:
            return ""
        if self.cfg.maps_dir:
            files = [f"{label}:{m.graph_digest}" for label, m in zip(self.dist.labels, self.dist.maps)]
            return "maps-dir:" + hashlib.sha256("\n".join(files).encode()).hexdigest()
        if not self.cfg.map:
            return ""
        return (self.map if self.map is not None else load_map(self.cfg.map)).graph_digest

    def save(self, path, extra_meta: dict | None = None) -> None:
        meta = {"map": self.map.name if self.map is not None else self.cfg.describe(),
                "robots": self.cfg.robots,
                "feature_set": self.cfg.feature_set, "episodes": self.episodes_done,
                "steps": self.cfg.steps, "seed": self.cfg.seed, "wall_s": round(self.wall_s, 1),
                "torch": str(torch.__version__), **(extra_meta or {})}
        if self.cfg.weight_conditioned:
            meta["hg_weight_range"] = [self.cfg.hg_weight, self.cfg.hg_weight_max]
        if self.cfg.distributed:
            meta["distribution"] = self.cfg.describe()
        if self.cfg.init:
            meta["init"] = self.cfg.init
        if self.cfg.idleness_weight > 0:  # part of the policy its weights were trained for
            meta["trained_idleness_weight"] = self.cfg.idleness_weight
        state = {"config": asdict(self.cfg), "target": self.target.state_dict(),
                 "optimizer": self.opt.state_dict(), "generator": self.gen.get_state(),
                 "update": self.update_index, "episodes": self.episodes_done,
                 "wall_s": self.wall_s, "ent_coef": self.ent_coef, "history": self.history,
                 "map_digest": self._map_digest()}
        save_checkpoint(path, self.net, meta, state)

    # -- acting --------------------------------------------------------------------------------
    def act(self, inp_np, ctx=None):
        """Sample one action per decision of a batch; their log-probabilities and values.

        Through the numpy mirror of the network (fast_forward.py) with the current weights: a
        rollout asks for about 16 decisions at a time, and the torch forward, mostly
        per-operator dispatch at that size, was two thirds of a rollout
        (benchmarks/bench_rollout.py). Its numbers equal the torch network's to float rounding
        (log-probabilities within ~2e-6), which the update's ratios do not notice."""
        fast, ctx = self._numpy_net(), ctx or self.ctx
        h = fast.encode(inp_np.x, ctx.gat_idx, ctx.gat_mask)
        logits = fast.logits(h, inp_np.own, inp_np.buf_target, inp_np.buf_feat, inp_np.buf_len,
                             ctx.nbr_idx, ctx.nbr_mask)
        value = fast.value(h, inp_np.own, inp_np.time)
        if self.cfg.idleness_weight > 0:
            logits = logits + self._prior(inp_np, ctx)
        z = logits - logits.max(-1, keepdims=True)  # every robot has a neighbour: max finite
        logp_all = z - np.log(np.exp(z).sum(-1, keepdims=True))
        probs = torch.from_numpy(np.exp(logp_all))
        slot = torch.multinomial(probs, 1, generator=self.gen).squeeze(-1).numpy()
        logp = logp_all[np.arange(len(slot)), slot]
        return slot, logp.astype(np.float32), value.astype(np.float32)

    def _prior(self, inp_np, ctx) -> np.ndarray:
        """The idleness prior of a batch of decisions from their inputs (the features' idleness
        column is I(v) / R already)."""
        return idleness_prior(ctx, inp_np.own, inp_np.x[:, :, 2], self.cfg.idleness_weight, 1.0)

    def _numpy_net(self) -> NumpyGatMat:
        """The numpy mirror of the current weights, rebuilt after any change to them (an
        optimiser step, a resume, a test's edit: each bumps the changed tensor's version)."""
        version = tuple(p._version for p in self._params)
        if self._fast is None or self._fast[0] != version:
            self._fast = (version, NumpyGatMat.from_net(self.net))
        return self._fast[1]

    def collect(self) -> list["RolloutPart"]:
        """One rollout: a part per (map, team) group of this batch's episodes (one part when
        every episode runs the one map)."""
        base = 1_000_000 + 100_003 * self.cfg.seed + self.episodes_done
        seeds = [base + k for k in range(self.cfg.num_envs)]
        weights = None
        if self.cfg.weight_conditioned:  # drawn from the episode count: a resume draws the same
            weights = np.random.default_rng([self.cfg.seed, self.episodes_done]).uniform(
                self.cfg.hg_weight, self.cfg.hg_weight_max, self.cfg.num_envs)
        self.net.eval()
        # numpy's BLAS on one thread: at 16 decisions a call a second thread gains nothing and
        # spins on the core that a second training (or torch) is using
        with threadpool_limits(limits=1, user_api="blas"):
            if not self.in_progress:
                self.batch, self.chunk = self._start(seeds, weights), 0
            self.chunk += 1
            stop = self.chunk * self.cfg.rollout_steps if self.chunked else self.cfg.steps
            parts = []
            for env, batch, label in self.batch:
                ctx = env.ctx
                ro = env.run_until(batch, stop, lambda inp, ctx=ctx: self.act(inp, ctx))
                graph = self.graph if self.dist is None else GraphTensors.from_context(ctx)
                # the update's prior, from the inputs the rollout keeps (act's is not kept)
                prior = self._prior(ro.inputs, ctx) if self.cfg.idleness_weight > 0 else None
                parts.append(RolloutPart(label, ctx.time_scale, graph, ro, prior))
            return parts

    def _start(self, seeds, weights) -> list:
        """The batch's episodes at t = 0, grouped by (map, team) in the order of first draw."""
        if self.dist is None:
            return [(self.env, self.env.start(seeds, weights), self.map.name)]
        groups: dict[tuple[int, int], list[int]] = {}
        # episode i runs draw i // envs_per_map: batches start at multiples of num_envs, which
        # envs_per_map divides, so a resume groups the episodes as an unbroken training did
        g = self.cfg.envs_per_map
        draws = [self.dist.draw((self.episodes_done + k) // g) for k in range(len(seeds))]
        for k, d in enumerate(draws):
            groups.setdefault((id(d.map), d.robots), []).append(k)
        out = []
        for ks in groups.values():
            d = draws[ks[0]]
            env = self._env(d.map, d.robots)
            out.append((env, env.start([seeds[k] for k in ks],
                                       None if weights is None else weights[ks]), d.label))
        return out

    @property
    def chunked(self) -> bool:
        return 0 < self.cfg.rollout_steps < self.cfg.steps

    @property
    def in_progress(self) -> bool:
        """Episodes are half run: the trainer stops and saves only between episodes, so a
        resumed training equals an unbroken one."""
        return self.batch is not None and not all(b.done for _, b, _ in self.batch)

    def updates_per_batch(self) -> int:
        return math.ceil(self.cfg.steps / self.cfg.rollout_steps) if self.chunked else 1

    # -- learning ------------------------------------------------------------------------------
    @torch.inference_mode()
    def _target_values(self, inp: InputTensors, graph: GraphTensors) -> np.ndarray:
        out = []
        n = inp.x.shape[0]
        for s in range(0, n, 4096):
            sub = inp.index(slice(s, s + 4096))
            h = self.target.encode(sub.x, graph)
            out.append(self.target.value(h, sub.own, sub.time))
        return torch.cat(out).numpy().astype(np.float64)

    def update(self, parts: list["RolloutPart"]) -> dict:
        cfg = self.cfg
        inps = [InputTensors.from_numpy(p.rollout.inputs) for p in parts]
        # each part's targets over its own robots' chains, then all parts end to end
        targets = [semi_mdp_targets(p.rollout, p.rollout.value.astype(np.float64),
                                    self._target_values(inp, p.graph), cfg.gamma, cfg.gae_lambda)
                   for p, inp in zip(parts, inps)]
        adv, y, valid = (np.concatenate([t[k] for t in targets]) for k in range(3))
        v_old = np.concatenate([p.rollout.value for p in parts]).astype(np.float64)
        starts = np.cumsum([0] + [len(p.rollout) for p in parts])
        idx = np.flatnonzero(valid)
        adv_t = torch.from_numpy(adv.astype(np.float32))
        y_t = torch.from_numpy(y.astype(np.float32))
        act_t = torch.from_numpy(np.concatenate([p.rollout.action for p in parts]))
        logp_old = torch.from_numpy(np.concatenate([p.rollout.logp for p in parts]))
        priors = [None if p.logit_prior is None else torch.from_numpy(p.logit_prior)
                  for p in parts]
        self.net.train()
        stats = {"policy_loss": [], "value_loss": [], "policy_entropy": [], "approx_kl": [],
                 "clip_fraction": []}
        rng = np.random.default_rng([cfg.seed, self.update_index])
        mb_size = max(1, math.ceil(len(idx) / cfg.minibatches))
        for _ in range(cfg.update_epochs):
            perm = rng.permutation(idx)
            for s in range(0, len(perm), mb_size):
                mb_np = perm[s:s + mb_size]
                # one forward per map (a pass shares one graph), the loss over them all
                part_of = np.searchsorted(starts, mb_np, side="right") - 1
                by_part = [(k, mb_np[part_of == k]) for k in range(len(parts))]
                by_part = [(k, rows) for k, rows in by_part if len(rows)]
                mb = torch.from_numpy(np.concatenate([rows for _, rows in by_part]))
                new_logp, value, ent = [], [], []
                for k, rows in by_part:
                    local = torch.from_numpy(rows - starts[k])
                    logits, v = self.net(inps[k].index(local), parts[k].graph)
                    if priors[k] is not None:  # the policy the rollout sampled from
                        logits = logits + priors[k][local]
                    logp_all = torch.log_softmax(logits, -1)
                    new_logp.append(logp_all.gather(1, act_t[rows][:, None]).squeeze(-1))
                    value.append(v)
                    ent.append(masked_entropy(logits))
                new_logp, value, ent = torch.cat(new_logp), torch.cat(value), torch.cat(ent).mean()
                log_ratio = new_logp - logp_old[mb]
                ratio = log_ratio.exp()
                a = adv_t[mb]
                if cfg.norm_adv and len(mb) > 1:
                    a = (a - a.mean()) / (a.std() + 1e-8)
                pg_loss = torch.max(-a * ratio,
                                    -a * ratio.clamp(1 - cfg.clip_coef, 1 + cfg.clip_coef)).mean()
                v_loss = 0.5 * F.mse_loss(value, y_t[mb])
                loss = pg_loss + cfg.vf_coef * v_loss - self.ent_coef * ent
                self.opt.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(self.net.parameters(), cfg.max_grad_norm)
                self.opt.step()
                with torch.no_grad():
                    stats["policy_loss"].append(pg_loss.item())
                    stats["value_loss"].append(v_loss.item())
                    stats["policy_entropy"].append(ent.item())
                    stats["approx_kl"].append(((ratio - 1) - log_ratio).mean().item())
                    stats["clip_fraction"].append(((ratio - 1).abs() > cfg.clip_coef).float().mean().item())
        with torch.no_grad():  # target critic: Polyak average
            for pt, p in zip(self.target.parameters(), self.net.parameters()):
                pt.mul_(1 - cfg.target_tau).add_(p, alpha=cfg.target_tau)
        var_y = float(np.var(y[idx]))
        ev = float("nan") if var_y == 0 else 1.0 - float(np.var(y[idx] - v_old[idx])) / var_y
        out = {k: float(np.mean(v)) for k, v in stats.items()}
        out["explained_variance"] = ev
        out["ent_coef"] = self.ent_coef
        if cfg.target_entropy > 0:
            self.ent_coef = adapt_ent_coef(self.ent_coef, out["policy_entropy"], cfg)
        return out

    @property
    def log_columns(self) -> tuple[str, ...]:
        """The log's columns: with a distribution, also the mean AGI of each family's episodes
        and that AGI over their maps' ideal revisit intervals (comparable across sizes)."""
        if not self.labels:
            return LOG_COLUMNS
        extra = ["agi_norm"]
        for label in self.labels:
            extra += [f"agi:{label}", f"agi_norm:{label}"]
        return LOG_COLUMNS + tuple(extra)

    def _family_stats(self, parts: list[RolloutPart]) -> dict:
        if not self.labels:
            return {}
        agi: dict[str, list[float]] = {k: [] for k in self.labels}
        norm: dict[str, list[float]] = {k: [] for k in self.labels}
        for p in parts:
            for m in p.rollout.episodes:
                agi[p.label].append(m.agi)
                norm[p.label].append(m.agi / p.time_scale)
        out = {"agi_norm": (float(np.mean(sum(norm.values(), []))) if any(norm.values())
                            else math.nan)}
        for k in self.labels:
            out[f"agi:{k}"] = float(np.mean(agi[k])) if agi[k] else math.nan
            out[f"agi_norm:{k}"] = float(np.mean(norm[k])) if norm[k] else math.nan
        return out

    def train(self, out_path, progress: bool = True, save_every: int = 10, log=None,
              meta: dict | None = None) -> dict:
        """Train until `episodes` episodes; writes MODEL.pt, MODEL.csv, MODEL.png beside it.
        Every save, the periodic ones too, carries `meta` (the command and stored defaults), so
        that a checkpoint an interruption leaves behind records them as the final one would.

        The log and the curve are written with each checkpoint, from the history it holds, so
        after an interruption they describe exactly the updates the checkpoint has (a resume
        rewrites them from it before its first update). Weights that stop being finite end the
        training with TrainingDiverged before anything of that update is saved."""
        from tqdm import tqdm

        cfg = self.cfg
        out_path = Path(out_path)
        tb = _tensorboard(out_path.with_suffix(".tb"))
        batches = math.ceil(cfg.episodes / cfg.num_envs)
        total_updates = batches * self.updates_per_batch()
        episodes = batches * cfg.num_envs  # --episodes rounded up to whole batches
        bar = tqdm(total=episodes, initial=min(self.episodes_done, episodes), unit="ep",
                   desc="train", disable=not progress, file=sys.stderr, dynamic_ncols=True)
        if self.history:  # resumed: the log of the checkpoint's updates, none after them
            self._write_log(out_path)
        try:
            last_save = self.update_index
            while self.episodes_done < cfg.episodes or self.in_progress:
                raise_if_interrupted()  # a Ctrl-C that Python dropped (cli.raise_if_interrupted)
                if not self.in_progress:
                    if budget_spent(self.wall_s, last_batch_seconds(
                            self.history, self.updates_per_batch()), cfg.max_minutes):
                        break  # the checkpoint records the episodes done
                    if 0 < cfg.stop_after <= self.episodes_done:
                        break
                start = time.perf_counter()
                if cfg.anneal_lr:
                    frac = 1.0 - self.update_index / max(total_updates, 1)
                    for g in self.opt.param_groups:
                        g["lr"] = cfg.lr * max(frac, 0.05)
                parts = self.collect()
                t_roll = time.perf_counter()
                stats = self.update(parts)
                t_upd = time.perf_counter()
                bad = non_finite_weights(self.net.state_dict())
                if bad:
                    raise TrainingDiverged(
                        f"training diverged at update {self.update_index + 1}: the network's "
                        f"weights are no longer finite ({bad[0]}); nothing of it was saved "
                        f"(try a lower --lr)")
                self.update_index += 1
                # none finished in a rollout from the middle of the episodes
                finished = [m for p in parts for m in p.rollout.episodes]
                self.episodes_done += len(finished)
                self.wall_s += t_upd - start
                row = {"update": self.update_index, "episodes": self.episodes_done,
                       "wall_s": round(self.wall_s, 2), "lr": self.opt.param_groups[0]["lr"],
                       "agi": float(np.mean([m.agi for m in finished])) if finished else math.nan,
                       "entropy_hg": (float(np.mean([m.entropy for m in finished]))
                                      if finished else math.nan),
                       **stats, "decisions": sum(len(p.rollout) for p in parts),
                       "rollout_s": round(t_roll - start, 3),
                       "update_s": round(t_upd - t_roll, 3), **self._family_stats(parts)}
                self.history.append(row)
                if tb is not None:
                    for k, v in row.items():
                        if k not in ("update", "episodes"):
                            tb.add_scalar(k, v, self.episodes_done)
                bar.update(len(finished))
                if finished:
                    families = " ".join(f"{k} {row[f'agi_norm:{k}']:.2f}" for k in self.labels
                                        if math.isfinite(row[f"agi_norm:{k}"]))
                    bar.set_postfix_str(f"AGI {row['agi']:.1f} H_G {row['entropy_hg']:.1f} "
                                        f"ent {row['policy_entropy']:.3f}"
                                        + (f" | AGI/R {families}" if families else ""))
                if log is not None:
                    log(row)
                if self.update_index - last_save >= save_every and not self.in_progress:
                    self.save(out_path, meta)
                    self._write_log(out_path)
                    last_save = self.update_index
        finally:
            bar.close()
            if tb is not None:
                tb.close()
        self.save(out_path, meta)
        self._write_log(out_path)
        finished = [r for r in self.history if math.isfinite(r["agi"])]
        return finished[-1] if finished else {}

    def _write_log(self, out_path: Path) -> None:
        """MODEL.csv (one row per update of the history) and MODEL.png (its learning curve),
        each written whole: complete or not at all."""
        def write(tmp):
            with open(tmp, "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=self.log_columns, extrasaction="ignore")
                w.writeheader()
                w.writerows(self.history)

        write_atomically(out_path.with_suffix(".csv"), write)
        plot_learning_curve(self.history, out_path.with_suffix(".png"), self.cfg.describe(),
                            self.labels)


class TrainingDiverged(ValueError):
    """The weights stopped being finite (a learning rate too high, or a bad start)."""


def _tensorboard(logdir: Path):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except Exception:  # tensorboard not installed: CSV + PNG only
        return None
    return SummaryWriter(str(logdir))


def plot_learning_curve(history: list[dict], path, title: str, families=()) -> None:
    """AGI, H_G and policy entropy over episodes; with families, the first panel shows each
    family's AGI over its maps' ideal revisit intervals instead of the AGI."""
    if not history:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    first = ("agi", "AGI (training episodes)")
    if families:
        first = ("agi_norm", "AGI / ideal revisit interval, per family")
    for ax, key, label in zip(axes, (first[0], "entropy_hg", "policy_entropy"),
                              (first[1], "H_G (training episodes)", "policy entropy (nats)")):
        for fam in (families if key == "agi_norm" else (None,)):
            k = key if fam is None else f"agi_norm:{fam}"
            rows = [r for r in history if math.isfinite(r.get(k, math.nan))]  # where episodes ended
            ax.plot([r["episodes"] for r in rows], [r[k] for r in rows], linewidth=1, label=fam)
        if key == "agi_norm":
            ax.legend(fontsize=7)
        ax.set_xlabel("episodes")
        ax.set_title(label, fontsize=10)
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    tmp = f"{path}.tmp.png"
    fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    os.replace(tmp, path)
