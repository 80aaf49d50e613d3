"""Taking over a worker from another tracker: what a tracker keeps about workers it does not
track, and how it rebuilds a track from the last estimate published for the worker.

Every tracker receives every pose and every estimate. For a worker tracked elsewhere it keeps,
undecoded, the last few estimates and the last ``handover_poses`` poses. When the worker moves
to it (its tracker died, or joined/left the set of live trackers) it resumes from the newest
*resumable* estimate (the last step of a pose: its state describes the worker after that pose)
and replays the kept poses recorded after that state's last accepted pose. Because the core is
deterministic, the estimates that follow are the ones the previous tracker would have published.
"""

from __future__ import annotations

import json
from collections import deque
from dataclasses import dataclass, field

from shared.core.carry import carry_track
from shared.core.intent import IntentModel, Track
from shared.wire import IntentEstimate, WireError, decode, track_from_state

INTENT_HISTORY = 8
"""Estimates kept per worker tracked elsewhere (one pose reveals at most a few steps)."""


@dataclass(eq=False)
class WorkerBuffer:
    """What this tracker keeps about a worker it does not (yet) track.

    Attributes:
        poses: ``(key, payload)`` of the latest poses, oldest first.
        intents: Payloads of the latest estimates, oldest first.
        last_seen: Monotonic time of the latest pose.
    """

    max_poses: int
    last_seen: float
    poses: deque[tuple[str, bytes]] = field(init=False)
    intents: deque[bytes] = field(init=False)

    def __post_init__(self) -> None:
        self.poses = deque(maxlen=self.max_poses)
        self.intents = deque(maxlen=INTENT_HISTORY)


def last_resumable(intents: deque[bytes] | list[bytes]) -> IntentEstimate | None:
    """The newest decodable estimate whose state is resumable (``None`` if there is none)."""
    for payload in reversed(intents):
        try:
            est = decode(IntentEstimate, payload)
        except WireError:
            continue
        if est.track.resumable:
            return est
    return None


def resume_track(est: IntentEstimate, model: IntentModel, layout_id: str) -> Track:
    """The track that ``est`` describes, carried onto ``model`` (layout ``layout_id``) when it
    was published on another layout or other goals (see :mod:`shared.core.carry`).

    Raises:
        ValueError: when the state does not fit the goals the estimate names.
    """
    names = list(est.probabilities)
    old_goals = tuple(names[:-2])
    track = track_from_state(est.track, len(old_goals))
    if est.layout_id == layout_id and old_goals == model.layout.goal_ids:
        return track
    return carry_track(track, old_goals, model)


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
        raw = json.loads(payload)
        t = raw["t_s"]
        return float(t) if isinstance(t, int | float) else None
    except (ValueError, KeyError, TypeError):
        return None
