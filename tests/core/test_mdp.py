import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.core import reference as ref
from shared.core.actions import N_ACTIONS, Action, slip_matrix
from shared.core.layout import Layout
from shared.core.mdp import (
    goal_orientations,
    goal_state_mask,
    next_state_table,
    rewards,
    unreachable_states,
    value_iteration,
)
from shared.core.params import ModelParams
from shared.core.policy import build_policy
from tests.helpers import layout_from_rows, small_layouts


def test_slip_matrix_is_the_papers() -> None:
    t = slip_matrix(0.1, 4)
    assert np.allclose(t.sum(axis=1), 1.0)
    assert t[Action.UP].tolist() == pytest.approx([0.8, 0, 0.1, 0.1, 0, 0, 0])
    assert t[Action.RIGHT].tolist() == pytest.approx([0.1, 0.1, 0, 0.8, 0, 0, 0])
    assert t[Action.TURN_CW].tolist() == pytest.approx([0, 0, 0, 0, 0.9, 0, 0.1])
    assert t[Action.STAY].tolist() == [0, 0, 0, 0, 0, 0, 1]
    with pytest.raises(ValueError):
        slip_matrix(0.6, 4)


@settings(max_examples=40, deadline=None)
@given(small_layouts(), st.sampled_from([4, 8]))
def test_successor_table_matches_reference(lay: Layout, conn: int) -> None:
    nxt = next_state_table(lay, conn)
    assert nxt.shape == (lay.n_states, len(ref.actions(conn)))
    for s in range(lay.n_states):
        for a, name in enumerate(ref.actions(conn)):
            expect = ref.realise(lay, lay.state_tuple(s), name)
            assert lay.state_tuple(int(nxt[s, a])) == expect


def test_blocked_moves_put_their_mass_on_stay() -> None:
    lay = layout_from_rows(["#.#", "..."], {"g": (0, 0)})
    row = ref.transitions(lay, 0.1, (1, 1, 2), "up")  # up is off the map, laterals are racks
    assert row == {(1, 1, 2): pytest.approx(1.0)}
    row = ref.transitions(lay, 0.1, (1, 0, 2), "left")  # slips: up free, down off the map
    assert row[(0, 0, 2)] == pytest.approx(0.8)
    assert row[(1, 1, 2)] == pytest.approx(0.1)
    assert row[(1, 0, 2)] == pytest.approx(0.1)


@settings(max_examples=15, deadline=None)
@given(small_layouts(max_w=5, max_h=4, max_goals=2), st.sampled_from([4, 8]))
def test_value_iteration_matches_reference(lay: Layout, conn: int) -> None:
    params = ModelParams(gamma=0.95, eta=1e-9, connectivity=conn)
    tables = build_policy(lay, params)
    assert tables.q.shape == (len(lay.goals), lay.n_states, len(ref.actions(conn)))
    v, q, _ = ref.solve(lay, params)
    for g, gid in enumerate(lay.goal_ids):
        for s in range(lay.n_states):
            st = lay.state_tuple(s)
            assert tables.v[g, s] == pytest.approx(v[(gid, st)], abs=1e-6)
            for a, name in enumerate(ref.actions(conn)):
                assert tables.q[g, s, a] == pytest.approx(q[(gid, st, name)], abs=1e-6)


def test_default_build_matches_reference_iteration_count() -> None:
    lay = layout_from_rows(["....", ".##.", "...."], {"a": (0, 0), "b": (3, 2)})
    params = ModelParams()
    tables = build_policy(lay, params)
    v, _, iterations = ref.solve(lay, params)
    assert tables.iterations == iterations
    diff = max(
        abs(tables.v[g, s] - v[(gid, lay.state_tuple(s))])
        for g, gid in enumerate(lay.goal_ids)
        for s in range(lay.n_states)
    )
    assert diff < 1e-9


def test_stop_rule_is_the_summed_absolute_change() -> None:
    lay = layout_from_rows(["......", ".####.", "......"], {"a": (0, 0), "b": (5, 2)})
    params = ModelParams()
    theta = goal_orientations(lay, params)
    r = rewards(lay, params, theta)
    nxt, term = next_state_table(lay, 4), goal_state_mask(lay)
    slip = slip_matrix(params.slip_eps, 4)
    result = value_iteration(nxt, slip, r, term, params)
    assert result.residual < params.eta
    shorter = ModelParams(max_iterations=result.iterations - 1)
    with pytest.raises(ValueError, match="did not converge"):
        value_iteration(nxt, slip, r, term, shorter)


def test_goal_states_are_terminal_and_rewarded() -> None:
    lay = layout_from_rows(["....."], {"g": (4, 0)})
    params = ModelParams()
    tables = build_policy(lay, params)
    goal = goal_state_mask(lay)
    assert np.all(tables.v[goal] == 0.0)
    r = rewards(lay, params, goal_orientations(lay, params))
    assert np.all(r[goal] == pytest.approx(math.pi))
    assert np.all(r[~goal] < -params.eps_r + 1e-12)
    # standing on the goal, staying or turning keeps the reward; leaving loses it
    s = lay.state_of(4, 0, 4)
    q = tables.q[0, s]
    assert q[Action.STAY] == pytest.approx(math.pi)
    assert q[Action.TURN_CW] == pytest.approx(math.pi)
    assert q[Action.LEFT] < math.pi


def test_unreachable_component_has_closed_form_value() -> None:
    lay = layout_from_rows(["..#.."], {"g": (0, 0)})
    params = ModelParams()
    tables = build_policy(lay, params)
    un = unreachable_states(lay)
    expect = -(params.eps_r + math.pi) / (1 - params.gamma)
    assert np.allclose(tables.v[un], expect)
    v, _, _ = ref.solve(lay, ModelParams(eta=1e-6))
    assert v[("g", (4, 0, 3))] == pytest.approx(expect, rel=1e-6)


def test_q_shape_and_order() -> None:
    lay = layout_from_rows(["...", "..."], {"a": (0, 0), "b": (2, 1), "c": (1, 1)})
    tables = build_policy(lay, ModelParams())
    assert tables.q.shape == (3, lay.n_states, N_ACTIONS)
    assert tables.goal_ids == ("a", "b", "c")
