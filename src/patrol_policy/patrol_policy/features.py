"""Observation -> network inputs, for one decision or a batch of them.

One decision of robot n is described by
- node features x (M, F): the paper's o^{nm} = (x_m, y_m, idleness(v_m), X^n, Y^n), plus, with
  the `extended` feature set, (travel time robot -> m, soonest arrival of another robot at m);
- the robot's node l (its action set is the action-graph neighbours of l);
- the action buffer so far as tokens (target node, remaining travel time, travelling flag).

Scales (documented, map-derived, no learned size depends on M or N):
- coordinates: (xy - min) / largest extent of the map, so they lie in [0, 1];
- idleness and travel times: divided by the ideal revisit interval, lap / N, where lap is the
  length of the shared closed walk (`patrol_sim.tour.ideal_revisit_interval`); values near 1
  mean "about as long as an ideal team takes to come back";
- ETA of other robots is capped at ETA_CAP intervals (also when there is no other robot).

The `history` feature set adds, per node m, what visiting m next would do to H(v_m) (H_G's term
of m, DESIGN.md §5): with the interval Δ = idleness(m) + travel time robot -> m, it is
(n + 1) · (H(m) with Δ added − H(m)) / HISTORY_SCALE, n = the intervals m has had. A robot
cannot see the intervals, only last visits, so each robot keeps a `VisitMemory`: at each of
its decisions, every node whose last visit moved since the robot's previous decision adds one
interval (two visits of a node between two decisions of one robot count as one). The memory
lives with the robot's policy instance; training keeps one per robot in the same way.

The other sets extend `history`, per node m (docs/learned.md has the table; docs/experiments.md
what each gave):
- `spread`: H(m) itself / HISTORY_SCALE, how spread m's intervals are so far (low everywhere
  when the team's visits can only fall on a coarse lattice of times: on grid, every robot
  started on one colour, so every interval is a multiple of 18);
- `lookahead`: the same gain for an arrival LOOKAHEAD_OFFSETS steps (one, two and three entropy
  bins) after the soonest one, i.e. whether waiting a little would fill a rarer bin of m;
- `visits`: how far m's visits lag behind the team's average, (mean over nodes of n − n(m)) /
  VISIT_DEFICIT_SCALE clipped to ±VISIT_DEFICIT_CAP, n = the intervals the robot has seen per
  node: a node that keeps coming last, which idleness alone does not show.

A weight-conditioned model (`patrol train --hg-weight-max`) reads one more column after its
feature set's: the λ of the H_G reward (vec_env.py), the same at every node. Each training
episode draws its own λ from a range, so the operating point (how much AGI a nat of H_G is
worth) is a run-time choice, the plugin's `hg_weight`, next to the temperature.

The plugin (one decision) and the vectorised trainer (many) both call `decision_inputs`, so a
model sees the same numbers in `patrol eval`, in training and in ROS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from patrol_sim.maps import PatrolMap
from patrol_sim.tour import ideal_revisit_interval

FEATURE_SETS = {"paper": 5, "extended": 7, "history": 8, "spread": 9, "lookahead": 11, "visits": 9}
ETA_CAP = 3.0
HISTORY_BIN = 10  # the default entropy bin (DESIGN.md §5)
HISTORY_SCALE = 4.0
LOOKAHEAD_OFFSETS = (10, 20, 30)  # steps after the soonest arrival (`lookahead`)
VISIT_DEFICIT_SCALE = 2.0  # visits behind the mean per unit of the `visits` column
VISIT_DEFICIT_CAP = 3.0


class VisitMemory:
    """One robot's record of the revisit intervals it has seen, binned as H_G bins them."""

    def __init__(self, num_nodes: int, bin_width: int = HISTORY_BIN):
        self.bin_width = bin_width
        self.seen = np.zeros(num_nodes, dtype=np.int64)  # last visit time seen per node
        self.counts = np.zeros((num_nodes, 64), dtype=np.int64)  # intervals per (node, bin)
        self.n = np.zeros(num_nodes, dtype=np.int64)
        self.clogc = np.zeros(num_nodes)  # Σ_b c ln c per node
        self._nodes = np.arange(num_nodes)
        # (n + 1) ln(n + 1) − Σ c ln c − (n + 1) H(v) per node: the gains' part that only an
        # update changes (0 while a node has no interval)
        self._base = np.zeros(num_nodes)

    def update(self, last_visit) -> None:
        last = np.asarray(last_visit, dtype=np.int64)
        moved = np.nonzero(last > self.seen)[0]
        for v in moved:
            b = int(last[v] - self.seen[v]) // self.bin_width
            if b >= self.counts.shape[1]:
                grow = max(b + 1, 2 * self.counts.shape[1]) - self.counts.shape[1]
                self.counts = np.pad(self.counts, ((0, 0), (0, grow)))
            c = int(self.counts[v, b])
            self.clogc[v] += (c + 1) * np.log(c + 1) - (c * np.log(c) if c else 0.0)
            self.counts[v, b] = c + 1
            self.n[v] += 1
            n, clogc = int(self.n[v]), float(self.clogc[v])
            h = math.log(n) - clogc / n if n >= 2 else 0.0
            self._base[v] = (n + 1) * math.log(n + 1) - clogc - (n + 1) * h
            if c + 2 >= _bin_gain.shape[0]:
                _grow_bin_gain(c + 2)
        self.seen[moved] = last[moved]

    def entropy(self) -> np.ndarray:
        """H(v) of the intervals seen so far at every node (0 with fewer than two)."""
        n = self.n.astype(np.float64)
        return np.where(n >= 2, np.log(np.maximum(n, 1)) - self.clogc / np.maximum(n, 1), 0.0)

    def visit_deficit(self) -> np.ndarray:
        """How many intervals each node has had fewer than the mean over nodes."""
        return self.n.mean() - self.n

    def gains(self, intervals: np.ndarray) -> np.ndarray:
        """(n + 1) · ΔH(v) for one more interval `intervals[..., v]` at every node v (any
        leading axes: several candidate intervals per node at once).

        With c the count of the interval's bin, (n + 1) · H(v) after it is
        (n + 1) ln(n + 1) − Σ c ln c − f(c), f(c) = (c + 1) ln(c + 1) − c ln c. Everything but
        f(c) is kept per node and refreshed only for the nodes an update moves: a rollout asks
        every robot's memory for its gains at every decision."""
        b = np.asarray(intervals, dtype=np.int64) // self.bin_width
        width = self.counts.shape[1]
        # a bin beyond the table is still empty
        c = np.where(b < width, self.counts[self._nodes, np.minimum(b, width - 1)], 0)
        return self._base - _bin_gain[c]


def _bin_gains(size: int) -> np.ndarray:
    """f(c) = (c + 1) ln(c + 1) − c ln c for c = 0 .. size − 1: how much one more interval in a
    bin that has c raises Σ c ln c."""
    c = np.arange(size, dtype=np.float64)
    return (c + 1) * np.log(c + 1) - c * np.log(np.maximum(c, 1))


_bin_gain = _bin_gains(256)  # grown by `VisitMemory.update` when a bin's count outgrows it


def _grow_bin_gain(top: int) -> None:
    global _bin_gain
    _bin_gain = _bin_gains(2 * top)


def uses_memory(feature_set: str) -> bool:
    """Whether a feature set needs each robot's `VisitMemory` (history, spread, lookahead,
    visits)."""
    return FEATURE_SETS[feature_set] >= 8


def check_feature_set(name: str) -> str:
    if name not in FEATURE_SETS:
        raise ValueError(f"unknown feature set '{name}' (known: {', '.join(FEATURE_SETS)})")
    return name


@dataclass(frozen=True)
class MapContext:
    """Per (map, team size) constants shared by every decision."""

    num_patrol: int
    coords: np.ndarray  # (M, 2) normalised to [0, 1]
    time_scale: float  # ideal revisit interval lap / N, in steps
    dist: np.ndarray  # (M, M) shortest travel times / time_scale
    nbr_idx: np.ndarray  # (M, D) neighbour patrol indices, padded with 0
    nbr_mask: np.ndarray  # (M, D) True where nbr_idx is a real neighbour
    nbr_travel: np.ndarray  # (M, D) travel time of the action edge (steps), 0 where padded
    gat_idx: np.ndarray  # (M, D + 1) the node itself then its neighbours (GAT attention set)
    gat_mask: np.ndarray  # (M, D + 1)


_contexts: dict[tuple[int, int], tuple[PatrolMap, MapContext]] = {}


def map_context(m: PatrolMap, robots: int) -> MapContext:
    """Cached per map object (PatrolMap is not hashable; the cache keeps the map alive so the
    id is not reused)."""
    key = (id(m), int(robots))
    hit = _contexts.get(key)
    if hit is None or hit[0] is not m:
        if len(_contexts) > 64:
            _contexts.clear()
        hit = _contexts[key] = (m, _build_context(m, int(robots)))
    return hit[1]


def _build_context(m: PatrolMap, robots: int) -> MapContext:
    M = m.num_patrol
    xy = np.asarray(m.coords, dtype=np.float64)
    lo = xy.min(axis=0)
    extent = float(max((xy.max(axis=0) - lo).max(), 1e-9))
    coords = ((xy - lo) / extent).astype(np.float32)
    scale = ideal_revisit_interval(m, robots)
    D = max(len(n) for n in m.neighbours)
    nbr_idx = np.zeros((M, D), dtype=np.int64)
    nbr_mask = np.zeros((M, D), dtype=bool)
    nbr_travel = np.zeros((M, D), dtype=np.int64)
    for u in range(M):
        k = len(m.neighbours[u])
        nbr_idx[u, :k] = m.neighbours[u]
        nbr_mask[u, :k] = True
        nbr_travel[u, :k] = m.travel[u]
    gat_idx = np.concatenate([np.arange(M)[:, None], nbr_idx], axis=1)
    gat_mask = np.concatenate([np.ones((M, 1), dtype=bool), nbr_mask], axis=1)
    return MapContext(M, coords, float(scale), (np.asarray(m.distances, dtype=np.float64) / scale),
                      nbr_idx, nbr_mask, nbr_travel, gat_idx, gat_mask)


@dataclass
class DecisionInputs:
    """A batch of B decisions (numpy; `network.to_tensors` makes torch tensors of it)."""

    x: np.ndarray  # (B, M, F) float32
    own: np.ndarray  # (B,) int64 robot's node
    buf_target: np.ndarray  # (B, L) int64 target of buffer entry, 0 where padded
    buf_feat: np.ndarray  # (B, L, 2) float32 (remaining / scale, travelling flag)
    buf_len: np.ndarray  # (B,) int64 number of valid buffer entries
    time: np.ndarray | None = None  # (B,) float32 t / episode steps: only a critic with
    # `critic_time` reads it, and only the trainer sets it (a policy never needs the critic)


def buffer_length(robots: int) -> int:
    """Padded buffer length: a robot sees at most the other N - 1 robots (at least 1 slot)."""
    return max(1, robots - 1)


def decision_inputs(ctx: MapContext, feature_set: str, robots: int, decisions,
                    hg_weight=None) -> DecisionInputs:
    """Inputs for a list of decisions, each `(idleness, robot_node, robot_target,
    robot_remaining, robot, buffer[, memory])` as seen by `Policy.decide` (Observation fields,
    the robot id, the action buffer so far and, for the `history`, `spread`, `lookahead` and
    `visits` sets, the robot's `VisitMemory`, already updated with this observation).
    `hg_weight` (a number or one per decision) is the λ column of a weight-conditioned model;
    None for other models."""
    B, M, L = len(decisions), ctx.num_patrol, buffer_length(robots)
    F = FEATURE_SETS[feature_set]
    x = np.empty((B, M, F + (hg_weight is not None)), dtype=np.float32)
    if hg_weight is not None:
        x[:, :, F] = np.broadcast_to(np.asarray(hg_weight, dtype=np.float32), (B,))[:, None]
    own = np.empty(B, dtype=np.int64)
    buf_target = np.zeros((B, L), dtype=np.int64)
    buf_feat = np.zeros((B, L, 2), dtype=np.float32)
    buf_len = np.zeros(B, dtype=np.int64)
    x[:, :, 0:2] = ctx.coords
    scale = ctx.time_scale
    for b, decision in enumerate(decisions):
        idleness, robot_node, robot_target, robot_remaining, robot, buffer = decision[:6]
        l = int(robot_node[robot])
        own[b] = l
        x[b, :, 2] = np.asarray(idleness, dtype=np.float32) / scale
        x[b, :, 3:5] = ctx.coords[l]
        in_buffer = {}
        k = 0
        for r, g in buffer:
            if r == robot:
                continue
            travelling = robot_target[r] >= 0
            if travelling:
                rem = float(robot_remaining[r])
            else:  # decided earlier in this round: it has the whole action edge ahead of it
                u = int(robot_node[r])
                rem = float(ctx.nbr_travel[u][ctx.nbr_idx[u] == g][0])
            in_buffer[r] = (int(g), float(rem))
            if k < L:
                buf_target[b, k] = int(g)
                buf_feat[b, k, 0] = rem / scale
                buf_feat[b, k, 1] = 1.0 if travelling else 0.0
                k += 1
        buf_len[b] = k
        if F > 5:
            x[b, :, 5] = ctx.dist[l]
            eta = np.full(M, ETA_CAP, dtype=np.float64)
            for r in range(len(robot_node)):
                if r == robot:
                    continue
                if r in in_buffer:
                    g, rem = in_buffer[r]
                    cand = rem / scale + ctx.dist[g]
                elif robot_target[r] >= 0:  # travelling but not in the given buffer
                    cand = robot_remaining[r] / scale + ctx.dist[robot_target[r]]
                else:  # not decided yet: still at its node
                    cand = ctx.dist[robot_node[r]]
                np.minimum(eta, cand, out=eta)
            x[b, :, 6] = np.minimum(eta, ETA_CAP)
        if F > 7:
            arrival = np.asarray(idleness, dtype=np.int64) + np.rint(ctx.dist[l] * scale).astype(np.int64)
            x[b, :, 7] = decision[6].gains(arrival) / HISTORY_SCALE
        if feature_set == "spread":
            x[b, :, 8] = decision[6].entropy() / HISTORY_SCALE
        elif feature_set == "visits":
            x[b, :, 8] = np.clip(decision[6].visit_deficit() / VISIT_DEFICIT_SCALE,
                                 -VISIT_DEFICIT_CAP, VISIT_DEFICIT_CAP)
        elif feature_set == "lookahead":
            later = arrival[None, :] + np.asarray(LOOKAHEAD_OFFSETS)[:, None]
            x[b, :, 8:F] = decision[6].gains(later).T / HISTORY_SCALE
    return DecisionInputs(x, own, buf_target, buf_feat, buf_len)


def idleness_prior(ctx: MapContext, own: np.ndarray, idleness: np.ndarray, weight: float,
                   scale: float) -> np.ndarray:
    """gat_mat's idleness prior (plugin.py): weight · idleness / scale of each neighbour slot of
    each decision's node, (B, D), 0 at padded slots (whose logits are -inf and stay so).
    `idleness` is (B, M): raw idleness with scale = the time scale (the plugin), or the
    features' idleness column, already over the time scale, with scale = 1 (the trainer)."""
    nbrs = ctx.nbr_idx[own]
    prior = weight * np.take_along_axis(idleness, nbrs, axis=1) / scale
    prior[~ctx.nbr_mask[own]] = 0
    return prior


def observation_decision(obs, robot: int, buffer, memory: VisitMemory | None = None):
    """The decision tuple of `decision_inputs` from a `patrol_sim.policy.Observation`."""
    return (obs.idleness, obs.robot_node, obs.robot_target, obs.robot_remaining, robot, buffer,
            memory)
