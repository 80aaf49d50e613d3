"""Zenoh channel handlers whose depth the tracker can report: :class:`Channel` read by the
serving loop itself, :class:`Feed` read on a thread of its own (the poses').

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


class Feed:
    """A zenoh handler read on a thread of its own, handed to the serving loop in batches.

    The thread blocks in the handler's ``recv`` (the interpreter lock is released meanwhile),
    takes every item waiting behind the first (at most ``capacity``) and hands them over at
    once; so an item wakes a loop waiting in :meth:`wait` straight away, and the loop needs no
    short sleeps to see it soon. The next batch is taken once the loop has taken this one (so
    under load the thread takes the interpreter lock once per ``capacity`` items, not per
    few). ``try_recv``, ``depth`` and ``full`` are :class:`Channel`'s: items taken off the
    handler and not handled yet, and batches of a whole capacity (the handler was found full:
    zenoh was holding deliveries back meanwhile, as with :class:`Channel`).

    Args:
        handler: The subscriber's handler (``Subscriber.handler`` of a ``FifoChannel``).
        capacity: The handler's capacity.

    Attributes:
        full: Batches that took a whole capacity.

    >>> import queue
    >>> class Fake:
    ...     def __init__(self, items): self.q = queue.SimpleQueue(); [self.q.put(i) for i in items]
    ...     def recv(self):
    ...         item = self.q.get()
    ...         if item is None: raise RuntimeError("closed")
    ...         return item
    ...     def try_recv(self): return None if self.q.empty() else self.q.get()
    >>> f = Feed(Fake("abc"), 4)
    >>> f.start(); f.wait(5.0)
    True
    >>> [f.try_recv() for _ in range(3)], f.try_recv(), f.depth()
    (['a', 'b', 'c'], None, 0)
    >>> f.handler.q.put(None); f.close()
    """

    def __init__(self, handler: BlockingReceiver, capacity: int) -> None:
        if capacity < 1:
            raise ValueError("a channel holds at least one item")
        self.handler = handler
        self.capacity = capacity
        self.full = 0
        self._cond = threading.Condition(threading.Lock())
        self._waiting: deque[Any] = deque()  # handed over by the thread, not taken yet
        self._taken: deque[Any] = deque()  # the loop's
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="feed", daemon=True)

    def start(self) -> None:
        """Start the receiving thread."""
        self._thread.start()

    def close(self, timeout: float = 5.0) -> None:
        """Stop handing over and wait for the thread (it ends once the handler is closed: the
        subscriber undeclared)."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        if self._thread.is_alive():
            self._thread.join(timeout)

    def _run(self) -> None:
        recv, pull, cap, cond = self.handler.recv, self.handler.try_recv, self.capacity, self._cond
        while True:
            with cond:  # one batch at a time: the next once the loop has taken this one
                while self._waiting and not self._closed:
                    cond.wait()
                if self._closed:
                    return
            try:
                batch = [recv()]
            except Exception:  # the handler is closed (zenoh.ZError): nothing more comes
                return
            for _ in range(cap - 1):
                item = pull()
                if item is None:
                    break
                batch.append(item)
            else:
                self.full += 1
            with cond:
                if self._closed:
                    return
                self._waiting.extend(batch)
                cond.notify_all()

    def try_recv(self) -> Any:
        """The next item, ``None`` when none waits."""
        taken = self._taken
        if not taken:
            if not self._waiting:
                return None
            with self._cond:
                self._taken, self._waiting = self._waiting, taken
                self._cond.notify_all()
            taken = self._taken
        return taken.popleft()

    def wait(self, timeout: float) -> bool:
        """Wait until an item waits or ``timeout`` seconds have passed; True if one does."""
        if self._taken or self._waiting:
            return True
        with self._cond:
            if not self._waiting:
                self._cond.wait(timeout)
            return bool(self._waiting)

    def depth(self) -> int:
        """Items taken off the handler and not handled yet."""
        return len(self._taken) + len(self._waiting)
