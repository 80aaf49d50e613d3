"""Process-level plumbing shared by the service processes: logging, signals, parent watch."""

from __future__ import annotations

import faulthandler
import logging
import os
import signal
import sys
import threading

LOG_FORMAT = "%(asctime)s %(name)s %(levelname)s %(message)s"


def configure_logging() -> None:
    """Log to stderr at ``$AISLESIGHT_LOG_LEVEL`` (default INFO)."""
    logging.basicConfig(
        level=os.environ.get("AISLESIGHT_LOG_LEVEL", "INFO"), format=LOG_FORMAT, stream=sys.stderr
    )


SHUTDOWN_DUMP_S = 10.0
"""A service still running this long after SIGINT/SIGTERM writes every thread's stack to
stderr (once), so that a stuck shutdown says where it is stuck."""


def stop_on_signals() -> threading.Event:
    """An event that SIGINT and SIGTERM set (the service loop then closes everything)."""
    stop = threading.Event()

    def handler(signum: int, frame: object) -> None:
        if not stop.is_set():
            faulthandler.dump_traceback_later(SHUTDOWN_DUMP_S, exit=False)
        # not ``stop.set()`` here: the handler runs on the main thread, which may be inside
        # ``stop.wait()`` holding the event's lock, and would deadlock on it
        threading.Thread(target=stop.set, name="stop", daemon=True).start()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return stop


def parent_gone(parent_pid: int | None) -> bool:
    """True when a parent to follow was given and this process no longer has it."""
    return parent_pid is not None and os.getppid() != parent_pid
