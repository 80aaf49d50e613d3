"""Taking over a worker from another tracker: what a tracker keeps about workers it does not
track, and how it rebuilds a track from what was last published about the worker.

Every tracker receives every pose and every estimate. For a worker tracked elsewhere it keeps,
undecoded, the last few estimates, the last hand-over message and the last ``handover_poses``
poses. When the worker moves to it (its tracker died, or a tracker joined or left) it resumes
from the newest state it has: the hand-over message of a tracker that let the worker go (its
state after the last pose it processed), or else the newest *resumable* estimate (the last
step of a pose: its state describes the worker after that pose); then it replays the kept poses
recorded after that state's last accepted pose. The core is deterministic, so the estimates
that follow are the ones the previous tracker would have published.
"""

from __future__ import annotations

import json
from collections import deque
from dataclasses import dataclass, field

from shared.core.carry import carry_track
from shared.core.intent import IntentModel, Track
from shared.wire import (
    IntentEstimate,
    TrackHandover,
    TrackState,
    WireError,
    decode,
    track_from_state,
)

INTENT_HISTORY = 8
"""Estimates kept per worker tracked elsewhere (one pose reveals at most a few steps)."""


@dataclass(eq=False)
class WorkerBuffer:
    """What this tracker keeps about a worker it does not (yet) track.

    Attributes:
        poses: ``(key, payload)`` of the latest poses, oldest first.
        intents: Payloads of the latest estimates, oldest first.
        handover: Payload of the latest hand-over message, if any.
        last_seen: Monotonic time of the latest pose.
    """

    max_poses: int
    last_seen: float
    poses: deque[tuple[str, bytes]] = field(init=False)
    intents: deque[bytes] = field(init=False)
    handover: bytes | None = None

    def __post_init__(self) -> None:
        self.poses = deque(maxlen=self.max_poses)
        self.intents = deque(maxlen=INTENT_HISTORY)

    def keep_pose(self, key: str, payload: bytes) -> bool:
        """Keep one pose; True when that pushed the oldest kept pose out (count it: a
        take-over can no longer replay it)."""
        full = len(self.poses) == self.max_poses
        self.poses.append((key, payload))
        return full


@dataclass(frozen=True)
class Resume:
    """A published state to resume a worker from.

    Attributes:
        seq: The ``seq`` of the last estimate that state includes.
        layout_id, goal_ids: Where the state was computed.
        state: The track state.
        source: ``handover`` or ``estimate``.
    """

    seq: int
    layout_id: str
    goal_ids: tuple[str, ...]
    state: TrackState
    source: str = "estimate"


def seq_of(payload: bytes) -> int | None:
    """The ``seq`` of an estimate or hand-over payload (``None`` if it has none).

    >>> seq_of(b'{"seq": 7}'), seq_of(b"[]"), seq_of(b"{"), seq_of(b"[" * 100_000)
    (7, None, None, None)
    """
    try:
        seq = json.loads(payload).get("seq")
    except (ValueError, AttributeError, RecursionError):  # nested too deeply for the decoder
        return None
    return seq if isinstance(seq, int) else None


def last_resumable(intents: deque[bytes] | list[bytes]) -> Resume | None:
    """The decodable estimate with the highest ``seq`` whose state is resumable (of equal
    ``seq``, the one that arrived last; ``None`` if there is none).

    By ``seq``, not by arrival: during a take-over two trackers may publish for one worker,
    and an older estimate of the one that lagged can arrive after a newer one.
    """
    best: Resume | None = None
    for payload in intents:
        try:
            est = decode(IntentEstimate, payload)
        except WireError:
            continue
        if est.track.resumable and (best is None or est.seq >= best.seq):
            goals = tuple(list(est.probabilities)[:-2])
            best = Resume(est.seq, est.layout_id, goals, est.track)
    return best


def keep_handover(buffer: WorkerBuffer, payload: bytes) -> bool:
    """Keep a hand-over message unless the buffer holds one with a higher ``seq`` (a message
    without a ``seq`` is kept only where there is none with one). True when kept."""
    if buffer.handover is not None:
        ours, theirs = seq_of(buffer.handover), seq_of(payload)
        if ours is not None and (theirs is None or theirs < ours):
            return False
    buffer.handover = payload
    return True


def newest_state(buffer: WorkerBuffer) -> Resume | None:
    """The hand-over state if it is at least as new as the last resumable estimate, else
    that estimate's state (``None`` when neither exists)."""
    from_intent = last_resumable(buffer.intents)
    if buffer.handover is not None:
        try:
            h = decode(TrackHandover, buffer.handover)
        except WireError:
            return from_intent
        if from_intent is None or h.seq >= from_intent.seq:
            return Resume(h.seq, h.layout_id, tuple(h.goal_ids), h.track, "handover")
    return from_intent


def resume_track(found: Resume, model: IntentModel, layout_id: str) -> Track:
    """The track that ``found`` describes, carried onto ``model`` (layout ``layout_id``) when
    it was computed on another layout or other goals (see :mod:`shared.core.carry`).

    Raises:
        ValueError: when the state does not fit the goals it names.
    """
    track = track_from_state(found.state, len(found.goal_ids))
    if found.layout_id == layout_id and found.goal_ids == model.layout.goal_ids:
        return track
    return carry_track(track, found.goal_ids, model)


def pending_poses(buffer: WorkerBuffer | None, after_t_s: float | None) -> list[tuple[str, bytes]]:
    """The kept poses to replay: all of them, or those the state has not seen (by ``t_s``).

    A payload whose time cannot be read is kept (replaying it gives its rejection)."""
    if buffer is None:
        return []
    if after_t_s is None:
        return list(buffer.poses)
    out = []
    for key, payload in buffer.poses:
        t = _t_s(payload)
        if t is None or t > after_t_s:
            out.append((key, payload))
    return out


def _t_s(payload: bytes) -> float | None:
    try:
        t = json.loads(payload)["t_s"]
        return float(t) if isinstance(t, int | float) else None
    except (ValueError, KeyError, TypeError):
        return None
