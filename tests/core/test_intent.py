import math

import numpy as np
import pytest

from shared.core.intent import Estimate, IntentModel, advance, likelihood_of, new_track
from shared.core.motion import Pose
from shared.core.params import HmmParams, ModelParams
from shared.core.policy import build_policy
from tests.helpers import layout_from_rows

LAY = layout_from_rows(["......", ".##...", "......"], {"a": (5, 2), "b": (0, 0)})


@pytest.fixture(scope="module")
def model() -> IntentModel:
    return IntentModel(LAY, build_policy(LAY, ModelParams()))


def test_advance_emits_one_estimate_per_action(model: IntentModel) -> None:
    track = new_track(model)
    track, est, rej = advance(model, track, Pose(0.0, 0.5, 2.5, 0.0))
    assert est == [] and rej is None
    track, est, rej = advance(model, track, Pose(1.0, 2.5, 2.5, 0.0))  # two cells east
    assert rej is None
    assert [e.step for e in est] == [1, 2]
    assert [e.motion.action.wire_name for e in est] == ["right", "right"]
    for e in est:
        assert e.probabilities.sum() == pytest.approx(1.0)
        assert e.observation.shape == (2,) and e.consistent.shape == (2,)
    assert est[-1].most_likely in model.state_names
    assert track.belief.step == 2 and len(track.belief.recent) == 2


def test_rejected_pose_leaves_track_unchanged(model: IntentModel) -> None:
    track, _, _ = advance(model, new_track(model), Pose(0.0, 0.5, 2.5, 0.0))
    again, est, rej = advance(model, track, Pose(1.0, 1.5, 1.5, 0.0))
    assert rej is not None and rej.code == "in_rack"
    assert again is track and est == []


def test_window_is_bounded(model: IntentModel) -> None:
    track = new_track(model)
    for i in range(6):
        track, _, _ = advance(model, track, Pose(float(i), 0.5 + i % 2, 2.5, 0.0))
    assert len(track.belief.recent) == model.hmm.window


def test_model_checks_tables_match_layout() -> None:
    other = layout_from_rows(["......", ".##...", "......"], {"a": (5, 2)})
    with pytest.raises(ValueError, match="tables are for goals"):
        IntentModel(other, build_policy(LAY, ModelParams()))


def test_estimates_are_deterministic(model: IntentModel) -> None:
    poses = [Pose(float(i), 0.5 + i, 2.5, 0.0) for i in range(5)]

    def run() -> list[np.ndarray]:
        track, out = new_track(model), []
        for p in poses:
            track, est, _ = advance(model, track, p)
            out += [e.probabilities for e in est]
        return out

    assert all(np.array_equal(a, b) for a, b in zip(run(), run(), strict=True))


def _pause_walk() -> list[Pose]:
    # east two cells, stand 3 s (three stays), east one more cell
    xs = [0.5, 1.5, 2.5, 2.5, 2.5, 2.5, 3.5]
    return [Pose(float(i), x, 2.5, 0.0) for i, x in enumerate(xs)]


def _run(model: IntentModel) -> list[tuple[str, np.ndarray]]:
    track = new_track(model)
    out = []
    for pose in _pause_walk():
        track, est, _ = advance(model, track, pose)
        out += [(e.motion.action.wire_name, e.probabilities) for e in est]
    return out


def test_stay_holds_belief_makes_a_pause_no_evidence(model: IntentModel) -> None:
    held = IntentModel(model.layout, model.tables, HmmParams(stay_holds_belief=True))
    paper, hold = _run(model), _run(held)
    actions = ["right", "right", "stay", "stay", "stay", "right"]
    assert [a for a, _ in paper] == [a for a, _ in hold] == actions
    for (_, p), (_, h) in zip(paper[:2], hold[:2], strict=True):
        assert np.array_equal(p, h)  # identical before the pause
    for _, h in hold[2:5]:
        assert np.array_equal(h, hold[1][1])  # the pause changes nothing
    assert not np.allclose(paper[4][1], paper[1][1])  # in the paper's model it does
    track = new_track(held)
    for pose in _pause_walk()[:6]:
        track, est, _ = advance(held, track, pose)
    assert track.belief.step == 5 and len(track.belief.recent) == 2  # stays not in the window
    assert est[-1].emission == pytest.approx(np.full(4, 0.25))
    assert est[-1].backpointer.tolist() == [0, 1, 2, 3]


def test_forward_inference_equals_the_forward_filter_baseline(model: IntentModel) -> None:
    from shared.evaluation.baselines import forward_filter

    fwd = IntentModel(LAY, model.tables, HmmParams(inference="forward"))
    walk = [
        Pose(0.0, 0.5, 2.5, 0.0),
        Pose(1.0, 2.5, 2.5, 0.0),
        Pose(2.0, 3.5, 2.5, 0.0),
        Pose(3.0, 3.5, 1.5, None),
        Pose(4.0, 3.5, 0.5, None),
        Pose(6.0, 3.5, 0.5, None),
    ]
    track, viterbi_track = new_track(fwd), new_track(model)
    ests, vit = [], []
    for pose in walk:
        track, e, _ = advance(fwd, track, pose)
        viterbi_track, v, _ = advance(model, viterbi_track, pose)
        ests += e
        vit += v
    assert len(ests) >= 4
    want = forward_filter(np.array([e.observation for e in ests]), HmmParams())
    assert np.array_equal(np.array([e.probabilities for e in ests]), want)  # the same update
    # same observations, different inference: the probabilities differ somewhere
    assert [e.observation.tolist() for e in ests] == [v.observation.tolist() for v in vit]
    assert not np.allclose([e.probabilities for e in ests], [v.probabilities for v in vit])


def test_a_replaced_model_looks_up_its_own_tables(model: IntentModel) -> None:
    """The observation memo belongs to one model: a model made with ``dataclasses.replace``
    (other tables, other HMM constants) never answers from the old model's entries."""
    from dataclasses import replace

    from shared.core.actions import Action
    from shared.core.intent import likelihood_of, observation_of
    from shared.core.observation import observe_state

    state = LAY.state_of(2, 0, 0)
    first = observation_of(model, state, Action.RIGHT).o.copy()
    flipped = replace(model.tables, q=-model.tables.q)
    other = replace(model, tables=flipped)
    assert other.lookup is not model.lookup
    want = observe_state(flipped.q, flipped.reachable, state, Action.RIGHT).o
    assert np.array_equal(observation_of(other, state, Action.RIGHT).o, want)
    assert np.array_equal(observation_of(model, state, Action.RIGHT).o, first)
    planning = replace(model, hmm=HmmParams(inference="planning"))
    assert likelihood_of(planning, state, Action.RIGHT)[1].shape == (len(LAY.goals) + 2,)


def test_the_model_carries_the_parameters_of_its_tables() -> None:
    from dataclasses import replace

    c8 = ModelParams(connectivity=8)
    tables = build_policy(LAY, c8)
    model = IntentModel(LAY, tables)
    assert model.params == c8 and model.connectivity == 8
    with pytest.raises(ValueError, match="needs 7 actions"):
        replace(tables, params=ModelParams())


def test_outcomes_pair_each_estimate_with_its_track_and_mark_the_last(model: IntentModel) -> None:
    result = advance(model, advance(model, new_track(model), WALK[0]).track, WALK[1])
    assert result.rejection is None and len(result.estimates) == 2
    outcomes = result.outcomes()
    assert [o.estimate for o in outcomes] == result.estimates
    assert [o.resumable for o in outcomes] == [False, True]
    for o in outcomes:
        assert o.track.motion == result.track.motion  # the state after the whole pose
        assert o.track.belief is o.estimate.belief
        assert np.array_equal(o.track.belief.delta, o.estimate.probabilities)
    assert [o.track.belief.step for o in outcomes] == [1, 2]
    assert outcomes[-1].track.belief is result.track.belief
    rejected = advance(model, result.track, Pose(1.5, 1.5, 1.5, 0.0))  # cell (1, 1): a rack
    assert rejected.rejection is not None and rejected.rejection.code == "in_rack"
    assert rejected.track is result.track and rejected.estimates == []
    assert rejected.outcomes() == []


WALK = [
    Pose(0.0, 0.5, 2.5, 0.0),
    Pose(1.0, 2.5, 2.5, 0.0),
    Pose(2.0, 3.5, 2.5, 0.0),
    Pose(3.0, 3.5, 1.5, None),
    Pose(4.0, 3.5, 0.5, None),
    Pose(6.0, 3.5, 0.5, None),
]


def _unnormalised_log_mass(model: IntentModel, ests: list[Estimate]) -> float:
    """``log`` of the total mass of the unnormalised recursion over the same rows (for the
    forward and planning modes: the log-likelihood of the walk)."""
    alpha = new_track(model).belief.delta.copy()
    log_scale = 0.0
    h = model.hmm.goal_hazard
    for e in ests:
        if model.hmm.inference == "planning":
            state = model.layout.state_of(*e.motion.cell, e.motion.heading)
            lik = likelihood_of(model, state, e.motion.action).likelihood
            alpha = (alpha * (1 - h) + h * model.reset * alpha.sum()) * lik
        else:
            alpha = (alpha @ model.transition) * e.emission
        scale = alpha.sum()  # rescaled to stay finite; the scale is kept in log_scale
        log_scale += math.log(scale)
        alpha = alpha / scale
    return log_scale


@pytest.mark.parametrize("inference", ["forward", "planning"])
def test_log_normalisers_add_up_to_the_log_likelihood(model: IntentModel, inference: str) -> None:
    m = IntentModel(LAY, model.tables, HmmParams(inference=inference))
    track, ests = new_track(m), []
    for pose in WALK:
        track, e, _ = advance(m, track, pose)
        ests += e
    assert len(ests) >= 4
    assert all(e.log_normaliser < 0.0 for e in ests)  # each row is spread over the states
    total = sum(e.log_normaliser for e in ests)
    assert total == pytest.approx(_unnormalised_log_mass(m, ests), rel=1e-12)


def test_a_held_step_weighs_nothing(model: IntentModel) -> None:
    held = IntentModel(model.layout, model.tables, HmmParams(stay_holds_belief=True))
    track, ests = new_track(held), []
    for pose in _pause_walk():
        track, e, _ = advance(held, track, pose)
        ests += e
    stays = [e for e in ests if e.motion.action.wire_name == "stay"]
    assert len(stays) == 3 and all(e.log_normaliser == 0.0 for e in stays)
    assert all(e.log_normaliser < 0.0 for e in ests if e not in stays)
