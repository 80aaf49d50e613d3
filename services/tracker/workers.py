"""What a tracker holds about each worker, and the rules that keep it consistent.

Every worker the tracker knows has exactly one record: :class:`Tracked` while this tracker
tracks it, or a :class:`~services.tracker.handover.WorkerBuffer` while another tracker does
(what a take-over would need), never both. :class:`Workers` is the only thing that moves a
worker between the two (``start``, ``let_go``, ``take``), or ends it (``expire``, ``forget``),
so the rules (a tracked worker has a liveliness token, declared or due; only a buffered worker
can be waiting for its take-over; letting go keeps the last estimate) live here once.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

from services.tracker.handover import WorkerBuffer
from shared.core.intent import Track


class Token(Protocol):
    """A declared liveliness token (``zenoh.LivelinessToken``'s surface)."""

    def undeclare(self) -> Any: ...


class Slot(NamedTuple):
    """A tracked worker's state, as the pose path needs it (a named tuple: one per pose).

    Attributes:
        track: The worker's motion state and belief.
        seq: ``seq`` of the last estimate published for it (0: none yet).
        latest: Payload of its last resumable estimate (answered to queries, kept when the
            worker is let go), ``None`` before the first.
    """

    track: Track
    seq: int = 0
    latest: bytes | None = None


@dataclass(eq=False, slots=True)
class Tracked:
    """The record of a worker tracked here.

    Attributes:
        slot: Its state.
        last_seen: Clock time (seconds) of its latest accepted or held pose.
        resumed: Resumed from a published state since the last tables arrived.
        token: Its ``tracked`` liveliness token once declared.
    """

    slot: Slot
    last_seen: float
    resumed: bool = False
    token: Token | None = None


@dataclass(frozen=True, slots=True)
class Expiry:
    """What is left of an expired worker to report.

    Attributes:
        slot: Its state if it was tracked here, else ``None``.
        idle_s: Seconds since its latest pose (0 when it was not tracked here).
    """

    slot: Slot | None
    idle_s: float


class Workers:
    """The table of workers: tracked here, or buffered while tracked elsewhere.

    Args:
        max_poses: Poses kept per buffered worker (``handover_poses``).
    """

    def __init__(self, max_poses: int) -> None:
        self.max_poses = max_poses
        self._tracked: dict[str, Tracked] = {}
        self._kept: dict[str, WorkerBuffer] = {}
        self._acquiring: dict[str, float] = {}  # buffered workers waiting for their take-over
        self._tokens_due: dict[str, None] = {}  # tracked workers whose token is not declared

    # --- looking up -----------------------------------------------------------------------
    def record(self, worker: str) -> Tracked | None:
        """The record of a worker tracked here (its ``slot`` and ``last_seen`` are the pose
        path's to update), else ``None``."""
        return self._tracked.get(worker)

    def slot(self, worker: str) -> Slot | None:
        """The state of a worker tracked here, else ``None``."""
        rec = self._tracked.get(worker)
        return None if rec is None else rec.slot

    def is_tracked(self, worker: str) -> bool:
        return worker in self._tracked

    def is_kept(self, worker: str) -> bool:
        """True when a buffer is kept for ``worker`` (tracked elsewhere, or being taken over)."""
        return worker in self._kept

    def is_acquiring(self, worker: str) -> bool:
        return worker in self._acquiring

    def was_resumed(self, worker: str) -> bool:
        rec = self._tracked.get(worker)
        return rec is not None and rec.resumed

    def tracked(self) -> list[str]:
        """Ids of the workers tracked here (a copy)."""
        return list(self._tracked)

    def kept(self) -> list[str]:
        """Ids of the buffered workers (a copy)."""
        return list(self._kept)

    def acquiring(self) -> list[str]:
        """Ids of the workers waiting for their take-over (a copy)."""
        return list(self._acquiring)

    def counts(self) -> tuple[int, int, int]:
        """``(tracked, buffered, acquiring)`` numbers of workers."""
        return len(self._tracked), len(self._kept), len(self._acquiring)

    def latest(self) -> Iterator[tuple[str, bytes]]:
        """``(worker, payload)`` of every tracked worker's last resumable estimate."""
        for worker, rec in list(self._tracked.items()):
            if rec.slot.latest is not None:
                yield worker, rec.slot.latest

    def buffer(self, worker: str) -> WorkerBuffer | None:
        """The buffer kept for ``worker``, if any (not touched)."""
        return self._kept.get(worker)

    # --- tracked workers ------------------------------------------------------------------
    def start(self, worker: str, slot: Slot, now: float, resumed: bool = False) -> None:
        """Track ``worker`` from ``slot`` (its first accepted pose, or a take-over): its buffer
        and take-over time go, its token becomes due."""
        self._kept.pop(worker, None)
        self._acquiring.pop(worker, None)
        self._tracked[worker] = Tracked(slot, now, resumed)
        self._tokens_due[worker] = None

    def update(self, worker: str, slot: Slot, now: float | None = None) -> None:
        """A tracked worker's new state (and, given ``now``, the time of its pose)."""
        rec = self._tracked[worker]
        rec.slot = slot
        if now is not None:
            rec.last_seen = now

    def touch(self, worker: str, now: float) -> None:
        """A pose of ``worker`` was held: a tracked worker stays alive."""
        rec = self._tracked.get(worker)
        if rec is not None:
            rec.last_seen = now

    def carry(self, fn: Callable[[Track], Track]) -> int:
        """Replace every track by ``fn(track)``; returns how many."""
        for rec in self._tracked.values():
            rec.slot = rec.slot._replace(track=fn(rec.slot.track))
        return len(self._tracked)

    def clear_resumed(self) -> None:
        for rec in self._tracked.values():
            rec.resumed = False

    def let_go(self, worker: str) -> tuple[Slot, WorkerBuffer]:
        """Stop tracking ``worker`` but keep what a take-over back would need: a buffer (seen
        when the worker was last seen) holding its last resumable estimate. Its token goes.

        Returns:
            ``(slot, buffer)``: its last state and its new buffer.
        """
        rec = self._tracked.pop(worker)
        self._drop_token(worker, rec)
        buf = self.keep(worker, rec.last_seen)
        if rec.slot.latest is not None:
            buf.intents.append(rec.slot.latest)
        return rec.slot, buf

    # --- buffered workers -----------------------------------------------------------------
    def keep(self, worker: str, now: float) -> WorkerBuffer:
        """The buffer of a worker tracked elsewhere (created on first use), seen at ``now``.

        Raises:
            ValueError: when ``worker`` is tracked here (let it go first).
        """
        buf = self._kept.get(worker)
        if buf is None:
            if worker in self._tracked:
                raise ValueError(f"worker {worker!r} is tracked here")
            buf = self._kept[worker] = WorkerBuffer(self.max_poses, now)
        buf.last_seen = now
        return buf

    def acquire(self, worker: str, at: float) -> None:
        """Take ``worker`` over at clock time ``at`` (its buffer is kept meanwhile)."""
        if worker in self._kept:
            self._acquiring[worker] = at
        else:
            raise ValueError(f"worker {worker!r} has no buffer to take over from")

    def unacquire(self, worker: str) -> None:
        self._acquiring.pop(worker, None)

    def next_due(self) -> float | None:
        """The earliest take-over time, ``None`` when nobody waits."""
        return min(self._acquiring.values()) if self._acquiring else None

    def due(self, now: float) -> list[str]:
        """The workers whose take-over time has come (no longer waiting, buffers kept)."""
        ready = [w for w, at in self._acquiring.items() if now >= at]
        for worker in ready:
            del self._acquiring[worker]
        return ready

    def take(self, worker: str) -> WorkerBuffer | None:
        """Remove and return a worker's buffer, for its take-over."""
        self._acquiring.pop(worker, None)
        return self._kept.pop(worker, None)

    def forget(self, worker: str) -> None:
        """Forget the buffer of a worker that ended elsewhere (a tracked worker is kept)."""
        self._kept.pop(worker, None)
        self._acquiring.pop(worker, None)

    # --- ending ---------------------------------------------------------------------------
    def expire(self, worker: str, now: float) -> Expiry:
        """End ``worker`` here, tracked or buffered: every trace of it and its token go."""
        rec = self._tracked.pop(worker, None)
        self.forget(worker)
        if rec is None:
            return Expiry(None, 0.0)
        self._drop_token(worker, rec)
        return Expiry(rec.slot, max(0.0, now - rec.last_seen))

    def idle(self, now: float, ttl_s: float) -> list[str]:
        """Tracked workers with no pose for over ``ttl_s`` (to expire)."""
        return [w for w, rec in self._tracked.items() if now - rec.last_seen > ttl_s]

    def forget_idle(self, now: float, ttl_s: float) -> int:
        """Forget the buffers with no pose for over ``ttl_s``; returns how many."""
        stale = [w for w, b in self._kept.items() if now - b.last_seen > ttl_s]
        for worker in stale:
            self.forget(worker)
        return len(stale)

    # --- tokens ---------------------------------------------------------------------------
    def tokens_due(self) -> bool:
        return bool(self._tokens_due)

    def declare_tokens(self, limit: int, declare: Callable[[str], Token]) -> int:
        """Declare up to ``limit`` due tokens with ``declare(worker)``; returns how many."""
        done = 0
        while self._tokens_due and done < limit:
            worker = next(iter(self._tokens_due))
            del self._tokens_due[worker]
            self._tracked[worker].token = declare(worker)
            done += 1
        return done

    def drop_tokens(self) -> None:
        """Undeclare every token (at shutdown; the workers are kept)."""
        for worker, rec in self._tracked.items():
            self._drop_token(worker, rec)

    def _drop_token(self, worker: str, rec: Tracked) -> None:
        self._tokens_due.pop(worker, None)
        token, rec.token = rec.token, None
        if token is not None:
            token.undeclare()
