"""The tracker's fast estimate encoder writes exactly the bytes of the wire model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from shared.core.intent import IntentModel, advance, new_track
from shared.core.motion import Pose
from shared.core.params import HmmParams, ModelParams
from shared.fast.build import build_policy_fast
from shared.layout_file import load_layout
from shared.policy_store import as_stored, policy_key
from shared.trajectory_file import read_trajectory
from shared.wire import encode, encode_estimate, intent_estimate

PAPER = Path(__file__).resolve().parents[2] / "examples" / "paper"


def noisy_walk(seed: int, with_heading: bool) -> list[Pose]:
    """The paper's walk at 10 Hz, interpolated, with 3 cm of noise (heading kept or dropped)."""
    rows = [r.pose for r in read_trajectory(PAPER / "trajectory.csv")]
    rng = np.random.default_rng(seed)
    out = []
    for i in range(10 * (len(rows) - 1)):
        a, b = rows[i // 10], rows[i // 10 + 1]
        f = (i % 10) / 10
        x = a.x_m * (1 - f) + b.x_m * f + rng.normal(0, 0.03)
        y = a.y_m * (1 - f) + b.y_m * f + rng.normal(0, 0.03)
        heading = (a.heading_rad if f < 0.5 else b.heading_rad) if with_heading else None
        out.append(Pose(i / 10, float(x), float(y), heading))
    return out


@pytest.mark.parametrize(
    ("connectivity", "inference", "with_heading"),
    [(4, "viterbi", True), (4, "planning", False), (8, "viterbi", False), (8, "planning", True)],
)
def test_fast_encoder_is_byte_identical(
    connectivity: int, inference: str, with_heading: bool
) -> None:
    layout = load_layout(PAPER / "layout.json").layout
    params = ModelParams(connectivity=connectivity)
    tables = as_stored(build_policy_fast(layout, params), policy_key(layout, params), params)
    model = IntentModel(layout, tables, HmmParams(inference=inference))
    sparse = [r.pose for r in read_trajectory(PAPER / "trajectory.csv")][::3]  # several steps
    checked = held = 0
    for walk in (noisy_walk(connectivity, with_heading), sparse):
        track, seq = new_track(model), 0
        for pose in walk:
            result = advance(model, track, pose)
            assert result.rejection is None
            track = result.track
            for step in result.outcomes():
                seq += 1
                slow = intent_estimate(model, step, worker_id="w-1", layout_id="L", seq=seq)
                fast = encode_estimate(model, step, worker_id="w-1", layout_id="L", seq=seq)
                assert fast == encode(slow)
                checked += 1
                held += not step.resumable
    assert checked >= 20
    assert held >= 1  # steps that are not the last of their pose were covered
