"""Bayesian inverse planning on the policy tables (``HmmParams.inference = "planning"``).

The hidden state is one of the ``N`` goals, ``unknown`` or ``irrational`` (the order of
:mod:`shared.core.hmm`). The walker's recognised action ``a`` in MDP state ``s`` is evidence
through its likelihood under each hypothesis:

* goal ``g``: Boltzmann-rational on the goal's tables with a lapse rate ``ε``:
  ``P(a | s, g) = (1 − ε) exp(β · Q_g(s, a)) / Σ_b exp(β · Q_g(s, b)) + ε / |available(s)|``
  over the actions available in ``s`` (``β`` in inverse value units of the tables); 0 when
  ``g`` cannot be reached from the cell. With ``ε > 0`` a walker heading for ``g`` may take
  any available action now and then (a side step, a step back), as real walkers do: one
  detour then costs ``g`` at most a factor ``ε`` against ``irrational``, instead of the
  ``exp(−β ΔQ)`` of a purely Boltzmann walker, which a few side steps turn into certainty
  that the walker is aimless. Walkers also keep their course while it still leads to their
  goal: when the move along the heading ``θ_k`` of ``s`` (the *course move* ``c(s)``) still
  gains for ``g``, the walker takes it with probability ``ρ`` and otherwise chooses as above:
  ``P(a | s, g) = (1 − ε) [ρ_g(s) [a = c(s)] + (1 − ρ_g(s)) Boltzmann] + ε / |available(s)|``,
  ``ρ_g(s) = ρ`` where the course still gains for ``g``, else 0 (``ρ = 0``: no course
  keeping). "Still gains" is decided by ``course_gate``: within ``τ`` of the best move's value
  (``"value"``), or a first move of a shortest path to ``g`` (``"distance"``: the rule of a
  walker who keeps walking straight while that still brings him closer, whatever the vision
  bias of the tables). So a straight run is evidence only for which goals it still leads
  to, not for the goals with a single best move over those with several, and a change of
  direction is the evidence it is for a walker who keeps its course;
* ``unknown``: heading for a place that is not in the list, so the tables say nothing about it;
  such a walker keeps its course: ``P(a | s, unknown) ∝ exp(κ · cos(φ_a − θ_k))`` over the
  available actions, ``φ_a`` the direction of move ``a`` and ``θ_k`` the heading of ``s``; turns
  and ``stay`` score 0 (as a move across the heading);
* ``irrational``: no goal at all, every available action equally likely:
  ``P(a | s, irrational) = 1 / |available(s)|``.

Between steps the hidden state is kept with ``1 − h`` and redrawn from the reset distribution
``π`` with the hazard ``h`` (the "changing goals" model): ``prior_t = (1 − h) b_{t−1} + h π``,
``b_t ∝ prior_t · L_t``, normalised at every step. ``π`` is also the initial belief. With
``h > 0`` every state keeps at least ``h π_i`` of prior mass and ``irrational`` always has a
positive likelihood, so the belief never loses all mass and never underflows to a state it
cannot leave, however long the walk.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from shared.core.actions import Action, move_deltas
from shared.core.hmm import HmmStep
from shared.core.layout import N_HEADINGS, Layout
from shared.core.params import HmmParams
from shared.core.planning import distance_fields, successor_table

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def available_table(layout: Layout, n_actions: int) -> BoolArray:
    """``(S, A)`` bool: the actions that can be carried out in each state as intended.

    Turns and ``stay`` always; a move when its target cell is free (a diagonal move also needs
    both cells beside the diagonal free: no corner cutting): exactly the actions whose
    realisation in :func:`~shared.core.mdp.next_state_table` changes the state, plus ``stay``.
    """
    from shared.core.mdp import next_state_table

    nxt = next_state_table(layout, 8 if n_actions > 7 else 4)
    out: BoolArray = nxt != np.arange(layout.n_states)[:, None]
    out[:, int(Action.STAY)] = True
    return out


def course_table(n_actions: int) -> FloatArray:
    """``(8, A)``: ``cos(φ_a − θ_k)`` of each move ``a`` for each heading index ``k``; 0 for
    the turns and ``stay``."""
    out = np.zeros((8, n_actions))
    for k in range(8):
        theta = k * math.pi / 4.0
        for action, (dx, dy) in move_deltas(8 if n_actions > 7 else 4):
            out[k, int(action)] = math.cos(math.atan2(dy, dx) - theta)
    return out


def course_actions(n_actions: int) -> npt.NDArray[np.int64]:
    """``(8,)`` the move along each heading index ``k`` (``-1`` where the model has none: the
    diagonal headings of the 4-connected model)."""
    out = np.full(8, -1, dtype=np.int64)
    for k in range(8):
        for action, (dx, dy) in move_deltas(8 if n_actions > 7 else 4):
            if (dx, dy) == (round(math.cos(k * math.pi / 4)), round(math.sin(k * math.pi / 4))):
                out[k] = int(action)
    return out


def keeps_course_table(q: FloatArray, available: BoolArray, slack: float) -> BoolArray:
    """``(G, S)`` bool: the course move of each state (:func:`course_actions` of its
    heading) is available and its ``Q_g`` is within ``slack`` of the best available move's.

    Args:
        q: ``(G, S, A)`` expected value gains.
        available: ``(S, A)`` :func:`available_table`.
        slack: ``τ`` in the value units of the tables (>= 0).
    """
    n_states, n_actions = available.shape
    course = course_actions(n_actions)[np.arange(n_states) % 8]  # (S,)
    is_move = np.zeros(n_actions, dtype=bool)
    is_move[[int(a) for a, _ in move_deltas(8 if n_actions > 7 else 4)]] = True
    best = np.where((available & is_move)[None], q, -np.inf).max(axis=2)  # (G, S)
    has = course >= 0
    has[has] = available[np.flatnonzero(has), course[has]]
    q_course = np.take_along_axis(q, np.maximum(course, 0)[None, :, None], axis=2)[:, :, 0]
    out: BoolArray = has[None] & (q_course >= best - slack)
    return out


def gains_course_table(layout: Layout, n_actions: int) -> BoolArray:
    """``(G, S)`` bool: the course move of each state (:func:`course_actions` of its heading)
    is the first move of a shortest path to goal ``g``: its target cell is free (a diagonal
    cuts no corner) and closer to ``g`` by exactly the move's length
    (:func:`~shared.core.planning.successor_table` of the layout's distance fields: 4-connected
    steps, or octile cells when ``n_actions`` has the diagonal moves). False on the goal's own
    cell and where ``g`` cannot be reached.
    """
    conn = 8 if n_actions > 7 else 4
    column = np.full(n_actions, -1, dtype=np.int64)  # action -> its move-table column
    for i, (action, _) in enumerate(move_deltas(conn)):
        column[int(action)] = i
    n_states = layout.n_states
    course = course_actions(n_actions)[np.arange(n_states) % N_HEADINGS]  # (S,)
    col = np.where(course >= 0, column[np.maximum(course, 0)], -1)
    has = col >= 0
    cell = np.arange(n_states) // N_HEADINGS
    dist = distance_fields(layout, conn)
    out: BoolArray = np.zeros((len(layout.goals), n_states), dtype=bool)
    for g in range(len(layout.goals)):
        closer = successor_table(layout, dist[g], conn)  # (C, M), -1: not closer
        out[g] = has & (closer[cell, np.maximum(col, 0)] >= 0)
    return out


def unknown_table(available: BoolArray, kappa: float) -> FloatArray:
    """``(S, A)`` ``P(a | s, unknown) ∝ exp(κ cos(φ_a − θ_k))`` over the available actions of
    each state (0 for the others); ``available`` is :func:`available_table`."""
    n_states, n_actions = available.shape
    course = course_table(n_actions)[np.arange(n_states) % 8]  # (S, A)
    w = np.where(available, np.exp(kappa * course), 0.0)
    out: FloatArray = w / w.sum(axis=1, keepdims=True)
    return out


def log_normalisers(q: FloatArray, available: BoolArray, beta: float) -> FloatArray:
    """``(G, S)`` ``log Σ_b exp(β Q_g(s, b))`` over the available actions ``b`` of each state.

    Args:
        q: ``(G, S, A)`` expected value gains.
        available: ``(S, A)`` :func:`available_table`.
    """
    top = np.where(available[None], q, -np.inf).max(axis=2)  # (G, S)
    w = np.where(available[None], np.exp(beta * (q - top[:, :, None])), 0.0)
    out: FloatArray = beta * top + np.log(w.sum(axis=2))
    return out


def action_likelihoods(
    q_sa: FloatArray,
    log_z: FloatArray,
    reachable: BoolArray,
    beta: float,
    unknown: float,
    n_available: int,
    lapse: float = 0.0,
    keep: FloatArray | None = None,
    on_course: bool = False,
) -> FloatArray:
    """``(N+2,)`` likelihood of one action under each hidden state (module docstring).

    Args:
        q_sa: ``(N,)`` expected value gain of the action in its state, per goal.
        log_z: ``(N,)`` the state's :func:`log_normalisers` for ``beta``.
        reachable: ``(N,)`` bool, goal reachable from the state's cell.
        beta: Rationality ``β`` (> 0) of the goal hypotheses for this action.
        unknown: ``P(a | s, unknown)``, the state's :func:`unknown_table` entry.
        n_available: Number of available actions of the state.
        lapse: Lapse rate ``ε`` in ``[0, 1)`` of the goal hypotheses.
        keep: ``(N,)`` ``ρ_g(s)``, the probability of keeping the course in the state per
            goal (``ρ`` times the state's :func:`keeps_course_table` column); ``None``: 0.
        on_course: The action is the state's course move.
    """
    n = q_sa.shape[0]
    out: FloatArray = np.empty(n + 2)
    rational = np.exp(beta * q_sa - log_z)
    if keep is not None:  # in place: a few microseconds on every new (state, action)
        rational *= 1.0 - keep
        if on_course:
            rational += keep
    if lapse > 0.0:
        rational *= 1.0 - lapse
        rational += lapse / n_available
    np.multiply(rational, reachable, out=out[:n])
    out[n] = unknown
    out[n + 1] = 1.0 / n_available
    return out


@dataclass(frozen=True, eq=False)
class PlanningTables:
    """The per-state tables of the planning mode on one layout (:func:`planning_tables`).

    Attributes:
        n_available: ``(S,)`` int, number of available actions per state.
        unknown: ``(S, A)`` :func:`unknown_table`.
        log_z: ``(G, S)`` :func:`log_normalisers` for ``rationality``.
        log_z_turn: ``(G, S)`` the same for ``turn_rationality``.
        course: ``(S,)`` int, the course move of each state (``-1``: none).
        keep: ``(G, S)`` ``ρ_g(s)`` (``course_keeping`` where :func:`keeps_course_table`,
            or :func:`gains_course_table` with ``course_gate`` ``"distance"``); ``None``
            without course keeping.
    """

    n_available: npt.NDArray[np.int64]
    unknown: FloatArray
    log_z: FloatArray
    log_z_turn: FloatArray
    course: npt.NDArray[np.int64]
    keep: FloatArray | None


def planning_tables(layout: Layout, q: FloatArray, n_actions: int, p: HmmParams) -> PlanningTables:
    """:class:`PlanningTables` of ``(G, S, A)`` expected value gains ``q`` on ``layout``."""
    avail = available_table(layout, n_actions)
    keep = None
    if p.course_keeping > 0.0:
        if p.course_gate == "distance":
            gains = gains_course_table(layout, n_actions)
        else:
            gains = keeps_course_table(q, avail, p.course_slack)
        keep = p.course_keeping * gains.astype(np.float64)
    return PlanningTables(
        n_available=avail.sum(axis=1),
        unknown=unknown_table(avail, p.course_rationality),
        log_z=log_normalisers(q, avail, p.rationality),
        log_z_turn=log_normalisers(q, avail, p.turn_rationality),
        course=course_actions(n_actions)[np.arange(layout.n_states) % 8],
        keep=keep,
    )


def reset_distribution(n_goals: int, p: HmmParams) -> FloatArray:
    """``(N+2,)`` the reset distribution ``π`` (and initial belief): ``p.prior_unknown`` on
    ``unknown``, ``p.prior_irrational`` on ``irrational``, the rest split evenly over the
    goals."""
    if n_goals < 1:
        raise ValueError(f"need at least one goal, got {n_goals}")
    goals = (1.0 - p.prior_unknown - p.prior_irrational) / n_goals
    out: FloatArray = np.concatenate(
        [np.full(n_goals, goals), [p.prior_unknown, p.prior_irrational]]
    )
    return out


_INDEX = np.arange(1 << 12, dtype=np.int64)


def planning_step(
    belief: FloatArray, likelihood: FloatArray, hazard: float, reset: FloatArray
) -> HmmStep:
    """One filtering step of the changing-goals model.

    Args:
        belief: ``(N+2,)`` previous posterior ``b_{t−1}``.
        likelihood: ``(N+2,)`` :func:`action_likelihoods` of this step.
        hazard: Per-step probability ``h`` of redrawing the hidden state from ``reset``.
        reset: ``(N+2,)`` the reset distribution ``π``.

    Returns:
        The step: ``delta`` is ``b_t`` summing to 1, ``backpointer`` for each state the most
        likely predecessor under ``T = (1 − h) I + h 1 π^T`` (itself, or the previous
        arg-max), ``emission`` the ``likelihood`` and ``log_normaliser``
        ``log p(a_t | a_<t)``.
    """
    moved = hazard * reset
    post = belief * (1.0 - hazard)
    post += moved
    post *= likelihood
    total = post.sum()
    if not total > 0.0:
        raise ValueError("planning step lost all probability mass")
    post /= total
    j = belief.argmax()
    back = np.where(
        belief * (1.0 - hazard + moved) < belief[j] * moved, j, _INDEX[: belief.shape[0]]
    )
    return HmmStep(post, back, likelihood, math.log(total))
