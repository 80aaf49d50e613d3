"""The ideal observer: the exact posterior over the goal under the process that made the walks.

For a generated walk (:mod:`shared.evaluation.synthetic`) the poses reveal the cells exactly
(the position noise stays inside the cell), the heading is a function of the cells walked, and
the noise and the pauses do not depend on the goal. So the cell sequence ``c_0 .. c_t`` seen so
far is a sufficient statistic, and for a goal-directed kind

    P(g | c_0..t) ∝ P(g) · P(c_0 | g) · Π_i P(m_i | c_i, m_{i−1}, g),

``P(g)`` uniform, ``P(c_0 | g)`` uniform over the permitted starts, ``m_i`` the move from
``c_i`` to ``c_{i+1}`` and ``P(m | c, m', g)`` the walking rule
(:func:`~shared.evaluation.synthetic.move_probabilities`, with the ``suboptimal`` kind's detour
probability for that kind). For a ``change`` walk the hidden state is ``(A, k, B)``: the first
goal, the switch index and the new goal; the posterior is summed exactly over all of them, and
the reported goal is the one the walker is heading for *now* (A before the switch, B after).

The observer is told the walk's kind (it is a ceiling: no recogniser is told). At each engine
step it has seen every pose up to the one that revealed the step.

**Not told the kind** (:meth:`IdealObserver.untold_posterior`): the exact posterior over the
current goal of a goal-directed walk under the generator's mixture of kinds, told only that
the walk has a goal. Each kind ``κ`` of ``shortest, noisy, suboptimal, change`` has its
share of the walks as prior, and its likelihood of everything the poses show: the cells (as
above), how long the walker stood in each (``noisy`` pauses of 1-3 poses after a cell with
``pause_p``; the other kinds move at every pose) and the pose noise (clipped Gaussian offsets
from the cell centre and Gaussian heading errors around the heading the cells imply, at the
kind's ``σ``). So ``P(g | poses) ∝ Σ_κ P(κ) P(poses, g | κ)``: the best reading of the
mix as a whole. No recogniser is told the kind, and a detour of a ``suboptimal`` walker and
the first move after a change of mind look alike. It is not the best on every kind apart: on
the walks that keep their goal, a reader that never expects a change of mind does better, and
worse on the change walks.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

from shared.core.layout import Layout
from shared.evaluation.harness import Walk
from shared.evaluation.synthetic import (
    DELTAS,
    GOAL_DIRECTED,
    WalkConfig,
    WalkProcess,
    headings,
    move_probabilities,
    switch_probabilities,
)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
LOG_ZERO = -1.0e4
"""Log-probability of an impossible event: finite, so sums stay defined, and far below any
possible walk's log-likelihood (each step is at least ``ln(0.15 / 8)``)."""
_DELTA_INDEX = {d: i for i, d in enumerate(DELTAS)}


def _log(p: npt.ArrayLike) -> FloatArray:
    a = np.asarray(p, dtype=np.float64)
    out: FloatArray = np.where(a > 0.0, np.log(np.where(a > 0.0, a, 1.0)), LOG_ZERO)
    return out


def _softmax(logits: FloatArray) -> FloatArray:
    z = logits - logits.max(axis=-1, keepdims=True)
    e = np.exp(z)
    out: FloatArray = e / e.sum(axis=-1, keepdims=True)
    return out


class IdealObserver:
    """Exact goal posteriors for the walks of one layout and one :class:`WalkConfig`."""

    def __init__(self, layout: Layout, cfg: WalkConfig) -> None:
        self.layout = layout
        self.cfg = cfg
        self.process = WalkProcess(layout, cfg.min_distance)
        n_starts = self.process.start_ok.sum(axis=1)
        self._log_start = np.where(
            self.process.start_ok, -np.log(np.maximum(n_starts, 1))[:, None], LOG_ZERO
        )

    def cells_of(self, walk: Walk) -> tuple[IntArray, IntArray]:
        """``(cells, prefix)``: the distinct consecutive cells of the walk (cell indices), and
        for each pose the number of moves it has revealed."""
        cs = self.layout.cell_size_m
        ox, oy = self.layout.origin_m
        seq: list[int] = []
        prefix = np.zeros(len(walk.poses), dtype=np.int64)
        for j, p in enumerate(walk.poses):
            x, y = math.floor((p.x_m - ox) / cs), math.floor((p.y_m - oy) / cs)
            c = int(self.layout.cell_index[y, x])
            if not seq or seq[-1] != c:
                seq.append(c)
            prefix[j] = len(seq) - 1
        return np.asarray(seq, dtype=np.int64), prefix

    def step_log_likelihoods(self, cells: IntArray, detour_p: float = 0.0) -> FloatArray:
        """``(G, M)`` ``ln P(m_i | c_i, m_{i−1}, g)`` of each of the ``M`` moves, each goal."""
        pr = self.process
        xy = pr.xy[cells]
        moves = np.array(
            [_DELTA_INDEX.get((int(d[0]), int(d[1])), -1) for d in np.diff(xy, axis=0)],
            dtype=np.int64,
        )
        if moves.size == 0:
            return np.zeros((pr.dist.shape[0], 0))
        prev = np.concatenate([[-1], moves[:-1]])
        src = cells[:-1]
        probs = move_probabilities(pr.gain[:, src], pr.free[src], prev[None], detour_p)
        t = np.arange(moves.size)
        p = np.where(moves >= 0, probs[:, t, np.maximum(moves, 0)], 0.0)  # a jump: impossible
        return _log(p)

    def goal_posterior(self, walk: Walk) -> FloatArray:
        """``(P, G)`` the ideal posterior over the current goal after each pose."""
        cells, prefix = self.cells_of(walk)
        if walk.kind == "change":
            post = self._change_posterior(cells)
        else:
            detour = self.cfg.detour_p if walk.kind == "suboptimal" else 0.0
            lik = self.step_log_likelihoods(cells, detour)
            cum = np.concatenate([np.zeros((lik.shape[0], 1)), np.cumsum(lik, axis=1)], axis=1)
            post = _softmax((self._log_start[:, cells[0]][:, None] + cum).T)
        out: FloatArray = post[prefix]
        return out

    def _change_posterior(self, cells: IntArray) -> FloatArray:
        """``(M + 1, G)`` posterior over the current goal of a change walk, after each move."""
        joint = self._change_log_joint(cells)
        out: FloatArray = np.zeros_like(joint)
        for t in range(joint.shape[0]):
            out[t] = _softmax(joint[t])
        return out

    def _directed_log_joint(self, cells: IntArray, detour_p: float) -> FloatArray:
        """``(M + 1, G)`` ``ln P(c_0..t, g)`` of a goal-directed walk that is not a change
        walk, after each move (``detour_p``: the ``suboptimal`` kind's; 0 otherwise)."""
        lik = self.step_log_likelihoods(cells, detour_p)
        n = lik.shape[0]
        cum = np.concatenate([np.zeros((n, 1)), np.cumsum(lik, axis=1)], axis=1)
        out: FloatArray = (self._log_start[:, cells[0]][:, None] + cum - math.log(n)).T
        return out

    def _change_log_joint(self, cells: IntArray) -> FloatArray:
        """``(M + 1, G)`` ``ln P(c_0..t, current goal g)`` of a change walk, after each move.

        Hypotheses ``(A, k, B)``: weight ``P(A) P(c_0 | A) Π_{i<k} P_A(m_i) P(k | A)
        P(B | A, c_k) Π_{k≤i<t} P_B(m_i)`` when switched (``k < t``), and ``P(A) P(c_0 | A)
        Π_{i<t} P_A(m_i) P(k ≥ t | A)`` before.
        """
        pr = self.process
        n = pr.dist.shape[0]
        lik = self.step_log_likelihoods(cells)  # (G, M)
        n_moves = lik.shape[1]
        cum = np.concatenate([np.zeros((n, 1)), np.cumsum(lik, axis=1)], axis=1)  # (G, M+1)
        base = self._log_start[:, cells[0]] - math.log(n)  # (G,)
        log_pk = np.full((n, n_moves + 1), LOG_ZERO)
        log_later = np.full((n, n_moves + 2), LOG_ZERO)  # ln P(k >= t | A), t = 0..M+1
        for a in range(n):
            m_a = pr.n_moves(a, int(cells[0]))
            if m_a < 1:
                continue
            pk = switch_probabilities(m_a, self.cfg.change_window)
            span = min(pk.size, n_moves + 1)
            log_pk[a, :span] = _log(pk[:span])
            tail = np.cumsum(pk[::-1])[::-1]  # P(k >= t), t = 0..m_a
            span = min(tail.size, n_moves + 2)
            log_later[a, :span] = _log(np.minimum(tail[:span], 1.0))
        # ln P(B | A, c_k): uniform over the other goals not on the cell
        on_cell = pr.dist[:, cells] > 0  # (G, M+1), goal b not on cell k (and reachable)
        other = on_cell[None, :, :] & ~np.eye(n, dtype=bool)[:, :, None]  # (A, B, k)
        count = other.sum(axis=1, keepdims=True)
        log_b = np.where(other, -np.log(np.maximum(count, 1)), LOG_ZERO)  # (A, B, k)
        # x[k, A, B]: switched at k, before the B leg's moves i >= k
        x = (
            (base[:, None] + cum + log_pk)[:, None, :]  # (A, 1, k)
            + log_b
            - cum[None, :, :]  # (1, B, k): subtract the B leg's moves before k
        ).transpose(2, 0, 1)
        y = np.logaddexp.reduce(x, axis=1)  # (k, B)
        z = np.logaddexp.accumulate(y, axis=0)  # (k, B): k' <= k
        out = np.zeros((n_moves + 1, n))
        for t in range(n_moves + 1):
            before = base + cum[:, t] + log_later[:, t]  # current goal A, not yet switched
            after = z[t - 1] + cum[:, t] if t > 0 else np.full(n, LOG_ZERO)
            out[t] = np.logaddexp(before, after)
        return out

    def kind_prior(self) -> dict[str, float]:
        """``P(κ)`` of each goal-directed kind: its share of the goal-directed walks the
        configuration makes (``n_per_kind`` each, ``n_change``)."""
        counts = {k: float(self.cfg.n_per_kind) for k in GOAL_DIRECTED}
        counts["change"] = float(self.cfg.n_change)
        total = sum(counts.values())
        return {k: c / total for k, c in counts.items() if c > 0}

    def _noise_log_likelihoods(self, walk: Walk, cells: IntArray, prefix: IntArray) -> FloatArray:
        """``(2, P)`` cumulative ``ln`` density of the pose noise up to each pose: row 0 at
        the configuration's ``σ``, row 1 at its ``noisy_*`` ``σ``."""
        cs = self.layout.cell_size_m
        ox, oy = self.layout.origin_m
        xy = self.process.xy[cells[prefix]]  # (P, 2) cell of each pose
        offsets = (
            np.array([[p.x_m - ox, p.y_m - oy] for p in walk.poses], dtype=np.float64)
            - (xy + 0.5) * cs
        )
        clip = 0.3 * cs
        at_clip = np.abs(offsets) >= clip - 1e-9 * cs
        ideal_heading = np.array(headings([(int(x), int(y)) for x, y in xy]))
        seen = np.array([math.nan if p.heading_rad is None else p.heading_rad for p in walk.poses])
        error = np.remainder(seen - ideal_heading + math.pi, 2.0 * math.pi) - math.pi
        out = np.zeros((2, len(walk.poses)))
        cfg = self.cfg
        for row, (sigma, sigma_deg) in enumerate(
            ((cfg.pos_sigma_m, cfg.heading_sigma_deg),
             (cfg.noisy_pos_sigma_m, cfg.noisy_heading_sigma_deg))
        ):  # fmt: skip
            tail = math.log(0.5 * math.erfc(clip / (sigma * math.sqrt(2.0))))
            inner = -0.5 * (offsets / sigma) ** 2 - math.log(sigma * math.sqrt(2.0 * math.pi))
            pos = np.where(at_clip, tail, inner).sum(axis=1)
            sh = math.radians(sigma_deg)
            head = -0.5 * (error / sh) ** 2 - math.log(sh * math.sqrt(2.0 * math.pi))
            out[row] = np.cumsum(pos + np.nan_to_num(head))
        return out

    def _stand_log_likelihoods(self, prefix: IntArray) -> FloatArray:
        """``(2, P)`` ``ln P`` of how long the walker stood in each cell, up to each pose:
        row 0 for the kinds that move at every pose (``LOG_ZERO`` once a pose repeats a cell),
        row 1 for ``noisy`` (a pause of 1-3 further poses after a cell with ``pause_p``; the
        current cell's stand so far counts as at least its length)."""
        p = self.cfg.pause_p
        done = [0.0, math.log1p(-p)] + [math.log(p / 3.0)] * 3  # a stand of r poses, ended
        so_far = [0.0, 0.0, math.log(p), math.log(2.0 * p / 3.0), math.log(p / 3.0)]
        n = prefix.size
        out = np.zeros((2, n))
        run, ended, repeats = 0, 0.0, 0
        for j in range(n):
            if j > 0 and prefix[j] == prefix[j - 1]:
                run += 1
                repeats += 1
            else:
                if run:
                    ended += done[run] if run < len(done) else LOG_ZERO
                run = 1
            out[0, j] = LOG_ZERO if repeats else 0.0
            out[1, j] = ended + (so_far[run] if run < len(so_far) else LOG_ZERO)
        return out

    def untold_posterior(self, walk: Walk, prior: Mapping[str, float] | None = None) -> FloatArray:
        """``(P, G)`` the exact posterior over the current goal after each pose, not told the
        walk's kind (module docstring).

        Args:
            walk: A goal-directed walk (its kind is not read).
            prior: ``P(κ)`` over ``shortest, noisy, suboptimal, change`` (default
                :meth:`kind_prior`); kinds left out have prior 0.
        """
        prior = self.kind_prior() if prior is None else prior
        cells, prefix = self.cells_of(walk)
        noise = self._noise_log_likelihoods(walk, cells, prefix)
        stand = self._stand_log_likelihoods(prefix)
        joints: dict[str, FloatArray] = {}

        def joint(kind: str) -> FloatArray:  # shortest and noisy walks share the moves' rule
            rule = "shortest" if kind == "noisy" else kind
            if rule not in joints:
                joints[rule] = (
                    self._change_log_joint(cells)
                    if rule == "change"
                    else self._directed_log_joint(
                        cells, self.cfg.detour_p if rule == "suboptimal" else 0.0
                    )
                )
            return joints[rule]

        total: FloatArray | None = None
        for kind, share in prior.items():
            if share <= 0.0:
                continue
            noisy = int(kind == "noisy")
            term = joint(kind)[prefix] + (math.log(share) + noise[noisy] + stand[noisy])[:, None]
            total = term if total is None else np.logaddexp(total, term)
        if total is None:
            raise ValueError("the kind prior gives no kind a positive share")
        return _softmax(total)
