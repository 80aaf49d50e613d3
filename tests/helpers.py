"""Layouts built in code for self-contained tests."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from shared.core.layout import Goal, Layout, parse_grid


def layout_from_rows(rows: list[str], goals: dict[str, tuple[int, int]], **kw: object) -> Layout:
    """A layout from text rows (first row north) and a goal mapping."""
    return Layout(
        name="test", free=parse_grid(rows), goals=tuple(Goal(k, v) for k, v in goals.items()), **kw
    )  # type: ignore[arg-type]


@st.composite
def small_layouts(draw: st.DrawFn, max_w: int = 6, max_h: int = 5, max_goals: int = 3) -> Layout:
    """Random small grids with 1..max_goals goals on free cells (racks anywhere)."""
    w = draw(st.integers(2, max_w))
    h = draw(st.integers(2, max_h))
    bits = draw(st.lists(st.booleans(), min_size=w * h, max_size=w * h))
    free = np.array(bits, dtype=bool).reshape(h, w)
    cells = [(x, y) for y in range(h) for x in range(w) if free[y, x]]
    if len(cells) < 2:
        free[:, :] = True
        cells = [(x, y) for y in range(h) for x in range(w)]
    n = draw(st.integers(1, min(max_goals, len(cells))))
    chosen = draw(st.lists(st.sampled_from(cells), min_size=n, max_size=n, unique=True))
    return Layout(
        name="random", free=free, goals=tuple(Goal(f"g{i}", c) for i, c in enumerate(chosen))
    )
