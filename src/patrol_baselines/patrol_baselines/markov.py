"""`markov`: a random walk on the action graph whose stationary distribution is uniform.

Source: the Metropolis-Hastings construction (Metropolis et al. 1953, Hastings 1970) as used for
robotic surveillance with Markov chains (Patel, Agharkar and Bullo, "Robotic surveillance and
Markov chains with minimal weighted Kemeny constant", IEEE TAC 2015; Duan, George and Bullo,
"Markov chains with maximum return time entropy for robotic surveillance", IEEE TAC 2020).

With the uniform target and the proposal "a uniformly random neighbour", Metropolis-Hastings
gives P(i, j) = min(1/d_i, 1/d_j) for each neighbour j (d the action-graph degree) and keeps the
rest, P(i, i) = 1 - sum_j P(i, j), as a rejection: stay. That matrix is symmetric, hence doubly
stochastic, and its stationary distribution is exactly uniform (`metropolis_hastings_matrix`).

The simulator has no "stay" action, so a rejection cannot be carried out. Two ways are offered:

- `variant=laziness_free`: the laziness-free chain. The MH moves are rescaled
  symmetrically, W(i, j) = x_i P(i, j) x_j, until every row sums to 1 with a zero diagonal
  (symmetric Sinkhorn scaling). W is then symmetric and stochastic, so its stationary
  distribution is still exactly uniform, and no step stays. Such a W exists only when the action
  graph admits it: no walk without stays can visit a dead end as often as its neighbour (every
  visit to the dead end is followed by one to the neighbour, which is also entered from
  elsewhere), nor both sides of a bipartite graph with sides of unequal size uniformly (visits
  alternate sides). Where the scaling does not converge, this variant falls back to `resample`
  and `laziness_free_matrix` says so; `stationary_distribution` gives what the walk then does.
- `variant=resample`: a rejected proposal is drawn again until one is accepted, i.e. the jump
  chain P(i, j) / (1 - P(i, i)). Its stationary distribution is proportional to 1 - P(i, i),
  uniform only on regular graphs.

- `variant=lifted` (default): the laziness-free chain (or its `resample` fallback) lifted to a walk with
  momentum, in the spirit of Diaconis, Holmes and Neal, "Analysis of a nonreversible Markov chain
  sampler" (Ann. Appl. Probab. 2000): the state is the directed edge (previous node, node), and
  the next node is drawn so that the walk rarely goes straight back. The base chain P is
  reversible, so its flow F(i, j) = pi_i P(i, j) is symmetric; at node j the lift draws the next
  node k with probability A_j(i, k) / F(i, j), where A_j is the most spread plan (Sinkhorn
  scaling of the kernel "any k but i", plus a tiny weight on k = i so that it always exists)
  whose row sums are the inflows F(i, j) and column sums the outflows F(j, k). Those are the
  conditions for the edge flow F to stay stationary, so the walk visits nodes exactly as the
  base chain does (uniformly where laziness_free is exact) while going on rather than back:
  through a node of degree 2 it goes straight on, at a dead end it must turn. No walk without
  stays, with momentum or not, can be uniform where laziness_free is not (the two arguments
  above hold for every walk), so the lift changes how the walk moves, not where it spends time.
  Its first move (no previous node yet) is the base chain's.

Reads the map and the robot's own node (and, for `lifted`, the node it came from, kept in the
instance); not the idleness and not the buffer. One action edge per decision, drawn from the
robot's own stream.
"""

from __future__ import annotations

import numpy as np

from patrol_sim.policy import Param, Policy

VARIANTS = ("laziness_free", "resample", "lifted")
# Weight of going straight back in the lift's kernel, next to 1 for every other way: it keeps a
# plan in existence where one inflow exceeds the others together, and costs little backtracking.
_BACKTRACK_WEIGHT = 1e-3
_SCALING_TOL = 1e-12
_SCALING_ITERATIONS = 20000


def metropolis_hastings_matrix(m) -> np.ndarray:
    """(M, M) MH transition matrix for the uniform target, rejections on the diagonal."""
    n = m.num_patrol
    deg = [len(nb) for nb in m.neighbours]
    p = np.zeros((n, n))
    for i, nbrs in enumerate(m.neighbours):
        for j in nbrs:
            p[i, j] = min(1.0 / deg[i], 1.0 / deg[j])
        p[i, i] = 1.0 - p[i].sum()
    return p


def resample_matrix(m) -> np.ndarray:
    """The MH chain with every rejection drawn again: rows of the off-diagonal part, normalised."""
    p = metropolis_hastings_matrix(m)
    np.fill_diagonal(p, 0.0)
    return p / p.sum(axis=1, keepdims=True)


def laziness_free_matrix(m) -> tuple[np.ndarray, bool]:
    """(matrix, exact): the zero-diagonal symmetric stochastic rescaling of the MH moves when the
    map admits one (exact True), else `resample_matrix` (exact False)."""
    base = metropolis_hastings_matrix(m)
    np.fill_diagonal(base, 0.0)
    x = np.ones(len(base))
    for _ in range(_SCALING_ITERATIONS):
        x = np.sqrt(x / (base @ x))
        w = x[:, None] * base * x[None, :]
        if np.abs(w.sum(axis=1) - 1.0).max() < _SCALING_TOL:
            # An edge whose weight vanished in the limit would make the walk reducible.
            if (w[base > 0] > 1e-9).all() and _irreducible(w):
                w = (w + w.T) / 2  # symmetric to the last bit, so uniform is stationary exactly
                return w / w.sum(axis=1, keepdims=True), True
            break
        if not np.isfinite(x).all() or x.min() < 1e-150:
            break
    return resample_matrix(m), False


def _irreducible(w: np.ndarray) -> bool:
    n = len(w)
    seen, stack = {0}, [0]
    while stack:
        i = stack.pop()
        for j in np.nonzero(w[i] > 1e-9)[0]:
            if int(j) not in seen:
                seen.add(int(j))
                stack.append(int(j))
    return len(seen) == n


def transition_matrix(m, variant: str) -> np.ndarray:
    """The walk's matrix for a variant (cached on the map)."""
    cache = m.__dict__.setdefault("_markov_matrices", {})
    if variant not in cache:
        cache[variant] = (laziness_free_matrix(m)[0] if variant == "laziness_free"
                          else resample_matrix(m))
    return cache[variant]


def stationary_distribution(p: np.ndarray) -> np.ndarray:
    """The stationary distribution of an irreducible stochastic matrix (left eigenvector of 1)."""
    n = len(p)
    a = np.vstack([p.T - np.eye(n), np.ones(n)])
    b = np.zeros(n + 1)
    b[-1] = 1.0
    return np.linalg.lstsq(a, b, rcond=None)[0]


def lifted_plans(m) -> list[np.ndarray]:
    """Per node j, the lift's plan A_j (rows: the neighbour it came from, columns: the neighbour it
    goes to; both in `m.neighbours[j]` order), with row and column sums the base chain's flows."""
    p, _ = laziness_free_matrix(m)
    pi = stationary_distribution(p)
    flow = pi[:, None] * p
    flow = (flow + flow.T) / 2  # reversible: symmetric up to rounding
    plans = []
    for j, nbrs in enumerate(m.neighbours):
        f = np.array([flow[i, j] for i in nbrs])
        f = f / f.sum()
        kernel = np.ones((len(nbrs), len(nbrs)))
        np.fill_diagonal(kernel, _BACKTRACK_WEIGHT)
        a = kernel * f[:, None] * f[None, :]
        for _ in range(_SCALING_ITERATIONS):
            a *= (f / a.sum(axis=1))[:, None]
            a *= (f / a.sum(axis=0))[None, :]
            if np.abs(a.sum(axis=1) - f).max() < _SCALING_TOL:
                break
        plans.append(a)
    return plans


class MarkovPolicy(Policy):
    name = "markov"
    params = {
        "variant": Param(str, "lifted", "how MH's rejections are carried out without a "
                         "stay action: laziness_free, resample or lifted (laziness_free with "
                         "momentum)", lambda v: v in VARIANTS,
                         " or ".join(VARIANTS)),
    }

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        variant = self.p.variant
        p = transition_matrix(self.map, "laziness_free" if variant == "lifted" else variant)
        # per node: its neighbours and the cumulative probabilities of moving to each
        self._cumulative = [np.cumsum([p[i, j] for j in nbrs]) for i, nbrs in enumerate(self.map.neighbours)]
        self._plans = None
        if variant == "lifted":
            cache = self.map.__dict__.setdefault("_markov_matrices", {})
            if "lifted_plans" not in cache:
                cache["lifted_plans"] = [np.cumsum(a, axis=1) for a in lifted_plans(self.map)]
            self._plans = cache["lifted_plans"]
        self._last = None  # (node, target) of its last decision: where it came from

    def decide(self, obs, buffer):
        node = obs.robot_node[self.robot_id]
        cum = self._cumulative[node]
        if self._plans is not None:
            came = self._last[0] if self._last is not None and self._last[1] == node else None
            if came is not None:  # the lift: a row of the plan, by the neighbour it came from
                cum = self._plans[node][self.map.neighbours[node].index(came)]
        k = int(np.searchsorted(cum, self.rng.random() * cum[-1], side="right"))
        target = self.map.neighbours[node][min(k, len(cum) - 1)]
        self._last = (node, target)
        return target
