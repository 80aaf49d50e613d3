import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from shared.core import reference as ref
from shared.core.actions import Action
from shared.core.layout import Layout
from shared.core.observation import observe, observe_state, optimal_actions
from shared.core.params import ModelParams
from shared.core.policy import build_policy
from tests.helpers import layout_from_rows, small_layouts

gains = st.sampled_from((7, 11)).flatmap(
    lambda n: arrays(np.float64, (2, n), elements=st.floats(-50, 50, allow_nan=False))
)
"""``(2, A)`` gains of the paper's seven actions or of the 8-connected model's eleven."""
action_index = st.integers(0, 10)


@given(gains, action_index)
def test_observation_in_unit_interval_and_best_scores_one(q: np.ndarray, index: int) -> None:
    action = Action(index % q.shape[1])
    reach = np.array([True, True])
    obs = observe(q, reach, action)
    assert np.all((obs.o >= 0) & (obs.o <= 1))
    best = observe(q, reach, Action(int(np.argmax(q[0]))))
    assert best.o[0] == 1.0
    worst = observe(q, reach, Action(int(np.argmin(q[0]))))
    spread = q[0].max() - q[0].min()
    assert worst.o[0] == (1.0 if spread <= 1e-9 * max(1.0, np.abs(q[0]).max()) else 0.0)


@given(gains, action_index)
def test_stay_is_always_consistent_when_reachable(q: np.ndarray, index: int) -> None:
    action = Action(index % q.shape[1])
    assert observe(q, np.array([True, True]), Action.STAY).consistent.all()
    obs = observe(q, np.array([True, True]), action)
    assert np.array_equal(
        obs.consistent,
        q[:, int(action)] >= q[:, int(Action.STAY)] - 1e-9 * np.maximum(1.0, np.abs(q).max(axis=1)),
    )


def test_degenerate_cases() -> None:
    flat = np.full((1, 7), -3.0)
    obs = observe(flat, np.array([True]), Action.UP)
    assert obs.o[0] == 1.0 and obs.consistent[0]
    unreachable = observe(flat, np.array([False]), Action.STAY)
    assert unreachable.o[0] == 0.0 and not unreachable.consistent[0]


def test_standing_on_goal() -> None:
    lay = layout_from_rows(["#.#", "..."], {"g": (1, 1)})  # goal in an alcove, exit south
    tables = build_policy(lay, ModelParams())
    s = lay.state_of(1, 1, 6)
    # stay, turns and a move into the alcove's walls (its slips are walls too) keep the goal
    for a in (Action.STAY, Action.TURN_CW, Action.TURN_CCW, Action.UP):
        o = observe_state(tables.q, tables.reachable, s, a)
        assert o.o[0] == pytest.approx(1.0) and o.consistent[0]
    # a move into a wall whose slip can leave the goal scores in between
    side = observe_state(tables.q, tables.reachable, s, Action.LEFT)
    assert 0.0 < side.o[0] < 1.0 and not side.consistent[0]
    leave = observe_state(tables.q, tables.reachable, s, Action.DOWN)
    assert leave.o[0] == 0.0 and not leave.consistent[0]


@settings(max_examples=10, deadline=None)
@given(small_layouts(max_w=4, max_h=4, max_goals=2))
def test_observations_match_reference(lay: Layout) -> None:
    params = ModelParams(gamma=0.95, eta=1e-10)
    tables = build_policy(lay, params)
    _, q, _ = ref.solve(lay, params)
    best, worst = optimal_actions(tables.q)
    for g, gid in enumerate(lay.goal_ids):
        for s in range(lay.n_states):
            st_ = lay.state_tuple(s)
            gains = [q[(gid, st_, a)] for a in ref.ACTIONS]
            if not tables.reachable[g, s // 8] or max(gains) - min(gains) < 1e-6:
                continue
            assert gains[best[g, s]] == pytest.approx(max(gains), abs=1e-7)
            assert gains[worst[g, s]] == pytest.approx(min(gains), abs=1e-7)
            for a, name in enumerate(ref.ACTIONS):
                o = observe_state(tables.q, tables.reachable, s, Action(a)).o[g]
                assert o == pytest.approx(ref.observation(q, gid, st_, name), abs=1e-6)
