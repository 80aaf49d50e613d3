"""Process-level plumbing shared by the service processes: logging, signals, parent watch."""

from __future__ import annotations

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


def stop_on_signals() -> threading.Event:
    """An event that SIGINT and SIGTERM set (the service loop then closes everything)."""
    stop = threading.Event()

    def handler(signum: int, frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return stop


def parent_gone(parent_pid: int | None) -> bool:
    """True when a parent to follow was given and this process no longer has it."""
    return parent_pid is not None and os.getppid() != parent_pid
