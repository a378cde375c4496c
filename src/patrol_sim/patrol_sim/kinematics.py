"""Kinematic stand-in robots that drive a map's corridors (no rclpy; `fake_robots_node` is the
ROS adapter). Used for demos and tests of the fleet node in place of Nav2 robots.

A robot drives from node to node along the map's corridor edges (through its waypoints), taking
the fastest way to its goal. On a corridor edge of length w steps it moves at the map's pace, w ×
step_duration seconds for the edge, or at a fixed `speed` (m/s) when one is given; off the
corridors (a start pose beside the graph) at the map's mean pace. A new goal preempts the old
one: from the middle of an edge the robot goes on or turns back, whichever is faster.
"""

from __future__ import annotations

import math

import networkx as nx

from patrol_sim.maps import PatrolMap


class CorridorGraph:
    """The corridor graph of a map with travel times in seconds."""

    def __init__(self, patrol_map: PatrolMap, step_duration: float, speed: float = 0.0):
        self.map = patrol_map
        self.xy = {i: tuple(map(float, n.xy)) for i, n in patrol_map.nodes.items()}
        self.graph = nx.Graph()
        total_m = total_s = 0.0
        for u, v, w in patrol_map.edges:
            metres = math.dist(self.xy[u], self.xy[v])
            seconds = metres / speed if speed > 0 else w * step_duration
            self.graph.add_edge(u, v, seconds=seconds)
            total_m, total_s = total_m + metres, total_s + seconds
        self.off_graph_speed = speed if speed > 0 else total_m / total_s
        self._paths = dict(nx.all_pairs_dijkstra(self.graph, weight="seconds"))

    def seconds(self, a: int, b: int) -> float:
        """Travel time of the straight move a -> b: its corridor edge, else at the mean pace."""
        data = self.graph.get_edge_data(a, b)
        return data["seconds"] if data is not None else math.dist(self.xy[a], self.xy[b]) / self.off_graph_speed

    def path(self, a: int, b: int) -> tuple[float, list[int]]:
        dist, paths = self._paths[a]
        return dist[b], paths[b]

    def nearest(self, x: float, y: float) -> int:
        return min(self.xy, key=lambda i: math.dist(self.xy[i], (x, y)))


class KinematicRobot:
    """One robot: `set_goal(node_id)`, then `advance(seconds)`; `xy` and `yaw` say where it is."""

    def __init__(self, corridors: CorridorGraph, x: float, y: float):
        self.c = corridors
        self.xy = (float(x), float(y))
        self.yaw = 0.0
        self.prev: int | None = None   # the map node it last reached (None: off the graph)
        self.route: list[int] = []      # map node ids still to reach, the goal last
        at = corridors.nearest(x, y)
        if math.dist(corridors.xy[at], self.xy) < 1e-9:
            self.prev = at

    def set_goal(self, goal: int) -> None:
        if not self.route and self.prev is not None:  # at a node
            self.route = self.c.path(self.prev, goal)[1][1:]
            return
        # between two nodes (or off the graph): via either end of the segment it is on
        ends = [self.route[0]] if self.route else []
        if self.prev is not None:
            ends.append(self.prev)
        if not ends:
            ends = [self.c.nearest(*self.xy)]

        def cost(end: int) -> float:
            frac = math.dist(self.xy, self.c.xy[end]) / max(1e-9, self._seg_len(end))
            return frac * self._seg_seconds(end) + self.c.path(end, goal)[0]

        best = min(ends, key=cost)
        if self.route and best != self.route[0]:  # it turns back: the segment's far end is behind it
            self.prev = self.route[0]
        self.route = [best] + self.c.path(best, goal)[1][1:]

    def _seg_other(self, end: int) -> int | None:
        """The other end of the segment the robot is on, when heading for `end`."""
        if self.route and end == self.route[0]:
            return self.prev
        return self.route[0] if self.route else None

    def _seg_len(self, end: int) -> float:
        other = self._seg_other(end)
        return math.dist(self.c.xy[other], self.c.xy[end]) if other is not None else \
            math.dist(self.xy, self.c.xy[end])

    def _seg_seconds(self, end: int) -> float:
        other = self._seg_other(end)
        if other is not None:
            return self.c.seconds(other, end)
        return math.dist(self.xy, self.c.xy[end]) / self.c.off_graph_speed

    def advance(self, dt: float) -> None:
        while dt > 0 and self.route:
            nxt = self.route[0]
            length = self._seg_len(nxt)
            speed = length / self._seg_seconds(nxt) if length > 0 else math.inf
            left = math.dist(self.xy, self.c.xy[nxt])
            tx, ty = self.c.xy[nxt]
            if left > 1e-12:
                self.yaw = math.atan2(ty - self.xy[1], tx - self.xy[0])
            if speed * dt >= left:
                dt -= left / speed if speed < math.inf else 0.0
                self.xy, self.prev = (tx, ty), nxt
                self.route.pop(0)
            else:
                f = speed * dt / left
                self.xy = (self.xy[0] + f * (tx - self.xy[0]), self.xy[1] + f * (ty - self.xy[1]))
                dt = 0.0

    @property
    def moving(self) -> bool:
        return bool(self.route)


# How the stand-ins publish poses: `continuous` at a steady rate, or `amcl` as AMCL does (a
# latched first pose, then one per MotionGate step of motion).
POSE_MODES = ("continuous", "amcl")


class MotionGate:
    """AMCL's rule for publishing a pose (nav2_amcl: `update_min_d`, `update_min_a`): the first
    pose, then a pose only once the robot has moved more than `min_d` metres or turned more than
    `min_a` radians since the last one it published. A robot that stands still publishes nothing."""

    def __init__(self, min_d: float = 0.25, min_a: float = 0.2):
        self.min_d, self.min_a = min_d, min_a
        self.last: tuple[float, float, float] | None = None

    def due(self, x: float, y: float, yaw: float) -> bool:
        """Whether a pose at (x, y, yaw) is published; if so, it becomes the last one."""
        if self.last is not None:
            lx, ly, lyaw = self.last
            turn = abs(math.remainder(yaw - lyaw, math.tau))
            if math.dist((lx, ly), (x, y)) <= self.min_d and turn <= self.min_a:
                return False
        self.last = (x, y, yaw)
        return True


FAULT_KINDS = ("silent", "stall", "abort")


def parse_faults(text: str, robots: int) -> list[tuple[int, str, int, float]]:
    """'ROBOT:KIND:AFTER:SECONDS;...' -> [(robot, kind, after_arrivals, seconds)]. KIND is
    `silent` (stops publishing poses, keeps driving), `stall` (stops moving, keeps publishing) or
    `abort` (drops every goal it receives, standing where it is, as after a Nav2 goal abort);
    it starts after the robot's AFTER-th arrival and lasts SECONDS (0 = for good)."""
    out = []
    for item in filter(None, (x.strip() for x in text.split(";"))):
        parts = item.split(":")
        if len(parts) != 4:
            raise ValueError(f"fault '{item}' is not ROBOT:KIND:AFTER:SECONDS")
        try:
            robot, kind, after, seconds = int(parts[0]), parts[1], int(parts[2]), float(parts[3])
        except ValueError:
            raise ValueError(f"fault '{item}' is not ROBOT:KIND:AFTER:SECONDS") from None
        if not 0 <= robot < robots:
            raise ValueError(f"fault '{item}': robot {robot} is not in 0..{robots - 1}")
        if kind not in FAULT_KINDS:
            raise ValueError(f"fault '{item}': kind must be silent, stall or abort, got '{kind}'")
        if after < 0 or not seconds >= 0 or math.isinf(seconds):
            raise ValueError(f"fault '{item}': AFTER and SECONDS must be >= 0")
        out.append((robot, kind, after, seconds))
    return out
