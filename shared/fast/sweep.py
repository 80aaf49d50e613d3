"""Value-iteration sweeps on the compiled kernel, values held state-major ``(S, G)``.

``shared.core.mdp`` keeps values goal-major ``(G, S)``; the compiled sweep
(:func:`shared.fast.kernels.bellman_sweep`) holds them state-major, so that one pass over the
successor table serves every goal. A :class:`Run` transposes once when it starts and once when
its values are read, never per sweep.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from shared.fast import kernels

FloatArray = npt.NDArray[np.float64]


def slip_columns(slip: FloatArray) -> tuple[npt.NDArray[np.int64], FloatArray]:
    """``(idx, weight)``, both ``(A, 3)``: the non-zero columns of each row of the ``(A, A)``
    slip matrix and their weights, in column order, padded with weight 0."""
    n_act = slip.shape[0]
    idx = np.zeros((n_act, 3), dtype=np.int64)
    weight = np.zeros((n_act, 3))
    for a in range(n_act):
        cols = np.nonzero(slip[a])[0]
        if cols.size > 3:
            raise ValueError("compiled value iteration supports at most 3 outcomes per action")
        idx[a, : cols.size] = cols
        weight[a, : cols.size] = slip[a, cols]
    return idx, weight


class Sweeps:
    """The compiled Bellman backup of one MDP (successor table, slip, costs, discount)."""

    def __init__(
        self,
        next_state: npt.NDArray[np.int64],
        slip: FloatArray,
        action_cost: FloatArray,
        gamma: float,
    ) -> None:
        self.next_state = np.ascontiguousarray(next_state, dtype=np.int64)
        self.slip = slip
        self.idx, self.weight = slip_columns(slip)
        self.cost = np.ascontiguousarray(action_cost, dtype=np.float64)
        self.gamma = float(gamma)

    def start(self, r: FloatArray, v: FloatArray, held: npt.NDArray[np.bool_]) -> Run:
        """A run from values ``v`` ``(K, S)`` with entry rewards ``r`` and ``held`` states
        (both ``(K, S)``) for any ``K`` goals."""
        return Run(self, r, v, held)


class Run:
    """Sweeps of one set of goals from given values; owns its buffers."""

    def __init__(
        self, sweeps: Sweeps, r: FloatArray, v: FloatArray, held: npt.NDArray[np.bool_]
    ) -> None:
        self._sweeps = sweeps
        self._r = np.ascontiguousarray(np.asarray(r, dtype=np.float64).T)
        self._held = np.ascontiguousarray(np.asarray(held, dtype=bool).T)
        self._v = np.asarray(v, dtype=np.float64).T.copy()  # its own: the buffers are reused
        self._out = np.empty_like(self._v)
        n_states, n_goals = self._v.shape
        n_chunks = max(1, -(-n_states // kernels.SWEEP_CHUNK))
        self._partial = np.empty((n_chunks, n_goals))
        self.per_goal = np.zeros(n_goals)
        """``(K,)`` each goal's ``sum |dV|`` in the last sweep."""

    def step(self) -> float:
        """One sweep; returns the change summed over the run's goals and states (the stop
        rule's figure, added as :func:`shared.fast.kernels.residual_sum` adds it)."""
        s = self._sweeps
        kernels.bellman_sweep(
            self._r, self._v, self._held, s.next_state, s.idx, s.weight, s.cost, s.gamma,
            self._out, self._partial, self.per_goal,
        )  # fmt: skip
        self._v, self._out = self._out, self._v
        return float(kernels.residual_sum(self.per_goal))

    def view(self) -> FloatArray:
        """``(K, S)`` view of the current values (valid until the next :meth:`step`)."""
        return self._v.T

    def values(self) -> FloatArray:
        """``(K, S)`` C-contiguous copy of the current values (a copy even where the transpose
        is contiguous already: one goal)."""
        return self._v.T.copy()
