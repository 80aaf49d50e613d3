"""The paper's narrative (Section 4) as checks over ``replay`` records.

Each check returns the list of its failures (empty when the claim holds), so the tests can
assert them one by one and ``bench/paper_sensitivity.py`` can sweep model parameters.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from itertools import pairwise
from typing import Any

Record = dict[str, Any]


def _p(steps: Sequence[Record], k: int, name: str) -> float:
    return float(steps[k - 1]["probabilities"][name])


def _c(steps: Sequence[Record], k: int) -> dict[str, bool]:
    return dict(steps[k - 1]["consistent"])


def states_named_by_the_paper(steps: Sequence[Record]) -> list[str]:
    """State 1 = (5, 5, 3pi/2), state 6 = (8, 5, 0), state 25 = (16, 7, pi/4); 36 steps."""
    bad = []
    if len(steps) != 36:
        return [f"expected 36 steps, got {len(steps)}"]
    for k, cell, heading in ((1, [5, 5], 6), (6, [8, 5], 0), (25, [16, 7], 1)):
        if steps[k - 1]["cell"] != cell or steps[k - 1]["heading"] != heading:
            bad.append(f"state {k} is {steps[k - 1]['cell']}/{steps[k - 1]['heading']}")
    for k, step in enumerate(steps, start=1):
        if step["step"] != k or step["t_s"] != k - 1:
            bad.append(f"step {k}: numbering or time {step['step']}, {step['t_s']}")
        if not math.isclose(sum(step["probabilities"].values()), 1.0):
            bad.append(f"step {k}: probabilities do not sum to 1")
    return bad


def start_consistent_with_all(steps: Sequence[Record]) -> list[str]:
    """Steps 1-6 consistent with every hypothesis; every goal's probability rises."""
    bad = [
        f"step {k} inconsistent: {_c(steps, k)}"
        for k in range(1, 7)
        if not all(_c(steps, k).values())
    ]
    for k in range(1, 7):
        for g in ("G1", "G2", "G3"):
            before = 0.0 if k == 1 else _p(steps, k - 1, g)
            if not _p(steps, k, g) > before:
                bad.append(f"step {k}: P({g}) does not rise")
    return bad


def heads_for_g3(steps: Sequence[Record]) -> list[str]:
    """Steps 7-12 consistent only with H3; P(G3) rises steeply, P(G1), P(G2) fall."""
    bad = [
        f"step {k}: consistent {_c(steps, k)}"
        for k in range(7, 13)
        if _c(steps, k) != {"G1": False, "G2": False, "G3": True}
    ]
    bad += [
        f"step {k}: P({g}) not below step 6"
        for k in range(7, 13)
        for g in ("G1", "G2")
        if not _p(steps, k, g) < _p(steps, 6, g)
    ]
    if not _p(steps, 7, "G3") - _p(steps, 6, "G3") > 0.5:
        bad.append("P(G3) does not rise steeply at step 7")
    bad += [f"step {k}: P(G3) <= 0.8" for k in range(8, 13) if not _p(steps, k, "G3") > 0.8]
    bad += [f"P({g}) at step 12 >= 0.05" for g in ("G1", "G2") if not _p(steps, 12, g) < 0.05]
    return bad


def leaves_g3(steps: Sequence[Record]) -> list[str]:
    """Step 13: `right`, inconsistent with H3; P(G3) ~ 0 and P(unknown) > P(G2)."""
    bad = []
    if steps[12]["action"] != "right" or _c(steps, 13)["G3"]:
        bad.append(f"step 13 is {steps[12]['action']}, consistent {_c(steps, 13)}")
    if not _p(steps, 13, "G3") < 0.01:
        bad.append(f"P(G3) at step 13 is {_p(steps, 13, 'G3'):.3f}")
    if not _p(steps, 13, "unknown") > _p(steps, 13, "G2"):
        bad.append("P(unknown) <= P(G2) at step 13")
    return bad


def settles_on_g2(steps: Sequence[Record]) -> list[str]:
    """Steps 14-18 consistent with H2; P(G2) rises and holds in [0.80, 0.90] to step 25."""
    bad = [f"step {k} inconsistent with H2" for k in range(14, 19) if not _c(steps, k)["G2"]]
    bad += [
        f"step {k}: P(G2) does not rise"
        for k in range(15, 19)
        if not _p(steps, k, "G2") > _p(steps, k - 1, "G2")
    ]
    bad += [
        f"step {k}: P(G2) = {_p(steps, k, 'G2'):.3f}"
        for k in range(18, 26)
        if not 0.80 <= _p(steps, k, "G2") <= 0.90
    ]
    return bad


def dead_end_is_irrational(steps: Sequence[Record]) -> list[str]:
    """Step 31 turns towards a dead end; P(irrational) then rises to >= 0.95."""
    bad = []
    if steps[30]["action"] not in ("turn_cw", "turn_ccw"):
        bad.append(f"step 31 is {steps[30]['action']}")
    irr = [_p(steps, k, "irrational") for k in range(31, len(steps) + 1)]
    if any(b < a for a, b in pairwise(irr)):
        bad.append(f"P(irrational) not rising from step 31: {[round(v, 3) for v in irr]}")
    if not (irr[0] < 0.01 and irr[-1] >= 0.95):
        bad.append(f"P(irrational) from {irr[0]:.3f} to {irr[-1]:.3f}")
    if steps[-1]["most_likely"] != "irrational":
        bad.append("the last estimate is not 'irrational'")
    return bad


CLAIMS: tuple[Callable[[Sequence[Record]], list[str]], ...] = (
    states_named_by_the_paper,
    start_consistent_with_all,
    heads_for_g3,
    leaves_g3,
    settles_on_g2,
    dead_end_is_irrational,
)
