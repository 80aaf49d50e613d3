"""Zenoh channel handlers whose depth the tracker can report.

A ``zenoh.handlers.FifoChannel`` does not say how many items wait in it. :class:`Channel` reads
one in refills: when nothing it took is left, it takes every waiting item (at most the
channel's capacity) into a queue of its own, and hands them out one at a time. Its ``depth``
is what the last refill took that is not handled yet; a refill that takes a whole capacity
found the channel full (zenoh was holding back deliveries meanwhile: every key of the session
waits), and is counted.
"""

from __future__ import annotations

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
