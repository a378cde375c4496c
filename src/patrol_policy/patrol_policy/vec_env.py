"""Many engines at once, one batched network call per buffer position.

Each engine runs the engine's own decision-round semantics (`Engine.deciding`,
`travelling_buffer`, `order.arrange`, `assign`, `advance`; DESIGN.md §4): the buffer starts
with the travelling robots, then the deciding robots join in the engine's order, each seeing
the buffer so far. Across engines the k-th deciding robot of every current round is decided in
one forward pass, so a rollout of E episodes costs about (rounds × robots per round) passes of
batch E instead of E times as many single ones.

Rewards (semi-MDP, per robot): robot n's transition runs from one of its decisions to its next
one; its reward is the discounted sum of r(t) = -IGI(t) · reward_scale over the steps in
between. The engine jumps over quiet steps, so each jump's sum is computed in closed form
(`discounted_igi_sum`) from the idleness before and after it.

Optional interval-surprise bonus (`hg_bonus` > 0, off by default): H_G is the entropy of each
node's binned revisit intervals, so a visit whose interval falls in a bin that node has seldom
seen this episode earns the robot that made it hg_bonus · (1 − γ) · (−ln p̂), p̂ = (count of
that bin + 1) / (visits so far + 10). It rewards spreading the intervals, which the −IGI reward
alone never does; its mean is positive, so it also pays for visiting often.

Optional H_G reward (`hg_weight` = λ > 0, off by default): each visit that changes its node's
H(v) by ΔH (`IdlenessTracker.node_entropy`, the metrics module's own term) earns the robot(s)
that made it λ · reward_scale · steps · ΔH. Those increments add up to the episode's H_G
exactly, so the undiscounted return of an episode is reward_scale · steps · (λ · H_G − AGI)
(up to the open intervals at the end): λ is the AGI a nat of H_G is worth.

`hg_credit` = "steady" weighs each increment by the time t of the visit instead of the horizon
T: λ · reward_scale · t · ΔH. Why: ΔH = (s − H)/n, s the visit's increment of n·H (its
surprisal), n the node's intervals so far, so the telescoped reward T · ΔH credits an early
visit T/n times its surprisal, hundreds of times a late one's, although every visit moves the
final H(v) by (s_final − H_final)/n_T alike. t · ΔH = (t/n) · (s − H) is that marginal effect
with t/n ≈ T/n_T (the node's mean interval so far) and the surprisal under the histogram so
far: the same weight for early and late visits, so the critic sees rewards of one scale all
episode long, whatever its length. The increments no longer add up to H_G.

λ may differ per episode (`start(seeds, hg_weights)`): a weight-conditioned network
(`weight_input`) then reads its episode's λ as one more input column (features.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from patrol_sim.engine import Engine
from patrol_sim.maps import PatrolMap
from patrol_sim.metrics import Metrics
from patrol_sim.rewards import discounted_igi_sum, entropy_gains, visited_nodes

from patrol_policy.features import (DecisionInputs, VisitMemory, decision_inputs, map_context,
                                    uses_memory)


HG_CREDITS = ("telescoped", "steady")  # how the H_G reward credits a visit (module docstring)


@dataclass
class Rollout:
    """Decisions of a batch of episodes, in collection order."""

    inputs: DecisionInputs
    action: np.ndarray  # (n,) neighbour slot chosen
    logp: np.ndarray  # (n,) log-probability of it under the collecting policy
    value: np.ndarray  # (n,) V(o) of the collecting critic
    nxt: np.ndarray  # (n,) index of the same robot's next decision, -1 if none before T
    seg_return: np.ndarray  # (n,) discounted reward until that next decision
    seg_steps: np.ndarray  # (n,) steps until that next decision
    episodes: list[Metrics] = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.action.shape[0])


@dataclass
class EpisodeBatch:
    """The state of episodes run on by `VecPatrolEnv.run_until`: engines, each robot's reward
    accumulated since its last decision, the H_G-reward bookkeeping and the visit memories."""

    engines: list[Engine]
    acc_g: np.ndarray  # (E, N) discounted reward since each robot's last decision
    acc_steps: np.ndarray  # (E, N) steps since then
    bins: list[dict]  # (node, interval bin) -> visits, for hg_bonus
    node_h: np.ndarray  # (E, M) H(v) so far, for hg_weight
    memory: list[list[VisitMemory]] | None
    hg_weight: np.ndarray  # (E,) λ of each episode

    @property
    def done(self) -> bool:
        return all(eng.done for eng in self.engines)


class VecPatrolEnv:
    def __init__(self, patrol_map: PatrolMap, robots: int, steps: int, feature_set: str,
                 gamma: float, reward_scale: float, order: str = "id", hg_bonus: float = 0.0,
                 hg_weight: float = 0.0, hg_credit: str = "telescoped", weight_input: bool = False):
        if hg_credit not in HG_CREDITS:
            raise ValueError(f"hg_credit must be one of {', '.join(HG_CREDITS)} (got {hg_credit!r})")
        self.map = patrol_map
        self.robots = robots
        self.steps = steps
        self.feature_set = feature_set
        self.gamma = gamma
        self.reward_scale = reward_scale
        self.order = order
        self.hg_bonus = float(hg_bonus)
        self.hg_weight = float(hg_weight)
        self.hg_credit = hg_credit
        self.weight_input = weight_input  # the network reads each episode's λ
        self.ctx = map_context(patrol_map, robots)

    def run(self, seeds, act, hg_weights=None) -> Rollout:
        """One episode per seed, all at once. `act(DecisionInputs) -> (slot, logp, value)`
        arrays of the batch size."""
        return self.run_until(self.start(seeds, hg_weights), self.steps, act)

    def start(self, seeds, hg_weights=None) -> "EpisodeBatch":
        """Episodes in progress, one per seed, at t = 0 (for rollouts shorter than them), with
        λ = `hg_weights[e]` for episode e (default: the env's `hg_weight` for all)."""
        E, N, M = len(seeds), self.robots, self.map.num_patrol
        weights = np.full(E, self.hg_weight) if hg_weights is None else np.asarray(hg_weights, float)
        if weights.shape != (E,) or not np.all(np.isfinite(weights)) or np.any(weights < 0):
            raise ValueError(f"hg_weights must be {E} non-negative numbers, one per seed")
        engines = [Engine(self.map, N, seed=int(s), steps=self.steps, order=self.order)
                   for s in seeds]
        memory = ([[VisitMemory(M) for _ in range(N)] for _ in range(E)]
                  if uses_memory(self.feature_set) else None)  # one per robot, as the plugin
        return EpisodeBatch(engines, np.zeros((E, N)), np.zeros((E, N), dtype=np.int64),
                            [dict() for _ in range(E)], np.zeros((E, M)), memory, weights)

    def run_until(self, batch: "EpisodeBatch", t_stop: int, act) -> Rollout:
        """Run the batch's unfinished episodes on until each reaches t >= t_stop (the end of a
        decision round) or its end. The decisions of this call form the rollout; a robot's
        decision whose successor falls after t_stop has no next decision in it (nxt = -1),
        so it bootstraps its predecessor and is left out of the loss, as at an episode's end."""
        N, gamma = self.robots, self.gamma
        engines, acc_g, acc_steps, memory = batch.engines, batch.acc_g, batch.acc_steps, batch.memory
        E = len(engines)
        last = np.full((E, N), -1, dtype=np.int64)
        parts: list[DecisionInputs] = []
        actions, logps, values = [], [], []
        nxt: list[int] = []
        seg_return: list[float] = []
        seg_steps: list[int] = []
        metrics: list[Metrics | None] = [None] * E
        active = [e for e in range(E) if not engines[e].done and engines[e].t < t_stop]
        count = 0
        while active:
            obs = {e: engines[e].observation() for e in active}
            order = {e: engines[e].order.arrange(engines[e].deciding()) for e in active}
            buffers = {e: engines[e].travelling_buffer() for e in active}
            k = 0
            while True:
                batch_k = [e for e in active if k < len(order[e])]
                if not batch_k:
                    break
                decisions = []
                for e in batch_k:
                    o, r = obs[e], order[e][k]
                    mem = None
                    if memory is not None:
                        mem = memory[e][r]
                        mem.update(o.last_visit)
                    decisions.append((o.idleness, o.robot_node, o.robot_target, o.robot_remaining,
                                      r, buffers[e], mem))
                inp = decision_inputs(self.ctx, self.feature_set, N, decisions,
                                      batch.hg_weight[batch_k] if self.weight_input else None)
                inp.time = np.array([engines[e].t for e in batch_k], dtype=np.float32) / self.steps
                slot, logp, value = act(inp)
                for i, e in enumerate(batch_k):
                    r = order[e][k]
                    target = int(self.ctx.nbr_idx[inp.own[i], slot[i]])
                    engines[e].assign(r, target)
                    buffers[e].append((r, target))
                    prev = last[e, r]
                    if prev >= 0:
                        nxt[prev] = count
                        seg_return[prev] = acc_g[e, r]
                        seg_steps[prev] = int(acc_steps[e, r])
                    acc_g[e, r] = 0.0
                    acc_steps[e, r] = 0
                    last[e, r] = count
                    nxt.append(-1)
                    seg_return.append(0.0)
                    seg_steps.append(0)
                    count += 1
                parts.append(inp)
                actions.append(np.asarray(slot))
                logps.append(np.asarray(logp))
                values.append(np.asarray(value))
                k += 1
            still = []
            for e in active:
                eng = engines[e]
                t0 = eng.t
                idle0 = t0 - eng.tracker.last_visit
                arrived = eng.advance()
                delta = eng.t - t0
                if delta > 0:
                    g = -self.reward_scale * discounted_igi_sum(idle0, eng.t - eng.tracker.last_visit,
                                                                delta, gamma)
                    acc_g[e] += (gamma ** acc_steps[e]) * g
                    acc_steps[e] += delta
                if self.hg_bonus > 0 and delta > 0:
                    self._surprise_bonus(eng, arrived, idle0, delta, batch.bins[e], acc_g[e],
                                         acc_steps[e])
                if batch.hg_weight[e] > 0 and delta > 0:
                    self._entropy_gain(eng, arrived, batch.node_h[e], acc_g[e], acc_steps[e],
                                       batch.hg_weight[e])
                if arrived and not eng.done:
                    if eng.t < t_stop:
                        still.append(e)
                else:  # advance() returns no robot only at T
                    metrics[e] = eng.metrics()
            active = still
        return self._rollout(parts, actions, logps, values, nxt, seg_return, seg_steps, metrics)

    def _surprise_bonus(self, eng, arrived, idle0, delta, bins, acc_g, acc_steps) -> None:
        for v, robots in visited_nodes(eng, arrived).items():
            r = robots[0]  # the first robot to arrive gets the whole bonus
            b = int(idle0[v] + delta) // eng.tracker.bin_width
            n = bins.get((v, -1), 0)
            c = bins.get((v, b), 0)
            bins[(v, -1)] = n + 1
            bins[(v, b)] = c + 1
            surprise = -np.log((c + 1.0) / (n + 10.0))
            # at the last step of this robot's segment (acc_steps already includes it)
            acc_g[r] += self.gamma ** (acc_steps[r] - 1) * self.hg_bonus * (1.0 - self.gamma) * surprise

    def _entropy_gain(self, eng, arrived, node_h, acc_g, acc_steps, hg_weight) -> None:
        horizon = self.steps if self.hg_credit == "telescoped" else eng.t
        scale = hg_weight * self.reward_scale * horizon
        for r, gain in entropy_gains(eng, arrived, node_h, scale).items():
            # at the last step of the robot's segment (acc_steps includes it)
            acc_g[r] += self.gamma ** (acc_steps[r] - 1) * gain

    @staticmethod
    def _rollout(parts, actions, logps, values, nxt, seg_return, seg_steps, metrics) -> Rollout:
        inputs = DecisionInputs(
            np.concatenate([p.x for p in parts]), np.concatenate([p.own for p in parts]),
            np.concatenate([p.buf_target for p in parts]), np.concatenate([p.buf_feat for p in parts]),
            np.concatenate([p.buf_len for p in parts]), np.concatenate([p.time for p in parts]))
        return Rollout(inputs, np.concatenate(actions).astype(np.int64),
                       np.concatenate(logps).astype(np.float32),
                       np.concatenate(values).astype(np.float32), np.asarray(nxt, dtype=np.int64),
                       np.asarray(seg_return, dtype=np.float64),
                       np.asarray(seg_steps, dtype=np.int64), [m for m in metrics if m is not None])
