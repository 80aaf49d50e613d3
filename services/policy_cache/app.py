"""The policy cache: layouts in, tables out.

* ``put layouts/{id}`` (a layout document) registers or replaces a layout and queues its build
  (the key's id wins over the document's ``name``); every registration publishes the layout's
  current ``policy/{id}/status``. ``put layouts/active`` (``ActiveLayout`` without
  ``instance``) activates a registered one; every accepted activation is announced on
  ``layouts/active`` with this instance's id in ``instance``.
* Every refused request (a bad key, a delete, an invalid document, an undecodable or unknown
  activation) is answered by a ``Rejection`` on ``rejected`` naming the request's key; a
  refused document of a layout with no registered document also sets its status ``failed``.
* Builds run on a separate thread (``build_policy_fast`` through ``PolicyCache``: stored on
  disk, served from disk after a restart) and publish ``policy/{id}/status``.
* ``get policy/{id}`` answers the policy file's bytes, or an error reply (``ErrorReply``:
  ``building``, ``failed``, ``unknown_layout``, ``bad_key``); ``get layouts/{id}`` the
  document, ``get layouts/active`` the announcement, ``get policy/{id}/status`` the last
  status.

All zenoh input arrives through FIFO channels drained by the serving thread; nothing blocks in
a zenoh callback, and one bad message is logged, counted and answered, never fatal.
"""

from __future__ import annotations

import logging
import os
import queue
import sys
import threading
import time
from collections import Counter
from collections.abc import Sequence
from contextlib import ExitStack

import zenoh

from services.drain import Source, drain
from services.policy_cache.registry import Ready, Registered, Registry, parse_registration
from services.policy_cache.seeds import Seed, Seeds
from services.policy_cache.settings import Settings, load_settings
from services.process import configure_logging, parent_gone, stop_on_signals
from services.session import open_session
from shared.core.layout import Layout
from shared.core.mdp import Progress
from shared.core.params import ModelParams
from shared.core.policy import PolicyTables
from shared.keys import ACTIVE
from shared.layout_file import LayoutFileError, parse_layout_json, read_layout_text
from shared.policy_store import Orientations, PolicyCache, PolicyStoreError, load_orientations
from shared.wire import (
    ActiveLayout,
    ErrorReply,
    PolicyStatus,
    Rejection,
    ServiceStats,
    WireError,
    decode,
    encode,
)

log = logging.getLogger("aislesight.policy_cache")
SERVICE = "policy-cache"
JSON = "application/json"
IDLE_WAIT_S = 0.005
PARENT_CHECK_S = 0.5
REJECTION_CODES = (
    "bad_key",
    "not_a_put",
    "invalid_layout",
    "malformed_json",
    "invalid_payload",
    "invalid_value",
    "unknown_layout",
    "not_a_request",
    "storage_failed",
)
"""Codes of the requests the policy cache refuses (``Rejection.code`` on ``rejected``)."""
ERROR_CODES = ("building", "failed", "unknown_layout", "bad_key")
"""Codes of its error replies (``ErrorReply.code``)."""
COUNTERS = (
    "layouts_registered",
    "layouts_unchanged",
    "activations",
    "builds_done",
    "builds_incremental",
    "loaded_from_disk",
    "builds_failed",
    "queries",
    "policies_served",
    "internal_errors",
    *(f"rejected_{code}" for code in REJECTION_CODES),
    *(f"error_replies_{code}" for code in ERROR_CODES),
)
"""Every counter, published from the start (0 until it happens)."""


class PolicyCacheService:
    """The serving loop and the build thread of one policy cache instance."""

    def __init__(self, session: zenoh.Session, settings: Settings) -> None:
        self.session = session
        self.settings = settings
        self.keys = settings.keys
        self.registry = Registry(settings.cache_dir)
        self.cache = PolicyCache(settings.cache_dir)
        # written by the serving thread and the build thread: through count() only
        self.counters: Counter[str] = Counter(dict.fromkeys(COUNTERS, 0))
        self._counters_lock = threading.Lock()
        # ids with no registered document whose last put was refused: id -> why
        self.refused: dict[str, str] = {}
        self._status: dict[str, PolicyStatus] = {}
        self._status_lock = threading.Lock()
        self._all_status = zenoh.KeyExpr(settings.keys.all_policy_status())
        self._builds: queue.Queue[str] = queue.Queue()
        self.seeds = Seeds()  # the build thread's only

    # --- status -------------------------------------------------------------------------
    def publish_status(self, status: PolicyStatus) -> None:
        """Remember and publish a layout's build status."""
        with self._status_lock:
            self._status[status.layout_id] = status
        self.session.put(self.keys.policy_status(status.layout_id), encode(status), encoding=JSON)

    def count(self, name: str) -> None:
        """Add one to a counter (from either thread)."""
        with self._counters_lock:
            self.counters[name] += 1

    def publish_stats(self) -> None:
        """Publish the counters."""
        with self._counters_lock:
            counters = dict(self.counters)
        stats = ServiceStats(service=SERVICE, instance=self.settings.instance, counters=counters)
        self.session.put(
            self.keys.service_stats(SERVICE, self.settings.instance), encode(stats), encoding=JSON
        )

    # --- registration -------------------------------------------------------------------
    def register(self, reg: Registered) -> None:
        """Register a layout, queue its build when needed, and publish its status: building,
        or the current one when the tables of this document are already there."""
        self.refused.pop(reg.layout_id, None)
        if self.registry.register(reg):
            self.publish_status(
                PolicyStatus(layout_id=reg.layout_id, state="building", phase="queued", key=reg.key)
            )
            self._builds.put(reg.layout_id)
        else:
            self.count("layouts_unchanged")
            ready = self.registry.ready(reg.layout_id)
            assert ready is not None  # register() is False only when they are
            self.publish_status(ready_status(reg.layout_id, ready))
        self.count("layouts_registered")
        log.info("registered layout %s (key %s)", reg.layout_id, reg.key)

    def activate(self, layout_id: str) -> None:
        """Make a registered layout active and announce it on ``layouts/active`` (also when it
        already was: the announcement answers the request)."""
        if self.registry.active != layout_id:
            self.registry.set_active(layout_id)
            log.info("active layout is now %s", layout_id)
        self.count("activations")
        self.session.put(self.keys.layouts_active(), encode(self.announcement()), encoding=JSON)

    def announcement(self) -> ActiveLayout:
        """The active layout as this instance announces it."""
        assert self.registry.active is not None
        return ActiveLayout(layout_id=self.registry.active, instance=self.settings.instance)

    def on_layout_sample(self, sample: zenoh.Sample) -> None:
        """A sample under ``layouts/``: a registration, an activation, or a refused request."""
        key = str(sample.key_expr)
        layout_id = self.keys.layout_of(key)
        if layout_id is None:
            self._reject(key, "bad_key", "not layouts/{layout_id} with a valid layout id")
            return
        if sample.kind != zenoh.SampleKind.PUT:
            self._reject(key, "not_a_put", "a delete is not a request (layouts stay registered)")
            return
        payload = sample.payload.to_bytes()
        if layout_id == ACTIVE:
            self._on_activation(key, payload)
            return
        try:
            reg = parse_registration(layout_id, payload.decode("utf-8"))
        except (LayoutFileError, ValueError) as exc:
            self._reject(key, "invalid_layout", str(exc))
            if self.registry.get(layout_id) is None:  # else the registered document stays
                self.refused[layout_id] = str(exc)
                self.publish_status(
                    PolicyStatus(layout_id=layout_id, state="failed", message=str(exc))
                )
            return
        try:
            self.register(reg)
        except OSError as exc:  # a full or read-only cache directory: nothing was changed
            self._refuse_storage(key, layout_id, "save the layout", exc, reg.key)

    def _refuse_storage(
        self, key: str, layout_id: str, what: str, exc: OSError, policy_key: str | None = None
    ) -> None:
        """Answer a request the cache directory could not take (``storage_failed``), and say
        so in the layout's status unless an earlier document of it stays registered."""
        message = f"cannot {what} in {self.settings.cache_dir}: {exc.strerror or exc}"
        self._reject(key, "storage_failed", message)
        if self.registry.get(layout_id) is None:
            self.publish_status(
                PolicyStatus(layout_id=layout_id, state="failed", key=policy_key, message=message)
            )

    def _on_activation(self, key: str, payload: bytes) -> None:
        try:
            wanted = decode(ActiveLayout, payload)
        except WireError as exc:
            self._reject(key, exc.code, exc.message)
            return
        if wanted.instance is not None:
            if wanted.instance != self.settings.instance:
                self._reject(
                    key,
                    "not_a_request",
                    f"an announcement of instance {wanted.instance!r}, not a request "
                    "(requests have no instance)",
                )
            return
        if self.registry.get(wanted.layout_id) is None:
            self._reject(key, "unknown_layout", f"layout {wanted.layout_id!r} is not registered")
            return
        try:
            self.activate(wanted.layout_id)
        except OSError as exc:  # the active layout is unchanged
            self._refuse_storage(key, wanted.layout_id, "save the active layout", exc)

    def _reject(self, key: str, code: str, message: str) -> None:
        """Count, log and answer a refused request with a ``Rejection`` on ``rejected``."""
        self.count(f"rejected_{code}")
        log.warning("rejected %s: %s: %s", key, code, message)
        body = Rejection(worker_id=None, t_s=None, code=code, message=message, key=key)
        self.session.put(self.keys.rejected(), encode(body), encoding=JSON)

    # --- queries ------------------------------------------------------------------------
    def on_query(self, query: zenoh.Query) -> None:
        """Answer a get on ``layouts/*``, ``policy/*`` or ``policy/*/status``."""
        with query:
            key = str(query.key_expr)
            self.count("queries")
            layout_id = self.keys.layout_of(key)
            if layout_id is not None:
                self._answer_layout(query, key, layout_id)
                return
            status_of = self.keys.policy_status_of(key)
            if status_of is not None:
                with self._status_lock:
                    status = self._status.get(status_of)
                if status is None:
                    self._error(query, "unknown_layout", f"no status for layout {status_of!r}")
                else:
                    query.reply(key, encode(status), encoding=JSON)
                return
            policy_of = self.keys.policy_of(key)
            if policy_of is None and query.key_expr.intersects(self._all_status):
                self._answer_statuses(query)
                return
            if policy_of is None:
                self._error(query, "bad_key", f"query a concrete key, not {key!r}")
                return
            self._answer_policy(query, key, policy_of)

    def _answer_statuses(self, query: zenoh.Query) -> None:
        """A wildcard selector over ``policy/*/status``: one reply per layout it names (none
        when it names none), each on the layout's concrete status key."""
        with self._status_lock:
            statuses = list(self._status.values())
        for status in statuses:
            key = self.keys.policy_status(status.layout_id)
            if query.key_expr.intersects(zenoh.KeyExpr(key)):
                query.reply(key, encode(status), encoding=JSON)

    def _answer_layout(self, query: zenoh.Query, key: str, layout_id: str) -> None:
        if layout_id == ACTIVE:
            if self.registry.active is None:
                self._error(query, "unknown_layout", "no layout is active")
            else:
                query.reply(key, encode(self.announcement()), encoding=JSON)
            return
        reg = self.registry.get(layout_id)
        if reg is not None:
            query.reply(key, reg.text.encode(), encoding=JSON)
        elif layout_id in self.refused:
            self._error(query, "failed", self._refused_message(layout_id))
        else:
            self._error(query, "unknown_layout", f"layout {layout_id!r} is not registered")

    def _refused_message(self, layout_id: str) -> str:
        return f"layout {layout_id!r} has no valid document: {self.refused[layout_id]}"

    def _answer_policy(self, query: zenoh.Query, key: str, layout_id: str) -> None:
        ready = self.registry.ready(layout_id)
        if ready is not None:
            query.reply(key, ready.data, encoding="application/octet-stream")
            self.count("policies_served")
            return
        if self.registry.get(layout_id) is None:
            if layout_id in self.refused:
                self._error(query, "failed", self._refused_message(layout_id))
            else:
                self._error(query, "unknown_layout", f"layout {layout_id!r} is not registered")
            return
        failed = self.registry.failure(layout_id)
        if failed is not None:
            self._error(query, "failed", f"building layout {layout_id!r} failed: {failed[1]}")
        else:
            self._error(query, "building", f"tables of layout {layout_id!r} are being built")

    def _error(self, query: zenoh.Query, code: str, message: str) -> None:
        self.count(f"error_replies_{code}")
        query.reply_err(encode(ErrorReply(code=code, message=message)), encoding=JSON)

    # --- building -----------------------------------------------------------------------
    def build_loop(self, stop: threading.Event) -> None:
        """The build thread: one queued layout at a time, never on the serving thread."""
        while not stop.is_set():
            try:
                layout_id = self._builds.get(timeout=0.1)
            except queue.Empty:
                continue
            reg = self.registry.get(layout_id)
            if reg is None or self.registry.ready(layout_id) is not None:
                continue
            try:
                self._build(reg)
            except Exception as exc:  # a failed build must not stop the thread
                log.exception("building layout %s failed", layout_id)
                self.count("builds_failed")
                self.registry.set_failed(layout_id, reg.key, str(exc))
                self.publish_status(
                    PolicyStatus(layout_id=layout_id, state="failed", key=reg.key, message=str(exc))
                )

    def _build(self, reg: Registered) -> None:
        from shared.fast.build import build_policy_fast  # numba: imported where it is used
        from shared.fast.incremental import rebuild
        from shared.fast.shards import build_policy_sharded

        progress = self._progress(reg)
        start = time.perf_counter()
        # tables on disk are served as they are: verified, their gains never recomputed here
        found = self.cache.find(reg.loaded.layout, reg.loaded.model)
        seed, old = (None, None) if found is not None else self._seed_for(reg)
        if found is not None:
            key, path, cached, reason, message = found.key, found.path, True, None, ""
        elif seed is None or old is None:
            processes = self.settings.build_processes

            def cold(lay: Layout, params: ModelParams) -> PolicyTables:
                if processes > 1:
                    return build_policy_sharded(lay, params, processes)
                return build_policy_fast(lay, params, progress=progress)

            result = self.cache.store(reg.loaded.layout, reg.loaded.model, cold)
            key, path, cached, reason, message = (
                result.key, result.path, result.cached, result.rebuilt_reason, ""
            )  # fmt: skip
        else:
            result = self.cache.store(
                reg.loaded.layout,
                reg.loaded.model,
                lambda lay, params: rebuild(seed.layout, old, lay, params, progress),
            )
            key, path, cached, reason = (
                result.key,
                result.path,
                result.cached,
                result.rebuilt_reason,
            )
            message = incremental_message(seed, reg)
        seconds = time.perf_counter() - start
        if reason:
            log.warning("rebuilt %s: %s", reg.layout_id, reason)
        data = path.read_bytes()
        ready = Ready(key, data, cached, seconds, "" if cached else message)
        self.registry.set_ready(reg.layout_id, ready)
        self.seeds.add(Seed(reg.layout_id, reg.loaded.layout, key), reg.loaded.model)
        self.count("builds_done" if not cached else "loaded_from_disk")
        if ready.message:
            self.count("builds_incremental")
        log.info(
            "tables of %s ready (%s, %d bytes, %.3f s)",
            reg.layout_id,
            "loaded from disk" if cached else ready.message or "built",
            len(data),
            seconds,
        )
        self.publish_status(ready_status(reg.layout_id, ready))

    def _seed_for(self, reg: Registered) -> tuple[Seed | None, Orientations | None]:
        """The closest cached tables to rebuild ``reg`` from, their orientations loaded (not
        their gains); ``(None, None)`` when
        its own tables are on disk, when none is close enough, or when the seed's file is
        gone or does not verify (then forgotten: the build is cold)."""
        if not self.settings.incremental or self.cache.path_for(reg.key).exists():
            return None, None
        seed = self.seeds.closest(reg.loaded.layout, reg.loaded.model, reg.key)
        if seed is None:
            return None, None
        try:
            old = load_orientations(self.cache.path_for(seed.key), expect_key=seed.key)
        except PolicyStoreError as exc:
            log.warning("not rebuilding %s from %s: %s", reg.layout_id, seed.layout_id, exc)
            self.seeds.forget(seed.key)
            return None, None
        if old.region_box is None or old.goal_ids != seed.layout.goal_ids:
            return None, None
        return seed, old

    def _progress(self, reg: Registered) -> Progress:
        """A progress callback that publishes ``reg``'s building status, at least every 5 %."""
        last: list[tuple[str, float]] = [("", -1.0)]

        def progress(phase: str, fraction: float) -> None:
            prev_phase, prev = last[0]
            if phase != prev_phase or fraction >= min(1.0, prev + 0.05):
                last[0] = (phase, fraction)
                self.publish_status(
                    PolicyStatus(
                        layout_id=reg.layout_id,
                        state="building",
                        phase=phase,
                        progress=min(1.0, max(0.0, fraction)),
                        key=reg.key,
                    )
                )

        return progress

    # --- start-up and loop --------------------------------------------------------------
    def preload(self) -> None:
        """Re-register saved layouts, then register (and activate the last of) the flags'."""
        for path in self.cache.remove_stale_temporaries():
            log.info("removed %s, left by a write that never finished", path)
        for layout_id in self.registry.load_from_disk():
            reg = self.registry.get(layout_id)
            assert reg is not None
            self.publish_status(
                PolicyStatus(layout_id=layout_id, state="building", phase="queued", key=reg.key)
            )
            self._builds.put(layout_id)
        saved_active = self.registry.active
        self.registry.active = None
        last = None
        for path in self.settings.layout_files:
            text = path.read_text(encoding="utf-8")
            reg = parse_registration(parse_layout_name(text, str(path)), text)
            self.register(reg)
            last = reg.layout_id
        wanted = last or saved_active
        if wanted is not None:
            self.activate(wanted)

    def run(self, stop: threading.Event) -> None:
        """Serve until ``stop`` is set. The zenoh declarations are closed by one
        ``ExitStack``: the build thread stops, the last counters are published, then the
        service token and the subscribers go."""
        keys, s = self.keys, self.session
        fifo = zenoh.handlers.FifoChannel
        with ExitStack() as stack:
            declare = stack.enter_context
            # every key under layouts/ (a bad one is answered), never this session's own puts
            layouts_sub = declare(
                s.declare_subscriber(
                    keys.layout_requests(), fifo(256), allowed_origin=zenoh.Locality.REMOTE
                )
            )
            q_layouts = declare(s.declare_queryable(keys.all_layouts(), fifo(256)))
            q_policy = declare(s.declare_queryable(keys.all_policies(), fifo(256)))
            q_status = declare(s.declare_queryable(keys.all_policy_status(), fifo(256)))
            builder = threading.Thread(
                target=self.build_loop, args=(stop,), name="build", daemon=True
            )
            builder.start()
            self.preload()
            declare(s.liveliness().declare_token(keys.service(SERVICE, self.settings.instance)))
            stack.callback(self.publish_stats)
            stack.callback(builder.join, timeout=30)
            stack.callback(stop.set)
            sources: list[Source] = [
                (layouts_sub, self.on_layout_sample),
                (q_layouts, self.on_query),
                (q_policy, self.on_query),
                (q_status, self.on_query),
            ]
            self.serve(stop, sources)
        log.info("stopped; counters %s", dict(self.counters))

    def serve(self, stop: threading.Event, sources: list[Source]) -> None:
        """The serving loop: one item of each source per pass, stats, parent check."""
        next_stats = next_check = time.monotonic()
        while not stop.is_set():
            busy = drain(sources, 1, lambda: self.count("internal_errors"))
            now = time.monotonic()
            if now >= next_stats:
                next_stats = now + self.settings.stats_period_s
                self.publish_stats()
            if now >= next_check:
                next_check = now + PARENT_CHECK_S
                if parent_gone(self.settings.parent_pid):
                    log.info("parent process is gone; stopping")
                    stop.set()
            if not busy:
                stop.wait(IDLE_WAIT_S)


def ready_status(layout_id: str, ready: Ready) -> PolicyStatus:
    """The status of a layout whose tables are ``ready``."""
    return PolicyStatus(
        layout_id=layout_id,
        state="ready",
        phase="done",
        progress=1.0,
        key=ready.key,
        cached=ready.cached,
        nbytes=len(ready.data),
        build_s=ready.build_s,
        message=ready.message,
    )


def incremental_message(seed: Seed, reg: Registered) -> str:
    """What a ready status says about an incremental rebuild (``PolicyStatus.message``)."""
    from shared.fast.incremental import changed_tiles  # numba: imported where it is used

    n = changed_tiles(seed.layout, reg.loaded.layout)
    return f"rebuilt incrementally from the tables of layout {seed.layout_id!r} ({n} tiles changed)"


def parse_layout_name(text: str, source: str) -> str:
    """The ``name`` of a layout document, used as its id when registered from a file."""
    return parse_layout_json(text, source).layout.name


def main(argv: Sequence[str] | None = None) -> int:
    """Composition root: settings, logging, session, service, loop, close."""
    settings = load_settings(argv, os.environ)
    configure_logging()
    for path in settings.layout_files:
        try:
            text = read_layout_text(path)
            parse_registration(parse_layout_name(text, str(path)), text)
        except (OSError, ValueError) as exc:
            print(f"policy_cache: {exc}", file=sys.stderr)
            return 2
    stop = stop_on_signals()
    session = open_session(settings.connect, stop, config_file=settings.zenoh_config)
    if session is None:
        return 0
    try:
        PolicyCacheService(session, settings).run(stop)
    finally:
        session.close()  # type: ignore[no-untyped-call]
    return 0
