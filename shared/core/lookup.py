"""What one recognised action means on fixed policy tables, memoised per ``(state, action)``
(:class:`StepLookup`, one per :class:`~shared.core.intent.IntentModel`)."""

from __future__ import annotations

from functools import cached_property
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from shared.core.actions import Action, n_actions
from shared.core.hmm import emission_row
from shared.core.inverse import PlanningTables, action_likelihoods, planning_tables
from shared.core.layout import N_HEADINGS, Layout
from shared.core.observation import Observation, observe_state
from shared.core.params import HmmParams
from shared.core.policy import PolicyTables

FloatArray = npt.NDArray[np.float64]
OBSERVATION_MEMO = 1 << 18
"""At most this many memoised observations per model (tens of MB)."""


class ActionLikelihood(NamedTuple):
    """What one action says under the planning mode (:meth:`StepLookup.likelihood`).

    Attributes:
        observation: The action's :class:`~shared.core.observation.Observation`.
        likelihood: ``(N+2,)`` ``P(a | s, hidden state)``
            (:func:`~shared.core.inverse.action_likelihoods`).
        shown: ``likelihood`` normalised to sum 1 (the emission row shown for the step).
    """

    observation: Observation
    likelihood: FloatArray
    shown: FloatArray


class StepLookup:
    """What one recognised action means on fixed tables, memoised per ``(state, action)``.

    Pure functions of the tables (the hot path of online tracking), so each is computed once
    per model; at most :data:`OBSERVATION_MEMO` entries are kept of each kind. One per
    :class:`IntentModel`, which creates it.
    """

    def __init__(self, layout: Layout, tables: PolicyTables, hmm: HmmParams) -> None:
        self._layout, self._tables, self._hmm = layout, tables, hmm
        self._observations: dict[tuple[int, int], Observation] = {}
        self._likelihoods: dict[tuple[int, int], ActionLikelihood] = {}
        self._emissions: dict[tuple[int, int], FloatArray] = {}
        self._cell_index: tuple[tuple[int, ...], ...] = tuple(
            tuple(row) for row in layout.cell_index.tolist()
        )

    def state_of(self, cell: tuple[int, int], k: int) -> int:
        """:meth:`Layout.state_of` of ``(*cell, k)``, read from the cell index as Python ints.

        Raises:
            ValueError: as :meth:`Layout.state_of`.
        """
        x, y = cell
        if 0 <= k < N_HEADINGS and 0 <= y < len(self._cell_index) and x >= 0:
            row = self._cell_index[y]
            if x < len(row) and row[x] >= 0:
                return row[x] * N_HEADINGS + k
        return self._layout.state_of(x, y, k)

    def emission(self, state: int, action: Action, o: FloatArray, phi_value: float) -> FloatArray:
        """:func:`~shared.core.hmm.emission_row` of ``o``, the observation of ``action`` in
        ``state``; where ``phi_value`` is above ``phi_threshold`` the row depends on ``o``
        alone, and it is memoised per ``(state, action)`` (read-only)."""
        hmm = self._hmm
        if not phi_value > hmm.phi_threshold:
            return emission_row(o, phi_value, hmm)
        key = (state, int(action))
        memo = self._emissions
        row = memo.get(key)
        if row is None:
            row = emission_row(o, phi_value, hmm)
            row.setflags(write=False)
            if len(memo) < OBSERVATION_MEMO:
                memo[key] = row
        return row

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

    def prepare(self) -> None:
        """Build now what the first step would otherwise build: the planning mode's per-state
        tables (:func:`~shared.core.inverse.planning_tables`; nothing in the other modes). A
        service calls it where it loads a model, off its serving loop."""
        if self._hmm.inference == "planning":
            self._planning  # noqa: B018 - a cached property: computed once, here

    @cached_property
    def _planning(self) -> PlanningTables:
        """The planning mode's per-state tables, built on first use."""
        conn = self._tables.params.connectivity
        return planning_tables(self._layout, self._tables.q, n_actions(conn), self._hmm)

    def likelihood(self, state: int, action: Action) -> ActionLikelihood:
        """:func:`~shared.core.inverse.action_likelihoods` of the tables, with the observation
        (one look-up per step in the planning mode).

        Raises:
            ValueError: when the action cannot be carried out in the state (a move into a
                rack).
        """
        key = (state, int(action))
        memo = self._likelihoods
        got = memo.get(key)
        if got is None:
            tabs, p, a, tables = self._planning, self._hmm, int(action), self._tables
            unknown = float(tabs.unknown[state, a])
            if not unknown > 0.0:
                raise ValueError(f"action {action.wire_name} is not available in state {state}")
            turn = action in (Action.TURN_CW, Action.TURN_CCW)
            row = action_likelihoods(
                tables.q[:, state, a],
                (tabs.log_z_turn if turn else tabs.log_z)[:, state],
                tables.reachable[:, state // N_HEADINGS],
                p.turn_rationality if turn else p.rationality,
                unknown,
                int(tabs.n_available[state]),
                p.lapse,
                None if tabs.keep is None else tabs.keep[:, state],
                int(tabs.course[state]) == a,
            )
            obs = observe_state(tables.q, tables.reachable, state, action)
            got = ActionLikelihood(obs, row, row / row.sum())
            if len(memo) < OBSERVATION_MEMO:
                memo[key] = got
        return got
