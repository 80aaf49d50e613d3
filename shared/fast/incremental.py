"""Incremental rebuild: after a rack moves, recompute only what the change can reach.

A state's average orientation towards a goal depends only on its cell's shortest-path region
(found by following distances) and on the sight lines to the region's cells, which stay inside
the bounding box of the cell and its region. So, per goal, a cell's orientations are reused
from the previous tables unless a changed tile, or a cell whose distance to that goal changed,
lies in its recorded box grown by one cell (the one-cell margin covers the neighbours the
region search looks at); and where one does, they are still reused when the region avoids the
changed tiles in both layouts and each sight line that crosses a change sees the same in both
(:func:`shared.fast.kernels.regions_unchanged`). Everything else is recomputed exactly as a
cold build would, so the orientations, and hence the rewards, equal a cold build's bit for bit.
Value iteration then runs as in a cold build (from zero values, to the same stop rule), so the
values are a cold build's too.

Handled changes: any set of tiles blocked or freed on a map of the same size (a rack block
moved, a tile blocked or freed) and goals added, removed or moved (a goal is reused when its id
and cell are unchanged).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import NamedTuple, Protocol

import numba
import numpy as np
import numpy.typing as npt

from shared.core.layout import N_HEADINGS, Layout
from shared.core.mdp import Progress
from shared.core.params import ModelParams
from shared.core.planning import distance_fields, move_lengths, move_table
from shared.core.policy import PolicyTables, build_policy
from shared.fast import kernels
from shared.fast.build import build_policy_fast, orientation_tables, value_iteration

BLOCKED = -2


class Reusable(Protocol):
    """What a rebuild reuses from the previous tables (``PolicyTables`` has it, and so has what
    ``shared.policy_store.load_orientations`` reads without the gains)."""

    @property
    def theta_goal(self) -> npt.NDArray[np.float64]:
        """``(G, S)`` average orientations."""
        ...

    @property
    def region_box(self) -> npt.NDArray[np.int16] | None:
        """``(G, C, 4)`` shortest-path region boxes, or ``None``."""
        ...


MAX_CHANGED_FRACTION = 0.05
"""Most tiles (a fraction of the map's) that may differ for an incremental rebuild to be tried:
beyond that most orientations are recomputed anyway."""


def changed_tiles(old: Layout, new: Layout) -> int | None:
    """Tiles blocked or freed between two layouts, or ``None`` when ``old`` cannot seed an
    incremental rebuild of ``new`` (another map size or cell size, or no goal kept with its id
    and cell)."""
    if old.free.shape != new.free.shape or old.cell_size_m != new.cell_size_m:
        return None
    if not {(g.id, g.cell) for g in old.goals} & {(g.id, g.cell) for g in new.goals}:
        return None
    return int(np.count_nonzero(old.free != new.free))


def closest(
    new: Layout, candidates: Sequence[Layout], max_fraction: float = MAX_CHANGED_FRACTION
) -> int | None:
    """Index of the candidate whose tables an incremental rebuild of ``new`` should start from:
    the fewest changed tiles (at most ``max_fraction`` of the map's), then the most goals kept,
    then the latest in ``candidates``; ``None`` when no candidate qualifies.

    >>> from shared.core.layout import Goal, parse_grid
    >>> a = Layout("a", parse_grid(["....", ".#..", "...."]), (Goal("g", (0, 0)),))
    >>> b = Layout("b", parse_grid(["....", "..#.", "...."]), (Goal("g", (0, 0)),))
    >>> closest(b, [a], max_fraction=0.2), closest(b, [a], max_fraction=0.1)
    (0, None)
    """
    limit = max_fraction * new.free.size
    best: tuple[int, int, int] | None = None
    for i, old in enumerate(candidates):
        n = changed_tiles(old, new)
        if n is None or n > limit:
            continue
        kept = len({(g.id, g.cell) for g in old.goals} & {(g.id, g.cell) for g in new.goals})
        rank = (n, -kept, -i)
        if best is None or rank < best:
            best = rank
    return None if best is None else -best[2]


def _dist_grid(layout: Layout, g: int, connectivity: int) -> npt.NDArray[np.float64]:
    grid = np.full(layout.free.shape, float(BLOCKED))
    cells = layout.cells
    grid[cells[:, 1], cells[:, 0]] = distance_fields(layout, connectivity)[g]
    return grid


def _integral(mask: npt.NDArray[np.bool_]) -> npt.NDArray[np.int64]:
    out = np.zeros((mask.shape[0] + 1, mask.shape[1] + 1), dtype=np.int64)
    out[1:, 1:] = mask.astype(np.int64).cumsum(axis=0).cumsum(axis=1)
    return out


def _hits(
    integral: npt.NDArray[np.int64], box: npt.NDArray[np.int64], shape: tuple[int, int]
) -> npt.NDArray[np.bool_]:
    """For boxes ``(n, 4)`` = ``(x_lo, x_hi, y_lo, y_hi)`` grown by one: any marked cell?"""
    h, w = shape
    x0 = np.clip(box[:, 0] - 1, 0, w - 1)
    x1 = np.clip(box[:, 1] + 1, 0, w - 1) + 1
    y0 = np.clip(box[:, 2] - 1, 0, h - 1)
    y1 = np.clip(box[:, 3] + 1, 0, h - 1) + 1
    total = integral[y1, x1] - integral[y0, x1] - integral[y1, x0] + integral[y0, x0]
    return np.asarray(total > 0)


def _near_tiles(changed: npt.NDArray[np.bool_], connectivity: int) -> npt.NDArray[np.bool_]:
    """The tiles a shortest path must avoid to be one in both layouts: the changed tiles, and
    with diagonal moves their 4-neighbours (a diagonal needs both tiles beside it free)."""
    near = changed.copy()
    if connectivity == 8:
        near[1:, :] |= changed[:-1, :]
        near[:-1, :] |= changed[1:, :]
        near[:, 1:] |= changed[:, :-1]
        near[:, :-1] |= changed[:, 1:]
    return near


class _Moves(NamedTuple):
    cells: npt.NDArray[np.int64]
    nbr: npt.NDArray[np.int64]
    succ: npt.NDArray[np.uint8]
    prefixes: tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]


def _moves(layout: Layout, connectivity: int) -> _Moves:
    nbr = np.ascontiguousarray(move_table(layout, connectivity))
    dist = np.ascontiguousarray(distance_fields(layout, connectivity), dtype=np.float64)
    succ = kernels.successor_moves(dist, nbr, move_lengths(connectivity))
    cells = np.ascontiguousarray(layout.cells, dtype=np.int64)
    return _Moves(cells, nbr, succ, kernels.blocked_prefixes(layout.free))


def plan_reuse(
    old: Layout, old_tables: Reusable, new: Layout, connectivity: int
) -> tuple[
    npt.NDArray[np.bool_], list[tuple[int, int, npt.NDArray[np.int64], npt.NDArray[np.int64]]]
]:
    """Which ``(goal, cell)`` orientations of ``new`` must be computed.

    A cell's orientations towards a kept goal are reused when its recorded region box, grown
    by one, holds no changed tile and no cell whose distance to the goal changed; failing that,
    when its shortest-path region avoids the changed tiles in both layouts and each sight line
    from it into the region that meets a changed tile sees the same in both
    (:func:`shared.fast.kernels.regions_unchanged`).

    Returns:
        ``(todo, reuse)``: ``todo`` ``(G_new, C_new)`` bool; ``reuse`` lists, per reused goal,
        ``(g_new, g_old, new_cells, old_cells)`` index arrays of the cells to copy.
    """
    assert old_tables.region_box is not None
    todo = np.ones((len(new.goals), new.n_cells), dtype=bool)
    changed = old.free != new.free
    old_index = old.cell_index
    new_cells = new.cells
    old_of_new = old_index[new_cells[:, 1], new_cells[:, 0]]  # -1 where the cell was a rack
    existed = old_of_new >= 0
    old_goal = {(g.id, g.cell): i for i, g in enumerate(old.goals)}
    kept = []
    for gn, goal in enumerate(new.goals):
        go = old_goal.get((goal.id, goal.cell))
        if go is None:
            continue
        d_old, d_new = _dist_grid(old, go, connectivity), _dist_grid(new, gn, connectivity)
        integral = _integral(changed | (d_old != d_new))
        cand = np.nonzero(existed)[0]
        oc = old_of_new[cand]
        d_then = distance_fields(old, connectivity)[go][oc]
        d_now = distance_fields(new, connectivity)[gn][cand]
        trivial = d_then <= 0
        boxes = old_tables.region_box[go][oc].astype(np.int64)
        keep = np.where(trivial, d_now == d_then, ~_hits(integral, boxes, new.free.shape))
        kept.append((gn, go, cand, oc, keep, ~trivial & ~keep & (d_now > 0)))
    if any(ask.any() for *_, ask in kept):
        pairs = np.concatenate(
            [
                np.stack([np.full(ask.sum(), gn), np.full(ask.sum(), go), cand[ask], oc[ask]], 1)
                for gn, go, cand, oc, _, ask in kept
            ]
        ).astype(np.int64)
        a, b = _moves(new, connectivity), _moves(old, connectivity)
        ys, xs = np.nonzero(changed)
        same = kernels.regions_unchanged(
            pairs, a.cells, a.nbr, a.succ, a.prefixes, b.cells, b.nbr, b.succ, b.prefixes,
            _near_tiles(changed, connectivity), np.stack([xs, ys], 1).astype(np.int64),
            max(1, min(len(pairs), numba.get_num_threads() * 8)),
        )  # fmt: skip
        start = 0
        for _, _, _, _, keep, ask in kept:
            n = int(ask.sum())
            keep[np.nonzero(ask)[0][same[start : start + n]]] = True
            start += n
    reuse = []
    for gn, go, cand, oc, keep, _ in kept:
        todo[gn, cand[keep]] = False
        reuse.append((gn, go, cand[keep], oc[keep]))
    return todo, reuse


def _states(cells: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    return (cells[:, None] * N_HEADINGS + np.arange(N_HEADINGS)[None, :]).ravel()


def rebuild(
    old: Layout,
    old_tables: Reusable,
    new: Layout,
    params: ModelParams,
    progress: Progress | None = None,
) -> PolicyTables:
    """The tables of ``new``, reusing the orientations of ``old_tables`` (built for ``old``
    with ``params``)."""
    if old_tables.region_box is None or old.free.shape != new.free.shape:
        return build_policy_fast(new, params, progress)
    todo, reuse = plan_reuse(old, old_tables, new, params.connectivity)
    theta, box = orientation_tables(new, params, todo)
    for gn, go, nc, oc in reuse:
        theta[gn, _states(nc)] = old_tables.theta_goal[go, _states(oc)]
        box[gn, nc] = old_tables.region_box[go, oc]
    tables = build_policy(new, params, progress, theta_goal=theta, solver=value_iteration)
    return replace(tables, region_box=box)
