import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from shared.core import reference as ref
from shared.core.hmm import (
    emission_row,
    forward_step,
    hidden_state_names,
    initial_delta,
    phi,
    transition_matrix,
    viterbi_path,
    viterbi_step,
)
from shared.core.params import HmmParams

PAPER_T = np.array(
    [
        [0.8, 0, 0, 0.2, 0],
        [0, 0.8, 0, 0.2, 0],
        [0, 0, 0.8, 0.2, 0],
        [0.1, 0.1, 0.1, 0.65, 0.05],
        [0, 0, 0, 0.1, 0.9],
    ]
)


def test_transition_matrix_generalises_the_papers() -> None:
    assert np.allclose(transition_matrix(3, HmmParams()), PAPER_T)
    for n in (1, 2, 5, 20):
        t = transition_matrix(n, HmmParams())
        assert t.shape == (n + 2, n + 2)
        assert np.allclose(t.sum(axis=1), 1.0)
        assert np.allclose(t[n, :n], 0.3 / n)
    with pytest.raises(ValueError):
        transition_matrix(0, HmmParams())


def test_emission_row_is_the_papers_equation() -> None:
    p = HmmParams()
    o = np.array([0.2, 0.9, 0.4])
    high = emission_row(o, 0.7, p)
    expect = np.array([np.tanh(0.2), np.tanh(0.9), np.tanh(0.4), np.tanh(0.55), 0.0])
    assert np.allclose(high, expect / expect.sum())
    low = emission_row(o, 0.3, p)
    expect = np.array([np.tanh(0.1), np.tanh(0.45), np.tanh(0.2), np.tanh(0.1), np.tanh(0.7)])
    assert np.allclose(low, expect / expect.sum())
    assert emission_row(o, 0.5, p)[-1] > 0  # phi = 0.5 is not "above" the threshold


def test_phi_is_max_over_goals_of_the_window_mean() -> None:
    recent = np.array([[1.0, 0.0], [0.0, 0.0], [0.5, 0.9]])
    assert phi(recent) == pytest.approx(0.5)
    assert phi(recent[:1]) == 1.0


def test_initial_and_names() -> None:
    assert initial_delta(2).tolist() == [0, 0, 1, 0]
    assert hidden_state_names(("a", "b")) == ("a", "b", "unknown", "irrational")


obs_sequences = st.lists(
    arrays(np.float64, 3, elements=st.floats(0, 1, allow_nan=False)), min_size=1, max_size=25
)


@given(obs_sequences)
def test_viterbi_matches_reference_and_sums_to_one(seq: list[np.ndarray]) -> None:
    p = HmmParams()
    t = transition_matrix(3, p)
    delta = initial_delta(3)
    expect = ref.hmm_run([list(o) for o in seq], p)
    for i, o in enumerate(seq):
        window = np.stack(seq[max(0, i - 2) : i + 1])
        delta = viterbi_step(delta, t, emission_row(o, phi(window), p)).delta
        assert delta.sum() == pytest.approx(1.0)
        assert np.all(delta >= 0)
        assert np.allclose(delta, expect[i], atol=1e-12)


def test_viterbi_path_backtracks() -> None:
    p = HmmParams()
    t = transition_matrix(2, p)
    delta = initial_delta(2)
    backs = []
    for o in ([1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 1.0], [0.0, 1.0]):
        step = viterbi_step(delta, t, emission_row(np.array(o), 0.9, p))
        delta = step.delta
        backs.append(step.backpointer)
    path = viterbi_path(backs, delta)
    assert len(path) == 6
    assert path[-1] == 1 and path[0] in (0, 2)
    assert viterbi_path([], delta) == []


# Named extensions (all off by default; see docs/model.md, "Extensions").


def test_goal_switch_moves_mass_directly_between_goals() -> None:
    p = HmmParams(goal_stay=0.7, goal_to_unknown=0.2, goal_switch=0.1)
    t = transition_matrix(3, p)
    assert np.allclose(t.sum(axis=1), 1.0)
    assert t[0].tolist() == pytest.approx([0.7, 0.05, 0.05, 0.2, 0.0])
    assert np.allclose(t[3:], PAPER_T[3:])  # unknown and irrational rows untouched
    assert transition_matrix(1, p)[0].tolist() == pytest.approx([0.8, 0.2, 0.0])
    default = transition_matrix(3, HmmParams(goal_switch=0.0))
    assert np.array_equal(default[:3, :3], 0.8 * np.eye(3))  # no goal-to-goal mass at all
    assert np.allclose(default, PAPER_T)


def test_goal_switch_shortens_a_change_of_mind() -> None:
    # All mass on goal 0; the observations then favour goal 1 only. Count the steps until
    # goal 1 leads, with the paper's chain (via unknown) and with a direct switch.
    def steps_until_goal1_leads(p: HmmParams) -> int:
        t = transition_matrix(2, p)
        delta = np.array([1.0, 0.0, 0.0, 0.0])
        for k in range(1, 50):
            delta = viterbi_step(delta, t, emission_row(np.array([0.1, 1.0]), 1.0, p)).delta
            if delta[1] > delta[0]:
                return k
        return 50

    paper = steps_until_goal1_leads(HmmParams())
    direct = steps_until_goal1_leads(HmmParams(goal_stay=0.6, goal_to_unknown=0.2, goal_switch=0.2))
    assert direct < paper


def test_goal_rows_must_still_sum_to_one() -> None:
    with pytest.raises(ValueError, match="'goal'"):
        HmmParams(goal_switch=0.1)  # 0.8 + 0.2 + 0.1
    with pytest.raises(ValueError, match="observation_gain"):
        HmmParams(observation_gain=0.0)
    with pytest.raises(ValueError, match="emission_power"):
        HmmParams(emission_power=-1.0)


def test_observation_gain_scales_o_inside_the_tanh() -> None:
    o = np.array([1.0, 0.25])
    p = HmmParams(observation_gain=2.0)
    hi = np.array([np.tanh(2.0), np.tanh(0.5), np.tanh(0.55), 0.0])
    assert emission_row(o, 0.9, p) == pytest.approx(hi / hi.sum())
    lo = np.array([np.tanh(1.0), np.tanh(0.25), np.tanh(0.1), np.tanh(1 - 0.3)])
    assert emission_row(o, 0.3, p) == pytest.approx(lo / lo.sum())
    assert np.array_equal(
        emission_row(o, 0.9, HmmParams(observation_gain=1.0)), emission_row(o, 0.9, HmmParams())
    )


def test_emission_power_tempers_the_row() -> None:
    o = np.array([1.0, 0.25])
    base = np.array([np.tanh(1.0), np.tanh(0.25), np.tanh(0.55), 0.0])
    sharp = emission_row(o, 0.9, HmmParams(emission_power=2.0))
    assert sharp == pytest.approx(base**2 / (base**2).sum())
    soft = emission_row(o, 0.9, HmmParams(emission_power=0.5))
    ratio = emission_row(o, 0.9, HmmParams())[0] / emission_row(o, 0.9, HmmParams())[1]
    assert sharp[0] / sharp[1] == pytest.approx(ratio**2)
    assert soft[0] / soft[1] == pytest.approx(ratio**0.5)


def test_forward_step_sums_over_predecessors() -> None:
    delta = np.array([0.5, 0.1, 0.1, 0.25, 0.05])
    emission = np.array([0.3, 0.1, 0.2, 0.35, 0.05])
    got = forward_step(delta, PAPER_T, emission)
    raw = np.array(
        [sum(delta[j] * PAPER_T[j, i] for j in range(5)) * emission[i] for i in range(5)]
    )
    assert np.allclose(got.delta, raw / raw.sum())
    assert got.log_normaliser == pytest.approx(np.log(raw.sum()))
    best = np.array(
        [max(delta[j] * PAPER_T[j, i] for j in range(5)) * emission[i] for i in range(5)]
    )
    assert viterbi_step(delta, PAPER_T, emission).log_normaliser == pytest.approx(
        np.log(best.sum())
    )
    assert got.backpointer.tolist() == viterbi_step(delta, PAPER_T, emission).backpointer.tolist()
    # unlike Viterbi, unknown collects mass from every goal at once
    assert got.delta[3] > viterbi_step(delta, PAPER_T, emission).delta[3]


def test_inference_must_be_named() -> None:
    assert HmmParams(inference="forward").inference == "forward"
    with pytest.raises(ValueError, match="inference"):
        HmmParams(inference="smoothing")
