"""Distil per-map gat_mat models into the universal network (a probe; nothing here ships).

The universal model sits on the efficient side of the per-map models on grid and irregular
(docs/universal.md, "On the paper's maps"): lower AGI, less H_G. The per-map models were shaped
by hours of PPO on one map each; their decisions can be taught to the universal network by
supervision instead (policy distillation), while it keeps its own decisions elsewhere:

- a *task* is a map and team with a teacher: a per-map model at a given temperature under the
  exclusive target rule (the universal model's rule, so that teacher and student mask the same
  neighbours), or the model it starts from itself (an *anchor*: the student is taught to
  keep what it does there; `universal_rl` unless `--start` names another bundled model);
- a kept map (`--keep`) is an anchor drawn like the others, or, with `--keep-weight W`, a task
  of its own in every optimiser step with weight W, collected in every round like a taught
  task (so the student's own drift there is labelled too);
- a teacher may also be a file at its own defaults (`MAP:N:FILE:own`), such as the universal
  model calibrated on that map by `patrol calibrate`: its temperature and idleness prior;
- the student decides as the model it starts from does by default (its temperature on that
  map and team, its idleness prior κ · I / R, exclusive targets), and the loss is
  KL(teacher ‖ student) between their action distributions, over the decisions of the
  collected episodes;
- episodes are collected by DAgger: the first round follows the teacher, the later ones the
  student, every decision labelled with the teacher's distribution, the rounds' data pooled.

At the start the anchors' divergence is exactly 0 (the student is their teacher), so every step
away from the universal model there shows in the loss. What it gave (nothing shipped):
docs/experiments.md, 2026-12-24, and experiments/universal/distill/command.txt, e.g.

    python experiments/universal/distill.py --task grid:3:grid_n3:0.6 \
        --task irregular:4:irr_teacher.pt:0.5 --keep strip:2 --threads 2 --out cand1.pt

The file written is the universal model's metadata with this command and its log added
(`distilled`), and the student's weights, without trainer state.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass

import numpy as np
import torch

from patrol_sim.cli import CLIError, Parser, run_reporting
from patrol_sim.commands import nonnegative_int, positive_int
from patrol_sim.engine import Engine, run_episode
from patrol_sim.maps import check_team, load_map
from patrol_sim.policy import Policy, check_policy, make_policy

from patrol_policy.commands import positive_float
from patrol_policy.checkpoint import net_from_checkpoint, read_checkpoint, save_checkpoint
from patrol_policy.distribution import MapDistribution
from patrol_policy.fast_forward import NumpyGatMat
from patrol_policy.inference_model import weights_digest
from patrol_policy.features import (decision_inputs, idleness_prior, map_context,
                                    observation_decision)
from patrol_policy.network import GraphTensors, InputTensors, unclaimed_slots
from patrol_policy.plugin import bundled_model_named, default_temperature, sample_neighbour

# the network it starts from by default and keeps where it is its own teacher: the universal
# model as PPO trained it (bundled as `universal` until 2026-12-24, when that name went to a
# distilled one); `--start` names another
UNIVERSAL = "universal_rl"
TRAINING_FAMILIES = ("office", "grid", "ring", "tree", "geometric")


@dataclass
class Task:
    label: str
    patrol_map: object
    robots: int
    teacher: dict  # gat_mat parameters of the teacher
    anchor: bool  # drawn among the anchors, collected once, following its teacher
    weight: float = 1.0  # in the loss, when it is in every step (not an anchor)
    kept: bool = False  # a --keep map: the universal model is its teacher


class Decisions:
    """The decisions of one task: the student's inputs, its prior and the teacher's law."""

    def __init__(self):
        self.rows: list[tuple] = []

    def add(self, inp, prior, teacher_probs):
        self.rows.append((inp.x[0], inp.own[0], inp.buf_target[0], inp.buf_feat[0],
                          inp.buf_len[0], prior, teacher_probs))

    def tensors(self):
        cols = list(zip(*self.rows))
        x, own, bt, bf, bl, prior, pt = (np.stack(c) for c in cols)
        inp = InputTensors(torch.from_numpy(x.astype(np.float32)), torch.from_numpy(own.astype(np.int64)),
                           torch.from_numpy(bt.astype(np.int64)), torch.from_numpy(bf.astype(np.float32)),
                           torch.from_numpy(bl.astype(np.int64)))
        return inp, torch.from_numpy(prior.astype(np.float32)), torch.from_numpy(pt.astype(np.float32))


class Recorder(Policy):
    """One robot: records the student's inputs and the teacher's law at each decision, and
    moves by the teacher's or the student's law. Both are gat_mat policies; the student is the
    universal model with the weights being trained (`fast`), so its law is the plugin's."""

    name = "distill_recorder"

    def __init__(self, patrol_map, robot_id, num_robots, rng, teacher, student, follow_teacher,
                 record):
        super().__init__(patrol_map, robot_id, num_robots, rng)
        self.teacher, self.student, self.record = teacher, student, record
        self.follow_teacher = follow_teacher

    def decide(self, obs, buffer):
        s = self.student
        s.memory.update(obs.last_visit)  # idempotent: its probabilities() adds nothing more
        inp = decision_inputs(s.ctx, s.feature_set, self.num_robots,
                              [observation_decision(obs, self.robot_id, buffer, s.memory)])
        prior = idleness_prior(s.ctx, inp.own, np.asarray(obs.idleness)[None], s.idleness_weight,
                               s.ctx.time_scale)[0]
        p_teacher = self.teacher.probabilities(obs, buffer)
        self.record.add(inp, prior, p_teacher)
        probs = p_teacher if self.follow_teacher else s.probabilities(obs, buffer)
        return sample_neighbour(self.map, obs.robot_node[self.robot_id], probs, self.rng)


def collect(task: Task, data: Decisions, fast, follow_teacher, seeds, steps,
            start: str = UNIVERSAL):
    for seed in seeds:
        team = []
        for r in range(task.robots):
            teacher = make_policy("gat_mat", task.patrol_map, r, task.robots, seed, task.teacher)
            student = make_policy("gat_mat", task.patrol_map, r, task.robots, seed,
                                  {"model": start})
            student.fast = fast  # this instance only: the model cache keeps the bundled weights
            rng = np.random.default_rng([seed, 77, r])
            team.append(Recorder(task.patrol_map, r, task.robots, rng, teacher, student,
                                 follow_teacher, data))
        run_episode(Engine(task.patrol_map, task.robots, seed=seed, steps=steps), team)


def divergence(net, inp, graph, prior, p_teacher, temperature):
    """Mean KL(teacher || student) over a batch of one task's decisions."""
    h = net.encode(inp.x, graph)
    u = net.logits(h, inp, graph)  # masked at the map's non-neighbour slots
    nbr = graph.nbr_idx[inp.own]
    free = unclaimed_slots(nbr, graph.nbr_mask[inp.own], inp.buf_target, inp.buf_len)
    z = (u / temperature + prior).masked_fill(~free, float("-inf"))
    logp = torch.log_softmax(z, -1)
    # KL(teacher || student): 0 where the student decides as the teacher does
    terms = torch.where(p_teacher > 0, p_teacher * (torch.log(p_teacher.clamp_min(1e-30)) - logp),
                        torch.zeros_like(logp))
    return terms.sum(-1).mean()


def parse_task(text: str, taught: bool, keep_weight: float | None = None,
               start: str = UNIVERSAL) -> Task:
    """A --task, MAP:N:MODEL:T (a teacher at temperature T, the network alone), MAP:N:MODEL:own
    (a teacher at the temperature and idleness prior its file keeps: a `patrol calibrate`
    file), or a --keep, MAP:N (the start model keeps its own decisions there: an anchor, or
    with a keep_weight a task of that weight)."""
    parts = text.split(":")
    if len(parts) != (4 if taught else 2):
        raise CLIError(f"{'task' if taught else 'kept map'} '{text}': expected "
                       f"{'MAP:N:MODEL:T' if taught else 'MAP:N'}")
    try:
        robots = positive_int(parts[1])
        own = taught and parts[3] == "own"
        temperature = positive_float(parts[3]) if taught and not own else None
    except argparse.ArgumentTypeError as exc:
        raise CLIError(f"task '{text}': {exc}") from None
    m = load_map(parts[0])
    check_team(m, robots)
    if not taught:
        held = keep_weight is not None
        return Task(f"{m.name}/{robots} (kept)", m, robots, {"model": start}, not held,
                    keep_weight if held else 1.0, kept=True)
    teacher = ({"model": parts[2], "targets": "exclusive"} if own else
               {"model": parts[2], "temperature": temperature,
                "targets": "exclusive", "idleness_weight": 0.0})
    check_policy("gat_mat", teacher)  # a missing or bad model file is refused here
    return Task(f"{m.name}/{robots}", m, robots, teacher, False)


def training_distribution() -> MapDistribution:
    """The universal training's own distribution (docs/universal.md, "How it was trained")."""
    return MapDistribution(11, 2, 8, families=TRAINING_FAMILIES, nodes_min=10, nodes_max=80,
                           pool=16)


def build_tasks(args) -> list[Task]:
    tasks = ([parse_task(t, True) for t in args.task]
             + [parse_task(k, False, args.keep_weight, args.start) for k in args.keep])
    dist = training_distribution()
    for k in range(args.anchors):
        d = dist.draw(args.anchor_seed + k)
        tasks.append(Task(f"{d.map.name}/{d.robots}", d.map, d.robots, {"model": args.start},
                          True))
    return tasks


def distill(args) -> None:
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    start = time.time()
    base_path = bundled_model_named(args.start)
    data = read_checkpoint(base_path)
    net = net_from_checkpoint(data, base_path)
    start_digest = weights_digest({k: v.numpy() for k, v in data["weights"].items()})
    meta = data["meta"]
    tasks = build_tasks(args)
    # the student's temperature on each task: the start model's default there (its dense-team
    # temperature where it has one), so that an anchor's divergence starts at exactly 0
    temperature = {t.label: default_temperature(meta, map_context(t.patrol_map, t.robots)
                                                .time_scale)[0] for t in tasks}
    every_step = [t for t in tasks if not t.anchor]  # taught tasks and held kept maps
    anchors = [t for t in tasks if t.anchor]
    store = {t.label: Decisions() for t in tasks}
    graphs = {t.label: GraphTensors.from_context(map_context(t.patrol_map, t.robots)) for t in tasks}
    opt = torch.optim.Adam(net.parameters(), lr=args.lr)
    rng = np.random.default_rng(args.seed)
    log = []
    for rnd in range(args.rounds):
        fast = NumpyGatMat.from_net(net)
        for i, t in enumerate(tasks):
            if t.anchor and rnd > 0:  # an anchor's behaviour is its teacher's in every round
                continue
            n = args.anchor_episodes if t.anchor else args.episodes
            seeds = [700000 + 1000 * rnd + 37 * i + k for k in range(n)]
            collect(t, store[t.label], fast, follow_teacher=(rnd == 0 or t.anchor),
                    seeds=seeds, steps=args.steps, start=args.start)
        tensors = {k: v.tensors() for k, v in store.items()}
        net.train()
        per_step = min(args.anchors_per_step, len(anchors))
        for step in range(args.updates):
            opt.zero_grad()
            chosen = every_step + ([anchors[j] for j in rng.choice(len(anchors), per_step, replace=False)]
                               if per_step else [])
            total, kl_taught, kl_kept, kl_anchor = 0.0, 0.0, 0.0, 0.0
            for t in chosen:
                inp, prior, pt = tensors[t.label]
                idx = torch.from_numpy(rng.integers(0, len(pt), args.batch))
                kl = divergence(net, inp.index(idx), graphs[t.label], prior[idx], pt[idx],
                                temperature[t.label])
                weight = args.anchor_weight / per_step if t.anchor else t.weight
                total = total + weight * kl
                if t.anchor:
                    kl_anchor += kl.item() / per_step
                elif t.kept:
                    kl_kept += kl.item()
                else:
                    kl_taught += kl.item()
            total.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
            opt.step()
            if step % 50 == 0 or step == args.updates - 1:
                row = {"round": rnd, "step": step, "task_kl": round(kl_taught, 4),
                       "kept_kl": round(kl_kept, 4), "anchor_kl": round(kl_anchor, 4),
                       "wall_s": round(time.time() - start, 1),
                       "decisions": {t.label: len(store[t.label].rows) for t in every_step},
                       "anchor_decisions": sum(len(store[t.label].rows) for t in anchors)}
                log.append(row)
                print(json.dumps(row), flush=True)
        net.eval()
    meta = dict(meta)
    # the weights it started from, so a file derived from those (strip_n2) can be traced to them
    meta["distilled"] = {"argv": sys.argv[1:], "wall_s": round(time.time() - start, 1),
                         "from_weights_sha256": start_digest, "log": log}
    save_checkpoint(args.out, net, meta)
    print(f"wrote {args.out} ({time.time() - start:.0f} s)")


def main() -> int:
    ap = Parser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", action="append", default=[], required=True,
                    help="MAP:N:MODEL:T, a teacher (gat_mat model name or file) at temperature "
                         "T under the exclusive rule (T = own: at the temperature and idleness "
                         "prior its file keeps); repeatable")
    ap.add_argument("--keep", action="append", default=[],
                    help="MAP:N where the universal model is its own teacher; repeatable")
    ap.add_argument("--keep-weight", type=positive_float, default=None,
                    help="each --keep in every step with this weight (default: among the anchors)")
    ap.add_argument("--anchors", type=nonnegative_int, default=24,
                    help="draws of the universal training's distribution it keeps")
    ap.add_argument("--anchor-seed", type=nonnegative_int, default=500000,
                    help="draw index of the first anchor")
    ap.add_argument("--rounds", type=positive_int, default=3, help="DAgger rounds")
    ap.add_argument("--episodes", type=positive_int, default=8, help="per task and round")
    ap.add_argument("--anchor-episodes", type=positive_int, default=1, help="per anchor")
    ap.add_argument("--steps", type=positive_int, default=3000, help="episode length T")
    ap.add_argument("--updates", type=positive_int, default=300, help="optimiser steps per round")
    ap.add_argument("--batch", type=positive_int, default=128, help="decisions per task and step")
    ap.add_argument("--anchor-weight", type=positive_float, default=2.0,
                    help="the anchors' weight in the loss (each task's is 1)")
    ap.add_argument("--anchors-per-step", type=nonnegative_int, default=3)
    ap.add_argument("--lr", type=positive_float, default=1e-4)
    ap.add_argument("--seed", type=nonnegative_int, default=0)
    ap.add_argument("--start", default=UNIVERSAL,
                    help=f"the bundled model it starts from and keeps on the anchors and kept "
                         f"maps (default {UNIVERSAL})")
    ap.add_argument("--threads", type=positive_int, default=1,
                    help="torch threads (more than the free cores slows it several times)")
    ap.add_argument("--out", required=True, help="model file (.pt) to write")
    args = ap.parse_args()
    return run_reporting(lambda: distill(args), ap.prog)


if __name__ == "__main__":
    sys.exit(main())
