"""Bayesian inverse planning (``inference = "planning"``) against the slow reference."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.core import reference as ref
from shared.core.actions import Action
from shared.core.intent import IntentModel, advance, apply_step, new_track
from shared.core.inverse import (
    action_likelihoods,
    available_table,
    course_actions,
    course_table,
    gains_course_table,
    keeps_course_table,
    log_normalisers,
    planning_step,
    reset_distribution,
    unknown_table,
)
from shared.core.layout import Layout
from shared.core.motion import Pose, Step
from shared.core.params import COURSE_GATES, HmmParams, ModelParams
from shared.core.policy import build_policy
from tests.helpers import layout_from_rows, small_layouts

LAY = layout_from_rows(["......", ".##...", "......"], {"a": (5, 2), "b": (0, 0)})
TABLES = build_policy(LAY, ModelParams())
PLAN = HmmParams(inference="planning")


def _steps(layout: Layout, draw: st.DrawFn, n_actions: int, n: int) -> list[Step]:
    out = []
    for _ in range(n):
        c = draw(st.integers(0, layout.n_cells - 1))
        x, y = (int(v) for v in layout.cells[c])
        k = draw(st.integers(0, 7))
        names = ref.actions(4 if n_actions == 7 else 8)
        usable = [
            i
            for i, b in enumerate(names)
            if b in ("turn_cw", "turn_ccw", "stay")
            or ref.realise(layout, (x, y, k), b) != (x, y, k)
        ]  # the motion rules never emit a move into a rack
        a = Action(draw(st.sampled_from(usable)))
        out.append(Step(0.0, 0.0, (x, y), k, (x, y), k, a))
    return out


@st.composite
def cases(draw: st.DrawFn) -> tuple[Layout, HmmParams, list[Step], int]:
    layout = draw(small_layouts(max_w=4, max_h=3))
    conn = draw(st.sampled_from((4, 8)))
    p = HmmParams(
        inference="planning",
        rationality=draw(st.floats(0.01, 5.0)),
        turn_rationality=draw(st.floats(0.0, 2.0)),
        course_rationality=draw(st.floats(0.0, 4.0)),
        lapse=draw(st.sampled_from((0.0, 0.05, 0.3, 0.9))),
        course_keeping=draw(st.sampled_from((0.0, 0.5, 0.9))),
        course_slack=draw(st.sampled_from((0.0, 0.5, 3.0))),
        course_gate=draw(st.sampled_from(COURSE_GATES)),
        goal_hazard=draw(st.floats(1e-4, 0.5)),
        prior_unknown=draw(st.floats(0.0, 0.4)),
        prior_irrational=draw(st.floats(0.01, 0.4)),
        stay_holds_belief=draw(st.booleans()),
    )
    steps = _steps(layout, draw, 7 if conn == 4 else 11, draw(st.integers(1, 30)))
    return layout, p, steps, conn


@settings(max_examples=40, deadline=None)
@given(cases())
def test_planning_matches_reference(case: tuple[Layout, HmmParams, list[Step], int]) -> None:
    layout, p, steps, conn = case
    tables = build_policy(layout, ModelParams(connectivity=conn))
    model = IntentModel(layout, tables, p)
    belief = new_track(model).belief
    got = []
    for s in steps:
        est = apply_step(model, belief, s)
        belief = est.belief
        assert est.probabilities.sum() == pytest.approx(1.0)
        assert np.all(est.probabilities >= 0)
        got.append(est.probabilities)
    q = tables.q.tolist()
    reach = tables.reachable.tolist()
    names = ref.actions(conn)
    expect = ref.planning_run(
        layout, q, reach, [((*s.cell, s.heading), names[int(s.action)]) for s in steps], p
    )
    assert np.allclose(np.array(got), np.array(expect), rtol=1e-9, atol=1e-12)


@settings(max_examples=15, deadline=None)
@given(
    st.lists(
        st.tuples(st.integers(0, LAY.n_states - 1), st.integers(0, 6)), min_size=1, max_size=50
    ),
    st.floats(0.05, 20.0),
    st.sampled_from((0.0, 0.1)),
)
def test_thousands_of_steps_stay_finite_and_normalised(
    pairs: list[tuple[int, int]], beta: float, lapse: float
) -> None:
    p = HmmParams(inference="planning", rationality=beta, goal_hazard=1e-3, lapse=lapse)
    model = IntentModel(LAY, TABLES, p)
    belief = new_track(model).belief
    for s, a in (pairs * (3000 // len(pairs) + 1))[:3000]:
        x, y, k = LAY.state_tuple(s)
        if a < 4 and not LAY.is_free(x + (0, 0, -1, 1)[a], y + (1, -1, 0, 0)[a]):
            a = 6
        belief = apply_step(model, belief, Step(0.0, 0.0, (x, y), k, (x, y), k, Action(a))).belief
    assert np.all(np.isfinite(belief.delta)) and np.all(belief.delta > 0)
    assert belief.delta.sum() == pytest.approx(1.0)
    # every state keeps at least its hazard share of prior mass times a positive likelihood
    assert belief.delta[-1] > 0


def test_likelihoods_are_boltzmann_over_available_actions() -> None:
    q = np.array([[0.0, -1.0, -2.0, math.log(2.0), 0.0, 0.0, 0.0]])
    avail = np.array([True, True, False, True, False, False, False])
    course = course_table(7)[0]  # facing east: right scores 1, left -1, up and down 0
    assert course.round(12).tolist() == [0, 0, -1, 1, 0, 0, 0]
    keep = unknown_table(avail[None, :], 2.0)[0]
    assert keep[3] == pytest.approx(math.exp(2.0) / (2.0 + math.exp(2.0)))  # keeps its course
    assert keep[2] == 0.0 and keep.sum() == pytest.approx(1.0)
    log_z = log_normalisers(q[:, None, :], avail[None, :], 1.0)[:, 0]
    lik = action_likelihoods(q[:, 3], log_z, np.array([True]), 1.0, keep[3], 3)
    z = 1.0 + math.exp(-1.0) + 2.0
    assert lik[0] == pytest.approx(2.0 / z)
    assert lik[1] == keep[3]
    assert lik[2] == pytest.approx(1.0 / 3.0)  # irrational: uniform over the 3 available
    lapsed = action_likelihoods(q[:, 3], log_z, np.array([True]), 1.0, keep[3], 3, lapse=0.3)
    assert lapsed[0] == pytest.approx(0.7 * 2.0 / z + 0.3 / 3.0)  # a lapse: any available action
    assert lapsed[1:].tolist() == lik[1:].tolist()  # unknown and irrational do not lapse
    unreachable = action_likelihoods(q[:, 0], log_z, np.array([False]), 1.0, 0.1, 7, lapse=0.3)
    assert unreachable[0] == 0.0 and unreachable[2] == pytest.approx(1 / 7)


def test_a_move_into_a_rack_is_refused() -> None:
    model = IntentModel(LAY, TABLES, PLAN)
    with pytest.raises(ValueError, match="not available"):
        apply_step(model, new_track(model).belief, Step(0, 0, (1, 2), 0, (1, 2), 0, Action.DOWN))


def test_unknown_means_a_place_not_in_the_list() -> None:
    # walking straight on past every goal (away from both) ends with unknown most likely;
    # turning round and round (no progress, no course) ends with irrational
    lay = layout_from_rows(["........................"], {"a": (0, 0), "b": (1, 0)})
    model = IntentModel(lay, build_policy(lay, ModelParams()), PLAN)
    track = new_track(model)
    for i in range(3, 20):
        track, est, _ = advance(model, track, Pose(float(i), 0.5 + i, 0.5, 0.0))
    assert est[-1].most_likely == "unknown"
    for i in range(20, 40):
        track, est, _ = advance(model, track, Pose(float(i), 19.5, 0.5, math.pi * (i % 2)))
    assert est[-1].most_likely == "irrational"


def test_backpointer_is_the_best_predecessor() -> None:
    reset = reset_distribution(3, PLAN)
    h = 0.3
    t = (1 - h) * np.eye(5) + h * reset[None, :]
    belief = np.array([0.7, 0.1, 0.05, 0.1, 0.05])
    step = planning_step(belief, np.ones(5), h, reset)
    assert step.backpointer.tolist() == np.argmax(belief[:, None] * t, axis=0).tolist()


def test_a_walk_to_a_goal_names_it_and_starts_from_the_reset_distribution() -> None:
    model = IntentModel(LAY, TABLES, PLAN)
    track = new_track(model)
    assert np.allclose(track.belief.delta, model.reset)
    est = []
    for i in range(6):
        track, e, rej = advance(model, track, Pose(float(i), 0.5 + i, 2.5, 0.0))
        assert rej is None
        est += e
    assert est[-1].most_likely == "a"
    assert est[-1].emission.sum() == pytest.approx(1.0)


def test_planning_parameters_are_checked() -> None:
    with pytest.raises(ValueError, match="inference"):
        HmmParams(inference="nope")
    with pytest.raises(ValueError, match="goal_hazard"):
        HmmParams(goal_hazard=0.0)
    with pytest.raises(ValueError, match="rationality"):
        HmmParams(rationality=0.0)
    with pytest.raises(ValueError, match="prior"):
        HmmParams(prior_unknown=0.6, prior_irrational=0.5)


def test_a_lapse_keeps_a_detour_from_looking_aimless() -> None:
    # a walk to goal a with one step back: without a lapse the step back costs a factor
    # exp(-beta dQ) against the other hypotheses, and a is lost; with one it costs at most
    # the lapse rate, and a stays first
    lay = layout_from_rows(["............"], {"a": (11, 0), "b": (0, 0)})
    tables = build_policy(lay, ModelParams())
    walk = (
        [(i, Action.RIGHT) for i in range(2, 6)]
        + [(6, Action.LEFT)]
        + [
            (5, Action.RIGHT),
            (6, Action.RIGHT),
        ]
    )
    after = {}
    for lapse in (0.0, 0.1):
        p = HmmParams(inference="planning", rationality=3.0, lapse=lapse)
        model = IntentModel(lay, tables, p)
        belief = new_track(model).belief
        for x, a in walk:
            est = apply_step(model, belief, Step(0, 0, (x, 0), 0, (x, 0), 0, a))
            belief = est.belief
        after[lapse] = est.probabilities
    assert after[0.0][0] < 0.5 and int(np.argmax(after[0.0])) != 0
    assert after[0.1][0] > 0.9


def test_course_keeping_makes_a_straight_run_evidence_of_direction_only() -> None:
    # walking east along an open 3-row floor: goal a lies straight ahead (one best move),
    # goal b ahead and to the north-east (east and north-east both lead to it). Without
    # course keeping every step east favours a (b has two good moves to share its
    # probability between); with it, a step along the heading is what a walker to either goal
    # does, and the two stay close
    lay = layout_from_rows(["." * 14] * 3, {"a": (13, 0), "b": (13, 2)})
    tables = build_policy(lay, ModelParams(connectivity=8))
    ratio = {}
    for rho in (0.0, 0.9):
        p = HmmParams(inference="planning", rationality=2.0, course_keeping=rho, course_slack=1.0)
        model = IntentModel(lay, tables, p)
        belief = new_track(model).belief
        for x in range(0, 4):
            est = apply_step(model, belief, Step(0, 0, (x, 0), 0, (x, 0), 0, Action.RIGHT))
            belief = est.belief
        ratio[rho] = est.probabilities[0] / est.probabilities[1]
    assert ratio[0.0] > 3.0 * ratio[0.9]
    assert ratio[0.9] < 3.0


def test_course_moves_and_keeps_course_table() -> None:
    assert course_actions(11).tolist() == [
        int(a)
        for a in (
            Action.RIGHT,
            Action.UP_RIGHT,
            Action.UP,
            Action.UP_LEFT,
            Action.LEFT,
            Action.DOWN_LEFT,
            Action.DOWN,
            Action.DOWN_RIGHT,
        )
    ]
    assert course_actions(7).tolist() == [3, -1, 0, -1, 2, -1, 1, -1]
    # one state facing east (k = 0) whose moves are up, down, right (left blocked)
    q = np.full((1, 8, 7), -50.0)
    q[0, 0, :] = [-1.0, -5.0, -99.0, -1.4, -0.5, -0.5, -3.0]
    avail = np.zeros((8, 7), dtype=bool)
    avail[0] = [True, True, False, True, True, True, True]
    assert keeps_course_table(q, avail, 0.5)[0, 0]  # right is 0.4 below up, the best move
    assert not keeps_course_table(q, avail, 0.3)[0, 0]
    avail[0, 3] = False  # right blocked: no course to keep
    assert not keeps_course_table(q, avail, 10.0)[0, 0]


@settings(max_examples=60, deadline=None)
@given(small_layouts(max_w=6, max_h=5), st.sampled_from((7, 11)))
def test_gains_course_table_matches_the_reference_distances(layout: Layout, n_actions: int) -> None:
    # the distance gate, state by state, against the reference's own breadth-first and exact
    # (straight, diagonal) octile distances
    gains = gains_course_table(layout, n_actions)
    names = ref.actions(4 if n_actions == 7 else 8)
    course = course_actions(n_actions)
    assert gains.shape == (len(layout.goals), layout.n_states)
    for s in range(layout.n_states):
        x, y = (int(v) for v in layout.cells[s // 8])
        k = s % 8
        ahead = None if course[k] < 0 else names[course[k]]
        usable = ahead is not None and ref.realise(layout, (x, y, k), ahead) != (x, y, k)
        for g in range(len(layout.goals)):
            want = usable and ref.leads_closer(layout, g, (x, y), ahead, n_actions)
            assert bool(gains[g, s]) == want, (s, g)


def test_distance_gate_follows_shortest_paths_where_the_value_gate_follows_the_vision_bias() -> (
    None
):
    # racks in pairs on an open floor; the walker stands at (4, 2) facing east. East is a
    # first move of a shortest path to a (south-east), but the vision-biased tables value
    # another move more than 0.3 above it, so the value gate calls the course lost there and
    # a step east is only Boltzmann evidence; under the distance gate it is what a walker to
    # a does with probability at least rho. A turn there goes against a, whose course still
    # gains, and not against b (north-west), whose course does not
    rows = ["..........", "..##..##..", "..........", "..##..##..", ".........."]
    lay = layout_from_rows(rows, {"a": (9, 0), "b": (0, 4)})
    tables = build_policy(lay, ModelParams(connectivity=8, eps_r=6.0))
    s = lay.state_of(4, 2, 0)
    assert gains_course_table(lay, 11)[:, s].tolist() == [True, False]
    assert not keeps_course_table(tables.q, available_table(lay, 11), 0.3)[0, s]
    rho, lapse = 0.8, 0.2
    east, turn = {}, {}
    for gate in COURSE_GATES:
        p = HmmParams(
            inference="planning",
            course_keeping=rho,
            lapse=lapse,
            course_gate=gate,
            course_slack=0.3,
        )
        model = IntentModel(lay, tables, p)
        east[gate] = model.lookup.likelihood(s, Action.RIGHT).likelihood[0]
        turn[gate] = model.lookup.likelihood(s, Action.TURN_CCW).likelihood[:2]
    assert east["distance"] >= rho * (1.0 - lapse)
    assert east["value"] < rho * (1.0 - lapse)
    assert turn["distance"][0] < turn["value"][0]  # the turn now costs a its course keeping
    assert turn["distance"][1] == turn["value"][1]  # b's course does not gain either way


def test_course_gate_must_be_known() -> None:
    with pytest.raises(ValueError, match="course_gate"):
        HmmParams(course_gate="nearest")
