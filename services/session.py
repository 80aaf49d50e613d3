"""Zenoh sessions for the service processes: client configuration, patient opening, instance
names. Shared by every service so they connect the same way."""

from __future__ import annotations

import json
import logging
import os
import re
import socket
import threading
from collections.abc import Mapping, Sequence
from pathlib import Path

import zenoh

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
"""Where the embedded router listens by default and the services connect by default."""


TRACKER_LEASE_MS = 2000
"""Lease a tracker's sessions announce: a tracker that stops answering (hung, stopped, cut
off) loses its sessions, and its liveliness tokens, about 1.5 s later instead of zenoh's default
10 s, so that its workers continue elsewhere within 3 s. Keep-alives are sent by zenoh's own
threads (four per lease), not by Python code, so a busy tracker keeps its lease; the other
services keep zenoh's default."""


ZENOH_CONFIG_ENV = "ZENOH_CONFIG"
"""The environment variable that names a zenoh configuration file (zenoh's own clients read
it too); ``--zenoh-config FILE`` wins over it."""


def zenoh_config_path(flag: Path | str | None, env: Mapping[str, str]) -> Path | None:
    """The zenoh configuration file to read: ``--zenoh-config``, else ``$ZENOH_CONFIG``, else
    ``None``.

    Raises:
        ValueError: the file does not exist or zenoh does not accept it (the message names it).
    """
    value = flag if flag not in (None, "") else env.get(ZENOH_CONFIG_ENV) or None
    if value is None:
        return None
    path = Path(value)
    if not path.is_file():
        raise ValueError(f"zenoh configuration {path} does not exist")
    try:
        zenoh.Config.from_file(str(path))
    except zenoh.ZError as exc:
        raise ValueError(f"zenoh configuration {config_error(path, str(exc))}") from None
    return path


RUST_SOURCE = re.compile(r"\s+at \S+\.rs:\d+\.?\s*$")
JSON5_AT = re.compile(r"-->\s*(\d+):(\d+).*=\s*(.+)$", re.S)
SERDE_AT = re.compile(r'msg: "(.*)", location: Some\(Location \{ line: (\d+), column: (\d+)')


def config_error(path: Path, message: str) -> str:
    """``path:line:column: reason`` (or ``path: reason``) from a zenoh configuration error,
    on one line, without the zenoh source location it ends with.

    >>> config_error(Path("z.json5"), " --> 2:5\\n  |\\n  = expected object at /x/lib.rs:9.")
    'z.json5:2:5: expected object'
    >>> config_error(Path("z.json5"), 'JSON error: Message { msg: "unknown field `a`", '
    ...     'location: Some(Location { line: 1, column: 2 }) } at /x/lib.rs:1.')
    'z.json5:1:2: unknown field `a`'
    """
    text = RUST_SOURCE.sub("", message)
    if found := JSON5_AT.search(text):
        line, column, reason = found.groups()
    elif found := SERDE_AT.search(text):
        reason, line, column = found.groups()
    else:
        return f"{path}: {' '.join(text.split())}"
    return f"{path}:{line}:{column}: {' '.join(reason.split())}"


def base_config(config_file: Path | None) -> zenoh.Config:
    """The file's configuration (``zenoh.Config.from_file``), or zenoh's defaults."""
    return zenoh.Config() if config_file is None else zenoh.Config.from_file(str(config_file))


def set_unless_configured(conf: zenoh.Config, key: str, value: object) -> None:
    """Insert ``value`` (as JSON) at ``key`` unless ``conf`` already holds something other than
    zenoh's default there: what a configuration file sets wins over the service's own setting.
    """
    if conf.get_json(key) == zenoh.Config().get_json(key):
        conf.insert_json5(key, json.dumps(value))


def client_config(
    connect: Sequence[str],
    lease_ms: int | None = None,
    timestamping: bool = False,
    config_file: Path | None = None,
) -> zenoh.Config:
    """A client session's config: explicit endpoints, multicast scouting off, wait for the router
    at most one second; ``lease_ms`` replaces zenoh's default lease (10 s); ``timestamping``
    makes the session stamp what it publishes (``sample.timestamp``: an HLC time of the
    publishing host, so that consumers can tell an estimate's age).

    With ``config_file`` (a zenoh JSON5 configuration: TLS, credentials, ...), the file is the
    base and each of these settings applies only where the file leaves zenoh's default: the
    file's ``mode``, ``connect/endpoints``, ``scouting/multicast/enabled``,
    ``connect/timeout_ms``, ``transport/link/tx/lease`` and ``timestamping/enabled`` win.
    """
    conf = base_config(config_file)
    set_unless_configured(conf, "mode", "client")
    set_unless_configured(conf, "connect/endpoints", list(connect))
    set_unless_configured(conf, "scouting/multicast/enabled", False)
    set_unless_configured(conf, "connect/timeout_ms", 1000)
    if lease_ms is not None:
        set_unless_configured(conf, "transport/link/tx/lease", int(lease_ms))
    if timestamping:
        set_unless_configured(conf, "timestamping/enabled", True)
    return conf


def router_config(*listen: str, config_file: Path | None = None) -> zenoh.Config:
    """A router session listening on every endpoint of ``listen``, multicast scouting off; with
    ``config_file``, the file's ``mode``, ``listen/endpoints`` and scouting win."""
    conf = base_config(config_file)
    set_unless_configured(conf, "mode", "router")
    set_unless_configured(conf, "listen/endpoints", list(listen))
    set_unless_configured(conf, "scouting/multicast/enabled", False)
    return conf


def open_session(
    connect: Sequence[str],
    stop: threading.Event,
    lease_ms: int | None = None,
    timestamping: bool = False,
    config_file: Path | None = None,
) -> zenoh.Session | None:
    """A client session, retried every second until a router answers; ``None`` if ``stop`` is
    set first (so a signal during start-up is honoured). ``config_file``: see
    :func:`client_config`."""
    logged = False
    while not stop.is_set():
        try:
            return zenoh.open(client_config(connect, lease_ms, timestamping, config_file))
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
