"""Synthetic warehouse walks with known intentions, from a seed.

Walk kinds (one pose per second, one cell per move; see ``docs/evaluation.md``):

* ``shortest``: a shortest 4-connected path from a random start to the goal, ties between
  equally short moves drawn at random.
* ``noisy``: the same path with pauses (at each cell, with probability ``pause_p``, the worker
  stands for 1-3 s) and poses with the larger ``noisy_pos_sigma_m`` / ``noisy_heading_sigma_deg``
  noise.
* ``suboptimal``: a shortest path through a random waypoint that makes the walk 4 cells to
  ``max_detour`` times longer than the shortest one.
* ``change``: walks shortest towards goal A for 35-60 % of the path, then switches to goal B
  and walks shortest to B. B is drawn among the goals whose shortest path leaves A's at once
  (the first move towards B does not bring the worker closer to A), so the switch is visible in
  the walk; the pose index of the switch is recorded.
* ``aimless``: a random walk: each second the worker stays with probability ``stay_p``, else
  steps to a uniformly drawn free 4-neighbour.

Poses are at cell centres plus Gaussian noise (``pos_sigma_m``, clipped to ``±0.3`` of a cell
so the pose stays in its cell), heading along the move that led into the cell (the first move's
direction at the start, unchanged on a stay) plus Gaussian noise (``heading_sigma_deg``).
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from shared.core.generator import pick_candidates
from shared.core.layout import BoolGrid, Goal, Layout
from shared.core.motion import Pose
from shared.evaluation.harness import Walk

IntGrid = npt.NDArray[np.int64]
Cell = tuple[int, int]
MOVES: tuple[Cell, ...] = ((0, 1), (0, -1), (-1, 0), (1, 0))
KINDS = ("shortest", "noisy", "suboptimal", "change", "aimless")
GOAL_DIRECTED = ("shortest", "noisy", "suboptimal")


@dataclass(frozen=True)
class WalkConfig:
    """How many walks of each kind, and their noise.

    Attributes:
        n_per_kind: Walks of each goal-directed kind (``shortest``, ``noisy``, ``suboptimal``).
        n_change: Change-of-mind walks.
        n_aimless: Aimless walks.
        aimless_steps: Poses of an aimless walk.
        min_distance: Shortest start-to-goal distance, cells.
        dt_s: Time between poses, seconds.
        pos_sigma_m: Standard deviation of the position noise, metres.
        heading_sigma_deg: Standard deviation of the heading noise, degrees.
        noisy_pos_sigma_m: Position noise of ``noisy`` walks, metres.
        noisy_heading_sigma_deg: Heading noise of ``noisy`` walks, degrees.
        pause_p: Per-cell probability of a pause in a ``noisy`` walk.
        max_detour: Longest ``suboptimal`` walk as a multiple of the shortest.
        stay_p: Per-second probability of standing still in an aimless walk.
    """

    n_per_kind: int = 40
    n_change: int = 40
    n_aimless: int = 60
    aimless_steps: int = 60
    min_distance: int = 20
    dt_s: float = 1.0
    pos_sigma_m: float = 0.1
    heading_sigma_deg: float = 8.0
    noisy_pos_sigma_m: float = 0.2
    noisy_heading_sigma_deg: float = 15.0
    pause_p: float = 0.1
    max_detour: float = 1.5
    stay_p: float = 0.1


def bfs(free: BoolGrid, source: Cell) -> IntGrid:
    """``(H, W)`` 4-connected steps from ``source`` to every cell, ``-1`` where unreachable."""
    h, w = free.shape
    dist = np.full((h, w), -1, dtype=np.int64)
    dist[source[1], source[0]] = 0
    queue = deque([source])
    while queue:
        x, y = queue.popleft()
        for dx, dy in MOVES:
            nx, ny = x + dx, y + dy
            if 0 <= nx < w and 0 <= ny < h and free[ny, nx] and dist[ny, nx] < 0:
                dist[ny, nx] = dist[y, x] + 1
                queue.append((nx, ny))
    return dist


def _neighbours(free: BoolGrid, cell: Cell) -> list[Cell]:
    h, w = free.shape
    out = []
    for dx, dy in MOVES:
        nx, ny = cell[0] + dx, cell[1] + dy
        if 0 <= nx < w and 0 <= ny < h and free[ny, nx]:
            out.append((nx, ny))
    return out


def descend(free: BoolGrid, dist: IntGrid, start: Cell, rng: np.random.Generator) -> list[Cell]:
    """A random shortest path from ``start`` down ``dist`` to its source (both included)."""
    path = [start]
    cell = start
    while dist[cell[1], cell[0]] > 0:
        d = dist[cell[1], cell[0]]
        steps = [n for n in _neighbours(free, cell) if dist[n[1], n[0]] == d - 1]
        cell = steps[int(rng.integers(len(steps)))]
        path.append(cell)
    return path


def pick_goals(free: BoolGrid, n_goals: int, seed: int) -> tuple[Goal, ...]:
    """``n_goals`` pick locations: free cells next to a rack (not next to the outer frame only).

    The rack mask is every blocked cell not on the map's outermost ring.
    """
    rack = ~free
    rack[0, :] = rack[-1, :] = False
    rack[:, 0] = rack[:, -1] = False
    candidates = pick_candidates(free, rack)
    if len(candidates) < n_goals:
        raise ValueError(f"only {len(candidates)} pick candidates for {n_goals} goals")
    rng = np.random.default_rng(seed)
    chosen = sorted(int(i) for i in rng.choice(len(candidates), size=n_goals, replace=False))
    return tuple(Goal(f"pick-{k + 1:02d}", candidates[i]) for k, i in enumerate(chosen))


def poses_from_cells(
    layout: Layout,
    cells: list[Cell],
    cfg: WalkConfig,
    rng: np.random.Generator,
    noise: tuple[float, float] | None = None,
) -> tuple[Pose, ...]:
    """Noisy poses at the walk's cells, one per ``dt_s``, heading along the motion.

    Args:
        noise: ``(pos_sigma_m, heading_sigma_deg)`` (default: ``cfg``'s).
    """
    pos_sigma, head_sigma = noise or (cfg.pos_sigma_m, cfg.heading_sigma_deg)
    cs = layout.cell_size_m
    ox, oy = layout.origin_m
    clip = 0.3 * cs
    heading = 0.0
    for a, b in itertools.pairwise(cells):
        if a != b:
            heading = math.atan2(b[1] - a[1], b[0] - a[0])
            break
    poses = []
    for i, cell in enumerate(cells):
        if i > 0 and cell != cells[i - 1]:
            prev = cells[i - 1]
            heading = math.atan2(cell[1] - prev[1], cell[0] - prev[0])
        nx, ny = np.clip(rng.normal(0.0, pos_sigma, 2), -clip, clip)
        noisy = heading + math.radians(head_sigma) * float(rng.normal())
        x = ox + (cell[0] + 0.5) * cs + float(nx)
        y = oy + (cell[1] + 0.5) * cs + float(ny)
        poses.append(Pose(i * cfg.dt_s, x, y, math.atan2(math.sin(noisy), math.cos(noisy))))
    return tuple(poses)


class WalkGenerator:
    """Seeded walks on one layout (goal distance fields computed once)."""

    def __init__(self, layout: Layout, cfg: WalkConfig, seed: int) -> None:
        self.layout = layout
        self.free = np.array(layout.free)
        self.cfg = cfg
        self.rng = np.random.default_rng(seed)
        self.goal_dist = [bfs(self.free, g.cell) for g in layout.goals]
        ys, xs = np.nonzero(self.free)
        self.free_cells = [(int(x), int(y)) for x, y in zip(xs, ys, strict=True)]

    def _start_for(self, goal: int) -> Cell:
        d = self.goal_dist[goal]
        while True:
            cell = self.free_cells[int(self.rng.integers(len(self.free_cells)))]
            if d[cell[1], cell[0]] >= self.cfg.min_distance:
                return cell

    def _d(self, goal: int, cell: Cell) -> int:
        return int(self.goal_dist[goal][cell[1], cell[0]])

    def shortest(self, goal: int) -> list[Cell]:
        """A random shortest path to ``goal``."""
        return descend(self.free, self.goal_dist[goal], self._start_for(goal), self.rng)

    def noisy(self, goal: int) -> list[Cell]:
        """A shortest path with pauses: at each cell, with probability ``pause_p``, the worker
        stands for 1 to 3 poses (its poses then get the larger ``noisy`` noise)."""
        path: list[Cell] = []
        for cell in self.shortest(goal):
            path.append(cell)
            if self.rng.random() < self.cfg.pause_p:
                path += [cell] * int(self.rng.integers(1, 4))
        return path

    def suboptimal(self, goal: int) -> list[Cell]:
        """A shortest path through a random waypoint (a detour of 4 cells or more)."""
        start = self._start_for(goal)
        from_start = bfs(self.free, start)
        d0 = self._d(goal, start)
        gd = self.goal_dist[goal]
        total = from_start + gd
        ok = (from_start >= 0) & (total >= d0 + 4) & (total <= self.cfg.max_detour * d0)
        ys, xs = np.nonzero(ok)
        if xs.size == 0:
            return descend(self.free, gd, start, self.rng)
        i = int(self.rng.integers(xs.size))
        way = (int(xs[i]), int(ys[i]))
        first = descend(self.free, from_start, way, self.rng)[::-1]
        return first + descend(self.free, gd, way, self.rng)[1:]

    def change(self, goal_a: int) -> tuple[list[Cell], int, int] | None:
        """A walk towards ``goal_a`` that switches goal; ``(cells, switch_index, goal_b)``.

        ``switch_index`` is the index of the first cell walked towards B. ``None`` when no goal
        qualifies from the switch cell.
        """
        to_a = self.shortest(goal_a)
        k = round(self.rng.uniform(0.35, 0.6) * (len(to_a) - 1))
        here = to_a[k]
        options = []
        for b in range(len(self.layout.goals)):
            if b == goal_a or self._d(b, here) < self.cfg.min_distance // 2:
                continue
            nxt = [
                n
                for n in _neighbours(self.free, here)
                if self._d(b, n) == self._d(b, here) - 1
                and self._d(goal_a, n) >= self._d(goal_a, here)
            ]
            if nxt:
                options.append((b, nxt))
        if not options:
            return None
        b, nxt = options[int(self.rng.integers(len(options)))]
        first = nxt[int(self.rng.integers(len(nxt)))]
        rest = descend(self.free, self.goal_dist[b], first, self.rng)
        return to_a[: k + 1] + rest, k + 1, b

    def aimless(self) -> list[Cell]:
        """A random walk of ``aimless_steps`` poses."""
        cell = self.free_cells[int(self.rng.integers(len(self.free_cells)))]
        path = [cell]
        for _ in range(self.cfg.aimless_steps - 1):
            if self.rng.random() >= self.cfg.stay_p:
                nbrs = _neighbours(self.free, cell)
                if nbrs:
                    cell = nbrs[int(self.rng.integers(len(nbrs)))]
            path.append(cell)
        return path

    def walks(self) -> list[Walk]:
        """All walks: each goal-directed kind, then ``change``, then ``aimless``."""
        n_goals = len(self.layout.goals)
        out: list[Walk] = []
        makers = {"shortest": self.shortest, "noisy": self.noisy, "suboptimal": self.suboptimal}
        for kind in GOAL_DIRECTED:
            for i in range(self.cfg.n_per_kind):
                g = int(self.rng.integers(n_goals))
                cells = makers[kind](g)
                noise = (
                    (self.cfg.noisy_pos_sigma_m, self.cfg.noisy_heading_sigma_deg)
                    if kind == "noisy"
                    else None
                )
                out.append(Walk(f"{kind}-{i:03d}", kind, self._poses(cells, noise), g))
        made = 0
        while made < self.cfg.n_change:
            a = int(self.rng.integers(n_goals))
            res = self.change(a)
            if res is None:
                continue
            cells, switch, b = res
            out.append(
                Walk(
                    f"change-{made:03d}",
                    "change",
                    self._poses(cells),
                    b,
                    first_goal=a,
                    switch_pose=switch,
                )
            )
            made += 1
        for i in range(self.cfg.n_aimless):
            out.append(Walk(f"aimless-{i:03d}", "aimless", self._poses(self.aimless()), None))
        return out

    def _poses(
        self, cells: list[Cell], noise: tuple[float, float] | None = None
    ) -> tuple[Pose, ...]:
        return poses_from_cells(self.layout, cells, self.cfg, self.rng, noise)


def warehouse_walks(layout: Layout, cfg: WalkConfig | None = None, seed: int = 0) -> list[Walk]:
    """Every synthetic walk on ``layout`` for ``seed``."""
    return WalkGenerator(layout, cfg or WalkConfig(), seed).walks()
