"""Zenoh sessions for the service processes: client configuration, patient opening, instance
names. Shared by every service so they connect the same way."""

from __future__ import annotations

import json
import logging
import os
import socket
import threading
from collections.abc import Sequence

import zenoh

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
"""Where the embedded router listens by default and the services connect by default."""


LEASE_MS = 2000
"""Lease a service's session announces: a process that stops answering (hung, stopped, cut
off) loses its session, and its liveliness tokens, about 1.5 s later instead of the default
10 s, so that a hung tracker's workers continue elsewhere within 3 s. Keep-alives are sent by
zenoh's own threads (four per lease), not by Python code, so a busy service keeps its lease."""


def client_config(connect: Sequence[str]) -> zenoh.Config:
    """A client session's config: explicit endpoints, multicast scouting off, wait for the router
    at most one second, a 2-second lease (:data:`LEASE_MS`)."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("client"))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/timeout_ms", "1000")
    conf.insert_json5("transport/link/tx/lease", str(LEASE_MS))
    return conf


def open_session(connect: Sequence[str], stop: threading.Event) -> zenoh.Session | None:
    """A client session, retried every second until a router answers; ``None`` if ``stop`` is
    set first (so a signal during start-up is honoured)."""
    logged = False
    while not stop.is_set():
        try:
            return zenoh.open(client_config(connect))
        except zenoh.ZError as exc:
            if not logged:
                logging.getLogger("aislesight").info("waiting for a router: %s", exc)
                logged = True
            stop.wait(0.1)
    return None


def default_instance() -> str:
    """``<host>-<pid>`` with characters outside a key chunk replaced."""
    host = "".join(c if c.isalnum() or c in "-_." else "-" for c in socket.gethostname())
    return f"{host or 'host'}-{os.getpid()}"
