"""The poses' channel, which the serving loop can wait on (``Feed``): a real zenoh subscriber
on loopback, and a handler whose deliveries the test controls."""

from __future__ import annotations

import queue
import threading

import pytest
import zenoh

from services.tracker.channels import Feed
from tests.integration.support import client, wait_until


def test_a_put_wakes_a_waiting_loop_and_every_sample_comes_in_order(endpoint: str) -> None:
    pub, sub_session = client(endpoint), client(endpoint)
    try:
        sub = sub_session.declare_subscriber("feed/**", zenoh.handlers.FifoChannel(64))
        feed = Feed(sub.handler, 64)
        feed.start()
        assert feed.wait(0.01) is False and feed.try_recv() is None  # nothing yet

        def publish() -> None:
            for i in range(200):
                pub.put(f"feed/w{i % 3}", str(i).encode())

        wait_until("the subscriber to be known", lambda: pub.put("feed/x", b"-1") or feed.wait(0.2))
        threading.Timer(0.1, publish).start()
        got: list[int] = []
        while len(got) < 200:
            sample = feed.try_recv()
            if sample is None:
                assert feed.wait(20.0), "a put wakes the wait"
                continue
            if str(sample.key_expr) != "feed/x":
                got.append(int(sample.payload.to_bytes()))
        assert got == list(range(200)) and feed.depth() == 0
        sub.undeclare()  # closes the handler: a thread blocked in recv ends
        feed.wait(0.01)
        feed.close()
        assert not feed._thread.is_alive()
    finally:
        pub.close()  # type: ignore[no-untyped-call]
        sub_session.close()  # type: ignore[no-untyped-call]


class Handler:
    """A handler fed by the test: ``None`` closes it (``recv`` then raises)."""

    def __init__(self) -> None:
        self.q: queue.SimpleQueue[int | None] = queue.SimpleQueue()

    def recv(self) -> int:
        item = self.q.get()
        if item is None:
            raise RuntimeError("channel is empty and closed")
        return item

    def try_recv(self) -> int | None:
        try:
            item = self.q.get_nowait()
        except queue.Empty:
            return None
        if item is None:
            self.q.put(None)
            return None
        return item


def test_the_waiting_thread_takes_one_item_and_gives_the_reading_back() -> None:
    handler = Handler()
    feed = Feed(handler, 4)
    feed.start()
    assert feed.wait(0.01) is False  # armed: the thread waits in recv
    assert feed.try_recv() is None  # and the loop leaves the handler alone meanwhile
    for i in range(10):
        handler.q.put(i)
    assert feed.wait(20.0) is True
    # the thread took the first, the loop refills behind it, a capacity at a time
    got = [feed.try_recv() for _ in range(11)]
    assert got == [*range(10), None]
    assert feed.full == 2  # two refills took a whole capacity (1-4 and 5-8)
    handler.q.put(None)
    feed.close()
    assert not feed._thread.is_alive()
    with pytest.raises(ValueError):
        Feed(handler, 0)


def test_closing_ends_a_thread_that_is_not_waiting() -> None:
    feed = Feed(Handler(), 3)
    feed.start()
    feed.close()
    assert not feed._thread.is_alive() and feed.depth() == 0
