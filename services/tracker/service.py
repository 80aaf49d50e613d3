"""The tracker's logic: every handler takes one decoded input and returns what to publish.

:class:`Tracker` holds the table of workers (:mod:`services.tracker.workers`), the poses held
while no tables are loaded (:mod:`services.tracker.tracking`), the layout followed
(:mod:`services.tracker.follow`) and the live trackers (:mod:`services.tracker.membership`);
it reads the time from an injected clock and never touches zenoh: its handlers return
:class:`~services.tracker.outgoing.Outgoing` records that the wiring
(:mod:`services.tracker.app`) publishes. What comes from other trackers (their estimates,
hand-overs, expiries, tokens) is handled by :class:`~services.tracker.peers.Peers`.
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from collections.abc import Callable
from typing import Any, Protocol

from services.tracker.fetcher import ActiveFound, Fetched
from services.tracker.follow import Following
from services.tracker.handover import keep_handover, newest_state, pending_poses, resume_track
from services.tracker.membership import Membership
from services.tracker.outgoing import Outgoing
from services.tracker.ownership import KEEP, WAIT, route_pose
from services.tracker.peers import Peers
from services.tracker.settings import Settings
from services.tracker.stats import COUNTERS, POSE_TO_ESTIMATE_BUCKETS_S, Histogram
from services.tracker.tracking import Backlog, Held, track_pose
from services.tracker.workers import Slot, Tracked, Workers
from shared.core.carry import carry_track
from shared.wire import (
    ActiveLayout,
    PolicyStatus,
    PoseSample,
    Rejection,
    TrackHandover,
    WireError,
    WorkerExpired,
    decode,
    decode_pose,
    encode,
    track_state,
)

log = logging.getLogger("aislesight.tracker")
Out = list[Outgoing]


class Wants(Protocol):
    """What the tracker asks of the fetch thread (:class:`~services.tracker.fetcher.Fetcher`)."""

    def want_active(self, wanted: bool = True) -> None: ...

    def want(self, layout_id: str) -> None: ...


class Tracker(Peers):
    """Per-worker tracks on the followed layout's model.

    Args:
        settings: The tracker's settings.
        fetcher: Told which layout's tables to fetch.
        clock: Monotonic seconds: every expiry, grace period and stall is timed by it.
    """

    def __init__(
        self, settings: Settings, fetcher: Wants, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.settings = settings
        self.keys = settings.keys
        # the namespace this tracker publishes in: None for the active layout's pool,
        # the layout id for a pinned pool (keys under pinned/{layout_id}/)
        self.ns = settings.layout_id
        self.fetcher = fetcher
        self.clock = clock
        self.counters: Counter[str] = Counter(dict.fromkeys(COUNTERS, 0))
        self.latency = Histogram(POSE_TO_ESTIMATE_BUCKETS_S)
        self.membership = Membership(settings.instance)
        self.following = Following(settings.layout_id)
        self.workers = Workers(settings.handover_poses)
        self.backlog = Backlog(settings.max_held)
        self.settled_at = 0.0  # clock time before which moved workers are not taken over
        self.pinned: dict[str, set[str]] = {}  # live pinned tracker instances of every layout
        # the live trackers are asked for their workers' estimates before taking any over:
        # due (to ask), then asked (replies pending); take-overs wait meanwhile
        self.prefill_due = True
        self.prefill_asked = False
        self._pose_workers: dict[str, str | None] = {}

    def start(self) -> None:
        """Ask for the first tables: the pinned layout's, or the active layout's id."""
        if self.following.pinned is not None:
            self.fetcher.want(self.following.pinned)
        else:
            self.fetcher.want_active()

    def safely(self, fn: Callable[..., object], *args: Any) -> None:
        """Run one step of a handler; an unexpected error is counted and logged, never fatal."""
        try:
            fn(*args)
        except Exception:
            self.count_internal_error()
            log.exception("failed to handle a message")

    def count_internal_error(self) -> None:
        self.counters["internal_errors"] += 1

    def settling(self) -> bool:
        """True while a moved worker must not be started here yet."""
        return self.prefill_due or self.prefill_asked or self.clock() < self.settled_at

    # --- poses ----------------------------------------------------------------------------
    def pose_worker(self, key: str) -> str | None:
        """The worker id of a pose key (memoised: the same keys come back all the time)."""
        try:
            return self._pose_workers[key]
        except KeyError:
            if len(self._pose_workers) > 1_000_000:
                self._pose_workers.clear()
            found = self._pose_workers[key] = self.keys.worker_of(key, "pose")
            return found

    def on_pose(self, key: str, put: bool, payload: bytes, t0: float) -> Out:
        """One sample on ``workers/*/pose`` (taken off the channel at ``t0``, perf counter):
        track it, buffer it (another tracker's worker, or one being taken over) or reject it."""
        out: Out = []
        counters = self.counters
        counters["poses_received"] += 1
        worker = self._pose_workers.get(key) or self.pose_worker(key)
        if worker is None:
            # one tracker of the pool answers: the one rendezvous hashing gives the key to
            if self.membership.owns(key):
                self.reject(None, None, "bad_key", "not workers/{worker_id}/pose", key, out)
            else:
                counters["rejected_bad_key"] += 1
            return out
        if not put:
            if self.membership.owns(worker):
                self.reject(worker, None, "not_a_put", "a delete is not a pose", key, out)
            return out
        w = self.workers
        rec = w.record(worker)
        if rec is not None and self.membership.owns(worker):
            # the common case, a worker tracked here (never acquiring): straight to the core
            counters["poses_handled"] += 1
            try:
                pose = decode_pose(payload)
            except WireError as exc:
                self.reject(worker, None, exc.code, exc.message, key, out)
                return out
            if self.following.model is None:
                self.hold(Held(worker, key, pose, payload, t0), out)
            else:
                self.track(worker, key, pose, t0, out, rec)
            return out
        tracked = rec is not None
        route = route_pose(
            self.membership.owns(worker),
            tracked,
            w.is_acquiring(worker),
            not tracked and self.settling(),
        )
        if route in (KEEP, WAIT):
            self.keep_pose(worker, key, payload)
            if route == WAIT:  # the previous owner may still be letting go
                w.acquire(worker, self.settled_at)
            return out
        self.handle(worker, key, payload, t0, out)
        return out

    def keep_pose(self, worker: str, key: str, payload: bytes) -> None:
        """Keep a pose of a worker tracked elsewhere (the oldest kept one may drop: counted)."""
        if self.workers.keep(worker, self.clock()).keep_pose(key, payload):
            self.counters["dropped_handover_poses"] += 1

    def handle(self, worker: str, key: str, payload: bytes, t0: float, out: Out) -> None:
        """Decode one pose of a worker this tracker tracks, then track (or hold) or reject."""
        self.counters["poses_handled"] += 1
        try:
            pose = decode_pose(payload)
        except WireError as exc:
            self.reject(worker, None, exc.code, exc.message, key, out)
            return
        if self.following.model is None:
            self.hold(Held(worker, key, pose, payload, t0), out)
        else:
            self.track(worker, key, pose, t0, out)

    def hold(self, item: Held, out: Out) -> None:
        """Keep a pose until tables are available; drop (and reject) the oldest beyond the cap.
        A held pose keeps its worker's track alive (it is judged once tables arrive)."""
        dropped = self.backlog.hold(item)
        self.counters["poses_held"] += 1
        self.workers.touch(item.worker, self.clock())
        cap = self.backlog.cap
        for d in dropped:
            self.counters["dropped_backlog"] += 1
            message = f"no tables yet and {cap} poses already held; dropped"
            self.reject(d.worker, d.pose.t_s, "backlog_full", message, d.key, out)

    def track(
        self,
        worker: str,
        key: str,
        pose: PoseSample,
        t0: float,
        out: Out,
        rec: Tracked | None = None,
    ) -> None:
        """Run one pose through the core and publish every step it reveals (``t0``: when the
        loop took the pose off its channel, for the ``pose_to_estimate`` histogram; ``rec``:
        the worker's record when the caller has looked it up).

        A worker's track (and its ``tracked`` token) starts with its first accepted pose, or
        with a take-over from a state another tracker published."""
        following = self.following
        model, active = following.model, following.active
        assert model is not None and active is not None
        layout_id = pose.layout_id
        if layout_id is not None and layout_id != active:
            if self.ns is not None or self.pinned.get(layout_id):
                # another pool's pose (a pinned tracker ignores all others; the active pool
                # ignores those of a layout a pinned tracker serves): theirs to judge
                self.counters["poses_for_other_pools"] += 1
                return
            message = f"pose is for layout {layout_id!r}, the active layout is {active!r}"
            self.reject(worker, pose.t_s, "wrong_layout", message, key, out)
            return
        if rec is None:
            rec = self.workers.record(worker)
        slot = None if rec is None else rec.slot
        if slot is None and self.workers.is_kept(worker):
            slot = self.take_over(worker, t0, out)
            rec = self.workers.record(worker)
        new_slot, estimates, rejected = track_pose(model, active, worker, slot, pose)
        if rejected is not None:
            code, message = rejected
            self.reject(worker, pose.t_s, code, message, key, out)
            return
        assert new_slot is not None
        self.counters["poses_accepted"] += 1
        if rec is None:
            self.workers.start(worker, new_slot, self.clock())
        else:  # Workers.update, without looking the record up again
            rec.slot, rec.last_seen = new_slot, self.clock()
        if estimates:
            out_key = self.keys.worker_intent(worker, self.ns)
            out.extend([Outgoing(out_key, body, True, t0) for body in estimates])
            self.counters["intents_published"] += len(estimates)

    def reject(
        self, worker: str | None, t_s: float | None, code: str, message: str, key: str, out: Out
    ) -> None:
        """Count, log and publish a rejection (on ``workers/{worker}/rejected``, or on
        ``rejected`` when the key names no valid worker); the worker's state is untouched."""
        self.counters[f"rejected_{code}"] += 1
        log.warning("rejected %s: %s: %s", key, code, message)
        body = Rejection(worker_id=worker, t_s=t_s, code=code, message=message, key=key)
        to = (
            self.keys.rejected(self.ns)
            if worker is None
            else self.keys.worker_rejected(worker, self.ns)
        )
        out.append(Outgoing(to, encode(body), tagged=False))

    # --- taking over, letting go, expiring ------------------------------------------------
    def take_over(self, worker: str, t0: float | None, out: Out) -> Slot | None:
        """Start tracking ``worker``: resume from the newest state kept for it (the hand-over
        of the tracker that let it go, or the last resumable estimate whoever tracked it
        published), if any; then replay the kept poses that state has not seen (without a
        state, the first accepted one starts a new track). Returns the state to continue
        with (``None``: no state and no accepted pose yet)."""
        model, active = self.following.model, self.following.active
        assert model is not None and active is not None
        buf = self.workers.take(worker)
        after_t_s = None
        found = newest_state(buf) if buf is not None else None
        if found is not None:
            try:
                track = resume_track(found, model, active)
            except ValueError as exc:
                self.counters["resume_failed"] += 1
                log.warning("cannot resume %s from seq %d: %s", worker, found.seq, exc)
            else:
                self.workers.start(worker, Slot(track, found.seq), self.clock(), resumed=True)
                after_t_s = track.motion.last_t_s
                self.counters["workers_resumed"] += 1
                self.counters[f"workers_resumed_from_{found.source}"] += 1
        start = time.perf_counter() if t0 is None else t0
        for key, payload in pending_poses(buf, after_t_s):
            self.counters["poses_replayed"] += 1
            self.handle(worker, key, payload, start, out)
        return self.workers.slot(worker)

    def let_go(self, worker: str) -> bytes | None:
        """Stop tracking ``worker``, keeping its exact state (a hand-over message, the state
        after the last pose processed, with the no-step poses since its last estimate) in its
        buffer, so that a take-over back resumes from it unless a newer state arrives; returns
        that message (``None`` without a layout: the last estimate is kept)."""
        slot, buf = self.workers.let_go(worker)
        layout, goals = self.following.layout, self.following.goals
        if layout is None or goals is None:
            return None
        body = encode(
            TrackHandover(
                worker_id=worker,
                layout_id=layout,
                goal_ids=list(goals),
                seq=slot.seq,
                track=track_state(slot.track),
                instance=self.settings.instance,
            )
        )
        keep_handover(buf, body)  # the one rule for what a buffer keeps
        return body

    def release(self, worker: str, out: Out) -> None:
        """Stop tracking a worker that now belongs to another tracker: publish its state for
        the new owner, keep what a take-over back would need."""
        body = self.let_go(worker)
        if body is not None:
            out.append(Outgoing(self.keys.worker_handover(worker, self.ns), body))
        self.counters["workers_released"] += 1

    def release_all(self) -> Out:
        """At shutdown (the pool tokens already gone): hand every worker over (the others
        take them over from these states) and drop every worker token."""
        out: Out = []
        for worker in self.workers.tracked():
            self.safely(self.release, worker, out)
        self.workers.drop_tokens()
        return out

    def expire(self, worker: str, reason: str, now: float, out: Out) -> None:
        """End a worker's track and report it; its next pose starts a new track."""
        ended = self.workers.expire(worker, now)
        slot = ended.slot
        body = WorkerExpired(
            worker_id=worker,
            reason=reason,  # type: ignore[arg-type]
            idle_s=ended.idle_s,
            last_t_s=None if slot is None else slot.track.motion.last_t_s,
            last_seq=0 if slot is None else slot.seq,
            instance=self.settings.instance,
        )
        out.append(Outgoing(self.keys.worker_expired(worker, self.ns), encode(body)))
        self.counters[f"workers_expired_{reason}"] += 1
        log.info("expired %s (%s, idle %.1f s)", worker, reason, ended.idle_s)

    def take_over_due(self, now: float) -> Out:
        """Take over the workers whose hand-over time has come (not while the live trackers'
        estimates are still asked for). Without tables, their kept poses join the held ones
        (bounded, drops reported) while the state to resume from stays in their buffer: the
        first held pose tracked takes the worker over from that state, and held poses the
        state already includes are skipped."""
        out: Out = []
        if self.prefill_due or self.prefill_asked:
            return out
        for worker in self.workers.due(now):
            buf = self.workers.buffer(worker)
            if not self.membership.owns(worker) or buf is None:
                continue
            if self.following.model is not None:
                self.safely(self.take_over, worker, None, out)
                continue
            poses = list(buf.poses)
            buf.poses.clear()
            start = time.perf_counter()
            for key, payload in poses:
                self.safely(self.handle, worker, key, payload, start, out)
        return out

    def sweep(self, now: float) -> Out:
        """Take over workers whose hand-over time has come; expire idle workers and buffers."""
        out = self.take_over_due(now)
        for worker in self.workers.idle(now, self.settings.worker_ttl_s):
            self.expire(worker, "timeout", now, out)
        self.workers.forget_idle(now, self.settings.worker_ttl_s)
        return out

    # --- layouts --------------------------------------------------------------------------
    def on_active(self, key: str, payload: bytes) -> None:
        """A put on ``layouts/active``: the policy cache's announcements (``instance`` set) are
        followed; requests (no ``instance``) are the policy cache's to judge."""
        try:
            found = decode(ActiveLayout, payload)
        except WireError as exc:
            self.counters["ignored_active"] += 1
            log.warning("ignored %s: %s", key, exc.message)
            return
        if found.instance is None:
            self.counters["active_requests_ignored"] += 1
            return
        self.fetcher.want_active(False)
        self.follow(found.layout_id)

    def on_status(self, key: str, payload: bytes) -> None:
        """A put on ``policy/*/status``: refetch when the active layout's tables changed."""
        try:
            status = decode(PolicyStatus, payload)
        except WireError as exc:
            self.counters["ignored_status"] += 1
            log.warning("ignored %s: %s", key, exc.message)
            return
        if self.following.refetch(status):
            self.fetcher.want(status.layout_id)

    def follow(self, layout_id: str) -> None:
        """Switch to ``layout_id`` (no-op if it is already the active one). Tracks are kept;
        poses are held until the new tables arrive."""
        if self.following.switch(layout_id):
            log.info("active layout: %s", layout_id)
            self.fetcher.want(layout_id)

    def on_fetched(self, item: ActiveFound | Fetched) -> Out:
        """A result of the fetch thread: follow the active layout, or track on new tables
        (the tracks carried over, the held poses tracked)."""
        out: Out = []
        if isinstance(item, ActiveFound):
            self.follow(item.layout_id)
            return out
        if not self.following.wanted(item):
            return out
        model = item.model
        carry_from = self.following.load(item, bool(self.workers.counts()[0]))
        if carry_from is not None:
            n = self.workers.carry(lambda t: carry_track(t, carry_from, model))
            self.counters["tracks_carried"] += n
        self.counters["models_loaded"] += 1
        log.info(
            "tracking on %s (tables %s); %d tracks kept, %d poses held",
            item.layout_id,
            item.key,
            self.workers.counts()[0],
            len(self.backlog),
        )
        out += self.take_over_due(self.clock())
        while (held := self.backlog.pop()) is not None:
            self.safely(self.track_held, held, out)
        self.workers.clear_resumed()
        return out

    def track_held(self, held: Held, out: Out) -> None:
        """Track one held pose now that tables are loaded (a buffered worker is taken over
        first: its state may be newer; a pose the resumed state includes is skipped)."""
        w = self.workers
        if not w.is_tracked(held.worker) and w.is_kept(held.worker):
            self.safely(self.take_over, held.worker, None, out)
        slot = w.slot(held.worker)
        last = None if slot is None else slot.track.motion.last_t_s
        if last is not None and held.pose.t_s <= last and w.was_resumed(held.worker):
            self.counters["held_poses_already_seen"] += 1
            return
        self.track(held.worker, held.key, held.pose, held.t0, out)

    # --- stats ----------------------------------------------------------------------------
    def counters_now(self) -> dict[str, int]:
        """The counters and the gauges the tracker itself knows (see ``docs/contract.md``)."""
        tracked, kept, acquiring = self.workers.counts()
        counters = dict(self.counters)
        counters["held_now"] = len(self.backlog)
        counters["workers"] = tracked
        counters["workers_elsewhere"] = kept
        counters["acquiring_now"] = acquiring
        counters["trackers_live"] = len(self.membership.members)
        return counters
