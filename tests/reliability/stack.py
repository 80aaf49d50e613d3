"""The fault tests' stack: a router, policy caches, trackers and the gateway, each a real
process on loopback that a test can kill (``SIGKILL``), stop (``SIGSTOP``) and start again;
an SSE reader; recovery times measured from readiness conditions (printed, never asserted)."""

from __future__ import annotations

import json
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import zenoh

from shared.keys import KeySpace
from tests.gateway.support import gateway_ready, start_gateway
from tests.integration.support import (
    LAYOUT,
    Proc,
    client,
    free_port,
    start_router,
    start_service,
    tokens,
    wait_until,
)

K = KeySpace()


def recovery(what: str, since: float, condition: Callable[[], Any], timeout_s: float = 60) -> float:
    """Wait for ``condition``; print and return the seconds from ``since`` (monotonic)."""
    wait_until(what, condition, timeout_s=timeout_s)
    seconds = time.monotonic() - since
    print(f"recovery: {what}: {seconds:.2f} s")
    return seconds


def kill(proc: Proc) -> None:
    """SIGKILL and reap: no goodbye, no clean close."""
    proc.popen.send_signal(signal.SIGKILL)
    proc.popen.wait()


@dataclass
class Stack:
    """Processes by name around one router endpoint, and a client session on it."""

    base: Path
    endpoint: str = field(default_factory=lambda: f"tcp/127.0.0.1:{free_port()}")
    http_port: int = field(default_factory=free_port)
    procs: dict[str, Proc] = field(default_factory=dict)
    session: zenoh.Session | None = None

    @property
    def log_dir(self) -> Path:
        path = self.base / "logs"
        path.mkdir(parents=True, exist_ok=True)
        return path

    @property
    def s(self) -> zenoh.Session:
        assert self.session is not None
        return self.session

    def start_router(self) -> Proc:
        self.procs["router"] = start_router(self.endpoint, self.log_dir)
        return self.procs["router"]

    def start_cache(
        self,
        name: str = "cache",
        cache_dir: Path | None = None,
        layout: Path | None = LAYOUT,
        wrapper: Sequence[str] = (),
    ) -> Proc:
        """Policy cache ``name`` on ``cache_dir`` (default ``base/cache``), registering and
        activating ``layout`` (none: only what the directory holds), its command line after
        ``wrapper`` (e.g. ``prlimit --fsize=N``)."""
        folder = cache_dir or self.base / "cache"
        flags = ["--layout", str(layout)] if layout is not None else []
        args = [*wrapper, sys.executable, "-m", "services.policy_cache",
                "--zenoh-connect", self.endpoint, "--cache-dir", str(folder),
                "--stats-period-s", "0.5", "--instance", name, *flags]  # fmt: skip
        self.procs[name] = Proc("policy_cache", args, self.log_dir)
        return self.procs[name]

    def start_tracker(self, instance: str, *extra: str) -> Proc:
        self.procs[instance] = start_service(
            "services.tracker", self.endpoint, self.log_dir, "--instance", instance,
            "--stats-period-s", "0.25", *extra,
        )  # fmt: skip
        return self.procs[instance]

    def start_gateway(self, *extra: str) -> Proc:
        self.procs["gateway"] = start_gateway(self.endpoint, self.http_port, self.log_dir, *extra)
        return self.procs["gateway"]

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self.http_port}"

    def ready(self) -> bool:
        """The gateway answers ``/readyz`` with 200."""
        with httpx.Client(base_url=self.base_url, timeout=2.0) as http:
            return gateway_ready(http)

    def readyz(self) -> tuple[int, Any]:
        """``(status, body)`` of ``/readyz``; ``(0, None)`` when nothing answers."""
        try:
            r = httpx.get(self.base_url + "/readyz", timeout=2.0)
        except httpx.HTTPError:
            return 0, None
        return r.status_code, r.json()

    def metric(self, name: str) -> float:
        """A sample without labels of the gateway's ``/metrics`` (``-1`` when absent)."""
        text = httpx.get(self.base_url + "/metrics", timeout=5.0).text
        for line in text.splitlines():
            parts = line.split()
            if len(parts) == 2 and parts[0] == name:
                return float(parts[1])
        return -1.0

    def has_token(self, key_expr: str) -> bool:
        return bool(tokens(self.s, key_expr))

    def logs(self) -> str:
        return "\n".join(f"--- {n}\n{p.log()[-4000:]}" for n, p in self.procs.items())


@contextmanager
def stack(base: Path) -> Iterator[Stack]:
    """A router and a client session; every process a test starts is stopped at the end
    (SIGCONT first, in case it was stopped)."""
    st = Stack(base)
    st.start_router()
    try:
        st.session = client(st.endpoint)
        yield st
    finally:
        if st.session is not None:
            st.session.close()
        for name in [n for n in st.procs if n != "router"] + ["router"]:
            proc = st.procs[name]
            if proc.popen.poll() is None:
                proc.popen.send_signal(signal.SIGCONT)
                proc.stop()


@dataclass
class SseEvent:
    event: str
    id: str | None
    data: Any
    at: float
    """When it arrived (monotonic seconds)."""


class SseReader:
    """A client of ``/api/v1/events`` on its own thread: every event, in order, with its
    arrival time. Stops at the end of the stream (e.g. the gateway died) or on ``close()``."""

    def __init__(
        self, base_url: str, last_event_id: str | None = None, path: str = "/api/v1/events"
    ) -> None:
        self._lock = threading.Lock()
        self._events: list[SseEvent] = []
        self.ended = threading.Event()
        self._closing = False
        headers = {"Last-Event-ID": last_event_id} if last_event_id else {}
        self._http = httpx.Client(base_url=base_url, timeout=httpx.Timeout(5.0, read=None))
        self._ctx = self._http.stream("GET", path, headers=headers)
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            with self._ctx as response:
                response.raise_for_status()
                fields: dict[str, str] = {}
                for line in response.iter_lines():
                    if self._closing:
                        break
                    if line == "":
                        if "data" in fields or "event" in fields:
                            self._add(fields)
                        fields = {}
                    elif not line.startswith(":"):
                        name, _, value = line.partition(":")
                        fields[name] = value[1:] if value.startswith(" ") else value
        except httpx.HTTPError:
            pass
        finally:
            self.ended.set()

    def _add(self, fields: dict[str, str]) -> None:
        raw = fields.get("data")
        data = json.loads(raw) if raw else None
        event = SseEvent(fields.get("event", "message"), fields.get("id"), data, time.monotonic())
        with self._lock:
            self._events.append(event)

    def events(self, kind: str | None = None) -> list[SseEvent]:
        with self._lock:
            return [e for e in self._events if kind is None or e.event == kind]

    def close(self) -> None:
        self._closing = True
        self._http.close()
        self._thread.join(timeout=5)
