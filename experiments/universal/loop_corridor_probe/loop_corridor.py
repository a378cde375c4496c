"""A probe map shape (not a generator family): a corridor loop with chords and a dead-end room
off most corridor nodes, after patrolling_sim's cumberland (22 corridor nodes, 26 corridor
edges: 5 loops; 18 rooms off 13 of them). Written to ask whether such maps reproduce the
universal model's one zero-shot miss, cumberland with 2 robots (docs/experiments.md,
2026-12-25).

    python loop_corridor.py CORRIDOR CHORDS ROOM_SHARE SEED OUT.yaml
"""

import math
import sys

import numpy as np
import yaml


def loop_corridor(corridor: int, chords: int, room_share: float, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    nodes, edges = {}, []
    radius = 40.0
    for i in range(corridor):  # corridor nodes evenly round a circle
        a = 2 * math.pi * i / corridor
        nodes[i] = [round(radius * math.cos(a), 1), round(radius * math.sin(a), 1)]
    for i in range(corridor):
        edges.append([i, (i + 1) % corridor, int(rng.integers(3, 11))])
    ends = set()
    for _ in range(chords):  # chords between corridor nodes at least 3 apart round the loop
        while True:
            a, b = sorted(rng.choice(corridor, 2, replace=False).tolist())
            if min(b - a, corridor - (b - a)) >= 3 and not {a, b} & ends:
                break
        ends |= {a, b}
        edges.append([a, b, int(rng.integers(6, 14))])
    room = corridor
    for i in range(corridor):  # a room (a dead end) off most corridor nodes
        if rng.random() < room_share:
            x, y = nodes[i]
            nodes[room] = [round(x * 1.1, 1), round(y * 1.1, 1)]
            edges.append([i, room, int(rng.integers(2, 7))])
            room += 1
    return {"name": f"loop-corridor-{corridor}-{chords}-s{seed}", "frame_id": "map",
            "nodes": nodes, "edges": edges}


if __name__ == "__main__":
    corridor, chords, share, seed = (int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]),
                                     int(sys.argv[4]))
    with open(sys.argv[5], "w") as f:
        yaml.safe_dump(loop_corridor(corridor, chords, share, seed), f, default_flow_style=None)
