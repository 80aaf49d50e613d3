"""A whole stack for the gateway's tests: a router, the policy cache, a tracker and the
gateway, each a real process on loopback, plus a zenoh client session to publish poses."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import httpx
import zenoh

from tests.integration.support import (
    LAYOUT,
    Proc,
    client,
    free_port,
    start_router,
    start_service,
    wait_until,
)

WRITE_KEY = "test-write-key-0123456789"
READ_KEY = "test-read-key-0123456789"


@dataclass
class Stack:
    endpoint: str
    base_url: str
    log_dir: Path
    procs: dict[str, Proc]
    session: zenoh.Session
    http: httpx.Client

    def logs(self) -> str:
        return "\n".join(f"--- {n}\n{p.log()}" for n, p in self.procs.items())

    def write_headers(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {WRITE_KEY}"}


def start_gateway(endpoint: str, port: int, log_dir: Path, *extra: str) -> Proc:
    args = [sys.executable, "-m", "services.gateway", "--zenoh-connect", endpoint,
            "--http-port", str(port), "--stats-period-s", "0.5", *extra]  # fmt: skip
    return Proc("gateway", args, log_dir)


def gateway_ready(http: httpx.Client) -> bool:
    try:
        return http.get("/readyz").status_code == 200
    except httpx.HTTPError:
        return False


@contextmanager
def stack(base: Path, *gateway_args: str, layout: Path = LAYOUT) -> Iterator[Stack]:
    """Start everything, wait until the gateway is ready, yield, stop everything."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    log_dir = base / "logs"
    log_dir.mkdir(parents=True, exist_ok=True)
    keys = base / "api-keys"
    keys.write_text(f"write {WRITE_KEY}\nread {READ_KEY}\n")
    procs: dict[str, Proc] = {"router": start_router(endpoint, log_dir)}
    session = None
    http = None
    try:
        session = client(endpoint)
        procs["cache"] = start_service(
            "services.policy_cache", endpoint, log_dir, "--cache-dir", str(base / "cache"),
            "--layout", str(layout), "--stats-period-s", "0.5",
        )  # fmt: skip
        procs["tracker"] = start_service(
            "services.tracker", endpoint, log_dir, "--stats-period-s", "0.5"
        )
        port = free_port()
        procs["gateway"] = start_gateway(
            endpoint, port, log_dir, "--api-keys-file", str(keys), *gateway_args
        )
        base_url = f"http://127.0.0.1:{port}"
        http = httpx.Client(base_url=base_url, timeout=10.0)
        s = Stack(endpoint, base_url, log_dir, procs, session, http)
        wait_until("the gateway to be ready", lambda: gateway_ready(http), timeout_s=60)
        yield s
    finally:
        if http is not None:
            http.close()
        if session is not None:
            session.close()
        for name in ("gateway", "tracker", "cache", "router"):
            proc = procs.get(name)
            if proc is not None:
                proc.stop()
