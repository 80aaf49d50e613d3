"""The parametric warehouse generator and its Moving AI-shaped preset."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from shared.core.generator import (
    movingai_like_warehouse,
    pick_candidates,
    rack_grid,
    warehouse_layout,
)
from shared.core.layout import Layout, format_grid


def connected_free_cells(layout: Layout) -> int:
    """Free cells reachable (4-connected) from the first free cell."""
    start = tuple(int(v) for v in layout.cells[0])
    seen = {start}
    todo = deque([start])
    while todo:
        x, y = todo.popleft()
        for nx, ny in ((x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)):
            if layout.is_free(nx, ny) and (nx, ny) not in seen:
                seen.add((nx, ny))
                todo.append((nx, ny))
    return len(seen)


def rack_neighbour(layout: Layout, rack: np.ndarray, cell: tuple[int, int]) -> bool:
    x, y = cell
    return any(
        layout.in_bounds(nx, ny) and bool(rack[ny, nx])
        for nx, ny in ((x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1))
    )


def test_rack_grid_layout_exactly() -> None:
    free, rack = rack_grid(2, 2, 3, 1, 1, (1, 1), wall=1)
    assert format_grid(free) == [
        "###########",
        "#.........#",
        "#.###.###.#",
        "#.........#",
        "#.###.###.#",
        "#.........#",
        "###########",
    ]
    assert int(rack.sum()) == 12
    assert not (free & rack).any()
    lay = warehouse_layout(2, 2, 3, 1, 1, 1, n_goals=2, seed=0, name="small")
    assert np.array_equal(lay.free, free)
    assert (lay.name, lay.cell_size_m, lay.origin_m) == ("small", 1.0, (0.0, 0.0))


def test_movingai_like_preset_matches_the_real_map() -> None:
    # The Moving AI map warehouse-10-20-10-2-1 is 161 x 63 cells with 5,699 free cells
    # (10 x 20 blocks of 10 x 2, 1-cell aisles, 25-cell side areas, a 1-cell wall of 'T').
    lay = movingai_like_warehouse(n_goals=10, seed=0)
    assert (lay.width, lay.height) == (161, 63)
    assert lay.n_cells == 5699
    assert not lay.free[0].any() and not lay.free[-1].any()
    assert not lay.free[:, 0].any() and not lay.free[:, -1].any()
    # the first rack block's south-west corner: column 26, row 2 from the south
    assert not lay.free[2, 26] and lay.free[2, 25] and lay.free[1, 26] and lay.free[2, 36]
    assert len(lay.goals) == 10
    assert [g.id for g in lay.goals] == [f"pick-{i:02d}" for i in range(1, 11)]


def test_goals_are_free_and_next_to_racks() -> None:
    free, rack = rack_grid(10, 20, 10, 2, 1, (25, 1), wall=1)
    lay = movingai_like_warehouse(n_goals=50, seed=3)
    assert np.array_equal(lay.free, free)
    for goal in lay.goals:
        assert lay.is_free(*goal.cell)
        assert rack_neighbour(lay, rack, goal.cell), goal
    assert len({g.cell for g in lay.goals}) == 50


def test_all_free_cells_are_connected() -> None:
    lay = movingai_like_warehouse()
    assert connected_free_cells(lay) == lay.n_cells
    small = warehouse_layout(3, 2, 2, 3, 2, (1, 2), n_goals=4, seed=1, wall=0)
    assert connected_free_cells(small) == small.n_cells


def test_same_seed_same_layout_other_seed_other_goals() -> None:
    a = movingai_like_warehouse(n_goals=10, seed=7)
    b = movingai_like_warehouse(n_goals=10, seed=7)
    c = movingai_like_warehouse(n_goals=10, seed=8)
    assert a.fingerprint() == b.fingerprint()
    assert a.goals == b.goals
    assert a.goals != c.goals


def test_pick_candidates_are_exactly_the_rack_neighbours() -> None:
    free, rack = rack_grid(1, 1, 2, 1, 1, 1, wall=0)
    assert pick_candidates(free, rack) == [(1, 0), (2, 0), (0, 1), (3, 1), (1, 2), (2, 2)]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"blocks_x": 0}, "blocks_x must be at least 1"),
        ({"aisle": 0}, "aisle must be at least 1"),
        ({"border": (0, 1)}, "border must be at least 1"),
        ({"n_goals": 0}, "n_goals must be between 1 and"),
        ({"n_goals": 1000}, "n_goals must be between 1 and 11 "),  # 4 + 4 + 3 cells
    ],
)
def test_bad_parameters(kwargs: dict[str, object], match: str) -> None:
    args: dict[str, object] = {
        "blocks_x": 2,
        "blocks_y": 1,
        "block_w": 2,
        "block_h": 1,
        "aisle": 1,
        "border": 1,
        "n_goals": 1,
        "seed": 0,
    }
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        warehouse_layout(**args)  # type: ignore[arg-type]
