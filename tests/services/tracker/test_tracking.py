"""One pose through the core (``track_pose``) and the backlog held while no tables are loaded."""

from __future__ import annotations

import json

import numpy as np
import pytest

from services.tracker.tracking import Backlog, Held, track_pose
from services.tracker.workers import Slot
from shared.core.intent import IntentModel, advance, new_track
from shared.core.motion import Pose
from shared.core.params import ModelParams
from shared.core.policy import build_policy
from shared.estimate_record import estimate_record
from shared.wire import PoseSample
from tests.helpers import layout_from_rows

LAY = layout_from_rows(["......", ".##...", "......"], {"a": (5, 2), "b": (0, 0)})
MODEL = IntentModel(LAY, build_policy(LAY, ModelParams()))
POSES = [Pose(0.0, 0.5, 2.5, 0.0), Pose(1.0, 1.5, 2.5, 0.0), Pose(2.0, 2.5, 2.5, 0.0)]


def sample(p: Pose) -> PoseSample:
    return PoseSample(t_s=p.t_s, x_m=p.x_m, y_m=p.y_m, heading_rad=p.heading_rad)


def test_track_pose_is_advance_with_a_seq_and_the_last_step_resumable() -> None:
    slot: Slot | None = None
    track, n = new_track(MODEL), 0
    for pose in POSES:
        result = track_pose(MODEL, "L", "w1", slot, sample(pose))
        track, estimates, rejection = advance(MODEL, track, pose)
        assert rejection is None and result.rejected is None and result.slot is not None
        got = [json.loads(b) for b in result.estimates]
        want = [estimate_record(MODEL, e) for e in estimates]
        assert [{k: g[k] for k in w} for g, w in zip(got, want, strict=True)] == want
        assert [g["seq"] for g in got] == list(range(n + 1, n + len(got) + 1))
        assert [g["track"]["resumable"] for g in got] == [False] * (len(got) - 1) + [True] * (
            len(got) > 0
        )
        assert all(g["worker_id"] == "w1" and g["layout_id"] == "L" for g in got)
        n += len(got)
        slot = result.slot
        assert slot.seq == n and slot.track.motion == track.motion
        assert np.array_equal(slot.track.belief.delta, track.belief.delta)
        if got:
            assert slot.latest == result.estimates[-1]
    assert n > 0


def test_a_rejected_pose_leaves_the_slot_as_it_was() -> None:
    first = track_pose(MODEL, "L", "w", None, sample(POSES[0]))
    assert first.slot is not None
    bad = track_pose(MODEL, "L", "w", first.slot, sample(Pose(1.0, 100.0, 2.5, 0.0)))
    assert bad.slot is first.slot and bad.estimates == ()
    assert bad.rejected is not None and bad.rejected[0] == "off_map"


def test_a_rejected_first_pose_starts_no_track() -> None:
    result = track_pose(MODEL, "L", "w", None, sample(Pose(0.0, 1.5, 1.5, 0.0)))
    assert result.slot is None and result.rejected is not None
    assert result.rejected[0] == "in_rack"


def held(worker: str, t_s: float) -> Held:
    return Held(worker, f"k/{worker}", PoseSample(t_s=t_s, x_m=0.5, y_m=0.5), b"", t_s)


def test_the_backlog_drops_the_oldest_beyond_its_cap() -> None:
    b = Backlog(2)
    assert b.hold(held("a", 0.0)) == [] and b.hold(held("b", 1.0)) == []
    (dropped,) = b.hold(held("a", 2.0))
    assert (dropped.worker, dropped.pose.t_s) == ("a", 0.0) and len(b) == 2
    assert b.workers() == {"a", "b"}


def test_the_backlog_gives_a_workers_poses_back_in_order() -> None:
    b = Backlog(10)
    for worker, t in (("a", 0.0), ("b", 1.0), ("a", 2.0)):
        b.hold(held(worker, t))
    assert [h.pose.t_s for h in b.take("a")] == [0.0, 2.0] and b.workers() == {"b"}
    popped = b.pop()
    assert popped is not None and popped.worker == "b" and b.pop() is None
    with pytest.raises(ValueError):
        Backlog(0)
