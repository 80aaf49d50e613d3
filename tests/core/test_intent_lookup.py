"""What the online step precomputes per model: state indices, the goal-directed emission row,
the hidden-state names, the pose rules; and the records it makes without their constructors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from shared.core.actions import Action
from shared.core.hmm import emission_row, hidden_state_names
from shared.core.intent import (
    Belief,
    IntentModel,
    Track,
    _belief,
    _track,
    advance,
    new_track,
    observation_of,
)
from shared.core.layout import N_HEADINGS
from shared.core.motion import MotionState, Pose
from shared.core.params import HmmParams, ModelParams
from shared.core.policy import build_policy
from tests.helpers import layout_from_rows

LAY = layout_from_rows(["......", ".##...", "......"], {"a": (5, 2), "b": (0, 0)})


@pytest.fixture(scope="module")
def model() -> IntentModel:
    return IntentModel(LAY, build_policy(LAY, ModelParams()))


def test_state_of_is_the_layouts(model: IntentModel) -> None:
    for x in range(-1, LAY.width + 1):
        for y in range(-1, LAY.height + 1):
            for k in (-1, 0, 7, 8):
                try:
                    want: int | str = LAY.state_of(x, y, k)
                except ValueError as exc:
                    want = str(exc)
                try:
                    got: int | str = model.lookup.state_of((x, y), k)
                except ValueError as exc:
                    got = str(exc)
                assert got == want and type(got) is type(want)


def test_the_emission_row_is_memoised_only_where_it_does_not_depend_on_phi(
    model: IntentModel,
) -> None:
    hmm, lookup = model.hmm, model.lookup
    state = LAY.state_of(2, 0, 0)
    o = observation_of(model, state, Action.RIGHT).o
    high = hmm.phi_threshold + 0.1
    row = lookup.emission(state, Action.RIGHT, o, high)
    assert np.array_equal(row, emission_row(o, high, hmm)) and not row.flags.writeable
    assert lookup.emission(state, Action.RIGHT, o, 0.99) is row  # the same row, kept
    for low in (hmm.phi_threshold, 0.1):
        got = lookup.emission(state, Action.RIGHT, o, low)
        assert got is not row and np.array_equal(got, emission_row(o, low, hmm))


def test_the_derived_fields_follow_a_replaced_model(model: IntentModel) -> None:
    assert (
        model.state_names == hidden_state_names(LAY.goal_ids) == ("a", "b", "unknown", "irrational")
    )
    assert model.rules.layout is LAY and model.rules.connectivity == 4
    other = dataclasses.replace(model, hmm=HmmParams(window=5))
    assert other.rules is not model.rules and other.lookup is not model.lookup
    assert other.state_names == model.state_names


def test_records_made_without_the_constructor_are_the_records() -> None:
    motion, delta = MotionState((1, 2), 3), np.array([0.5, 0.5])
    track = _track(motion, Belief(delta))
    assert type(track) is Track and track.motion is motion and track.belief.delta is delta
    belief = _belief(delta, (delta,), 4)
    assert type(belief) is Belief and (belief.recent, belief.step) == ((delta,), 4)
    with pytest.raises(dataclasses.FrozenInstanceError):
        track.motion = motion  # type: ignore[misc]
    assert [f.name for f in dataclasses.fields(track)] == ["motion", "belief"]


def test_an_estimate_is_a_whole_record(model: IntentModel) -> None:
    track = advance(model, new_track(model), Pose(0.0, 0.5, 2.5, 0.0)).track
    track, estimates, _ = advance(model, track, Pose(1.0, 1.5, 2.5, 0.0))
    (est,) = estimates
    values = {f.name: getattr(est, f.name) for f in dataclasses.fields(est)}
    assert values["step"] == 1 and values["most_likely"] in model.state_names
    assert dataclasses.replace(est, step=9).step == 9
    assert est.probabilities is est.belief.delta is track.belief.delta
    assert est.belief.step == 1 and len(est.belief.recent) == 1
    assert model.lookup.state_of(est.motion.cell, est.motion.heading) < LAY.n_cells * N_HEADINGS


def test_prepare_builds_the_planning_tables_once_and_nothing_in_the_other_modes() -> None:
    tables = build_policy(LAY, ModelParams())
    paper = IntentModel(LAY, tables)
    paper.lookup.prepare()
    assert "_planning" not in vars(paper.lookup)
    planning = IntentModel(LAY, tables, HmmParams(inference="planning", course_keeping=0.5))
    planning.lookup.prepare()
    built = vars(planning.lookup)["_planning"]
    planning.lookup.prepare()
    assert vars(planning.lookup)["_planning"] is built  # not rebuilt
    # the prepared tables are the ones the first step uses
    row = planning.lookup.likelihood(LAY.state_of(0, 0, 0), Action.RIGHT).likelihood
    assert vars(planning.lookup)["_planning"] is built and row.shape == (4,)
