"""Helpers shared by the classic strategies."""

from __future__ import annotations

from patrol_sim.policy import Buffer


def unclaimed(neighbours: list[int], buffer: Buffer, robot_id: int) -> list[int]:
    """Neighbours that no other robot in the buffer is heading to; all of them if none is left."""
    claimed = {g for r, g in buffer if r != robot_id}
    free = [v for v in neighbours if v not in claimed]
    return free or list(neighbours)
