"""Goal shards built apart and merged equal the one-process build bit for bit."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.core.layout import Layout
from shared.core.params import ModelParams
from shared.core.policy import PolicyTables
from shared.fast.build import build_policy_fast
from shared.fast.shards import build_policy_sharded, build_shard, merge_shards, shard_ranges
from tests.helpers import layout_from_rows, small_layouts

ROWS = ["..........", ".##..##.#.", "..........", ".#..##..#.", ".........."]
GOALS = {"a": (0, 0), "b": (9, 4), "c": (4, 2), "d": (7, 0), "e": (2, 4)}


def assert_identical(merged: PolicyTables, one: PolicyTables) -> None:
    assert merged.goal_ids == one.goal_ids
    assert merged.iterations == one.iterations
    for name in ("q", "v", "theta_goal", "reachable", "region_box"):
        a, b = getattr(merged, name), getattr(one, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name


@settings(max_examples=20, deadline=None)
@given(
    small_layouts(max_w=7, max_h=6, max_goals=4),
    st.integers(1, 4),
    st.sampled_from([4, 8]),
    st.booleans(),
)
def test_merged_shards_equal_the_one_process_build(
    lay: Layout, n_shards: int, conn: int, reverse: bool
) -> None:
    params = ModelParams(connectivity=conn)
    shards = [build_shard(lay, params, a, b) for a, b in shard_ranges(len(lay.goals), n_shards)]
    merged = merge_shards(lay, params, shards[::-1] if reverse else shards)
    assert_identical(merged, build_policy_fast(lay, params))


def test_shards_stop_apart_and_the_merger_finishes_them() -> None:
    lay = layout_from_rows(ROWS, GOALS)
    params = ModelParams()
    shards = [build_shard(lay, params, a, b) for a, b in shard_ranges(5, 5)]
    one = build_policy_fast(lay, params)
    assert len({s.iterations for s in shards}) > 1  # the merger has sweeps to add
    assert max(s.iterations for s in shards) <= one.iterations
    assert_identical(merge_shards(lay, params, shards), one)


def test_shards_in_separate_processes() -> None:
    lay = layout_from_rows(ROWS, GOALS)
    params = ModelParams()
    assert_identical(
        build_policy_sharded(lay, params, 2, threads=1), build_policy_fast(lay, params)
    )


def test_ranges_and_bad_merges() -> None:
    assert shard_ranges(10, 3) == [(0, 3), (3, 6), (6, 10)]
    assert shard_ranges(2, 8) == [(0, 1), (1, 2)]
    with pytest.raises(ValueError, match="at least 1"):
        shard_ranges(3, 0)
    lay = layout_from_rows(ROWS, GOALS)
    params = ModelParams()
    shards = [build_shard(lay, params, a, b) for a, b in shard_ranges(5, 2)]
    with pytest.raises(ValueError, match=r"do not cover goals \[0, 5\) once"):
        merge_shards(lay, params, shards[:1])
    with pytest.raises(ValueError, match="do not cover"):
        merge_shards(lay, params, [shards[0], shards[0], shards[1]])
    with pytest.raises(ValueError, match="outside the 5 goals"):
        build_shard(lay, params, 3, 6)


def test_merging_leaves_the_shards_as_they_were() -> None:
    """One-goal shards: a run must not sweep in its caller's arrays (the transpose of a
    ``(1, S)`` array is contiguous already, so it is no copy unless one is made)."""
    lay = layout_from_rows(ROWS, GOALS)
    params = ModelParams()
    shards = [build_shard(lay, params, g, g + 1) for g in range(len(GOALS))]
    kept = [s.v.copy() for s in shards]
    first = merge_shards(lay, params, shards)
    for shard, v in zip(shards, kept, strict=True):
        assert np.array_equal(shard.v, v)
    assert_identical(merge_shards(lay, params, shards), first)


def test_a_run_neither_sweeps_in_nor_hands_out_its_buffers() -> None:
    from shared.fast.build import goal_orientations
    from shared.fast.shards import _start, _sweeps

    lay = layout_from_rows(ROWS, {"a": GOALS["a"]})
    params = ModelParams()
    r, held, v = _start(lay, params, goal_orientations(lay, params))
    start = v.copy()
    run = _sweeps(lay, params).start(r, v, held)
    seen = []
    for _ in range(3):
        run.step()
        seen.append(run.values())
    assert np.array_equal(v, start)
    assert not any(np.shares_memory(a, b) for a in seen for b in seen if a is not b)
    assert not np.array_equal(seen[0], seen[2])
