"""One pose of a tracked worker through the core, and the poses held while no tables are
loaded.

:func:`track_pose` is the whole pose path of a worker: the core's ``advance`` (exactly what
``aislesight replay`` does), each of its outcomes encoded as one ``IntentEstimate`` with the
worker's next ``seq`` (the pose's last step resumable).
"""

from __future__ import annotations

from collections import deque
from typing import NamedTuple

from services.tracker.workers import Slot
from shared.core.intent import IntentModel, advance, new_track
from shared.wire import PoseSample, encode_estimate


class PoseResult(NamedTuple):
    """What one pose did to a worker (a named tuple: one per pose, cheap to make).

    Attributes:
        slot: The worker's state after the pose (the one given when the pose was rejected;
            ``None`` when a first pose was rejected: no track starts).
        estimates: Encoded ``IntentEstimate`` of every step the pose revealed, in ``seq``
            order (the last one resumable).
        rejected: ``(code, message)`` of a rejected pose, else ``None``.
    """

    slot: Slot | None
    estimates: tuple[bytes, ...] = ()
    rejected: tuple[str, str] | None = None


def track_pose(
    model: IntentModel, layout_id: str, worker: str, slot: Slot | None, pose: PoseSample
) -> PoseResult:
    """Run one pose of ``worker`` through the core on ``model`` (layout ``layout_id``).

    Args:
        model: The tables to track on.
        layout_id: The layout the estimates name.
        worker: The worker's id.
        slot: Its state, ``None`` to start a new track with this pose.
        pose: The decoded pose.

    Returns:
        The worker's new state and what to publish (or the rejection; the state unchanged).
    """
    result = advance(model, new_track(model) if slot is None else slot.track, pose.to_pose())
    track, estimates, rejection = result
    if rejection is not None:
        return PoseResult(slot, (), (rejection.code, rejection.message))
    if slot is None:
        seq, latest = 0, None
    else:
        _, seq, latest = slot
    if not estimates:  # most poses: no step revealed
        return PoseResult(Slot(track, seq, latest))
    bodies: list[bytes] = []
    for step in result.outcomes():
        seq += 1
        bodies.append(encode_estimate(model, step, worker_id=worker, layout_id=layout_id, seq=seq))
    # the last step of a pose is the resumable one
    return PoseResult(Slot(track, seq, bodies[-1]), tuple(bodies))


class Held(NamedTuple):
    """A pose held while no tables are available.

    Attributes:
        worker, key: The worker and the key the pose came on.
        pose, payload: The decoded pose and its payload as received.
        t0: When the loop took it off the channel (perf-counter seconds).
    """

    worker: str
    key: str
    pose: PoseSample
    payload: bytes
    t0: float


class Backlog:
    """The poses held while no tables are loaded, oldest first, at most ``cap``.

    >>> b = Backlog(1)
    >>> p = PoseSample(t_s=0.0, x_m=0.5, y_m=0.5)
    >>> b.hold(Held("w", "k", p, b"", 0.0)), [h.worker for h in b.hold(Held("v", "k", p, b"", 0.0))]
    ([], ['w'])
    """

    def __init__(self, cap: int) -> None:
        if cap < 1:
            raise ValueError("a backlog holds at least one pose")
        self.cap = cap
        self._held: deque[Held] = deque()

    def __len__(self) -> int:
        return len(self._held)

    def hold(self, item: Held) -> list[Held]:
        """Hold ``item``; returns the oldest ones dropped to stay within ``cap``."""
        self._held.append(item)
        dropped = []
        while len(self._held) > self.cap:
            dropped.append(self._held.popleft())
        return dropped

    def pop(self) -> Held | None:
        """The oldest held pose (removed), ``None`` when none is held."""
        return self._held.popleft() if self._held else None

    def workers(self) -> set[str]:
        """The workers with poses held."""
        return {item.worker for item in self._held}

    def take(self, worker: str) -> list[Held]:
        """Remove and return the poses held of ``worker``, oldest first."""
        mine = [item for item in self._held if item.worker == worker]
        if mine:
            self._held = deque(item for item in self._held if item.worker != worker)
        return mine
