"""Zenoh channel handlers whose depth the tracker can report: :class:`Channel` read by the
serving loop itself, and :class:`Feed` (the poses'), which the loop can also wait on.

A ``zenoh.handlers.FifoChannel`` does not say how many items wait in it. :class:`Channel` reads
one in refills: when nothing it took is left, it takes every waiting item (at most the
channel's capacity) into a queue of its own, and hands them out one at a time. Its ``depth``
is what the last refill took that is not handled yet; a refill that takes a whole capacity
found the channel full (zenoh was holding back deliveries meanwhile: every key of the session
waits), and is counted.
"""

from __future__ import annotations

import threading
from collections import deque
from typing import Any, Protocol


class Receiver(Protocol):
    """A zenoh handler (subscriber, queryable): anything with ``try_recv()``."""

    def try_recv(self) -> Any: ...


class Channel:
    """A zenoh handler read in refills, its depth known.

    Args:
        handler: The zenoh handler (``FifoChannel`` of ``capacity``).
        capacity: The handler's capacity.

    Attributes:
        full: Refills that found the channel full.

    >>> class Fake:
    ...     def __init__(self, items): self.items = list(items)
    ...     def try_recv(self): return self.items.pop(0) if self.items else None
    >>> c = Channel(Fake("abc"), 2)
    >>> c.try_recv(), c.depth(), c.full, c.try_recv(), c.try_recv(), c.try_recv()
    ('a', 1, 1, 'b', 'c', None)
    """

    def __init__(self, handler: Receiver, capacity: int) -> None:
        if capacity < 1:
            raise ValueError("a channel holds at least one item")
        self.handler = handler
        self.capacity = capacity
        self.full = 0
        self._taken: deque[Any] = deque()

    def try_recv(self) -> Any:
        """The next item, ``None`` when none waits."""
        taken = self._taken
        if not taken:
            pull = self.handler.try_recv
            for _ in range(self.capacity):
                item = pull()
                if item is None:
                    break
                taken.append(item)
            else:
                self.full += 1
            if not taken:
                return None
        return taken.popleft()

    def depth(self) -> int:
        """Items taken off the channel and not handled yet."""
        return len(self._taken)


class BlockingReceiver(Receiver, Protocol):
    """A zenoh handler that can also block until an item comes (``Handler.recv``; it raises
    once the channel is closed and empty)."""

    def recv(self) -> Any: ...


class Feed(Channel):
    """A :class:`Channel` whose loop can wait for the next item instead of sleeping.

    The loop reads the handler itself in refills, as :class:`Channel` does, while it has work
    (so a busy loop pays nothing more). When it runs out it calls :meth:`wait`: that hands the
    reading to a thread of its own, blocked in the handler's ``recv`` (the interpreter lock
    released), and the first item that comes wakes the loop at once; the thread then gives
    the reading back (the loop refills behind that item, so the order is kept). Until an item
    comes the loop does not touch the handler, and :meth:`try_recv` gives ``None``.

    Args:
        handler: The subscriber's handler (``Subscriber.handler`` of a ``FifoChannel``).
        capacity: The handler's capacity.

    >>> import queue
    >>> class Fake:
    ...     def __init__(self): self.q = queue.SimpleQueue()
    ...     def recv(self):
    ...         item = self.q.get()
    ...         if item is None: raise RuntimeError("closed")
    ...         return item
    ...     def try_recv(self): return None if self.q.empty() else self.q.get()
    >>> f = Feed(Fake(), 4)
    >>> f.start(); f.try_recv(), f.wait(0.01)
    (None, False)
    >>> _ = [f.handler.q.put(i) for i in "abc"]; f.wait(5.0)
    True
    >>> [f.try_recv() for _ in range(4)]
    ['a', 'b', 'c', None]
    >>> f.handler.q.put(None); f.close()
    """

    def __init__(self, handler: BlockingReceiver, capacity: int) -> None:
        super().__init__(handler, capacity)
        self._recv = handler.recv
        self._cond = threading.Condition(threading.Lock())
        self._armed = False  # the thread reads the handler (the loop does not meanwhile)
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="feed", daemon=True)

    def start(self) -> None:
        """Start the waiting thread."""
        self._thread.start()

    def close(self, timeout: float = 5.0) -> None:
        """Stop the thread (one blocked in ``recv`` ends once the handler is closed: the
        subscriber undeclared)."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        if self._thread.is_alive():
            self._thread.join(timeout)

    def _run(self) -> None:
        cond = self._cond
        while True:
            with cond:
                while not self._armed and not self._closed:
                    cond.wait()
                if self._closed:
                    return
            try:
                item = self._recv()
            except Exception:  # the handler is closed (zenoh.ZError): nothing more comes
                return
            with cond:
                self._taken.append(item)
                self._armed = False
                cond.notify_all()

    def try_recv(self) -> Any:
        """The next item, ``None`` when none waits (or while the thread waits for one)."""
        if not self._taken and self._armed:
            return None
        return super().try_recv()

    def wait(self, timeout: float) -> bool:
        """Wait until an item comes or ``timeout`` seconds have passed; True if one did."""
        with self._cond:
            if self._taken:
                return True
            if not self._armed:
                self._armed = True
                self._cond.notify_all()
            self._cond.wait(timeout)
            return bool(self._taken)
