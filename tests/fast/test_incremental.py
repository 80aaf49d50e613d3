"""Incremental rebuilds equal cold builds on every kind of change."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.core.layout import Goal, Layout
from shared.core.params import ModelParams
from shared.fast.build import build_policy_fast
from shared.fast.incremental import plan_reuse, rebuild
from tests.helpers import layout_from_rows, small_layouts

CONNECTIVITY = st.sampled_from([ModelParams(), ModelParams(connectivity=8)])


def assert_same(a, b) -> None:  # type: ignore[no-untyped-def]
    assert a.goal_ids == b.goal_ids and a.iterations == b.iterations
    for name in ("q", "v", "theta_goal", "reachable", "region_box"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def toggled(lay: Layout, cells: list[tuple[int, int]]) -> Layout | None:
    free = lay.free.copy()
    goals = {g.cell for g in lay.goals}
    for x, y in cells:
        if (x, y) in goals:
            return None
        free[y, x] = not free[y, x]
    if not free.any():
        return None
    return Layout(lay.name, free, lay.goals)


@settings(max_examples=40, deadline=None)
@given(small_layouts(max_w=7, max_h=6, max_goals=3), CONNECTIVITY, st.data())
def test_tiles_blocked_or_freed(lay: Layout, params: ModelParams, data: st.DataObject) -> None:
    n = data.draw(st.integers(1, 3))
    cells = data.draw(
        st.lists(
            st.tuples(st.integers(0, lay.width - 1), st.integers(0, lay.height - 1)),
            min_size=n,
            max_size=n,
            unique=True,
        )
    )
    new = toggled(lay, cells)
    if new is None:
        return
    assert_same(
        rebuild(lay, build_policy_fast(lay, params), new, params), build_policy_fast(new, params)
    )


@settings(max_examples=25, deadline=None)
@given(small_layouts(max_w=7, max_h=6, max_goals=3), CONNECTIVITY, st.data())
def test_goals_added_removed_or_moved(
    lay: Layout, params: ModelParams, data: st.DataObject
) -> None:
    cells = [tuple(c) for c in lay.cells.tolist()]
    free_spots = [c for c in cells if c not in {g.cell for g in lay.goals}]
    goals = list(lay.goals)
    kind = data.draw(st.sampled_from(["add", "remove", "move"]))
    if kind == "add" and free_spots:
        goals.append(Goal("new", data.draw(st.sampled_from(free_spots))))
    elif kind == "remove" and len(goals) > 1:
        goals.pop(data.draw(st.integers(0, len(goals) - 1)))
    elif kind == "move" and free_spots:
        i = data.draw(st.integers(0, len(goals) - 1))
        goals[i] = Goal(goals[i].id, data.draw(st.sampled_from(free_spots)))
    new = Layout(lay.name, lay.free, tuple(goals))
    assert_same(
        rebuild(lay, build_policy_fast(lay, params), new, params), build_policy_fast(new, params)
    )


@pytest.mark.parametrize("params", [ModelParams(), ModelParams(connectivity=8)], ids=["c4", "c8"])
def test_moved_rack_block_reuses_most_orientations(params: ModelParams) -> None:
    rows = [
        "..................",
        ".####..####..####.",
        ".####..####..####.",
        "..................",
        ".####..####..####.",
        ".####..####..####.",
        "..................",
    ]
    lay = layout_from_rows(rows, {"a": (0, 0), "b": (17, 6), "c": (8, 3)})
    moved = [r for r in rows]
    moved[1] = ".####...####.####."
    moved[2] = ".####...####.####."
    new = layout_from_rows(moved, {"a": (0, 0), "b": (17, 6), "c": (8, 3)})
    old_tables = build_policy_fast(lay, params)
    todo, _ = plan_reuse(lay, old_tables, new, params.connectivity)
    assert 0 < todo.mean() < 0.8
    assert_same(rebuild(lay, old_tables, new, params), build_policy_fast(new, params))


def test_a_change_beside_a_region_and_off_its_sight_lines_keeps_it() -> None:
    """The change lies in the pair's recorded box grown by one (the box test alone would
    recompute it), but not on its region nor on a sight line to the region: reused, and the
    tables still equal a cold build's."""
    rows = ["..........", "..........", "..........", "..........", ".........."]
    goals = {"g": (9, 4), "h": (0, 0)}
    lay = layout_from_rows(rows, goals)
    blocked = [r for r in rows]
    blocked[1] = ".....#...."  # tile (5, 3): the first row is y = 4
    new = layout_from_rows(blocked, goals)
    assert not new.free[3, 5]
    params = ModelParams()
    old_tables = build_policy_fast(lay, params)
    source = int(lay.cell_index[4, 0])
    x_lo, x_hi, y_lo, y_hi = old_tables.region_box[0, source]
    assert (x_lo, x_hi, y_lo, y_hi) == (0, 9, 4, 4)  # the row y = 4: (5, 3) is in the grown box
    todo, _ = plan_reuse(lay, old_tables, new, params.connectivity)
    assert not todo[0, int(new.cell_index[4, 0])]
    assert todo[1].any()  # towards (0, 0) the blocked tile is on shortest paths
    assert_same(rebuild(lay, old_tables, new, params), build_policy_fast(new, params))


def _touches_reference(s: tuple[int, int], c: tuple[int, int], q: tuple[int, int]) -> bool:
    """Segment between cell centres against the closed tile, by clipping in exact fractions."""
    from fractions import Fraction

    t0, t1 = Fraction(0), Fraction(1)
    for p0, p1, q0 in ((s[0], c[0], q[0]), (s[1], c[1], q[1])):
        d = p1 - p0
        lo, hi = Fraction(2 * q0 - 1, 2), Fraction(2 * q0 + 1, 2)
        if d == 0:
            if not lo <= p0 <= hi:
                return False
            continue
        a, b = (lo - p0) / d, (hi - p0) / d
        t0, t1 = max(t0, min(a, b)), min(t1, max(a, b))
    return t0 <= t1


@settings(max_examples=300, deadline=None)
@given(*(st.tuples(st.integers(-4, 4), st.integers(-4, 4)) for _ in range(3)))
def test_touches_is_exact(s: tuple[int, int], c: tuple[int, int], q: tuple[int, int]) -> None:
    from shared.fast.kernels import _touches

    assert bool(_touches(*s, *c, *q)) == _touches_reference(s, c, q)
