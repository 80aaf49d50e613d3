"""Simulated walkers follow the layout model's moves."""

import math
from itertools import pairwise

from services.simulator.walk import path_cells, spawn_walkers
from tests.helpers import layout_from_rows

OPEN = layout_from_rows(["....", "....", "....", "...."], {"g": (3, 3)})


def test_paths_use_the_models_moves() -> None:
    assert path_cells(OPEN, (0, 0), (3, 3), connectivity=8) == [(1, 1), (2, 2), (3, 3)]
    four = path_cells(OPEN, (0, 0), (3, 3), 4)
    assert len(four) == 6 and four[-1] == (3, 3)
    assert all(abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1 for a, b in pairwise(four))


def test_an_eight_connected_walker_walks_the_diagonal() -> None:
    (walker,) = spawn_walkers(OPEN, 1, seed=3, connectivity=8)
    walker.x_m, walker.y_m = 0.5, 0.5
    seen = [walker.advance(OPEN, 0.25, 1.0, 0.0) for _ in range(12)]
    # every noiseless position lies on the line x = y until the goal (3.5, 3.5)
    assert all(math.isclose(x, y, abs_tol=1e-9) for x, y, _ in seen[:10])
    assert math.isclose(seen[0][2], math.pi / 4)
