import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.core import reference as ref
from shared.core.layout import Layout
from shared.core.params import ModelParams
from shared.core.visibility import (
    angle_diff,
    line_of_sight,
    los_matrix,
    ray_cells,
    visible_cells,
    vision_field,
)
from tests.helpers import layout_from_rows, small_layouts


def test_ray_cells_straight_and_diagonal() -> None:
    assert ray_cells(3, 0) == (((1, 0), (2, 0)), ())
    assert ray_cells(0, -2) == (((0, -1),), ())
    inner, pinches = ray_cells(2, 2)
    assert inner == ((1, 1),)
    assert len(pinches) == 2


@given(st.integers(-8, 8), st.integers(-8, 8))
def test_ray_cells_are_inside_the_bounding_box_and_symmetric(dx: int, dy: int) -> None:
    inner, pinches = ray_cells(dx, dy)
    for ox, oy in inner + tuple(c for pair in pinches for c in pair):
        assert min(0, dx) <= ox <= max(0, dx)
        assert min(0, dy) <= oy <= max(0, dy)
    back_inner, _ = ray_cells(-dx, -dy)
    assert sorted((dx + ox, dy + oy) for ox, oy in back_inner) == sorted(inner)


def test_rack_occludes_and_corner_pinch_blocks() -> None:
    # x: 0 1 2 ; the worker at (0,0) looks at (2,0) through the rack at (1,0)
    lay = layout_from_rows(["...", ".#.", "..."], {"a": (0, 0)})
    assert not line_of_sight(lay.free, 0, 1, 2, 1)
    assert line_of_sight(lay.free, 0, 0, 2, 2) is False  # through the rack's centre
    pinch = layout_from_rows([".#", "#."], {"a": (0, 1)})
    assert not line_of_sight(pinch.free, 0, 1, 1, 0)  # two racks touching at a corner
    graze = layout_from_rows([".#", ".."], {"a": (0, 0)})
    assert line_of_sight(graze.free, 0, 1, 1, 0)  # grazing one rack's corner


@settings(max_examples=60, deadline=None)
@given(small_layouts(max_w=6, max_h=6))
def test_los_matrix_matches_brute_force_geometry(lay: Layout) -> None:
    los = los_matrix(lay)
    assert (los == los.T).all()
    cells = [tuple(c) for c in lay.cells.tolist()]
    for i, p in enumerate(cells):
        for j, q in enumerate(cells):
            assert los[i, j] == ref.line_of_sight(lay, p, q), (p, q)


@settings(max_examples=30, deadline=None)
@given(
    small_layouts(max_w=6, max_h=5),
    st.sampled_from([60.0, 90.0, 120.0, 360.0]),
    st.sampled_from([None, 1.5, 3.0]),
)
def test_vision_fields_match_reference(lay: Layout, fov: float, rng: float | None) -> None:
    params = ModelParams(fov_deg=fov, vision_range_m=rng)
    states = np.arange(lay.n_states)
    vis = visible_cells(lay, params, states)
    for s in states:
        got = {tuple(c) for c in lay.cells[vis[s]].tolist()}
        assert got == ref.visible(lay, params, lay.state_tuple(int(s)))


def test_field_of_view_is_centred_on_heading() -> None:
    lay = layout_from_rows(["....."] * 5, {"a": (0, 0)})
    east = vision_field(lay, ModelParams(), 2, 2, 0)
    assert east[2, 4] and east[2, 3] and not east[2, 1] and not east[2, 2]
    assert east[3, 4]  # 26.6 degrees off the heading, inside 60
    assert not east[4, 2]  # straight north, outside
    north = vision_field(lay, ModelParams(), 2, 2, 2)
    assert north[4, 2] and not north[2, 4]


def test_range_limit_is_in_metres() -> None:
    lay = layout_from_rows(["......"], {"a": (0, 0)}, cell_size_m=0.5)
    field = vision_field(lay, ModelParams(vision_range_m=1.0), 0, 0, 0)
    assert field[0, 1] and field[0, 2] and not field[0, 3]


def test_angle_diff_is_periodic() -> None:
    assert math.isclose(float(angle_diff(0.1, 2 * math.pi - 0.1)), 0.2)
    assert math.isclose(float(angle_diff(math.pi, -math.pi)), 0.0, abs_tol=1e-12)
    assert math.isclose(float(angle_diff(0.0, math.pi)), math.pi)
