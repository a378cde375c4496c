"""The hyper-parameters of a PPO training (ppo.py), in one dataclass with the paper's defaults
where it gives them. Apart from ppo.py, so that `patrol train` parses and checks its flags
without importing torch: a bad flag is refused in about a second."""

from __future__ import annotations

from dataclasses import dataclass, fields

from patrol_policy.distribution import MapDistribution
from patrol_policy.features import check_feature_set
from patrol_policy.net_config import NetConfig


@dataclass
class PPOConfig:
    map: str = "grid"
    robots: int = 3
    seed: int = 0
    episodes: int = 2000  # training episodes in total
    num_envs: int = 16  # episodes collected per update (engines run at once)
    steps: int = 1000  # episode length T during training
    rollout_steps: int = 0  # steps of the episodes per update; 0 = whole episodes
    order: str = "id"
    # network
    feature_set: str = "extended"
    d_model: int = 32
    heads: int = 4
    gat_blocks: int = 1
    critic_time: bool = False  # the critic also reads t / steps (network.py)
    global_blocks: int = 0  # all-node attention blocks after the GAT ones (network.py)
    d_ff: int = 64
    tanh_clip: float = 10.0
    exclusive_targets: bool = False  # never a neighbour claimed in the buffer (network.py)
    # algorithm
    lr: float = 5e-4
    anneal_lr: bool = True
    gamma: float = 0.99
    gae_lambda: float = 0.95  # 0 = the paper's TD(0) advantage
    clip_coef: float = 0.2
    update_epochs: int = 4
    minibatches: int = 4
    ent_coef: float = 0.01  # the initial one when target_entropy > 0
    target_entropy: float = 0.0  # nats per decision; 0 = keep ent_coef fixed
    ent_lr: float = 1.0  # step of log(ent_coef) per update and nat of entropy error
    hg_bonus: float = 0.0  # interval-surprise bonus per visit (vec_env.py); 0 = the paper's reward
    hg_weight: float = 0.0  # λ of the H_G reward (vec_env.py): AGI per nat of H_G; 0 = paper's
    hg_credit: str = "telescoped"  # its increments weighed by T (sum = λ·H_G) or "steady": by t
    # (checked by VecPatrolEnv, which uses it)
    hg_weight_max: float = 0.0  # > hg_weight: each episode's λ ~ U[hg_weight, hg_weight_max],
    # read by the network as an input (weight-conditioned); 0 = one λ, not an input
    ent_coef_min: float = 0.005  # bounds of the adapted coefficient: the floor keeps it from
    ent_coef_max: float = 0.5  # sinking so low early (entropy above target) that it lags later
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    target_tau: float = 0.1  # Polyak step of the target critic per update
    norm_adv: bool = True
    max_minutes: float = 0.0  # stop (and save) before the next batch of episodes would end past
    # this much training time, as long as the last batch took; 0 = no limit
    stop_after: int = 0  # stop (and save) after this many episodes, the lr schedule still
    # running to `episodes`: reruns a training that `max_minutes` stopped exactly; 0 = no stop
    threads: int = 1  # small tensors: more threads mostly add contention on a shared CPU
    # distribution training (distribution.py): generated families (comma-separated) with
    # nodes_min..nodes_max patrol nodes, or every map file of maps_dir, instead of `map`; and
    # teams of robots..robots_max (0 = `robots` only)
    families: str = ""
    nodes_min: int = 10
    nodes_max: int = 40
    maps_dir: str = ""
    robots_max: int = 0
    map_pool: int = 64  # generated maps per family that episodes draw from
    envs_per_map: int = 1  # consecutive episodes that share one draw (acting batched over them)
    init: str = ""  # model file the weights start from (fine-tuning); "" = random weights
    idleness_weight: float = 0.0  # κ of the idleness prior in the policy trained; 0 = none

    @property
    def weight_conditioned(self) -> bool:
        return self.hg_weight_max > 0

    @property
    def distributed(self) -> bool:
        """Episodes draw their map and team (else every episode runs `map` with `robots`)."""
        return bool(self.families or self.maps_dir) or self.robots_max > self.robots

    def distribution(self) -> MapDistribution:
        fams = tuple(f.strip() for f in self.families.split(",") if f.strip())
        return MapDistribution(self.seed, self.robots, self.robots_max, fams, self.nodes_min,
                               self.nodes_max, self.maps_dir,
                               "" if fams or self.maps_dir else self.map, self.map_pool)

    def describe(self) -> str:
        """What it trains on, in words: the map (and team), or the distribution."""
        team = (f"N = {self.robots}" if self.robots_max <= self.robots
                else f"N = {self.robots}..{self.robots_max}")
        if self.families:
            return f"{self.families} ({self.nodes_min}..{self.nodes_max} nodes), {team}"
        return f"{self.maps_dir or self.map}, {team}"

    def net_config(self) -> NetConfig:
        return NetConfig(self.feature_set, self.d_model, self.heads, self.gat_blocks, self.d_ff,
                         self.tanh_clip, self.critic_time, self.global_blocks,
                         self.weight_conditioned, self.exclusive_targets)

    def check(self) -> "PPOConfig":
        check_feature_set(self.feature_set)
        for name in ("episodes", "num_envs", "steps", "update_epochs", "minibatches", "threads",
                     "d_model", "heads", "gat_blocks", "d_ff", "robots"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be at least 1 (got {getattr(self, name)})")
        if self.d_model % self.heads:
            raise ValueError(f"d_model {self.d_model} is not a multiple of heads {self.heads}")
        if self.global_blocks < 0:
            raise ValueError(f"global_blocks must not be negative (got {self.global_blocks})")
        if self.envs_per_map < 1 or self.num_envs % self.envs_per_map:
            raise ValueError(f"envs_per_map must divide the {self.num_envs} episodes of a batch "
                             f"(got {self.envs_per_map})")
        if self.rollout_steps < 0:
            raise ValueError(f"rollout_steps must not be negative (got {self.rollout_steps})")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1] (got {self.gamma})")
        if not 0.0 <= self.gae_lambda <= 1.0:
            raise ValueError(f"gae_lambda must be in [0, 1] (got {self.gae_lambda})")
        if not 0.0 < self.target_tau <= 1.0:
            raise ValueError(f"target_tau must be in (0, 1] (got {self.target_tau})")
        if self.lr <= 0:
            raise ValueError(f"lr must be positive (got {self.lr})")
        if min(self.ent_coef, self.target_entropy, self.ent_lr, self.hg_bonus, self.hg_weight,
               self.idleness_weight) < 0:
            raise ValueError("ent_coef, target_entropy, ent_lr, hg_bonus, hg_weight and "
                             "idleness_weight must not be negative")
        if self.hg_weight_max and not self.hg_weight_max > self.hg_weight:
            raise ValueError(f"hg_weight_max must be 0 or above hg_weight {self.hg_weight} (got "
                             f"{self.hg_weight_max})")
        if not 0 < self.ent_coef_min <= self.ent_coef_max:
            raise ValueError("need 0 < ent_coef_min <= ent_coef_max")
        if self.target_entropy > 0 and not 0 < self.ent_coef <= self.ent_coef_max:
            raise ValueError(f"with target_entropy the initial ent_coef must be in (0, "
                             f"{self.ent_coef_max}] (got {self.ent_coef})")
        return self

    def resume_conflict(self, old: "PPOConfig", same_map: bool = False) -> str | None:
        """The first setting in which this config, resuming a training, differs from the
        checkpoint's `old`, as "FLAG VALUE differs from the checkpoint's VALUE", else None.
        Everything that shaped the earlier updates must stay; only the budget and the threads
        (RESUMABLE) may change between sittings. `same_map`: the map (or maps folder) given
        holds the checkpoint's graphs (compared by content by the trainer), so its path may
        differ."""
        for f in fields(self):
            key = f.name
            if key in RESUMABLE or (key in ("map", "maps_dir") and same_map):
                continue
            if getattr(self, key) != getattr(old, key):
                flag = FLAG_OF.get(key, f"config field {key}")
                return (f"{flag} {_flag_value(self, key)} differs from the checkpoint's "
                        f"{_flag_value(old, key)}")
        return None

    @classmethod
    def from_dict(cls, d: dict) -> "PPOConfig":
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})


# may change between the sittings of a training: how far it goes and how fast it runs, not what
# its updates are (the lr schedule follows `episodes`, docs/learned.md says so)
RESUMABLE = frozenset({"episodes", "max_minutes", "stop_after", "threads"})

# the `patrol train` flag of each field it sets (the others are fixed by the code)
FLAG_OF = {"map": "--map", "robots": "--robots", "robots_max": "--robots", "seed": "--seed",
           "num_envs": "--envs", "steps": "--steps", "rollout_steps": "--rollout-steps",
           "feature_set": "--features", "d_model": "--d-model", "gat_blocks": "--gat-blocks",
           "critic_time": "--critic-time", "global_blocks": "--global-blocks",
           "exclusive_targets": "--targets", "lr": "--lr", "gamma": "--gamma",
           "gae_lambda": "--gae-lambda", "update_epochs": "--epochs",
           "minibatches": "--minibatches", "ent_coef": "--ent-coef",
           "target_entropy": "--target-entropy", "ent_lr": "--ent-lr", "hg_bonus": "--hg-bonus",
           "hg_weight": "--hg-weight", "hg_credit": "--hg-credit",
           "hg_weight_max": "--hg-weight-max", "families": "--families", "nodes_min": "--nodes",
           "nodes_max": "--nodes", "maps_dir": "--maps-dir", "map_pool": "--map-pool",
           "envs_per_map": "--envs-per-map", "init": "--init",
           "idleness_weight": "--idleness-weight"}


def _flag_value(cfg: PPOConfig, key: str) -> str:
    """A field's value as its flag is written (a range for --robots and --nodes)."""
    if key in ("robots", "robots_max"):
        return (f"{cfg.robots}-{cfg.robots_max}" if cfg.robots_max > cfg.robots
                else str(cfg.robots))
    if key in ("nodes_min", "nodes_max"):
        return f"{cfg.nodes_min}-{cfg.nodes_max}"
    if key == "exclusive_targets":
        return "exclusive" if cfg.exclusive_targets else "shared"
    value = getattr(cfg, key)
    if isinstance(value, bool):
        return "on" if value else "off"
    return str(value) if value != "" else "(none)"
