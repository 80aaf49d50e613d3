"""The gateway's zenoh side: one thread that opens the session (retrying until a router
answers), follows the contract's keys through bounded FIFO channels, and puts what arrives
into :class:`services.gateway.state.GatewayState`. Zenoh's own threads only enqueue; nothing
here runs on the event loop, and nothing on the event loop waits for zenoh except
:meth:`Ingest.put` / :meth:`Ingest.get` run through ``asyncio.to_thread``.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from services.drain import drain
from services.gateway.settings import GatewaySettings
from services.gateway.state import GatewayState
from services.process import parent_gone
from services.session import open_session
from shared.wire import ActiveLayout, ServiceStats, WireError, decode, encode

log = logging.getLogger("aislesight.gateway")
SERVICE = "gateway"
JSON = "application/json"
BATCH = 512
IDLE_WAIT_S = 0.001
HOUSEKEEPING_S = 0.5


class Ingest:
    """The zenoh session and the thread that drains it into the state.

    Args:
        settings: The gateway's settings.
        state: Where everything goes.
        notify: Called (from this thread) after each pass that added events.
        on_age: Called with an estimate's age in seconds (publish time to receipt), when the
            tracker's session stamps its samples.
    """

    def __init__(
        self,
        settings: GatewaySettings,
        state: GatewayState,
        instance: str,
        notify: Callable[[], None] = lambda: None,
        on_age: Callable[[float], None] = lambda age: None,
    ) -> None:
        self.settings = settings
        self.keys = settings.keys
        self.state = state
        self.instance = instance
        self.notify = notify
        self.on_age = on_age
        self.session: zenoh.Session | None = None
        self.stop = threading.Event()
        self.ready = threading.Event()  # the session is open and subscriptions declared
        self.parent_gone = False
        self.thread = threading.Thread(target=self._run, name="zenoh-ingest", daemon=True)

    # --- life cycle ---------------------------------------------------------------------
    def start(self) -> None:
        self.thread.start()

    def close(self, timeout_s: float = 10.0) -> None:
        """Stop the thread; it closes the session."""
        self.stop.set()
        self.thread.join(timeout=timeout_s)

    # --- requests from handlers (run them in a worker thread) ---------------------------
    def put(self, key: str, body: bytes) -> None:
        """Publish ``body`` on ``key``.

        Raises:
            ConnectionError: no session yet.
        """
        session = self.session
        if session is None:
            raise ConnectionError("the gateway is not connected to zenoh yet")
        session.put(key, body, encoding=JSON)

    def get(self, key: str, timeout_s: float) -> tuple[bool, bytes] | None:
        """``(ok, payload)`` of the first reply to ``get key``, ``None`` without a reply.

        Raises:
            ConnectionError: no session yet.
        """
        session = self.session
        if session is None:
            raise ConnectionError("the gateway is not connected to zenoh yet")
        for reply in session.get(key, timeout=timeout_s):
            if reply.ok is not None:
                return True, reply.ok.payload.to_bytes()
            if reply.err is not None:
                payload = reply.err.payload.to_bytes()
                if payload == b"Timeout":
                    continue
                return False, payload
        return None

    # --- the thread ---------------------------------------------------------------------
    def _run(self) -> None:
        session = open_session(
            self.settings.zenoh_connect, self.stop, config_file=self.settings.zenoh_config
        )
        if session is None:
            return
        try:
            self.session = session
            self._serve(session)
        except Exception:
            log.exception("the zenoh ingest thread failed")
        finally:
            self.session = None
            self.state.zenoh_connected = False
            session.close()  # type: ignore[no-untyped-call]

    def _serve(self, s: zenoh.Session) -> None:
        keys, st = self.keys, self.state
        fifo = zenoh.handlers.FifoChannel
        subs: list[tuple[Any, Callable[[zenoh.Sample], None]]] = [
            (s.declare_subscriber(keys.all_intents(), fifo(16384)), self._on_intent),
            (s.declare_subscriber(keys.all_rejected(), fifo(4096)), self._on_rejected),
            (s.declare_subscriber(keys.rejected(), fifo(1024)), self._on_site_rejected),
            (s.declare_subscriber(keys.all_expired(), fifo(4096)), self._on_expired),
            (s.declare_subscriber(keys.all_policy_status(), fifo(1024)), self._on_status),
            (s.declare_subscriber(keys.layouts_active(), fifo(256)), self._on_active),
            (
                s.declare_subscriber(keys.all_service_stats(), fifo(1024)),
                self._on_stats,
            ),
            (
                s.liveliness().declare_subscriber(keys.all_services(), fifo(256), history=True),
                self._on_service,
            ),
        ]
        token = s.liveliness().declare_token(keys.service(SERVICE, self.instance))
        self.ready.set()
        self._initial_queries()
        next_house = next_stats = time.monotonic()

        def count_error() -> None:
            st.counters["internal_errors"] += 1

        try:
            while not self.stop.is_set():
                busy = drain(subs, BATCH, count_error)
                if busy:
                    self.notify()
                now = time.monotonic()
                if now >= next_house:
                    next_house = now + HOUSEKEEPING_S
                    self._housekeeping(s, now)
                if now >= next_stats:
                    next_stats = now + self.settings.stats_period_s
                    self._publish_stats(s)
                if not busy:
                    self.stop.wait(IDLE_WAIT_S)
        finally:
            token.undeclare()  # type: ignore[no-untyped-call]
            for sub, _ in subs:
                sub.undeclare()

    def _initial_queries(self) -> None:
        """What was announced before this gateway started: statuses, the active layout, and
        every tracked worker's latest resumable estimate (what the trackers answer to
        ``get workers/*/intent``; later estimates that arrived meanwhile win by ``seq``)."""
        assert self.session is not None
        try:
            now = time.monotonic()
            for reply in self.session.get(self.keys.all_intents(), timeout=2.0):
                if reply.ok is not None:
                    self.state.on_intent(reply.ok.payload.to_bytes(), now)
            for reply in self.session.get(self.keys.all_policy_status(), timeout=2.0):
                if reply.ok is not None:
                    self.state.on_status(reply.ok.payload.to_bytes())
            found = self.get(self.keys.layouts_active(), 2.0)
            if found is not None and found[0]:
                active = self.state.set_active(decode(ActiveLayout, found[1]).layout_id)
                if self.state.layout_status(active) is None:
                    status = self.get(self.keys.policy_status(active), 2.0)
                    if status is not None and status[0]:
                        self.state.on_status(status[1])
        except (WireError, zenoh.ZError) as exc:
            log.warning("could not read the current layouts: %s", exc)
        self.notify()

    def _housekeeping(self, s: zenoh.Session, now: float) -> None:
        connected = bool(list(s.info.routers_zid()))
        if connected and not self.state.zenoh_connected:
            log.info("connected to a zenoh router")
        self.state.zenoh_connected = connected
        self.state.forget_idle(now, self.settings.forget_after_s)
        if parent_gone(self.settings.parent_pid):
            log.info("parent process is gone; stopping")
            self.parent_gone = True
            self.stop.set()

    def _publish_stats(self, s: zenoh.Session) -> None:
        counters = dict(self.state.counters)
        counters["workers"] = len(self.state.workers)
        stats = ServiceStats(service=SERVICE, instance=self.instance, counters=counters)
        s.put(self.keys.service_stats(SERVICE, self.instance), encode(stats), encoding=JSON)

    # --- handlers -----------------------------------------------------------------------
    def _on_intent(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        if self.state.on_intent(sample.payload.to_bytes(), time.monotonic()) is None:
            return
        ts = sample.timestamp
        if ts is not None:
            self.on_age(max(0.0, time.time() - ts.get_time().timestamp()))

    def _on_rejected(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self.state.on_rejected(sample.payload.to_bytes(), site_wide=False)

    def _on_site_rejected(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self.state.on_rejected(sample.payload.to_bytes(), site_wide=True)

    def _on_expired(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self.state.on_expired(sample.payload.to_bytes())

    def _on_status(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self.state.on_status(sample.payload.to_bytes())

    def _on_active(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self.state.on_active(sample.payload.to_bytes())

    def _on_stats(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self.state.on_stats(sample.payload.to_bytes(), time.monotonic())

    def _on_service(self, sample: zenoh.Sample) -> None:
        parsed = self.keys.service_of(str(sample.key_expr))
        if parsed is not None:
            self.state.on_service_token(*parsed, alive=sample.kind == zenoh.SampleKind.PUT)
