"""The desire HMM: ``N`` goal states, ``unknown`` and ``irrational``; Viterbi step by step.

Hidden-state order: goals ``0..N-1``, then ``unknown`` (index ``N``), then ``irrational``
(index ``N + 1``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from shared.core.params import HmmParams

FloatArray = npt.NDArray[np.float64]
UNKNOWN = "unknown"
IRRATIONAL = "irrational"


def hidden_state_names(goal_ids: tuple[str, ...]) -> tuple[str, ...]:
    """Names of the ``N + 2`` hidden states, in index order."""
    return (*goal_ids, UNKNOWN, IRRATIONAL)


def transition_matrix(n_goals: int, p: HmmParams) -> FloatArray:
    """``(N+2, N+2)`` row-stochastic matrix generalising the paper's eq. (8).

    With ``p.goal_switch > 0`` (an extension, 0 by default) each goal also moves to each other
    goal with ``goal_switch / (N - 1)``; with a single goal that mass stays on the goal.

    >>> transition_matrix(3, HmmParams()).round(2)[3].tolist()
    [0.1, 0.1, 0.1, 0.65, 0.05]
    """
    if n_goals < 1:
        raise ValueError(f"need at least one goal, got {n_goals}")
    n = n_goals
    t = np.zeros((n + 2, n + 2))
    if p.goal_switch > 0.0:
        if n > 1:
            t[:n, :n] = p.goal_switch / (n - 1)
            t[np.arange(n), np.arange(n)] = p.goal_stay
        else:
            t[0, 0] = p.goal_stay + p.goal_switch
    else:
        t[np.arange(n), np.arange(n)] = p.goal_stay
    t[:n, n] = p.goal_to_unknown
    t[n, :n] = p.unknown_to_goals / n
    t[n, n] = p.unknown_stay
    t[n, n + 1] = p.unknown_to_irrational
    t[n + 1, n + 1] = p.irrational_stay
    t[n + 1, n] = p.irrational_to_unknown
    return t


def initial_delta(n_goals: int) -> FloatArray:
    """The paper's eq. (11): all mass on ``unknown``."""
    d = np.zeros(n_goals + 2)
    d[n_goals] = 1.0
    return d


def phi(recent: FloatArray | Sequence[FloatArray]) -> float:
    """Maximum over goals of the mean of the recent observation vectors.

    Args:
        recent: ``(W, N)`` (or ``W`` vectors of ``(N,)``): the last ``W <= window`` observation
            vectors, oldest first, current one included.
    """
    total = np.array(recent[0], dtype=np.float64)
    for row in recent[1:]:
        total += row
    return float((total / len(recent)).max())


def emission_row(o: FloatArray, phi_value: float, p: HmmParams) -> FloatArray:
    """The paper's eq. (10): ``B'``, normalised to sum 1.

    Two extensions, both neutral at their defaults: ``p.observation_gain`` scales ``O`` inside
    the ``tanh`` of the goal entries, and ``p.emission_power`` raises the row to a power before
    normalising.

    Args:
        o: ``(N,)`` current observation vector.
        phi_value: :func:`phi` of the recent observations.

    Returns:
        ``(N+2,)`` emission probabilities of each hidden state.
    """
    o = np.asarray(o, dtype=np.float64)
    if p.observation_gain != 1.0:
        o = o * p.observation_gain
    if phi_value > p.phi_threshold:
        row = np.concatenate([np.tanh(o), [np.tanh(p.unknown_emission_rational), 0.0]])
    else:
        row = np.concatenate(
            [np.tanh(o / 2.0), [np.tanh(p.unknown_emission_irrational), np.tanh(1.0 - phi_value)]]
        )
    if p.emission_power != 1.0:
        row = row**p.emission_power
    out: FloatArray = row / row.sum()
    return out


class HmmStep(NamedTuple):
    """One filtering step of the desire HMM (Viterbi, forward, or the planning mode's
    :func:`~shared.core.inverse.planning_step`).

    Attributes:
        delta: ``(N+2,)`` the new scores, normalised to sum 1 (the desire estimate).
        backpointer: ``(N+2,)`` int, the most likely predecessor of each hidden state.
        emission: ``(N+2,)`` the row the step weighted the hidden states with (``B'_t``, or
            the planning mode's action likelihoods).
        log_normaliser: ``log`` of the sum that the step divided by to normalise ``delta``:
            how well the previous scores predicted this step's row. For the forward
            algorithm (and the planning mode) it is ``log p(row_t | rows_<t)``, so its sum
            over a walk is the walk's log-likelihood; for Viterbi, the same of the best path.
    """

    delta: FloatArray
    backpointer: npt.NDArray[np.int64]
    emission: FloatArray
    log_normaliser: float


def viterbi_step(delta: FloatArray, transition: FloatArray, emission: FloatArray) -> HmmStep:
    """``delta_t(i) = max_j delta_{t-1}(j) T(j, i) B'_t(i)``, normalised to sum 1.

    Args:
        delta: ``(N+2,)`` previous normalised ``delta``.
        transition: ``(N+2, N+2)`` transition matrix.
        emission: ``(N+2,)`` emission row.
    """
    scores = delta[:, None] * transition  # (j, i)
    back = np.argmax(scores, axis=0)
    d = scores[back, np.arange(scores.shape[1])] * emission
    total = d.sum()
    if not total > 0.0:
        raise ValueError("Viterbi step lost all probability mass (emission zero everywhere)")
    return HmmStep(d / total, back, emission, math.log(total))


def forward_step(delta: FloatArray, transition: FloatArray, emission: FloatArray) -> HmmStep:
    """``alpha_t(i) = sum_j alpha_{t-1}(j) T(j, i) B'_t(i)``, normalised to sum 1 (the forward
    algorithm, ``HmmParams.inference = "forward"``). The backpointer is still the most likely
    predecessor of each state, as in :func:`viterbi_step`.

    Args:
        delta: ``(N+2,)`` previous normalised ``alpha``.
        transition: ``(N+2, N+2)`` transition matrix.
        emission: ``(N+2,)`` emission row.
    """
    back = np.argmax(delta[:, None] * transition, axis=0)
    a = (delta @ transition) * emission
    total = a.sum()
    if not total > 0.0:
        raise ValueError("forward step lost all probability mass (emission zero everywhere)")
    return HmmStep(a / total, back, emission, math.log(total))


def viterbi_path(backpointers: list[npt.NDArray[np.int64]], last_delta: FloatArray) -> list[int]:
    """Most probable hidden-state sequence, one index per step (oldest first).

    Args:
        backpointers: ``backpointer`` of every step, oldest first.
        last_delta: ``delta`` after the last step.
    """
    if not backpointers:
        return []
    state = int(np.argmax(last_delta))
    path = [state]
    for back in reversed(backpointers[1:]):
        state = int(back[state])
        path.append(state)
    return path[::-1]
