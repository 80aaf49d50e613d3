"""Simulated walkers: from goal to goal along shortest paths (4-connected, or 8-connected on a
layout whose model has ``connectivity: 8``), with position noise.

Deterministic for a given seed; no zenoh here (``app`` publishes what :meth:`Walker.advance`
returns).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field

from shared.core.actions import move_delta_map
from shared.core.layout import Layout
from shared.core.motion import pose_cell, walk_actions


def cell_centre(layout: Layout, cell: tuple[int, int]) -> tuple[float, float]:
    """Metric centre of a cell."""
    cs = layout.cell_size_m
    return (
        layout.origin_m[0] + (cell[0] + 0.5) * cs,
        layout.origin_m[1] + (cell[1] + 0.5) * cs,
    )


def path_cells(
    layout: Layout, a: tuple[int, int], b: tuple[int, int], connectivity: int
) -> list[tuple[int, int]]:
    """The cells of a shortest walk from ``a`` to ``b`` (excluding ``a``), empty if none."""
    moves = walk_actions(layout, a, b, layout.n_cells, connectivity)
    deltas = move_delta_map(connectivity)
    cells: list[tuple[int, int]] = []
    cur = a
    for action in moves or []:
        dx, dy = deltas[action]
        cur = (cur[0] + dx, cur[1] + dy)
        cells.append(cur)
    return cells


@dataclass
class Walker:
    """One simulated worker.

    Attributes:
        worker_id: Its id.
        x_m, y_m: True position (metres); ``heading_rad``: direction of travel.
        waypoints: Cell centres still to walk through.
        rng: Its own seeded random source.
        connectivity: Moves of its paths, the layout model's (4 or 8).
    """

    worker_id: str
    x_m: float
    y_m: float
    heading_rad: float
    rng: random.Random
    waypoints: list[tuple[float, float]] = field(default_factory=list)
    pause_s: float = 0.0
    connectivity: int = 4

    def _new_goal(self, layout: Layout) -> None:
        here = pose_cell(layout, self.x_m, self.y_m)
        goals = [g.cell for g in layout.goals if g.cell != here]
        if not goals:
            cells = [(int(c[0]), int(c[1])) for c in layout.cells]
            goals = [c for c in cells if c != here]
        if not goals:
            return
        target = self.rng.choice(goals)
        path = path_cells(layout, here, target, self.connectivity)
        self.waypoints = [cell_centre(layout, c) for c in path]

    def advance(
        self, layout: Layout, dt_s: float, speed_mps: float, noise_m: float
    ) -> tuple[float, float, float]:
        """Walk for ``dt_s``; returns the observed ``(x_m, y_m, heading_rad)`` (noisy, always
        inside a free cell)."""
        if self.pause_s > 0:
            self.pause_s = max(0.0, self.pause_s - dt_s)
        else:
            if not self.waypoints:
                self._new_goal(layout)
            budget = speed_mps * dt_s
            while budget > 0 and self.waypoints:
                tx, ty = self.waypoints[0]
                dx, dy = tx - self.x_m, ty - self.y_m
                dist = math.hypot(dx, dy)
                if dist > 1e-12:
                    self.heading_rad = math.atan2(dy, dx)
                if dist <= budget:
                    self.x_m, self.y_m = tx, ty
                    self.waypoints.pop(0)
                    budget -= dist
                    if not self.waypoints:
                        self.pause_s = 1.0 + self.rng.random()  # a short stop at the goal
                        break
                else:
                    self.x_m += dx / dist * budget
                    self.y_m += dy / dist * budget
                    budget = 0.0
        nx = self.x_m + self.rng.gauss(0.0, noise_m)
        ny = self.y_m + self.rng.gauss(0.0, noise_m)
        cx, cy = pose_cell(layout, nx, ny)
        if not layout.is_free(cx, cy):
            nx, ny = self.x_m, self.y_m
        return nx, ny, self.heading_rad


def spawn_walkers(
    layout: Layout, n: int, seed: int, connectivity: int, prefix: str = "sim"
) -> list[Walker]:
    """``n`` walkers on distinct random free cells (repeating cells when there are fewer)."""
    rng = random.Random(seed)
    cells = [(int(c[0]), int(c[1])) for c in layout.cells]
    rng.shuffle(cells)
    walkers = []
    for i in range(n):
        x, y = cell_centre(layout, cells[i % len(cells)])
        walker_rng = random.Random(rng.getrandbits(64))
        name = f"{prefix}-{i + 1}"
        walkers.append(Walker(name, x, y, 0.0, walker_rng, connectivity=connectivity))
    return walkers
