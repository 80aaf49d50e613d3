"""Fetching the active layout and its tables from the policy cache, off the serving thread.

The serving thread says what it wants (:meth:`Fetcher.want_active`, :meth:`Fetcher.want`); the
fetch thread queries the policy cache (``layouts/active``, ``layouts/{id}``, ``policy/{id}``),
retries with a bounded back-off while the tables are being built or the cache is away, and
hands results back through a queue.
"""

from __future__ import annotations

import logging
import queue
import threading
from dataclasses import dataclass

import zenoh

from shared.core.intent import IntentModel
from shared.core.policy import PolicyTables
from shared.keys import KeySpace
from shared.layout_file import parse_layout_json
from shared.policy_store import loads_tables, policy_key
from shared.wire import ActiveLayout, ErrorReply, WireError, decode

log = logging.getLogger("aislesight.tracker")
BACKOFF_S = (0.1, 0.2, 0.5, 1.0, 2.0)


class FetchError(Exception):
    """A query that gave no usable answer (``code`` from the error reply when there is one)."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code
        self.message = message


@dataclass(frozen=True)
class ActiveFound:
    """The policy cache's active layout id."""

    layout_id: str


@dataclass(frozen=True, eq=False)
class Fetched:
    """A layout and its tables, ready to track on."""

    layout_id: str
    key: str
    model: IntentModel


def query_one(session: zenoh.Session, key: str, timeout_s: float) -> bytes:
    """The payload of the first ok reply to ``get key``.

    Raises:
        FetchError: with the error reply's code (``building``, ``unknown_layout``, ...),
            ``timeout``/``error`` for other error replies, or ``no_reply``.
    """
    errors: list[bytes] = []
    for reply in session.get(key, timeout=timeout_s):
        if reply.ok is not None:
            return reply.ok.payload.to_bytes()
        if reply.err is not None:
            errors.append(reply.err.payload.to_bytes())
    if not errors:
        raise FetchError("no_reply", f"nobody answered {key}")
    try:
        err = decode(ErrorReply, errors[0])
    except WireError:
        text = errors[0].decode("utf-8", "replace")
        raise FetchError("timeout" if text == "Timeout" else "error", f"{key}: {text}") from None
    raise FetchError(err.code, f"{key}: {err.message}")


def fetch_model(
    session: zenoh.Session, keys: KeySpace, layout_id: str, timeout_s: float
) -> Fetched:
    """The layout document and tables of ``layout_id``, checked against each other."""
    doc = query_one(session, keys.layout(layout_id), timeout_s)
    try:
        loaded = parse_layout_json(doc.decode("utf-8"), f"layout {layout_id!r}")
    except ValueError as exc:
        raise FetchError("invalid_layout", str(exc)) from None
    key = policy_key(loaded.layout, loaded.model)
    data = query_one(session, keys.policy(layout_id), timeout_s)
    try:
        tables = load_tables_checked(data, key)
        model = IntentModel(loaded.layout, tables, loaded.hmm, loaded.tracking)
        model.lookup.prepare()  # here in the fetch thread, not on the first pose's step
    except ValueError as exc:  # PolicyStoreError included: corrupt, other key, wrong shape
        raise FetchError("invalid_policy", str(exc)) from None
    return Fetched(layout_id, key, model)


def load_tables_checked(data: bytes, key: str) -> PolicyTables:
    """Tables from bytes, verified (checksum, format and ``key``)."""
    return loads_tables(data, expect_key=key, source="fetched policy")


class Fetcher:
    """The fetch thread and its wishes."""

    def __init__(self, session: zenoh.Session, keys: KeySpace, timeout_s: float) -> None:
        self.session = session
        self.keys = keys
        self.timeout_s = timeout_s
        self.results: queue.Queue[ActiveFound | Fetched] = queue.Queue()
        self._cond = threading.Condition()
        self._need_active = False
        self._target: str | None = None
        self._generation = 0
        self._done_generation = -1
        self.failures = 0

    def want_active(self, wanted: bool = True) -> None:
        """Ask (or stop asking) the policy cache for its active layout."""
        with self._cond:
            self._need_active = wanted
            self._cond.notify_all()

    def want(self, layout_id: str) -> None:
        """Fetch the tables of ``layout_id`` (again, even if fetched before)."""
        with self._cond:
            self._target = layout_id
            self._generation += 1
            self._cond.notify_all()

    def _pending(self) -> bool:
        return self._need_active or (
            self._target is not None and self._done_generation != self._generation
        )

    def run(self, stop: threading.Event) -> None:
        """Loop until ``stop``: fetch what is wanted, back off after each failure."""
        attempt = 0
        last_code = ""
        while not stop.is_set():
            with self._cond:
                if not self._pending():
                    self._cond.wait(0.2)
                    continue
                need_active, target, generation = self._need_active, self._target, self._generation
            try:
                if need_active:
                    payload = query_one(self.session, self.keys.layouts_active(), self.timeout_s)
                    try:
                        found = decode(ActiveLayout, payload).layout_id
                    except WireError as exc:
                        raise FetchError(exc.code, exc.message) from None
                    with self._cond:
                        self._need_active = False
                    self.results.put(ActiveFound(found))
                else:
                    assert target is not None
                    self.results.put(fetch_model(self.session, self.keys, target, self.timeout_s))
                    with self._cond:
                        if self._generation == generation:
                            self._done_generation = generation
                attempt, last_code = 0, ""
            except FetchError as exc:
                self.failures += 1
                if exc.code != last_code:
                    log.info("waiting for the policy cache: %s: %s", exc.code, exc.message)
                    last_code = exc.code
                delay = BACKOFF_S[min(attempt, len(BACKOFF_S) - 1)]
                attempt += 1
                with self._cond:
                    if self._generation == generation and not stop.is_set():
                        self._cond.wait(delay)
            except Exception:  # never let the fetch thread die
                self.failures += 1
                log.exception("fetch failed")
                stop.wait(BACKOFF_S[-1])
