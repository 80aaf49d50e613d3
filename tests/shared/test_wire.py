import json
import math

import numpy as np
import pytest
from pydantic import ValidationError

from shared.core.intent import Belief, IntentModel, StepOutcome, Track, advance, new_track
from shared.core.motion import Pose
from shared.core.params import ModelParams
from shared.core.policy import build_policy
from shared.estimate_record import estimate_record
from shared.wire import (
    ActiveLayout,
    ErrorReply,
    IntentEstimate,
    PolicyStatus,
    PoseSample,
    Rejection,
    ServiceStats,
    TrackState,
    WireError,
    WorkerExpired,
    decode,
    decode_pose,
    encode,
    intent_estimate,
    track_from_state,
    track_state,
)
from tests.helpers import layout_from_rows

LAY = layout_from_rows(["......", ".##...", "......"], {"a": (5, 2), "b": (0, 0)})
WALK = [Pose(0.0, 0.5, 2.5, 0.0), Pose(1.0, 2.5, 2.5, 0.0), Pose(2.0, 3.5, 2.5, 0.0)]
MORE = [Pose(3.0, 4.5, 2.5, 0.0), Pose(4.0, 4.5, 1.5, -math.pi / 2), Pose(6.0, 4.5, 1.5, None)]


@pytest.fixture(scope="module")
def model() -> IntentModel:
    return IntentModel(LAY, build_policy(LAY, ModelParams()))


def test_pose_round_trip_and_defaults() -> None:
    p = PoseSample(t_s=1.5, x_m=2.0, y_m=-3.25, heading_rad=0.5, layout_id="aisle-3")
    assert decode(PoseSample, encode(p)) == p
    q = decode(PoseSample, b'{"schema_version": 1, "t_s": 1, "x_m": 2, "y_m": 3}')
    assert (q.schema_version, q.heading_rad, q.layout_id) == (1, None, None)
    assert q.to_pose() == Pose(1.0, 2.0, 3.0, None)
    assert PoseSample(t_s=1.0, x_m=2.0, y_m=3.0).schema_version == 1  # defaulted in Python


def test_pose_ignores_unknown_fields_and_accepts_newer_versions() -> None:
    for payload in (
        b'{"schema_version": 1, "t_s": 1, "x_m": 2, "y_m": 3, "future_field": [1, 2]}',
        b'{"schema_version": 7, "t_s": 1, "x_m": 2, "y_m": 3, "future_field": [1, 2]}',
    ):
        for q in (decode(PoseSample, payload), decode_pose(payload)):
            assert q.x_m == 2.0 and not hasattr(q, "future_field")


BASE = b'{"schema_version": 1, "t_s": 1, "x_m": 1, "y_m": 1'
STRICT = [
    (b'{"t_s": 1, "x_m": 1, "y_m": 1}', "invalid_payload", "schema_version: Field required"),
    (b'{"schema_version": 1, "t_s": 1, "x_m": true, "y_m": 1}', "invalid_payload", "x_m"),
    (b'{"schema_version": 1, "t_s": 1, "x_m": 1, "y_m": "1.5"}', "invalid_payload", "y_m"),
    (b'{"schema_version": 1, "t_s": false, "x_m": 1, "y_m": 1}', "invalid_payload", "t_s"),
    (BASE + b', "heading_rad": "0"}', "invalid_payload", "heading_rad"),
    (BASE + b', "layout_id": 7}', "invalid_payload", "layout_id"),
    (b'{"schema_version": true, "t_s": 1, "x_m": 1, "y_m": 1}', "invalid_payload", "schema"),
    (b'{"schema_version": "1", "t_s": 1, "x_m": 1, "y_m": 1}', "invalid_payload", "schema"),
    (b'{"schema_version": 1.0, "t_s": 1, "x_m": 1, "y_m": 1}', "invalid_payload", "schema"),
]


@pytest.mark.parametrize(("payload", "code", "text"), STRICT)
def test_poses_are_decoded_strictly(payload: bytes, code: str, text: str) -> None:
    """Booleans and numeric strings are not numbers; the version must be on the wire (the
    hot path and the general decoder agree)."""
    for decoder in (decode_pose, lambda p: decode(PoseSample, p)):
        with pytest.raises(WireError) as info:
            decoder(payload)
        assert info.value.code == code
        assert text in info.value.message


def test_every_other_model_ignores_unknown_fields() -> None:
    for m in [
        Rejection(worker_id=None, t_s=None, code="bad_key", message="x", key="k"),
        ActiveLayout(layout_id="aisle-3", instance="cache-1"),
        PolicyStatus(layout_id="aisle-3", state="building", phase="queued"),
        ErrorReply(code="building", message="wait"),
        ServiceStats(service="s", instance="i", counters={"a": 0}),
        WorkerExpired(worker_id="w", reason="timeout", idle_s=1.0, instance="i"),
    ]:
        raw = json.loads(encode(m))
        raw["future_field"] = {"x": [1]}
        assert decode(type(m), json.dumps(raw)) == m
    old = decode(ActiveLayout, b'{"layout_id": "a"}')  # a request without the new field
    assert old.instance is None and old.schema_version == 1
    assert (
        decode(ServiceStats, b'{"service": "s", "instance": "i", "counters": {}}').histograms == {}
    )


@pytest.mark.parametrize(
    ("payload", "code", "text"),
    [
        (b"{not json", "malformed_json", "not valid JSON"),
        (b"\xff\xfe", "malformed_json", "not valid JSON"),
        (b"[1, 2]", "malformed_json", "JSON object"),
        (b'{"schema_version": 1, "t_s": NaN, "x_m": 1, "y_m": 1}', "invalid_value", "t_s"),
        (b'{"schema_version": 1, "t_s": 1, "x_m": Infinity, "y_m": 1}', "invalid_value", "x_m"),
        (
            b'{"schema_version": 1, "t_s": 1, "x_m": 1, "y_m": 1, "heading_rad": -Infinity}',
            "invalid_value",
            "heading",
        ),
        (b'{"schema_version": 1, "t_s": 1, "x_m": 1}', "invalid_payload", "y_m"),
        (b'{"schema_version": 1, "t_s": "soon", "x_m": 1, "y_m": 1}', "invalid_payload", "t_s"),
        (b'{"schema_version": 0, "t_s": 1, "x_m": 1, "y_m": 1}', "invalid_payload", "schema"),
    ],
)
def test_bad_poses_are_refused_with_a_reason(payload: bytes, code: str, text: str) -> None:
    for decoder in (decode_pose, lambda p: decode(PoseSample, p)):
        with pytest.raises(WireError) as info:
            decoder(payload)
        assert info.value.code == code
        assert text in info.value.message


def test_models_are_frozen() -> None:
    p = PoseSample(t_s=1.0, x_m=2.0, y_m=3.0)
    with pytest.raises(ValidationError):
        p.x_m = 5.0  # type: ignore[misc]
    with pytest.raises(ValidationError):
        PoseSample(t_s=math.nan, x_m=0.0, y_m=0.0)


def estimates_of(
    model: IntentModel, poses: list[Pose], track: Track
) -> tuple[list[StepOutcome], Track]:
    out = []
    for pose in poses:
        result = advance(model, track, pose)
        assert result.rejection is None
        out += result.outcomes()
        track = result.track
    return out, track


def test_intent_carries_every_replay_field(model: IntentModel) -> None:
    steps, _ = estimates_of(model, WALK, new_track(model))
    assert len(steps) >= 3
    for seq, step in enumerate(steps, start=1):
        msg = intent_estimate(model, step, worker_id="w1", layout_id="test", seq=seq)
        wire = json.loads(encode(msg))
        record = json.loads(json.dumps(estimate_record(model, step.estimate)))
        assert {k: wire[k] for k in record} == record  # equal field for field, floats exactly
        assert (wire["worker_id"], wire["layout_id"], wire["seq"]) == ("w1", "test", seq)
        assert wire["schema_version"] == 1
        assert decode(IntentEstimate, encode(msg)) == msg
        assert set(wire["track"]) == {"delta", "recent", "step", "motion", "resumable"}
        assert set(wire["track"]["motion"]) == {
            "cell", "heading", "since_t_s", "last_t_s", "last_x_m", "last_y_m", "ref_x_m",
            "ref_y_m",
        }  # fmt: skip


def test_track_state_resumes_exactly(model: IntentModel) -> None:
    _, track = estimates_of(model, WALK, new_track(model))
    back = track_from_state(decode(type(track_state(track)), encode(track_state(track))), 2)
    assert np.array_equal(back.belief.delta, track.belief.delta)
    assert len(back.belief.recent) == len(track.belief.recent)
    assert all(
        np.array_equal(a, b) for a, b in zip(back.belief.recent, track.belief.recent, strict=True)
    )
    assert back.belief.step == track.belief.step and back.motion == track.motion
    original, _ = estimates_of(model, MORE, track)
    resumed, _ = estimates_of(model, MORE, back)
    assert len(original) == len(resumed) > 0
    for a, b in zip(original, resumed, strict=True):
        assert estimate_record(model, a.estimate) == estimate_record(model, b.estimate)


def test_track_state_is_checked(model: IntentModel) -> None:
    state = track_state(new_track(model))
    with pytest.raises(ValueError, match="does not fit 3 goals"):
        track_from_state(state, 3)
    bad = state.model_copy(update={"delta": [0.5, 0.5, 0.5, 0.5]})
    with pytest.raises(ValueError, match="sum to"):
        track_from_state(bad, 2)


def test_other_messages_round_trip() -> None:
    messages = [
        Rejection(worker_id="w1", t_s=None, code="malformed_json", message="x", key="k"),
        Rejection(worker_id=None, t_s=None, code="bad_key", message="x", key="k"),
        ActiveLayout(layout_id="aisle-3"),
        ActiveLayout(layout_id="aisle-3", instance="cache-1"),
        PolicyStatus(layout_id="aisle-3", state="building", phase="value iteration", progress=0.5),
        ErrorReply(code="building", message="wait"),
    ]
    for m in messages:
        assert decode(type(m), encode(m)) == m
    with pytest.raises(WireError, match="state"):
        decode(PolicyStatus, b'{"layout_id": "a", "state": "sleeping"}')
    with pytest.raises(ValidationError):
        PolicyStatus(layout_id="a", state="building", progress=1.5)


def test_every_wire_example_is_a_valid_message() -> None:
    from shared import wire

    for name, example in wire.EXAMPLES.items():
        model = getattr(wire, name)
        assert model.model_validate(example).model_dump(mode="json")["schema_version"] == 1
        assert model.model_json_schema()["examples"] == [example]


def test_the_wire_motion_state_is_the_core_motion_state() -> None:
    """The wire's motion state is ``MotionState`` itself, validated like a wire model (unknown
    fields ignored, non-finite numbers refused) and decoded to the core record."""
    from shared.core.motion import MotionState

    motion = MotionState((6, 5), 0, 3.0, 3.0, 6.5, 5.5, 6.5, 5.5)
    wire = json.loads(encode(track_state(Track(motion, Belief(np.array([0.5, 0.25, 0.25]))))))
    assert wire["motion"] == {
        "cell": [6, 5], "heading": 0, "since_t_s": 3.0, "last_t_s": 3.0, "last_x_m": 6.5,
        "last_y_m": 5.5, "ref_x_m": 6.5, "ref_y_m": 5.5,
    }  # fmt: skip
    wire["motion"]["newer_field"] = 1
    state = decode(TrackState, json.dumps(wire).encode())
    assert type(state.motion) is MotionState and state.motion == motion
    assert track_from_state(state, 1).motion == motion
    wire["motion"]["last_x_m"] = math.inf  # written as Infinity, which JSON readers accept
    with pytest.raises(WireError) as bad:
        decode(TrackState, json.dumps(wire).encode())
    assert bad.value.code == "invalid_value"


def test_every_payload_carries_a_schema_version() -> None:
    from shared.wire import Message, TrackHandover

    payloads = (ActiveLayout, ErrorReply, IntentEstimate, PolicyStatus, PoseSample, Rejection)
    for model in (*payloads, ServiceStats, TrackHandover, WorkerExpired):
        assert issubclass(model, Message) and "schema_version" in model.model_fields, model
        assert model.model_config["extra"] == "ignore" and model.model_config["frozen"], model
