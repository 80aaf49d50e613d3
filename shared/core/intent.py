"""Online intention recognition: ``advance(model, track, pose) -> (track, estimates)``."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
import numpy.typing as npt

from shared.core.actions import Action, n_actions
from shared.core.hmm import (
    emission_row,
    forward_step,
    hidden_state_names,
    initial_delta,
    phi,
    transition_matrix,
    viterbi_step,
)
from shared.core.inverse import (
    action_likelihoods,
    available_table,
    log_normalisers,
    planning_step,
    reset_distribution,
    unknown_table,
)
from shared.core.layout import N_HEADINGS, Layout
from shared.core.motion import MotionState, Pose, Rejection, Step, ingest_pose
from shared.core.observation import Observation, observe_state
from shared.core.params import HmmParams, ModelParams, TrackingParams
from shared.core.policy import PolicyTables

FloatArray = npt.NDArray[np.float64]
OBSERVATION_MEMO = 1 << 18
"""At most this many memoised observations per model (tens of MB)."""


class StepLookup:
    """What one recognised action means on fixed tables, memoised per ``(state, action)``.

    Pure functions of the tables (the hot path of online tracking), so each is computed once
    per model; at most :data:`OBSERVATION_MEMO` entries are kept of each kind. One per
    :class:`IntentModel`, which creates it.
    """

    def __init__(self, layout: Layout, tables: PolicyTables, hmm: HmmParams) -> None:
        self._layout, self._tables, self._hmm = layout, tables, hmm
        self._observations: dict[tuple[int, int], Observation] = {}
        self._likelihoods: dict[tuple[int, int], tuple[Observation, FloatArray, FloatArray]] = {}

    def observation(self, state: int, action: Action) -> Observation:
        """:func:`observe_state` of the tables."""
        key = (state, int(action))
        memo = self._observations
        obs = memo.get(key)
        if obs is None:
            obs = observe_state(self._tables.q, self._tables.reachable, state, action)
            if len(memo) < OBSERVATION_MEMO:
                memo[key] = obs
        return obs

    @cached_property
    def _planning(self) -> dict[str, npt.NDArray[np.generic]]:
        """The planning mode's per-state tables, built on first use."""
        q, p = self._tables.q, self._hmm
        avail = available_table(self._layout, n_actions(self._tables.params.connectivity))
        return {
            "n_available": avail.sum(axis=1),
            "unknown": unknown_table(avail, p.course_rationality),
            "log_z": log_normalisers(q, avail, p.rationality),
            "log_z_turn": log_normalisers(q, avail, p.turn_rationality),
        }

    def likelihood(self, state: int, action: Action) -> tuple[Observation, FloatArray, FloatArray]:
        """:func:`~shared.core.inverse.action_likelihoods` of the tables, with the observation
        (one look-up per step in the planning mode).

        Returns:
            ``(observation, likelihood, shown)``: :meth:`observation`, the ``(N+2,)``
            likelihoods and the same normalised to sum 1.

        Raises:
            ValueError: when the action cannot be carried out in the state (a move into a
                rack).
        """
        key = (state, int(action))
        memo = self._likelihoods
        got = memo.get(key)
        if got is None:
            tabs, p, a, tables = self._planning, self._hmm, int(action), self._tables
            unknown = float(tabs["unknown"][state, a])
            if not unknown > 0.0:
                raise ValueError(f"action {action.wire_name} is not available in state {state}")
            turn = action in (Action.TURN_CW, Action.TURN_CCW)
            row = action_likelihoods(
                tables.q[:, state, a],
                tabs["log_z_turn" if turn else "log_z"][:, state],  # type: ignore[arg-type]
                tables.reachable[:, state // N_HEADINGS],
                p.turn_rationality if turn else p.rationality,
                unknown,
                int(tabs["n_available"][state]),
            )
            obs = observe_state(tables.q, tables.reachable, state, action)
            got = (obs, row, row / row.sum())
            if len(memo) < OBSERVATION_MEMO:
                memo[key] = got
        return got


@dataclass(frozen=True, eq=False)
class IntentModel:
    """Everything fixed while tracking on one layout.

    Attributes:
        layout: The active layout.
        tables: Its policy tables (same goals, same order).
        hmm: HMM constants.
        tracking: Pose-to-action rules.
        transition: ``(N+2, N+2)`` HMM transition matrix (derived).
        reset: ``(N+2,)`` reset distribution of the ``"planning"`` mode (derived; also its
            initial belief).
        lookup: The per-``(state, action)`` results of the tables, memoised (derived: one
            per model, so a model made with ``dataclasses.replace`` starts a memo of its own).
    """

    layout: Layout
    tables: PolicyTables
    hmm: HmmParams = field(default_factory=HmmParams)
    tracking: TrackingParams = field(default_factory=TrackingParams)
    transition: FloatArray = field(init=False, repr=False)
    reset: FloatArray = field(init=False, repr=False)
    lookup: StepLookup = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.tables.goal_ids != self.layout.goal_ids:
            raise ValueError(
                f"tables are for goals {self.tables.goal_ids}, layout has {self.layout.goal_ids}"
            )
        if self.tables.n_states != self.layout.n_states:
            raise ValueError(
                f"tables have {self.tables.n_states} states, layout has {self.layout.n_states}"
            )
        t = transition_matrix(len(self.layout.goals), self.hmm)
        t.setflags(write=False)
        object.__setattr__(self, "transition", t)
        r = reset_distribution(len(self.layout.goals), self.hmm)
        r.setflags(write=False)
        object.__setattr__(self, "reset", r)
        object.__setattr__(self, "lookup", StepLookup(self.layout, self.tables, self.hmm))

    @property
    def params(self) -> ModelParams:
        """The model parameters the tables were built with."""
        return self.tables.params

    @property
    def connectivity(self) -> int:
        """Move connectivity of the model: 4 (seven actions, the paper) or 8 (eleven)."""
        return self.tables.params.connectivity

    @property
    def state_names(self) -> tuple[str, ...]:
        """Hidden-state names: goals, ``unknown``, ``irrational``."""
        return hidden_state_names(self.layout.goal_ids)


@dataclass(frozen=True, eq=False)
class Belief:
    """A worker's HMM belief.

    Attributes:
        delta: ``(N+2,)`` normalised Viterbi scores (the desire estimate).
        recent: The last ``<= window`` observation vectors, oldest first, each ``(N,)``.
        step: HMM steps taken so far.
    """

    delta: FloatArray
    recent: tuple[FloatArray, ...] = ()
    step: int = 0


def initial_belief(n_goals: int) -> Belief:
    """All mass on ``unknown``, no observations."""
    return Belief(delta=initial_delta(n_goals))


@dataclass(frozen=True, eq=False)
class Track:
    """One worker: motion state plus belief."""

    motion: MotionState
    belief: Belief


def new_track(model: IntentModel) -> Track:
    """A worker never seen before (belief: all mass on ``unknown``; the reset distribution
    under ``inference = "planning"``)."""
    if model.hmm.inference == "planning":
        return Track(motion=MotionState(), belief=Belief(delta=model.reset.copy()))
    return Track(motion=MotionState(), belief=initial_belief(len(model.layout.goals)))


@dataclass(frozen=True, eq=False)
class Estimate:
    """The result of one HMM step.

    Attributes:
        step: 1-based step number of this worker.
        motion: The recognised action and the states around it.
        observation: ``(N,)`` the observation vector ``O``.
        consistent: ``(N,)`` consistency with each hypothesis.
        phi: Mean-of-recent maximum used by the emission row.
        emission: ``(N+2,)`` the emission row ``B'``.
        probabilities: ``(N+2,)`` the desire estimate (normalised ``delta``).
        backpointer: ``(N+2,)`` Viterbi backpointers of this step.
        most_likely: Name of the most probable hidden state now.
    """

    step: int
    motion: Step
    observation: FloatArray
    consistent: npt.NDArray[np.bool_]
    phi: float
    emission: FloatArray
    probabilities: FloatArray
    backpointer: npt.NDArray[np.int64]
    most_likely: str


def update_belief(
    model: IntentModel,
    belief: Belief,
    o: FloatArray,
    likelihood: tuple[FloatArray, FloatArray] | None = None,
) -> tuple[Belief, float, FloatArray, npt.NDArray[np.int64]]:
    """One HMM step on observation vector ``o`` ``(N,)``.

    Args:
        likelihood: The action's :func:`likelihood_of` (raw and normalised); required
            under ``inference = "planning"``, which uses them instead of the emission row.

    Returns:
        ``(belief, phi, emission, backpointer)``; under ``"planning"`` the emission is the
        likelihood row normalised to sum 1 (for display).
    """
    recent = (*belief.recent, o)[-model.hmm.window :]
    phi_value = phi(recent)
    if model.hmm.inference == "planning":
        if likelihood is None:
            raise ValueError("the planning mode needs the action's likelihoods")
        lik, shown = likelihood
        post, back = planning_step(belief.delta, lik, model.hmm.goal_hazard, model.reset)
        return Belief(delta=post, recent=recent, step=belief.step + 1), phi_value, shown, back
    emission = emission_row(o, phi_value, model.hmm)
    step = forward_step if model.hmm.inference == "forward" else viterbi_step
    vs = step(belief.delta, model.transition, emission)
    return (
        Belief(delta=vs.delta, recent=recent, step=belief.step + 1),
        phi_value,
        emission,
        vs.backpointer,
    )


def observation_of(model: IntentModel, state: int, action: Action) -> Observation:
    """:func:`observe_state` of the model's tables, memoised per ``(state, action)``
    (:meth:`StepLookup.observation`)."""
    return model.lookup.observation(state, action)


def likelihood_of(
    model: IntentModel, state: int, action: Action
) -> tuple[Observation, FloatArray, FloatArray]:
    """:func:`~shared.core.inverse.action_likelihoods` of the model's tables, memoised per
    ``(state, action)`` with the observation (:meth:`StepLookup.likelihood`)."""
    return model.lookup.likelihood(state, action)


def hold_belief(
    model: IntentModel, belief: Belief, o: FloatArray
) -> tuple[Belief, float, FloatArray, npt.NDArray[np.int64]]:
    """A step that is not evidence (``HmmParams.stay_holds_belief``): the same ``delta`` and
    ``phi`` window, the step counted; the emission row is uniform and every state is its own
    predecessor.

    Returns:
        ``(belief, phi, emission, backpointer)`` like :func:`update_belief`; ``phi`` is that of
        the window with ``o`` appended (for display only; the window is not changed).
    """
    n = belief.delta.shape[0]
    phi_value = phi((*belief.recent, o)[-model.hmm.window :])
    return (
        Belief(delta=belief.delta.copy(), recent=belief.recent, step=belief.step + 1),
        phi_value,
        np.full(n, 1.0 / n),
        np.arange(n, dtype=np.int64),
    )


def apply_step(model: IntentModel, belief: Belief, motion_step: Step) -> tuple[Belief, Estimate]:
    """Observe one recognised action and update the belief (a ``stay`` leaves it unchanged
    when ``model.hmm.stay_holds_belief`` is set)."""
    state = model.layout.state_of(*motion_step.cell, motion_step.heading)
    lik: tuple[FloatArray, FloatArray] | None = None
    if model.hmm.inference == "planning":
        obs, *rows = likelihood_of(model, state, motion_step.action)
        lik = (rows[0], rows[1])
    else:
        obs = observation_of(model, state, motion_step.action)
    if model.hmm.stay_holds_belief and motion_step.action is Action.STAY:
        new_belief, phi_value, emission, back = hold_belief(model, belief, obs.o)
    else:
        new_belief, phi_value, emission, back = update_belief(model, belief, obs.o, lik)
    names = model.state_names
    return new_belief, Estimate(
        step=new_belief.step,
        motion=motion_step,
        observation=obs.o,
        consistent=obs.consistent,
        phi=phi_value,
        emission=emission,
        probabilities=new_belief.delta,
        backpointer=back,
        most_likely=names[int(np.argmax(new_belief.delta))],
    )


def advance(
    model: IntentModel, track: Track, pose: Pose
) -> tuple[Track, list[Estimate], Rejection | None]:
    """Feed one pose sample of a worker.

    Returns:
        ``(track, estimates, rejection)``: one estimate per recognised action, in order. On
        rejection the track is returned unchanged.
    """
    motion, steps, rejection = ingest_pose(
        model.layout, model.tracking, track.motion, pose, model.connectivity
    )
    if rejection is not None:
        return track, [], rejection
    belief = track.belief
    estimates: list[Estimate] = []
    for s in steps:
        belief, est = apply_step(model, belief, s)
        estimates.append(est)
    return replace(track, motion=motion, belief=belief), estimates, None
