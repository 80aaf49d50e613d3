"""Warehouse layouts: a grid of free tiles and racks, with candidate goals.

Conventions (see ``docs/model.md``):

* A cell is ``(x, y)``: ``x`` is the column counted from the west, ``y`` the row counted from the
  south. Arrays indexed by cell are stored ``[y, x]``.
* In text grids the first line is the northern-most row; ``.`` is free, ``#`` is blocked.
* Free cells are numbered ``0 .. C-1`` in row-major order from the south-west corner
  (``y`` ascending, then ``x`` ascending). MDP states are ``s = 8 * cell_index + k`` for heading
  index ``k`` in ``0..7``.
"""

from __future__ import annotations

import functools
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Generic, TypeVar

import numpy as np
import numpy.typing as npt

N_HEADINGS = 8

FREE_CHAR = "."
BLOCKED_CHAR = "#"

BoolGrid = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]
T = TypeVar("T")


@dataclass(frozen=True)
class Goal:
    """A candidate goal (pick location).

    Attributes:
        id: Unique name of the goal, used as the key in every output.
        cell: ``(x, y)`` cell of the goal; it must be free.
    """

    id: str
    cell: tuple[int, int]


@dataclass(frozen=True, eq=False)
class Layout:
    """A warehouse floor: free/blocked grid, metric frame and goals.

    Attributes:
        name: Human-readable name.
        free: ``(H, W)`` bool, ``free[y, x]`` is True where a worker can stand.
        goals: The goal hypotheses, in output order.
        cell_size_m: Side of one square cell, metres.
        origin_m: ``(x, y)`` metres of the south-west corner of cell ``(0, 0)``.
        cells: ``(C, 2)`` int, the ``(x, y)`` of every free cell, in cell-index order
            (derived from ``free``).
        cell_index: ``(H, W)`` int, the index of each free cell, ``-1`` on blocked cells
            (derived from ``free``).

    Tables derived from a layout that other modules compute (distances, lines of sight, ...)
    are kept by :class:`PerLayout`, outside the record: a layout made with
    ``dataclasses.replace`` derives everything afresh.
    """

    name: str
    free: BoolGrid
    goals: tuple[Goal, ...]
    cell_size_m: float = 1.0
    origin_m: tuple[float, float] = (0.0, 0.0)
    cells: IntArray = field(init=False, repr=False, compare=False)
    cell_index: IntArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        free = np.array(self.free, dtype=bool, copy=True)
        if free.ndim != 2 or free.shape[0] < 1 or free.shape[1] < 1:
            raise ValueError(f"layout grid must be a non-empty 2-D array, got shape {free.shape}")
        free.setflags(write=False)
        object.__setattr__(self, "free", free)
        if not free.any():
            raise ValueError("layout has no free cells")
        ys, xs = np.nonzero(free)
        cells = np.stack([xs, ys], axis=1).astype(np.int64)
        cells.setflags(write=False)
        object.__setattr__(self, "cells", cells)
        index = np.full(free.shape, -1, dtype=np.int64)
        index[ys, xs] = np.arange(len(cells))
        index.setflags(write=False)
        object.__setattr__(self, "cell_index", index)
        if not np.isfinite(self.cell_size_m) or self.cell_size_m <= 0:
            raise ValueError(f"cell_size_m must be a positive number, got {self.cell_size_m}")
        if len(self.origin_m) != 2 or not all(np.isfinite(v) for v in self.origin_m):
            raise ValueError(f"origin_m must be two finite numbers, got {self.origin_m}")
        if not self.goals:
            raise ValueError("layout needs at least one goal")
        seen: set[str] = set()
        for goal in self.goals:
            if not goal.id:
                raise ValueError("goal id must be a non-empty string")
            if goal.id in seen:
                raise ValueError(f"duplicate goal id {goal.id!r}")
            if goal.id in ("unknown", "irrational"):
                raise ValueError(f"goal id {goal.id!r} is reserved for a hidden state")
            seen.add(goal.id)
            x, y = goal.cell
            if not self.in_bounds(x, y):
                raise ValueError(
                    f"goal {goal.id!r} cell {goal.cell} is off the {self.width}x{self.height} map"
                )
            if not free[y, x]:
                raise ValueError(f"goal {goal.id!r} cell {goal.cell} is blocked")

    # -- shape -----------------------------------------------------------------------------
    @property
    def height(self) -> int:
        """Number of rows ``H``."""
        return int(self.free.shape[0])

    @property
    def width(self) -> int:
        """Number of columns ``W``."""
        return int(self.free.shape[1])

    @property
    def goal_ids(self) -> tuple[str, ...]:
        """Goal ids in hypothesis order."""
        return tuple(g.id for g in self.goals)

    def in_bounds(self, x: int, y: int) -> bool:
        """True when ``(x, y)`` lies on the map."""
        return 0 <= x < self.width and 0 <= y < self.height

    def is_free(self, x: int, y: int) -> bool:
        """True when ``(x, y)`` is on the map and free."""
        return self.in_bounds(x, y) and bool(self.free[y, x])

    # -- indexing --------------------------------------------------------------------------
    @property
    def n_cells(self) -> int:
        """Number of free cells ``C``."""
        return int(self.cells.shape[0])

    @property
    def n_states(self) -> int:
        """Number of MDP states ``S = 8 C``."""
        return self.n_cells * N_HEADINGS

    @property
    def goal_cells(self) -> IntArray:
        """``(G,)`` int, the cell index of each goal."""
        idx = self.cell_index
        return np.array([idx[g.cell[1], g.cell[0]] for g in self.goals], dtype=np.int64)

    def state_of(self, x: int, y: int, k: int) -> int:
        """The state index of ``(x, y, k)``.

        Raises:
            ValueError: if the cell is off the map or blocked, or ``k`` is not in ``0..7``.
        """
        if not 0 <= k < N_HEADINGS:
            raise ValueError(f"heading index {k} is not in 0..7")
        if not self.is_free(x, y):
            raise ValueError(f"cell ({x}, {y}) is not a free cell of the map")
        return int(self.cell_index[y, x]) * N_HEADINGS + k

    def state_tuple(self, s: int) -> tuple[int, int, int]:
        """``(x, y, k)`` of state index ``s``."""
        c, k = divmod(int(s), N_HEADINGS)
        x, y = self.cells[c]
        return int(x), int(y), k

    def fingerprint(self) -> str:
        """A stable text digest of the geometry and goals (for cache keys)."""
        import hashlib

        h = hashlib.sha256()
        h.update(f"{self.width}x{self.height}".encode())
        h.update(np.packbits(self.free, axis=None).tobytes())
        for g in self.goals:
            h.update(f"|{g.id}@{g.cell[0]},{g.cell[1]}".encode())
        return h.hexdigest()


def parse_grid(rows: Sequence[str]) -> BoolGrid:
    """Parse a text grid (first line = northern-most row) into ``free[y, x]``.

    Args:
        rows: Equal-length strings of ``.`` (free) and ``#`` (blocked).

    Returns:
        ``(H, W)`` bool array with ``y = 0`` the southern-most row.

    Raises:
        ValueError: on ragged rows or unknown characters (naming the row and column).
    """
    if not rows:
        raise ValueError("grid has no rows")
    width = len(rows[0])
    free = np.zeros((len(rows), width), dtype=bool)
    for line_no, row in enumerate(rows):
        if len(row) != width:
            raise ValueError(f"grid row {line_no + 1} has {len(row)} columns, expected {width}")
        for col, ch in enumerate(row):
            if ch == FREE_CHAR:
                free[line_no, col] = True
            elif ch != BLOCKED_CHAR:
                raise ValueError(
                    f"grid row {line_no + 1} column {col + 1}: unknown character "
                    f"{ch!r} (use '.' free, '#' blocked)"
                )
    return free[::-1].copy()


def format_grid(free: BoolGrid) -> list[str]:
    """Inverse of :func:`parse_grid`: rows of ``.``/``#``, northern-most first."""
    return ["".join(FREE_CHAR if v else BLOCKED_CHAR for v in row) for row in free[::-1]]


class PerLayout(Generic[T]):
    """A table derived from a layout, computed on first use and kept while the layout lives.

    Used as a decorator on ``f(layout) -> table``. Tables are keyed by the layout object (a
    :class:`Layout` compares by identity), so nothing is written into the frozen record and a
    layout made with ``dataclasses.replace`` gets tables of its own. Callers must not modify a
    returned table (the arrays are read-only).
    """

    def __init__(self, compute: Callable[[Layout], T]) -> None:
        self._compute = compute
        self._memo: weakref.WeakKeyDictionary[Layout, T] = weakref.WeakKeyDictionary()
        functools.update_wrapper(self, compute)

    def __call__(self, layout: Layout) -> T:
        try:
            return self._memo[layout]
        except KeyError:
            value = self._memo[layout] = self._compute(layout)
            return value


@PerLayout
def neighbour_table(layout: Layout) -> IntArray:
    """``(C, 4)`` int: the free neighbour of each cell for ``up, down, left, right``, or -1."""
    cells = layout.cells
    idx = layout.cell_index
    table = np.full((layout.n_cells, 4), -1, dtype=np.int64)
    for a, (dx, dy) in enumerate(((0, 1), (0, -1), (-1, 0), (1, 0))):
        nx = cells[:, 0] + dx
        ny = cells[:, 1] + dy
        ok = (nx >= 0) & (nx < layout.width) & (ny >= 0) & (ny < layout.height)
        table[ok, a] = idx[ny[ok], nx[ok]]
    table.setflags(write=False)
    return table


@PerLayout
def diagonal_neighbour_table(layout: Layout) -> IntArray:
    """``(C, 4)`` int: the free diagonal neighbour of each cell for ``up_right, up_left,
    down_right, down_left``, or -1.

    A diagonal neighbour counts only when both cells it passes between are free too (no corner
    cutting), as in the Moving AI benchmarks' octile grids.
    """
    nbr = neighbour_table(layout)
    up, down, left, right = nbr[:, 0], nbr[:, 1], nbr[:, 2], nbr[:, 3]
    table = np.full((layout.n_cells, 4), -1, dtype=np.int64)
    for a, (vert, horiz, h_idx) in enumerate(
        ((up, right, 3), (up, left, 2), (down, right, 3), (down, left, 2))
    ):
        ok = (vert >= 0) & (horiz >= 0)
        # the diagonal cell is the horizontal neighbour of the vertical neighbour
        target = np.full(layout.n_cells, -1, dtype=np.int64)
        target[ok] = nbr[vert[ok], h_idx]
        table[:, a] = target
    table.setflags(write=False)
    return table
