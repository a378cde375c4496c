"""`patrol train`, `patrol reproduce`, `patrol frontier`, `patrol calibrate` (entry points in
`patrol.commands`)."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

from patrol_msgs_py.protocol import SEED_MAX

from patrol_sim.cli import CLIError
from patrol_sim.files import prepare_output_dir, prepare_output_file
from patrol_sim.commands import (add_attack_argument, add_jobs_argument, comma_items, int_in,
                                 nonnegative_int, output_path, positive_int)

PAPER_MAPS = (("strip", 2), ("grid", 3), ("irregular", 4))
# softmax: its default temperature; cbls:prior=current, the current-idleness variant of cbls, far
# more efficient than the reference's rule (docs/strategies.md)
REPRODUCE_POLICIES = ("gat_mat", "cbls", "cbls:prior=current", "greedy", "random", "softmax")
# softmax's temperatures for `patrol frontier`: from near greedy (0.02) to past gat_mat's highest
# AGI at T = 4 on the paper maps (docs/generator.md, "softmax in reproduce and frontier")
SOFTMAX_SWEEP = (0.02, 0.05, 0.1, 0.2, 0.5, 1.0)
# patrolling_sim's strategies (cyclic is its CGG) and the uniform Markov walk: docs/strategies.md
FIELD_STRATEGIES = ("cyclic", "cr", "hcr", "hpcc", "msp", "gbs", "sebs", "dtag", "markov")


def _distinct_numbers(text: str, ok, what: str, one: str) -> list[float]:
    """Comma-separated finite numbers for which `ok` holds; an empty item or one given twice is
    refused (each would otherwise be dropped without a word)."""
    try:
        vals = [float(x) for x in comma_items(text)]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got '{text}'") from None
    if not vals or any(not ok(v) or v != v or v == float("inf") for v in vals):
        raise argparse.ArgumentTypeError(f"{what}, got '{text}'")
    repeated = next((v for i, v in enumerate(vals) if v in vals[:i]), None)
    if repeated is not None:
        raise argparse.ArgumentTypeError(f"{one} {repeated:g} given twice in '{text}'")
    return vals


def temperature_list(text: str) -> list[float]:
    """Comma-separated positive temperatures, each once."""
    return _distinct_numbers(text, lambda v: v > 0, "temperatures must be positive numbers",
                             "temperature")


def idleness_weight_list(text: str) -> list[float]:
    """Comma-separated idleness weights κ >= 0, each once."""
    return _distinct_numbers(text, lambda v: v >= 0, "idleness weights must be numbers >= 0",
                             "idleness weight")


def _checked_float(ok, expected: str):
    """An argparse type: a number for which `ok(v)` holds, else "must be <expected>"."""
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got '{text}'") from None
        if not ok(v):
            raise argparse.ArgumentTypeError(f"must be {expected}, got {v}")
        return v
    return parse


_unit_float = _checked_float(lambda v: 0.0 <= v <= 1.0, "in [0, 1]")
_discount = _checked_float(lambda v: 0.0 < v <= 1.0, "in (0, 1]")
positive_float = _checked_float(lambda v: v > 0 and v != float("inf"), "a positive number")
nonnegative_float = _checked_float(lambda v: v >= 0 and v != float("inf"),
                                    "a non-negative number")


def _revisit_temperature(text: str) -> tuple[float, float]:
    """An argparse type: R:T, two positive numbers (a default temperature T below an ideal
    revisit interval of R steps)."""
    bound, sep, temperature = text.partition(":")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected R:T (e.g. 40:4), got '{text}'")
    return positive_float(bound), positive_float(temperature)


# -- patrol train ---------------------------------------------------------------------------
def train_command(sub, name):
    from patrol_policy.features import FEATURE_SETS
    from patrol_policy.plugin import TARGET_RULES
    from patrol_policy.ppo_config import PPOConfig
    from patrol_policy.vec_env import HG_CREDITS

    from patrol_sim.generator import FAMILIES

    d = PPOConfig()
    p = sub.add_parser(name, help="train a gat_mat model with PPO")
    p.add_argument("--map", help="bundled map name or a .yaml/.graph path (or a distribution: "
                   "--families / --maps-dir)")
    p.add_argument("--robots", type=_range("--robots"), required=True, metavar="N|A-B",
                   help="team size N, or a range: each episode draws its N in A..min(B, M // 2)")
    p.add_argument("--families", type=_families(FAMILIES), default=None,
                   help=f"train over generated maps of these families (comma-separated: "
                        f"{', '.join(FAMILIES)}); each episode draws its own map")
    # default None: given on a training they do not apply to, they are refused, not ignored
    p.add_argument("--nodes", type=_range("--nodes"), default=None, metavar="A-B",
                   help=f"with --families: patrol nodes of the generated maps (default "
                        f"{d.nodes_min}-{d.nodes_max})")
    p.add_argument("--map-pool", type=positive_int, default=None,
                   help=f"with --families: generated maps per family that episodes draw from "
                        f"(default {d.map_pool})")
    p.add_argument("--envs-per-map", type=positive_int, default=None, metavar="G",
                   help="with --families, --maps-dir or --robots A-B: each G consecutive "
                        "episodes of a batch share one drawn map and team, so they act in one "
                        "batch (G divides --envs; default 1: every episode draws its own)")
    p.add_argument("--maps-dir", default="", metavar="DIR",
                   help="train over every .yaml/.graph map in DIR; each episode draws one")
    p.add_argument("--init", default="", metavar="MODEL.pt|NAME",
                   help="start from these weights (a model file, or a bundled model's name such "
                        "as universal); the network's shape is the model's")
    p.add_argument("--episodes", type=positive_int, default=d.episodes,
                   help=f"training episodes in total, rounded up to a multiple of --envs "
                        f"(whole batches; default {d.episodes})")
    p.add_argument("--steps", type=positive_int, default=d.steps,
                   help=f"steps per training episode (default {d.steps})")
    p.add_argument("--rollout-steps", type=nonnegative_int, default=d.rollout_steps,
                   help="update every this many steps of the episodes, which run on across "
                        "updates (default 0 = one update per batch of whole episodes)")
    p.add_argument("--seed", type=_seed, default=d.seed,
                   help=f"seeds the network, the sampling and the episodes (default {d.seed})")
    p.add_argument("--envs", type=positive_int, default=d.num_envs,
                   help=f"episodes run at once per update (default {d.num_envs})")
    # the shape flags default to None, so that one given with --init (even at its default
    # value) can be checked against the model's shape
    p.add_argument("--features", choices=tuple(FEATURE_SETS), default=None,
                   help=f"node feature set (default {d.feature_set}; with --init, the model's)")
    p.add_argument("--gat-blocks", type=positive_int, default=None,
                   help=f"GAT blocks (default {d.gat_blocks}; with --init, the model's)")
    p.add_argument("--global-blocks", type=nonnegative_int, default=None,
                   help="self-attention blocks over all nodes after the GAT blocks (default "
                        f"{d.global_blocks}; not in the paper; with --init, the model's)")
    p.add_argument("--critic-time", action="store_true", default=None,
                   help="the critic also reads the decision's time t / --steps (the actor "
                        "never does; with --init, the model's)")
    p.add_argument("--targets", choices=TARGET_RULES, default="shared",
                   help="exclusive: a robot never picks a node that a robot earlier in the "
                        "buffer is heading to (unless it has no other move), in the rollouts "
                        "and the update; shared: the paper's decoder (default %(default)s; with "
                        "--init, the model's own rule unless exclusive is given)")
    p.add_argument("--d-model", type=positive_int, default=None,
                   help=f"width d_h of the network, a multiple of its {d.heads} heads "
                        f"(default {d.d_model}; with --init, the model's)")
    p.add_argument("--lr", type=positive_float, default=d.lr)
    p.add_argument("--gamma", type=_discount, default=d.gamma,
                   help=f"discount per step (default {d.gamma})")
    p.add_argument("--gae-lambda", type=_unit_float, default=d.gae_lambda,
                   help=f"GAE λ per decision; 0 = TD(0) (default {d.gae_lambda})")
    p.add_argument("--ent-coef", type=nonnegative_float, default=d.ent_coef,
                   help=f"entropy bonus; the initial one with --target-entropy (default {d.ent_coef})")
    p.add_argument("--target-entropy", type=nonnegative_float, default=d.target_entropy,
                   help="adapt the entropy bonus to keep this many nats per decision "
                        "(default 0 = fixed --ent-coef)")
    p.add_argument("--ent-lr", type=nonnegative_float, default=d.ent_lr,
                   help=f"step of log(ent-coef) per update and nat of error (default {d.ent_lr})")
    p.add_argument("--hg-bonus", type=nonnegative_float, default=d.hg_bonus,
                   help="reward visits whose revisit interval is rare for that node "
                        "(default 0 = the paper's -IGI reward only)")
    p.add_argument("--hg-weight", type=nonnegative_float, default=d.hg_weight,
                   help="reward each visit's change of H_G, λ AGI per nat, so an episode's "
                        "return is λ·H_G − AGI (default 0 = the paper's -IGI reward only)")
    p.add_argument("--hg-credit", choices=HG_CREDITS, default=d.hg_credit,
                   help="weigh each visit's change of H_G by the horizon T (telescoped: the "
                        "rewards add up to λ·H_G) or by the visit's time t (steady: one scale "
                        "for early and late visits) (default %(default)s)")
    p.add_argument("--hg-weight-max", type=nonnegative_float, default=d.hg_weight_max,
                   metavar="LAMBDA",
                   help="train one weight-conditioned model for every λ in [--hg-weight, "
                        "LAMBDA]: each episode draws its λ and the network reads it, and "
                        "gat_mat's hg_weight picks it at run time (default 0 = one λ)")
    p.add_argument("--idleness-weight", type=nonnegative_float, default=None,
                   metavar="KAPPA",
                   help="train gat_mat with its idleness prior: the policy is softmax of the "
                        "network's logits + KAPPA · idleness / (lap / N), in the rollouts and "
                        "the update, and the model records it as part of its policy (default: "
                        "the resumed training's, else the --init model's, else 0 = the network "
                        "alone)")
    p.add_argument("--epochs", type=positive_int, default=d.update_epochs)
    p.add_argument("--minibatches", type=positive_int, default=d.minibatches)
    p.add_argument("--max-minutes", type=nonnegative_float, default=0.0,
                   help="a budget for the training's time, counted over all its sittings "
                        "(a resume adds to it): stop and save before a batch of episodes that, "
                        "as long as the last one, would end past this many minutes (a "
                        "training's first batch always runs; default 0 = no limit)")
    p.add_argument("--stop-after", type=nonnegative_int, default=0, metavar="EPISODES",
                   help="stop and save after this many episodes while the learning-rate "
                        "schedule still runs to --episodes: reruns exactly a training that "
                        "--max-minutes stopped (default 0 = no stop)")
    p.add_argument("--default-temperature", type=positive_float, default=None,
                   help="temperature stored in the model; gat_mat uses it when no temperature "
                        "is given (calibrate it on held-out seeds, not the reproduce ones)")
    p.add_argument("--default-temperature-below", type=_revisit_temperature, action="append",
                   default=None, metavar="R:T",
                   help="for dense teams: gat_mat's default temperature is T where the map and "
                        "team's ideal revisit interval lap / N is below R steps (repeat for "
                        "several; the smallest R that applies wins); stored in the model")
    p.add_argument("--default-hg-weight", type=positive_float, default=None, metavar="LAMBDA",
                   help="λ stored in a weight-conditioned model; gat_mat uses it when no "
                        "hg_weight is given (default: the middle of the training range)")
    p.add_argument("--default-idleness-weight", type=nonnegative_float, default=None,
                   metavar="KAPPA",
                   help="idleness weight stored in the model; gat_mat uses it when no "
                        "idleness_weight is given (default: none, 0)")
    p.add_argument("--default-targets", choices=TARGET_RULES, default=None,
                   help="target rule stored in the model; gat_mat uses it when no targets "
                        "parameter is given (default: the rule it was trained with)")
    p.add_argument("--threads", type=positive_int, default=d.threads)
    p.add_argument("--resume", metavar="MODEL.pt", help="continue a training from its checkpoint")
    p.add_argument("--out", required=True, type=output_path, metavar="MODEL.pt",
                   help="model file; MODEL.csv (log) and MODEL.png (learning curve) go beside it")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(run=_run_train)


# a seed torch and numpy both take, 0 <= seed < 2**63
_seed = int_in(0, SEED_MAX, "non-negative", " (torch's seeds are below 2**63)")


def _range(flag: str):
    def parse(text: str) -> tuple[int, int]:
        from patrol_policy.distribution import parse_range

        try:
            return parse_range(text, flag)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc).removeprefix(f"{flag}: ")) from None
    return parse


def _families(known):
    def parse(text: str) -> str:
        names = [f.strip() for f in text.split(",") if f.strip()]
        for f in names:
            if f not in known:
                raise argparse.ArgumentTypeError(f"unknown family '{f}' (families: "
                                                 f"{', '.join(known)})")
        if not names or len(set(names)) != len(names):
            raise argparse.ArgumentTypeError(f"expected distinct comma-separated families, "
                                             f"got '{text}'")
        return ",".join(names)
    return parse


# the network's shape: with --init (and on resuming a fine-tuning) it is the model's, and a flag
# left out takes it
_SHAPE_FLAGS = (("features", "feature_set"), ("d_model", "d_model"),
                ("gat_blocks", "gat_blocks"), ("global_blocks", "global_blocks"),
                ("critic_time", "critic_time"))


def _init_shape(args) -> dict:
    """The network fields of PPOConfig from the --init model."""
    from patrol_policy.checkpoint import read_checkpoint
    from patrol_policy.plugin import bundled_model_named, is_model_name

    path = bundled_model_named(args.init) if is_model_name(args.init) else Path(args.init)
    return {"init": str(path),
            **_model_shape(args, read_checkpoint(path)["net"], "the --init model")}


def _resumed_shape(args) -> dict:
    """The network fields of a resumed fine-tuning (a training started with --init), whose
    shape came from its --init model rather than from flags: the checkpoint's, as for --init.
    A training from scratch repeats its flags, which the resume checks."""
    from patrol_policy.checkpoint import read_checkpoint

    data = read_checkpoint(args.resume)
    init = (data.get("train") or {}).get("config", {}).get("init")
    if not init:
        return {}
    return {"init": init, **_model_shape(args, data["net"], "the resumed fine-tuning")}


def _model_shape(args, net: dict, source: str) -> dict:
    """The network fields of PPOConfig from a model's network config: a shape flag left out
    takes the model's value, one given with another value is an error; the target rule is the
    model's unless --targets exclusive is given."""
    from patrol_policy.network import NetConfig

    # through NetConfig, so that an older model's missing fields read as their defaults
    net = NetConfig(**net).as_dict()
    shape = {"heads": net["heads"], "d_ff": net["d_ff"], "tanh_clip": net["tanh_clip"],
             "exclusive_targets": net["exclusive_targets"]}
    for flag, key in _SHAPE_FLAGS:
        given = getattr(args, flag)
        if given is not None and given != net[key]:
            raise CLIError(f"--{flag.replace('_', '-')} {given} differs from {source}'s "
                           f"{key} {net[key]!r}; leave it out to train the model's network")
        shape[key] = net[key]
    if args.targets == "exclusive":  # a mask on the logits, no weights: any model can take it
        shape["exclusive_targets"] = True
    if bool(net["weight_input"]) != bool(args.hg_weight_max):
        raise CLIError(f"{source} is " + ("" if net["weight_input"] else "not ")
                       + "weight-conditioned; give --hg-weight-max accordingly")
    return shape


def _run_train(args):
    from dataclasses import replace

    from patrol_sim.maps import check_team, load_map

    from patrol_policy.plugin import model_idleness_weight
    from patrol_policy.ppo_config import PPOConfig

    out = Path(args.out)
    if out.suffix != ".pt":
        raise CLIError(f"--out must be a .pt file, got '{args.out}'")
    sources = [f for f, v in (("--map", args.map), ("--families", args.families),
                              ("--maps-dir", args.maps_dir)) if v]
    if len(sources) != 1:
        raise CLIError("give one of --map, --families, --maps-dir"
                       + (f" (got {' and '.join(sources)})" if sources else ""))
    if args.init and args.resume:
        raise CLIError("--init starts a training and --resume continues one: give one of them")
    robots, robots_max = args.robots
    _check_distribution_flags(args, robots_max > robots)
    init = _init_shape(args) if args.init else _resumed_shape(args) if args.resume else {}
    # the flags given; PPOConfig's defaults for the others
    given = {key: getattr(args, flag) for flag, key in (*_SHAPE_FLAGS, ("map_pool", "map_pool"),
                                                         ("envs_per_map", "envs_per_map"))
             if getattr(args, flag) is not None}
    if args.nodes is not None:
        given.update(nodes_min=args.nodes[0], nodes_max=args.nodes[1])
    cfg = PPOConfig(map=args.map or "", robots=robots,
                    robots_max=robots_max if robots_max > robots else 0,
                    families=args.families or "", maps_dir=args.maps_dir,
                    seed=args.seed, episodes=args.episodes,
                    num_envs=args.envs, steps=args.steps, rollout_steps=args.rollout_steps,
                    lr=args.lr, gamma=args.gamma, gae_lambda=args.gae_lambda,
                    ent_coef=args.ent_coef, target_entropy=args.target_entropy, ent_lr=args.ent_lr,
                    hg_bonus=args.hg_bonus, hg_weight=args.hg_weight, hg_credit=args.hg_credit,
                    hg_weight_max=args.hg_weight_max,
                    idleness_weight=args.idleness_weight or 0.0,
                    exclusive_targets=args.targets == "exclusive", update_epochs=args.epochs,
                    minibatches=args.minibatches,
                    max_minutes=args.max_minutes, stop_after=args.stop_after, threads=args.threads,
                    **given)
    if init:
        cfg = replace(cfg, **init)
    if args.idleness_weight is None:  # the resumed training's, else the --init model's prior
        cfg = replace(cfg, idleness_weight=_inherited_prior(args.resume, cfg.init))
    if args.default_hg_weight is not None:
        if not args.hg_weight_max:
            raise CLIError("--default-hg-weight is for weight-conditioned trainings "
                           "(--hg-weight-max)")
        if not args.hg_weight <= args.default_hg_weight <= args.hg_weight_max:
            raise CLIError(f"--default-hg-weight {args.default_hg_weight} is outside the "
                           f"training range [--hg-weight, --hg-weight-max] = "
                           f"[{args.hg_weight}, {args.hg_weight_max}]")
    bounds = [bound for bound, _ in args.default_temperature_below or []]
    if len(set(bounds)) < len(bounds):
        raise CLIError("--default-temperature-below gives one R twice")
    cfg.check()
    if not cfg.distributed:
        check_team(load_map(cfg.map), cfg.robots)
    outputs = (out, out.with_suffix(".csv"), out.with_suffix(".png"))  # model, log, curve
    for path in outputs:
        prepare_output_file(path, create=False)  # before torch and the training; nothing made
    from patrol_policy.ppo import Trainer  # torch: only once the flags are known to be good

    # the trainer checks what only it can (rollout steps against the map, seeds, the --init
    # weights, the resumed checkpoint) before any output is touched: a refused training
    # leaves the files of an earlier one as they were
    trainer = Trainer(cfg, resume=args.resume)
    for path in outputs:
        prepare_output_file(path)
    # the metadata of every save, the periodic ones too: an interrupted training's checkpoint
    # keeps the command and the stored defaults for its resume to chain onto (read before the
    # training, as --out may be the --init or the resumed file)
    init_meta = _model_meta(cfg.init) if cfg.init and not args.resume else None
    meta = _train_meta(args, _model_meta(args.resume) if args.resume else {}, init_meta)
    init_prior = model_idleness_weight(init_meta, -1.0) if init_meta is not None else 0.0
    if init_prior and not cfg.idleness_weight:  # it decodes with a prior, trained without
        print(f"note: the --init model decodes with idleness_weight {init_prior:g}; this "
              f"training runs the network alone (--idleness-weight {init_prior:g} trains with "
              "its prior)", file=sys.stderr)
    start, episodes_before = time.perf_counter(), trainer.episodes_done
    last = trainer.train(out, progress=not args.no_progress, meta=meta)
    print(f"trained {trainer.episodes_done - episodes_before} episodes in "
          f"{time.perf_counter() - start:.0f} s ({trainer.episodes_done} in all, training time in "
          f"total {trainer.wall_s:.0f} s); last AGI {last.get('agi', float('nan')):.2f}")
    print(f"wrote {out}, {out.with_suffix('.csv')}, {out.with_suffix('.png')}")
    return 0


def _check_distribution_flags(args, robots_range: bool) -> None:
    """The distribution flags are refused where they do not apply, not ignored."""
    for flag, value in (("--nodes", args.nodes), ("--map-pool", args.map_pool)):
        if value is not None and not args.families:
            raise CLIError(f"{flag} is for generated maps (--families); this training "
                           f"{'draws from --maps-dir' if args.maps_dir else 'runs one map'}")
    if args.envs_per_map is not None and not (args.families or args.maps_dir or robots_range):
        raise CLIError("--envs-per-map is for trainings that draw their maps or teams "
                       "(--families, --maps-dir or --robots A-B); this one runs one map and team")


def _train_meta(args, old: dict, init_meta: dict | None) -> dict:
    """The metadata `patrol train` stores with its model: the command (after the earlier
    sittings' of a resumed training), the --default-* settings (a resume keeps the earlier ones
    it does not give again) and the record of the training the --init weights came from."""
    command = "patrol " + " ".join(shlex.quote(a) for a in args.argv)
    meta = {"command": f"{old['command']} ; {command}" if old.get("command") else command}
    if init_meta is not None:
        meta["init_training"] = _training_record(init_meta)
    elif "init_training" in old:  # a resumed fine-tuning keeps where it started
        meta["init_training"] = old["init_training"]
    below = args.default_temperature_below
    for key, given in (("temperature", args.default_temperature),
                       ("temperature_below",
                        None if below is None else [list(pair) for pair in sorted(below)]),
                       ("hg_weight", args.default_hg_weight),
                       ("targets", args.default_targets),
                       ("idleness_weight", args.default_idleness_weight)):
        if given is not None:
            meta[key] = given
        elif old.get(key) is not None:
            meta[key] = old[key]
    return meta


def _inherited_prior(resume: str | None, init: str) -> float:
    """The idleness prior of the policy a training continues: the resumed training's, else the
    one the --init model was trained with, else 0."""
    from patrol_policy.plugin import model_trained_idleness_weight
    from patrol_policy.ppo_config import PPOConfig

    if resume:
        from patrol_policy.checkpoint import read_checkpoint  # torch, so only when needed

        config = (read_checkpoint(resume).get("train") or {}).get("config") or {}
        return PPOConfig.from_dict(config).idleness_weight
    return model_trained_idleness_weight(_model_meta(init)) if init else 0.0


def _model_meta(path) -> dict:
    from patrol_policy.checkpoint import read_checkpoint

    return read_checkpoint(path)["meta"]


def _training_record(meta: dict) -> dict:
    """What a fine-tuning keeps of its --init model's metadata: its command, seed, episodes and
    wall time, and its own --init record (a chain of fine-tunings nests)."""
    return {k: meta[k] for k in ("command", "seed", "episodes", "wall_s", "distribution", "map",
                                 "init", "init_training") if k in meta}


# -- shared evaluation helpers ----------------------------------------------------------------
def _evaluate_with_bar(m, robots, specs, runs, steps, seed, bar, attack_durations=None, jobs=1):
    from patrol_sim.evaluation import evaluate

    def progress(label, result):
        bar.set_postfix_str(f"{m.name} {label} AGI {result.metrics.agi:.1f} H_G {result.metrics.entropy:.1f}")
        bar.update(1)

    return evaluate(m, robots, specs, runs, steps, seed, progress=progress,
                    attack_durations=attack_durations, jobs=jobs)


def _mean_std(key):
    return lambda e: f"{e[key]['mean']:.2f} ± {e[key]['std']:.2f}"


METRIC_COLUMNS = (("AGI", _mean_std("agi")), ("H_G", _mean_std("entropy")),
                  ("worst idleness", _mean_std("worst_idleness")))


def attack_table_columns(summary, figures=("random", "random_worst", "timing")) -> list:
    """(header, cell of a summary entry) for the attack figures of a summary, per duration."""
    from patrol_sim.evaluation import attack_cell, attack_columns

    return [(header, lambda e, d=d, key=key: attack_cell(e, d, key))
            for header, d, key in attack_columns(summary) if key in figures]


def _table(summary, columns, names=None) -> tuple[list[str], list[tuple[str, ...]]]:
    """Header and one row per policy of a summary: its name (`names[label]` if given) and one
    cell per (header, cell function) column; generic over policies and columns."""
    header = ["policy", *(c[0] for c in columns)]
    rows = [((names or {}).get(label, label), *(cell(e) for _, cell in columns))
            for label, e in summary["policies"].items()]
    return header, rows


def _markdown(header, rows) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


# -- patrol reproduce -----------------------------------------------------------------------
def reproduce_command(sub, name):
    p = sub.add_parser(name, help="the paper's protocol on the three maps: gat_mat, cbls (and "
                       "cbls:prior=current), greedy, random, softmax "
                       "and the field's strategies (cyclic, cr, hcr, hpcc, msp, gbs, sebs, dtag, markov)")
    p.add_argument("--runs", type=positive_int, default=50, help="runs per policy and map (default 50)")
    p.add_argument("--steps", type=positive_int, default=5000, help="horizon T (default 5000)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="base seed; run k uses seed + k")
    p.add_argument("--temperature", type=positive_float, default=None,
                   help="gat_mat temperature (default: each model's calibrated one, 1 if it has none)")
    add_attack_argument(p)
    add_jobs_argument(p)
    p.add_argument("--out", required=True, type=output_path,
                   help="directory for the table, plots and runs")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(run=_run_reproduce)


def _run_reproduce(args):
    from tqdm import tqdm

    from patrol_sim.evaluation import format_attack_table, format_table, resolve_policies, summarize
    from patrol_sim.files import StagedFiles
    from patrol_sim.maps import load_map
    from patrol_sim.plots import metric_boxplot
    from patrol_sim.tour import ideal_cyclic_agi

    out = prepare_output_dir(args.out, ["results.md", "summary.json", *(
        f"{name}_{kind}" for name, _ in PAPER_MAPS
        for kind in ("agi.png", "entropy.png", "runs.jsonl"))])
    gat = "gat_mat" if args.temperature is None else f"gat_mat:temperature={args.temperature:g}"
    specs = resolve_policies([gat, *REPRODUCE_POLICIES[1:], *FIELD_STRATEGIES])
    maps = [(load_map(n), r) for n, r in PAPER_MAPS]
    gat_used = {}  # fail before the work: every bundled model must load
    for m, r in maps:
        policy = specs[0].build(m, r, 0)[0]  # robot 0: every robot loads the same model
        gat_used[m.name] = {"model": str(policy.model_path), "temperature": policy.temperature,
                            "targets": "exclusive" if policy.exclusive else "shared"}
    softmax_spec = specs[REPRODUCE_POLICIES.index("softmax")]
    softmax_temperature = softmax_spec.build(maps[0][0], maps[0][1], 0)[0].p.temperature
    total = args.runs * len(specs) * len(maps)
    summaries, md = {}, [f"# gat_mat vs the classic and the field's strategies ({args.runs} runs, T = {args.steps}, "
                         f"random start nodes, seeds {args.seed}..{args.seed + args.runs - 1})\n"]
    with StagedFiles(out) as staged, tqdm(total=total, desc="reproduce", unit="run",
                                          disable=args.no_progress or None, file=sys.stderr,
                                          dynamic_ncols=True) as bar:
        for m, robots in maps:
            results = _evaluate_with_bar(m, robots, specs, args.runs, args.steps, args.seed, bar,
                                         args.attack_durations, args.jobs)
            inputs = {"map": m.name, "robots": robots, "runs": args.runs, "steps": args.steps,
                      "seed": args.seed, "policies": [s.label for s in specs]}
            summary = summarize(results, inputs)
            ideal = ideal_cyclic_agi(m, robots, args.steps)
            summary["ideal_cyclic_agi"] = ideal
            summary["gat_mat"] = gat_used[m.name]
            summary["softmax"] = {"temperature": softmax_temperature}
            summaries[m.name] = summary
            print(f"\nmap {m.name}, {robots} robots, T = {args.steps}, {args.runs} runs "
                  f"(ideal cyclic AGI {ideal:.2f})", file=sys.stderr if not args.no_progress else sys.stdout)
            print(format_table(summary))
            print(format_attack_table(summary))
            title = f"{m.name}, N = {robots}"
            metric_boxplot({k: [x.metrics.agi for x in v] for k, v in results.items()},
                           f"{title}: average global idleness", "AGI (steps)",
                           staged.path_for(f"{m.name}_agi.png"), reference={"ideal cyclic": ideal})
            metric_boxplot({k: [x.metrics.entropy for x in v] for k, v in results.items()},
                           f"{title}: visit-time entropy", "H_G (nats)",
                           staged.path_for(f"{m.name}_entropy.png"))
            staged.write_text(f"{m.name}_runs.jsonl", "".join(
                json.dumps(x.record()) + "\n" for v in results.values() for x in v))
            md.append(f"\n## {m.name}, N = {robots} (ideal cyclic AGI {ideal:.2f})\n\n"
                      f"gat_mat: model `{Path(gat_used[m.name]['model']).name}`, temperature "
                      f"{gat_used[m.name]['temperature']:g}, targets {gat_used[m.name]['targets']}; "
                      f"softmax: temperature {softmax_temperature:g}\n\n")
            md.append(_markdown(*_table(summary, [*METRIC_COLUMNS, *attack_table_columns(summary)])))
        staged.write_text("results.md", "".join(md))
        staged.write_text("summary.json", json.dumps(summaries, indent=2) + "\n")
    print(f"results in {out}")
    return 0


# -- patrol frontier ------------------------------------------------------------------------
FRONTIER_FILES = ("frontier.png", "frontier_attack.png", "frontier.md", "summary.json",
                  "runs.jsonl")


def frontier_command(sub, name):
    p = sub.add_parser(name, help="gat_mat's efficiency / unpredictability trade-off over temperatures, "
                       "next to softmax's")
    p.add_argument("--map", required=True, help="bundled map name or a .yaml/.graph path")
    p.add_argument("--robots", type=positive_int, required=True, help="team size N")
    p.add_argument("--temperature", type=temperature_list, default=[0.25, 0.5, 1.0, 2.0, 4.0],
                   help="comma-separated temperatures (default 0.25,0.5,1,2,4)")
    p.add_argument("--softmax-temperature", type=temperature_list, default=list(SOFTMAX_SWEEP),
                   help="comma-separated softmax temperatures, in units of the ideal revisit "
                   "interval (default " + ",".join(f"{t:g}" for t in SOFTMAX_SWEEP) + ")")
    p.add_argument("--model", default="", help="model file (default: the bundled one)")
    p.add_argument("--idleness-weight", type=nonnegative_float, default=None, metavar="KAPPA",
                   help="gat_mat's idleness prior at every temperature (default: the model's; "
                        "0 = the network alone)")
    p.add_argument("--baselines", type=comma_items, default="greedy,cbls,random",
                   help="classic strategies drawn for reference, comma-separated; '' for none "
                        "(default greedy,cbls,random)")
    p.add_argument("--runs", type=positive_int, default=50)
    p.add_argument("--steps", type=positive_int, default=5000)
    p.add_argument("--seed", type=nonnegative_int, default=0,
                   help="base seed; run k uses seed + k (default 0)")
    add_attack_argument(p)
    add_jobs_argument(p)
    p.add_argument("--out", type=output_path, required=True,
                   help="directory for " + ", ".join(FRONTIER_FILES))
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(run=_run_frontier)


def _run_frontier(args):
    from tqdm import tqdm

    from patrol_sim.commands import load_team_map
    from patrol_sim.evaluation import resolve_policies, summarize
    from patrol_sim.files import StagedFiles
    from patrol_sim.tour import ideal_cyclic_agi

    from patrol_policy.frontier_comparison import comparison_markdown, compare_frontiers

    m = load_team_map(args)
    model = f",model={args.model}" if args.model else ""
    if "," in args.model or ":" in args.model:
        raise CLIError(f"--model path must not contain ',' or ':' ('{args.model}')")
    temps = args.temperature  # distinct: temperature_list refuses a repeat
    if args.idleness_weight is not None:
        model += f",idleness_weight={args.idleness_weight:g}"
    gat_specs = [f"gat_mat:temperature={t:g}{model}" for t in temps]
    soft_temps = args.softmax_temperature
    soft_specs = [f"softmax:temperature={t:g}" for t in soft_temps]
    base = [b.strip() for b in args.baselines]
    specs = resolve_policies(gat_specs + soft_specs + base)
    for s in specs[:len(temps)]:
        s.build(m, args.robots, 0)  # the model must load before any run
    out = prepare_output_dir(args.out, FRONTIER_FILES)
    with tqdm(total=args.runs * len(specs), desc="frontier", unit="run",
              disable=args.no_progress or None, file=sys.stderr, dynamic_ncols=True) as bar:
        results = _evaluate_with_bar(m, args.robots, specs, args.runs, args.steps, args.seed, bar,
                                     args.attack_durations, args.jobs)
    summary = summarize(results, {"map": m.name, "robots": args.robots, "runs": args.runs,
                                  "steps": args.steps, "seed": args.seed, "temperatures": temps,
                                  "softmax_temperatures": soft_temps,
                                  "model": args.model or "bundled",
                                  "idleness_weight": args.idleness_weight})
    ideal = ideal_cyclic_agi(m, args.robots, args.steps)
    summary["ideal_cyclic_agi"] = ideal
    labels = list(results)
    curves = _frontier_curves(summary, labels, temps, soft_temps)
    comparison = compare_frontiers([(x, y) for _, x, y in curves["gat_mat"]], curves["softmax"])
    summary["softmax_comparison"] = comparison.record()
    names = {label: f"gat_mat T={t:g}" for label, t in zip(labels, temps)}
    names.update({label: f"softmax t={t:g}"
                  for label, t in zip(labels[len(temps):], soft_temps)})
    columns = [*METRIC_COLUMNS[:2],
               ("AGI vs ideal cyclic", lambda e: f"{100 * (e['agi']['mean'] / ideal - 1):+.1f}%"),
               *attack_table_columns(summary, ("random", "timing"))]
    table = _markdown(*_table(summary, columns, names))
    verdict = comparison_markdown(comparison)
    with StagedFiles(out) as staged:
        plot_args = (summary, labels, (temps, soft_temps), ideal, f"{m.name}, N = {args.robots}")
        _frontier_plot(*plot_args, staged.path_for("frontier.png"))
        _frontier_attack_plot(*plot_args, staged.path_for("frontier_attack.png"))
        staged.write_text("frontier.md", f"# {m.name}, N = {args.robots}: {args.runs} runs, "
                          f"T = {args.steps}; ideal cyclic AGI {ideal:.2f}\n\n" + table
                          + "\n## gat_mat's frontier against softmax's\n\n" + verdict)
        staged.write_text("summary.json", json.dumps(summary, indent=2) + "\n")
        staged.write_text("runs.jsonl", "".join(json.dumps(x.record()) + "\n"
                                                for v in results.values() for x in v))
    print(f"map {m.name}, {args.robots} robots, T = {args.steps}, {args.runs} runs; "
          f"ideal cyclic AGI {ideal:.2f}")
    print(table, end="")
    print("\ngat_mat's frontier against softmax's:\n" + verdict, end="")
    print(f"results in {out}")
    return 0


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _frontier_curves(summary, labels, temps, soft_temps, y=None) -> dict:
    """gat_mat's and softmax's points (temperature, AGI, y), in sweep order; y(label) defaults
    to the mean H_G (a point whose y is None is left out)."""
    pol = summary["policies"]
    y = y or (lambda lab: pol[lab]["entropy"]["mean"])
    soft_labels = labels[len(temps):len(temps) + len(soft_temps)]
    return {name: [(t, pol[lab]["agi"]["mean"], y(lab)) for t, lab in zip(ts, labs)
                   if y(lab) is not None]
            for name, ts, labs in (("gat_mat", temps, labels), ("softmax", soft_temps, soft_labels))}


_CURVE_STYLE = {"gat_mat": ("-o", "tab:blue", "T"), "softmax": ("--^", "tab:orange", "t")}


def _frontier_panel(ax, curves, baselines, ideal, ylabel, title):
    """One frontier panel: each curve (gat_mat's, softmax's) a line of (temperature, AGI, y)
    points, the baselines as (label, AGI, AGI std, y, y std) points with error bars (y None:
    not drawn, its marker kept for it so that every panel marks a baseline alike)."""
    for name, points in curves.items():
        fmt, color, symbol = _CURVE_STYLE[name]
        if points:
            ax.plot([g[1] for g in points], [g[2] for g in points], fmt, color=color, label=name)
        for t, x, y in points:
            ax.annotate(f"{symbol}={t:g}", (x, y), textcoords="offset points", xytext=(5, 4),
                        fontsize=8, color=color)
    markers = "sDvP*X"
    colors = ("tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive")  # not the curves'
    for k, (lab, x, xerr, y, yerr) in enumerate(baselines):
        if y is None:
            continue
        ax.errorbar(x, y, xerr=xerr, yerr=yerr, fmt=markers[k % len(markers)], capsize=3,
                    color=colors[k % len(colors)], label=lab)
    ax.axvline(ideal, linestyle="--", color="tab:gray", linewidth=1, label="ideal cyclic AGI")
    ax.set_xlabel("AGI (steps, lower is more efficient)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)


def _frontier_plot(summary, labels, sweeps, ideal, title, path):
    plt = _pyplot()
    pol = summary["policies"]
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    curves = _frontier_curves(summary, labels, *sweeps)
    base = [(lab, pol[lab]["agi"]["mean"], pol[lab]["agi"]["std"], pol[lab]["entropy"]["mean"],
             pol[lab]["entropy"]["std"]) for lab in labels[sum(map(len, sweeps)):]]
    _frontier_panel(ax, curves, base, ideal, "H_G (nats, higher is less predictable)",
                    f"{title}: efficiency vs unpredictability")
    fig.tight_layout()
    fig.savefig(path, format="png", dpi=120)
    plt.close(fig)


def _frontier_attack_plot(summary, labels, sweeps, ideal, title, path):
    """AGI against the timing attacker's capture probability, one panel per attack duration
    (a policy whose runs all left it undefined is not drawn): up and to the left is efficient
    and hard to time."""
    plt = _pyplot()
    pol = summary["policies"]
    durations = [str(d) for d in summary["inputs"]["attack_durations"]]
    fig, axes = plt.subplots(1, len(durations), figsize=(5.2 * len(durations), 4.6), squeeze=False)
    for ax, d in zip(axes[0], durations):
        timing = {lab: pol[lab]["attacks"][d]["timing"] for lab in labels}
        curves = _frontier_curves(summary, labels, *sweeps,
                                  y=lambda lab: timing[lab] and timing[lab]["mean"])
        base = [(lab, pol[lab]["agi"]["mean"], pol[lab]["agi"]["std"],
                 *((timing[lab]["mean"], timing[lab]["std"]) if timing[lab] else (None, None)))
                for lab in labels[sum(map(len, sweeps)):]]
        _frontier_panel(ax, curves, base, ideal, "timing attacker caught (probability)",
                        f"attack of d = {d} steps")
    fig.suptitle(f"{title}: efficiency vs capture of a timed attack")
    fig.tight_layout()
    fig.savefig(path, format="png", dpi=120)
    plt.close(fig)


# -- patrol calibrate -----------------------------------------------------------------------
def rule_list(text: str) -> list[str]:
    from patrol_policy.plugin import TARGET_RULES

    rules = [r.strip() for r in comma_items(text)]  # an empty item is refused, not skipped
    bad = [r for r in rules if r not in TARGET_RULES]
    if not rules or bad:
        raise argparse.ArgumentTypeError(f"expected comma-separated target rules "
                                         f"({', '.join(TARGET_RULES)}), got '{text}'")
    repeated = next((r for i, r in enumerate(rules) if r in rules[:i]), None)
    if repeated is not None:
        raise argparse.ArgumentTypeError(f"target rule {repeated} given twice in '{text}'")
    return rules


def calibrate_command(sub, name):
    from patrol_policy import calibration as cal

    p = sub.add_parser(name, help="choose a model's temperature for one map and team by "
                       "simulation against greedy (no training) and write a model file that "
                       "runs at it")
    p.add_argument("--map", required=True, help="bundled map name or a .yaml/.graph path")
    p.add_argument("--robots", type=positive_int, required=True, help="team size N")
    p.add_argument("--model", default="",
                   help="model file (.pt or .npz) or bundled model name (default: the one "
                   "gat_mat takes for this map and team)")
    p.add_argument("--temperature", type=temperature_list, default=list(cal.TEMPERATURES),
                   help="comma-separated candidate temperatures (default "
                   + ",".join(f"{t:g}" for t in cal.TEMPERATURES) + ")")
    p.add_argument("--targets", type=rule_list, default=None,
                   help="comma-separated target rules to try (default: the model's own)")
    p.add_argument("--idleness-weights", type=idleness_weight_list, default=None,
                   help="comma-separated idleness weights κ to try with every temperature "
                   "(default: the model's own only)")
    p.add_argument("--budget", type=positive_float, default=cal.BUDGET,
                   help=f"the most AGI allowed, as a multiple of the baseline's (default "
                   f"{cal.BUDGET:g})")
    p.add_argument("--baseline", default="greedy",
                   help="the strategy the budget refers to, NAME[:k=v,...] (default greedy)")
    p.add_argument("--runs", type=positive_int, default=cal.RUNS,
                   help=f"runs per candidate (default {cal.RUNS})")
    p.add_argument("--steps", type=positive_int, default=cal.STEPS,
                   help=f"horizon T (default {cal.STEPS})")
    p.add_argument("--seed", type=nonnegative_int, default=cal.SEED,
                   help=f"base seed; run k uses seed + k (default {cal.SEED})")
    add_jobs_argument(p)
    p.add_argument("--out", required=True, type=output_path,
                   help="the calibrated model file to write: .pt, or "
                   ".npz for an inference file (patrol export)")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(run=_run_calibrate)


def _run_calibrate(args):
    from tqdm import tqdm

    from patrol_sim.commands import load_team_map
    from patrol_sim.evaluation import resolve_policies

    from patrol_policy.calibration import calibrate, calibration_markdown
    from patrol_policy.plugin import (load_cached, model_idleness_weight, model_targets,
                                      resolve_model)

    m = load_team_map(args)
    out = Path(args.out)
    if out.suffix not in (".pt", ".npz"):
        raise CLIError(f"--out must name a .pt or .npz file, got '{args.out}'")
    resolve_policies([args.baseline])  # every argument checked before the model's note
    source, note = resolve_model(args.model, m, args.robots)
    if source.exists() and out.exists() and out.resolve() == source.resolve():
        raise CLIError(f"--out '{args.out}' is the model being calibrated; write a new file")
    if out.suffix == ".pt" and source.suffix == ".npz":
        raise CLIError(f"--out: a model file (.pt) needs a .pt model to start from, and "
                       f"'{source}' is an inference file; write --out as .npz")
    prepare_output_file(out)  # before the minutes of runs, not after them
    (cfg, _), meta = load_cached(source)
    if note:
        print(note, file=sys.stderr)
    rules = args.targets or [model_targets(meta, cfg, "")]
    temps = args.temperature  # distinct: temperature_list refuses a repeat
    weights = args.idleness_weights  # None: the model's own κ, which the file keeps
    total = args.runs * (1 + len(temps) * len(rules) * len(weights or [None]))
    with tqdm(total=total, desc="calibrate", unit="run", disable=args.no_progress or None,
              file=sys.stderr, dynamic_ncols=True) as bar:
        result = calibrate(m, args.robots, str(source), temps, rules, args.budget,
                           args.baseline, args.runs, args.steps, args.seed,
                           progress=lambda label, run: bar.update(1), jobs=args.jobs,
                           idleness_weights=weights)
    record = result.record()
    record["model"] = args.model or source.stem
    # the κ the chosen candidate ran at: the model's own unless swept
    record["idleness_weight"] = model_idleness_weight(meta, result.chosen.idleness_weight)
    record["command"] = "patrol " + " ".join(shlex.quote(a) for a in args.argv)
    # the chosen temperature is this map and team's: a dense-team rule would override it
    calibrated = {k: v for k, v in meta.items() if k != "temperature_below"}
    calibrated.update(temperature=result.chosen.temperature, targets=result.chosen.targets,
                      idleness_weight=record["idleness_weight"], calibration=record)
    _write_model(source, out, calibrated)
    print(f"map {m.name}, {args.robots} robots; model {record['model']}, idleness weight "
          f"{record['idleness_weight']:g}")
    print(calibration_markdown(result), end="")
    print(f"wrote {out} (gat_mat:model={out} runs at temperature "
          f"{result.chosen.temperature:g}, targets {result.chosen.targets})")
    return 0


def _write_model(source: Path, out: Path, meta: dict | None = None) -> None:
    """The weights of `source` with `meta` (default: its own) as a model file (.pt) or an
    inference file (.npz)."""
    from patrol_policy.inference_model import read_inference_model, save_inference_model

    if source.suffix == ".npz":
        cfg, weights, own = read_inference_model(source)
        save_inference_model(out, cfg, weights, own if meta is None else meta)
        return
    from patrol_policy.checkpoint import load_model, save_checkpoint
    from patrol_policy.fast_forward import state_arrays

    net, own = load_model(source)
    if out.suffix == ".npz":
        save_inference_model(out, net.cfg, state_arrays(net), own if meta is None else meta)
    else:
        save_checkpoint(out, net, own if meta is None else meta)


# -- patrol export --------------------------------------------------------------------------
def export_command(sub, name):
    p = sub.add_parser(name, help="write a model as an inference file (.npz) that gat_mat "
                       "decodes without torch")
    p.add_argument("--model", required=True,
                   help="model file (.pt) or bundled model name, e.g. universal")
    p.add_argument("--out", required=True, type=output_path,
                   help="the inference file to write (.npz)")
    p.set_defaults(run=_run_export)


def _run_export(args):
    from patrol_policy.plugin import bundled_model_named, is_model_name

    source = bundled_model_named(args.model) if is_model_name(args.model) else Path(args.model)
    out = Path(args.out)
    if source.suffix != ".pt":
        raise CLIError(f"--model must be a model file (.pt) or a bundled model's name, got "
                       f"'{args.model}'")
    if out.suffix != ".npz":
        raise CLIError(f"--out must name a .npz file, got '{args.out}'")
    prepare_output_file(out)
    _write_model(source, out)
    print(f"wrote {out} (gat_mat:model={out} decodes it without torch)")
    return 0
