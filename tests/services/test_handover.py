import math

import pytest

from services.tracker.handover import (
    WorkerBuffer,
    keep_handover,
    newest_state,
    pending_poses,
    resume_track,
)
from shared.core.intent import IntentModel, Track, advance, new_track
from shared.core.motion import Pose
from shared.core.params import ModelParams
from shared.core.policy import build_policy
from shared.wire import TrackHandover, encode, intent_estimate, track_state
from tests.helpers import layout_from_rows

LAY = layout_from_rows(["......", ".##...", "......"], {"a": (5, 2), "b": (0, 0)})
WALK = [
    Pose(0.0, 0.5, 2.5, 0.0),
    Pose(1.0, 2.5, 2.5, 0.0),  # two cells: two steps from one pose
    Pose(2.0, 3.5, 2.5, 0.0),
    Pose(3.0, 4.5, 2.5, 0.0),
    Pose(4.0, 4.5, 1.5, -math.pi / 2),
]


@pytest.fixture(scope="module")
def model() -> IntentModel:
    return IntentModel(LAY, build_policy(LAY, ModelParams()))


def published(
    model: IntentModel, poses: list[Pose], track: Track | None = None, seq: int = 0
) -> tuple[list[bytes], Track, int]:
    """What a tracker publishes for ``poses`` from ``track`` (new) and ``seq``: payloads, final
    track, last seq."""
    track, out = track or new_track(model), []
    for pose in poses:
        result = advance(model, track, pose)
        assert result.rejection is None
        track = result.track
        for step in result.outcomes():
            seq += 1
            msg = intent_estimate(model, step, worker_id="w", layout_id="L", seq=seq)
            out.append(encode(msg))
    return out, track, seq


def test_resumes_from_the_last_resumable_estimate(model: IntentModel) -> None:
    payloads, track, seq = published(model, WALK[:2])
    assert len(payloads) == 2  # the second pose revealed two steps (the first pose none)
    buf = WorkerBuffer(8, 0.0)
    buf.intents.append(payloads[0])  # the last step of pose 2 never arrived
    assert newest_state(buf) is None  # a mid-pose state is not resumed from
    buf.intents.append(payloads[1])
    found = newest_state(buf)
    assert found is not None and found.seq == seq and found.goal_ids == ("a", "b")
    resumed = resume_track(found, model, "L")
    assert resumed.motion == track.motion
    assert resumed.belief.delta.tolist() == track.belief.delta.tolist()


def test_a_handover_message_wins_when_it_is_at_least_as_new(model: IntentModel) -> None:
    payloads, track, seq = published(model, WALK[:3])
    _, earlier, _ = published(model, WALK[:2])
    buf = WorkerBuffer(8, 0.0)
    buf.intents.extend(payloads)
    h = TrackHandover(
        worker_id="w", layout_id="L", goal_ids=["a", "b"], seq=seq,
        track=track_state(track), instance="t1",
    )  # fmt: skip
    buf.handover = encode(h)
    found = newest_state(buf)
    assert found is not None and found.state == h.track
    older = h.model_copy(update={"seq": seq - 1, "track": track_state(earlier)})
    buf.handover = encode(older)
    found = newest_state(buf)
    assert found is not None and found.seq == seq and found.state != older.track


def test_pending_poses_are_those_after_the_state(model: IntentModel) -> None:
    buf = WorkerBuffer(3, 0.0)
    for t in (1.0, 2.0, 3.0, 4.0):
        buf.poses.append(("k", f'{{"t_s": {t}, "x_m": 0, "y_m": 0}}'.encode()))
    buf.poses.append(("k", b"{not json"))
    assert [p for _, p in pending_poses(buf, None)][-1] == b"{not json"
    assert len(pending_poses(buf, None)) == 3  # bounded
    kept = pending_poses(buf, 3.0)
    assert [p for _, p in kept] == [b'{"t_s": 4.0, "x_m": 0, "y_m": 0}', b"{not json"]
    assert pending_poses(None, 1.0) == []


def test_resuming_and_replaying_equals_tracking_without_a_break(model: IntentModel) -> None:
    payloads, _, _ = published(model, WALK[:3])
    whole, _, _ = published(model, WALK)
    buf = WorkerBuffer(8, 0.0)
    buf.intents.extend(payloads)
    found = newest_state(buf)
    assert found is not None
    out, _, _ = published(model, WALK[3:], resume_track(found, model, "L"), found.seq)
    assert payloads + out == whole


def test_garbage_from_the_bus_is_never_resumed_from(model: IntentModel) -> None:
    payloads, _, seq = published(model, WALK[:3])
    buf = WorkerBuffer(8, 0.0)
    buf.intents.extend([*payloads, b"{not json", b'{"seq": 99}', b"[]"])
    buf.handover = b'{"worker_id": "w", "seq": 1000}'  # missing fields
    found = newest_state(buf)
    assert found is not None and found.seq == seq  # the newest valid estimate
    assert newest_state(WorkerBuffer(8, 0.0)) is None


def test_the_state_with_the_highest_seq_wins_whatever_the_arrival_order(
    model: IntentModel,
) -> None:
    # two trackers published for the worker during a take-over, and the lagging one's
    # estimate of an earlier pose arrived last
    payloads, track, seq = published(model, WALK[:3])
    lagging, _, _ = published(model, WALK[:2])
    buf = WorkerBuffer(8, 0.0)
    buf.intents.extend([*payloads, lagging[-1]])
    found = newest_state(buf)
    assert found is not None and found.seq == seq
    assert resume_track(found, model, "L").motion == track.motion


def test_an_older_handover_never_replaces_a_newer_one(model: IntentModel) -> None:
    _, track, seq = published(model, WALK[:3])
    _, earlier, _ = published(model, WALK[:2])
    newer = TrackHandover(
        worker_id="w", layout_id="L", goal_ids=["a", "b"], seq=seq,
        track=track_state(track), instance="t1",
    )  # fmt: skip
    older = newer.model_copy(update={"seq": seq - 1, "track": track_state(earlier)})
    buf = WorkerBuffer(8, 0.0)
    assert keep_handover(buf, encode(newer))
    assert not keep_handover(buf, encode(older))
    assert not keep_handover(buf, b"{not json")
    found = newest_state(buf)
    assert found is not None and found.source == "handover" and found.state == newer.track
    assert keep_handover(buf, encode(newer.model_copy(update={"seq": seq + 1})))
