"""The core's `patrol` subcommands: maps, map draw, map generate, bound, eval."""

from __future__ import annotations

import argparse
import sys

from patrol_msgs_py.protocol import decimal_int

from patrol_sim.cli import CLIError


def any_int(text: str) -> int:
    """The one reading of an integer flag: ASCII decimal digits with an optional '-'
    (protocol.decimal_int). int() alone would also take '+7', ' 7', '1_0' and non-ASCII digits
    such as '٣'."""
    v = decimal_int(text)
    if v is None:
        raise argparse.ArgumentTypeError(f"expected an integer (digits 0-9), got '{text}'")
    return v


def _int_at_least(text: str, low: int, kind: str) -> int:
    try:
        v = any_int(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected a {kind} integer, got '{text}'") from None
    if v < low:
        raise argparse.ArgumentTypeError(f"must be at least {low}, got {v}")
    return v


def int_in(low: int, high: int, kind: str, why: str = ""):
    """An argparse type: a `kind` integer in low..high, where high is what the value's receiver
    holds (a ROS node's int64 parameter, say), said in `why`."""
    def parse(text: str) -> int:
        v = _int_at_least(text, low, kind)
        if v > high:
            raise argparse.ArgumentTypeError(f"{v} is over the limit of {high}{why}")
        return v
    return parse


def output_path(text: str) -> str:
    """An --out path: not empty (an empty one would silently write nothing)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("must not be empty")
    return text


def positive_int(text: str) -> int:
    return _int_at_least(text, 1, "positive")


def nonnegative_int(text: str) -> int:
    return _int_at_least(text, 0, "non-negative")  # seeds too: numpy's seed sequences need it


def comma_items(text: str) -> list[str]:
    """The comma-separated items of a flag's value; an empty item ('0,,5') is refused, not
    skipped."""
    items = text.split(",") if text else []
    for i, item in enumerate(items, start=1):
        if not item.strip():
            raise argparse.ArgumentTypeError(f"item {i} of '{text}' is empty")
    return items


def parsed_items(parse):
    """An argparse type: comma-separated items, each read by the argparse type `parse` (an
    empty item is refused, not skipped)."""
    def parse_items(text: str) -> list:
        return [parse(item) for item in comma_items(text)]
    return parse_items


def int_list(text: str) -> list[int]:
    """Comma-separated integers, each read as an integer flag is (`any_int`)."""
    items = comma_items(text)
    try:
        return [any_int(x) for x in items]
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers (digits 0-9), got '{text}'") from None


def attack_durations_arg(text: str) -> list[int]:
    """Plain decimal integers, comma-separated (`decimal_int`, without a sign or a leading zero), and
    an empty item ('20,,45') refused, not skipped."""
    from patrol_sim.attacks import check_durations

    durations = []
    for item in comma_items(text):
        v = decimal_int(item)
        if v is None or str(v) != item:  # '-7' and '007' are decimal_int's, not plain
            raise argparse.ArgumentTypeError(
                f"'{item}' is not a plain positive integer (digits 0-9, no sign or leading zero)")
        durations.append(v)
    try:
        return check_durations(durations)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_attack_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--attack-durations", type=attack_durations_arg, default=None, metavar="D,D",
                   help="attack lengths (steps) for the capture probabilities, e.g. 20,45 "
                        "(default: R/2 and R, R = the map's ideal revisit interval lap/N)")


def add_jobs_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--jobs", type=positive_int, default=1, metavar="J",
                   help="worker processes for the runs, e.g. the machine's cores (default 1); "
                        "the results are the same for every J")


def add_run_arguments(p: argparse.ArgumentParser, policy: bool = True) -> None:
    """Flags shared by the commands that run the simulator."""
    p.add_argument("--map", required=True, help="bundled map name or a .yaml/.graph path")
    p.add_argument("--robots", type=positive_int, required=True, help="team size N")
    p.add_argument("--steps", type=positive_int, default=5000, help="horizon T (default 5000)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="base seed; run k uses seed + k")
    p.add_argument("--order", choices=("id", "random"), default="id",
                   help="order of deciding robots in a round (default id)")
    if policy:
        p.add_argument("--policy", action="append", metavar="NAME[:k=v,...]",
                       help="policy with plugin parameters; repeat to compare (default greedy)")


def load_team_map(args):
    from patrol_sim.maps import check_team, load_map

    m = load_map(args.map)
    check_team(m, args.robots)
    return m


# -- patrol maps ----------------------------------------------------------------------------
def maps_command(sub, name):
    p = sub.add_parser(name, help="list the bundled maps")
    p.set_defaults(run=_run_maps)


def _run_maps(args):
    from patrol_sim.maps import bundled_map_names, decisions_label, load_map

    rows = [("map", "nodes", "edges", "patrol nodes", "action edges", "paper team", "decisions")]
    for n in bundled_map_names():
        m = load_map(n)
        s = m.summary()
        rows.append((n, *(str(s[k]) for k in ("nodes", "edges", "patrol_nodes", "action_edges")),
                     str(s["paper_robots"] or "-"), decisions_label(m)))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for r in rows:
        print("  ".join(c.ljust(w) if i in (0, len(r) - 1) else c.rjust(w)
                        for i, (c, w) in enumerate(zip(r, widths))).rstrip())


# -- patrol map draw / generate -------------------------------------------------------------
def map_command(sub, name):
    from patrol_sim.generator import FAMILIES, MAX_NODES, MIN_NODES

    p = sub.add_parser(name, help="map tools (draw, generate)")
    msub = p.add_subparsers(dest="map_command", metavar="ACTION", parser_class=type(p),
                            required=True)
    d = msub.add_parser("draw", help="draw a map to a PNG file")
    d.add_argument("map", help="bundled map name or a .yaml/.graph path")
    d.add_argument("--out", required=True, type=output_path, help="PNG file to write")
    d.set_defaults(run=_run_map_draw, prog=d.prog)
    g = msub.add_parser("generate", help="generate a map of a family (docs/generator.md)")
    g.add_argument("--family", required=True, choices=FAMILIES)
    g.add_argument("--nodes", type=node_count, required=True,
                   help=f"patrol nodes, {MIN_NODES}..{MAX_NODES} (waypoints come on top)")
    g.add_argument("--seed", type=nonnegative_int, default=0)
    g.add_argument("--out", required=True, type=output_path, help="map file to write (.yaml)")
    g.set_defaults(run=_run_map_generate, prog=g.prog)


def node_count(text: str) -> int:
    from patrol_sim.generator import MAX_NODES, MIN_NODES

    v = any_int(text)
    if not MIN_NODES <= v <= MAX_NODES:
        raise argparse.ArgumentTypeError(f"must be in {MIN_NODES}..{MAX_NODES}, got {v}")
    return v


def _run_map_generate(args):
    from pathlib import Path

    from patrol_sim.files import StagedFiles, prepare_output_file
    from patrol_sim.generator import generate_map
    from patrol_sim.maps import map_from_dict, map_yaml

    out = Path(args.out)
    if out.suffix.lower() not in (".yaml", ".yml"):
        raise CLIError(f"--out must be a .yaml file, got '{args.out}'")
    prepare_output_file(out)
    data = generate_map(args.family, args.nodes, args.seed)
    with StagedFiles(out.parent) as staged:
        staged.write_text(out.name, map_yaml(data))
    m = map_from_dict(data)
    print(f"wrote {out}: {m.name}, {m.num_patrol} patrol nodes, "
          f"{len(m.nodes) - m.num_patrol} waypoints, {m.num_action_edges} action edges, "
          f"travel times {min(e.length for e in m.action_edges.values())}.."
          f"{max(e.length for e in m.action_edges.values())} steps")


def _run_map_draw(args):
    from patrol_sim.files import StagedFiles, prepare_output_file
    from patrol_sim.maps import load_map
    from patrol_sim.plots import draw_map
    from pathlib import Path

    m = load_map(args.map)
    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise CLIError(f"--out must be a .png file, got '{args.out}'")
    prepare_output_file(out)
    with StagedFiles(out.parent) as staged:
        draw_map(m, staged.path_for(out.name))
    print(f"wrote {out}")


# -- patrol bound ---------------------------------------------------------------------------
# The ideal team's visits are counted one by one (10^7 steps: about 8 s and 300 MB on grid);
# its AGI settles within a few laps, so a longer horizon tells nothing more.
MAX_BOUND_STEPS = 10_000_000


def bound_command(sub, name):
    p = sub.add_parser(name, help="ideal equally-spaced cyclic AGI of a map and team")
    p.add_argument("--map", required=True, help="bundled map name or a .yaml/.graph path")
    p.add_argument("--robots", type=positive_int, required=True)
    p.add_argument("--steps", type=positive_int, default=5000)
    p.set_defaults(run=_run_bound)


def _run_bound(args):
    from patrol_sim.tour import ideal_cyclic_metrics, patrol_walk, walk_length

    if args.steps > MAX_BOUND_STEPS:
        raise CLIError(f"--steps {args.steps}: patrol bound takes at most {MAX_BOUND_STEPS:,} "
                       f"(the ideal AGI settles within a few laps)")
    m = load_team_map(args)
    walk = patrol_walk(m)
    metrics = ideal_cyclic_metrics(m, args.robots, args.steps)
    print(f"map {m.name}, {args.robots} robots, T = {args.steps}")
    print(f"shared walk: {len(walk) - 1} moves, {walk_length(m, walk)} steps per lap")
    print(f"ideal cyclic AGI: {metrics.agi:.3f}  (worst idleness {metrics.worst_idleness})")


# -- patrol eval ----------------------------------------------------------------------------
def eval_command(sub, name):
    p = sub.add_parser(name, help="evaluate policies over many seeded runs")
    add_run_arguments(p)
    p.add_argument("--runs", type=positive_int, default=50, help="runs per policy (default 50)")
    p.add_argument("--entropy-bin", type=positive_int, default=10, help="H_G bin width (default 10)")
    p.add_argument("--start-nodes", type=int_list, default=None,
                   help="fixed start nodes (patrol indices), e.g. 0,5,10; default: drawn per run")
    p.add_argument("--trace", action="store_true", help="also record every visit in runs.jsonl")
    p.add_argument("--team", action="append", metavar="SPEC;SPEC;...",
                   help="a mixed team, one policy spec per robot (robot 0 first), compared like a "
                        "--policy; repeat for more teams")
    add_attack_argument(p)
    add_jobs_argument(p)
    p.add_argument("--out", type=output_path,
                   help="directory for summary.json, runs.jsonl, agi.png, entropy.png")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(run=_run_eval)


def _run_eval(args):
    from tqdm import tqdm

    from patrol_sim.engine import check_start_nodes
    from patrol_sim.evaluation import (evaluate, format_attack_table, format_table, policy_notes,
                                       policy_setups, prepare_results_dir, resolve_policies,
                                       resolve_team, summarize, write_results)

    m = load_team_map(args)
    specs = resolve_policies(args.policy or ([] if args.team else ["greedy"]))
    specs += [resolve_team(team, args.robots) for team in args.team or []]
    labels = [s.label for s in specs]
    if len(set(labels)) < len(labels):
        raise CLIError(f"'{next(x for x in labels if labels.count(x) > 1)}' given twice")
    # what the policies chose for themselves (gat_mat: its model), said now and recorded with
    # the results, where the parameters as given (runs.jsonl) leave it open
    setups = policy_setups(m, args.robots, specs)
    for note in policy_notes(setups):
        print(note, file=sys.stderr)
    if args.start_nodes is not None:
        check_start_nodes(m, args.robots, args.start_nodes)
    if args.out:
        prepare_results_dir(args.out)  # fail before the work, not after it
    total = args.runs * len(specs)
    with tqdm(total=total, desc="eval", unit="run", disable=args.no_progress or None,
              file=sys.stderr, dynamic_ncols=True) as bar:
        def progress(label, result):
            bar.set_postfix_str(f"{label} AGI {result.metrics.agi:.1f} H_G {result.metrics.entropy:.2f}")
            bar.update(1)

        results = evaluate(m, args.robots, specs, args.runs, args.steps, args.seed, args.order,
                           args.trace, args.entropy_bin, args.start_nodes, progress,
                           args.attack_durations, jobs=args.jobs)
    inputs = {"map": m.name, "robots": args.robots, "runs": args.runs, "steps": args.steps,
              "seed": args.seed, "order": args.order, "entropy_bin": args.entropy_bin,
              "start_nodes": args.start_nodes, "policies": [s.label for s in specs],
              "policy_setups": setups}
    summary = summarize(results, inputs)
    print(f"map {m.name}, {args.robots} robots, T = {args.steps}, {args.runs} runs (mean ± std)")
    print(format_table(summary))
    print("\ncapture probability of an attack of d steps at a node (mean ± std over runs; "
          "null: undefined, docs/attacks.md)")
    print(format_attack_table(summary))
    if args.out:
        write_results(args.out, results, summary, f"{m.name}, N = {args.robots}")
        print(f"results in {args.out}")
    return 0
