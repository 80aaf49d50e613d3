"""Draining zenoh channels on a service's own thread (zenoh callbacks must not block, so
every service loops over ``FifoChannel`` handlers instead)."""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import Any

log = logging.getLogger("aislesight")

Source = tuple[Any, Callable[[Any], object]]
"""A channel handler (anything with ``try_recv()``) and the function each item goes to."""


def drain(sources: Sequence[Source], batch: int, on_error: Callable[[], object]) -> bool:
    """Hand up to ``batch`` waiting items of each source, in order, to its function.

    A function that raises never ends the loop: ``on_error()`` is called (count it) and the
    exception is logged.

    Returns:
        True when any item was handled.
    """
    busy = False
    for source, handle in sources:
        for _ in range(batch):
            item = source.try_recv()
            if item is None:
                break
            busy = True
            try:
                handle(item)
            except Exception:  # one bad message never ends the loop
                on_error()
                log.exception("failed to handle a message")
    return busy
