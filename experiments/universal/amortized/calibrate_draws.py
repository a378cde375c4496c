"""Calibrate the PPO-trained universal network (`universal_rl`) on draws of its own training
distribution: the teachers of the bundled `universal` model.

`patrol calibrate` picks, per map and team, the temperature and idleness weight at which the
universal model has the most H_G within greedy's AGI; with κ ∈ {16, 64} it met the zero-shot
target on 24 of 24 test cases, where its default met 21 (docs/universal.md). This writes,
for K draws of the universal training's map distribution (its pool of generated maps, fresh
draw indices), the map as YAML and its calibrated model, and prints one distill.py task per
draw (`MAP:N:FILE:own`: the calibrated file as teacher, at the temperature and κ it chose), so
that the network can be taught what calibration would do there, without a calibration:

    python experiments/universal/amortized/calibrate_draws.py --draws 12 --out-dir DIR --jobs 2

`--robots N` and `--min-dead-ends F` keep, of the draws from `--first` on, only the first K
with that team size and at least that share of dead ends (patrol nodes with one neighbour).
`--generated FAMILY:NODES:N` (repeatable) adds a generated map of the training's families at
`--map-seed`, outside the training's pool, such as the dense teams (short ideal revisit
intervals R = lap / N) that the pool has few of.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from patrol_sim.cli import CLIError, run_reporting
from patrol_sim.commands import positive_int
from patrol_sim.maps import check_team, map_from_dict, map_yaml
from patrol_sim.generator import generate_map

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # distill.py, zero_shot.py beside
from distill import TRAINING_FAMILIES, UNIVERSAL, training_distribution  # noqa: E402
from zero_shot import dead_end_share  # noqa: E402


def selected_draws(dist, first: int, count: int, robots: int | None, min_dead_ends: float,
                   limit: int = 100000):
    """(draw index, family, nodes, map seed, robots) of the first `count` draws from `first` on
    with `robots` robots (any, if None) and at least `min_dead_ends` dead ends."""
    out = []
    for index in range(first, first + limit):
        if len(out) == count:
            break
        d = dist.draw(index)
        if (robots is None or d.robots == robots) and dead_end_share(d.map) >= min_dead_ends:
            family, nodes, seed = d.map.name.rsplit("-", 2)  # the generator's FAMILY-M-sSEED
            out.append((index, family, int(nodes), int(seed[1:]), d.robots))
    if len(out) == count:
        return out
    raise CLIError(f"only {len(out)} of {count} draws from {first} on match in {limit}")


def generated_case(text: str, map_seed: int) -> tuple[str, int, int, int]:
    parts = text.split(":")
    if len(parts) != 3 or parts[0] not in TRAINING_FAMILIES:
        raise CLIError(f"--generated '{text}': expected FAMILY:NODES:N with FAMILY one of "
                       f"{', '.join(TRAINING_FAMILIES)}")
    try:
        nodes, robots = positive_int(parts[1]), positive_int(parts[2])
    except argparse.ArgumentTypeError as exc:
        raise CLIError(f"--generated '{text}': {exc}") from None
    check_team(map_from_dict(generate_map(parts[0], nodes, map_seed)), robots)
    return parts[0], nodes, map_seed, robots


def calibrate_all(args) -> None:
    out = Path(args.out_dir)
    dist = training_distribution()  # as distill.py's anchors draw it
    # (file stem, family, nodes, map seed, robots): the draws, then the generated maps
    todo = [(f"draw{k:02d}_{family}-{nodes}-{seed}_n{robots}", family, nodes, seed, robots)
            for k, (_, family, nodes, seed, robots) in enumerate(
                selected_draws(dist, args.first, args.draws, args.robots, args.min_dead_ends))]
    todo += [(f"gen_{family}-{nodes}-{seed}_n{robots}", family, nodes, seed, robots)
             for family, nodes, seed, robots in (generated_case(g, args.map_seed)
                                                 for g in args.generated)]
    out.mkdir(parents=True, exist_ok=True)
    tasks = []
    for stem, family, nodes, seed, robots in todo:
        map_path = out / f"{stem}.yaml"
        map_path.write_text(map_yaml(generate_map(family, nodes, seed)))
        model_path = out / f"{stem}.pt"
        cmd = ["patrol", "calibrate", "--map", str(map_path), "--robots", str(robots),
               "--model", UNIVERSAL, "--idleness-weights", args.idleness_weights,
               "--budget", args.budget,
               "--jobs", str(args.jobs), "--out", str(model_path), "--no-progress"]
        print(" ".join(cmd), flush=True)
        subprocess.run(cmd, check=True)
        tasks.append(f"{map_path}:{robots}:{model_path}:own")
    (out / "tasks.txt").write_text("\n".join(tasks) + "\n")
    print("\n".join(tasks))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--draws", type=int, default=12)
    ap.add_argument("--first", type=int, default=620000, help="draw index of the first draw")
    ap.add_argument("--idleness-weights", default="16,64")
    ap.add_argument("--budget", default="1", help="patrol calibrate's --budget")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--robots", type=int, default=None,
                    help="keep only draws with this team size")
    ap.add_argument("--min-dead-ends", type=float, default=0.0,
                    help="keep only draws with at least this share of dead ends")
    ap.add_argument("--generated", action="append", default=[],
                    help="FAMILY:NODES:N, a generated map at --map-seed; repeatable")
    ap.add_argument("--map-seed", type=int, default=5151, help="map seed of --generated maps")
    ap.add_argument("--out-dir", required=True)
    args = ap.parse_args()
    return run_reporting(lambda: calibrate_all(args), ap.prog)


if __name__ == "__main__":
    sys.exit(main())
