"""Shared fixtures for the gat_mat tests: maps, small untrained networks, a decision batch."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from patrol_sim.engine import Engine
from patrol_sim.maps import load_map

from patrol_policy.features import VisitMemory, decision_inputs, map_context
from patrol_policy.network import GatMatNet, GraphTensors, NetConfig

torch.set_num_threads(1)


@pytest.fixture(scope="session")
def grid():
    return load_map("grid")


@pytest.fixture(scope="session")
def irregular():
    return load_map("irregular")


def make_net(feature_set="extended", seed=0, **kw):
    torch.manual_seed(seed)
    net = GatMatNet(NetConfig(feature_set=feature_set, **kw))
    net.eval()
    return net


def random_decisions(m, robots, count, seed):
    """Mid-run states of random walks, one deciding robot each, with the buffer that robot
    would see and a `VisitMemory` that saw every round (for the `history` feature set)."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        eng = Engine(m, robots, seed=int(rng.integers(1 << 30)), steps=0)
        memory = VisitMemory(m.num_patrol)
        for _ in range(int(rng.integers(0, 40))):
            memory.update(eng.observation().last_visit)
            for r in eng.deciding():
                nb = m.neighbours[eng.robot_node[r]]
                eng.assign(r, nb[int(rng.integers(len(nb)))])
            eng.advance()
        obs = eng.observation()
        memory.update(obs.last_visit)
        buffer = eng.travelling_buffer()
        order = eng.order.arrange(eng.deciding())
        j = int(rng.integers(len(order)))
        for r in order[:j]:  # earlier deciding robots join the buffer first
            nb = m.neighbours[eng.robot_node[r]]
            buffer.append((r, nb[int(rng.integers(len(nb)))]))
        out.append((obs.idleness, obs.robot_node, obs.robot_target, obs.robot_remaining,
                    order[j], buffer, memory))
    return out


@pytest.fixture(scope="session")
def grid_batch(grid):
    ctx = map_context(grid, 3)
    return ctx, decision_inputs(ctx, "extended", 3, random_decisions(grid, 3, 64, seed=1)), \
        GraphTensors.from_context(ctx)


DOCS_LEARNED = Path(__file__).resolve().parents[2] / "docs" / "learned"


@pytest.fixture
def run_docs_script(tmp_path):
    """Run a docs/learned script on a runs.jsonl made of the given runs -> CompletedProcess."""
    def run(script, runs, *args):
        path = tmp_path / "runs.jsonl"
        path.write_text("".join(json.dumps(r) + "\n" for r in runs))
        return subprocess.run([sys.executable, str(DOCS_LEARNED / script), *args, str(path)],
                              capture_output=True, text=True)
    return run
