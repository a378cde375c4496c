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
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from patrol_sim.maps import map_yaml
from patrol_sim.generator import generate_map

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # distill.py, beside this folder
from distill import UNIVERSAL, training_distribution  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--draws", type=int, default=12)
    ap.add_argument("--first", type=int, default=620000, help="draw index of the first draw")
    ap.add_argument("--idleness-weights", default="16,64")
    ap.add_argument("--budget", default="1", help="patrol calibrate's --budget")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out-dir", required=True)
    args = ap.parse_args()
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    dist = training_distribution()  # as distill.py's anchors draw it
    tasks = []
    for k in range(args.draws):
        d = dist.draw(args.first + k)
        family, nodes, seed = d.map.name.rsplit("-", 2)  # the generator's FAMILY-M-sSEED
        nodes, seed = int(nodes), int(seed[1:])
        stem = f"draw{k:02d}_{family}-{nodes}-{seed}_n{d.robots}"
        map_path = out / f"{stem}.yaml"
        map_path.write_text(map_yaml(generate_map(family, nodes, seed)))
        model_path = out / f"{stem}.pt"
        cmd = ["patrol", "calibrate", "--map", str(map_path), "--robots", str(d.robots),
               "--model", UNIVERSAL, "--idleness-weights", args.idleness_weights,
               "--budget", args.budget,
               "--jobs", str(args.jobs), "--out", str(model_path), "--no-progress"]
        print(" ".join(cmd), flush=True)
        subprocess.run(cmd, check=True)
        tasks.append(f"{map_path}:{d.robots}:{model_path}:own")
    (out / "tasks.txt").write_text("\n".join(tasks) + "\n")
    print("\n".join(tasks))
    return 0


if __name__ == "__main__":
    sys.exit(main())
