"""The tracker: ``workers/*/pose`` in, ``workers/{id}/intent`` and ``workers/{id}/rejected`` out.

It follows the policy cache's active layout (``layouts/active``) unless pinned to one, fetches
that layout's document and tables off the serving thread, and holds poses (bounded; the
oldest are dropped, counted and rejected as ``backlog_full``) while no tables are available.
Each pose goes through the core (``shared.core.motion.ingest_pose`` and
``shared.core.intent.apply_step``, exactly what ``advance`` and ``aislesight replay`` do); each
HMM step is published as one ``IntentEstimate`` with a per-worker ``seq``. A bad pose is
rejected on ``workers/{id}/rejected`` with its reason and the worker's state is left as it was;
everybody else is served on.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections import Counter, deque
from collections.abc import Sequence
from typing import Any

import zenoh

from services.process import configure_logging, parent_gone, stop_on_signals
from services.session import open_session
from services.tracker.fetcher import ActiveFound, Fetched, Fetcher
from services.tracker.settings import Settings, load_settings
from shared.core.intent import IntentModel, Track, apply_step, new_track
from shared.core.motion import ingest_pose
from shared.wire import (
    ActiveLayout,
    PolicyStatus,
    PoseSample,
    Rejection,
    ServiceStats,
    WireError,
    decode,
    encode,
    intent_estimate,
)

log = logging.getLogger("aislesight.tracker")
SERVICE = "tracker"
JSON = "application/json"
IDLE_WAIT_S = 0.005
PARENT_CHECK_S = 0.5


class TrackerService:
    """Per-worker tracks on the active layout's model, and the serving loop."""

    def __init__(self, session: zenoh.Session, settings: Settings) -> None:
        self.session = session
        self.settings = settings
        self.keys = settings.keys
        self.fetcher = Fetcher(session, settings.keys, settings.fetch_timeout_s)
        self.counters: Counter[str] = Counter()
        self.active: str | None = None
        self.model: IntentModel | None = None
        self.model_key: str | None = None
        self.tracks: dict[str, Track] = {}
        self.seq: dict[str, int] = {}
        self.held: deque[tuple[str, str, PoseSample]] = deque()

    # --- inputs -------------------------------------------------------------------------
    def on_pose(self, sample: zenoh.Sample) -> None:
        """One sample on ``workers/*/pose``: decode, then track (or hold) or reject."""
        key = str(sample.key_expr)
        self.counters["poses_received"] += 1
        worker = self.keys.worker_of(key, "pose")
        if worker is None:
            self.counters["rejected_bad_key"] += 1
            log.warning("ignored a sample on %s: not workers/{worker_id}/pose", key)
            return
        if sample.kind != zenoh.SampleKind.PUT:
            self.reject(worker, None, "not_a_put", "a delete is not a pose", key)
            return
        try:
            pose = decode(PoseSample, sample.payload.to_bytes())
        except WireError as exc:
            self.reject(worker, None, exc.code, exc.message, key)
            return
        if self.model is None:
            self.hold(worker, key, pose)
        else:
            self.track(worker, key, pose)

    def hold(self, worker: str, key: str, pose: PoseSample) -> None:
        """Keep a pose until tables are available; drop (and reject) the oldest beyond the cap."""
        self.held.append((worker, key, pose))
        self.counters["poses_held"] += 1
        while len(self.held) > self.settings.max_held:
            w, k, p = self.held.popleft()
            self.counters["dropped_backlog"] += 1
            self.reject(
                w,
                p.t_s,
                "backlog_full",
                f"no tables yet and {self.settings.max_held} poses already held; dropped",
                k,
            )

    def track(self, worker: str, key: str, pose: PoseSample) -> None:
        """Run one pose through the core and publish every step it reveals."""
        model = self.model
        assert model is not None and self.active is not None
        if pose.layout_id is not None and pose.layout_id != self.active:
            self.reject(
                worker,
                pose.t_s,
                "wrong_layout",
                f"pose is for layout {pose.layout_id!r}, the active layout is {self.active!r}",
                key,
            )
            return
        track = self.tracks.get(worker) or new_track(model)
        motion, steps, rejection = ingest_pose(
            model.layout, model.tracking, track.motion, pose.to_pose()
        )
        if rejection is not None:
            self.reject(worker, pose.t_s, rejection.code, rejection.message, key)
            return
        self.counters["poses_accepted"] += 1
        belief = track.belief
        out_key = self.keys.worker_intent(worker)
        for step in steps:
            belief, est = apply_step(model, belief, step)
            seq = self.seq.get(worker, 0) + 1
            self.seq[worker] = seq
            message = intent_estimate(
                model,
                est,
                Track(motion=motion, belief=belief),
                worker_id=worker,
                layout_id=self.active,
                seq=seq,
            )
            self.session.put(out_key, encode(message), encoding=JSON)
            self.counters["intents_published"] += 1
        self.tracks[worker] = Track(motion=motion, belief=belief)

    def reject(self, worker: str, t_s: float | None, code: str, message: str, key: str) -> None:
        """Count, log and publish a rejection; the worker's state is untouched."""
        self.counters[f"rejected_{code}"] += 1
        log.warning("rejected %s: %s: %s", key, code, message)
        body = Rejection(worker_id=worker, t_s=t_s, code=code, message=message, key=key)
        self.session.put(self.keys.worker_rejected(worker), encode(body), encoding=JSON)

    def on_active(self, sample: zenoh.Sample) -> None:
        """A put on ``layouts/active``."""
        try:
            found = decode(ActiveLayout, sample.payload.to_bytes()).layout_id
        except WireError as exc:
            self.counters[f"rejected_active_{exc.code}"] += 1
            log.warning("ignored %s: %s", sample.key_expr, exc.message)
            return
        self.fetcher.want_active(False)
        self.follow(found)

    def on_status(self, sample: zenoh.Sample) -> None:
        """A put on ``policy/*/status``: refetch when the active layout's tables changed."""
        try:
            status = decode(PolicyStatus, sample.payload.to_bytes())
        except WireError as exc:
            self.counters["rejected_status"] += 1
            log.warning("ignored %s: %s", sample.key_expr, exc.message)
            return
        fresh = status.state == "ready" and status.key != self.model_key
        if status.layout_id == self.active and fresh:
            self.fetcher.want(status.layout_id)

    def follow(self, layout_id: str) -> None:
        """Switch to ``layout_id`` (no-op if it is already the active one)."""
        if self.settings.layout_id is not None or layout_id == self.active:
            return
        log.info("active layout: %s", layout_id)
        self.active, self.model, self.model_key = layout_id, None, None
        self.tracks.clear()
        self.fetcher.want(layout_id)

    def on_fetched(self, item: ActiveFound | Fetched) -> None:
        """A result of the fetch thread."""
        if isinstance(item, ActiveFound):
            self.follow(item.layout_id)
            return
        if item.layout_id != self.active or item.key == self.model_key:
            return
        self.model, self.model_key = item.model, item.key
        self.tracks.clear()
        self.counters["models_loaded"] += 1
        log.info(
            "tracking on %s (tables %s); %d poses held", item.layout_id, item.key, len(self.held)
        )
        while self.held and self.model is not None:
            worker, key, pose = self.held.popleft()
            self.safely(self.track, worker, key, pose)

    # --- loop ---------------------------------------------------------------------------
    def safely(self, fn: Any, *args: Any) -> None:
        """Run one handler; an unexpected error is counted and logged, never fatal."""
        try:
            fn(*args)
        except Exception:
            self.counters["internal_errors"] += 1
            log.exception("failed to handle a message")

    def publish_stats(self) -> None:
        """Publish the counters (drops and rejections included)."""
        counters = dict(self.counters)
        counters["held_now"] = len(self.held)
        counters["workers"] = len(self.tracks)
        counters["fetch_failures"] = self.fetcher.failures
        stats = ServiceStats(service=SERVICE, instance=self.settings.instance, counters=counters)
        self.session.put(
            self.keys.service_stats(SERVICE, self.settings.instance), encode(stats), encoding=JSON
        )

    def run(self, stop: threading.Event) -> None:
        """Serve until ``stop`` is set."""
        keys, s = self.keys, self.session
        poses = s.declare_subscriber(
            keys.all_poses(), zenoh.handlers.FifoChannel(self.settings.pose_queue)
        )
        active = s.declare_subscriber(keys.layouts_active(), zenoh.handlers.FifoChannel(64))
        status = s.declare_subscriber(keys.all_policy_status(), zenoh.handlers.FifoChannel(256))
        fetch_thread = threading.Thread(target=self.fetcher.run, args=(stop,), name="fetch")
        fetch_thread.start()
        if self.settings.layout_id is not None:
            self.active = self.settings.layout_id
            self.fetcher.want(self.settings.layout_id)
        else:
            self.fetcher.want_active()
        token = s.liveliness().declare_token(keys.service(SERVICE, self.settings.instance))
        sources: list[tuple[Any, Any]] = [
            (active, self.on_active),
            (status, self.on_status),
            (poses, self.on_pose),
        ]
        next_stats = next_check = time.monotonic()
        try:
            while not stop.is_set():
                busy = False
                for source, handle in sources:
                    item = source.try_recv()
                    if item is not None:
                        busy = True
                        self.safely(handle, item)
                while not self.fetcher.results.empty():
                    busy = True
                    self.safely(self.on_fetched, self.fetcher.results.get_nowait())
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
        finally:
            stop.set()
            fetch_thread.join(timeout=30)
            self.publish_stats()
            token.undeclare()  # type: ignore[no-untyped-call]
            for entity in (poses, active, status):
                entity.undeclare()  # type: ignore[no-untyped-call]
            log.info("stopped; counters %s", dict(self.counters))


def main(argv: Sequence[str] | None = None) -> int:
    """Composition root: settings, logging, session, service, loop, close."""
    settings = load_settings(argv, os.environ)
    configure_logging()
    stop = stop_on_signals()
    session = open_session(settings.connect, stop)
    if session is None:
        return 0
    try:
        TrackerService(session, settings).run(stop)
    finally:
        session.close()  # type: ignore[no-untyped-call]
    return 0
