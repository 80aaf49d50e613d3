"""The JSON record of one HMM step, shared by ``replay`` and the tracker (whose
``IntentEstimate`` is this record plus identity, ``seq`` and the resumable state)."""

from __future__ import annotations

from typing import Any

from shared.core.intent import Estimate, IntentModel


def estimate_record(model: IntentModel, est: Estimate, worker: str | None = None) -> dict[str, Any]:
    """One output line of ``aislesight replay`` (field order is part of the contract): the
    step, its action and states, the observation, consistency and probabilities by name, the
    most likely state and ``phi``. The estimate's emission row, backpointers, belief and
    log-normaliser stay in the core.

    Args:
        model: The model the estimate was made with (gives goal and hidden-state names).
        est: The estimate.
        worker: Included as ``"worker"`` when given.
    """
    goals = model.layout.goal_ids
    m = est.motion
    rec: dict[str, Any] = {}
    if worker is not None:
        rec["worker"] = worker
    rec.update(
        step=est.step,
        t_s=m.t_s,
        detected_t_s=m.detected_t_s,
        cell=list(m.cell),
        heading=m.heading,
        next_cell=list(m.next_cell),
        next_heading=m.next_heading,
        action=m.action.wire_name,
        observation={g: float(v) for g, v in zip(goals, est.observation, strict=True)},
        consistent={g: bool(v) for g, v in zip(goals, est.consistent, strict=True)},
        probabilities={
            n: float(v) for n, v in zip(model.state_names, est.probabilities, strict=True)
        },
        most_likely=est.most_likely,
        phi=est.phi,
    )
    return rec
