"""Vision-biased shortest paths (the paper's modified A*) and their average orientation.

The paper's A* subtracts a small ``epsilon`` from the heuristic and the step cost of every tile
the worker sees. With ``epsilon`` small enough to break ties only, the path found is, among the
shortest 4-connected paths from the worker's cell to the goal, one with the most visible tiles.
We compute exactly that, for every state at once, by dynamic programming over the shortest-path
DAG of each goal's distance field:

    best(u) = max over successors v of [vis(v) + best(v)],   best(goal) = 0,

where a successor of ``u`` is a free 4-neighbour one step closer to the goal. Ties are broken by
the action order ``up, down, left, right`` at every step, which selects the lexicographically
smallest move sequence among the optimal paths: deterministic, and independent of any queue.
The path excludes the worker's own tile and includes the goal tile.

With ``ModelParams.connectivity = 8`` (the extension) the paths are 8-connected: distances are
octile (a diagonal step is ``sqrt 2`` cells and never cuts a rack's corner), a successor is a
neighbour whose distance is smaller by exactly the step's length, and the tie order continues
with ``up_right, up_left, down_right, down_left``. Every shortest path between two cells then
has the same number of straight and of diagonal steps (``sqrt 2`` is irrational), so the DAG's
layers by distance are still a topological order.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from shared.core.layout import (
    N_HEADINGS,
    IntArray,
    Layout,
    PerLayout,
    diagonal_neighbour_table,
    neighbour_table,
)
from shared.core.params import ModelParams
from shared.core.visibility import heading_angle, visible_cells

FloatArray = npt.NDArray[np.float64]
UNREACHABLE = -1
_BATCH_ELEMENTS = 4_000_000  # states x cells per DP batch (bounds memory to ~100 MB)
SQRT2 = math.sqrt(2.0)
DIST_TOL = 1e-9
"""Relative tolerance: two octile distances ``d`` closer than ``DIST_TOL * max(1, d)`` cells are
equal. Summation error grows about like ``d * 1e-16`` per step, while two distinct lengths
``a + b sqrt 2`` with ``d`` below 10,000 cells differ by more than ``1 / (3 d)`` (continued
fractions of ``sqrt 2``), so both sides are many orders of magnitude away."""


def move_table(layout: Layout, connectivity: int) -> IntArray:
    """``(C, 4)`` (connectivity 4) or ``(C, 8)`` int: each cell's neighbour by each move in
    action order (``up, down, left, right[, up_right, up_left, down_right, down_left]``), -1
    where blocked (a diagonal also where it would cut a corner)."""
    if connectivity == 4:
        return neighbour_table(layout)
    return _moves8(layout)


@PerLayout
def _moves8(layout: Layout) -> IntArray:
    table = np.hstack([neighbour_table(layout), diagonal_neighbour_table(layout)])
    table.setflags(write=False)
    return table


def move_lengths(connectivity: int) -> FloatArray:
    """``(4,)`` or ``(8,)`` length in cells of each move of :func:`move_table`."""
    return np.array([1.0] * 4 + ([SQRT2] * 4 if connectivity == 8 else []))


def distance_fields(layout: Layout, connectivity: int) -> npt.NDArray[np.int64 | np.float64]:
    """Shortest path length from every free cell to every goal.

    Returns:
        ``(G, C)``: int steps (connectivity 4) or float octile cells (connectivity 8) to goal
        ``g`` from cell ``c``; ``-1`` where unreachable.
    """
    if connectivity == 8:
        return _octile_fields(layout)
    return _step_fields(layout)


@PerLayout
def _step_fields(layout: Layout) -> IntArray:
    """``(G, C)`` int steps (breadth-first over :func:`neighbour_table`)."""
    nbr = neighbour_table(layout)
    dist = np.full((len(layout.goals), layout.n_cells), UNREACHABLE, dtype=np.int64)
    for g, start in enumerate(layout.goal_cells):
        frontier = np.array([start])
        dist[g, start] = 0
        step = 0
        while frontier.size:
            step += 1
            cand = nbr[frontier].ravel()
            cand = np.unique(cand[cand >= 0])
            cand = cand[dist[g, cand] == UNREACHABLE]
            dist[g, cand] = step
            frontier = cand
    dist.setflags(write=False)
    return dist


@PerLayout
def _octile_fields(layout: Layout) -> FloatArray:
    """``(G, C)`` float octile distances (Dijkstra over :func:`move_table` with connectivity 8)."""
    # plain Python lists in the loop (numpy's per-element access costs several times more);
    # the same additions and comparisons in the same order, so the same floats
    lengths = move_lengths(8).tolist()
    edges = [
        [(v, step) for v, step in zip(row, lengths, strict=True) if v >= 0]
        for row in move_table(layout, 8).tolist()
    ]
    dist = np.full((len(layout.goals), layout.n_cells), float(UNREACHABLE))
    pop, push, tol = heapq.heappop, heapq.heappush, DIST_TOL
    for g, start in enumerate(layout.goal_cells.tolist()):
        d = [float(UNREACHABLE)] * layout.n_cells
        d[start] = 0.0
        heap = [(0.0, start)]
        done = [False] * layout.n_cells
        while heap:
            du, u = pop(heap)
            if done[u]:
                continue
            done[u] = True
            for v, step in edges[u]:
                if done[v]:
                    continue
                dv = du + step
                if d[v] < 0 or dv < d[v] - tol:
                    d[v] = dv
                    push(heap, (dv, v))
        dist[g] = d
    dist.setflags(write=False)
    return dist


def successor_table(
    layout: Layout, dist: npt.NDArray[np.int64 | np.float64], connectivity: int
) -> IntArray:
    """``(C, M)`` int (``M`` = 4 or 8 moves): for each cell, its neighbour by each move when
    that neighbour is one move closer to the goal of distance field ``dist`` ``(C,)``, or -1."""
    nbr = move_table(layout, connectivity)
    lengths = move_lengths(connectivity)
    ok = nbr >= 0
    here = np.broadcast_to(np.asarray(dist, np.float64)[:, None], nbr.shape)
    step = np.broadcast_to(lengths[None, :], nbr.shape)
    closer = np.zeros_like(ok)
    there = np.asarray(dist, np.float64)[nbr[ok]]
    tol = DIST_TOL * np.maximum(1.0, here[ok])
    closer[ok] = (there >= 0) & (np.abs(here[ok] - step[ok] - there) <= tol)
    closer &= (np.asarray(dist) > 0)[:, None]
    return np.where(closer, nbr, -1)


@dataclass(frozen=True)
class PathSummary:
    """The visible part of each state's vision-biased shortest path to one goal.

    Attributes:
        count: ``(B,)`` int, visible path tiles ``N``.
        sum_sin: ``(B,)`` float, sum of ``sin(theta_n)`` over visible path tiles.
        sum_cos: ``(B,)`` float, sum of ``cos(theta_n)`` over visible path tiles.
        choice: ``(B, C)`` int8 successor move chosen at each cell (0..3, or 0..7 with
            connectivity 8; -1 none), kept only when requested.
    """

    count: IntArray
    sum_sin: FloatArray
    sum_cos: FloatArray
    choice: npt.NDArray[np.int8] | None = None


def _layers(dist: npt.NDArray[np.int64 | np.float64]) -> list[IntArray]:
    """Cells grouped by equal distance (ascending); the goal (0) and unreachable omitted.

    A successor is always closer, so each layer depends only on earlier ones."""
    reach = np.nonzero(np.asarray(dist) > 0)[0]
    if reach.size == 0:
        return []
    key = np.round(np.asarray(dist, np.float64)[reach] / DIST_TOL).astype(np.int64)
    order = np.argsort(key, kind="stable")
    cells, key = reach[order], key[order]
    cuts = np.nonzero(np.diff(key))[0] + 1
    return np.split(cells, cuts)


def summarise_paths(
    layout: Layout,
    params: ModelParams,
    goal: int,
    states: npt.ArrayLike,
    keep_choice: bool = False,
) -> PathSummary:
    """Vision-biased shortest path of each state to ``goal``, summarised for the orientation.

    Args:
        goal: Goal index ``g``.
        states: ``(B,)`` int state indices.
        keep_choice: Also return the ``(B, C)`` choice table (to walk the paths).
    """
    st = np.asarray(states, dtype=np.int64)
    conn = params.connectivity
    dist = distance_fields(layout, conn)[goal]
    succ = successor_table(layout, dist, conn)
    layers = _layers(dist)
    cells = layout.cells.astype(np.float64)
    n_cells = layout.n_cells
    count = np.zeros(st.size, dtype=np.int64)
    ssum = np.zeros(st.size)
    csum = np.zeros(st.size)
    choice_all = np.full((st.size, n_cells), -1, dtype=np.int8) if keep_choice else None
    batch = max(1, _BATCH_ELEMENTS // max(1, n_cells))
    for lo in range(0, st.size, batch):
        part = st[lo : lo + batch]
        vis = visible_cells(layout, params, part)
        src = part // N_HEADINGS
        dx = cells[None, :, 0] - cells[src, 0][:, None]
        dy = cells[None, :, 1] - cells[src, 1][:, None]
        r = np.hypot(dx, dy)
        r[r == 0] = 1.0
        vsin = np.where(vis, dy / r, 0.0)
        vcos = np.where(vis, dx / r, 0.0)
        vcount = vis.astype(np.int32)
        best = np.zeros((part.size, n_cells), dtype=np.int32)
        bsin = np.zeros((part.size, n_cells))
        bcos = np.zeros((part.size, n_cells))
        rows = np.arange(part.size)[:, None, None]
        for layer in layers:
            nxt = succ[layer]  # (L, M)
            valid = nxt >= 0
            safe = np.where(valid, nxt, 0)
            cand = np.where(valid[None], best[:, safe] + vcount[:, safe], -1)  # (B, L, 4)
            pick = np.argmax(cand, axis=2)  # first maximum = action order tie-break
            v = np.take_along_axis(np.broadcast_to(safe, cand.shape), pick[..., None], 2)[..., 0]
            best[:, layer] = np.take_along_axis(cand, pick[..., None], 2)[..., 0]
            rsel = rows[..., 0]
            bsin[:, layer] = vsin[rsel, v] + bsin[rsel, v]
            bcos[:, layer] = vcos[rsel, v] + bcos[rsel, v]
            if choice_all is not None:
                choice_all[lo : lo + part.size, layer] = pick.astype(np.int8)
        at = np.arange(part.size)
        reach = dist[src] > 0
        count[lo : lo + part.size] = np.where(reach, best[at, src], 0)
        ssum[lo : lo + part.size] = np.where(reach, bsin[at, src], 0.0)
        csum[lo : lo + part.size] = np.where(reach, bcos[at, src], 0.0)
    return PathSummary(count=count, sum_sin=ssum, sum_cos=csum, choice=choice_all)


def average_orientation(summary: PathSummary, states: npt.ArrayLike) -> FloatArray:
    """The paper's eq. (2): mean bearing of the visible path tiles, radians in ``(-pi, pi]``.

    Returns ``theta_a + pi`` where no path tile is visible (or no path exists).
    """
    k = np.asarray(states, dtype=np.int64) % N_HEADINGS
    theta = np.arctan2(summary.sum_sin, summary.sum_cos)
    behind = np.arctan2(np.sin(heading_angle(k) + math.pi), np.cos(heading_angle(k) + math.pi))
    return np.where(summary.count > 0, theta, behind)


def vision_path(
    layout: Layout, params: ModelParams, goal: int, state: int
) -> list[tuple[int, int]]:
    """The vision-biased shortest path from ``state`` to ``goal`` as ``(x, y)`` cells.

    The worker's own cell is excluded and the goal cell included; empty when the worker stands
    on the goal or the goal is unreachable.
    """
    summary = summarise_paths(layout, params, goal, [state], keep_choice=True)
    assert summary.choice is not None
    choice = summary.choice[0]
    conn = params.connectivity
    succ = successor_table(layout, distance_fields(layout, conn)[goal], conn)
    path: list[tuple[int, int]] = []
    u = int(state) // N_HEADINGS
    while choice[u] >= 0 and succ[u, choice[u]] >= 0:
        u = int(succ[u, choice[u]])
        x, y = layout.cells[u]
        path.append((int(x), int(y)))
    return path
