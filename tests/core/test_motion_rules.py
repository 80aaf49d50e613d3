"""The pose-to-action step on precomputed rules (``MotionRules``, ``ingest``) against the
straightforward form it replaced (kept here as the oracle), and the records it makes."""

from __future__ import annotations

import dataclasses
import math
from collections import Counter

from hypothesis import given, settings
from hypothesis import strategies as st

from shared.core.layout import Layout
from shared.core.motion import (
    Ingested,
    MotionState,
    Pose,
    Rejection,
    _motion_state,
    _stay_steps,
    _steps_for_change,
    free_rows,
    ingest,
    ingest_pose,
    make_pose,
    motion_rules,
    nearest_heading,
    pose_cell,
)
from shared.core.params import TrackingParams
from tests.helpers import layout_from_rows, small_layouts

SECTOR = math.pi / 4.0


def _check(layout: Layout, p: TrackingParams, st: MotionState, pose: Pose) -> Rejection | None:
    isfinite = math.isfinite
    if not (isfinite(pose.t_s) and isfinite(pose.x_m) and isfinite(pose.y_m)) or (
        pose.heading_rad is not None and not isfinite(pose.heading_rad)
    ):
        return Rejection("invalid_value", f"non-finite value in pose {pose}")
    cx, cy = pose_cell(layout, pose.x_m, pose.y_m)
    if not (0 <= cx < layout.width and 0 <= cy < layout.height):
        return Rejection(
            "off_map",
            f"pose ({pose.x_m:.3f}, {pose.y_m:.3f}) m is off the map (cell ({cx}, {cy}) outside "
            f"{layout.width}x{layout.height})",
        )
    if not layout.free[cy, cx]:
        return Rejection(
            "in_rack",
            f"pose ({pose.x_m:.3f}, {pose.y_m:.3f}) m is inside a rack "
            f"(cell ({cx}, {cy}) is blocked)",
        )
    if st.last_t_s is not None:
        dt = pose.t_s - st.last_t_s
        if dt <= 0.0:
            return Rejection(
                "time_not_increasing",
                f"t_s {pose.t_s} is not after the previous sample's {st.last_t_s}",
            )
        dist = math.hypot(pose.x_m - st.last_x_m, pose.y_m - st.last_y_m)
        limit = p.max_speed_mps * dt + layout.cell_size_m
        if dist > limit:
            return Rejection(
                "jump",
                f"moved {dist:.2f} m in {dt:.3f} s (limit {limit:.2f} m at {p.max_speed_mps} m/s)",
            )
    return None


def _cell(
    layout: Layout, p: TrackingParams, current: tuple[int, int], pose: Pose
) -> tuple[int, int]:
    raw = pose_cell(layout, pose.x_m, pose.y_m)
    if raw == current:
        return current
    cs = layout.cell_size_m
    margin = p.cell_hysteresis * cs
    x0 = layout.origin_m[0] + current[0] * cs - margin
    y0 = layout.origin_m[1] + current[1] * cs - margin
    inside = x0 <= pose.x_m <= x0 + cs + 2 * margin and y0 <= pose.y_m <= y0 + cs + 2 * margin
    return current if inside else raw


def _heading(p: TrackingParams, current: int | None, heading_rad: float) -> int:
    k = nearest_heading(heading_rad)
    if current is None or k == current:
        return k
    d = abs((heading_rad - current * SECTOR + math.pi) % (2 * math.pi) - math.pi)
    return k if d > SECTOR / 2 + math.radians(p.heading_hysteresis_deg) else current


def reference_ingest(
    layout: Layout, p: TrackingParams, st: MotionState, pose: Pose, connectivity: int
) -> Ingested:
    bad = _check(layout, p, st, pose)
    if bad is not None:
        return Ingested(st, [], bad)
    heading = pose.heading_rad
    ref_x, ref_y = st.ref_x_m, st.ref_y_m
    if st.last_t_s is None:
        ref_x, ref_y = pose.x_m, pose.y_m
    if heading is None:
        dx, dy = pose.x_m - ref_x, pose.y_m - ref_y
        if math.hypot(dx, dy) >= p.min_motion_m:
            heading = math.atan2(dy, dx)
            ref_x, ref_y = pose.x_m, pose.y_m
    else:
        ref_x, ref_y = pose.x_m, pose.y_m
    t, x, y = pose.t_s, pose.x_m, pose.y_m
    # one constructor call per outcome (no dataclasses.replace: this runs for every pose)
    if st.cell is None or st.heading is None:
        cell = pose_cell(layout, x, y) if st.cell is None else _cell(layout, p, st.cell, pose)
        k0 = None if heading is None else nearest_heading(heading)
        return Ingested(MotionState(cell, k0, t, t, x, y, ref_x, ref_y), [], None)
    cell = _cell(layout, p, st.cell, pose)
    k = st.heading if heading is None else _heading(p, st.heading, heading)
    if (cell, k) == (st.cell, st.heading):
        steps, since = _stay_steps(p, st, t)
        return Ingested(MotionState(st.cell, st.heading, since, t, x, y, ref_x, ref_y), steps, None)
    assert st.last_t_s is not None
    dt = t - st.last_t_s
    reach_m = p.max_speed_mps * dt + layout.cell_size_m
    max_len = 2 * math.ceil(reach_m / layout.cell_size_m) + 2
    steps_or_none = _steps_for_change(layout, st, cell, k, t, max_len, connectivity)
    if steps_or_none is None:
        return Ingested(
            st,
            [],
            Rejection(
                "unreachable_step",
                f"no walk of at most {max_len} moves (2*ceil((max_speed_mps*dt + cell_size_m)"
                f"/cell_size_m) + 2, dt = {dt:.3f} s) from cell {st.cell} to {cell} "
                "through free cells",
            ),
        )
    return Ingested(MotionState(cell, k, t, t, x, y, ref_x, ref_y), steps_or_none, None)


@st.composite
def walks(draw: st.DrawFn) -> tuple[Layout, TrackingParams, int, list[Pose]]:
    """A small layout (cell size and origin drawn), tracking rules and a walk of poses with
    every kind of bad pose in it (off the map, non-finite, time going back, jumps, gaps)."""
    lay = draw(small_layouts())
    cs = draw(st.sampled_from([1.0, 0.5, 2.0, 1]))
    origin = draw(st.sampled_from([(0.0, 0.0), (-3.25, 1.5), (0, 0)]))
    lay = dataclasses.replace(lay, cell_size_m=cs, origin_m=origin)
    params = TrackingParams(
        cell_hysteresis=draw(st.sampled_from([0.0, 0.2, 0.45])),
        heading_hysteresis_deg=draw(st.sampled_from([0.0, 5.0, 20.0])),
        stay_after_s=draw(st.sampled_from([0.5, 1.0, 3.0])),
    )
    conn = draw(st.sampled_from([4, 8]))
    poses, t = [], 0.0
    w, h = lay.width * cs, lay.height * cs
    x, y = origin[0] + w / 2, origin[1] + h / 2
    for _ in range(draw(st.integers(1, 30))):
        t += draw(st.sampled_from([0.1, 0.5, 1.0, 2.5, 0.0, -1.0]))
        if draw(st.booleans()):  # a step of up to a cell and a half
            x += draw(st.floats(-1.5, 1.5)) * cs
            y += draw(st.floats(-1.5, 1.5)) * cs
        else:  # anywhere, off the map included
            x = origin[0] + draw(st.floats(-0.5, 1.1)) * w
            y = origin[1] + draw(st.floats(-0.5, 1.1)) * h
        heading = draw(st.one_of(st.none(), st.floats(-7.0, 7.0)))
        bad = draw(st.sampled_from([None] * 8 + ["nan_x", "inf_t", "nan_heading"]))
        if bad == "nan_x":
            x = math.nan
        elif bad == "inf_t":
            t = math.inf
        elif bad == "nan_heading":
            heading = math.nan
        poses.append(Pose(t, x, y, heading))
        if not math.isfinite(t):
            t = 0.0
        if not math.isfinite(x):
            x = origin[0] + w / 2
    return lay, params, conn, poses


seen: Counter[str] = Counter()
"""What the walks of the property test did (a test below checks they covered every case)."""


@settings(max_examples=300, deadline=None)
@given(walks())
def test_ingest_is_the_straightforward_step(
    case: tuple[Layout, TrackingParams, int, list[Pose]],
) -> None:
    lay, params, conn, poses = case
    rules = motion_rules(lay, params, conn)
    fast = slow = MotionState()
    for pose in poses:
        got, want = ingest(rules, fast, pose), reference_ingest(lay, params, slow, pose, conn)
        assert got == want  # states, steps and rejections field by field
        assert ingest_pose(lay, params, fast, pose, conn) == want
        fast, slow = got.state, want.state
        seen.update([want.rejection.code if want.rejection else "steps" if want.steps else "none"])


def test_the_rules_hold_the_layout_as_plain_values() -> None:
    lay = layout_from_rows(["...", ".#."], {"g": (0, 0)})
    rules = motion_rules(lay, TrackingParams(cell_hysteresis=0.25), 8)
    assert rules.free == ((True, False, True), (True, True, True)) == free_rows(lay)
    assert free_rows(lay) is free_rows(lay)  # once per layout
    assert (rules.width, rules.height, rules.connectivity, rules.margin) == (3, 2, 8, 0.25)
    assert rules.turn_beyond_rad == SECTOR / 2 + math.radians(5.0)


def test_records_made_without_the_constructor_equal_the_constructors() -> None:
    fields = ((1, 2), 3, 0.5, 1.5, 2.0, 3.0, 4.0, 5.0)
    made = _motion_state(*fields)
    assert type(made) is MotionState and made == MotionState(*fields)
    assert dataclasses.replace(made, heading=4) == MotionState((1, 2), 4, *fields[2:])
    assert hash(made) == hash(MotionState(*fields))
    pose = make_pose(1.0, 2.0, 3.0, None)
    assert (
        type(pose) is Pose
        and pose == Pose(1.0, 2.0, 3.0)
        and make_pose(1, 2, 3, 0.5).heading_rad == 0.5
    )
    assert isinstance(
        ingest(
            motion_rules(layout_from_rows([".."], {"g": (0, 0)}), TrackingParams(), 4),
            MotionState(),
            pose,
        ),
        Ingested,
    )
    assert Rejection("a", "b") == Rejection("a", "b")


def test_the_walks_covered_every_outcome() -> None:
    if not seen:  # run alone: the property test did not run in this process
        test_ingest_is_the_straightforward_step()
    codes = {"steps", "none", "off_map", "in_rack", "jump", "time_not_increasing", "invalid_value"}
    assert codes <= set(seen), seen
