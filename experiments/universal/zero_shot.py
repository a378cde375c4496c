"""The universal model's zero-shot evaluation: maps it never saw, against greedy and cbls.

Two sets of (map, team) cases, both fixed before the model was evaluated on them:

- `test`: every map in patrolling_sim's reference folder with N = 2, 4 and 8 where the map has
  at least 2N patrol nodes, and one generated map of each family at 40 patrol nodes with N = 4
  and at 120 nodes with N = 8 (map seed 4242; the training drew its maps from its own seed, at
  10-80 nodes);
- `validation`: one generated map of each family at 50 nodes, map seed 777, N = 4 (where the
  default temperature and target rule are chosen; never the test cases).

Their generated maps come from the five families of the universal training (`SET_FAMILIES`),
fixed before the `wing` family was added. Two more sets have wing maps: `validation-wing`
(map seed 777: 50 nodes with N = 4, 20 nodes with N = 2), for choosing among models trained
with wing maps, and `wing`, a diagnostic (map seed 31337: 12 nodes with N = 2 and 4, 27 with
N = 4 and 8, 40 with N = 2 and 4). `test-wing` is the zero-shot test of the one family the
bundled model never trained on, in the test's shapes (map seed 4242: 40 nodes with N = 4, 120
with N = 8) and 40 nodes with N = 2, the team of the reference maps' 2-robot misses; fixed after
every choice of the bundled model was made. `validation-dense` (map seed 2718, never used before it)
has twelve dense teams of every family, ideal revisit intervals R = lap / N of 13-64 steps, for
choosing a default temperature by R. `validation-two` (map seed 4711, never used before it) has
the two families with many dead ends, tree and wing, at 16-64 nodes with N = 2, for choosing a
default for 2-robot teams on such maps (`dead-end-rule`). `validation-real` has five more
buildings of patrolling_sim's (real_buildings/maps/, none of them in the test) with N = 2, 4 and
8 as the test has its buildings. `--set a,b` takes the cases of both.

And `small`, a diagnostic that decides nothing: one generated map of each family at 12 nodes
with N = 4 and N = 2 and at 40 nodes with N = 2 (map seed 31337), the sizes and teams of the
test's misses on small maps; `structure` prints how the reference buildings differ from the
generated families (dead ends, edge travel times).

Run one policy over a set (`run`), each case through `patrol_sim.evaluation.evaluate` (run k
uses seed `--seed + k`, so every policy sees the same start nodes), one JSON line per run; then
compare policies (`table`):

    python experiments/universal/zero_shot.py run --policy gat_mat:model=universal \\
        --set test --runs 20 --steps 5000 --seed 50000 --out zs/universal.jsonl
    python experiments/universal/zero_shot.py run --policy greedy ... --out zs/greedy.jsonl
    python experiments/universal/zero_shot.py table zs/universal.jsonl zs/greedy.jsonl zs/cbls.jsonl
    python experiments/universal/zero_shot.py calibrate --model universal.pt \
        --baseline val/greedy.jsonl --out-dir val/universal

`calibrate` runs the model on the validation set (`--set`) at each target rule and temperature
(10 runs, T = 3000, seeds 60000+) and applies the rule fixed before the test runs: the largest
temperature at which every validation case has AGI at most 1.03 x greedy's and H_G above
greedy's (the shared rule first at equal temperatures); if none, the one with the smallest
worst-case AGI ratio. With `--idleness-weights` it sweeps gat_mat's `idleness_weight` too and
takes, of the settings meeting the target on every case, the one with the smallest worst-case
AGI ratio (if none meets, the smallest worst-case ratio of all).

`run --calibrate` (gat_mat only) first picks each case's temperature and target rule as
`patrol calibrate` does with its defaults (its own seeds, never the run's; its runs and horizon
with `--calibration-runs` / `--calibration-steps`) and records them in every line of that case;
with `--calibration-idleness-weights K1,K2,...` it picks the idleness weight κ too, as
`patrol calibrate --idleness-weights` does, and records it with them.

`--shard I/K` runs every K-th case from the I-th (0-based, 0 <= I < K), to split a set over
processes (each shard its own --out; `cat` joins them); `--jobs J` spreads each case's runs over
J worker processes instead (the same runs). `run` adds its lines to --out once every case is
done, so a run stopped midway (Ctrl-C: one line, status 130) leaves no part of itself to be
taken for a whole one. `calibrate` keeps one run file per setting in --out-dir and takes a file
already there as that setting's runs, refused unless it has every case of the set at exactly
the calibration's seeds.
The table gives each policy's mean AGI and H_G per case, the AGI ratio to the baseline (the
second file; its standard error from the paired per-seed differences) and whether the case
meets the target (AGI at most 1.03 x the baseline's and H_G above it); its last line counts
the cases that meet and gives the mean AGI ratio over them all.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from pathlib import Path

from patrol_sim.cli import CLIError, Parser, run_reporting
from patrol_sim.commands import nonnegative_int, parsed_items, positive_int
from patrol_sim.evaluation import evaluate, resolve_policies
from patrol_sim.files import prepare_output_file, write_atomically
from patrol_sim.generator import FAMILIES, generate_map
from patrol_sim.maps import load_map, map_from_dict

from patrol_policy import calibration
from patrol_policy.commands import (idleness_weight_list, nonnegative_float, positive_float,
                                    rule_list, temperature_list)

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "experiments"))  # the scripts' shared module
from script_support import read_run_lines  # noqa: E402

REFERENCE_CANDIDATES = (ROOT / "shared/reference/patrolling_sim_maps",
                        ROOT.parent / "shared/reference/patrolling_sim_maps")
# `validation-real`: patrolling_sim's other buildings, which the test does not read (README there)
REAL_BUILDINGS = Path(__file__).resolve().parent / "real_buildings" / "maps"
TEAMS = (2, 4, 8)
# the sets' generated maps come from the five families the universal model was trained on; the
# sets were fixed before the `wing` family existed and stay as they were
SET_FAMILIES = ("office", "grid", "ring", "tree", "geometric")
SETS = ("test", "test-wing", "validation", "validation-wing", "validation-dense",
        "validation-two", "validation-real", "small", "wing")
TEST_MAP_SEED, VALIDATION_MAP_SEED, SMALL_MAP_SEED = 4242, 777, 31337
DENSE_MAP_SEED, TWO_ROBOT_MAP_SEED = 2718, 4711
# patrol nodes of `validation-two`: 2-robot teams on the two families with many dead ends (tree
# and wing, 0.42-0.50 of their nodes at these sizes), where a default for such teams is chosen
TWO_ROBOT_SIZES = (16, 24, 30, 40, 50, 64)
# (family, patrol nodes, robots) of `validation-dense`: short ideal revisit intervals
# (R = lap / N from 13 to 64 steps), where a default temperature for dense teams is chosen
DENSE_CASES = (("wing", 12, 4), ("wing", 16, 8), ("wing", 24, 8), ("wing", 30, 4),
               ("office", 16, 8), ("office", 24, 8), ("office", 30, 8), ("grid", 16, 8),
               ("ring", 16, 8), ("tree", 16, 8), ("tree", 20, 8), ("geometric", 16, 8))
AGI_TOLERANCE = 1.03


def reference_dir(given: str | None) -> Path:
    for path in ([Path(given)] if given else REFERENCE_CANDIDATES):
        if path.is_dir():
            return path
    raise CLIError(f"no patrolling_sim reference folder (tried "
                   f"{', '.join(map(str, REFERENCE_CANDIDATES))}); give --reference DIR")


def generated(families, sizes, seed: int) -> list[tuple[str, object, int]]:
    """One case per (patrol nodes, robots) of `sizes` and family, sizes first."""
    return [(f"{family}-{nodes}/{robots}", map_from_dict(generate_map(family, nodes, seed)),
             robots) for nodes, robots in sizes for family in families]


def buildings(folder: Path) -> list[tuple[str, object, int]]:
    """One case per `.graph` file of the folder (by name) and team of `TEAMS` that has at least
    2 patrol nodes per robot."""
    out = []
    for path in sorted(folder.glob("*.graph")):
        patrol_map = load_map(path)
        out += [(f"{path.stem}/{n}", patrol_map, n) for n in TEAMS
                if patrol_map.num_patrol >= 2 * n]
    return out


def cases(which: str, reference: Path | str | None) -> list[tuple[str, object, int]]:
    """(label, map, robots) of every case of the set (or of several, comma-separated, one after
    the other), in a fixed order; `reference` (`reference_dir`) is read for the test set only."""
    if "," in which:
        return [case for part in which.split(",") for case in cases(part, reference)]
    out = []
    if which == "test":
        out += buildings(reference_dir(reference))
        out += generated(SET_FAMILIES, ((40, 4), (120, 8)), TEST_MAP_SEED)
    elif which == "validation-real":  # real buildings that the test does not use
        out += buildings(REAL_BUILDINGS)
    elif which == "test-wing":  # the one family the bundled model never trained on
        out += generated(("wing",), ((40, 4), (120, 8), (40, 2)), TEST_MAP_SEED)
    elif which == "validation":
        out += generated(SET_FAMILIES, ((50, 4),), VALIDATION_MAP_SEED)
    elif which == "validation-wing":  # the wing family's validation maps
        out += generated(("wing",), ((50, 4), (20, 2)), VALIDATION_MAP_SEED)
    elif which == "validation-dense":  # dense teams: the default temperature by revisit interval
        out += [(f"{family}-{nodes}/{robots}",
                 map_from_dict(generate_map(family, nodes, DENSE_MAP_SEED)), robots)
                for family, nodes, robots in DENSE_CASES]
    elif which == "validation-two":  # 2 robots where dead ends abound: the default for them
        out += generated(("tree", "wing"), tuple((n, 2) for n in TWO_ROBOT_SIZES),
                         TWO_ROBOT_MAP_SEED)
    elif which == "small":  # a diagnostic of the test's misses on small maps, never a choice
        out += generated(SET_FAMILIES, ((12, 4), (12, 2), (40, 2)), SMALL_MAP_SEED)
    elif which == "wing":  # a diagnostic: does the wing family reproduce the test's misses?
        out += generated(("wing",), ((12, 2), (12, 4), (27, 4), (27, 8), (40, 2), (40, 4)),
                         SMALL_MAP_SEED)
    else:
        raise CLIError(f"unknown set '{which}' ({', '.join(SETS)})")
    return out


def dead_end_share(patrol_map) -> float:
    """The share of a map's patrol nodes with one neighbour."""
    return sum(len(n) == 1 for n in patrol_map.neighbours) / patrol_map.num_patrol


def structure(args) -> int:
    """How the reference buildings differ from the generated families: the share of dead ends
    (patrol nodes with one neighbour) and the mean travel time of an edge."""
    def row(name, maps):
        leaves = [dead_end_share(m) for m in maps]
        travel = [statistics.fmean(e.length for e in m.action_edges.values()) for m in maps]
        print(f"| {name} | {statistics.fmean(leaves):.2f} ({min(leaves):.2f}–{max(leaves):.2f}) "
              f"| {statistics.fmean(travel):.1f} |")

    print("| map | dead ends (share of nodes) | mean edge travel |\n|---|---|---|")
    for path in sorted(reference_dir(args.reference).glob("*.graph")):
        row(path.stem, [load_map(path)])
    for family in FAMILIES:  # map seeds 0-4 at 12, 40 and 80 nodes
        row(f"{family} (generated)", [map_from_dict(generate_map(family, n, seed))
                                      for n in (12, 40, 80) for seed in range(5)])
    return 0


def shard(text: str) -> tuple[int, int]:
    """An argparse type: I/K, integers with 0 <= I < K (shard I of K)."""
    index, sep, count = text.partition("/")
    try:
        parts = (nonnegative_int(index), positive_int(count)) if sep else None
    except argparse.ArgumentTypeError:
        parts = None
    if parts is None or parts[0] >= parts[1]:
        raise argparse.ArgumentTypeError(f"expected I/K with integers 0 <= I < K (e.g. 1/2), "
                                         f"got '{text}'")
    return parts


def run(args) -> int:
    """Run the policy over the set's cases (of its shard); their lines are added to --out once
    every case is done (a run stopped midway adds none, so no file holds part of a run)."""
    spec = resolve_policies([args.policy])[0]
    if getattr(args, "calibrate", False) and spec.name != "gat_mat":
        raise CLIError("--calibrate is for gat_mat policies")
    if (getattr(args, "calibration_idleness_weights", None) is not None
            and not getattr(args, "calibrate", False)):
        raise CLIError("--calibration-idleness-weights needs --calibrate")
    every = cases(args.set, args.reference)
    if args.cases is not None:
        unknown = sorted(set(args.cases) - {label for label, _, _ in every})
        if unknown:
            raise CLIError(f"--cases: {', '.join(unknown)} not in set '{args.set}'")
        every = [case for case in every if case[0] in args.cases]
    index, count = args.shard
    todo = every[index::count]
    if not todo:
        raise CLIError(f"shard {index}/{count} of set '{args.set}' has no cases (the set has "
                       f"{len(every)})")
    out = prepare_output_file(args.out, create=False)  # fail before the runs, not after them
    lines = []
    for label, patrol_map, robots in todo:
        case_spec, chosen = spec, {}
        if getattr(args, "calibrate", False):  # `patrol calibrate`'s rule and defaults
            weights = getattr(args, "calibration_idleness_weights", None)
            c = calibration.calibrate(patrol_map, robots, spec.params["model"],
                                      runs=args.calibration_runs,
                                      steps=args.calibration_steps, jobs=args.jobs,
                                      idleness_weights=weights)
            chosen = {"temperature": c.chosen.temperature, "targets": c.chosen.targets}
            if weights is not None:
                chosen["idleness_weight"] = c.chosen.idleness_weight
            case_spec = calibration.gat_spec(spec.params["model"], **chosen)
        results = evaluate(patrol_map, robots, [case_spec], args.runs, args.steps, args.seed,
                           jobs=args.jobs)
        for k, r in enumerate(results[case_spec.label]):
            lines.append(json.dumps({"case": label, "policy": args.policy, "seed": args.seed + k,
                                     "steps": args.steps, "agi": r.metrics.agi,
                                     "entropy": r.metrics.entropy, **chosen}) + "\n")
        batch = results[case_spec.label]
        print(f"{label}: AGI {statistics.fmean(r.metrics.agi for r in batch):.2f} "
              f"H_G {statistics.fmean(r.metrics.entropy for r in batch):.2f}"
              + (f" (calibrated: T = {chosen['temperature']:g}, {chosen['targets']}"
                 + (f", idleness weight {chosen['idleness_weight']:g}"
                    if "idleness_weight" in chosen else "") + ")"
                 if chosen else ""), flush=True)
    before = out.read_text() if out.is_file() else ""
    write_atomically(out, lambda tmp: Path(tmp).write_text(before + "".join(lines)))
    return 0


def read_runs(path: str) -> tuple[str, dict[str, dict[int, tuple[float, float]]]]:
    by_case: dict[str, dict[int, tuple[float, float]]] = {}
    policy = None
    for row in read_run_lines(path, ("case", "policy", "seed", "agi", "entropy")):
        policy = row["policy"]
        by_case.setdefault(row["case"], {})[row["seed"]] = (row["agi"], row["entropy"])
    return policy or path, by_case


def lacking(by_case: dict, labels: list[str], seeds: set[int]) -> str | None:
    """The first of the cases `labels` that lacks a run of `seeds` in `by_case`, or None."""
    return next((label for label in labels if not seeds <= set(by_case.get(label, ()))), None)


def table(args) -> int:
    runs = [read_runs(p) for p in args.files]
    (name, mine), (base_name, base) = runs[0], runs[1]
    names = [p for p, _ in runs]
    # two files of one policy (e.g. two calibrations) are told apart by their paths
    columns = [f"{p} ({f})" if names.count(p) > 1 else p for p, f in zip(names, args.files)]
    head = ["case"] + [f"{c} AGI / H_G" for c in columns] + [f"AGI / {base_name}", "pass"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    passed = total = 0
    ratios = []
    # reference maps first, then generated ones, each by name and team size
    order = lambda c: ("-" in c, c.rsplit("/", 1)[0], int(c.rsplit("/", 1)[1]))
    for case in sorted(mine, key=order):
        seeds = sorted(mine[case])
        if any(set(seeds) - set(other.get(case, {})) for _, other in runs[1:]):
            print(f"{case}: missing runs in a baseline file", file=sys.stderr)
            continue
        means = [case_means({s: other[case][s] for s in seeds}) for _, other in runs]
        cells = [case] + [f"{agi:.2f} / {hg:.2f}" for agi, hg in means]
        ratio, se = paired_ratio(mine[case], base[case])
        ok = meets(mine[case], base[case])
        passed += ok
        total += 1
        ratios.append(ratio)
        cells += [f"{ratio:.3f} ± {se:.3f}", "yes" if ok else "no"]
        print("| " + " | ".join(cells) + " |")
    print(f"\n{name}: {passed} of {total} cases meet AGI <= {AGI_TOLERANCE} x {base_name} "
          f"and H_G above it; mean AGI ratio {statistics.fmean(ratios):.4f}" if ratios else
          f"\n{name}: no case with runs in every file")
    return 0


def case_means(runs: dict[int, tuple[float, float]]) -> tuple[float, float]:
    return (statistics.fmean(a for a, _ in runs.values()),
            statistics.fmean(h for _, h in runs.values()))


def paired_means(runs: dict[int, tuple[float, float]], baseline: dict[int, tuple[float, float]]
                 ) -> tuple[float, float, float, float]:
    """(mean AGI, mean H_G, the baseline's mean AGI, its mean H_G) of one case, the baseline's
    over the seeds the runs have."""
    return (*case_means(runs), *case_means({s: baseline[s] for s in runs}))


def paired_ratio(runs: dict[int, tuple[float, float]], baseline: dict[int, tuple[float, float]]
                 ) -> tuple[float, float]:
    """Mean AGI over the baseline's (over the seeds the runs have) and its standard error, from
    the per-seed differences (the same start nodes), over the baseline's mean."""
    agi, _, agi_base, _ = paired_means(runs, baseline)
    diffs = [runs[s][0] - baseline[s][0] for s in runs]
    se = statistics.stdev(diffs) / math.sqrt(len(diffs)) / agi_base if len(diffs) > 1 else 0.0
    return agi / agi_base, se


def comparison_cell(runs, baseline, met: bool) -> str:
    """A rule table's cell: AGI over the baseline's, H_G minus the baseline's, ✓ if met."""
    agi, hg, agi_base, hg_base = paired_means(runs, baseline)
    return f"{agi / agi_base:.3f}, {hg - hg_base:+.2f}" + (" ✓" if met else "")


def hg_margin(runs, baseline) -> float:
    _, hg, _, hg_base = paired_means(runs, baseline)
    return hg - hg_base


def adoption(count: int, base: int) -> str:
    """A rule's verdict: adopted only if it meets at least 2 cases more than the default."""
    return ("adopted (at least 2 more)" if count >= base + 2 else
            "not adopted (fewer than 2 more)")


def worst_case(by_case: dict, baseline: dict) -> tuple[float, bool]:
    """(the largest AGI ratio to the baseline over the cases, whether H_G is above the
    baseline's on every case), each case over the seeds it has."""
    ratios, above = [], True
    for case, runs in by_case.items():
        agi, hg, agi_base, hg_base = paired_means(runs, baseline[case])
        ratios.append(agi / agi_base)
        above = above and hg > hg_base
    return max(ratios), above


def choose_operating_point(candidates: dict[tuple[str, float], dict],
                           baseline: dict) -> tuple[tuple[str, float], str]:
    """The calibration rule: the largest temperature at which every case has AGI at most
    1.03 x the baseline's and H_G above it (at equal temperatures the paper's shared target
    rule first); if none, the one with the smallest worst-case AGI ratio. `candidates`:
    (target rule, temperature) -> runs by case (read_runs); returns ((rule, temperature), why)."""
    worst = {key: worst_case(by_case, baseline) for key, by_case in candidates.items()}
    meeting = [key for key, (ratio, above) in worst.items() if ratio <= AGI_TOLERANCE and above]
    if meeting:
        best = max(meeting, key=lambda key: (key[1], key[0] == "shared"))
        return best, f"the largest temperature of {len(meeting)} meeting the target on every case"
    best = min(worst, key=lambda key: worst[key][0])
    return best, (f"none meets the target on every case; smallest worst-case ratio "
                  f"{worst[best][0]:.3f}")


def choose_with_idleness_weight(candidates: dict[tuple[str, float, float], dict],
                                baseline: dict) -> tuple[tuple[str, float, float], str]:
    """The rule when idleness weights are swept too (fixed before its runs, docs/experiments.md
    2026-12-18): of the (target rule, temperature, idleness weight) settings at which every
    case has AGI at most 1.03 x the baseline's and H_G above it, the one with the smallest
    worst-case AGI ratio (ties: the smaller weight, then the larger temperature); if none, the
    smallest worst-case AGI ratio of all."""
    worst = {key: worst_case(by_case, baseline) for key, by_case in candidates.items()}
    meeting = [key for key, (ratio, above) in worst.items() if ratio <= AGI_TOLERANCE and above]
    pool = meeting or list(worst)
    best = min(pool, key=lambda key: (worst[key][0], key[2], -key[1]))
    why = (f"the smallest worst-case ratio ({worst[best][0]:.3f}) of {len(meeting)} meeting the "
           f"target on every case" if meeting else
           f"none meets the target on every case; smallest worst-case ratio {worst[best][0]:.3f}")
    return best, why


def calibrate(args) -> int:
    baseline = read_runs(args.baseline)[1]
    labels = [label for label, _, _ in cases(args.set, None)]
    seeds = set(range(args.seed, args.seed + args.runs))
    missing = lacking(baseline, labels, seeds)
    if missing is not None:
        raise CLIError(f"--baseline {args.baseline} lacks runs of case {missing} with seeds "
                       f"{args.seed}-{args.seed + args.runs - 1}")
    candidates = {}
    # None: the model's own idleness weight (the calibration as it was before weights were swept)
    weights = args.idleness_weights or [None]
    for rule in args.targets:
        for t in args.temperatures:
            for w in weights:
                # the shared rule's files keep the names they had before the rule was a choice
                name = f"T{t:g}" if rule == "shared" else f"{rule}_T{t:g}"
                name += "" if w is None else f"_k{w:g}"
                out = Path(args.out_dir) / f"{name}.jsonl"
                spec = f"gat_mat:model={args.model},temperature={t:g},targets={rule}"
                spec += "" if w is None else f",idleness_weight={w:g}"
                if not out.exists():  # a file there is a whole run: run() writes no part
                    run(argparse.Namespace(policy=spec, set=args.set, runs=args.runs,
                                           steps=args.steps, seed=args.seed, shard=(0, 1),
                                           reference=None, out=str(out), jobs=args.jobs))
                key = (rule, t) if w is None else (rule, t, w)
                candidates[key] = read_runs(str(out))[1]
                check_complete(out, candidates[key], labels, seeds)
                print(f"targets {rule}, T = {t:g}" + ("" if w is None else f", idleness weight "
                      f"{w:g}") + f": worst-case AGI ratio to the baseline "
                      f"{worst_case(candidates[key], baseline)[0]:.3f}")
    if weights == [None]:
        (rule, t), why = choose_operating_point(candidates, baseline)
        print(f"default: targets {rule}, temperature {t:g}: {why}")
    else:
        (rule, t, w), why = choose_with_idleness_weight(candidates, baseline)
        print(f"default: targets {rule}, temperature {t:g}, idleness weight {w:g}: {why}")
    return 0


def check_complete(path: Path, by_case: dict, labels: list[str], seeds: set[int]) -> None:
    """Refuse a run file kept from before that is not this calibration's runs: every case of the
    set with exactly these seeds, and no other case (a file cut short by an interruption, or
    one of another set, --runs or --seed)."""
    missing = lacking(by_case, labels, seeds)
    if missing is not None:
        raise CLIError(f"{path} lacks runs of case {missing} with seeds {min(seeds)}-"
                       f"{max(seeds)}: not a whole run of the set; remove it to run it again")
    other = next((case for case, runs in by_case.items()
                  if case not in labels or set(runs) != seeds), None)
    if other is not None:
        raise CLIError(f"{path} has runs of case {other} that are not of the set at seeds "
                       f"{min(seeds)}-{max(seeds)}; remove it to run it again")


def meets(runs: dict[int, tuple[float, float]], baseline: dict[int, tuple[float, float]]) -> bool:
    """The target on one case: mean AGI at most 1.03 x the baseline's and mean H_G above it,
    over the seeds the runs have."""
    agi, hg, agi_base, hg_base = paired_means(runs, baseline)
    return agi <= AGI_TOLERANCE * agi_base and hg > hg_base


def best_switch(cases_, met: dict, default, options: list, margins: dict | None = None
                ) -> tuple[int, int]:
    """Of `options`, (setting, the cases it switches) pairs in the order ties are broken, the
    one under which the most of `cases_` meet the target when the switched cases take the
    setting and the others keep `default` (`met`: setting -> the cases meeting at it); ties go
    to the largest smallest H_G margin over the switched cases (`margins`: setting -> case ->
    mean H_G minus the baseline's) when it is given, then to the earlier option. Returns (the
    option's index, its count)."""
    best, best_key = None, None
    for k, (setting, switched) in enumerate(options):
        count = sum(case in met[setting if case in switched else default] for case in cases_)
        worst = 0.0 if margins is None else min(margins[setting][case] for case in switched)
        if best_key is None or (count, worst) > best_key:  # strictly better: ties keep the earlier
            best, best_key = (k, count), (count, worst)
    return best


def choose_dense_rule(revisit: dict[str, float], met: dict[float, set[str]], default: float,
                      max_bound: float, margins: dict[float, dict[str, float]] | None = None
                      ) -> tuple[float, float, int, int]:
    """The rule fixed before the dense-team runs (docs/experiments.md, 2026-12-23): of the rules
    "temperature T_d where R < R0, else `default`" (T_d a measured temperature above the default,
    R0 a midpoint between consecutive revisit intervals of the cases, at most `max_bound`), the
    one under which the most cases meet the target; ties: the lower T_d, then the smaller R0.
    With `margins` (temperature -> case -> mean H_G minus the baseline's; the 2026-12-25 rule)
    ties go first to the rule whose smallest margin over the cases it switches (R < R0) is
    largest. `revisit`: case -> R; `met`: temperature -> the cases meeting at it. Returns (T_d,
    R0, its count, the default's count)."""
    values = sorted(set(revisit.values()))
    bounds = [(a + b) / 2 for a, b in zip(values, values[1:])] + [values[-1] + 1]
    bounds = [r0 for r0 in bounds if r0 <= max_bound]
    rules = [(t_dense, r0) for t_dense in sorted(t for t in met if t > default) for r0 in bounds]
    options = [(t_dense, {case for case, r in revisit.items() if r < r0})
               for t_dense, r0 in rules]
    k, count = best_switch(list(revisit), met, default, options, margins)
    return (*rules[k], count, len(met[default]))


def dense_rule(args) -> int:
    from patrol_sim.tour import ideal_revisit_interval

    baseline = read_runs(args.baseline)[1]
    revisit = {label: ideal_revisit_interval(m, robots)
               for label, m, robots in cases(args.set, args.reference)}
    runs_at = {t: read_runs(path)[1] for t, path in args.runs_at}
    if args.default not in runs_at:
        raise CLIError(f"no runs at the default temperature {args.default:g}")
    if not any(t > args.default for t in runs_at):
        raise CLIError(f"no runs at a temperature above the default {args.default:g}")
    met = {t: {case for case in revisit if meets(by_case[case], baseline[case])}
           for t, by_case in runs_at.items()}
    temps = sorted(runs_at)
    print("| case | R (steps) | " + " | ".join(f"T = {t:g}: AGI / greedy, H_G − greedy's"
                                                for t in temps) + " |")
    print("|---|---|" + "---|" * len(temps))
    for case in sorted(revisit, key=revisit.get):
        cells = [comparison_cell(runs_at[t][case], baseline[case], case in met[t])
                 for t in temps]
        print(f"| {case} | {revisit[case]:.1f} | " + " | ".join(cells) + " |")
    margins = None
    if args.ties == "margin":
        margins = {t: {case: hg_margin(by_case[case], baseline[case]) for case in revisit}
                   for t, by_case in runs_at.items()}
    t_dense, r0, count, base = choose_dense_rule(revisit, met, args.default, args.max_bound,
                                                 margins)
    print(f"\nat T = {args.default:g} everywhere: {base} of {len(revisit)} meet; the rule "
          f"T = {t_dense:g} where R < {r0:g}, else {args.default:g}: {count} of {len(revisit)}; "
          + adoption(count, base))
    return 0


def choose_switched_setting(cases_: list[str], switched: set[str], met: dict[str, set[str]],
                            default: str, margins: dict[str, dict[str, float]]
                            ) -> tuple[str, int, int]:
    """The rule fixed before the 2-robot runs (docs/experiments.md, 2026-12-25): of the settings
    of `met` other than `default`, in the order given, the one under which the most of `cases_`
    meet the target when the `switched` cases take it and the others keep `default`; ties go to
    the largest smallest H_G margin (`margins`: setting -> case -> mean H_G minus the
    baseline's) over the switched cases, then to the earlier setting. Returns (the setting, its
    count, the default's count)."""
    settings = [setting for setting in met if setting != default]
    k, count = best_switch(cases_, met, default, [(s, switched) for s in settings], margins)
    return settings[k], count, sum(case in met[default] for case in cases_)


def dead_end_rule(args) -> int:
    every = cases(args.set, args.reference)
    labels = [label for label, _, _ in every]
    switched = {label for label, m, robots in every
                if robots == args.robots and dead_end_share(m) >= args.min_share}
    if not switched:
        raise CLIError(f"no case of set '{args.set}' has {args.robots} robots and a dead-end "
                       f"share of at least {args.min_share:g}")
    baseline = read_runs(args.baseline)[1]
    runs, default = {}, None
    for path in [args.default, *args.settings]:
        policy, by_case = read_runs(path)
        needed = labels if path == args.default else sorted(switched)
        missing = next((c for c in needed if c not in by_case or c not in baseline
                        or set(by_case[c]) - set(baseline[c])), None)
        if missing is not None:
            raise CLIError(f"{path}: no runs of case {missing} (or the baseline lacks its "
                           f"seeds); every file needs the cases it is scored on")
        if policy in runs:
            raise CLIError(f"{path}: a second file of policy {policy}")
        runs[policy] = by_case
        default = default or policy
    met, margins, cells = {}, {}, {}
    for policy, by_case in runs.items():
        scored = labels if policy == default else sorted(switched)
        met[policy] = {c for c in scored if meets(by_case[c], baseline[c])}
        margins[policy] = {c: hg_margin(by_case[c], baseline[c]) for c in scored}
        for c in scored:
            cells.setdefault(c, []).append(comparison_cell(by_case[c], baseline[c],
                                                           c in met[policy]))
    print("| case | dead ends | " + " | ".join(runs) + " |")
    print("|---|---|" + "---|" * len(runs))
    for label, m, _ in every:
        if label in switched:
            print(f"| {label} | {dead_end_share(m):.2f} | " + " | ".join(cells[label]) + " |")
    setting, count, base = choose_switched_setting(labels, switched, met, default, margins)
    print(f"\n{len(switched)} of {len(labels)} cases switched; {default} everywhere: {base} of "
          f"{len(labels)} meet; {setting} on the switched cases: {count} of {len(labels)}; "
          + adoption(count, base))
    return 0


def runs_at_temperature(text: str) -> tuple[float, str]:
    """An argparse type: T=FILE, a positive temperature and a run file."""
    t, sep, path = text.partition("=")
    if not sep or not path:
        raise argparse.ArgumentTypeError(f"expected T=FILE (e.g. 0.5=runs.jsonl), got '{text}'")
    return positive_float(t), path


def main(argv=None) -> int:
    parser = Parser(prog="zero_shot.py", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    p = sub.add_parser("run", help="run one policy over a set of cases")
    p.add_argument("--policy", required=True, help="policy spec, e.g. gat_mat:model=universal")
    p.add_argument("--set", default="test",
                   help=f"which cases: {', '.join(SETS)} or several, comma-separated "
                        f"(default: test)")
    p.add_argument("--runs", type=positive_int, default=20)
    p.add_argument("--steps", type=positive_int, default=5000)
    p.add_argument("--seed", type=nonnegative_int, default=50000)
    p.add_argument("--calibrate", action="store_true",
                   help="gat_mat only: before each case, choose the temperature and target "
                        "rule for it as `patrol calibrate` does with its defaults")
    p.add_argument("--calibration-runs", type=positive_int, default=calibration.RUNS,
                   help=f"with --calibrate: runs per candidate (default {calibration.RUNS})")
    p.add_argument("--calibration-steps", type=positive_int, default=calibration.STEPS,
                   help=f"with --calibrate: their horizon T (default {calibration.STEPS})")
    p.add_argument("--calibration-idleness-weights", type=idleness_weight_list, default=None,
                   help="with --calibrate: idleness weights κ to try with every temperature "
                        "(default: the model's own only)")
    p.add_argument("--cases", type=parsed_items(str),
                   help="only these cases of the set, comma-separated labels (e.g. "
                        "DIAG_labs/8,grid/8)")
    p.add_argument("--shard", type=shard, default=(0, 1),
                   help="I/K: every K-th case from the I-th (0 <= I < K)")
    p.add_argument("--reference",
                   help="patrolling_sim's map folder (default: shared/reference/...)")
    p.add_argument("--out", required=True,
                   help="JSON lines file, appended to once every case is done (a run stopped "
                        "midway adds nothing; give shards run at once files of their own)")
    p.add_argument("--jobs", type=positive_int, default=1,
                   help="worker processes for each case's runs")
    p.set_defaults(func=run)
    p = sub.add_parser("calibrate", help="choose a model's default temperature and target "
                       "rule on the validation set against a baseline's runs there")
    p.add_argument("--model", required=True)
    p.add_argument("--temperatures", type=temperature_list, default="0.2,0.3,0.5,0.7,1")
    p.add_argument("--targets", type=rule_list, default="shared,exclusive",
                   help="target rules to try (comma-separated: shared, exclusive)")
    p.add_argument("--idleness-weights", type=parsed_items(nonnegative_float),
                   help="comma-separated idleness weights to sweep too (default: the model's "
                        "own, and the temperature rule above)")
    p.add_argument("--baseline", required=True, help="the baseline's validation run file")
    p.add_argument("--set", default="validation",
                   help="the validation cases (default: validation; validation,validation-wing "
                        "adds the wing family's; validation-dense: dense teams)")
    p.add_argument("--runs", type=positive_int, default=10)
    p.add_argument("--steps", type=positive_int, default=3000)
    p.add_argument("--seed", type=nonnegative_int, default=60000)
    p.add_argument("--out-dir", required=True,
                   help="one run file per setting, kept: a later calibration takes a file "
                        "there as that setting's runs (refused unless it has them all)")
    p.add_argument("--jobs", type=positive_int, default=1,
                   help="worker processes for each case's runs")
    p.set_defaults(func=calibrate)
    p = sub.add_parser("dense-rule", help="choose a default temperature for dense teams (a "
                       "temperature below a revisit interval) from runs at several temperatures")
    p.add_argument("--baseline", required=True, help="the baseline's run file on the set")
    p.add_argument("--runs-at", nargs="+", required=True, metavar="T=FILE",
                   type=runs_at_temperature, help="the model's run file at each temperature")
    p.add_argument("--default", type=positive_float, default=0.5,
                   help="the shipped default temperature")
    p.add_argument("--max-bound", type=positive_float, default=92.0,
                   help="the largest R0 allowed (below the old validation set's R)")
    p.add_argument("--ties", choices=("temperature", "margin"), default="temperature",
                   help="equal counts go to the lower temperature (the 2026-12-23 rule) or to "
                        "the largest smallest H_G margin over the switched cases first "
                        "(margin: the 2026-12-25 rule)")
    p.add_argument("--set", default="validation-dense")
    p.add_argument("--reference",
                   help="patrolling_sim's map folder (default: shared/reference/...)")
    p.set_defaults(func=dense_rule)
    p = sub.add_parser("dead-end-rule", help="choose a setting for teams of a given size on "
                       "maps with many dead ends, from runs of the default and of candidates")
    p.add_argument("--baseline", required=True, help="the baseline's run file on the set")
    p.add_argument("--default", required=True, help="the default setting's run file (every case)")
    p.add_argument("--settings", nargs="+", required=True, metavar="FILE",
                   help="each candidate setting's run file (the switched cases at least), in "
                        "the order ties are broken")
    p.add_argument("--robots", type=positive_int, default=2, help="the team size switched")
    p.add_argument("--min-share", type=positive_float, default=0.35,
                   help="the dead-end share from which a case is switched")
    p.add_argument("--set", default="validation-two,validation-wing")
    p.add_argument("--reference",
                   help="patrolling_sim's map folder (default: shared/reference/...)")
    p.set_defaults(func=dead_end_rule)
    p = sub.add_parser("structure", help="dead ends and edge travel times of the reference "
                       "buildings and the generated families")
    p.add_argument("--reference",
                   help="patrolling_sim's map folder (default: shared/reference/...)")
    p.set_defaults(func=structure)
    p = sub.add_parser("table", help="compare policies: the first file against the second")
    p.add_argument("files", nargs="+", help="run files; the second one is the baseline")
    p.set_defaults(func=table)
    args = parser.parse_args(argv)
    if args.func is table and len(args.files) < 2:
        parser.error("give at least two run files (a policy and its baseline)")
    return args.func(args)


if __name__ == "__main__":
    sys.exit(run_reporting(main, "zero_shot.py"))
