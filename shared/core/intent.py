"""Online intention recognition: ``advance(model, track, pose) -> Advance``.

One step API for every caller (the tracker, ``replay``, the evaluation and the tests):
:func:`advance` feeds one pose and returns an :class:`Advance` (the new track, one
:class:`Estimate` per recognised action, or the rejection), and :meth:`Advance.outcomes` gives
each estimate with the worker's track after it, the last one marked resumable. Below it,
:func:`apply_step` takes one recognised action and :func:`update_belief` / :func:`hold_belief`
one observation, each returning a named record (:class:`BeliefStep`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from shared.core.actions import Action
from shared.core.hmm import (
    HmmStep,
    emission_row,
    forward_step,
    hidden_state_names,
    initial_delta,
    phi,
    transition_matrix,
    viterbi_step,
)
from shared.core.inverse import planning_step, reset_distribution
from shared.core.layout import Layout
from shared.core.lookup import ActionLikelihood, StepLookup
from shared.core.motion import MotionRules, MotionState, Pose, Rejection, Step, ingest, motion_rules
from shared.core.observation import Observation
from shared.core.params import HmmParams, ModelParams, TrackingParams
from shared.core.policy import PolicyTables

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class BeliefModel:
    """The desire HMM alone (no layout, no tables): everything a belief update reads.

    Attributes:
        n_goals: Number of goals ``N``.
        hmm: HMM constants.
        transition: ``(N+2, N+2)`` HMM transition matrix (derived).
        reset: ``(N+2,)`` reset distribution of the ``"planning"`` mode (derived; also its
            initial belief).
    """

    n_goals: int
    hmm: HmmParams = field(default_factory=HmmParams)
    transition: FloatArray = field(init=False, repr=False)
    reset: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        t = transition_matrix(self.n_goals, self.hmm)
        t.setflags(write=False)
        object.__setattr__(self, "transition", t)
        r = reset_distribution(self.n_goals, self.hmm)
        r.setflags(write=False)
        object.__setattr__(self, "reset", r)


@dataclass(frozen=True, eq=False)
class IntentModel:
    """Everything fixed while tracking on one layout.

    Attributes:
        layout: The active layout.
        tables: Its policy tables (same goals, same order).
        hmm: HMM constants.
        tracking: Pose-to-action rules.
        beliefs: The desire HMM of the layout's goals under ``hmm`` (derived).
        lookup: The per-``(state, action)`` results of the tables, memoised (derived: one
            per model, so a model made with ``dataclasses.replace`` starts a memo of its own).
        rules: The pose-to-action rules of the layout, ``tracking`` and the tables'
            connectivity (derived).
        state_names: Hidden-state names: goals, ``unknown``, ``irrational`` (derived).
    """

    layout: Layout
    tables: PolicyTables
    hmm: HmmParams = field(default_factory=HmmParams)
    tracking: TrackingParams = field(default_factory=TrackingParams)
    beliefs: BeliefModel = field(init=False, repr=False)
    lookup: StepLookup = field(init=False, repr=False, compare=False)
    rules: MotionRules = field(init=False, repr=False, compare=False)
    state_names: tuple[str, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.tables.goal_ids != self.layout.goal_ids:
            raise ValueError(
                f"tables are for goals {self.tables.goal_ids}, layout has {self.layout.goal_ids}"
            )
        if self.tables.n_states != self.layout.n_states:
            raise ValueError(
                f"tables have {self.tables.n_states} states, layout has {self.layout.n_states}"
            )
        object.__setattr__(self, "beliefs", BeliefModel(len(self.layout.goals), self.hmm))
        object.__setattr__(self, "lookup", StepLookup(self.layout, self.tables, self.hmm))
        rules = motion_rules(self.layout, self.tracking, self.tables.params.connectivity)
        object.__setattr__(self, "rules", rules)
        object.__setattr__(self, "state_names", hidden_state_names(self.layout.goal_ids))

    @property
    def transition(self) -> FloatArray:
        """``(N+2, N+2)`` HMM transition matrix."""
        return self.beliefs.transition

    @property
    def reset(self) -> FloatArray:
        """``(N+2,)`` reset distribution of the ``"planning"`` mode (also its initial belief)."""
        return self.beliefs.reset

    @property
    def params(self) -> ModelParams:
        """The model parameters the tables were built with."""
        return self.tables.params

    @property
    def connectivity(self) -> int:
        """Move connectivity of the model: 4 (seven actions, the paper) or 8 (eleven)."""
        return self.tables.params.connectivity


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


_new_object = object.__new__


def _track(motion: MotionState, belief: Belief) -> Track:
    """``Track(motion, belief)`` without the frozen dataclass's per-field ``__setattr__``
    (one is made for every pose)."""
    track: Track = _new_object(Track)
    d = track.__dict__
    d["motion"], d["belief"] = motion, belief
    return track


def _belief(delta: FloatArray, recent: tuple[FloatArray, ...], step: int) -> Belief:
    """``Belief(delta, recent, step)``, made like :func:`_track`."""
    belief: Belief = _new_object(Belief)
    d = belief.__dict__
    d["delta"], d["recent"], d["step"] = delta, recent, step
    return belief


def new_track(model: IntentModel) -> Track:
    """A worker never seen before (belief: all mass on ``unknown``; the reset distribution
    under ``inference = "planning"``)."""
    if model.hmm.inference == "planning":
        return Track(motion=MotionState(), belief=Belief(delta=model.reset.copy()))
    return Track(motion=MotionState(), belief=initial_belief(len(model.layout.goals)))


class BeliefStep(NamedTuple):
    """One update of a belief (:func:`update_belief`, :func:`hold_belief`).

    Attributes:
        belief: The belief after the step.
        phi: Mean-of-recent maximum used by the emission row.
        emission: ``(N+2,)`` the emission row ``B'`` (under ``"planning"``: the action's
            likelihoods normalised to sum 1, for display; uniform for a held step).
        backpointer: ``(N+2,)`` the most likely predecessor of each hidden state.
        log_normaliser: :attr:`~shared.core.hmm.HmmStep.log_normaliser` of the step (0 for a
            held step: nothing was weighed).
    """

    belief: Belief
    phi: float
    emission: FloatArray
    backpointer: npt.NDArray[np.int64]
    log_normaliser: float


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
        log_normaliser: :attr:`BeliefStep.log_normaliser` of this step: low when the step was
            unlikely under every goal (a signal for ``irrational``).
        belief: The belief after this step (``probabilities`` is its ``delta``).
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
    log_normaliser: float
    belief: Belief


def update_belief(
    model: IntentModel | BeliefModel,
    belief: Belief,
    o: FloatArray,
    likelihood: ActionLikelihood | None = None,
    *,
    at: tuple[int, Action] | None = None,
) -> BeliefStep:
    """One HMM step on observation vector ``o`` ``(N,)``.

    Args:
        model: The model (or its :class:`BeliefModel` alone).
        likelihood: The action's :func:`likelihood_of`; required under
            ``inference = "planning"``, which uses it instead of the emission row.
        at: The ``(state, action)`` of an :class:`IntentModel`'s tables that ``o`` is the
            observation of: the emission row is then taken from ``model.lookup``
            (:meth:`StepLookup.emission`, the same row, memoised).

    Returns:
        The step; under ``"planning"`` its emission is the likelihood row normalised to sum 1
        (for display).
    """
    hmm = model.hmm
    recent = (*belief.recent, o)[-hmm.window :]
    phi_value = phi(recent)
    hs: HmmStep
    if hmm.inference == "planning":
        if likelihood is None:
            raise ValueError("the planning mode needs the action's likelihoods")
        hs = planning_step(belief.delta, likelihood.likelihood, hmm.goal_hazard, model.reset)
        emission = likelihood.shown
    else:
        if at is not None and isinstance(model, IntentModel):
            emission = model.lookup.emission(at[0], at[1], o, phi_value)
        else:
            emission = emission_row(o, phi_value, hmm)
        step = forward_step if hmm.inference == "forward" else viterbi_step
        hs = step(belief.delta, model.transition, emission)
    return BeliefStep(
        _belief(hs.delta, recent, belief.step + 1),
        phi_value,
        emission,
        hs.backpointer,
        hs.log_normaliser,
    )


def observation_of(model: IntentModel, state: int, action: Action) -> Observation:
    """:func:`observe_state` of the model's tables, memoised per ``(state, action)``
    (:meth:`StepLookup.observation`)."""
    return model.lookup.observation(state, action)


def likelihood_of(model: IntentModel, state: int, action: Action) -> ActionLikelihood:
    """:func:`~shared.core.inverse.action_likelihoods` of the model's tables, memoised per
    ``(state, action)`` with the observation (:meth:`StepLookup.likelihood`)."""
    return model.lookup.likelihood(state, action)


def hold_belief(model: IntentModel | BeliefModel, belief: Belief, o: FloatArray) -> BeliefStep:
    """A step that is not evidence (``HmmParams.stay_holds_belief``): the same ``delta`` and
    ``phi`` window, the step counted; the emission row is uniform, every state is its own
    predecessor and the log-normaliser is 0.

    Returns:
        The step like :func:`update_belief`; its ``phi`` is that of the window with ``o``
        appended (for display only; the window is not changed).
    """
    n = belief.delta.shape[0]
    phi_value = phi((*belief.recent, o)[-model.hmm.window :])
    return BeliefStep(
        Belief(delta=belief.delta.copy(), recent=belief.recent, step=belief.step + 1),
        phi_value,
        np.full(n, 1.0 / n),
        np.arange(n, dtype=np.int64),
        0.0,
    )


def is_held_step(hmm: HmmParams, action: Action) -> bool:
    """Whether ``action`` is a step that is not evidence (a ``stay`` under
    ``HmmParams.stay_holds_belief``): :func:`apply_step` then uses :func:`hold_belief`."""
    return hmm.stay_holds_belief and action is Action.STAY


def apply_step(model: IntentModel, belief: Belief, motion_step: Step) -> Estimate:
    """Observe one recognised action and update the belief (a ``stay`` leaves it unchanged
    when ``model.hmm.stay_holds_belief`` is set); the new belief is the estimate's
    ``belief``."""
    lookup, action = model.lookup, motion_step.action
    state = lookup.state_of(motion_step.cell, motion_step.heading)
    lik: ActionLikelihood | None = None
    if model.hmm.inference == "planning":
        lik = lookup.likelihood(state, action)
        obs = lik.observation
    else:
        obs = lookup.observation(state, action)
    if is_held_step(model.hmm, action):
        bs = hold_belief(model, belief, obs.o)
    else:
        bs = update_belief(model, belief, obs.o, lik, at=(state, action))
    delta = bs.belief.delta
    est: Estimate = _new_object(Estimate)
    # Estimate(...) of these fields, without the frozen dataclass's per-field __setattr__
    est.__dict__.update(
        step=bs.belief.step,
        motion=motion_step,
        observation=obs.o,
        consistent=obs.consistent,
        phi=bs.phi,
        emission=bs.emission,
        probabilities=delta,
        backpointer=bs.backpointer,
        most_likely=model.state_names[int(delta.argmax())],
        log_normaliser=bs.log_normaliser,
        belief=bs.belief,
    )
    return est


@dataclass(frozen=True, eq=False)
class StepOutcome:
    """One estimate of a pose with the worker's track after it (:meth:`Advance.outcomes`).

    Attributes:
        estimate: The estimate.
        track: The track after this step: the pose's motion state, the step's belief.
        resumable: Whether ``track`` is the state after the whole pose (the pose's last
            step): resuming from it and feeding the later poses continues the walk exactly.
    """

    estimate: Estimate
    track: Track
    resumable: bool


class Advance(NamedTuple):
    """What one pose sample did to a worker (:func:`advance`); unpacks as
    ``(track, estimates, rejection)``.

    Attributes:
        track: The track after the pose (the given one, unchanged, on rejection).
        estimates: One estimate per recognised action, in order (none on rejection).
        rejection: Why the pose was rejected, or ``None``.
    """

    track: Track
    estimates: list[Estimate]
    rejection: Rejection | None

    def outcomes(self) -> list[StepOutcome]:
        """Each estimate with the track after it, the last one resumable."""
        motion, last = self.track.motion, len(self.estimates) - 1
        return [
            StepOutcome(e, Track(motion=motion, belief=e.belief), i == last)
            for i, e in enumerate(self.estimates)
        ]


def advance(model: IntentModel, track: Track, pose: Pose) -> Advance:
    """Feed one pose sample of a worker: its recognised actions, each through
    :func:`apply_step`."""
    motion, steps, rejection = ingest(model.rules, track.motion, pose)
    if rejection is not None:
        return Advance(track, [], rejection)
    belief = track.belief
    if not steps:  # most poses
        return Advance(_track(motion, belief), [], None)
    estimates: list[Estimate] = []
    for s in steps:
        est = apply_step(model, belief, s)
        belief = est.belief
        estimates.append(est)
    return Advance(_track(motion, belief), estimates, None)
