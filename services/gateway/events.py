"""The gateway's event log: every live event (intent, rejected, expired, layout) as one
pre-formatted Server-Sent-Events frame, in a bounded ring that every SSE client reads with a
cursor of its own.

The ingest thread appends; SSE clients on the event loop read what is new since their cursor
and send it in one write. A client whose cursor fell out of the ring (it did not keep up) is
told so (:class:`Behind`) and dropped: a slow client never slows the ingest or the others.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
from dataclasses import dataclass

from fastapi.sse import format_sse_event


class Behind(Exception):
    """A cursor older than the oldest event still kept."""


@dataclass(frozen=True)
class Event:
    """One frame of the log.

    Attributes:
        index: Position in the log (0, 1, 2, ... since the gateway started).
        worker_id: The worker the event is about, ``None`` for site-wide events.
        frame: The complete SSE frame (``event:``, optional ``id:``, ``data:``, blank line).
    """

    index: int
    worker_id: str | None
    frame: bytes


def sse_frame(event: str, data: bytes, event_id: str | None = None) -> bytes:
    """One SSE frame of JSON ``data``, byte for byte what FastAPI's encoder writes: a payload
    on one line (every payload our services publish) is framed directly; one with line breaks
    goes through ``format_sse_event`` (several ``data:`` lines, which a client joins back)."""
    if b"\n" in data or b"\r" in data or (event_id is not None and "\n" in event_id):
        return format_sse_event(data_str=data.decode("utf-8", "replace"), event=event, id=event_id)
    frame = b"event: " + event.encode() + b"\ndata: " + data + b"\n"
    if event_id is not None:
        frame += b"id: " + event_id.encode() + b"\n"
    return frame + b"\n"


class EventLog:
    """A ring of the last ``capacity`` events; thread-safe."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self._ring: list[Event | None] = [None] * capacity
        self._next = 0
        self._lock = threading.Lock()

    @property
    def next_index(self) -> int:
        """The index the next event will get (a cursor at the live end)."""
        return self._next

    @property
    def first_index(self) -> int:
        """The oldest index still kept."""
        return max(0, self._next - self.capacity)

    def append(self, worker_id: str | None, frame: bytes) -> int:
        """Add one event; returns its index."""
        with self._lock:
            index = self._next
            self._ring[index % self.capacity] = Event(index, worker_id, frame)
            self._next = index + 1
        return index

    def read(
        self, cursor: int, worker_id: str | None = None, limit: int = 4096
    ) -> tuple[list[bytes], int]:
        """Frames from ``cursor`` on (at most ``limit``), only those of ``worker_id`` and the
        site-wide ones when a worker is given; returns ``(frames, new cursor)``.

        Raises:
            Behind: ``cursor`` is older than the oldest event kept.
        """
        with self._lock:
            end = self._next
            if cursor < max(0, end - self.capacity):
                raise Behind(cursor)
            end = min(end, cursor + limit)
            n = self.capacity
            a, b = cursor % n, end % n
            if end - cursor == 0:
                chunk: list[Event | None] = []
            elif a < b:
                chunk = self._ring[a:b]
            else:
                chunk = self._ring[a:] + self._ring[:b]
        if worker_id is None:
            return [e.frame for e in chunk if e is not None], end
        return [e.frame for e in chunk if e is not None and e.worker_id in (worker_id, None)], end


class Notifier:
    """Wakes every waiting SSE client on the event loop when new events arrived.

    ``notify`` may be called from any thread; it schedules at most one wake-up on the loop
    until that wake-up ran (so the ingest thread pays one call per batch, not per client).
    """

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self.loop = loop
        self._future: asyncio.Future[None] = loop.create_future()
        self._scheduled = False
        self._lock = threading.Lock()

    def notify(self) -> None:
        """Wake the waiters (thread-safe, cheap when nobody waits or a wake-up is pending)."""
        with self._lock:
            if self._scheduled:
                return
            self._scheduled = True
        with contextlib.suppress(RuntimeError):  # a closed loop: nobody is waiting any more
            self.loop.call_soon_threadsafe(self._wake)

    def _wake(self) -> None:
        with self._lock:
            self._scheduled = False
        future, self._future = self._future, self.loop.create_future()
        if not future.done():
            future.set_result(None)

    def current(self) -> asyncio.Future[None]:
        """The future the next notification resolves: take it *before* reading the log, so
        that events appended in between are never waited for."""
        return self._future

    @staticmethod
    async def wait(future: asyncio.Future[None], timeout_s: float) -> bool:
        """Wait for ``future`` (from :meth:`current`); False when ``timeout_s`` passed first."""
        try:
            await asyncio.wait_for(asyncio.shield(future), timeout_s)
        except TimeoutError:
            return False
        return True
