"""Carrying a worker's track onto another layout (a rack moved, a goal added or removed).

The belief is kept by name: each goal's score moves to the goal of the same id on the new
layout, ``unknown`` and ``irrational`` keep theirs. A goal the new layout adds starts with the
smallest score any old goal had (neither favoured nor ruled out); a removed goal's score is
dropped; the scores are renormalised. The recent observation window (``phi``'s input) is
cleared, because observations on the old tables do not describe the new ones. The motion state
is kept where its cell is still free (the next pose continues the walk) and reset otherwise
(the next pose starts it again). The step count is kept.
"""

from __future__ import annotations

import numpy as np

from shared.core.intent import Belief, IntentModel, Track
from shared.core.layout import Layout
from shared.core.motion import MotionState


def carry_belief(
    belief: Belief, old_goal_ids: tuple[str, ...], new_goal_ids: tuple[str, ...]
) -> Belief:
    """The belief over ``new_goal_ids`` (see the module docstring).

    Args:
        belief: ``delta`` of shape ``(len(old_goal_ids) + 2,)``.
        old_goal_ids, new_goal_ids: Goal ids in hidden-state order.

    Returns:
        A belief with ``delta`` of shape ``(len(new_goal_ids) + 2,)`` summing to 1, no recent
        observations, the same step count.
    """
    n_old = len(old_goal_ids)
    if belief.delta.shape != (n_old + 2,):
        raise ValueError(f"belief has {belief.delta.shape[0]} states, expected {n_old + 2}")
    if old_goal_ids == new_goal_ids:
        return Belief(delta=belief.delta.copy(), recent=(), step=belief.step)
    old = dict(zip(old_goal_ids, belief.delta[:n_old], strict=True))
    floor = float(belief.delta[:n_old].min()) if n_old else 0.0
    goals = [old.get(g, floor) for g in new_goal_ids]
    delta = np.array([*goals, belief.delta[n_old], belief.delta[n_old + 1]], dtype=np.float64)
    total = delta.sum()
    if not total > 0.0:  # every kept score was zero: start over from the uninformed belief
        delta = np.zeros(len(new_goal_ids) + 2)
        delta[len(new_goal_ids)] = 1.0
        total = 1.0
    return Belief(delta=delta / total, recent=(), step=belief.step)


def carry_motion(motion: MotionState, layout: Layout) -> MotionState:
    """``motion`` if its cell is free on ``layout`` (or it has no cell yet), else a fresh one."""
    if motion.cell is None or layout.is_free(*motion.cell):
        return motion
    return MotionState()


def carry_track(track: Track, old_goal_ids: tuple[str, ...], model: IntentModel) -> Track:
    """``track``, kept on ``model`` (a different layout or tables), as the module describes."""
    return Track(
        motion=carry_motion(track.motion, model.layout),
        belief=carry_belief(track.belief, old_goal_ids, model.layout.goal_ids),
    )
