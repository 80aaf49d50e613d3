"""Compiled kernels for the offline build (numba), one source cell at a time.

They compute exactly what ``shared.core.visibility`` and ``shared.core.planning`` define (same
line-of-sight rule, same field-of-view test, same tie rule, same summation order), without the
``(C, C)`` line-of-sight matrix: each source cell's view of every cell is cast once (shadow
casting with exact slopes, :func:`visible_masks`) and shared by its goals. Single sight lines
(:func:`line_of_sight`, for the incremental rebuild's reuse test) are tested one run of tiles
per row (or column) crossed against running counts of racks, with an early exit at the first
run holding one.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

ANGLE_TOL = 1e-9
TWO_PI = 2.0 * math.pi
DIST_TOL = 1e-9  # shared.core.planning.DIST_TOL (relative)


@njit(cache=True, nogil=True, inline="always")
def _closer(dist_u, step, dist_v):
    """``v`` is one move of length ``step`` closer to the goal than ``u``."""
    return dist_v >= 0.0 and abs(dist_u - step - dist_v) <= DIST_TOL * max(1.0, dist_u)


def blocked_prefixes(free: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Running counts of racks along the rows and the columns of ``free`` ``(H, W)``.

    Returns:
        ``(rows, cols)``: ``rows[y, x]`` ``(H, W + 1)`` int32, racks in row ``y`` left of
        ``x``; ``cols[x, y]`` ``(W, H + 1)`` the same down column ``x`` (the transposed grid).
    """
    blocked = ~np.asarray(free, dtype=bool)
    h, w = blocked.shape
    rows = np.zeros((h, w + 1), dtype=np.int32)
    cols = np.zeros((w, h + 1), dtype=np.int32)
    rows[:, 1:] = blocked.cumsum(axis=1)
    cols[:, 1:] = blocked.T.cumsum(axis=1)
    return rows, cols


@njit(cache=True, nogil=True, inline="always")
def _run_clear(pre, line, a, b):
    """No rack among tiles ``a..b`` (either order) of row ``line`` of ``pre``."""
    if a > b:
        a, b = b, a
    return pre[line, b + 1] - pre[line, a] == 0


@njit(cache=True, nogil=True)
def _shallow_sight(pre, x0, y0, sx, sy, ax, ay):
    """:func:`line_of_sight` for ``ax >= ay`` in the frame of ``pre`` (rows along ``x``).

    The segment walk of ``shared.core.visibility.ray_cells`` stays in offset row ``j`` from
    the tile it enters on until the ``j``-th crossing of ``y = j + 1/2``; the x-crossings
    before that one number ``ceil(((2j + 1) ax - ay) / (2 ay))``, and an x-crossing at the same
    point is a lattice corner (a pinch). So each row's inner tiles are one run, checked with
    the running counts, and each pinch's two side tiles directly.
    """
    if ay == 0:
        return ax < 2 or _run_clear(pre, y0, x0 + sx, x0 + sx * (ax - 1))
    start = 0
    den = 2 * ay
    for j in range(ay + 1):
        pinch = False
        if j < ay:
            cross = (2 * j + 1) * ax
            end = (cross - ay + den - 1) // den
            pinch = (2 * end + 1) * ay == cross
        else:
            end = ax
        lo = start if j > 0 else 1
        hi = end if j < ay else ax - 1
        if lo <= hi and not _run_clear(pre, y0 + sy * j, x0 + sx * lo, x0 + sx * hi):
            return False
        if pinch:
            xa, ya = x0 + sx * (end + 1), y0 + sy * j
            xb, yb = x0 + sx * end, y0 + sy * (j + 1)
            if pre[ya, xa + 1] != pre[ya, xa] and pre[yb, xb + 1] != pre[yb, xb]:
                return False
            start = end + 1
        else:
            start = end
    return True


@njit(cache=True, nogil=True)
def line_of_sight(rows: np.ndarray, cols: np.ndarray, x0: int, y0: int, x1: int, y1: int) -> bool:
    """``shared.core.visibility.line_of_sight`` from :func:`blocked_prefixes` ``(rows, cols)``,
    in ``O(min(|dx|, |dy|) + 1)``: one run of tiles per row crossed (shallow segments) or per
    column (steep ones), with an early exit at the first run holding a rack."""
    dx, dy = x1 - x0, y1 - y0
    sx = 1 if dx >= 0 else -1
    sy = 1 if dy >= 0 else -1
    ax, ay = abs(dx), abs(dy)
    if ax >= ay:
        return bool(_shallow_sight(rows, x0, y0, sx, sy, ax, ay))
    return bool(_shallow_sight(cols, y0, x0, sy, sx, ay, ax))


@njit(cache=True, nogil=True, inline="always")
def _cmp(an, ad, bn, bd):
    """Sign of ``an / ad - bn / bd`` (``ad, bd > 0``), exactly."""
    d = an * bd - bn * ad
    return (d > 0) - (d < 0)


@njit(cache=True, nogil=True)
def _shadow_insert(seg, n, lon, lod, loc, hin, hid, hic):
    """Add the slope set from ``lon / lod`` to ``hin / hid`` (ends closed where ``loc``,
    ``hic``) to the ``n`` sorted, disjoint segments ``seg`` (rows ``lo_num, lo_den,
    lo_closed, hi_num, hi_den, hi_closed``), merging those it meets; returns the new ``n``."""
    k1 = 0
    while k1 < n:  # first segment not entirely below the new one
        c = _cmp(seg[k1, 3], seg[k1, 4], lon, lod)
        if c > 0 or (c == 0 and (seg[k1, 5] or loc)):
            break
        k1 += 1
    k2 = k1
    while k2 < n:  # first segment entirely above it
        c = _cmp(seg[k2, 0], seg[k2, 1], hin, hid)
        if c > 0 or (c == 0 and not seg[k2, 2] and not hic):
            break
        k2 += 1
    if k2 > k1:  # merge seg[k1:k2] into the new segment
        c = _cmp(seg[k1, 0], seg[k1, 1], lon, lod)
        if c < 0:
            lon, lod, loc = seg[k1, 0], seg[k1, 1], seg[k1, 2]
        elif c == 0:
            loc = max(loc, seg[k1, 2])
        c = _cmp(seg[k2 - 1, 3], seg[k2 - 1, 4], hin, hid)
        if c > 0:
            hin, hid, hic = seg[k2 - 1, 3], seg[k2 - 1, 4], seg[k2 - 1, 5]
        elif c == 0:
            hic = max(hic, seg[k2 - 1, 5])
    shift = 1 - (k2 - k1)
    if shift > 0:
        for k in range(n - 1, k2 - 1, -1):
            seg[k + shift] = seg[k]
    elif shift < 0:
        for k in range(k2, n):
            seg[k + shift] = seg[k]
    seg[k1, 0], seg[k1, 1], seg[k1, 2] = lon, lod, loc
    seg[k1, 3], seg[k1, 4], seg[k1, 5] = hin, hid, hic
    return n + shift


@njit(cache=True, nogil=True, inline="always")
def _octant_cell(swap, sx, sy, x0, y0, i, j):
    """``(x, y)`` of octant coordinates ``(i, j)`` (``i`` along the octant's axis: ``y`` when
    ``swap``, else ``x``; ``sx``, ``sy`` the signs) from the source ``(x0, y0)``."""
    if swap:
        return x0 + sx * j, y0 + sy * i
    return x0 + sx * i, y0 + sy * j


SHADOW_SEGMENTS_PER_TILE = 2
"""Rows of :func:`visible_masks`' scratch per tile of the grid: each segment in shadow holds
the interval of at least one rack or one corner, so an octant never has more segments than
twice its tiles."""


@njit(cache=True, nogil=True)
def visible_masks(index, fov, x0, y0, memo, seg, spans, seen):
    """Every free cell's view from the free cell ``(x0, y0)``, into ``memo`` (which must hold 0
    for every cell before the call): bit ``k`` of ``memo[v]`` is set when cell ``v`` is
    visible with heading ``k`` (its ``fov`` bit, and the sight line clear exactly as
    ``shared.core.visibility.line_of_sight`` says). Shadow casting, in time about the number
    of cells visible rather than the number of cells.

    ``index`` ``(H, W)`` is the layout's ``cell_index`` (``-1`` on racks), ``fov`` the
    :func:`view_masks`, ``seg`` an ``(n, 6)`` int64 scratch array with
    ``n >= SHADOW_SEGMENTS_PER_TILE * H * W + 8`` (the sorted disjoint slope segments in
    shadow) and ``spans`` an ``(n, 2)`` one (the rows of a column still to look at).

    Returns the number of cells with a non-zero mask, listed (each once) at the start of
    ``seen`` ``(C,)``.

    In each of the eight octants, in coordinates ``(i, j)`` with ``0 <= j <= i`` along and
    across the octant's axis, the segment from the source to the centre of cell ``(i, j)`` has
    slope ``j / i``; it passes through the interior of a rack tile ``(a, b)`` of an earlier
    column (``a < i``) exactly when ``j / i`` lies in the open interval of slopes through that
    tile, ``((2b - 1) / (2a + 1), (2b + 1) / (2a - 1))``, and never through a tile of its own or
    a later column, nor (in this octant) one with ``b < 0`` or ``b > a``; and it passes through
    the lattice corner ``(a + 1/2, b + 1/2)`` (``a < i``) exactly when ``j / i = (2b + 1) /
    (2a + 1)``, the tiles beside it there being ``(a + 1, b)`` and ``(a, b + 1)``. So the
    columns are cast in order, each cell tested against the slopes in shadow so far (open
    intervals of racks, single slopes of corners between two racks), all in integers.
    """
    h, w = index.shape
    n_seen = 0
    for octant in range(8):
        swap, sx, sy = octant >= 4, 1 - 2 * (octant & 1), 1 - 2 * ((octant >> 1) & 1)
        if swap:
            i_max = h - 1 - y0 if sy > 0 else y0
            j_max = w - 1 - x0 if sx > 0 else x0
        else:
            i_max = w - 1 - x0 if sx > 0 else x0
            j_max = h - 1 - y0 if sy > 0 else y0
        n = 0
        for i in range(0, i_max + 1):
            top = min(i, j_max)
            # The rows of column i whose slopes are not all in shadow yet, widened by one row
            # each side (a rack or corner there may still reach into a gap): ``spans``. The
            # other rows hold no visible cell, and their racks and corners add no shadow.
            n_sp, prev = 0, -1
            for k in range(n + 1):
                lo = 0 if k == 0 else (seg[k - 1, 3] * i) // seg[k - 1, 4] - 1
                hi = top if k == n else -((-seg[k, 0] * i) // seg[k, 1]) + 1
                lo, hi = max(lo, prev + 1), min(hi, top)
                if lo <= hi:
                    spans[n_sp, 0], spans[n_sp, 1] = lo, hi
                    n_sp += 1
                    prev = hi
            if i > 0:  # the cells of column i against the shadows of columns < i
                k = 0
                for q in range(n_sp):
                    for j in range(spans[q, 0], spans[q, 1] + 1):
                        while k < n:
                            c = _cmp(seg[k, 3], seg[k, 4], j, i)
                            if c > 0 or (c == 0 and seg[k, 5]):
                                break
                            k += 1
                        if k < n:
                            c = _cmp(seg[k, 0], seg[k, 1], j, i)
                            if c < 0 or (c == 0 and seg[k, 2]):
                                continue
                        x, y = _octant_cell(swap, sx, sy, x0, y0, i, j)
                        v = index[y, x]
                        if v >= 0 and memo[v] == 0:  # cells on an octant's edge come twice
                            mask = fov[y - y0 + h - 1, x - x0 + w - 1]
                            if mask != 0:
                                memo[v] = mask
                                seen[n_seen] = v
                                n_seen += 1
                for q in range(n_sp):  # racks of column i
                    for b in range(spans[q, 0], spans[q, 1] + 1):
                        x, y = _octant_cell(swap, sx, sy, x0, y0, i, b)
                        if index[y, x] < 0:
                            n = _shadow_insert(
                                seg, n, 2 * b - 1, 2 * i + 1, 0, 2 * b + 1, 2 * i - 1, 0
                            )
            if i < i_max:  # corners between columns i and i + 1
                for q in range(n_sp):
                    for b in range(spans[q, 0], min(spans[q, 1], j_max - 1) + 1):
                        xa, ya = _octant_cell(swap, sx, sy, x0, y0, i + 1, b)
                        xb, yb = _octant_cell(swap, sx, sy, x0, y0, i, b + 1)
                        if index[ya, xa] < 0 and index[yb, xb] < 0:
                            n = _shadow_insert(
                                seg, n, 2 * b + 1, 2 * i + 1, 1, 2 * b + 1, 2 * i + 1, 1
                            )
            if n == 1:
                c0, c1 = _cmp(seg[0, 0], seg[0, 1], 0, 1), _cmp(seg[0, 3], seg[0, 4], 1, 1)
                if (c0 < 0 or (c0 == 0 and seg[0, 2])) and (c1 > 0 or (c1 == 0 and seg[0, 5])):
                    break  # every slope of the octant is in shadow
    return n_seen


@njit(cache=True, nogil=True)
def _in_view(dx: float, dy: float, k: int, fov_half: float, reach2: float) -> bool:
    if dx * dx + dy * dy > reach2 + ANGLE_TOL:
        return False
    if fov_half >= math.pi:
        return True
    d = (math.atan2(dy, dx) - k * (math.pi / 4.0)) % TWO_PI
    return min(d, TWO_PI - d) <= fov_half + ANGLE_TOL


@njit(cache=True)
def view_masks(height: int, width: int, fov_half: float, reach2: float) -> np.ndarray:
    """``(2 H - 1, 2 W - 1)`` int16: bit ``k`` of ``[dy + H - 1, dx + W - 1]`` is set when a
    tile at offset ``(dx, dy)`` lies in the field of view of heading ``k`` (and within the
    range: ``reach2`` squared cells); 0 at offset ``(0, 0)``. Occlusion is not included."""
    out = np.zeros((2 * height - 1, 2 * width - 1), dtype=np.int16)
    for dy in range(-(height - 1), height):
        for dx in range(-(width - 1), width):
            if dx == 0 and dy == 0:
                continue
            mask = 0
            for k in range(8):
                if _in_view(float(dx), float(dy), k, fov_half, reach2):
                    mask |= 1 << k
            out[dy + height - 1, dx + width - 1] = mask
    return out


@njit(cache=True, nogil=True)
def successor_moves(dist, nbr, step):
    """``(G, C)`` uint8: bit ``a`` set when move ``a`` from the cell is one move closer to the
    goal (:func:`_closer`): the edges of every goal's shortest-path DAG, the same for every
    source."""
    n_goals, n_cells = dist.shape
    out = np.zeros((n_goals, n_cells), np.uint8)
    for g in range(n_goals):
        for u in range(n_cells):
            bits = 0
            for a in range(nbr.shape[1]):
                v = nbr[u, a]
                if v >= 0 and _closer(dist[g, u], step[a], dist[g, v]):
                    bits |= 1 << a
            out[g, u] = bits
    return out


@njit(cache=True, parallel=True)
def moves_and_boxes(dist, succ, nbr, cells):
    """Per goal and cell: the number of moves of its shortest paths to the goal (every one has
    the same) and the bounding box of its shortest-path region, from the DAG of
    :func:`successor_moves` (a cell's region is the cell and its successors' regions).

    Returns:
        ``(moves, box)``: ``(G, C)`` int64 (``-1`` where the goal is unreachable) and
        ``(G, C, 4)`` int64 ``(x_lo, x_hi, y_lo, y_hi)`` (0 where unreachable).
    """
    n_goals, n_cells = dist.shape
    moves = np.full((n_goals, n_cells), -1, np.int64)
    box = np.zeros((n_goals, n_cells, 4), np.int64)
    for g in prange(n_goals):
        for u in np.argsort(dist[g]):  # successors are strictly closer: done before
            if dist[g, u] < 0.0:
                continue
            x, y = cells[u, 0], cells[u, 1]
            box[g, u, 0] = box[g, u, 1] = x
            box[g, u, 2] = box[g, u, 3] = y
            moves[g, u] = 0
            bits = succ[g, u]
            for a in range(nbr.shape[1]):
                if (bits >> a) & 1:
                    v = nbr[u, a]
                    moves[g, u] = moves[g, v] + 1
                    box[g, u, 0] = min(box[g, u, 0], box[g, v, 0])
                    box[g, u, 1] = max(box[g, u, 1], box[g, v, 1])
                    box[g, u, 2] = min(box[g, u, 2], box[g, v, 2])
                    box[g, u, 3] = max(box[g, u, 3], box[g, v, 3])
    return moves, box


@njit(cache=True, nogil=True)
def _region(p, g, succ, nbr, queue, stamp, pos, tag, moves, floor):
    """Cells on some shortest path from ``p`` to goal ``g``, in breadth-first order (every
    shortest path to a cell has the same number of moves, so the reverse order is a
    topological order of the shortest-path DAG); ``succ`` is :func:`successor_moves`.
    ``stamp`` marks the cells met with ``tag`` (it must hold no ``tag`` before the search).

    With ``floor > 0``, cells ``u`` other than ``p`` with ``moves[g, u] < floor`` are not
    expanded (``moves`` from :func:`moves_and_boxes`; with ``floor`` 0 it is not read and the
    whole region is searched): they lie in a later breadth-first layer than every cell ``v``
    with ``moves[g, v] >= floor``, all of which are in the queue, before them, each with its
    successors.

    Returns ``n``: the cells are ``queue[:n]`` (``pos`` gives each one's index there)."""
    n = 1
    queue[0] = p
    stamp[p] = tag
    pos[p] = 0
    head = 0
    while head < n:
        u = queue[head]
        head += 1
        if floor > 0 and head > 1 and moves[g, u] < floor:
            continue
        bits = succ[g, u]
        for a in range(nbr.shape[1]):
            if (bits >> a) & 1:
                v = nbr[u, a]
                if stamp[v] != tag:
                    stamp[v] = tag
                    queue[n] = v
                    pos[v] = n
                    n += 1
    return n


@njit(cache=True, nogil=True)
def _touches(sx, sy, cx, cy, qx, qy):
    """Whether the segment between the centres of cells ``(sx, sy)`` and ``(cx, cy)`` meets
    the closed tile ``(qx, qy)`` (its interior, an edge or a corner): exact, in doubled
    integer coordinates (the tile's two axes and the segment's normal separate them or not)."""
    ax, ay, bx, by = 2 * sx, 2 * sy, 2 * cx, 2 * cy
    lo_x, hi_x, lo_y, hi_y = 2 * qx - 1, 2 * qx + 1, 2 * qy - 1, 2 * qy + 1
    if min(ax, bx) > hi_x or max(ax, bx) < lo_x or min(ay, by) > hi_y or max(ay, by) < lo_y:
        return False
    dx, dy = bx - ax, by - ay
    above = below = False
    for kx in (lo_x, hi_x):
        for ky in (lo_y, hi_y):
            side = dx * (ky - ay) - dy * (kx - ax)
            if side == 0:
                return True
            if side > 0:
                above = True
            else:
                below = True
    return above and below


@njit(cache=True, nogil=True)
def _meets(queue, n, cells, near):
    """Whether one of the cells ``queue[:n]`` lies on a ``near`` tile."""
    j = 0
    while j < n and not near[cells[queue[j], 1], cells[queue[j], 0]]:
        j += 1
    return j < n


@njit(cache=True, parallel=True)
def regions_unchanged(
    pairs,
    cells_new,
    nbr_new,
    succ_new,
    prefixes_new,
    cells_old,
    nbr_old,
    succ_old,
    prefixes_old,
    near,
    changed,
    chunks,
):
    """For each ``(g_new, g_old, c_new, c_old)`` row of ``pairs`` (a source cell and a goal in
    both layouts): whether its vision-biased paths are the same in both.

    They are when the source's shortest-path region avoids every ``near`` tile in both layouts
    (the changed tiles, and for diagonal moves their 4-neighbours, whose racks decide whether a
    diagonal may be taken) and no segment from the source to a cell of the region meets a
    ``changed`` tile. Then every shortest path of one layout is one of the other (same cells,
    same moves, same length), so the region, its distances and its moves are the same, and
    every sight line to its cells crosses the same racks: the programme sees the same inputs.

    Args:
        pairs: ``(P, 4)`` int.
        cells_new, cells_old: ``(C, 2)`` cell coordinates of each layout.
        nbr_new, nbr_old: ``(C, M)`` move tables; ``succ_new``, ``succ_old`` their
            :func:`successor_moves` ``(G, C)``.
        prefixes_new, prefixes_old: :func:`blocked_prefixes` ``(rows, cols)`` of each grid.
        near: ``(H, W)`` bool.
        changed: ``(K, 2)`` ``(x, y)`` of the tiles blocked or freed.
        chunks: Work items, dealt the pairs round-robin (each with its own scratch buffers).

    Returns:
        ``(P,)`` bool.
    """
    rows_new, cols_new = prefixes_new
    rows_old, cols_old = prefixes_old
    n_pairs = pairs.shape[0]
    out = np.zeros(n_pairs, np.bool_)
    for c in prange(chunks):
        q_new = np.empty(cells_new.shape[0], np.int64)
        m_new = np.full(cells_new.shape[0], -1, np.int64)
        p_new = np.empty(cells_new.shape[0], np.int64)
        q_old = np.empty(cells_old.shape[0], np.int64)
        m_old = np.full(cells_old.shape[0], -1, np.int64)
        p_old = np.empty(cells_old.shape[0], np.int64)
        none = np.zeros((1, 1), np.int64)  # whole regions: no moves needed
        for i in range(c, n_pairs, chunks):  # interleaved, as in summarise_all
            gn, go, cn, co = pairs[i, 0], pairs[i, 1], pairs[i, 2], pairs[i, 3]
            n = _region(co, go, succ_old, nbr_old, q_old, m_old, p_old, i, none, 0)
            if _meets(q_old, n, cells_old, near):
                continue
            n = _region(cn, gn, succ_new, nbr_new, q_new, m_new, p_new, i, none, 0)
            if _meets(q_new, n, cells_new, near):
                continue
            sx, sy = cells_new[cn, 0], cells_new[cn, 1]
            clear = True
            for j in range(n):
                ux, uy = cells_new[q_new[j], 0], cells_new[q_new[j], 1]
                for k in range(changed.shape[0]):
                    if _touches(sx, sy, ux, uy, changed[k, 0], changed[k, 1]):
                        # the sight line crosses a change: the same answer in both layouts?
                        seen_new = line_of_sight(rows_new, cols_new, sx, sy, ux, uy)
                        clear = seen_new == line_of_sight(rows_old, cols_old, sx, sy, ux, uy)
                        break
                if not clear:
                    break
            out[i] = clear
    return out


@njit(cache=True, nogil=True)
def _summarise_source(
    p,
    cells,
    nbr,
    succ,
    dist,
    fov,
    count,
    ssin,
    scos,
    moves,
    todo,
    memo,
    queue,
    stamp,
    pos,
    best,
    choice,
    chain,
    index,
    seg,
    spans,
    seen,
):
    n_moves = nbr.shape[1]
    n_goals = dist.shape[0]
    n_seen = -1
    for g in range(n_goals):
        if not todo[g, p] or dist[g, p] <= 0.0:
            continue
        if n_seen < 0:  # the source's view of every cell, once for all its goals
            n_seen = visible_masks(index, fov, cells[p, 0], cells[p, 1], memo, seg, spans, seen)
        # No cell of the region in a later layer than the visible cell nearest the goal (in
        # moves) is visible: the search stops expanding there.
        floor = moves[g, p] + 1
        for q in range(n_seen):
            m = moves[g, seen[q]]
            if 0 <= m < floor:
                floor = m
        # a tag of its own per (source, goal): the stamps never need clearing
        tag = p * n_goals + g
        n = _region(p, g, succ, nbr, queue, stamp, pos, tag, moves, floor)
        # Cells after the last one visible in the queue are invisible, and so is everything
        # downstream of them (later in the queue): their best count is 0 and they add nothing
        # to any sum, so the programme and the paths stop there.
        last = 0
        for i in range(n - 1, 0, -1):
            if memo[queue[i]] != 0:
                last = i
                break
        # The programme, backwards through the queue: for each heading at once (eight lanes),
        # the successor with the most cells visible downstream, the first of equals (the tie
        # rule). Cells after ``last`` add nothing: their masks and counts are 0.
        for i in range(last, -1, -1):
            u = queue[i]
            bits = succ[g, u]
            first = True
            for a in range(n_moves):
                if not (bits >> a) & 1:
                    continue
                v = nbr[u, a]
                pv = pos[v]
                if first:
                    first = False
                    if pv > last:
                        for k in range(8):
                            best[i, k] = 0
                            choice[i, k] = a
                    else:
                        m = memo[v]
                        for k in range(8):
                            best[i, k] = ((m >> k) & 1) + best[pv, k]
                            choice[i, k] = a
                elif pv <= last:  # a later successor beyond ``last`` (count 0) never wins
                    m = memo[v]
                    for k in range(8):
                        c = ((m >> k) & 1) + best[pv, k]
                        if c > best[i, k]:
                            best[i, k] = c
                            choice[i, k] = a
            if first:  # no successor: the goal
                for k in range(8):
                    best[i, k] = 0
                    choice[i, k] = -1
        for k in range(8):
            if best[0, k] == 0:  # nothing visible on the chosen path: the sums stay 0
                count[g, 8 * p + k] = 0
                ssin[g, 8 * p + k] = 0.0
                scos[g, 8 * p + k] = 0.0
                continue
            m = 0
            u = p
            while pos[u] <= last and choice[pos[u], k] >= 0:
                u = nbr[u, choice[pos[u], k]]
                chain[m] = u
                m += 1
            acc_s = 0.0
            acc_c = 0.0
            n_vis = 0
            for i in range(m - 1, -1, -1):
                v = chain[i]
                if (memo[v] >> k) & 1:
                    dx = float(cells[v, 0] - cells[p, 0])
                    dy = float(cells[v, 1] - cells[p, 1])
                    r = math.hypot(dx, dy)
                    acc_s = dy / r + acc_s
                    acc_c = dx / r + acc_c
                    n_vis += 1
                else:
                    acc_s = 0.0 + acc_s
                    acc_c = 0.0 + acc_c
            count[g, 8 * p + k] = n_vis
            ssin[g, 8 * p + k] = acc_s
            scos[g, 8 * p + k] = acc_c
    for q in range(n_seen):  # the memo back to 0 for the next source
        memo[seen[q]] = 0


@njit(cache=True, parallel=True)
def summarise_all(
    index, cells, nbr, succ, dist, moves, sources, fov, count, ssin, scos, todo, chunks
):
    """Fill ``count``/``ssin``/``scos`` ``(G, S)`` for the states of the ``sources`` cells and
    the goals where ``todo[g, cell]``.

    ``index`` ``(H, W)`` is the layout's ``cell_index`` (``-1`` on racks), ``fov`` the grid's
    :func:`view_masks`, ``nbr`` ``(C, M)`` the move table (4 or 8 moves), ``dist`` ``(G, C)``
    float the distance fields of ``shared.core.planning``, ``succ`` their
    :func:`successor_moves` and ``moves`` the first result of :func:`moves_and_boxes`. Each
    source's view of every cell comes from one :func:`visible_masks` cast, shared by its goals.

    Sources are dealt round-robin into ``chunks`` work items processed in parallel, each with
    its own scratch buffers (neighbouring sources have regions of like size, so dealing them
    out keeps the threads' shares even where the costly sources cluster).
    """
    n_cells = cells.shape[0]
    n_src = sources.shape[0]
    h, w = index.shape
    for c in prange(chunks):
        memo = np.zeros(n_cells, np.int16)
        seen = np.empty(n_cells, np.int64)
        queue = np.empty(n_cells, np.int64)
        stamp = np.full(n_cells, -1, np.int64)
        pos = np.empty(n_cells, np.int64)
        best = np.empty((n_cells, 8), np.int32)
        choice = np.empty((n_cells, 8), np.int8)
        chain = np.empty(n_cells, np.int64)
        seg = np.empty((SHADOW_SEGMENTS_PER_TILE * h * w + 8, 6), np.int64)
        spans = np.empty((seg.shape[0] + 1, 2), np.int64)
        for i in range(c, n_src, chunks):  # interleaved: neighbouring sources cost alike
            _summarise_source(
                sources[i],
                cells,
                nbr,
                succ,
                dist,
                fov,
                count,
                ssin,
                scos,
                moves,
                todo,
                memo,
                queue,
                stamp,
                pos,
                best,
                choice,
                chain,
                index,
                seg,
                spans,
                seen,
            )


SWEEP_CHUNK = 2048
"""States per work item of :func:`bellman_sweep` (fixed, so that every per-goal sum is added
in the same order whatever the number of threads or of goals swept together)."""


SWEEP_BLOCK = 128
"""States whose successor values :func:`bellman_sweep` gathers into one contiguous block (so
that every backup is a long loop over ``block states x goals``, which the compiler vectorises;
a block's gathered rows stay in the core's cache)."""


@njit(cache=True, parallel=True)
def bellman_sweep(
    r, v, held, next_state, slip_idx, slip_p, action_cost, gamma, v_out, partial, per_goal
):
    """One synchronous Bellman backup for all hypotheses, values held state-major.

    Each ``(state, goal)`` value is computed with the operations, in the order, of
    ``shared.core.mdp.bellman_sweep`` (``w = r + gamma v`` of the successor, ``q = -c_a``,
    then ``q += p * w`` for each non-zero slip weight in column order, the first maximum), so
    the values are the same bit for bit. The successors' ``w`` of a block of
    :data:`SWEEP_BLOCK` states are gathered once per realised-action column into a contiguous
    ``(columns, block x goals)`` buffer; each action's backup is then a run of whole-buffer
    multiply-adds over it, one pass over the successor table serving every goal.

    Args:
        r, v: ``(S, G)`` entry rewards and current values.
        held: ``(S, G)`` bool, states whose value is fixed (terminal or unreachable).
        next_state: ``(S, A)`` realised-action successors.
        slip_idx, slip_p: ``(A, 3)`` the non-zero columns of each slip row and their weights
            (padded with weight 0).
        action_cost: ``(A,)`` extra cost of each intended action.
        v_out: ``(S, G)`` receives the new values.
        partial: ``(ceil(S / SWEEP_CHUNK), G)`` scratch.
        per_goal: ``(G,)`` receives each hypothesis' ``sum |v_out - v|``, added chunk by chunk
            of :data:`SWEEP_CHUNK` states in state order.
    """
    n_states, n_goals = r.shape
    n_act = slip_idx.shape[0]
    n_cols = next_state.shape[1]
    n_chunks = partial.shape[0]
    width = SWEEP_BLOCK * n_goals
    for c in prange(n_chunks):
        acc = np.zeros(n_goals)
        gathered = np.empty((n_cols, width))
        q = np.empty(width)
        top = np.empty(width)
        lo, hi = c * SWEEP_CHUNK, min(n_states, (c + 1) * SWEEP_CHUNK)
        for s0 in range(lo, hi, SWEEP_BLOCK):
            n = min(SWEEP_BLOCK, hi - s0)
            m = n * n_goals
            for k in range(n_cols):
                for i in range(n):
                    ns = next_state[s0 + i, k]
                    for g in range(n_goals):
                        gathered[k, i * n_goals + g] = r[ns, g] + gamma * v[ns, g]
            for i in range(m):
                top[i] = -np.inf
            for a in range(n_act):
                ca = -action_cost[a]
                fresh = True
                for j in range(3):
                    p = slip_p[a, j]
                    if p != 0.0:
                        col = slip_idx[a, j]
                        if fresh:  # q = -c_a, then q += p * w: the same two operations
                            for i in range(m):
                                q[i] = ca + p * gathered[col, i]
                            fresh = False
                        else:
                            for i in range(m):
                                q[i] += p * gathered[col, i]
                if fresh:
                    for i in range(m):
                        q[i] = ca
                for i in range(m):
                    top[i] = max(top[i], q[i])  # the first of equal gains, as the core's
            for i in range(n):
                s = s0 + i
                for g in range(n_goals):
                    t = top[i * n_goals + g]
                    if held[s, g]:
                        v_out[s, g] = v[s, g]
                    else:
                        v_out[s, g] = t
                        acc[g] += abs(t - v[s, g])
        for g in range(n_goals):
            partial[c, g] = acc[g]
    for g in range(n_goals):
        total = 0.0
        for c in range(n_chunks):
            total += partial[c, g]
        per_goal[g] = total


@njit(cache=True)
def residual_sum(per_goal):
    """``per_goal.sum()`` as :func:`bellman_sweep` adds it (the stop rule's figure)."""
    return per_goal.sum()


@njit(cache=True)
def decisions_kept(q, q32, stay, tie_rel, obs_tol):
    """``shared.policy_store.decisions_kept`` in one pass over the states (same expressions,
    so the same answer): ``q``, ``q32`` ``(S, A)`` float64, ``stay`` the index of ``stay``."""
    n_states, n_act = q.shape
    for s in range(n_states):
        best64 = q[s, 0]
        worst64 = q[s, 0]
        hi32 = q32[s, 0]
        lo32 = q32[s, 0]
        arg_hi32 = 0
        arg_lo32 = 0
        big64 = abs(q[s, 0])
        big32 = abs(q32[s, 0])
        for a in range(1, n_act):
            best64 = max(best64, q[s, a])
            worst64 = min(worst64, q[s, a])
            if q32[s, a] > hi32:
                hi32 = q32[s, a]
                arg_hi32 = a
            if q32[s, a] < lo32:
                lo32 = q32[s, a]
                arg_lo32 = a
            big64 = max(big64, abs(q[s, a]))
            big32 = max(big32, abs(q32[s, a]))
        scale = max(1.0, big64)
        scale32 = max(1.0, big32)
        tie = tie_rel * scale
        if q[s, arg_hi32] < best64 - tie or q[s, arg_lo32] > worst64 + tie:
            return False
        spread = best64 - worst64 if best64 - worst64 > 0 else 1.0
        spread32 = hi32 - lo32 if hi32 - lo32 > 0 else 1.0
        for a in range(n_act):
            gap64 = q[s, a] - q[s, stay]
            gap32 = q32[s, a] - q32[s, stay]
            if (gap64 >= -1e-9 * scale) != (gap32 >= -1e-9 * scale32) and abs(gap64) > tie:
                return False
            obs64 = (q[s, a] - worst64) / spread
            obs32 = (q32[s, a] - lo32) / spread32
            if not abs(obs64 - obs32) <= obs_tol:
                return False
    return True
