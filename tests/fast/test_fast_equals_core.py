"""The compiled fast path computes exactly what the pure core defines."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.core.layout import Goal, Layout
from shared.core.params import ModelParams
from shared.core.planning import summarise_paths
from shared.core.policy import build_policy
from shared.core.visibility import line_of_sight
from shared.fast.build import build_policy_fast, path_summaries
from shared.fast.kernels import blocked_prefixes
from shared.fast.kernels import line_of_sight as fast_los
from tests.helpers import small_layouts


@settings(max_examples=40, deadline=None)
@given(
    small_layouts(max_w=7, max_h=6, max_goals=3),
    st.sampled_from([60.0, 90.0, 120.0, 360.0]),
    st.sampled_from([None, 2.0, 3.5]),
    st.sampled_from([4, 8]),
)
def test_path_summaries_equal_core_bit_for_bit(
    lay: Layout, fov: float, rng: float | None, conn: int
) -> None:
    _assert_summaries_equal_core(
        lay, ModelParams(fov_deg=fov, vision_range_m=rng, connectivity=conn)
    )


def _assert_summaries_equal_core(lay: Layout, params: ModelParams) -> None:
    count, ssin, scos, _ = path_summaries(lay, params)
    states = np.arange(lay.n_states)
    for g in range(len(lay.goals)):
        core = summarise_paths(lay, params, g, states)
        assert np.array_equal(count[g], core.count)
        assert np.array_equal(ssin[g], core.sum_sin)
        assert np.array_equal(scos[g], core.sum_cos)


@settings(max_examples=30, deadline=None)
@given(small_layouts(max_w=7, max_h=7, max_goals=1))
def test_line_of_sight_equals_core(lay: Layout) -> None:
    cells = lay.cells.tolist()
    rows, cols = blocked_prefixes(lay.free)
    for x0, y0 in cells:
        for x1, y1 in cells:
            assert fast_los(rows, cols, x0, y0, x1, y1) == line_of_sight(lay.free, x0, y0, x1, y1)


@pytest.mark.parametrize("seed", range(6))
def test_line_of_sight_equals_core_on_long_sight_lines(seed: int) -> None:
    """Wide grids with few racks: long runs per row, many lattice corners (pinches) crossed."""
    rng = np.random.default_rng(seed)
    free = rng.random((17, 41)) > (0.04 + 0.05 * seed)
    rows, cols = blocked_prefixes(free)
    ys, xs = np.nonzero(free)
    pick = rng.choice(xs.size, size=(4000, 2))
    for a, b in pick.tolist():
        x0, y0, x1, y1 = int(xs[a]), int(ys[a]), int(xs[b]), int(ys[b])
        assert fast_los(rows, cols, x0, y0, x1, y1) == line_of_sight(free, x0, y0, x1, y1)


@settings(max_examples=15, deadline=None)
@given(small_layouts(max_w=6, max_h=5, max_goals=3), st.sampled_from([4, 8]))
def test_fast_build_equals_core_build(lay: Layout, conn: int) -> None:
    params = ModelParams(connectivity=conn)
    core, fast = build_policy(lay, params), build_policy_fast(lay, params)
    assert fast.iterations == core.iterations
    assert np.array_equal(fast.theta_goal, core.theta_goal)
    assert np.allclose(fast.v, core.v, rtol=0, atol=1e-9)
    assert np.allclose(fast.q, core.q, rtol=0, atol=1e-9)
    assert np.array_equal(fast.reachable, core.reachable)


def test_fast_build_on_the_paper_map_keeps_every_decision() -> None:
    from pathlib import Path

    from shared.layout_file import load_layout

    loaded = load_layout(Path(__file__).resolve().parents[2] / "examples/paper/layout.json")
    core = build_policy(loaded.layout, loaded.model)
    fast = build_policy_fast(loaded.layout, loaded.model)
    assert np.array_equal(fast.theta_goal, core.theta_goal)
    assert fast.q == pytest.approx(core.q, abs=1e-9)


@settings(max_examples=8, deadline=None)
@given(small_layouts(max_w=4, max_h=4, max_goals=2), st.sampled_from([4, 8]))
def test_fast_build_equals_reference(lay: Layout, conn: int) -> None:
    from shared.core import reference as ref

    params = ModelParams(gamma=0.95, eta=1e-9, connectivity=conn)
    fast = build_policy_fast(lay, params)
    v, q, _ = ref.solve(lay, params)
    for g, gid in enumerate(lay.goal_ids):
        for s in range(lay.n_states):
            st_ = lay.state_tuple(s)
            assert fast.v[g, s] == pytest.approx(v[(gid, st_)], abs=1e-6)
            for a, name in enumerate(ref.actions(conn)):
                assert fast.q[g, s, a] == pytest.approx(q[(gid, st_, name)], abs=1e-6)


def test_progress_is_reported_in_batches() -> None:
    from tests.helpers import layout_from_rows

    lay = layout_from_rows(["......", ".##.#.", "......"], {"a": (0, 0), "b": (5, 2)})
    seen: list[tuple[str, float]] = []
    build_policy_fast(lay, ModelParams(), progress=lambda phase, f: seen.append((phase, f)))
    paths = [f for phase, f in seen if phase == "vision-biased paths"]
    assert paths and paths[-1] == 1.0 and paths == sorted(paths)
    assert any(phase == "value iteration" for phase, _ in seen)


@pytest.mark.parametrize(
    ("fov", "reach", "conn", "holes"),
    [(120.0, None, 4, 0.0), (360.0, None, 8, 0.0), (90.0, 6.0, 4, 0.15), (120.0, None, 8, 0.1)],
)
def test_path_summaries_equal_core_on_a_block_warehouse(
    fov: float, reach: float | None, conn: int, holes: float
) -> None:
    """Long aisles (long sight lines, large shortest-path regions, paths that leave sight and
    come back into it past gaps cut in the racks), against the pure core bit for bit."""
    from dataclasses import replace

    from shared.core.generator import warehouse_layout

    lay = warehouse_layout(4, 2, 5, 3, 1, 2, n_goals=4, seed=3)
    free = lay.free.copy()
    rng = np.random.default_rng(7)
    free |= rng.random(free.shape) < holes  # gaps in the racks (goals' cells stay free)
    lay = replace(lay, free=free)
    _assert_summaries_equal_core(
        lay, ModelParams(fov_deg=fov, vision_range_m=reach, connectivity=conn)
    )


def _assert_cast_equals_core(free: np.ndarray, fov_deg: float, reach: float | None) -> None:
    """Every source's shadow cast gives every cell's field-of-view mask exactly when the core's
    sight line is clear (and 0 otherwise)."""
    from shared.core.visibility import ANGLE_TOL, angle_diff, heading_angle
    from shared.fast.kernels import SHADOW_SEGMENTS_PER_TILE, view_masks, visible_masks

    h, w = free.shape
    ys, xs = np.nonzero(free)
    lay = Layout(name="cast", free=free, goals=(Goal("g", (int(xs[0]), int(ys[0]))),))
    reach2 = np.inf if reach is None else reach * reach
    fov = view_masks(h, w, np.radians(fov_deg) / 2.0, reach2)
    seg = np.zeros((SHADOW_SEGMENTS_PER_TILE * h * w + 8, 6), np.int64)
    spans = np.zeros((seg.shape[0] + 1, 2), np.int64)
    cells = lay.cells.tolist()
    for p, (x0, y0) in enumerate(cells):
        memo = np.zeros(len(cells), np.int16)
        visible_masks(
            np.asarray(lay.cell_index, np.int64),
            fov,
            x0,
            y0,
            memo,
            seg,
            spans,
            np.zeros(len(cells), np.int64),
        )
        for v, (x1, y1) in enumerate(cells):
            want = 0
            if v != p and line_of_sight(free, x0, y0, x1, y1):
                bearing = np.arctan2(y1 - y0, x1 - x0)
                for k in range(8):
                    ok = (
                        angle_diff(bearing, heading_angle(k)) <= np.radians(fov_deg) / 2 + ANGLE_TOL
                    )
                    near = (x1 - x0) ** 2 + (y1 - y0) ** 2 <= reach2 + ANGLE_TOL
                    want |= int(ok and near) << k
            assert memo[v] == want, ((x0, y0), (x1, y1), memo[v], want)


@settings(max_examples=60, deadline=None)
@given(
    small_layouts(max_w=9, max_h=8, max_goals=1),
    st.sampled_from([60.0, 120.0, 360.0]),
    st.sampled_from([None, 2.5]),
)
def test_the_shadow_cast_equals_core_sight_lines(
    lay: Layout, fov: float, reach: float | None
) -> None:
    _assert_cast_equals_core(np.asarray(lay.free), fov, reach)


@pytest.mark.parametrize("seed", range(4))
def test_the_shadow_cast_equals_core_on_long_sight_lines(seed: int) -> None:
    """Wide grids with few racks: many separate shadows, many corners between two racks."""
    rng = np.random.default_rng(seed)
    free = rng.random((13, 29)) > (0.03 + 0.06 * seed)
    _assert_cast_equals_core(free, 360.0, None)
