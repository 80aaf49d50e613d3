"""Asking the live trackers for their workers' estimates never blocks the serving thread: the
query's replies come through zenoh's callback, and take-overs wait for the last one (real
zenoh sessions on loopback)."""

from __future__ import annotations

import json
import queue

import pytest
import zenoh

from services.tracker.app import PREFILL_DONE, TrackerService
from services.tracker.settings import load_settings
from tests.integration.support import client


def test_the_question_returns_before_any_answer_and_the_answer_is_kept(endpoint: str) -> None:
    settings = load_settings(["--zenoh-connect", endpoint, "--instance", "t-new"], {})
    keys = settings.keys
    other, mine = client(endpoint), client(endpoint)
    try:
        # another tracker of the pool that answers only when this test lets it
        held = other.declare_queryable(keys.all_intents(), zenoh.handlers.FifoChannel(8))
        svc = TrackerService(mine, settings)
        t = svc.tracker
        svc.ask_live_trackers()  # returns at once: nothing has answered yet
        assert t.prefill_asked and t.take_over_due(0.0) == []
        query = held.recv()  # the question reached the other tracker, after ask returned
        estimate = json.dumps({"seq": 41, "worker_id": "w9"}).encode()
        query.reply(keys.worker_intent("w9"), estimate, attachment=b"active")
        query.drop()  # type: ignore[no-untyped-call]
        items = [svc.prefill_replies.get(timeout=20.0)]
        while items[-1] is not PREFILL_DONE:
            items.append(svc.prefill_replies.get(timeout=20.0))
        assert items[0] == (keys.worker_intent("w9"), estimate, True) and len(items) == 2
        for item in items:
            svc.prefill_replies.put(item)
        assert svc.drain_prefill() and not t.prefill_asked
        buf = t.workers.buffer("w9")
        assert buf is not None and list(buf.intents) == [estimate]
        with pytest.raises(queue.Empty):
            svc.prefill_replies.get_nowait()
        held.undeclare()
    finally:
        mine.close()  # type: ignore[no-untyped-call]
        other.close()  # type: ignore[no-untyped-call]
