import math
from itertools import pairwise

import pytest
from hypothesis import given
from hypothesis import strategies as st

from shared.core.actions import Action
from shared.core.motion import (
    MotionState,
    Pose,
    ingest_pose,
    nearest_heading,
    pose_cell,
    turn_actions,
    walk_actions,
)
from shared.core.params import TrackingParams
from tests.helpers import layout_from_rows

LAY = layout_from_rows(["......", ".##...", "......"], {"g": (5, 2)})
P = TrackingParams()
U, D, L, R, CW, CCW, S = (
    Action.UP,
    Action.DOWN,
    Action.LEFT,
    Action.RIGHT,
    Action.TURN_CW,
    Action.TURN_CCW,
    Action.STAY,
)


def feed(poses: list[Pose], layout=LAY, params: TrackingParams = P):  # type: ignore[no-untyped-def]
    st_ = MotionState()
    steps, rejections = [], []
    for pose in poses:
        st_, new, rej = ingest_pose(layout, params, st_, pose, 4)
        steps += new
        if rej is not None:
            rejections.append(rej)
    return st_, steps, rejections


def test_pose_cell_uses_origin_and_cell_size() -> None:
    lay = layout_from_rows(["...."], {"g": (0, 0)}, cell_size_m=0.5, origin_m=(10.0, -2.0))
    assert pose_cell(lay, 10.0, -2.0) == (0, 0)
    assert pose_cell(lay, 11.74, -1.6) == (3, 0)
    assert pose_cell(lay, 9.99, -2.0) == (-1, 0)


@given(st.integers(0, 7), st.floats(-0.38, 0.38))
def test_nearest_heading(k: int, noise: float) -> None:
    assert nearest_heading(k * math.pi / 4 + noise) == k
    assert nearest_heading(k * math.pi / 4 + noise + 2 * math.pi) == k
    assert nearest_heading(k * math.pi / 4 + noise - 4 * math.pi) == k


def test_turns_take_the_short_way() -> None:
    assert turn_actions(0, 2) == [CCW, CCW]
    assert turn_actions(1, 7) == [CW, CW]
    assert turn_actions(0, 4) == [CCW] * 4
    assert turn_actions(3, 3) == []


def test_walk_goes_around_racks_in_action_order() -> None:
    assert walk_actions(LAY, (0, 1), (3, 1), 10, 4) == [U, R, R, R, D]
    assert walk_actions(LAY, (0, 0), (5, 2), 3, 4) is None  # too far for the limit


def test_moves_turns_and_stays() -> None:
    h = math.pi / 2
    _, steps, rej = feed(
        [
            Pose(0.0, 0.5, 0.5, 0.0),
            Pose(1.0, 1.5, 0.5, 0.0),  # right
            Pose(2.0, 1.5, 0.5, h),  # two turns
            Pose(3.0, 1.5, 0.5, h),  # stay
            Pose(3.5, 1.5, 0.5, h),  # nothing yet
            Pose(5.2, 1.5, 0.5, h),  # 2.2 s since the last stay: two more
        ]
    )
    assert not rej
    assert [s.action for s in steps] == [R, CCW, CCW, S, S, S]
    first = steps[0]
    assert (first.t_s, first.detected_t_s, first.cell, first.next_cell) == (
        0.0,
        1.0,
        (0, 0),
        (1, 0),
    )
    assert steps[1].t_s == 1.0 and steps[2].t_s == 2.0
    assert [s.t_s for s in steps[3:]] == [2.0, 3.0, 4.0]
    assert [s.detected_t_s for s in steps[3:]] == [3.0, 5.2, 5.2]


def test_multi_cell_change_is_decomposed_turns_first() -> None:
    _, steps, rej = feed([Pose(0.0, 0.5, 0.5, 0.0), Pose(1.0, 3.5, 1.5, math.pi / 2)])
    assert not rej
    assert [s.action for s in steps] == [CCW, CCW, R, R, R, U]  # around the racks at y = 1
    assert steps[-1].next_cell == (3, 1) and steps[-1].next_heading == 2
    assert steps[0].t_s == 0.0 and all(s.t_s == 1.0 for s in steps[1:])
    for a, b in pairwise(steps):
        assert (a.next_cell, a.next_heading) == (b.cell, b.heading)


def test_boundary_noise_does_not_flap() -> None:
    xs = [0.9, 1.05, 0.97, 1.08, 0.95, 1.1, 1.02]  # around the x = 1 boundary
    poses = [Pose(0.0, 0.5, 0.5, 0.0)] + [
        Pose(0.1 * (i + 1), x, 0.5, 0.0) for i, x in enumerate(xs)
    ]
    _, steps, _ = feed(poses)
    assert [s.action for s in steps] == []
    _, steps, _ = feed([*poses, Pose(1.0, 1.3, 0.5, 0.0)])
    assert [s.action for s in steps] == [R]


def test_heading_noise_does_not_flap() -> None:
    # 20 and 25 degrees straddle the 22.5 degree sector edge but stay inside the hysteresis
    poses = [Pose(0.1 * i, 0.5, 0.5, math.radians(25 if i % 2 else 20)) for i in range(8)]
    _, steps, _ = feed(poses)
    assert steps == []
    _, steps, _ = feed([*poses, Pose(1.0, 0.5, 0.5, math.radians(30))])
    assert [s.action for s in steps] == [CCW]


@pytest.mark.parametrize(
    ("pose", "code"),
    [
        (Pose(1.0, float("nan"), 0.5, 0.0), "invalid_value"),
        (Pose(1.0, 0.5, 0.5, float("inf")), "invalid_value"),
        (Pose(1.0, -0.5, 0.5, 0.0), "off_map"),
        (Pose(1.0, 0.5, 3.5, 0.0), "off_map"),
        (Pose(1.0, 1.5, 1.5, 0.0), "in_rack"),
        (Pose(0.0, 0.6, 0.5, 0.0), "time_not_increasing"),
        (Pose(0.5, 5.5, 2.5, 0.0), "jump"),
    ],
)
def test_rejections_leave_state_untouched(pose: Pose, code: str) -> None:
    st0, _, _ = feed([Pose(0.0, 0.5, 0.5, 0.0)])
    st1, steps, rej = ingest_pose(LAY, P, st0, pose, 4)
    assert rej is not None and rej.code == code and rej.message
    assert st1 == st0 and steps == []


def test_heading_from_motion() -> None:
    open_floor = layout_from_rows(["....", "....", "...."], {"g": (0, 0)})
    _, steps, rej = feed(
        layout=open_floor,
        poses=[
            Pose(0.0, 0.5, 0.5, None),
            Pose(0.5, 0.6, 0.5, None),  # not far enough to tell
            Pose(1.0, 1.5, 0.5, None),  # moving east: heading east, state established
            Pose(2.0, 2.5, 0.5, None),  # right
            Pose(3.0, 2.5, 1.5, None),  # up, turning north first
        ],
    )
    assert not rej
    assert [s.action for s in steps] == [R, CCW, CCW, U]


def test_unreachable_cell_change_is_rejected() -> None:
    lay = layout_from_rows(["...", "###", "..."], {"g": (0, 0)})
    st0, _, _ = feed([Pose(0.0, 0.5, 0.5, 0.0)], layout=lay)
    st1, steps, rej = ingest_pose(lay, P, st0, Pose(1.0, 0.5, 2.5, 0.0), 4)
    assert rej is not None and rej.code == "unreachable_step"
    assert st1 == st0 and steps == []


def test_stays_are_capped_after_a_long_gap() -> None:
    _, steps, _ = feed([Pose(0.0, 0.5, 0.5, 0.0), Pose(100.0, 0.5, 0.5, 0.0)])
    assert [s.action for s in steps] == [S] * P.max_stays_per_gap
