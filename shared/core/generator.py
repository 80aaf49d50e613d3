"""Parametric warehouse layouts: rectangular rack blocks separated by aisles, with pick goals.

The floor, from the outside in: an optional blocked wall, a free border, then a
``blocks_x`` by ``blocks_y`` grid of rack blocks (``block_w`` by ``block_h`` cells each) with
``aisle`` free cells between neighbouring blocks. Goals are pick locations: free cells with a rack
cell next to them (4-neighbourhood), drawn without replacement by a seeded generator.
"""

from __future__ import annotations

import numpy as np

from shared.core.layout import BoolGrid, Goal, Layout

MOVINGAI_WAREHOUSE_NAME = "movingai-like-warehouse-10-20-10-2-1"


def _pair(value: int | tuple[int, int], what: str, minimum: int) -> tuple[int, int]:
    px, py = (value, value) if isinstance(value, int) else value
    if px < minimum or py < minimum:
        raise ValueError(f"{what} must be at least {minimum}, got {value}")
    return int(px), int(py)


def rack_grid(
    blocks_x: int,
    blocks_y: int,
    block_w: int,
    block_h: int,
    aisle: int,
    border: int | tuple[int, int],
    wall: int = 1,
) -> tuple[BoolGrid, BoolGrid]:
    """The free and rack masks of a block warehouse.

    Args:
        blocks_x: Number of rack blocks west to east (>= 1).
        blocks_y: Number of rack blocks south to north (>= 1).
        block_w: Width of one block, cells (>= 1).
        block_h: Height of one block, cells (>= 1).
        aisle: Free cells between neighbouring blocks, both directions (>= 1).
        border: Free cells between the outermost blocks and the wall: one number, or
            ``(west/east, south/north)``; each >= 1 so the aisles are connected.
        wall: Thickness of the blocked frame around the floor, cells (>= 0).

    Returns:
        ``(free, rack)``: two ``(H, W)`` bool arrays indexed ``[y, x]``; ``rack`` marks the rack
        cells only (not the wall). ``W = 2 (wall + border_x) + blocks_x block_w +
        (blocks_x - 1) aisle`` and likewise for ``H``.

    Raises:
        ValueError: when a count or size is out of range.
    """
    for what, v in (("blocks_x", blocks_x), ("blocks_y", blocks_y)):
        if v < 1:
            raise ValueError(f"{what} must be at least 1, got {v}")
    for what, v in (("block_w", block_w), ("block_h", block_h), ("aisle", aisle)):
        if v < 1:
            raise ValueError(f"{what} must be at least 1, got {v}")
    if wall < 0:
        raise ValueError(f"wall must be at least 0, got {wall}")
    bx, by = _pair(border, "border", 1)
    width = 2 * (wall + bx) + blocks_x * block_w + (blocks_x - 1) * aisle
    height = 2 * (wall + by) + blocks_y * block_h + (blocks_y - 1) * aisle
    free = np.zeros((height, width), dtype=bool)
    free[wall : height - wall, wall : width - wall] = True
    rack = np.zeros_like(free)
    for j in range(blocks_y):
        y0 = wall + by + j * (block_h + aisle)
        for i in range(blocks_x):
            x0 = wall + bx + i * (block_w + aisle)
            rack[y0 : y0 + block_h, x0 : x0 + block_w] = True
    free &= ~rack
    return free, rack


def pick_candidates(free: BoolGrid, rack: BoolGrid) -> list[tuple[int, int]]:
    """Free cells with a rack cell among their 4 neighbours.

    Args:
        free: ``(H, W)`` bool, ``free[y, x]``.
        rack: ``(H, W)`` bool, ``rack[y, x]`` marks rack cells.

    Returns:
        ``(x, y)`` cells in cell-index order (``y`` ascending, then ``x``).
    """
    padded = np.pad(rack, 1, constant_values=False)
    touches = padded[:-2, 1:-1] | padded[2:, 1:-1] | padded[1:-1, :-2] | padded[1:-1, 2:]
    ys, xs = np.nonzero(free & touches)
    return [(int(x), int(y)) for x, y in zip(xs, ys, strict=True)]


def warehouse_layout(
    blocks_x: int,
    blocks_y: int,
    block_w: int,
    block_h: int,
    aisle: int,
    border: int | tuple[int, int],
    n_goals: int,
    seed: int,
    name: str = "warehouse",
    *,
    wall: int = 1,
    cell_size_m: float = 1.0,
) -> Layout:
    """A block warehouse with ``n_goals`` pick locations next to racks.

    Args:
        blocks_x: Number of rack blocks west to east.
        blocks_y: Number of rack blocks south to north.
        block_w: Width of one block, cells.
        block_h: Height of one block, cells.
        aisle: Free cells between neighbouring blocks.
        border: Free cells around the block grid: one number or ``(west/east, south/north)``.
        n_goals: Number of pick goals, ``1 <= n_goals <=`` the number of cells next to racks.
        seed: Seed of the goal draw; the same arguments give the same layout.
        name: Layout name.
        wall: Thickness of the blocked frame around the floor, cells.
        cell_size_m: Side of one cell, metres (the origin is ``(0, 0)``).

    Returns:
        The layout; goal ids are ``pick-01, pick-02, ...`` in cell-index order.

    Raises:
        ValueError: on an out-of-range size or goal count.
    """
    free, rack = rack_grid(blocks_x, blocks_y, block_w, block_h, aisle, border, wall)
    candidates = pick_candidates(free, rack)
    if not 1 <= n_goals <= len(candidates):
        raise ValueError(
            f"n_goals must be between 1 and {len(candidates)} (cells next to racks), got {n_goals}"
        )
    rng = np.random.default_rng(seed)
    chosen = sorted(int(i) for i in rng.choice(len(candidates), size=n_goals, replace=False))
    digits = max(2, len(str(n_goals)))
    goals = tuple(Goal(f"pick-{k + 1:0{digits}d}", candidates[i]) for k, i in enumerate(chosen))
    return Layout(name=name, free=free, goals=goals, cell_size_m=cell_size_m)


def movingai_like_warehouse(n_goals: int = 10, seed: int = 0) -> Layout:
    """A layout shaped like the Moving AI map ``warehouse-10-20-10-2-1``.

    10 x 20 rack blocks of 10 x 2 cells, 1-cell aisles, a 25-cell free border west and east and a
    1-cell border south and north, inside a 1-cell wall: 161 x 63 cells, 5,699 free, 1 m cells.

    Args:
        n_goals: Number of pick goals.
        seed: Seed of the goal draw.

    Returns:
        The layout.
    """
    return warehouse_layout(
        10, 20, 10, 2, 1, (25, 1), n_goals, seed, name=MOVINGAI_WAREHOUSE_NAME, wall=1
    )
