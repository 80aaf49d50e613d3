import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.core import reference as ref
from shared.core.layout import Layout
from shared.core.params import ModelParams
from shared.core.planning import (
    average_orientation,
    distance_fields,
    summarise_paths,
    vision_path,
)
from tests.helpers import layout_from_rows, small_layouts


def test_distance_fields_bfs_and_unreachable() -> None:
    lay = layout_from_rows(["..#.", "..#.", "...."], {"a": (0, 2), "b": (3, 2)})
    dist = distance_fields(lay, 4)
    idx = lay.cell_index
    assert dist[0, idx[2, 0]] == 0
    assert dist[1, idx[2, 0]] == 7  # around the rack column
    island = layout_from_rows([".#."], {"a": (0, 0)})
    assert distance_fields(island, 4)[0, island.cell_index[0, 2]] == -1


@settings(max_examples=40, deadline=None)
@given(small_layouts(max_w=6, max_h=5, max_goals=2))
def test_distances_match_reference(lay: Layout) -> None:
    dist = distance_fields(lay, 4)
    for g, goal in enumerate(lay.goals):
        expect = ref.distances(lay, goal.cell)
        for c, (x, y) in enumerate(lay.cells.tolist()):
            assert dist[g, c] == expect.get((x, y), -1)


@settings(max_examples=25, deadline=None)
@given(
    small_layouts(max_w=5, max_h=5, max_goals=2),
    st.sampled_from([90.0, 120.0]),
    st.sampled_from([4, 8]),
)
def test_vision_paths_match_exhaustive_reference(lay: Layout, fov: float, conn: int) -> None:
    params = ModelParams(fov_deg=fov, connectivity=conn)
    for s in range(lay.n_states):
        state = lay.state_tuple(s)
        for g, goal in enumerate(lay.goals):
            assert vision_path(lay, params, g, s) == ref.vision_path(lay, params, state, goal.cell)


@settings(max_examples=25, deadline=None)
@given(small_layouts(max_w=5, max_h=5, max_goals=2))
def test_paper_astar_agrees_on_length_and_visible_count(lay: Layout) -> None:
    params = ModelParams()
    dist = distance_fields(lay, 4)
    for s in range(lay.n_states):
        state = lay.state_tuple(s)
        seen = ref.visible(lay, params, state)
        for g, goal in enumerate(lay.goals):
            ours = vision_path(lay, params, g, s)
            paper = ref.paper_astar(lay, params, state, goal.cell)
            assert len(ours) == len(paper) == max(0, int(dist[g, s // 8]))
            # ours is the exhaustive optimum (test above); the paper's heuristic, reduced on
            # visible tiles, is inconsistent, so its A* can settle for fewer (see below)
            assert sum(c in seen for c in ours) >= sum(c in seen for c in paper)


def test_the_papers_astar_can_miss_the_most_visible_shortest_path() -> None:
    lay = layout_from_rows(["##..", ".#..", ".##.", "#..."], {"g": (1, 0)})
    params = ModelParams()
    state = (2, 3, 0)  # facing east at the top
    s = lay.state_of(*state)
    seen = ref.visible(lay, params, state)
    ours = vision_path(lay, params, 0, s)
    paper = ref.paper_astar(lay, params, state, (1, 0))
    assert ours == ref.vision_path(lay, params, state, (1, 0))  # the exhaustive optimum
    assert len(ours) == len(paper) == 6
    assert sum(c in seen for c in ours) == 2 and sum(c in seen for c in paper) == 1


@settings(max_examples=25, deadline=None)
@given(small_layouts(max_w=6, max_h=5, max_goals=2), st.sampled_from([4, 8]))
def test_average_orientation_matches_reference(lay: Layout, conn: int) -> None:
    params = ModelParams(connectivity=conn)
    states = np.arange(lay.n_states)
    for g, goal in enumerate(lay.goals):
        theta = average_orientation(summarise_paths(lay, params, g, states), states)
        for s in states:
            expect = ref.average_orientation(lay, params, lay.state_tuple(int(s)), goal.cell)
            d = math.remainder(float(theta[s]) - expect, 2 * math.pi)
            assert abs(d) < 1e-9


def test_path_prefers_the_visible_route() -> None:
    # Two shortest routes around a rack; facing north the worker sees the western one.
    lay = layout_from_rows(["...", ".#.", "..."], {"g": (2, 2)})
    north = vision_path(lay, ModelParams(), 0, lay.state_of(0, 0, 2))
    east = vision_path(lay, ModelParams(), 0, lay.state_of(0, 0, 0))
    assert north == [(0, 1), (0, 2), (1, 2), (2, 2)]
    assert east == [(1, 0), (2, 0), (2, 1), (2, 2)]


def test_no_visible_path_points_behind() -> None:
    lay = layout_from_rows(["....."], {"g": (4, 0)})
    states = np.array([lay.state_of(0, 0, 4)])  # facing west, goal to the east
    theta = average_orientation(summarise_paths(lay, ModelParams(), 0, states), states)
    assert math.isclose(float(theta[0]), 0.0, abs_tol=1e-12)
    on_goal = np.array([lay.state_of(4, 0, 0)])
    summary = summarise_paths(lay, ModelParams(), 0, on_goal)
    assert summary.count[0] == 0
