"""The `gat_mat` policy plugin: the learned strategy for one robot.

`model` picks the weights: empty (default) = the bundled model trained for this map and team
size (models/<map>_n<N>.pt) when there is one and the map is that bundled map (its graph, not
just its name), else the bundled `universal` model (trained over generated maps and teams of
2-8, docs/universal.md); a bundled model's name (`universal`,
`grid_n3`); or a path to a model file from `patrol train` (.pt) or an inference file from
`patrol export` (.npz; a name has no folder and neither ending). A bundled model is decoded
from its shipped inference file, and any .npz without importing torch (inference_model.py).
With no model given, the policy's `note` says which one it chose; `patrol eval`, `patrol
launch` and the policy node show it, and `patrol eval` records it (`setup_record`). A model
file from `patrol calibrate` used on another map or team says so in the note too.
`temperature` divides the logits (lower = more efficient, higher = less predictable); 0 (the
default) means the model's calibrated temperature (`meta["temperature"]`, set by `patrol train
--default-temperature` after calibration on held-out seeds, or by `patrol calibrate` for one
map and team), or 1 for a model without one. A model may also carry temperatures for dense
teams (`meta["temperature_below"]`, [R, T] pairs set by `patrol train
--default-temperature-below R:T`): where the map and team's ideal revisit interval lap / N is
below R steps, the first such pair's T is the default instead, and the note says so. The
action is drawn from the robot's own random stream, so a run is deterministic given the seed.

`targets` is the decoder's rule for nodes other robots are heading to: "exclusive" masks every
neighbour that a robot earlier in the action buffer (travelling, or deciding before this one in
the round) is heading to, unless that leaves no move; "shared" (the paper's decoder) does not.
Empty (the default) means the model's stored rule (`meta["targets"]`, set by `patrol train
--default-targets` after calibration), else the one it was trained with (`--targets`). It acts
on the final logits only, so it can be switched for any model (network.py).

`idleness_weight` κ adds κ · I(v) / R to each neighbour's logit after the temperature divides
them (I(v) the neighbour's idleness, R the ideal revisit interval lap / N): the policy becomes
the product of the model at its temperature and `softmax` at temperature 1 / κ, a pull toward
greedy's choice that grows with κ (greedy's argmax in the limit). Masked neighbours stay
masked. A negative value (the default) means the model's stored `meta["idleness_weight"]` (set
by `patrol train --default-idleness-weight`), 0 for a model without one; 0 is the paper's
decoder. A model trained with the prior (`patrol train --idleness-weight K`, recorded as
`meta["trained_idleness_weight"]`) has it in its policy: K · I(v) / R is added to its logits
before the temperature divides them, so T = 1 is the policy it was trained as and a low
temperature its most likely moves; `idleness_weight` adds to that.

`hg_weight` is for weight-conditioned models (`patrol train --hg-weight-max`): the λ of the H_G
reward the model acts for (AGI per nat of H_G), within the range it was trained on; 0 (the
default) means the model's stored
`meta["hg_weight"]`, else the middle of that range. A model without the input refuses any other
value.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

import numpy as np

from patrol_sim.cli import first_line
from patrol_sim.policy import Param, Policy, PolicyError

MODELS_DIR = Path(__file__).resolve().parent / "models"

_models: dict[str, tuple[float, object, dict]] = {}  # path -> (mtime, net, meta)


@functools.cache
def _blas_controller():
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def one_blas_thread():
    """A context in which numpy's BLAS runs on one thread. A decision's products are small
    ((M, 32) by (32, 64) on a map of M nodes): a second BLAS thread buys nothing there and
    spins on a core that another policy node, the simulator or a second evaluation needs,
    which made decisions several times slower on a busy machine. About 13 µs a call."""
    return _blas_controller().limit(limits=1, user_api="blas")


TARGET_RULES = ("shared", "exclusive")


def bundled_model_path(map_name: str, robots: int) -> Path:
    return MODELS_DIR / f"{map_name}_n{int(robots)}.pt"


def bundled_models() -> list[str]:
    return sorted(p.stem for p in MODELS_DIR.glob("*.pt")) if MODELS_DIR.is_dir() else []


def _bundled_list() -> str:
    return ", ".join(bundled_models()) or "none"


def is_model_name(model: str) -> bool:
    """A bare name (no folder, no .pt or .npz): a bundled model's, e.g. `universal` or `grid_n3`."""
    return (bool(model) and "/" not in model and os.sep not in model
            and not model.endswith((".pt", ".npz")))


def bundled_model_named(name: str) -> Path:
    """The bundled model file of that name; PolicyError (one line) when none is bundled."""
    path = MODELS_DIR / f"{name}.pt"
    if not path.is_file():
        raise PolicyError(f"gat_mat: no bundled model named '{name}' (bundled: "
                          f"{_bundled_list()}); a model file is given by a path ending in .pt or .npz")
    return path


UNIVERSAL = "universal"


def resolve_model(model: str, patrol_map, robots: int) -> tuple[Path, str]:
    """`model` as gat_mat takes it -> (model file, note). A bundled model's name or a model file
    is taken as given (no note; `patrol_map` is not read); empty picks the bundled model of this
    map and team when the map is the bundled map of its name (the same graph: a per-map model
    knows that graph, not the name), else the universal one, and the note says which (one
    line)."""
    if is_model_name(model):
        return bundled_model_named(model), ""
    if model:
        return Path(model).expanduser(), ""
    name = patrol_map.name
    path = bundled_model_path(name, robots)
    other_graph = path.is_file() and not _is_bundled_map(patrol_map)
    if path.is_file() and not other_graph:
        return path, f"gat_mat: map '{name}' with {robots} robots: its per-map model {path.stem}"
    universal = MODELS_DIR / f"{UNIVERSAL}.pt"
    if not universal.is_file():
        raise PolicyError(f"gat_mat: no bundled model for map '{name}' with {robots} robots "
                          f"and no universal model (bundled: {_bundled_list()}); train one "
                          f"with `patrol train` and pass model=PATH")
    if other_graph:
        return universal, (f"gat_mat: map '{name}' is not the bundled map '{name}' (another "
                           f"graph); using the universal model (model=universal)")
    return universal, (f"gat_mat: no per-map model for map '{name}' with {robots} robots; "
                       f"using the universal model (model=universal)")


@functools.lru_cache(maxsize=None)
def _bundled_digest(name: str) -> str:
    from patrol_sim.maps import bundled_maps_dir, load_map

    path = bundled_maps_dir() / f"{name}.yaml"
    return load_map(path).graph_digest if path.is_file() else ""


def _is_bundled_map(patrol_map) -> bool:
    """Whether a map is the bundled map of its name: the same patrol nodes and action edges."""
    return _bundled_digest(patrol_map.name) == patrol_map.graph_digest


def _trained_for(meta: dict, map_name: str, robots: int) -> bool:
    """Whether a model's training was on this map and team, or over a distribution of maps (as
    far as its metadata tells: a model without that record counts as trained for it)."""
    trained_on = meta.get("map")
    if "distribution" in meta or not trained_on:
        return True
    same_map = trained_on == map_name or Path(str(trained_on)).stem == map_name
    return same_map and meta.get("robots") in (None, robots)


def inference_path(path: Path) -> Path:
    """The file gat_mat decodes from: for a bundled model its inference form (.npz, no torch
    needed; inference_model.py) when that is shipped, else the file itself."""
    if path.suffix == ".pt" and path.parent == MODELS_DIR and path.with_suffix(".npz").is_file():
        return path.with_suffix(".npz")
    return path


def _read_model(path: Path):
    """(network shape, numpy mirror, meta) of a model file: an inference file without torch, a
    model file (.pt) through torch."""
    from patrol_policy.fast_forward import NumpyGatMat

    if path.suffix == ".npz":
        from patrol_policy.inference_model import InferenceModelError, read_inference_model

        try:
            cfg, weights, meta = read_inference_model(path)
            fast = NumpyGatMat(cfg, weights)
            fast.probe()
            return cfg, fast, meta
        except InferenceModelError as exc:
            raise PolicyError(f"gat_mat: {exc}") from None
        except KeyError as exc:
            raise PolicyError(f"gat_mat: model file '{path}' does not fit its network "
                              f"(it lacks weights {exc})") from None
        except (ValueError, IndexError, TypeError) as exc:  # a weight of the wrong shape
            first = first_line(exc)
            raise PolicyError(f"gat_mat: model file '{path}' does not fit its network "
                              f"({first})") from None
    from patrol_policy.checkpoint import CheckpointError, load_model

    try:
        net, meta = load_model(path)
    except CheckpointError as exc:
        raise PolicyError(f"gat_mat: {exc}") from None
    return net.cfg, NumpyGatMat.from_net(net), meta


def load_cached(path: Path):
    """((network shape, numpy mirror), meta), loaded once per file and process (reloaded if the
    file changes)."""
    key = str(path.resolve()) if path.exists() else str(path)
    try:
        mtime = path.stat().st_mtime
    except OSError:
        mtime = None
    hit = _models.get(key)
    if hit is None or hit[0] != mtime:
        cfg, fast, meta = _read_model(path)
        hit = _models[key] = (mtime, (cfg, fast), meta)
    return hit[1], hit[2]


def _stored_number(meta: dict, key: str, default: float, zero_ok: bool) -> float:
    """A decoder default a model file carries: a finite number, positive (or >= 0 if
    `zero_ok`), `default` when the file has none."""
    v = meta.get(key, default)
    try:
        v = float(v)
    except (TypeError, ValueError):
        raise PolicyError(f"gat_mat: model {key} {v!r} is not a number") from None
    if not ((v >= 0 if zero_ok else v > 0) and np.isfinite(v)):
        raise PolicyError(f"gat_mat: model {key} {v!r} is not "
                          f"{'a non-negative number' if zero_ok else 'positive'}")
    return v


def model_temperature(meta: dict) -> float:
    """The calibrated default temperature a model file carries, 1 without one."""
    return _stored_number(meta, "temperature", 1.0, zero_ok=False)


def temperatures_below(meta: dict) -> list[tuple[float, float]]:
    """The model's default temperatures for dense teams: (R, T) pairs, R ascending, each
    positive and finite ([] for a model without them)."""
    pairs = meta.get("temperature_below") or []
    try:
        out = [(float(r), float(t)) for r, t in pairs]
    except (TypeError, ValueError):
        raise PolicyError(f"gat_mat: model temperature_below {pairs!r} is not a list of "
                          f"[R, T] number pairs") from None
    if not all(r > 0 and t > 0 and np.isfinite(r) and np.isfinite(t) for r, t in out) or any(
            a[0] >= b[0] for a, b in zip(out, out[1:])):
        raise PolicyError(f"gat_mat: model temperature_below {pairs!r} needs positive "
                          f"numbers with R strictly ascending")
    return out


def default_temperature(meta: dict, revisit_interval: float) -> tuple[float, float | None]:
    """(the temperature a model runs at when none is given, the R bound of its dense-team pair
    that chose it, None when the model's one temperature did) for a team whose ideal revisit
    interval is `revisit_interval` steps."""
    for bound, temperature in temperatures_below(meta):
        if revisit_interval < bound:
            return temperature, bound
    return model_temperature(meta), None


def model_idleness_weight(meta: dict, requested: float) -> float:
    """The idleness weight a policy runs with: the requested one (>= 0), else the model's
    stored one, else 0."""
    return requested if requested >= 0 else _stored_number(meta, "idleness_weight", 0.0,
                                                          zero_ok=True)


def model_trained_idleness_weight(meta: dict) -> float:
    """The idleness prior a model was trained with (`patrol train --idleness-weight`), 0 for
    one trained as the network alone: part of its policy, added before the temperature."""
    return _stored_number(meta, "trained_idleness_weight", 0.0, zero_ok=True)


def model_targets(meta: dict, cfg, requested: str) -> str:
    """The target rule a policy runs with: the requested one, else the model's stored one,
    else the one it was trained with."""
    rule = requested or meta.get("targets") or ("exclusive" if cfg.exclusive_targets
                                                 else "shared")
    if rule not in TARGET_RULES:
        raise PolicyError(f"gat_mat: model target rule {rule!r} is not one of "
                          f"{', '.join(TARGET_RULES)}")
    return rule


def model_hg_weight(meta: dict, cfg, requested: float) -> float | None:
    """The λ a weight-conditioned model acts for (None for other models), checked against the
    range it was trained on."""
    if not cfg.weight_input:
        if requested:
            raise PolicyError("gat_mat: hg_weight is only for weight-conditioned models "
                              "(patrol train --hg-weight-max); this model has no λ input")
        return None
    try:
        lo, hi = (float(v) for v in meta["hg_weight_range"])
        weight = float(requested or meta.get("hg_weight", (lo + hi) / 2))
    except (KeyError, TypeError, ValueError):
        raise PolicyError("gat_mat: the model's hg_weight_range / hg_weight metadata is "
                          "missing or not numbers") from None
    if not lo <= weight <= hi:
        raise PolicyError(f"gat_mat: hg_weight {weight:g} is outside the model's training range "
                          f"[{lo:g}, {hi:g}]")
    return weight


class GatMatPolicy(Policy):
    name = "gat_mat"
    params = {
        "model": Param(str, "", "model file (.pt, or .npz from `patrol export`) or bundled "
                       "model name (universal, grid_n3, ...); empty = the bundled model for "
                       "this map and team size, else universal"),
        "temperature": Param(float, 0.0, "divides the logits: < 1 more efficient, > 1 less "
                             "predictable; 0 = the model's calibrated one (1 if it has none)",
                             check=lambda v: v >= 0, check_doc="non-negative"),
        "targets": Param(str, "", "exclusive: never a node another robot is already heading "
                         "to (unless no other move); shared: the paper's decoder; empty = the "
                         "model's rule", check=lambda v: v in ("", *TARGET_RULES),
                         check_doc="'', " + " or ".join(TARGET_RULES)),
        "idleness_weight": Param(float, -1.0, "κ: adds κ · idleness / (lap / N) to each "
                                 "neighbour's logit after the temperature, a pull toward greedy; "
                                 "0 = none (the paper's decoder); negative = the model's stored "
                                 "one (0 if it has none)"),
        "hg_weight": Param(float, 0.0, "λ of a weight-conditioned model (AGI per nat of H_G, "
                           "within its training range); 0 = the model's default",
                           check=lambda v: v >= 0, check_doc="non-negative"),
    }

    @classmethod
    def validate_params(cls, params: dict) -> dict:
        values = super().validate_params(params)
        if values["model"]:  # a model given by name or file is read now (once per process), so
            # a missing or bad one is refused where the parameters are checked: a policy node's
            # start-up or live change, not the first run
            load_cached(inference_path(resolve_model(values["model"], None, 0)[0]))
        return values

    def __init__(self, patrol_map, robot_id, num_robots, rng, **params):
        super().__init__(patrol_map, robot_id, num_robots, rng, **params)
        from patrol_policy.features import map_context

        self.model_path, self.note = resolve_model(self.p.model, patrol_map, num_robots)
        (self.cfg, self.fast), self.meta = load_cached(inference_path(self.model_path))
        calibrated = self.meta.get("calibration")  # `patrol calibrate` chose its temperature
        if calibrated and (calibrated.get("map"), calibrated.get("robots")) != (
                patrol_map.name, num_robots):
            self.note = (f"gat_mat: model {self.model_path.name} was calibrated for map "
                         f"'{calibrated.get('map')}' with {calibrated.get('robots')} robots, "
                         f"not '{patrol_map.name}' with {num_robots}")
        elif not calibrated and not self.note and not _trained_for(self.meta, patrol_map.name,
                                                                   num_robots):
            self.note = (f"gat_mat: model {self.model_path.name} was trained on map "
                         f"'{self.meta.get('map')}' with {self.meta.get('robots')} robots, not "
                         f"'{patrol_map.name}' with {num_robots} (it runs on any map; "
                         f"model=universal was trained for maps it never saw)")
        self.feature_set = self.cfg.feature_set
        self.ctx = map_context(patrol_map, num_robots)
        self.temperature = self.p.temperature
        if not self.temperature:
            self.temperature, bound = default_temperature(self.meta, self.ctx.time_scale)
            if bound is not None:  # a dense team: say why this temperature
                self.note = "; ".join(filter(None, (self.note, (
                    f"gat_mat: ideal revisit interval {self.ctx.time_scale:.1f} steps, below "
                    f"{bound:g}: the model's temperature {self.temperature:g} for dense "
                    f"teams"))))
        self.hg_weight = model_hg_weight(self.meta, self.cfg, self.p.hg_weight)
        self.idleness_weight = model_idleness_weight(self.meta, self.p.idleness_weight)
        self.trained_idleness_weight = model_trained_idleness_weight(self.meta)
        self.exclusive = model_targets(self.meta, self.cfg, self.p.targets) == "exclusive"
        from patrol_policy.features import VisitMemory, uses_memory

        self.memory = VisitMemory(patrol_map.num_patrol) if uses_memory(self.feature_set) else None

    def setup_record(self) -> dict:
        # what the parameters leave to the model: with no model given, which file it is
        return {"model": str(self.model_path), "temperature": self.temperature,
                "targets": "exclusive" if self.exclusive else "shared",
                "idleness_weight": self.idleness_weight}

    def probabilities(self, obs, buffer) -> np.ndarray:
        """Action distribution over the neighbour slots of the robot's node (float64)."""
        from patrol_policy.features import decision_inputs, idleness_prior, observation_decision

        if self.memory is not None:  # idempotent: a second call for one observation adds nothing
            self.memory.update(obs.last_visit)
        inp = decision_inputs(self.ctx, self.feature_set, self.num_robots,
                              [observation_decision(obs, self.robot_id, buffer, self.memory)],
                              self.hg_weight)
        # numpy mirror of the torch network for one decision (fast_forward.py): same numbers,
        # a fraction of torch's per-operator overhead
        with one_blas_thread():
            h = self.fast.encode(inp.x, self.ctx.gat_idx, self.ctx.gat_mask)
            logits = self.fast.logits(h, inp.own, inp.buf_target, inp.buf_feat, inp.buf_len,
                                      self.ctx.nbr_idx, self.ctx.nbr_mask, self.exclusive)[0]
        z = logits.astype(np.float64)
        idleness = np.asarray(obs.idleness)[None]
        if self.trained_idleness_weight > 0:  # the policy the weights were trained as
            z = z + idleness_prior(self.ctx, inp.own, idleness, self.trained_idleness_weight,
                                   self.ctx.time_scale)[0]
        z = z / self.temperature
        if self.idleness_weight > 0:  # masked slots are -inf and stay so
            z += idleness_prior(self.ctx, inp.own, idleness, self.idleness_weight,
                                self.ctx.time_scale)[0]
        e = np.exp(z - z.max())
        return e / e.sum()

    def decide(self, obs, buffer):
        return sample_neighbour(self.map, obs.robot_node[self.robot_id],
                                self.probabilities(obs, buffer), self.rng)


def sample_neighbour(patrol_map, node: int, probs: np.ndarray, rng: np.random.Generator) -> int:
    """The neighbour of `node` drawn from `probs`, a law over its neighbour slots (as
    `GatMatPolicy.probabilities` gives it), with one draw of `rng`."""
    k = len(patrol_map.neighbours[node])
    cum = np.cumsum(probs[:k])  # softmax in float64 subtracts the max: finite, sums to ~1
    slot = int(np.searchsorted(cum, rng.random() * cum[-1], side="right"))
    return patrol_map.neighbours[node][min(slot, k - 1)]
