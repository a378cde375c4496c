"""`cyclic`: every robot follows one shared closed walk through all patrol nodes."""

from __future__ import annotations

from patrol_sim.policy import Policy
from patrol_sim.tour import patrol_walk


class CyclicPolicy(Policy):
    name = "cyclic"
    params = {}

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.walk = patrol_walk(self.map)
        self._pos = None  # index into the walk of the node this robot is at

    def decide(self, obs, buffer):
        node = obs.robot_node[self.robot_id]
        if self._pos is None or self.walk[self._pos] != node:
            # First decision, or the robot was moved by another policy: join the walk here.
            self._pos = self.walk.index(node)
        self._pos = (self._pos + 1) % (len(self.walk) - 1)
        return self.walk[self._pos]
