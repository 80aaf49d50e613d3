"""The 8-connected extension (``ModelParams.connectivity = 8``).

The oracle comparisons of the successor table, the vision-biased paths, their orientation and
value iteration run for both connectivities in ``test_mdp.py`` and ``test_planning.py``; the
compiled path in ``tests/fast``.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings

from shared.core import reference as ref
from shared.core.actions import N_ACTIONS_8, Action, action_costs, n_actions, slip_matrix
from shared.core.intent import IntentModel, advance, new_track
from shared.core.layout import Layout
from shared.core.mdp import next_state_table
from shared.core.motion import MotionState, Pose, ingest_pose, walk_actions
from shared.core.params import ModelParams, TrackingParams
from shared.core.planning import distance_fields
from shared.core.policy import build_policy
from tests.helpers import layout_from_rows, small_layouts

C8 = ModelParams(connectivity=8)
U, R, UR = Action.UP, Action.RIGHT, Action.UP_RIGHT


def test_connectivity_is_checked() -> None:
    with pytest.raises(ValueError, match="connectivity must be 4 or 8"):
        ModelParams(connectivity=6)
    assert n_actions(4) == 7 and n_actions(8) == N_ACTIONS_8 == 11


def test_diagonal_slip_and_cost() -> None:
    t = slip_matrix(0.1, 8)
    assert t.shape == (11, 11) and np.allclose(t.sum(axis=1), 1.0)
    assert np.array_equal(t[:7, :7], slip_matrix(0.1, 4))  # the paper's rows are unchanged
    row = dict(enumerate(t[Action.DOWN_LEFT].round(12).tolist()))
    assert {a: p for a, p in row.items() if p} == {
        int(Action.DOWN): 0.1,
        int(Action.LEFT): 0.1,
        int(Action.DOWN_LEFT): 0.8,
    }
    cost = action_costs(8, 3.0)
    assert cost[:7].tolist() == [0.0] * 7
    assert cost[7:] == pytest.approx([(math.sqrt(2) - 1) * 3.0] * 4)
    assert not action_costs(4, 3.0).any()


def test_diagonal_moves_never_cut_a_corner() -> None:
    lay = layout_from_rows(["..", ".#"], {"g": (0, 1)})  # the rack is (1, 0), south-east
    nxt = next_state_table(lay, 8)
    s = lay.state_of(0, 0, 0)
    # (1, 1) is free, but up_right from (0, 0) would pass the rack's corner: it stays
    assert lay.state_tuple(int(nxt[s, Action.UP_RIGHT])) == (0, 0, 0)
    assert walk_actions(lay, (0, 0), (1, 1), 4, connectivity=8) == [U, R]
    open_ = layout_from_rows(["..", ".."], {"g": (0, 1)})
    assert walk_actions(open_, (0, 0), (1, 1), 4, connectivity=8) == [UR]
    assert walk_actions(open_, (0, 0), (1, 1), 4, 4) == [U, R]


@settings(max_examples=40, deadline=None)
@given(small_layouts(max_w=6, max_h=5, max_goals=2))
def test_octile_distances_match_reference(lay: Layout) -> None:
    dist = distance_fields(lay, 8)
    for g, goal in enumerate(lay.goals):
        expect = ref.octile_distances(lay, goal.cell)
        for c, (x, y) in enumerate(lay.cells.tolist()):
            ab = expect.get((x, y))
            want = -1.0 if ab is None else ab[0] + ab[1] * math.sqrt(2.0)
            assert dist[g, c] == pytest.approx(want, abs=1e-12)
    assert np.array_equal(dist >= 0, distance_fields(lay, 4) >= 0)  # same reachability


def test_diagonal_shortcut_is_optimal_in_the_open() -> None:
    lay = layout_from_rows(["....", "....", "....", "...."], {"g": (3, 3)})
    tables = build_policy(lay, C8)
    q = tables.q[0, lay.state_of(0, 0, 1)]  # facing north-east, goal north-east
    assert int(np.argmax(q)) == Action.UP_RIGHT


def test_a_diagonal_step_from_poses() -> None:
    lay = layout_from_rows(["...", "...", "..."], {"g": (2, 2)})
    p = TrackingParams()
    poses = [Pose(0.0, 0.5, 0.5, math.pi / 4), Pose(1.0, 1.5, 1.5, math.pi / 4)]
    for conn, expect in ((8, [UR]), (4, [U, R])):
        st, steps = MotionState(), []
        for pose in poses:
            st, new, rej = ingest_pose(lay, p, st, pose, conn)
            assert rej is None
            steps += new
        assert [s.action for s in steps] == expect
        assert steps[-1].next_cell == (1, 1)


def _final_probabilities(params: ModelParams) -> dict[str, float]:
    # open room; the worker walks a straight line at about 18 degrees to goal "b"
    lay = layout_from_rows(["." * 10] * 10, {"a": (9, 9), "b": (8, 3)})
    model = IntentModel(lay, build_policy(lay, params))
    track = new_track(model)
    probs: np.ndarray | None = None
    for i in range(17):
        f = i / 16
        pose = Pose(float(i), 0.5 + 8.0 * f, 0.5 + 2.6 * f, math.atan2(2.6, 8.0))
        track, estimates, rejection = advance(model, track, pose)
        assert rejection is None
        if estimates:
            probs = estimates[-1].probabilities
    assert probs is not None
    return dict(zip(model.state_names, probs.tolist(), strict=True))


def test_straight_walk_off_the_diagonal_is_told_apart_only_with_diagonals() -> None:
    # 4-connected, every right or up move on the way to "b" is also a shortest move towards
    # "a"; 8-connected, "a" wants diagonal moves, so the walk's plain "right" moves count
    # against it
    c4, c8 = _final_probabilities(ModelParams()), _final_probabilities(C8)
    assert c8["b"] > c8["a"]
    assert c8["b"] - c8["a"] > c4["b"] - c4["a"]
