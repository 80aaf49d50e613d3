"""The tracker's handlers of what other trackers publish: their estimates, hand-overs and
expiries (kept for a take-over), their liveliness tokens (who tracks which worker), the
workers' ``alive`` tokens, and a stall of this tracker's own loop.

A mixin of :class:`services.tracker.service.Tracker` (which holds the state); like it, every
handler returns what to publish and reads the time from the injected clock.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable

from services.tracker.handover import keep_handover, seq_of
from services.tracker.membership import Membership
from services.tracker.outgoing import Outgoing
from services.tracker.ownership import STALL_GRACE_S, members_changed
from services.tracker.settings import Settings
from services.tracker.tracking import Backlog
from services.tracker.workers import Workers
from shared.keys import KeySpace

log = logging.getLogger("aislesight.tracker")
Out = list[Outgoing]


class Peers:
    """Handlers of other trackers' messages and tokens (state: see ``Tracker``)."""

    settings: Settings
    keys: KeySpace
    ns: str | None
    clock: Callable[[], float]
    counters: Counter[str]
    membership: Membership
    workers: Workers
    backlog: Backlog
    settled_at: float
    pinned: dict[str, set[str]]
    prefill_due: bool
    prefill_asked: bool

    def release(self, worker: str, out: Out) -> None:
        raise NotImplementedError

    def let_go(self, worker: str) -> bytes | None:
        raise NotImplementedError

    def expire(self, worker: str, reason: str, now: float, out: Out) -> None:
        raise NotImplementedError

    def keep_pose(self, worker: str, key: str, payload: bytes) -> None:
        raise NotImplementedError

    def take_over_due(self, now: float) -> Out:
        raise NotImplementedError

    # --- estimates and hand-overs ---------------------------------------------------------
    def on_intent(self, key: str, put: bool, payload: bytes, same_pool: bool) -> None:
        """An estimate published by another tracker: keep it for a take-over."""
        worker = self.keys.worker_of(key, "intent", self.ns)
        if worker is None or not put or not same_pool:
            return
        if self.workers.is_tracked(worker):
            # another tracker published for a worker tracked here: its view of the members
            # lags ours (counted), or it has gone further than we have (below)
            self.counters["foreign_intents_for_tracked"] += 1
            if not self.stale_if_behind(worker, payload):
                return
        self.workers.keep(worker, self.clock()).intents.append(payload)

    def stale_if_behind(self, worker: str, payload: bytes) -> bool:
        """Drop this tracker's track of ``worker`` when another tracker published a later
        ``seq`` for it (this one was stopped or cut off meanwhile and its state is stale); the
        next pose takes the worker over from the newer state. True if the track was dropped."""
        theirs = seq_of(payload)
        slot = self.workers.slot(worker)
        if theirs is None or theirs <= (0 if slot is None else slot.seq):
            return False
        self.let_go(worker)  # ours kept; the newer state is appended after it
        self.counters["tracks_found_stale"] += 1
        log.warning("dropped the stale track of %s (another tracker is at seq %d)", worker, theirs)
        return True

    def on_handover(self, key: str, put: bool, payload: bytes, same_pool: bool) -> None:
        """Another tracker let a worker go: keep its state for the take-over."""
        worker = self.keys.worker_of(key, "handover", self.ns)
        if worker is None or not put or not same_pool:
            return
        if self.workers.is_tracked(worker) and not self.stale_if_behind(worker, payload):
            return
        if not keep_handover(self.workers.keep(worker, self.clock()), payload):
            self.counters["handovers_older_than_kept"] += 1

    def on_expired(self, key: str, same_pool: bool) -> None:
        """Another tracker expired a worker: forget its estimates (a new track starts)."""
        worker = self.keys.worker_of(key, "expired", self.ns)
        if worker is not None and not self.workers.is_tracked(worker) and same_pool:
            self.workers.forget(worker)

    # --- asking the live trackers for their estimates -------------------------------------
    def prefill_started(self) -> None:
        """The wiring asked the live trackers for their workers' estimates."""
        self.prefill_due, self.prefill_asked = False, True

    def on_prefill_reply(self, key: str, payload: bytes, same_pool: bool) -> None:
        """One estimate a live tracker answered with: keep it for a take-over."""
        worker = self.keys.worker_of(key, "intent", self.ns)
        if worker is None or not same_pool:
            return
        if self.workers.is_tracked(worker) and not self.stale_if_behind(worker, payload):
            return
        self.workers.keep(worker, self.clock()).intents.append(payload)

    def on_prefill_done(self) -> Out:
        """Every live tracker answered (or the query timed out): the workers this tracker
        owns among those it now keeps estimates of are taken over once the members settled
        (as if the members changed now), and take-overs go on."""
        self.prefill_asked = False
        w = self.workers
        moves = members_changed(self.membership.owns, (), (), w.kept(), ())
        for worker in moves.acquire:
            if not w.is_acquiring(worker):
                w.acquire(worker, self.settled_at)
        return self.take_over_due(self.clock())

    # --- tokens ---------------------------------------------------------------------------
    def on_member(self, key: str, put: bool) -> Out:
        """A tracker's liveliness token appeared or disappeared."""
        out: Out = []
        parsed = self.keys.tracker_member_of(key)
        if parsed is None or parsed[0] != self.settings.pool:
            return out
        m, instance = self.membership, parsed[1]
        if not (m.join(instance) if put else m.leave(instance)):
            return out
        self.settled_at = self.clock() + self.settings.handover_grace_s
        log.info("trackers now %s", sorted(m.members))
        w = self.workers
        moves = members_changed(
            m.owns, w.tracked(), self.backlog.workers(), w.kept(), w.acquiring()
        )
        for worker in moves.release:
            self.release(worker, out)
        for worker in moves.unhold:
            self.unhold(worker)
        for worker in moves.acquire:
            w.acquire(worker, self.settled_at)
        for worker in moves.unacquire:
            w.unacquire(worker)
        return out

    def unhold(self, worker: str) -> None:
        """Move a worker's held poses to its buffer (it now belongs to another tracker)."""
        for item in self.backlog.take(worker):
            self.keep_pose(worker, item.key, item.payload)

    def on_pinned(self, key: str, put: bool) -> None:
        """A pinned tracker's token appeared or disappeared: the layouts pinned trackers serve."""
        parsed = self.keys.pinned_tracker_of(key)
        if parsed is None:
            return
        layout_id, instance = parsed
        live = self.pinned.setdefault(layout_id, set())
        if put:
            live.add(instance)
        else:
            live.discard(instance)

    def on_alive(self, key: str, put: bool) -> Out:
        """A worker's ``alive`` token disappeared: the worker has gone."""
        out: Out = []
        worker = self.keys.worker_of(key, "alive")
        if worker is None or put:
            return out
        if self.workers.is_tracked(worker):
            self.expire(worker, "gone", self.clock(), out)
        else:
            self.workers.forget(worker)
        return out

    def on_stall(self, stalled_s: float, now: float) -> None:
        """The loop did not run for ``stalled_s`` (the process was stopped or starved): the
        router may have expired this session, and other trackers may have taken its workers
        over and gone on. Let every track go, without a hand-over (the state may be stale), and
        take each worker over again once the session is back: from the newest state the live
        trackers hold (asked again) or, if nobody went on, from this tracker's own exact state
        (kept, not published: with every pose it processed, also those before a first
        estimate)."""
        log.warning("the loop stalled for %.1f s: re-taking every worker over", stalled_s)
        self.counters["stalls"] += 1
        for worker in self.workers.tracked():
            self.let_go(worker)
            self.workers.acquire(worker, now + STALL_GRACE_S)
        self.settled_at = now + STALL_GRACE_S
        self.prefill_due = True
