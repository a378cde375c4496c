"""A model's temperature chosen for one map and team by simulation (`patrol calibrate`).

No training: the model runs at each candidate temperature (and target rule, and idleness weight
κ when those are swept too) on the same seeded runs as a baseline strategy (greedy by default),
through the evaluation the CLI uses. The rule:
of the candidates whose mean AGI is at most `budget` x the baseline's, the one with the most
H_G (the least predictable within that efficiency budget); when none is, the one with the
lowest mean AGI (ties: the lower temperature, then the rule and weight listed first). The
calibrated model file is the model with that temperature, rule (and κ) as its defaults and the
whole table in `meta["calibration"]`, so `gat_mat:model=FILE` runs it without further
parameters.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from patrol_sim.evaluation import PolicySpec, evaluate, resolve_policies
from patrol_sim.maps import PatrolMap
from patrol_sim.policy import policy_class

# the defaults of `patrol calibrate`: from near the model's lowest AGI to well past greedy's
TEMPERATURES = (0.1, 0.2, 0.5, 1.0, 2.0, 4.0, 8.0)
BUDGET = 1.0        # AGI at most the baseline's
RUNS, STEPS, SEED = 4, 3000, 900000  # seeds far from the evaluations' (0-49, 1000+, 50000+)


@dataclass(frozen=True)
class Candidate:
    temperature: float
    targets: str
    agi: float            # mean over the runs
    entropy: float        # mean H_G over the runs
    within_budget: bool   # agi <= budget x the baseline's mean AGI
    idleness_weight: float = -1.0  # κ it ran at; negative: the model's own


@dataclass(frozen=True)
class Calibration:
    map: str
    robots: int
    baseline: str
    baseline_agi: float
    baseline_entropy: float
    budget: float
    runs: int
    steps: int
    seed: int
    candidates: list[Candidate]
    chosen: Candidate

    def record(self) -> dict:
        return asdict(self)


def choose(candidates: list[Candidate]) -> Candidate:
    """The rule of the module docstring; `candidates` in sweep order."""
    if not candidates:
        raise ValueError("calibration has no candidates")
    within = [c for c in candidates if c.within_budget]
    if within:  # max() keeps the first of equals: the sweep order breaks ties
        return max(within, key=lambda c: c.entropy)
    return min(candidates, key=lambda c: (c.agi, c.temperature))


def gat_spec(model: str, temperature: float, targets: str,
             idleness_weight: float = -1.0) -> PolicySpec:
    """gat_mat at one temperature, rule and κ (negative: the model's own), built directly (a
    model path may hold ',' or ':')."""
    cls = policy_class("gat_mat")
    params = cls.validate_params({"model": model, "temperature": temperature, "targets": targets,
                                  "idleness_weight": idleness_weight})
    label = f"gat_mat T={temperature:g} {targets}"
    if idleness_weight >= 0:
        label += f" k={idleness_weight:g}"
    return PolicySpec("gat_mat", params, label, cls)


def model_rule(patrol_map: PatrolMap, robots: int, model: str) -> str:
    """The target rule the model runs with when none is given (its stored or trained one)."""
    policy = gat_spec(model, 1.0, "").build(patrol_map, robots, 0)[0]  # a bad model fails here
    return "exclusive" if policy.exclusive else "shared"


def calibrate(patrol_map: PatrolMap, robots: int, model: str, temperatures=TEMPERATURES,
              rules=None, budget: float = BUDGET, baseline: str = "greedy", runs: int = RUNS,
              steps: int = STEPS, seed: int = SEED, progress=None, jobs: int = 1,
              idleness_weights=None) -> Calibration:
    """Run the baseline and the model at every (rule, idleness weight, temperature) on seeds
    seed .. seed+runs-1 and apply the rule. `rules` (default: the model's own),
    `idleness_weights` (default: the model's own κ only) and `temperatures` are in sweep order,
    rule-major; `jobs` worker processes share the runs (the same result for any)."""
    if not budget > 0:
        raise ValueError(f"budget must be positive, got {budget}")
    if not temperatures or any(not t > 0 for t in temperatures):
        raise ValueError("temperatures must be positive numbers")
    if idleness_weights is not None and (not idleness_weights
                                         or any(not k >= 0 for k in idleness_weights)):
        raise ValueError("idleness weights must be numbers >= 0")
    base_spec = resolve_policies([baseline])[0]
    rules = list(rules or [model_rule(patrol_map, robots, model)])
    weights = list(idleness_weights) if idleness_weights is not None else [-1.0]
    specs = [gat_spec(model, t, r, k) for r in rules for k in weights for t in temperatures]
    results = evaluate(patrol_map, robots, [base_spec, *specs], runs, steps, seed,
                       progress=progress, attacks=False, jobs=jobs)

    def means(label):
        batch = results[label]
        return (sum(r.metrics.agi for r in batch) / len(batch),
                sum(r.metrics.entropy for r in batch) / len(batch))

    base_agi, base_h = means(base_spec.label)
    candidates = []
    for spec in specs:
        agi, h = means(spec.label)
        candidates.append(Candidate(spec.params["temperature"], spec.params["targets"], agi, h,
                                    agi <= budget * base_agi, spec.params["idleness_weight"]))
    return Calibration(patrol_map.name, robots, base_spec.label, base_agi, base_h, budget, runs,
                       steps, seed, candidates, choose(candidates))


def calibration_markdown(c: Calibration) -> str:
    swept = any(k.idleness_weight >= 0 for k in c.candidates)  # a κ column only when swept
    lines = [f"{c.baseline}: AGI {c.baseline_agi:.2f}, H_G {c.baseline_entropy:.2f} "
             f"({c.runs} runs, T = {c.steps}, seeds {c.seed}..{c.seed + c.runs - 1}); "
             f"budget: AGI at most {c.budget:g} x {c.baseline}'s = {c.budget * c.baseline_agi:.2f}\n",
             "| temperature | targets | " + ("idleness weight | " if swept else "") + "AGI | H_G | "
             "AGI / " + c.baseline + " | within budget | chosen |",
             "|---|---|---|---|---|---|---|" + ("---|" if swept else "")]
    for k in c.candidates:
        weight = f"{k.idleness_weight:g} | " if swept else ""
        lines.append(f"| {k.temperature:g} | {k.targets} | {weight}{k.agi:.2f} | {k.entropy:.2f} | "
                     f"{k.agi / c.baseline_agi:.3f} | {'yes' if k.within_budget else 'no'} | "
                     f"{'**yes**' if k is c.chosen else ''} |")
    how = ("the most H_G within the budget" if c.chosen.within_budget else
           "no candidate within the budget: the lowest AGI")
    weight = f", idleness weight {c.chosen.idleness_weight:g}" if swept else ""
    lines.append(f"\nchosen: temperature {c.chosen.temperature:g}, targets {c.chosen.targets}"
                 f"{weight} ({how})\n")
    return "\n".join(lines)
