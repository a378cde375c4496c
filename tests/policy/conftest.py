"""Shared fixtures for the gat_mat tests: maps, a batch of decisions, the experiment-script runner."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from patrol_sim.maps import load_map

from patrol_policy.features import decision_inputs, map_context
from patrol_policy.network import GraphTensors

from policy_support import random_decisions

torch.set_num_threads(1)


@pytest.fixture(scope="session")
def grid():
    return load_map("grid")


@pytest.fixture(scope="session")
def irregular():
    return load_map("irregular")


@pytest.fixture(scope="session")
def grid_batch(grid):
    ctx = map_context(grid, 3)
    return ctx, decision_inputs(ctx, "extended", 3, random_decisions(grid, 3, 64, seed=1)), \
        GraphTensors.from_context(ctx)


EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"


@pytest.fixture
def run_experiment_script(tmp_path):
    """Run an experiments/ script on a runs.jsonl made of the given runs -> CompletedProcess."""
    def run(script, runs, *args):
        path = tmp_path / "runs.jsonl"
        path.write_text("".join(json.dumps(r) + "\n" for r in runs))
        return subprocess.run([sys.executable, str(EXPERIMENTS / script), *args, str(path)],
                              capture_output=True, text=True)
    return run
