"""Vision fields: which free tiles a worker at ``(x, y, k)`` sees.

A tile ``u`` is visible from cell ``p`` with heading ``theta_k = k pi / 4`` when

* ``u != p`` (the worker's own tile has no bearing);
* the bearing ``atan2(u_y - p_y, u_x - p_x)`` lies within ``fov / 2`` of ``theta_k``;
* the centre-to-centre distance is within the range limit (if any);
* the straight segment between the cell centres is not occluded: it passes through the
  interior of no blocked tile, and where it passes exactly through a lattice corner, the two
  tiles touching that corner beside the segment are not both blocked (a zero-width gap between
  two racks touching at a corner cannot be seen through; grazing one rack's corner can).

Racks are occluders, never "visible tiles". Everything is computed exactly in integers.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import numpy.typing as npt

from shared.core.layout import N_HEADINGS, BoolGrid, Layout, PerLayout
from shared.core.params import ModelParams

ANGLE_TOL = 1e-9

Offsets = tuple[tuple[int, int], ...]


@lru_cache(maxsize=200_000)
def ray_cells(
    dx: int, dy: int
) -> tuple[Offsets, tuple[tuple[tuple[int, int], tuple[int, int]], ...]]:
    """Tiles crossed by the segment from ``(0, 0)`` to ``(dx, dy)`` (cell centres).

    Returns:
        ``(inner, pinches)``: ``inner`` lists the offsets of the tiles whose interior the open
        segment passes through, excluding both end tiles, in order from the source; ``pinches``
        lists, for every lattice corner the segment passes through, the two offsets of the
        tiles touching that corner beside the segment.

    >>> ray_cells(2, 0)
    (((1, 0),), ())
    >>> ray_cells(1, 1)
    ((), (((1, 0), (0, 1)),))
    """
    sx = 1 if dx >= 0 else -1
    sy = 1 if dy >= 0 else -1
    ax, ay = abs(dx), abs(dy)
    inner: list[tuple[int, int]] = []
    pinches: list[tuple[tuple[int, int], tuple[int, int]]] = []
    i = j = 0
    while (i, j) != (ax, ay):
        # Next crossing of x = i + 1/2 happens at t = (2i+1)/(2ax); of y = j + 1/2 at (2j+1)/(2ay).
        cross_x = (2 * i + 1) * ay if ax else None
        cross_y = (2 * j + 1) * ax if ay else None
        if cross_y is None or (cross_x is not None and cross_x < cross_y):
            i += 1
        elif cross_x is None or cross_y < cross_x:
            j += 1
        else:
            pinches.append(((sx * (i + 1), sy * j), (sx * i, sy * (j + 1))))
            i += 1
            j += 1
        if (i, j) != (ax, ay):
            inner.append((sx * i, sy * j))
    return tuple(inner), tuple(pinches)


def line_of_sight(free: BoolGrid, x0: int, y0: int, x1: int, y1: int) -> bool:
    """True when the centre of ``(x1, y1)`` is not occluded from the centre of ``(x0, y0)``.

    Args:
        free: ``(H, W)`` bool grid, ``free[y, x]``.
    """
    inner, pinches = ray_cells(x1 - x0, y1 - y0)
    for ox, oy in inner:
        if not free[y0 + oy, x0 + ox]:
            return False
    for (ax, ay), (bx, by) in pinches:
        if not free[y0 + ay, x0 + ax] and not free[y0 + by, x0 + bx]:
            return False
    return True


@PerLayout
def los_matrix(layout: Layout) -> npt.NDArray[np.bool_]:
    """``(C, C)`` bool, ``los[p, u]``: the centre of free cell ``u`` is unoccluded from ``p``.

    Vectorised over all source cells for each offset; symmetric; computed once per layout.
    """
    cells = layout.cells
    idx = layout.cell_index
    blocked = ~layout.free
    n = layout.n_cells
    los = np.zeros((n, n), dtype=bool)
    xs, ys = cells[:, 0], cells[:, 1]
    for dy in range(0, layout.height):
        for dx in range(-(layout.width - 1), layout.width):
            if dy == 0 and dx <= 0:
                continue  # each unordered pair once; the diagonal is handled below
            tx, ty = xs + dx, ys + dy
            ok = (tx >= 0) & (tx < layout.width) & (ty < layout.height)
            src = np.nonzero(ok)[0]
            if src.size == 0:
                continue
            dst = idx[ty[src], tx[src]]
            keep = dst >= 0
            src, dst = src[keep], dst[keep]
            if src.size == 0:
                continue
            inner, pinches = ray_cells(dx, dy)
            clear = np.ones(src.size, dtype=bool)
            for ox, oy in inner:
                clear &= ~blocked[ys[src] + oy, xs[src] + ox]
            for (ax, ay), (bx, by) in pinches:
                clear &= ~(
                    blocked[ys[src] + ay, xs[src] + ax] & blocked[ys[src] + by, xs[src] + bx]
                )
            los[src[clear], dst[clear]] = True
    los |= los.T
    np.fill_diagonal(los, True)
    los.setflags(write=False)
    return los


def heading_angle(k: int | npt.NDArray[np.int64]) -> npt.NDArray[np.float64]:
    """Heading index to radians: ``k pi / 4``."""
    return np.asarray(k, dtype=np.float64) * (math.pi / 4.0)


def angle_diff(a: npt.ArrayLike, b: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Absolute angle difference respecting periodicity, in ``[0, pi]`` radians."""
    d = np.mod(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64), 2.0 * math.pi)
    return np.minimum(d, 2.0 * math.pi - d)


def visible_cells(
    layout: Layout, params: ModelParams, states: npt.ArrayLike
) -> npt.NDArray[np.bool_]:
    """Vision fields of a batch of states over the free cells.

    Args:
        states: ``(B,)`` int state indices.

    Returns:
        ``(B, C)`` bool, ``vis[b, u]``: free cell ``u`` is visible from state ``states[b]``.
    """
    st = np.asarray(states, dtype=np.int64)
    cells = layout.cells
    src = st // N_HEADINGS
    k = st % N_HEADINGS
    dx = cells[None, :, 0] - cells[src, 0][:, None]
    dy = cells[None, :, 1] - cells[src, 1][:, None]
    vis = los_matrix(layout)[src].copy()
    vis[np.arange(st.size), src] = False
    if params.fov_deg < 360.0:
        bearing = np.arctan2(dy, dx)
        vis &= angle_diff(bearing, heading_angle(k)[:, None]) <= params.fov_rad / 2.0 + ANGLE_TOL
    if params.vision_range_m is not None:
        reach = params.vision_range_m / layout.cell_size_m
        vis &= dx * dx + dy * dy <= reach * reach + ANGLE_TOL
    return vis


def vision_field(layout: Layout, params: ModelParams, x: int, y: int, k: int) -> BoolGrid:
    """The free tiles visible from ``(x, y, k)`` as an ``(H, W)`` bool grid ``[y, x]``."""
    vis = visible_cells(layout, params, [layout.state_of(x, y, k)])[0]
    grid = np.zeros(layout.free.shape, dtype=bool)
    cells = layout.cells
    grid[cells[vis, 1], cells[vis, 0]] = True
    return grid
