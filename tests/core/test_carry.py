import numpy as np
import pytest

from shared.core.carry import carry_belief, carry_motion, carry_track
from shared.core.intent import Belief, IntentModel, Track
from shared.core.motion import MotionState
from shared.core.params import ModelParams
from shared.core.policy import build_policy
from tests.helpers import layout_from_rows


def belief(*delta: float) -> Belief:
    return Belief(delta=np.array(delta), recent=(np.array([0.5, 0.1]),), step=7)


def test_same_goals_keep_the_scores_and_clear_the_window() -> None:
    b = carry_belief(belief(0.5, 0.2, 0.2, 0.1), ("a", "b"), ("a", "b"))
    assert b.delta.tolist() == [0.5, 0.2, 0.2, 0.1] and b.recent == () and b.step == 7


def test_goals_are_matched_by_id_new_ones_get_the_smallest_old_score() -> None:
    # old: a 0.5, b 0.1, unknown 0.3, irrational 0.1; new: b, c (new), a
    b = carry_belief(belief(0.5, 0.1, 0.3, 0.1), ("a", "b"), ("b", "c", "a"))
    raw = np.array([0.1, 0.1, 0.5, 0.3, 0.1])
    assert np.allclose(b.delta, raw / raw.sum())
    assert b.delta.sum() == pytest.approx(1.0)


def test_a_removed_goal_loses_its_score() -> None:
    b = carry_belief(belief(0.6, 0.2, 0.1, 0.1), ("a", "b"), ("b",))
    assert np.allclose(b.delta, np.array([0.2, 0.1, 0.1]) / 0.4)


def test_all_mass_on_a_removed_goal_starts_over_on_unknown() -> None:
    b = carry_belief(belief(1.0, 0.0, 0.0, 0.0), ("a", "b"), ("b",))
    assert b.delta.tolist() == [0.0, 1.0, 0.0]


def test_a_belief_of_the_wrong_size_is_refused() -> None:
    with pytest.raises(ValueError, match="states"):
        carry_belief(belief(0.5, 0.5, 0.0), ("a", "b"), ("a",))


def test_motion_is_kept_on_a_free_cell_and_reset_on_a_blocked_one() -> None:
    lay = layout_from_rows(["....", ".#..", "...."], {"g": (3, 2)})
    on_free = MotionState(cell=(0, 0), heading=2, last_t_s=4.0)
    on_rack = MotionState(cell=(1, 1), heading=2, last_t_s=4.0)
    assert carry_motion(on_free, lay) is on_free
    assert carry_motion(on_rack, lay) == MotionState()
    assert carry_motion(MotionState(), lay) == MotionState()


def test_carry_track_onto_a_model() -> None:
    lay = layout_from_rows(["....", ".#..", "...."], {"g": (3, 2), "h": (0, 0)})
    model = IntentModel(lay, build_policy(lay, ModelParams()))
    t = Track(motion=MotionState(cell=(1, 1)), belief=belief(0.5, 0.1, 0.3, 0.1))
    out = carry_track(t, ("h", "g"), model)
    assert out.motion == MotionState()
    assert np.allclose(out.belief.delta, [0.1, 0.5, 0.3, 0.1])
