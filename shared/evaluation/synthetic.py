"""Synthetic, human-looking walks with known intentions, from a seed.

Every walk is a sequence of free cells, one pose per second, made by a stochastic process that
:mod:`shared.evaluation.ideal` inverts exactly (the ideal observer). Moves are 8-connected
(a diagonal never cuts a rack's corner) and distances octile (``shared.core.planning``).

**The walking rule** towards a goal ``g``. A move *gains* when it lies on a shortest path to
``g`` (its target is closer by exactly the move's length). A walker keeps the direction of its
previous move while that move still gains; otherwise (and at the first move) it draws one of
the gaining moves uniformly. So walks are shortest paths with few, deliberate changes of
direction, not staircases. The walk ends on the goal's cell.

Walk kinds (see ``docs/evaluation.md``):

* ``shortest``: the rule from a start drawn uniformly among the free cells at least
  ``min_distance`` cells (octile) from the goal; the goal is drawn uniformly.
* ``noisy``: the same, with pauses (after each cell, with probability ``pause_p``, the worker
  stands for 1-3 further poses) and the larger ``noisy_*`` pose noise.
* ``suboptimal``: at each step, with probability ``detour_p``, a uniformly drawn free move that
  does *not* gain (a side step or a step back), otherwise the rule.
* ``change``: the rule towards goal A, switching after ``k = floor(u M + 1/2)`` of the path's
  ``M`` moves (``u`` uniform in ``change_window``) to a goal B drawn uniformly among the other
  goals not on the switch cell, then the rule towards B (the direction kept while it gains for
  B). The pose index of the switch is recorded.
* ``aimless``: each second the worker stays with probability ``stay_p``, else moves to a
  uniformly drawn free 8-neighbour.

**Poses.** Cell centres plus Gaussian noise (``pos_sigma_m``, clipped to ``±0.3`` of a cell so
the pose stays in its cell). The heading follows the motion through the intermediate headings:
it starts along the first move and at every pose turns towards the direction of the move that
led into the cell by at most 45° (a 90° corner shows one pose facing the diagonal, a reversal
three intermediate headings; counter-clockwise on an exact reversal), plus Gaussian noise
(``heading_sigma_deg``). The heading is therefore a function of the cells walked so far, and the
cells are exactly recoverable from the poses: the cell sequence is all an observer can learn
about the goal.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from shared.core.generator import pick_candidates
from shared.core.layout import BoolGrid, Goal, Layout
from shared.core.motion import Pose
from shared.core.planning import DIST_TOL, distance_fields, move_lengths, move_table
from shared.evaluation.harness import Walk

IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
Cell = tuple[int, int]
DELTAS: tuple[Cell, ...] = ((0, 1), (0, -1), (-1, 0), (1, 0), (1, 1), (-1, 1), (1, -1), (-1, -1))
"""``(dx, dy)`` of the 8 moves, in the order of ``shared.core.planning.move_table(..., 8)``."""
KINDS = ("shortest", "noisy", "suboptimal", "change", "aimless")
GOAL_DIRECTED = ("shortest", "noisy", "suboptimal")
TURN_STEP = math.pi / 4.0


@dataclass(frozen=True)
class WalkConfig:
    """How many walks of each kind, and their noise.

    Attributes:
        n_per_kind: Walks of each goal-directed kind (``shortest``, ``noisy``, ``suboptimal``).
        n_change: Change-of-mind walks.
        n_aimless: Aimless walks.
        aimless_steps: Poses of an aimless walk.
        min_distance: Shortest start-to-goal distance, cells (octile).
        dt_s: Time between poses, seconds.
        pos_sigma_m: Standard deviation of the position noise, metres.
        heading_sigma_deg: Standard deviation of the heading noise, degrees.
        noisy_pos_sigma_m: Position noise of ``noisy`` walks, metres.
        noisy_heading_sigma_deg: Heading noise of ``noisy`` walks, degrees.
        pause_p: Per-cell probability of a pause in a ``noisy`` walk.
        detour_p: Per-step probability of a non-gaining move in a ``suboptimal`` walk.
        change_window: Range of the fraction ``u`` of the path walked towards A.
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
    detour_p: float = 0.1
    change_window: tuple[float, float] = (0.35, 0.6)
    stay_p: float = 0.1


def move_probabilities(
    gain: npt.ArrayLike, free: npt.ArrayLike, prev: npt.ArrayLike, detour_p: float = 0.0
) -> FloatArray:
    """The walking rule: the distribution of the next move, vectorised over leading axes.

    Args:
        gain: ``(..., 8)`` bool, the move gains towards the goal.
        free: ``(..., 8)`` bool, the move is possible (target free, no corner cut).
        prev: ``(...)`` int, the previous move (``-1``: none).
        detour_p: Probability of a uniformly drawn non-gaining free move (when there is one).

    Returns:
        ``(..., 8)`` probabilities; all 0 where no move gains (the walker is on the goal: the
        walk has ended).
    """
    g = np.asarray(gain, dtype=bool)
    f = np.asarray(free, dtype=bool)
    p = np.asarray(prev, dtype=np.int64)
    n_gain = g.sum(axis=-1, keepdims=True)
    keep = (p[..., None] == np.arange(8)) & g
    kept = keep.any(axis=-1, keepdims=True)
    out: FloatArray = np.where(kept, keep, g / np.maximum(n_gain, 1)).astype(np.float64)
    if detour_p > 0.0:
        other = f & ~g
        n_other = other.sum(axis=-1, keepdims=True)
        mixed = (1.0 - detour_p) * out + detour_p * other / np.maximum(n_other, 1)
        out = np.where(n_other > 0, mixed, out)
    return np.where(n_gain > 0, out, 0.0)


class WalkProcess:
    """The walking rule's tables on one layout (shared by the generator and the observer).

    Attributes:
        moves: ``(C, 8)`` int, the cell reached by each move, ``-1`` where impossible.
        dist: ``(G, C)`` octile distance to each goal, ``-1`` unreachable.
        gain: ``(G, C, 8)`` bool, the move gains towards the goal.
        start_ok: ``(G, C)`` bool, a permitted start for the goal (``>= min_distance``).
    """

    def __init__(self, layout: Layout, min_distance: float) -> None:
        self.layout = layout
        self.moves: IntArray = np.asarray(move_table(layout, 8), dtype=np.int64)
        self.dist: FloatArray = np.asarray(distance_fields(layout, 8), dtype=np.float64)
        self.free: BoolArray = self.moves >= 0
        target = np.where(self.free[None], self.dist[:, np.maximum(self.moves, 0)], -1.0)
        d = self.dist[:, :, None]
        tol = DIST_TOL * np.maximum(1.0, d)
        self.gain: BoolArray = (
            self.free[None]
            & (d > 0)
            & (target >= 0)
            & (np.abs(target + move_lengths(8) - d) <= tol)
        )
        self.start_ok: BoolArray = self.dist >= min_distance
        ys, xs = np.nonzero(np.asarray(layout.free))
        self.xy = np.zeros((layout.n_cells, 2), dtype=np.int64)
        self.xy[layout.cell_index[ys, xs]] = np.stack([xs, ys], axis=1)

    def n_moves(self, goal: int, cell: int) -> int:
        """Moves of every shortest path from ``cell`` to ``goal`` (``a`` straight plus ``b``
        diagonal, unique because ``sqrt 2`` is irrational); ``-1`` when unreachable."""
        d = float(self.dist[goal, cell])
        if d < 0:
            return -1
        for b in range(int(d / math.sqrt(2.0)) + 1):
            a = d - b * math.sqrt(2.0)
            if abs(a - round(a)) <= 1e-6 * max(1.0, d):
                return round(a) + b
        raise ValueError(f"distance {d} is not a + b sqrt 2")


def switch_probabilities(n_moves: int, window: tuple[float, float]) -> FloatArray:
    """``(M + 1,)`` P(k) of the switch index ``k = floor(u M + 1/2)``, ``u ~ U(window)``."""
    lo, hi = window
    k = np.arange(n_moves + 1, dtype=np.float64)
    m = max(n_moves, 1)
    upper = np.minimum(hi, (k + 0.5) / m)
    lower = np.maximum(lo, (k - 0.5) / m)
    out: FloatArray = np.maximum(upper - lower, 0.0) / (hi - lo)
    return out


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


def headings(cells: list[Cell]) -> list[float]:
    """The noiseless heading at each pose (module docstring): along the first move, then
    turning by at most 45° per pose towards the direction of the move into the cell."""
    motion = 0.0
    for a, b in itertools.pairwise(cells):
        if a != b:
            motion = math.atan2(b[1] - a[1], b[0] - a[0])
            break
    heading = motion
    out = []
    for i, cell in enumerate(cells):
        if i > 0 and cell != cells[i - 1]:
            prev = cells[i - 1]
            motion = math.atan2(cell[1] - prev[1], cell[0] - prev[0])
        diff = math.remainder(motion - heading, 2.0 * math.pi)
        if abs(diff) > math.pi - 1e-9:
            diff = math.pi  # exact reversal: counter-clockwise
        heading += max(-TURN_STEP, min(TURN_STEP, diff))
        heading = math.remainder(heading, 2.0 * math.pi)
        out.append(heading)
    return out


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
    poses = []
    for i, (cell, heading) in enumerate(zip(cells, headings(cells), strict=True)):
        nx, ny = np.clip(rng.normal(0.0, pos_sigma, 2), -clip, clip)
        noisy = heading + math.radians(head_sigma) * float(rng.normal())
        x = ox + (cell[0] + 0.5) * cs + float(nx)
        y = oy + (cell[1] + 0.5) * cs + float(ny)
        poses.append(Pose(i * cfg.dt_s, x, y, math.atan2(math.sin(noisy), math.cos(noisy))))
    return tuple(poses)


class WalkGenerator:
    """Seeded walks on one layout (the rule's tables computed once)."""

    def __init__(self, layout: Layout, cfg: WalkConfig, seed: int) -> None:
        self.layout = layout
        self.cfg = cfg
        self.rng = np.random.default_rng(seed)
        self.process = WalkProcess(layout, cfg.min_distance)

    def _draw(self, p: FloatArray) -> int:
        return int(np.searchsorted(np.cumsum(p), self.rng.random() * p.sum(), side="right"))

    def _start_for(self, goal: int) -> int:
        ok = np.flatnonzero(self.process.start_ok[goal])
        if ok.size == 0:
            raise ValueError(f"no start {self.cfg.min_distance} cells from goal {goal}")
        return int(ok[int(self.rng.integers(ok.size))])

    def walk_to(
        self, goal: int, start: int, prev: int = -1, detour_p: float = 0.0
    ) -> tuple[list[int], list[int]]:
        """``(cells, moves)`` of the rule from ``start`` (cell index) to ``goal``."""
        pr = self.process
        cells: list[int] = [start]
        moves: list[int] = []
        cap = 10 * int(pr.dist[goal, start]) + 100
        while pr.dist[goal, cells[-1]] > 0 and len(moves) < cap:
            c = cells[-1]
            m = self._draw(move_probabilities(pr.gain[goal, c], pr.free[c], prev, detour_p))
            cells.append(int(pr.moves[c, m]))
            moves.append(m)
            prev = m
        return cells, moves

    def _xy(self, cells: list[int]) -> list[Cell]:
        return [(int(x), int(y)) for x, y in self.process.xy[cells]]

    def shortest(self, goal: int) -> list[Cell]:
        """A walk by the rule to ``goal``."""
        return self._xy(self.walk_to(goal, self._start_for(goal))[0])

    def noisy(self, goal: int) -> list[Cell]:
        """A walk by the rule with pauses of 1-3 poses after a cell, with ``pause_p``."""
        path: list[Cell] = []
        for cell in self.shortest(goal):
            path.append(cell)
            if self.rng.random() < self.cfg.pause_p:
                path += [cell] * int(self.rng.integers(1, 4))
        return path

    def suboptimal(self, goal: int) -> list[Cell]:
        """A walk by the rule with a non-gaining move at each step with ``detour_p``."""
        start = self._start_for(goal)
        return self._xy(self.walk_to(goal, start, detour_p=self.cfg.detour_p)[0])

    def change(self, goal_a: int) -> tuple[list[Cell], int, int]:
        """A walk towards ``goal_a`` that switches goal; ``(cells, switch_index, goal_b)``.

        ``switch_index`` is the index of the first cell walked towards B.
        """
        cells_a, moves_a = self.walk_to(goal_a, self._start_for(goal_a))
        u = self.rng.uniform(*self.cfg.change_window)
        k = math.floor(u * len(moves_a) + 0.5)
        here = cells_a[k]
        options = [
            b
            for b in range(len(self.layout.goals))
            if b != goal_a and self.process.dist[b, here] > 0
        ]
        b = options[int(self.rng.integers(len(options)))]
        rest, _ = self.walk_to(b, here, moves_a[k - 1] if k > 0 else -1)
        return self._xy(cells_a[: k + 1] + rest[1:]), k + 1, b

    def aimless(self) -> list[Cell]:
        """A random walk of ``aimless_steps`` poses over free 8-neighbours."""
        pr = self.process
        cell = int(self.rng.integers(self.layout.n_cells))
        path = [cell]
        for _ in range(self.cfg.aimless_steps - 1):
            if self.rng.random() >= self.cfg.stay_p:
                nbrs = pr.moves[cell][pr.free[cell]]
                if nbrs.size:
                    cell = int(nbrs[int(self.rng.integers(nbrs.size))])
            path.append(cell)
        return self._xy(path)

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
        for i in range(self.cfg.n_change if n_goals >= 3 else 0):
            a = int(self.rng.integers(n_goals))
            cells, switch, b = self.change(a)
            out.append(
                Walk(f"change-{i:03d}", "change", self._poses(cells), b, a, switch_pose=switch)
            )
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
