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


TRACKER_LEASE_MS = 2000
"""Lease a tracker's sessions announce: a tracker that stops answering (hung, stopped, cut
off) loses its sessions, and its liveliness tokens, about 1.5 s later instead of zenoh's default
10 s, so that its workers continue elsewhere within 3 s. Keep-alives are sent by zenoh's own
threads (four per lease), not by Python code, so a busy tracker keeps its lease; the other
services keep zenoh's default."""


def client_config(
    connect: Sequence[str], lease_ms: int | None = None, timestamping: bool = False
) -> zenoh.Config:
    """A client session's config: explicit endpoints, multicast scouting off, wait for the router
    at most one second; ``lease_ms`` replaces zenoh's default lease (10 s); ``timestamping``
    makes the session stamp what it publishes (``sample.timestamp``: an HLC time of the
    publishing host, so that consumers can tell an estimate's age)."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("client"))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/timeout_ms", "1000")
    if lease_ms is not None:
        conf.insert_json5("transport/link/tx/lease", str(int(lease_ms)))
    if timestamping:
        conf.insert_json5("timestamping/enabled", "true")
    return conf


def open_session(
    connect: Sequence[str],
    stop: threading.Event,
    lease_ms: int | None = None,
    timestamping: bool = False,
) -> zenoh.Session | None:
    """A client session, retried every second until a router answers; ``None`` if ``stop`` is
    set first (so a signal during start-up is honoured)."""
    logged = False
    while not stop.is_set():
        try:
            return zenoh.open(client_config(connect, lease_ms, timestamping))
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
