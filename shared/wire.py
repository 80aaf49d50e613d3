"""Wire messages: frozen, versioned pydantic models, JSON on the wire (see ``docs/contract.md``).

Every model carries ``schema_version``, names its units in its field names, ignores fields it
does not know (newer senders may add fields; fields are never repurposed) and refuses
non-finite numbers.
"""

from __future__ import annotations

import json
import math
import sys
from typing import Any, Literal, TypeVar

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    StrictFloat,
    StrictInt,
    StrictStr,
    ValidationError,
)
from pydantic_core import to_json

from shared.core.intent import Belief, IntentModel, StepOutcome, Track
from shared.core.motion import MotionState, Pose, make_pose
from shared.estimate_record import estimate_record

SCHEMA_VERSION = 1
_CONFIG = ConfigDict(extra="ignore", frozen=True, allow_inf_nan=False)


def _with_example(example: dict[str, Any]) -> ConfigDict:
    """An example of a model (shown in the gateway's OpenAPI document), added to the wire
    config that the model inherits from :class:`WireModel`."""
    return ConfigDict(json_schema_extra={"examples": [example]})


_PROBS = {"G1": 0.02, "G2": 0.21, "G3": 0.21, "unknown": 0.55, "irrational": 0.01}
EXAMPLES: dict[str, dict[str, Any]] = {
    "IntentEstimate": {
        "schema_version": 1, "worker_id": "w1", "layout_id": "paper-20x20", "seq": 4,
        "step": 4, "t_s": 2.0, "detected_t_s": 3.0, "cell": [5, 5], "heading": 0,
        "next_cell": [6, 5], "next_heading": 0, "action": "right",
        "observation": {"G1": 0.41, "G2": 1.0, "G3": 1.0},
        "consistent": {"G1": False, "G2": True, "G3": True},
        "probabilities": _PROBS, "most_likely": "unknown", "phi": 0.93,
        "track": {"delta": list(_PROBS.values()), "recent": [[0.5, 1.0, 1.0]], "step": 4,
                  "motion": {"cell": [6, 5], "heading": 0, "since_t_s": 3.0, "last_t_s": 3.0,
                             "last_x_m": 6.5, "last_y_m": 5.5, "ref_x_m": 6.5,
                             "ref_y_m": 5.5},
                  "resumable": True},
    },
    "Rejection": {
        "schema_version": 1, "worker_id": "w2", "t_s": 5.1, "code": "off_map",
        "message": "pose (100.000, 5.500) m is off the map (cell (100, 5) outside 20x20)",
        "key": "aislesight/workers/w2/pose",
    },
    "WorkerExpired": {
        "schema_version": 1, "worker_id": "w7", "reason": "timeout", "idle_s": 30.4,
        "last_t_s": 1718000123.5, "last_seq": 211, "instance": "host-4242",
    },
    "ActiveLayout": {"schema_version": 1, "layout_id": "paper-20x20", "instance": "host-17"},
    "PolicyStatus": {
        "schema_version": 1, "layout_id": "paper-20x20", "state": "ready", "phase": "done",
        "progress": 1.0, "key": "3f0c", "cached": True, "nbytes": 62189, "build_s": 0.004,
        "message": "",
    },
    "ErrorReply": {"schema_version": 1, "code": "building",
                   "message": "tables of layout 'tiny' are being built"},
    "ServiceStats": {
        "schema_version": 1, "service": "tracker", "instance": "host-4242",
        "counters": {"poses_received": 76, "poses_accepted": 72, "intents_published": 70},
        "histograms": {"pose_to_estimate": {"buckets_s": [0.001, 0.01], "counts": [60, 9, 1],
                                            "sum_s": 0.09, "count": 70}},
    },
}  # fmt: skip

M = TypeVar("M", bound=BaseModel)


class WireError(ValueError):
    """A payload that could not be decoded.

    Attributes:
        code: ``malformed_json``, ``invalid_value`` (a non-finite number) or ``invalid_payload``.
        message: What was wrong, with the field names.
    """

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code
        self.message = message


class WireModel(BaseModel):
    """Every part of a wire payload: frozen, tolerant of unknown fields, finite numbers only."""

    model_config = _CONFIG


class Message(WireModel):
    """A whole payload: it carries ``schema_version`` (1 today; a newer one is read like 1)."""

    schema_version: int = Field(default=SCHEMA_VERSION, ge=1)


class PoseSample(Message):
    """One pose of one worker, in the layout's metric frame.

    ``heading_rad`` is counter-clockwise from +x; ``None`` means "take it from the motion".
    ``layout_id``, when given, must be the active layout (or a layout a pinned tracker serves).

    Decoded strictly (:func:`decode`, :func:`decode_pose`): ``schema_version`` must be on the
    wire (an integer >= 1; a newer version is accepted, since fields are only ever added),
    numbers must be JSON numbers (``true`` or ``"1.5"`` are refused; an integer is fine for a
    float field), ``layout_id`` a string. In Python, ``schema_version`` defaults to the
    current version.
    """

    schema_version: StrictInt = Field(default=SCHEMA_VERSION, ge=1)
    t_s: StrictFloat
    x_m: StrictFloat
    y_m: StrictFloat
    heading_rad: StrictFloat | None = None
    layout_id: StrictStr | None = None

    def to_pose(self) -> Pose:
        """The core's pose record."""
        return make_pose(self.t_s, self.x_m, self.y_m, self.heading_rad)


class TrackState(WireModel):
    """A worker's resumable state after a step: HMM belief and motion state."""

    delta: list[float]
    recent: list[list[float]]
    step: int = Field(ge=0)
    motion: MotionState
    """The core's record itself (validated, and encoded field by field, like a model)."""
    resumable: bool = True
    """False on every step but the last of the steps one pose revealed: ``motion`` already
    holds the state after that pose, so a tracker resuming the worker resumes from the last
    resumable estimate and replays the poses after it."""


class IntentEstimate(Message):
    """One HMM step of one worker: every field of ``aislesight replay``'s record, plus identity,
    a per-worker sequence number and the resumable state."""

    model_config = _with_example(EXAMPLES["IntentEstimate"])
    worker_id: str
    layout_id: str
    seq: int = Field(ge=1)
    step: int = Field(ge=1)
    t_s: float
    detected_t_s: float
    cell: tuple[int, int]
    heading: int
    next_cell: tuple[int, int]
    next_heading: int
    action: str
    observation: dict[str, float]
    consistent: dict[str, bool]
    probabilities: dict[str, float]
    most_likely: str
    phi: float
    track: TrackState


class Rejection(Message):
    """An input that was not used, and why (``code`` is machine-readable; ``key`` is the key
    the input arrived on). ``worker_id`` is ``None`` when that key names no valid worker (a
    pose on a bad key, a refused request to the policy cache)."""

    model_config = _with_example(EXAMPLES["Rejection"])
    worker_id: str | None
    t_s: float | None = None
    code: str
    message: str
    key: str


class TrackHandover(Message):
    """A worker's state, published by the tracker that lets the worker go to another one
    (payload of ``workers/{worker_id}/handover``): newer than its last estimate when poses
    since then revealed no step."""

    worker_id: str
    layout_id: str
    goal_ids: list[str]
    seq: int = Field(ge=0)
    track: TrackState
    instance: str


class WorkerExpired(Message):
    """A worker the tracker stopped tracking (payload of ``workers/{worker_id}/expired``).

    ``reason``: ``timeout`` (no pose for ``idle_s``, over the tracker's limit) or ``gone``
    (the worker's ``alive`` liveliness token disappeared).
    """

    model_config = _with_example(EXAMPLES["WorkerExpired"])
    worker_id: str
    reason: Literal["timeout", "gone"]
    idle_s: float = Field(ge=0.0)
    last_t_s: float | None = None
    last_seq: int = Field(default=0, ge=0)
    instance: str


class ActiveLayout(Message):
    """The active layout id (payload of ``layouts/active``).

    ``instance`` is set on the policy cache's announcements (its instance id) and absent (or
    ``None``) on requests: followers act on announcements only.
    """

    model_config = _with_example(EXAMPLES["ActiveLayout"])
    layout_id: str
    instance: str | None = None


class PolicyStatus(Message):
    """Build status of one layout's tables (payload of ``policy/{layout_id}/status``).

    ``progress`` is the fraction of the current ``phase`` done, in ``[0, 1]``.
    """

    model_config = _with_example(EXAMPLES["PolicyStatus"])
    layout_id: str
    state: Literal["building", "ready", "failed"]
    phase: str = ""
    progress: float = Field(default=0.0, ge=0.0, le=1.0)
    key: str | None = None
    cached: bool | None = None
    nbytes: int | None = None
    build_s: float | None = None
    message: str = ""


class ErrorReply(Message):
    """Payload of an error reply to a query (``code``: ``building``, ``unknown_layout``, ...)."""

    model_config = _with_example(EXAMPLES["ErrorReply"])
    code: str
    message: str


class LatencyHistogram(WireModel):
    """A latency distribution, cumulative since the process started.

    ``buckets_s``: upper bounds in seconds, ascending (no ``+Inf``); ``counts``: how many
    observations fell in each bucket (not cumulative), ``len(buckets_s) + 1`` of them, the last
    one counting the observations above the largest bound; an observation equal to a bound
    counts in that bound's bucket. ``sum_s``, ``count``: their sum and number.
    """

    buckets_s: list[float]
    counts: list[int]
    sum_s: float
    count: int


class ServiceStats(Message):
    """Counters of one service instance (drops and rejections included), every one present
    from the start (0 until it happens), and latency histograms by name."""

    model_config = _with_example(EXAMPLES["ServiceStats"])
    service: str
    instance: str
    counters: dict[str, int]
    histograms: dict[str, LatencyHistogram] = {}


def encode(message: BaseModel) -> bytes:
    """JSON bytes of a wire model (floats written so that they read back exactly)."""
    return message.model_dump_json().encode()


_REQUIRED_ON_WIRE: dict[type[BaseModel], tuple[str, ...]] = {PoseSample: ("schema_version",)}
"""Fields a model defaults in Python but requires on the wire."""


def _check_required(message: M) -> M:
    for name in _REQUIRED_ON_WIRE.get(type(message), ()):
        if name not in message.model_fields_set:
            raise WireError("invalid_payload", f"{type(message).__name__}: {name}: Field required")
    return message


_validate_pose_json = PoseSample.__pydantic_validator__.validate_json
"""``PoseSample.model_validate_json`` without its Python wrapper (pydantic's Rust parser)."""


def decode_pose(payload: bytes) -> PoseSample:
    """A pose sample, parsed in one pass (the tracker's hot path); a bad payload goes through
    :func:`decode` again so that the error names exactly what is wrong.

    Raises:
        WireError: as :func:`decode`.
    """
    try:
        pose: PoseSample = _validate_pose_json(payload)
    except ValueError:
        return decode(PoseSample, payload)
    if "schema_version" not in pose.__pydantic_fields_set__:
        raise WireError("invalid_payload", "PoseSample: schema_version: Field required")
    return pose


def decode(model: type[M], payload: bytes | str) -> M:
    """Parse a wire model from JSON.

    Raises:
        WireError: ``malformed_json`` (not JSON or not an object), ``invalid_value`` (a
            non-finite number) or ``invalid_payload`` (missing or mistyped fields, including
            a field the model requires on the wire only, such as a pose's
            ``schema_version``).
    """
    try:
        raw: Any = json.loads(payload)
    except (ValueError, UnicodeDecodeError) as exc:
        raise WireError("malformed_json", f"payload is not valid JSON: {exc}") from None
    except RecursionError:
        raise WireError("malformed_json", "payload is not valid JSON: nested too deeply") from None
    if not isinstance(raw, dict):
        raise WireError(
            "malformed_json", f"payload must be a JSON object, got {type(raw).__name__}"
        )
    try:
        return _check_required(model.model_validate(raw))
    except ValidationError as exc:
        errors = exc.errors()
        code = "invalid_value" if any(_non_finite(e) for e in errors) else "invalid_payload"
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or '<root>'}: {e['msg']}" for e in errors
        )
        raise WireError(code, f"{model.__name__}: {problems}") from None


def _non_finite(error: Any) -> bool:
    """True for a validation error that is about a non-finite number: ``NaN``, ``Infinity``,
    or an integer too large for a float (``1`` followed by 400 zeros)."""
    if error["type"] == "finite_number":
        return True
    value = error.get("input")
    return error["type"] == "float_type" and type(value) is int and abs(value) > _FLOAT_MAX


_FLOAT_MAX = sys.float_info.max


def track_state(track: Track, resumable: bool = True) -> TrackState:
    """The wire form of a worker's track."""
    return TrackState(
        delta=[float(v) for v in track.belief.delta],
        recent=[[float(v) for v in o] for o in track.belief.recent],
        step=track.belief.step,
        resumable=resumable,
        motion=track.motion,
    )


def track_from_state(state: TrackState, n_goals: int) -> Track:
    """Rebuild a core track from its wire form (to resume a worker elsewhere).

    Raises:
        ValueError: when the vectors do not fit ``n_goals`` or the scores do not sum to 1.
    """
    if len(state.delta) != n_goals + 2 or any(len(o) != n_goals for o in state.recent):
        raise ValueError(f"track state does not fit {n_goals} goals")
    if not math.isclose(sum(state.delta), 1.0, abs_tol=1e-6):
        raise ValueError(f"track state scores sum to {sum(state.delta)}, not 1")
    belief = Belief(
        delta=np.array(state.delta, dtype=np.float64),
        recent=tuple(np.array(o, dtype=np.float64) for o in state.recent),
        step=state.step,
    )
    return Track(motion=state.motion, belief=belief)


def encode_estimate(
    model: IntentModel, step: StepOutcome, *, worker_id: str, layout_id: str, seq: int
) -> bytes:
    """``encode(intent_estimate(...))``, byte for byte, without building the models (the
    tracker's hot path: one call per published estimate).

    The record is assembled in :class:`IntentEstimate`'s field order with every value of the
    type its field gives it (floats as floats, tuples as lists), and written by pydantic's own
    JSON writer, which formats numbers exactly as :func:`encode` does. ``seq`` and ``step``
    are at least 1 and every number finite (the core's invariants, which the models check).
    """
    est, track = step.estimate, step.track
    m, belief, motion = est.motion, track.belief, track.motion
    names = model.state_names
    goals = names[:-2]  # the layout's goal ids (the names end with unknown, irrational)
    cell, nxt, mc = m.cell, m.next_cell, motion.cell
    last = motion.last_t_s
    delta = np.asarray(belief.delta, dtype=np.float64).tolist()
    # the step's probabilities are the belief after it (the same array, written once)
    shown = delta if est.probabilities is belief.delta else est.probabilities.tolist()
    return to_json(
        {
            "schema_version": SCHEMA_VERSION,
            "worker_id": worker_id,
            "layout_id": layout_id,
            "seq": seq,
            "step": est.step,
            "t_s": float(m.t_s),
            "detected_t_s": float(m.detected_t_s),
            "cell": [int(cell[0]), int(cell[1])],
            "heading": int(m.heading),
            "next_cell": [int(nxt[0]), int(nxt[1])],
            "next_heading": int(m.next_heading),
            "action": m.action.wire_name,
            "observation": dict(zip(goals, est.observation.tolist(), strict=True)),
            "consistent": dict(zip(goals, est.consistent.tolist(), strict=True)),
            "probabilities": dict(zip(names, shown, strict=True)),
            "most_likely": est.most_likely,
            "phi": float(est.phi),
            "track": {
                "delta": delta,
                "recent": [np.asarray(o, dtype=np.float64).tolist() for o in belief.recent],
                "step": belief.step,
                "motion": {
                    "cell": None if mc is None else [int(mc[0]), int(mc[1])],
                    "heading": None if motion.heading is None else int(motion.heading),
                    "since_t_s": float(motion.since_t_s),
                    "last_t_s": None if last is None else float(last),
                    "last_x_m": float(motion.last_x_m),
                    "last_y_m": float(motion.last_y_m),
                    "ref_x_m": float(motion.ref_x_m),
                    "ref_y_m": float(motion.ref_y_m),
                },
                "resumable": step.resumable,
            },
        }
    )


def intent_estimate(
    model: IntentModel, step: StepOutcome, *, worker_id: str, layout_id: str, seq: int
) -> IntentEstimate:
    """The wire message of one step (one of :meth:`~shared.core.intent.Advance.outcomes`):
    ``replay``'s record plus identity, ``seq`` and the worker's track after the step."""
    record = estimate_record(model, step.estimate)
    return IntentEstimate(
        worker_id=worker_id,
        layout_id=layout_id,
        seq=seq,
        track=track_state(step.track, step.resumable),
        **record,
    )
