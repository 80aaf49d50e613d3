"""Rules docs/contract.md states exactly, checked against the code that applies them."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from services.tracker.membership import owner, weight
from services.tracker.stats import REJECTION_CODES
from shared.core.carry import carry_belief
from shared.core.intent import Belief, IntentModel, advance, new_track
from shared.core.motion import MotionState, Pose, ingest_pose
from shared.core.params import ModelParams, TrackingParams
from shared.core.policy import build_policy
from tests.helpers import layout_from_rows

ROOT = Path(__file__).resolve().parents[2]
CONTRACT = (ROOT / "docs" / "contract.md").read_text()


def test_the_rendezvous_weight_is_the_documented_byte_encoding() -> None:
    """blake2b, 8-byte digest, of UTF-8 ``instance``, one NUL byte, UTF-8 ``worker_id``; the
    digest read as a big-endian unsigned integer; the highest weight wins."""
    for inst, worker in (("t1", "w1"), ("t2", "w1"), ("host-7", "sim-3")):
        data = inst.encode() + b"\x00" + worker.encode()
        digest = hashlib.blake2b(data, digest_size=8).digest()
        assert weight(inst, worker) == int.from_bytes(digest, "big")
    # the worked example of the contract
    assert f"{weight('t1', 'w1'):016x}" == "e8da9ea8f983930b"
    assert f"{weight('t2', 'w1'):016x}" == "6893eaaf7eff7c80"
    assert "e8da9ea8f983930b" in CONTRACT and "6893eaaf7eff7c80" in CONTRACT
    assert owner("w1", {"t1", "t2"}) == "t1"


def test_every_pose_rejection_code_is_documented() -> None:
    table = CONTRACT.split("<!-- codes:pose -->")[1].split("<!-- /codes -->")[0]
    documented = [line.split("`")[1] for line in table.splitlines() if line.startswith("| `")]
    assert sorted(documented) == sorted(REJECTION_CODES)


def wall_layout(height: int):  # type: ignore[no-untyped-def]
    """Columns 0 and 2 joined only across the top row: from (0, 0) to (2, 0) the walk is
    ``2 * (height - 1) + 2`` moves although the cells are 2 m apart."""
    rows = ["..." if y == 0 else ".#." for y in range(height)]
    return layout_from_rows(rows, {"g": (2, 0)})


def test_the_unreachable_step_bound() -> None:
    """``2 * ceil((max_speed_mps * dt + cell_size_m) / cell_size_m) + 2`` moves: 22 for 3 s
    at 3 m/s on 1 m cells. A 22-move walk is accepted, a 24-move one refused."""
    p = TrackingParams()
    start = Pose(0.0, 0.5, 0.5, 0.0)
    there = Pose(3.0, 2.5, 0.5, 0.0)
    for height, ok in ((11, True), (12, False)):
        lay = wall_layout(height)
        st, _, rej = ingest_pose(lay, p, MotionState(), start, 4)
        assert rej is None
        _, steps, rej = ingest_pose(lay, p, st, there, 4)
        if ok:
            assert rej is None and sum(s.action.name != "TURN_CCW" for s in steps) >= 22
        else:
            assert rej is not None and rej.code == "unreachable_step"
            assert "at most 22 moves" in rej.message and "dt = 3.000 s" in rej.message


def test_a_new_goal_starts_at_the_smallest_old_goal_score_removed_goals_included() -> None:
    old = Belief(delta=np.array([0.6, 0.05, 0.3, 0.05]), recent=(), step=3)
    carried = carry_belief(old, ("a", "b"), ("a", "c"))  # b removed, c added
    raw = np.array([0.6, 0.05, 0.3, 0.05])  # c gets b's 0.05 although b is gone
    assert np.allclose(carried.delta, raw / raw.sum())


def test_most_likely_ties_go_to_the_first_in_layout_order() -> None:
    lay = layout_from_rows([".........."] * 3, {"b": (9, 1), "a": (9, 1)})  # twin goals
    model = IntentModel(lay, build_policy(lay, ModelParams()))
    track, names = new_track(model), []
    for i in range(8):
        track, ests, rej = advance(model, track, Pose(float(i), 0.5 + i, 1.5, 0.0))
        assert rej is None
        names += [e.most_likely for e in ests]
    assert track.belief.delta[0] == track.belief.delta[1] > track.belief.delta[2]
    assert names[-1] == "b"


def test_ups_default_layout_is_documented() -> None:
    doc = json.loads((ROOT / "examples" / "paper" / "layout.json").read_text())
    assert f"`examples/paper/layout.json` (id `{doc['name']}`)" in CONTRACT
