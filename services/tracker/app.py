"""The tracker: ``workers/*/pose`` in, ``workers/{id}/intent`` and ``workers/{id}/rejected`` out.

It follows the policy cache's active layout (``layouts/active``) unless pinned to one, fetches
that layout's document and tables off the serving thread, and holds poses (bounded; the
oldest are dropped, counted and rejected as ``backlog_full``) while no tables are available.
Each pose goes through the core (``shared.core.motion.ingest_pose`` and
``shared.core.intent.apply_step``, exactly what ``advance`` and ``aislesight replay`` do); each
HMM step is published as one ``IntentEstimate`` with a per-worker ``seq``. A bad pose is
rejected on ``workers/{id}/rejected`` with its reason and the worker's state is left as it was;
everybody else is served on.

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
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from typing import Any

import zenoh

from services.drain import Source, drain
from services.process import configure_logging, parent_gone, stop_on_signals
from services.session import open_session
from services.tracker.fetcher import ActiveFound, Fetched, Fetcher
from services.tracker.handover import WorkerBuffer, newest_state, pending_poses, resume_track
from services.tracker.membership import Membership
from services.tracker.ownership import members_changed
from services.tracker.settings import Settings, load_settings
from services.tracker.stats import COUNTERS, POSE_TO_ESTIMATE_BUCKETS_S, Histogram
from shared.core.carry import carry_track
from shared.core.intent import IntentModel, Track, advance, new_track
from shared.wire import (
    ActiveLayout,
    PolicyStatus,
    PoseSample,
    Rejection,
    ServiceStats,
    TrackHandover,
    WireError,
    WorkerExpired,
    decode,
    decode_pose,
    encode,
    intent_estimate,
    track_state,
)

log = logging.getLogger("aislesight.tracker")
Held = tuple[str, str, PoseSample, bytes, float]
"""A pose held while no tables are available: worker, key, pose, payload, receive time."""
SERVICE = "tracker"
JSON = "application/json"
IDLE_WAIT_MIN_S = 0.0002
IDLE_WAIT_MAX_S = 0.001
"""The loop sleeps when idle: briefly after work (low latency), longer as it stays idle."""
POSE_BATCH = 256
CONTROL_BATCH = 64
TOKENS_PER_ITERATION = 8
SWEEP_PERIOD_S = 0.5
STALL_S = 1.0
"""A pass of the loop this much later than the previous one means the process was stopped or
starved: long enough for the router to expire the session (lease 2 s) soon after."""
STALL_GRACE_S = 2.5
"""After a stall, workers are taken over again this much later (the session reconnects within
about 1.5 s and the other trackers let go)."""


class TrackerService:
    """Per-worker tracks on the active layout's model, and the serving loop."""

    def __init__(
        self,
        session: zenoh.Session,
        settings: Settings,
        presence: zenoh.Session | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.session = session
        # monotonic seconds: every expiry, grace period and stall is timed by this clock
        self.clock = clock
        # worker liveliness (tracked tokens, ``alive`` tokens) lives on a session of its own:
        # a zenoh session that knows thousands of liveliness tokens receives data ~60x slower
        # (measured with eclipse-zenoh 1.10: 5,000 instead of 320,000 samples/s)
        self.presence = presence or session
        self.settings = settings
        self.keys = settings.keys
        self.fetcher = Fetcher(session, settings.keys, settings.fetch_timeout_s)
        # the namespace this tracker publishes in: None for the active layout's pool,
        # the layout id for a pinned pool (keys under pinned/{layout_id}/)
        self.ns = settings.layout_id
        self.counters: Counter[str] = Counter(dict.fromkeys(COUNTERS, 0))
        self.latency = Histogram(POSE_TO_ESTIMATE_BUCKETS_S)
        self.active: str | None = None
        self.model: IntentModel | None = None
        self.model_key: str | None = None
        # the goals (and layout) the tracks' beliefs refer to; carried over when they change
        self.track_goals: tuple[str, ...] | None = None
        self.track_layout: str | None = None
        self.membership = Membership(settings.instance)
        self.settled_at = 0.0  # monotonic time before which moved workers are not taken over
        self.tracks: dict[str, Track] = {}
        self.seq: dict[str, int] = {}
        self.last_seen: dict[str, float] = {}
        self.latest: dict[str, bytes] = {}  # last resumable estimate of each tracked worker
        self.tokens: dict[str, Any] = {}  # tracked-worker liveliness tokens
        self.tokens_due: dict[str, None] = {}  # tracked workers whose token is not declared yet
        self.others: dict[str, WorkerBuffer] = {}
        self.acquiring: dict[str, float] = {}
        self.resumed: set[str] = set()  # resumed since the last tables arrived
        self.pinned: dict[str, set[str]] = {}  # live pinned tracker instances of every layout
        self.prefill_due = False  # ask the live trackers again before the next take-over
        self.held: deque[Held] = deque()
        self._pose_workers: dict[str, str | None] = {}
        # what this tracker publishes carries its pool as a zenoh attachment, so that trackers
        # of other pools (pinned to other layouts) never take it for their own workers' state
        self.pool_tag = settings.pool.encode()

    def same_pool(self, sample: zenoh.Sample) -> bool:
        """True when ``sample`` was published by a tracker of this pool."""
        tag = sample.attachment
        return tag is not None and tag.to_bytes() == self.pool_tag

    # --- inputs -------------------------------------------------------------------------
    def pose_worker(self, key: str) -> str | None:
        """The worker id of a pose key (memoised: the same keys come back all the time)."""
        try:
            return self._pose_workers[key]
        except KeyError:
            if len(self._pose_workers) > 1_000_000:
                self._pose_workers.clear()
            found = self._pose_workers[key] = self.keys.worker_of(key, "pose")
            return found

    def on_pose(self, sample: zenoh.Sample, t0: float) -> None:
        """One sample on ``workers/*/pose`` (taken off the channel at ``t0``, perf counter):
        track it, buffer it (another tracker's worker, or one being taken over) or reject it."""
        key = str(sample.key_expr)
        self.counters["poses_received"] += 1
        worker = self.pose_worker(key)
        if worker is None:
            # one tracker of the pool answers: the one rendezvous hashing gives the key to
            if self.membership.owns(key):
                self.reject(None, None, "bad_key", "not workers/{worker_id}/pose", key)
            else:
                self.counters["rejected_bad_key"] += 1
            return
        if sample.kind != zenoh.SampleKind.PUT:
            if self.membership.owns(worker):
                self.reject(worker, None, "not_a_put", "a delete is not a pose", key)
            return
        payload = sample.payload.to_bytes()
        if not self.membership.owns(worker) or worker in self.acquiring:
            self.buffer_of(worker, self.clock()).poses.append((key, payload))
            return
        if worker not in self.tracks:
            now = self.clock()
            if now < self.settled_at:
                # the set of trackers just changed: the previous owner may still be letting go
                self.acquiring[worker] = self.settled_at
                self.buffer_of(worker, now).poses.append((key, payload))
                return
        self.handle(worker, key, payload, t0)

    def buffer_of(self, worker: str, now: float) -> WorkerBuffer:
        """The buffer of a worker tracked elsewhere (created on first use)."""
        buf = self.others.get(worker)
        if buf is None:
            buf = self.others[worker] = WorkerBuffer(self.settings.handover_poses, now)
        buf.last_seen = now
        return buf

    def handle(self, worker: str, key: str, payload: bytes, t0: float) -> None:
        """Decode one pose of a worker this tracker tracks, then track (or hold) or reject."""
        self.counters["poses_handled"] += 1
        try:
            pose = decode_pose(payload)
        except WireError as exc:
            self.reject(worker, None, exc.code, exc.message, key)
            return
        if self.model is None:
            self.hold(worker, key, pose, payload, t0)
        else:
            self.track(worker, key, pose, t0)

    def hold(self, worker: str, key: str, pose: PoseSample, payload: bytes, t0: float) -> None:
        """Keep a pose until tables are available; drop (and reject) the oldest beyond the cap.
        A held pose keeps its worker's track alive (it is judged once tables arrive)."""
        self.held.append((worker, key, pose, payload, t0))
        self.counters["poses_held"] += 1
        if worker in self.tracks:
            self.last_seen[worker] = self.clock()
        while len(self.held) > self.settings.max_held:
            w, k, p, _, _ = self.held.popleft()
            self.counters["dropped_backlog"] += 1
            self.reject(
                w,
                p.t_s,
                "backlog_full",
                f"no tables yet and {self.settings.max_held} poses already held; dropped",
                k,
            )

    def track(self, worker: str, key: str, pose: PoseSample, t0: float) -> None:
        """Run one pose through the core and publish every step it reveals (``t0``: when the
        loop took the pose off its channel, for the ``pose_to_estimate`` histogram).

        A worker's track (and its ``tracked`` token) starts with its first accepted pose, or
        with a take-over from a state another tracker published."""
        model = self.model
        assert model is not None and self.active is not None
        if pose.layout_id is not None and pose.layout_id != self.active:
            if self.ns is not None or self.pinned.get(pose.layout_id):
                # another pool's pose (a pinned tracker ignores all others; the active pool
                # ignores those of a layout a pinned tracker serves): theirs to judge
                self.counters["poses_for_other_pools"] += 1
                return
            self.reject(
                worker,
                pose.t_s,
                "wrong_layout",
                f"pose is for layout {pose.layout_id!r}, the active layout is {self.active!r}",
                key,
            )
            return
        track = self.tracks.get(worker)
        if track is None and (worker in self.others or worker in self.acquiring):
            track = self.take_over(worker, t0)
        fresh = track is None
        if track is None:
            track = new_track(model)
        result = advance(model, track, pose.to_pose())
        if result.rejection is not None:
            self.reject(worker, pose.t_s, result.rejection.code, result.rejection.message, key)
            return
        self.counters["poses_accepted"] += 1
        self.last_seen[worker] = self.clock()
        if fresh:
            self.tokens_due[worker] = None  # declared off the pose path (see declare_tokens)
        out_key = self.keys.worker_intent(worker, self.ns)
        observe = self.latency.observe
        for step in result.outcomes():
            seq = self.seq.get(worker, 0) + 1
            self.seq[worker] = seq
            message = intent_estimate(model, step, worker_id=worker, layout_id=self.active, seq=seq)
            body = encode(message)
            self.session.put(out_key, body, encoding=JSON, attachment=self.pool_tag)
            observe(time.perf_counter() - t0)
            self.counters["intents_published"] += 1
            if step.resumable:
                self.latest[worker] = body
        self.tracks[worker] = result.track

    def take_over(self, worker: str, t0: float | None = None) -> Track | None:
        """Start tracking ``worker``: resume from the newest state kept for it (the hand-over
        of the tracker that let it go, or the last resumable estimate whoever tracked it
        published), if any; then replay the kept poses that state has not seen (without a
        state, the first accepted one starts a new track). Returns the track to continue
        with (``None``: no state and no accepted pose yet)."""
        model = self.model
        assert model is not None and self.active is not None
        buf = self.others.pop(worker, None)
        self.acquiring.pop(worker, None)
        after_t_s = None
        found = newest_state(buf) if buf is not None else None
        if found is not None:
            try:
                track = resume_track(found, model, self.active)
            except ValueError as exc:
                self.counters["resume_failed"] += 1
                log.warning("cannot resume %s from seq %d: %s", worker, found.seq, exc)
            else:
                self.seq[worker] = found.seq
                after_t_s = track.motion.last_t_s
                self.counters["workers_resumed"] += 1
                self.counters[f"workers_resumed_from_{found.source}"] += 1
                self.resumed.add(worker)
                self.tracks[worker] = track
                self.last_seen[worker] = self.clock()
                self.tokens_due[worker] = None  # declared off the pose path (declare_tokens)
        start = time.perf_counter() if t0 is None else t0
        for key, payload in pending_poses(buf, after_t_s):
            self.counters["poses_replayed"] += 1
            self.handle(worker, key, payload, start)
        return self.tracks.get(worker)

    def let_go(self, worker: str, now: float) -> tuple[Track, int, WorkerBuffer]:
        """Forget a tracked worker's track (its token too) and keep its last estimate in its
        buffer, as for any worker tracked elsewhere. Returns ``(track, seq, buffer)``."""
        track = self.tracks.pop(worker)
        seq = self.seq.pop(worker, 0)
        buf = self.buffer_of(worker, self.last_seen.pop(worker, now))
        latest = self.latest.pop(worker, None)
        if latest is not None:
            buf.intents.append(latest)
        self.drop_token(worker)
        return track, seq, buf

    def release(self, worker: str) -> None:
        """Stop tracking a worker that now belongs to another tracker: publish its state for
        the new owner, keep what a take-over back would need."""
        track, seq, buf = self.let_go(worker, self.clock())
        if self.track_layout is not None and self.track_goals is not None:
            body = encode(
                TrackHandover(
                    worker_id=worker,
                    layout_id=self.track_layout,
                    goal_ids=list(self.track_goals),
                    seq=seq,
                    track=track_state(track),
                    instance=self.settings.instance,
                )
            )
            buf.handover = body
            key = self.keys.worker_handover(worker, self.ns)
            self.session.put(key, body, encoding=JSON, attachment=self.pool_tag)
        self.counters["workers_released"] += 1

    def expire(self, worker: str, reason: str, now: float) -> None:
        """End a worker's track and report it; its next pose starts a new track."""
        idle = max(0.0, now - self.last_seen.get(worker, now))
        track = self.tracks.pop(worker, None)
        body = WorkerExpired(
            worker_id=worker,
            reason=reason,  # type: ignore[arg-type]
            idle_s=idle,
            last_t_s=None if track is None else track.motion.last_t_s,
            last_seq=self.seq.pop(worker, 0),
            instance=self.settings.instance,
        )
        self.last_seen.pop(worker, None)
        self.latest.pop(worker, None)
        self.acquiring.pop(worker, None)
        self.others.pop(worker, None)
        self.drop_token(worker)
        key = self.keys.worker_expired(worker, self.ns)
        self.session.put(key, encode(body), encoding=JSON, attachment=self.pool_tag)
        self.counters[f"workers_expired_{reason}"] += 1
        log.info("expired %s (%s, idle %.1f s)", worker, reason, idle)

    def declare_tokens(self, limit: int) -> bool:
        """Declare up to ``limit`` pending tracked-worker tokens; True if any was declared.
        (A declaration takes tens of microseconds: after a restart or a fail-over hundreds are
        due at once, and poses come first.)"""
        done = 0
        while self.tokens_due and done < limit:
            worker = next(iter(self.tokens_due))
            del self.tokens_due[worker]
            self.tokens[worker] = self.presence.liveliness().declare_token(
                self.keys.worker_tracked(worker, self.settings.instance, self.ns)
            )
            done += 1
        return done > 0

    def drop_token(self, worker: str) -> None:
        self.tokens_due.pop(worker, None)
        token = self.tokens.pop(worker, None)
        if token is not None:
            token.undeclare()

    def reject(
        self, worker: str | None, t_s: float | None, code: str, message: str, key: str
    ) -> None:
        """Count, log and publish a rejection (on ``workers/{worker}/rejected``, or on
        ``rejected`` when the key names no valid worker); the worker's state is untouched."""
        self.counters[f"rejected_{code}"] += 1
        log.warning("rejected %s: %s: %s", key, code, message)
        body = Rejection(worker_id=worker, t_s=t_s, code=code, message=message, key=key)
        out = (
            self.keys.rejected(self.ns)
            if worker is None
            else self.keys.worker_rejected(worker, self.ns)
        )
        self.session.put(out, encode(body), encoding=JSON)

    # --- other trackers -----------------------------------------------------------------
    def on_intent(self, sample: zenoh.Sample) -> None:
        """An estimate published by another tracker: keep it for a take-over."""
        worker = self.keys.worker_of(str(sample.key_expr), "intent", self.ns)
        if worker is None or sample.kind != zenoh.SampleKind.PUT or not self.same_pool(sample):
            return
        payload = sample.payload.to_bytes()
        if worker in self.tracks:
            # another tracker published for a worker tracked here: its view of the members
            # lags ours (counted), or it has gone further than we have (below)
            self.counters["foreign_intents_for_tracked"] += 1
            if not self.stale_if_behind(worker, payload):
                return
        self.buffer_of(worker, self.clock()).intents.append(payload)

    def stale_if_behind(self, worker: str, payload: bytes) -> bool:
        """Drop this tracker's track of ``worker`` when another tracker published a later
        ``seq`` for it (this one was stopped or cut off meanwhile and its state is stale); the
        next pose takes the worker over from the newer state. True if the track was dropped."""
        theirs = seq_of(payload)
        if theirs is None or theirs <= self.seq.get(worker, 0):
            return False
        self.let_go(worker, self.clock())  # the newer state is appended after ours
        self.counters["tracks_found_stale"] += 1
        log.warning("dropped the stale track of %s (another tracker is at seq %d)", worker, theirs)
        return True

    def on_handover(self, sample: zenoh.Sample) -> None:
        """Another tracker let a worker go: keep its state for the take-over."""
        worker = self.keys.worker_of(str(sample.key_expr), "handover", self.ns)
        if worker is None or sample.kind != zenoh.SampleKind.PUT or not self.same_pool(sample):
            return
        payload = sample.payload.to_bytes()
        if worker in self.tracks and not self.stale_if_behind(worker, payload):
            return
        self.buffer_of(worker, self.clock()).handover = payload

    def on_expired(self, sample: zenoh.Sample) -> None:
        """Another tracker expired a worker: forget its estimates (a new track starts)."""
        worker = self.keys.worker_of(str(sample.key_expr), "expired", self.ns)
        if worker is not None and worker not in self.tracks and self.same_pool(sample):
            self.others.pop(worker, None)
            self.acquiring.pop(worker, None)

    def on_member(self, sample: zenoh.Sample) -> None:
        """A tracker's liveliness token appeared or disappeared."""
        parsed = self.keys.tracker_member_of(str(sample.key_expr))
        if parsed is None:
            return
        pool, instance = parsed
        if pool != self.settings.pool:
            return
        m = self.membership
        changed = m.join(instance) if sample.kind == zenoh.SampleKind.PUT else m.leave(instance)
        if not changed:
            return
        now = self.clock()
        self.settled_at = now + self.settings.handover_grace_s
        log.info("trackers now %s", sorted(m.members))
        moves = members_changed(
            m.owns, self.tracks, self.held_workers(), self.others, self.acquiring
        )
        for worker in moves.release:
            self.release(worker)
        for worker in moves.unhold:
            self.unhold(worker)
        for worker in moves.acquire:
            self.acquiring[worker] = self.settled_at
        for worker in moves.unacquire:
            del self.acquiring[worker]

    def on_pinned(self, sample: zenoh.Sample) -> None:
        """A pinned tracker's token appeared or disappeared: the layouts pinned trackers serve."""
        parsed = self.keys.pinned_tracker_of(str(sample.key_expr))
        if parsed is None:
            return
        layout_id, instance = parsed
        live = self.pinned.setdefault(layout_id, set())
        if sample.kind == zenoh.SampleKind.PUT:
            live.add(instance)
        else:
            live.discard(instance)

    def held_workers(self) -> set[str]:
        return {item[0] for item in self.held}

    def unhold(self, worker: str) -> None:
        """Move a worker's held poses to its buffer (it now belongs to another tracker)."""
        self.last_seen.pop(worker, None)
        keep: deque[Held] = deque()
        now = self.clock()
        for item in self.held:
            if item[0] == worker:
                self.buffer_of(worker, now).poses.append((item[1], item[3]))
            else:
                keep.append(item)
        self.held = keep

    def on_alive(self, sample: zenoh.Sample) -> None:
        """A worker's ``alive`` token disappeared: the worker has gone."""
        worker = self.keys.worker_of(str(sample.key_expr), "alive")
        if worker is None or sample.kind != zenoh.SampleKind.DELETE:
            return
        if worker in self.tracks:
            self.expire(worker, "gone", self.clock())
        else:
            self.others.pop(worker, None)
            self.acquiring.pop(worker, None)
            self.last_seen.pop(worker, None)

    def on_query(self, query: zenoh.Query) -> None:
        """``get workers/{id or *}/intent``: the last resumable estimate of each worker tracked
        here that the selector names."""
        wanted = query.key_expr
        for worker, body in list(self.latest.items()):
            key = self.keys.worker_intent(worker, self.ns)
            if wanted.intersects(zenoh.KeyExpr(key)):
                query.reply(key, body, encoding=JSON, attachment=self.pool_tag)
        query.drop()  # type: ignore[no-untyped-call]

    def prefill(self) -> None:
        """Ask the live trackers for the estimates of their workers (before joining them)."""
        n = 0
        replies = self.session.get(
            self.keys.all_intents(self.ns), timeout=2.0, allowed_destination=zenoh.Locality.REMOTE
        )
        for reply in replies:
            if reply.ok is None or not self.same_pool(reply.ok):
                continue
            worker = self.keys.worker_of(str(reply.ok.key_expr), "intent", self.ns)
            if worker is not None:
                self.buffer_of(worker, self.clock()).intents.append(reply.ok.payload.to_bytes())
                n += 1
        if n:
            log.info("received the last estimates of %d workers from the live trackers", n)

    def on_stall(self, stalled_s: float, now: float) -> None:
        """The loop did not run for ``stalled_s`` (the process was stopped or starved): the
        router may have expired this session, and other trackers may have taken its workers
        over and gone on. Let every track go, without a hand-over (the state may be stale), and
        take each worker over again once the session is back: from the newest state the live
        trackers hold (asked again) or, if nobody went on, from this tracker's own."""
        log.warning("the loop stalled for %.1f s: re-taking every worker over", stalled_s)
        self.counters["stalls"] += 1
        for worker in list(self.tracks):
            self.let_go(worker, now)
            self.acquiring[worker] = now + STALL_GRACE_S
        self.settled_at = now + STALL_GRACE_S
        self.prefill_due = True

    def take_over_due(self, now: float) -> None:
        """Take over the workers whose hand-over time has come. Without tables, their kept
        poses join the held ones (bounded, drops reported) while the state to resume from stays
        in their buffer: the first held pose tracked takes the worker over from that state, and
        held poses the state already includes are skipped."""
        if self.prefill_due:
            self.prefill_due = False
            self.prefill()
        for worker, due in list(self.acquiring.items()):
            if now < due:
                continue
            del self.acquiring[worker]
            buf = self.others.get(worker)
            if not self.membership.owns(worker) or buf is None:
                continue
            if self.model is not None:
                self.safely(self.take_over, worker)
                continue
            poses = list(buf.poses)
            buf.poses.clear()
            start = time.perf_counter()
            for key, payload in poses:
                self.safely(self.handle, worker, key, payload, start)

    def sweep(self, now: float) -> None:
        """Take over workers whose hand-over time has come; expire idle workers and buffers."""
        self.take_over_due(now)
        ttl = self.settings.worker_ttl_s
        for worker in [w for w, t in self.last_seen.items() if now - t > ttl]:
            self.expire(worker, "timeout", now)
        for worker in [w for w, b in self.others.items() if now - b.last_seen > ttl]:
            del self.others[worker]
            self.acquiring.pop(worker, None)

    # --- layouts ------------------------------------------------------------------------
    def on_active(self, sample: zenoh.Sample) -> None:
        """A put on ``layouts/active``: the policy cache's announcements (``instance`` set) are
        followed; requests (no ``instance``) are the policy cache's to judge."""
        try:
            found = decode(ActiveLayout, sample.payload.to_bytes())
        except WireError as exc:
            self.counters["ignored_active"] += 1
            log.warning("ignored %s: %s", sample.key_expr, exc.message)
            return
        if found.instance is None:
            self.counters["active_requests_ignored"] += 1
            return
        self.fetcher.want_active(False)
        self.follow(found.layout_id)

    def on_status(self, sample: zenoh.Sample) -> None:
        """A put on ``policy/*/status``: refetch when the active layout's tables changed."""
        try:
            status = decode(PolicyStatus, sample.payload.to_bytes())
        except WireError as exc:
            self.counters["ignored_status"] += 1
            log.warning("ignored %s: %s", sample.key_expr, exc.message)
            return
        fresh = status.state == "ready" and status.key != self.model_key
        if status.layout_id == self.active and fresh:
            self.fetcher.want(status.layout_id)

    def follow(self, layout_id: str) -> None:
        """Switch to ``layout_id`` (no-op if it is already the active one). Tracks are kept;
        poses are held until the new tables arrive."""
        if self.settings.layout_id is not None or layout_id == self.active:
            return
        log.info("active layout: %s", layout_id)
        self.active, self.model, self.model_key = layout_id, None, None
        self.fetcher.want(layout_id)

    def on_fetched(self, item: ActiveFound | Fetched) -> None:
        """A result of the fetch thread."""
        if isinstance(item, ActiveFound):
            self.follow(item.layout_id)
            return
        if item.layout_id != self.active or item.key == self.model_key:
            return
        model = item.model
        goals = model.layout.goal_ids
        if self.tracks and self.track_goals is not None:
            changed = self.track_layout != item.layout_id or self.track_goals != goals
            if changed or self.model_key is not None:
                old = self.track_goals
                self.tracks = {w: carry_track(t, old, model) for w, t in self.tracks.items()}
                self.counters["tracks_carried"] += len(self.tracks)
        self.model, self.model_key = model, item.key
        self.track_goals, self.track_layout = goals, item.layout_id
        self.counters["models_loaded"] += 1
        log.info(
            "tracking on %s (tables %s); %d tracks kept, %d poses held",
            item.layout_id,
            item.key,
            len(self.tracks),
            len(self.held),
        )
        self.take_over_due(self.clock())
        while self.held and self.model is not None:
            worker, key, pose, _, t0 = self.held.popleft()
            if worker not in self.tracks and worker in self.others:
                self.safely(self.take_over, worker)  # resume first: its state may be newer
            seen = self.tracks.get(worker)
            last = None if seen is None else seen.motion.last_t_s
            if last is not None and pose.t_s <= last and worker in self.resumed:
                self.counters["held_poses_already_seen"] += 1  # the resumed state includes it
                continue
            self.safely(self.track, worker, key, pose, t0)
        self.resumed.clear()

    # --- loop ---------------------------------------------------------------------------
    def safely(self, fn: Any, *args: Any) -> None:
        """Run one handler; an unexpected error is counted and logged, never fatal."""
        try:
            fn(*args)
        except Exception:
            self.count_internal_error()
            log.exception("failed to handle a message")

    def count_internal_error(self) -> None:
        self.counters["internal_errors"] += 1

    def publish_stats(self) -> None:
        """Publish the counters (drops and rejections included)."""
        counters = dict(self.counters)
        counters["held_now"] = len(self.held)
        counters["workers"] = len(self.tracks)
        counters["workers_elsewhere"] = len(self.others)
        counters["acquiring_now"] = len(self.acquiring)
        counters["trackers_live"] = len(self.membership.members)
        counters["fetch_failures"] = self.fetcher.failures
        stats = ServiceStats(
            service=SERVICE,
            instance=self.settings.instance,
            counters=counters,
            histograms={"pose_to_estimate": self.latency.wire()},
        )
        self.session.put(
            self.keys.service_stats(SERVICE, self.settings.instance), encode(stats), encoding=JSON
        )

    def run(self, stop: threading.Event) -> None:
        """Serve until ``stop`` is set. Every zenoh declaration is closed by one ``ExitStack``,
        last declared first: the pool tokens go, every worker is handed over, the worker tokens
        and the service token go, the fetch thread stops, the last counters are published and
        the subscribers are undeclared."""
        keys, s, ns = self.keys, self.session, self.ns
        remote = zenoh.Locality.REMOTE
        fifo = zenoh.handlers.FifoChannel
        with ExitStack() as stack:
            declare = stack.enter_context
            poses = declare(s.declare_subscriber(keys.all_poses(), fifo(self.settings.pose_queue)))
            intents = declare(
                s.declare_subscriber(keys.all_intents(ns), fifo(4096), allowed_origin=remote)
            )
            expired = declare(
                s.declare_subscriber(keys.all_expired(ns), fifo(256), allowed_origin=remote)
            )
            handovers = declare(
                s.declare_subscriber(keys.all_handovers(ns), fifo(4096), allowed_origin=remote)
            )
            active = declare(s.declare_subscriber(keys.layouts_active(), fifo(64)))
            status = declare(s.declare_subscriber(keys.all_policy_status(), fifo(256)))
            queries = declare(s.declare_queryable(keys.all_intents(ns), fifo(64)))
            members = declare(
                s.liveliness().declare_subscriber(
                    keys.all_tracker_members(), fifo(256), history=True
                )
            )
            pinned = declare(
                s.liveliness().declare_subscriber(
                    keys.all_pinned_trackers(), fifo(256), history=True
                )
            )
            alive = declare(
                self.presence.liveliness().declare_subscriber(keys.all_alive(), fifo(1024))
            )
            stack.callback(self.publish_stats)
            fetch_thread = threading.Thread(target=self.fetcher.run, args=(stop,), name="fetch")
            fetch_thread.start()
            stack.callback(fetch_thread.join, timeout=30)
            if self.settings.layout_id is not None:
                self.active = self.settings.layout_id
                self.fetcher.want(self.settings.layout_id)
            else:
                self.fetcher.want_active()
            self.safely(self.prefill)
            declare(s.liveliness().declare_token(keys.service(SERVICE, self.settings.instance)))
            stack.callback(self.let_every_worker_go)
            declare(
                s.liveliness().declare_token(
                    keys.tracker_member(self.settings.pool, self.settings.instance)
                )
            )
            if ns is not None:
                declare(
                    s.liveliness().declare_token(keys.pinned_tracker(ns, self.settings.instance))
                )
            stack.callback(stop.set)
            self.settled_at = self.clock() + self.settings.handover_grace_s
            sources: list[Source] = [
                (members, self.on_member),
                (pinned, self.on_pinned),
                (active, self.on_active),
                (status, self.on_status),
                (expired, self.on_expired),
                (handovers, self.on_handover),
                (alive, self.on_alive),
                (queries, self.on_query),
                (intents, self.on_intent),
            ]
            self.serve(stop, poses, sources)
        log.info("stopped; counters %s", dict(self.counters))

    def let_every_worker_go(self) -> None:
        """At shutdown (the pool tokens already gone): hand every worker over (the others take
        them over from these states) and drop every worker token."""
        for worker in list(self.tracks):
            self.safely(self.release, worker)
        for worker in list(self.tokens):
            self.drop_token(worker)

    def serve(self, stop: threading.Event, poses: Any, sources: list[Source]) -> None:
        """The serving loop: control channels, then poses, then fetch results, sweeps, stats
        and pending tokens, until ``stop`` is set."""
        next_stats = next_check = last_pass = self.clock()
        idle_wait = IDLE_WAIT_MIN_S
        while not stop.is_set():
            now = self.clock()
            if now - last_pass > STALL_S:  # the time between passes, not our own work
                self.safely(self.on_stall, now - last_pass, now)
            busy = drain(sources, CONTROL_BATCH, self.count_internal_error)
            for _ in range(POSE_BATCH):
                item = poses.try_recv()
                if item is None:
                    break
                busy = True
                self.safely(self.on_pose, item, time.perf_counter())
            while not self.fetcher.results.empty():
                busy = True
                self.safely(self.on_fetched, self.fetcher.results.get_nowait())
            now = self.clock()
            if now >= next_check:
                next_check = now + SWEEP_PERIOD_S
                self.safely(self.sweep, now)
                if parent_gone(self.settings.parent_pid):
                    log.info("parent process is gone; stopping")
                    stop.set()
            if self.acquiring and min(self.acquiring.values()) <= now:
                self.safely(self.take_over_due, now)
            if now >= next_stats:
                next_stats = now + self.settings.stats_period_s
                self.safely(self.publish_stats)
            if self.tokens_due:
                busy = True
                self.safely(self.declare_tokens, TOKENS_PER_ITERATION)
            last_pass = self.clock()
            if busy:
                idle_wait = IDLE_WAIT_MIN_S
            else:
                stop.wait(idle_wait)
                idle_wait = min(idle_wait * 2, IDLE_WAIT_MAX_S)


def seq_of(payload: bytes) -> int | None:
    """The ``seq`` of an estimate or hand-over payload (``None`` if it has none)."""
    try:
        seq = json.loads(payload).get("seq")
    except (ValueError, AttributeError):
        return None
    return seq if isinstance(seq, int) else None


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
