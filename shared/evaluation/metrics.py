"""Evaluation metrics: pure functions over arrays of per-step goal probabilities.

Conventions (stated in ``docs/evaluation.md``):

* A walk's estimates are a ``(T, N)`` array of **goal probabilities**, one row per HMM step, the
  probabilities of the ``N`` goal states renormalised to sum 1 over the goals
  (:func:`goal_probabilities`); ``unknown`` and ``irrational`` are left out.
* **Fraction observed.** The estimate "at fraction ``f``" of a walk with ``T >= 1`` steps is the
  one after ``k = ceil(f * T)`` steps (``k`` clamped to ``[1, T]``), i.e. row ``k - 1``. A walk
  with no steps has no estimate at any fraction; it is counted separately, never as a hit.
* **Top-1 credit.** The true goal scores ``1 / m`` when it is among the ``m`` goals tied (within
  ``TIE_TOL``) for the highest probability, else 0 (the expected hit rate of a random tie-break).
* **First.** The true goal is *first* when its probability exceeds every other goal's by more
  than ``TIE_TOL`` (a tie is not first).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
TIE_TOL = 1e-12
LOG_LOSS_CLIP = 1e-6


def goal_probabilities(probabilities: npt.ArrayLike, n_goals: int) -> FloatArray:
    """Renormalise the goal states' probabilities over the goals.

    Args:
        probabilities: ``(T, N+2)`` (or ``(T, N)``) hidden-state probabilities, goals first.
        n_goals: ``N``.

    Returns:
        ``(T, N)``: each row sums to 1; a row whose goal mass is 0 becomes uniform ``1 / N``.
    """
    p = np.asarray(probabilities, dtype=np.float64).reshape(-1, np.shape(probabilities)[-1])
    g = p[:, :n_goals]
    total = g.sum(axis=1, keepdims=True)
    safe = np.where(total > 0.0, total, 1.0)
    out: FloatArray = np.where(total > 0.0, g / safe, 1.0 / n_goals)
    return out


def checkpoint_row(n_steps: int, fraction: float) -> int | None:
    """Row index of the estimate at ``fraction`` of a walk with ``n_steps`` steps.

    Args:
        n_steps: ``T``, number of estimates.
        fraction: ``f`` in ``(0, 1]``.

    Returns:
        ``ceil(f T) - 1`` clamped to ``[0, T - 1]``; ``None`` when ``T == 0``.
    """
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must be in (0, 1], got {fraction}")
    if n_steps <= 0:
        return None
    k = math.ceil(fraction * n_steps - 1e-9)
    return min(max(k, 1), n_steps) - 1


def top1_credit(row: npt.ArrayLike, true_goal: int) -> float:
    """``1 / m`` if the true goal is among the ``m`` tied best goals, else 0.

    Args:
        row: ``(N,)`` goal probabilities (or any scores: higher is better).
        true_goal: Index of the true goal.
    """
    r = np.asarray(row, dtype=np.float64)
    best = r.max()
    tied = r >= best - TIE_TOL
    return float(1.0 / tied.sum()) if tied[true_goal] else 0.0


def is_first(row: npt.ArrayLike, goal: int) -> bool:
    """True when ``goal`` beats every other goal by more than ``TIE_TOL``."""
    r = np.asarray(row, dtype=np.float64)
    others = np.delete(r, goal)
    return bool(others.size == 0 or r[goal] > others.max() + TIE_TOL)


def top1_at_fractions(
    goal_probs: npt.ArrayLike, true_goal: int, fractions: Sequence[float]
) -> FloatArray:
    """Top-1 credit at each fraction observed.

    Args:
        goal_probs: ``(T, N)`` goal probabilities per step.
        true_goal: Index of the true goal.
        fractions: The fractions ``f`` in ``(0, 1]``.

    Returns:
        ``(len(fractions),)`` credits in ``[0, 1]``; all NaN when ``T == 0``.
    """
    p = np.asarray(goal_probs, dtype=np.float64)
    out = np.full(len(fractions), np.nan)
    for i, f in enumerate(fractions):
        row = checkpoint_row(p.shape[0], f)
        if row is not None:
            out[i] = top1_credit(p[row], true_goal)
    return out


def stays_first_from(goal_probs: npt.ArrayLike, goal: int, start: int = 0) -> int | None:
    """First row ``r >= start`` from which ``goal`` is first at every later row.

    Args:
        goal_probs: ``(T, N)`` goal probabilities.
        goal: Goal index.
        start: First row considered.

    Returns:
        The row, or ``None`` when ``goal`` is not first at the last row (or ``start >= T``).
    """
    p = np.asarray(goal_probs, dtype=np.float64)
    first = [is_first(p[r], goal) for r in range(start, p.shape[0])]
    if not first or not first[-1]:
        return None
    r = len(first) - 1
    while r > 0 and first[r - 1]:
        r -= 1
    return start + r


def convergence_fraction(goal_probs: npt.ArrayLike, true_goal: int) -> float | None:
    """Fraction observed after which the true goal stays first.

    Returns:
        ``k / T`` with ``k`` the number of steps after which the true goal is first at every
        later step (``k = 1`` if it is first throughout); ``None`` ("never") when it is not
        first after the last step or there are no steps.
    """
    p = np.asarray(goal_probs, dtype=np.float64)
    row = stays_first_from(p, true_goal)
    return None if row is None else (row + 1) / p.shape[0]


def brier_score(row: npt.ArrayLike, true_goal: int) -> float:
    """Multi-class Brier score ``sum_g (p_g - [g = true])^2`` of ``(N,)`` goal probabilities."""
    r = np.asarray(row, dtype=np.float64)
    target = np.zeros_like(r)
    target[true_goal] = 1.0
    return float(((r - target) ** 2).sum())


def log_loss(row: npt.ArrayLike, true_goal: int, clip: float = LOG_LOSS_CLIP) -> float:
    """``-ln(max(p_true, clip))`` of ``(N,)`` goal probabilities (natural log)."""
    p = float(np.asarray(row, dtype=np.float64)[true_goal])
    return -math.log(min(1.0, max(p, clip)))


def change_of_mind_delay(goal_probs: npt.ArrayLike, new_goal: int, switch_row: int) -> int | None:
    """Steps from the switch until the new goal is first and stays first.

    Args:
        goal_probs: ``(T, N)`` goal probabilities.
        new_goal: Index of the goal after the switch.
        switch_row: Row of the first estimate made from a pose after the switch.

    Returns:
        ``r - switch_row`` for the first row ``r >= switch_row`` from which the new goal stays
        first (0: first immediately); ``None`` ("never") otherwise.
    """
    row = stays_first_from(goal_probs, new_goal, switch_row)
    return None if row is None else row - switch_row


def first_loses_first(goal_probs: npt.ArrayLike, old_goal: int, switch_row: int) -> int | None:
    """Steps from the switch until the old goal is first no longer.

    Returns:
        ``r - switch_row`` for the first row ``r >= switch_row`` at which ``old_goal`` is not
        first; ``None`` when it stays first to the end.
    """
    p = np.asarray(goal_probs, dtype=np.float64)
    for r in range(switch_row, p.shape[0]):
        if not is_first(p[r], old_goal):
            return r - switch_row
    return None


def auroc(positive: npt.ArrayLike, negative: npt.ArrayLike) -> float:
    """Area under the ROC curve: P(score of a positive > score of a negative), ties count 1/2.

    Args:
        positive: ``(P,)`` scores of the positive class (here: aimless walks).
        negative: ``(Q,)`` scores of the negative class (goal-directed walks).

    Returns:
        The AUROC in ``[0, 1]``; NaN when either class is empty.
    """
    pos = np.asarray(positive, dtype=np.float64).ravel()
    neg = np.asarray(negative, dtype=np.float64).ravel()
    if pos.size == 0 or neg.size == 0:
        return math.nan
    greater = (pos[:, None] > neg[None, :]).sum()
    ties = (pos[:, None] == neg[None, :]).sum()
    return float((greater + 0.5 * ties) / (pos.size * neg.size))


def median_with_never(values: Sequence[float | None]) -> float | None:
    """Median where ``None`` ("never") counts as larger than any number.

    Returns:
        The median, ``None`` when it falls on a "never" (or there are no values).
    """
    if not values:
        return None
    keyed = sorted(math.inf if v is None else float(v) for v in values)
    n = len(keyed)
    mid = keyed[(n - 1) // 2] if n % 2 else 0.5 * (keyed[n // 2 - 1] + keyed[n // 2])
    return None if math.isinf(mid) else mid


def nanmean(values: npt.ArrayLike) -> float:
    """Mean ignoring NaN; NaN when nothing is left."""
    v = np.asarray(values, dtype=np.float64)
    v = v[~np.isnan(v)]
    return float(v.mean()) if v.size else math.nan


def reliability_bins(
    confidence: Sequence[float], credit: Sequence[float], n_bins: int = 10
) -> dict[str, list[float]]:
    """Sums for a reliability diagram of the top-ranked goal.

    Args:
        confidence: ``(K,)`` probability of the top-ranked goal of each estimate.
        credit: ``(K,)`` its :func:`top1_credit` (1 hit, 0 miss, ``1/m`` tie).
        n_bins: Equal-width bins over ``[0, 1]`` (1 falls in the last).

    Returns:
        ``{"count", "confidence", "credit"}``: per bin the number of estimates and the sums of
        their confidence and credit (sums, so bins of several runs add up).
    """
    c = np.asarray(confidence, dtype=np.float64)
    k = np.asarray(credit, dtype=np.float64)
    b = np.minimum((c * n_bins).astype(np.int64), n_bins - 1)
    return {
        "count": np.bincount(b, minlength=n_bins).astype(float).tolist(),
        "confidence": np.bincount(b, weights=c, minlength=n_bins).tolist(),
        "credit": np.bincount(b, weights=k, minlength=n_bins).tolist(),
    }
