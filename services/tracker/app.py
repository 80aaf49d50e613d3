"""The tracker: ``workers/*/pose`` in, ``workers/{id}/intent`` and ``workers/{id}/rejected`` out.

It follows the policy cache's active layout (``layouts/active``) unless pinned to one, fetches
that layout's document and tables off the serving thread, and holds poses (bounded; the
oldest are dropped, counted and rejected as ``backlog_full``) while no tables are available.
Each pose goes through the core (``shared.core.intent.advance``, exactly what ``aislesight
replay`` does; :func:`services.tracker.tracking.track_pose`); each HMM step is published as
one ``IntentEstimate`` with a per-worker ``seq``. A bad pose is rejected on
``workers/{id}/rejected`` with its reason and the worker's state is left as it was; everybody
else is served on.

Several trackers share the workers: each holds a liveliness token ``trackers/{pool}/{id}``
(besides ``services/tracker/{id}``) and tracks the workers that rendezvous hashing over the
live tokens of its pool gives it (trackers pinned to a layout form a pool of their own)
(:mod:`services.tracker.membership`). The others' workers are only buffered
(:mod:`services.tracker.handover`) so that a worker moving here (a tracker died, joined or
left) resumes from its last published estimate. A tracked worker has a liveliness token
``workers/{id}/tracked/{instance}``; a worker with no pose for ``worker_ttl_s``, or whose
``workers/{id}/alive`` token disappears, is expired and reported on ``workers/{id}/expired``.
When the active layout or its tables change, every track is carried over
(:mod:`shared.core.carry`): beliefs are kept.

A tracker pinned to a layout (``--layout-id``) publishes all of this under
``pinned/{layout_id}/`` (:class:`shared.keys.KeySpace`, ``layout_id`` argument), so that
``workers/*/intent`` carries the active layout's stream only; it also holds the token
``pinned/{layout_id}/trackers/{instance}``, by which the trackers of the active layout know to
leave that layout's poses to it. Rejections of poses on keys with no valid worker id go to
``rejected`` (of the namespace). Every counter is published from the start (0 until it
happens), with the ``pose_to_estimate`` latency histogram (:mod:`services.tracker.stats`).

This module is the wiring only: sessions, declarations, the serving and fetch threads (and
the one an idle serving loop waits on for the next pose: :class:`services.tracker.channels.Feed`),
and publishing what the handlers of :class:`services.tracker.service.Tracker` return.
"""

from __future__ import annotations

import gc
import logging
import os
import queue
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from contextlib import ExitStack
from typing import Any

import zenoh

from services.drain import Source, drain
from services.process import configure_logging, parent_gone, stop_on_signals
from services.session import open_session
from services.tracker.channels import Channel, Feed
from services.tracker.fetcher import Fetcher
from services.tracker.outgoing import Outgoing
from services.tracker.ownership import stalled, stopped_within
from services.tracker.service import Tracker
from services.tracker.settings import Settings, load_settings
from services.tracker.stats import CHANNELS
from shared.wire import ServiceStats, encode

log = logging.getLogger("aislesight.tracker")
SERVICE = "tracker"
JSON = "application/json"
JSON_ENCODING = zenoh.Encoding.APPLICATION_JSON
KEY_EXPR_MEMO = 100_000
"""At most this many outgoing keys' ``KeyExpr`` are kept (then the memo starts again)."""
IDLE_WAIT_MIN_S = 0.0005
IDLE_WAIT_MAX_S = 0.004
"""The loop waits for a pose when idle (one wakes it at once: :class:`Feed`), at most this
long: briefly after work, longer as it stays idle (the control channels, sweeps and stats are
seen at least this often)."""
POSE_BATCH = 256
CONTROL_BATCH = 64
TOKENS_PER_ITERATION = 8
SWEEP_PERIOD_S = 0.5
PREFILL_TIMEOUT_S = 2.0
"""How long the live trackers are given to answer with their workers' estimates."""
CHANNEL_CAPACITY = {
    "intents": 4096,
    "expired": 256,
    "handovers": 4096,
    "active": 64,
    "status": 256,
    "queries": 64,
    "members": 256,
    "pinned": 256,
    "alive": 1024,
}
"""Capacity of each control channel (the poses': ``Settings.pose_queue``)."""
PREFILL_DONE = object()
"""Put on the prefill queue once every reply has come (or the query timed out)."""


class TrackerService:
    """The wiring of one tracker: its zenoh declarations, the fetch thread, the serving loop,
    and publishing what :class:`Tracker`'s handlers return."""

    def __init__(
        self,
        session: zenoh.Session,
        settings: Settings,
        presence: zenoh.Session | None = None,
        clock: Callable[[], float] = time.monotonic,
        cpu_clock: Callable[[], float] = time.process_time,
    ) -> None:
        self.session = session
        # worker liveliness (tracked tokens, ``alive`` tokens) lives on a session of its own:
        # a zenoh session that knows thousands of liveliness tokens receives data ~60x slower
        # (measured with eclipse-zenoh 1.10: 5,000 instead of 320,000 samples/s)
        self.presence = presence or session
        self.settings = settings
        self.keys = settings.keys
        self.ns = settings.layout_id
        self.clock = clock
        self.cpu_clock = cpu_clock  # CPU seconds of the whole process (every thread)
        self.fetcher = Fetcher(session, settings.keys, settings.fetch_timeout_s)
        self.tracker = Tracker(settings, self.fetcher, clock)
        self.channels: dict[str, Channel | Feed] = {}
        # replies to the question to the live trackers, fed by zenoh's reply callback
        self.prefill_replies: queue.SimpleQueue[Any] = queue.SimpleQueue()
        # what this tracker publishes carries its pool as a zenoh attachment, so that trackers
        # of other pools (pinned to other layouts) never take it for their own workers' state
        self.pool_tag = settings.pool.encode()
        self._key_exprs: dict[str, zenoh.KeyExpr] = {}

    def same_pool(self, sample: zenoh.Sample) -> bool:
        """True when ``sample`` was published by a tracker of this pool."""
        tag = sample.attachment
        return tag is not None and tag.to_bytes() == self.pool_tag

    # --- publishing -----------------------------------------------------------------------
    def key_expr(self, key: str) -> zenoh.KeyExpr:
        """The declared-once ``KeyExpr`` of an outgoing key (memoised: a put given a string
        parses and checks it again, about three times the cost of the put itself)."""
        try:
            return self._key_exprs[key]
        except KeyError:
            if len(self._key_exprs) >= KEY_EXPR_MEMO:
                self._key_exprs.clear()
            found = self._key_exprs[key] = zenoh.KeyExpr(key)
            return found

    def publish(self, out: Iterable[Outgoing]) -> None:
        """Put every outgoing message (estimates then observed for ``pose_to_estimate``)."""
        put, tag, observe = self.session.put, self.pool_tag, self.tracker.latency.observe
        key_expr, memo = self.key_expr, self._key_exprs
        for o in out:
            ke = memo.get(o.key) or key_expr(o.key)
            put(ke, o.body, encoding=JSON_ENCODING, attachment=tag if o.tagged else None)
            if o.t0 is not None:
                observe(time.perf_counter() - o.t0)

    def safely(self, fn: Callable[..., Iterable[Outgoing] | None], *args: Any) -> None:
        """Run one handler and publish what it returns; an unexpected error is counted and
        logged, never fatal."""
        try:
            out = fn(*args)
            if out:
                self.publish(out)
        except Exception:
            self.tracker.count_internal_error()
            log.exception("failed to handle a message")

    def publish_stats(self) -> None:
        """Publish the counters (drops and rejections included) and the channels' depths."""
        counters = self.tracker.counters_now()
        counters["fetch_failures"] = self.fetcher.failures
        for name in CHANNELS:
            channel = self.channels.get(name)
            counters[f"channel_depth_{name}"] = 0 if channel is None else channel.depth()
            counters[f"channel_full_{name}"] = 0 if channel is None else channel.full
        stats = ServiceStats(
            service=SERVICE,
            instance=self.settings.instance,
            counters=counters,
            histograms={"pose_to_estimate": self.tracker.latency.wire()},
        )
        self.session.put(
            self.keys.service_stats(SERVICE, self.settings.instance), encode(stats), encoding=JSON
        )

    # --- the handlers, fed from zenoh's samples -------------------------------------------
    def on_pose(self, sample: zenoh.Sample) -> None:
        put = sample.kind == zenoh.SampleKind.PUT
        self.publish(
            self.tracker.on_pose(
                str(sample.key_expr), put, sample.payload.to_bytes(), time.perf_counter()
            )
        )

    def serve_poses(self, poses: Channel | Feed) -> bool:
        """Handle up to ``POSE_BATCH`` waiting poses (:meth:`on_pose`, with the lookups done
        once per pass); True if any came. One bad pose never stops the others."""
        on_pose, publish, put_kind = self.tracker.on_pose, self.publish, zenoh.SampleKind.PUT
        perf_counter, try_recv = time.perf_counter, poses.try_recv
        busy = False
        for _ in range(POSE_BATCH):
            sample = try_recv()
            if sample is None:
                break
            busy = True
            try:
                key, put = str(sample.key_expr), sample.kind == put_kind
                out = on_pose(key, put, sample.payload.to_bytes(), perf_counter())
                if out:
                    publish(out)
            except Exception:
                self.tracker.count_internal_error()
                log.exception("failed to handle a pose")
        return busy

    def on_intent(self, sample: zenoh.Sample) -> None:
        put = sample.kind == zenoh.SampleKind.PUT
        key, payload = str(sample.key_expr), sample.payload.to_bytes()
        self.tracker.on_intent(key, put, payload, self.same_pool(sample))

    def on_handover(self, sample: zenoh.Sample) -> None:
        put = sample.kind == zenoh.SampleKind.PUT
        key, payload = str(sample.key_expr), sample.payload.to_bytes()
        self.tracker.on_handover(key, put, payload, self.same_pool(sample))

    def on_expired(self, sample: zenoh.Sample) -> None:
        self.tracker.on_expired(str(sample.key_expr), self.same_pool(sample))

    def on_member(self, sample: zenoh.Sample) -> None:
        put = sample.kind == zenoh.SampleKind.PUT
        self.publish(self.tracker.on_member(str(sample.key_expr), put))

    def on_pinned(self, sample: zenoh.Sample) -> None:
        self.tracker.on_pinned(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

    def on_alive(self, sample: zenoh.Sample) -> None:
        put = sample.kind == zenoh.SampleKind.PUT
        self.publish(self.tracker.on_alive(str(sample.key_expr), put))

    def on_active(self, sample: zenoh.Sample) -> None:
        self.tracker.on_active(str(sample.key_expr), sample.payload.to_bytes())

    def on_status(self, sample: zenoh.Sample) -> None:
        self.tracker.on_status(str(sample.key_expr), sample.payload.to_bytes())

    def on_query(self, query: zenoh.Query) -> None:
        """``get workers/{id or *}/intent``: the last resumable estimate of each worker tracked
        here that the selector names."""
        wanted = query.key_expr
        for worker, body in self.tracker.workers.latest():
            key = self.keys.worker_intent(worker, self.ns)
            if wanted.intersects(zenoh.KeyExpr(key)):
                query.reply(key, body, encoding=JSON, attachment=self.pool_tag)
        query.drop()  # type: ignore[no-untyped-call]

    # --- asking the live trackers, off the serving thread ---------------------------------
    def ask_live_trackers(self) -> None:
        """Ask the live trackers for their workers' estimates. The query does not block: its
        replies come through zenoh's callback into :attr:`prefill_replies`, which the serving
        loop drains (take-overs wait until the last one)."""
        replies = self.prefill_replies

        def on_reply(reply: zenoh.Reply) -> None:
            ok = reply.ok
            if ok is not None:
                replies.put((str(ok.key_expr), ok.payload.to_bytes(), self.same_pool(ok)))

        self.tracker.prefill_started()
        try:
            self.session.get(
                self.keys.all_intents(self.ns),
                zenoh.handlers.Callback(on_reply, lambda: replies.put(PREFILL_DONE)),
                timeout=PREFILL_TIMEOUT_S,
                allowed_destination=zenoh.Locality.REMOTE,
            )
        except Exception:
            replies.put(PREFILL_DONE)  # take-overs must not wait for replies that never come
            raise

    def drain_prefill(self) -> bool:
        """Hand the replies that came to the tracker; True if any did."""
        busy = False
        while True:
            try:
                item = self.prefill_replies.get_nowait()
            except queue.Empty:
                return busy
            busy = True
            if item is PREFILL_DONE:
                self.safely(self.tracker.on_prefill_done)
            else:
                self.safely(self.tracker.on_prefill_reply, *item)

    def declare_tokens(self) -> None:
        """Declare a few due tracked-worker tokens (a declaration takes tens of microseconds:
        after a restart or a fail-over hundreds are due at once, and poses come first)."""
        liveliness, instance = self.presence.liveliness(), self.settings.instance

        def declare(worker: str) -> Any:
            return liveliness.declare_token(self.keys.worker_tracked(worker, instance, self.ns))

        self.tracker.workers.declare_tokens(TOKENS_PER_ITERATION, declare)

    # --- the loop -------------------------------------------------------------------------
    def declare_channels(self, stack: ExitStack) -> dict[str, Channel | Feed]:
        """Every subscriber and the queryable, each read through a :class:`Channel`; the poses'
        through a :class:`Feed`."""
        keys, s, ns = self.keys, self.session, self.ns
        remote = zenoh.Locality.REMOTE
        fifo = zenoh.handlers.FifoChannel
        cap = dict(CHANNEL_CAPACITY, poses=self.settings.pose_queue)
        live = s.liveliness()
        declared: dict[str, Any] = {
            "poses": s.declare_subscriber(keys.all_poses(), fifo(cap["poses"])),
            "intents": s.declare_subscriber(
                keys.all_intents(ns), fifo(cap["intents"]), allowed_origin=remote
            ),
            "expired": s.declare_subscriber(
                keys.all_expired(ns), fifo(cap["expired"]), allowed_origin=remote
            ),
            "handovers": s.declare_subscriber(
                keys.all_handovers(ns), fifo(cap["handovers"]), allowed_origin=remote
            ),
            "active": s.declare_subscriber(keys.layouts_active(), fifo(cap["active"])),
            "status": s.declare_subscriber(keys.all_policy_status(), fifo(cap["status"])),
            "queries": s.declare_queryable(keys.all_intents(ns), fifo(cap["queries"])),
            "members": live.declare_subscriber(
                keys.all_tracker_members(), fifo(cap["members"]), history=True
            ),
            "pinned": live.declare_subscriber(
                keys.all_pinned_trackers(), fifo(cap["pinned"]), history=True
            ),
            "alive": self.presence.liveliness().declare_subscriber(
                keys.all_alive(), fifo(cap["alive"])
            ),
        }
        channels: dict[str, Channel | Feed] = {}
        for name, handler in declared.items():
            if name == "poses":  # read on a thread of its own, closed once undeclared
                feed = channels[name] = Feed(handler.handler, cap[name])
                stack.callback(feed.close)
                stack.enter_context(handler)
                feed.start()
            else:
                channels[name] = Channel(stack.enter_context(handler), cap[name])
        return channels

    def run(self, stop: threading.Event) -> None:
        """Serve until ``stop`` is set. Every zenoh declaration is closed by one ``ExitStack``,
        last declared first: the pool tokens go, every worker is handed over, the worker tokens
        and the service token go, the fetch thread stops, the last counters are published and
        the subscribers are undeclared."""
        keys, s, ns, instance = self.keys, self.session, self.ns, self.settings.instance
        with ExitStack() as stack:
            declare = stack.enter_context
            self.channels = c = self.declare_channels(stack)
            stack.callback(self.publish_stats)
            fetch_thread = threading.Thread(target=self.fetcher.run, args=(stop,), name="fetch")
            fetch_thread.start()
            stack.callback(fetch_thread.join, timeout=30)
            self.tracker.start()
            self.safely(self.ask_live_trackers)
            declare(s.liveliness().declare_token(keys.service(SERVICE, instance)))
            stack.callback(self.safely, self.tracker.release_all)
            declare(s.liveliness().declare_token(keys.tracker_member(self.settings.pool, instance)))
            if ns is not None:
                declare(s.liveliness().declare_token(keys.pinned_tracker(ns, instance)))
            stack.callback(stop.set)
            self.tracker.settled_at = self.clock() + self.settings.handover_grace_s
            sources: list[Source] = [
                (c["members"], self.on_member),
                (c["pinned"], self.on_pinned),
                (c["active"], self.on_active),
                (c["status"], self.on_status),
                (c["expired"], self.on_expired),
                (c["handovers"], self.on_handover),
                (c["alive"], self.on_alive),
                (c["queries"], self.on_query),
                (c["intents"], self.on_intent),
            ]
            poses = c["poses"]
            assert isinstance(poses, Feed)
            self.serve(stop, poses, sources)
        log.info("stopped; counters %s", dict(self.tracker.counters))

    def serve(self, stop: threading.Event, poses: Feed, sources: list[Source]) -> None:
        """The serving loop: control channels, then poses, then fetch results and the live
        trackers' replies, sweeps, stats and pending tokens, until ``stop`` is set."""
        t = self.tracker
        # what was set up (modules, models, declarations) lives as long as the process: out
        # of the cyclic collector's full passes, each of which otherwise walks all of it
        # (~20 ms, a pose -> estimate latency spike) although poses and estimates are freed
        # by reference counting
        gc.freeze()
        next_stats = next_check = last_pass = self.clock()
        idle_wait = IDLE_WAIT_MIN_S
        while not stop.is_set():
            now = self.clock()
            start, cpu = now, self.cpu_clock()
            if stalled(now - last_pass):  # the time between passes, not our own work
                self.safely(t.on_stall, now - last_pass, now)
            busy = drain(sources, CONTROL_BATCH, t.count_internal_error)
            busy = self.serve_poses(poses) or busy
            while not self.fetcher.results.empty():
                busy = True
                self.safely(t.on_fetched, self.fetcher.results.get_nowait())
                gc.freeze()  # the new tables' objects: see ``serve``
            busy = self.drain_prefill() or busy
            now = self.clock()
            if now >= next_check:
                next_check = now + SWEEP_PERIOD_S
                if t.prefill_due:
                    self.safely(self.ask_live_trackers)
                self.safely(t.sweep, now)
                if parent_gone(self.settings.parent_pid):
                    log.info("parent process is gone; stopping")
                    stop.set()
            due = t.workers.next_due()
            if due is not None and due <= now:
                self.safely(t.take_over_due, now)
            if now >= next_stats:
                next_stats = now + self.settings.stats_period_s
                self.safely(self.publish_stats)
            if t.workers.tokens_due():
                busy = True
                self.safely(self.declare_tokens)
            last_pass = self.clock()
            off_cpu = stopped_within(last_pass - start, self.cpu_clock() - cpu)
            if stalled(off_cpu):  # stopped or starved in the middle of this pass
                self.safely(t.on_stall, off_cpu, last_pass)
            if busy:
                idle_wait = IDLE_WAIT_MIN_S
            elif not poses.wait(idle_wait):
                idle_wait = min(idle_wait * 2, IDLE_WAIT_MAX_S)


def main(argv: Sequence[str] | None = None) -> int:
    """Composition root: settings, logging, session, service, loop, close."""
    settings = load_settings(argv, os.environ)
    configure_logging()
    stop = stop_on_signals()
    # estimates carry this session's timestamps (consumers can tell their age)
    session = open_session(settings.connect, stop, settings.lease_ms, True, settings.zenoh_config)
    if session is None:
        return 0
    try:
        presence = open_session(
            settings.connect, stop, settings.lease_ms, False, settings.zenoh_config
        )
        if presence is None:
            return 0
        try:
            TrackerService(session, settings, presence).run(stop)
        finally:
            presence.close()  # type: ignore[no-untyped-call]
    finally:
        session.close()  # type: ignore[no-untyped-call]
    return 0
