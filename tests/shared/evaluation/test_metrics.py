"""Evaluation metrics and baselines on tiny hand-computed cases."""

import math

import numpy as np
import pytest

from shared.core.hmm import emission_row, initial_delta, phi, transition_matrix
from shared.core.params import HmmParams
from shared.evaluation import metrics as m
from shared.evaluation.baselines import cost_based_probabilities, forward_filter


def test_goal_probabilities_renormalise_over_goals_and_fall_back_to_uniform() -> None:
    p = np.array([[0.2, 0.2, 0.5, 0.1], [0.0, 0.0, 0.9, 0.1]])
    g = m.goal_probabilities(p, 2)
    assert g.tolist() == [[0.5, 0.5], [0.5, 0.5]]
    g = m.goal_probabilities(np.array([[0.3, 0.1, 0.6, 0.0]]), 2)
    assert g[0] == pytest.approx([0.75, 0.25])


@pytest.mark.parametrize(
    ("n", "f", "row"),
    [
        (4, 0.25, 0),
        (4, 0.5, 1),
        (4, 0.75, 2),
        (4, 1.0, 3),
        (3, 0.25, 0),
        (3, 0.5, 1),
        (3, 0.75, 2),
        (10, 0.25, 2),
        (1, 0.25, 0),
        (7, 0.5, 3),
    ],
)
def test_checkpoint_row_is_ceil_of_fraction_times_steps(n: int, f: float, row: int) -> None:
    assert m.checkpoint_row(n, f) == row


def test_checkpoint_row_without_steps_and_bad_fraction() -> None:
    assert m.checkpoint_row(0, 0.5) is None
    with pytest.raises(ValueError):
        m.checkpoint_row(4, 0.0)


def test_top1_credit_splits_ties() -> None:
    assert m.top1_credit([0.6, 0.3, 0.1], 0) == 1.0
    assert m.top1_credit([0.6, 0.3, 0.1], 1) == 0.0
    assert m.top1_credit([0.4, 0.4, 0.2], 1) == 0.5
    assert m.top1_credit([1 / 3, 1 / 3, 1 / 3], 2) == pytest.approx(1 / 3)


def test_top1_at_fractions_picks_the_right_rows() -> None:
    # true goal 0 is first at rows 1 and 3 of 4 (0-based)
    p = np.array([[0.2, 0.8], [0.9, 0.1], [0.3, 0.7], [0.6, 0.4]])
    assert m.top1_at_fractions(p, 0, [0.25, 0.5, 0.75, 1.0]).tolist() == [0, 1, 0, 1]
    assert np.isnan(m.top1_at_fractions(np.zeros((0, 2)), 0, [0.5])).all()


def test_is_first_is_strict() -> None:
    assert m.is_first([0.5, 0.3], 0)
    assert not m.is_first([0.5, 0.5], 0)
    assert m.is_first([1.0], 0)


def test_convergence_fraction() -> None:
    p = np.array([[0.2, 0.8], [0.9, 0.1], [0.3, 0.7], [0.6, 0.4], [0.7, 0.3]])
    assert m.convergence_fraction(p, 0) == pytest.approx(4 / 5)  # first from step 4 on
    assert m.convergence_fraction(p, 1) is None  # not first at the end: never
    assert m.convergence_fraction(np.array([[0.9, 0.1], [0.8, 0.2]]), 0) == pytest.approx(0.5)
    assert m.convergence_fraction(np.zeros((0, 2)), 0) is None


def test_brier_and_log_loss() -> None:
    assert m.brier_score([0.7, 0.2, 0.1], 0) == pytest.approx(0.09 + 0.04 + 0.01)
    assert m.brier_score([0.0, 1.0], 0) == pytest.approx(2.0)
    assert m.log_loss([0.25, 0.75], 1) == pytest.approx(-math.log(0.75))
    assert m.log_loss([1.0, 0.0], 1) == pytest.approx(-math.log(1e-6))


def test_change_of_mind_delay() -> None:
    # switch at row 2; new goal 1 first at rows 3 and 5 but stays first only from row 5
    p = np.array([[0.9, 0.1], [0.8, 0.2], [0.6, 0.4], [0.4, 0.6], [0.6, 0.4], [0.3, 0.7]])
    assert m.change_of_mind_delay(p, 1, 2) == 3
    assert m.change_of_mind_delay(p, 1, 5) == 0
    assert m.change_of_mind_delay(p, 0, 2) is None


def test_auroc_hand_cases() -> None:
    assert m.auroc([0.9, 0.8], [0.1, 0.2]) == 1.0
    assert m.auroc([0.1], [0.9]) == 0.0
    # pairs: (0.5 vs 0.5) tie, (0.5 vs 0.2) win, (0.9 vs both) win -> (0.5 + 1 + 2) / 4
    assert m.auroc([0.5, 0.9], [0.5, 0.2]) == pytest.approx(3.5 / 4)
    assert math.isnan(m.auroc([], [0.1]))


def test_median_with_never() -> None:
    assert m.median_with_never([1.0, 3.0, None]) == 3.0
    assert m.median_with_never([1.0, None, None]) is None
    assert m.median_with_never([2.0, 4.0]) == 3.0
    assert m.median_with_never([]) is None


def test_cost_based_probabilities_by_hand() -> None:
    # 2 goals, 3 cells; d[g, c]
    dist = np.array([[4, 3, 2], [4, 5, 6]])
    p = cost_based_probabilities(dist, start=0, cells=[1, 2], beta=0.1)
    s = lambda x: 1.0 / (1.0 + math.exp(-x))  # noqa: E731
    a, b = s(0.1), s(-0.1)  # cell 1: goal 0 one closer, goal 1 one farther
    assert p[0] == pytest.approx([a / (a + b), b / (a + b)])
    a, b = s(0.2), s(-0.2)
    assert p[1] == pytest.approx([a / (a + b), b / (a + b)])


def test_cost_based_unreachable_goal_gets_zero() -> None:
    p = cost_based_probabilities(np.array([[2, 1], [-1, -1]]), 0, [1])
    assert p[0].tolist() == [1.0, 0.0]


def test_forward_filter_matches_the_hand_recursion() -> None:
    hp = HmmParams()
    obs = np.array([[0.9, 0.1], [0.8, 0.3], [0.1, 0.2]])
    t = transition_matrix(2, hp)
    alpha = initial_delta(2)
    for i in range(3):
        b = emission_row(obs[i], phi(obs[max(0, i - 2) : i + 1]), hp)
        alpha = (alpha @ t) * b
        alpha = alpha / alpha.sum()
    out = forward_filter(obs, hp)
    assert out.shape == (3, 4)
    assert out[-1] == pytest.approx(alpha)
    assert out.sum(axis=1) == pytest.approx(np.ones(3))
    # first step by hand: alpha_0 T is the unknown row; goal 0 gets the largest emission
    first = t[2] * emission_row(obs[0], 0.9, hp)
    assert out[0] == pytest.approx(first / first.sum())
    assert int(np.argmax(out[0, :2])) == 0


def test_forward_filter_holds_skip_a_step_like_the_engine() -> None:
    hp = HmmParams(stay_holds_belief=True)
    obs = np.array([[0.9, 0.1], [0.5, 0.5], [0.8, 0.3]])
    held = forward_filter(obs, hp, holds=[False, True, False])
    assert held[1] == pytest.approx(held[0])  # the held step changes nothing
    # ... and is neither evidence nor in the phi window: as if the walk were rows 0 and 2
    assert held[2] == pytest.approx(forward_filter(obs[[0, 2]], hp)[1])
    assert np.array_equal(forward_filter(obs, hp, holds=[False] * 3), forward_filter(obs, hp))


def test_first_loses_first() -> None:
    p = np.array([[0.9, 0.1], [0.8, 0.2], [0.5, 0.5], [0.6, 0.4]])
    assert m.first_loses_first(p, 0, 1) == 1  # tie at row 2 is not first
    assert m.first_loses_first(p, 0, 3) is None
    assert m.first_loses_first(p, 1, 0) == 0
