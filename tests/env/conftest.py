"""Fixtures of the PettingZoo environment tests."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def graph_maps() -> Path:
    return REPO / "tests" / "data" / "patrolling_sim_maps"
