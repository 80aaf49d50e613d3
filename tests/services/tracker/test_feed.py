"""The poses' channel read on a thread of its own (``Feed``): a real zenoh subscriber on
loopback, and a handler whose deliveries the test controls for the bounds."""

from __future__ import annotations

import json
import queue
import threading
from collections.abc import Iterator

import pytest
import zenoh

from services.tracker.channels import Feed
from tests.integration.support import client, free_port, wait_until


@pytest.fixture
def endpoint() -> Iterator[str]:
    ep = f"tcp/127.0.0.1:{free_port()}"
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("router"))
    conf.insert_json5("listen/endpoints", json.dumps([ep]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    router = zenoh.open(conf)
    try:
        yield ep
    finally:
        router.close()  # type: ignore[no-untyped-call]


def test_a_put_wakes_a_waiting_loop_and_every_sample_comes_in_order(endpoint: str) -> None:
    pub, sub_session = client(endpoint), client(endpoint)
    try:
        sub = sub_session.declare_subscriber("feed/**", zenoh.handlers.FifoChannel(64))
        feed = Feed(sub.handler, 64)
        feed.start()
        assert feed.wait(0.01) is False and feed.try_recv() is None  # nothing yet
        woke = threading.Event()
        threading.Thread(target=lambda: feed.wait(30.0) and woke.set()).start()
        wait_until("the subscriber to be known", lambda: pub.put("feed/w0", b"0") or woke.wait(0.2))
        got = []
        while (sample := feed.try_recv()) is not None:
            got.append(sample.payload.to_bytes())
        assert got and all(g == b"0" for g in got)
        for i in range(1, 200):
            pub.put(f"feed/w{i % 3}", str(i).encode())

        def take() -> bool:
            while (sample := feed.try_recv()) is not None:
                got.append(sample.payload.to_bytes())
            return got[-1] == b"199"

        wait_until("every sample", take)
        numbers = [int(g) for g in got if g != b"0"]
        assert numbers == list(range(1, 200)) and feed.depth() == 0
        sub.undeclare()  # closes the handler: the thread ends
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


def test_one_batch_of_at_most_a_capacity_at_a_time_and_whole_ones_are_counted_full() -> None:
    handler = Handler()
    for i in range(10):
        handler.q.put(i)
    feed = Feed(handler, 4)
    feed.start()
    # the thread hands over one capacity, and takes no more until the loop has taken it
    wait_until("a capacity handed over", lambda: feed.depth() == 4)
    assert handler.q.qsize() == 6 and feed.full == 1  # the batch took a whole capacity
    got = [feed.try_recv()]
    wait_until("the next batch", lambda: handler.q.qsize() == 2)
    assert feed.depth() == 3 + 4 and feed.full == 2
    got += [feed.try_recv() for _ in range(7)]
    wait_until("the rest", lambda: feed.depth() == 2)
    got += [feed.try_recv(), feed.try_recv(), feed.try_recv()]
    assert got == [*range(10), None] and feed.full == 2
    handler.q.put(None)
    feed.close()
    assert not feed._thread.is_alive()
    with pytest.raises(ValueError):
        Feed(handler, 0)


def test_closing_releases_a_thread_waiting_for_the_loop() -> None:
    handler = Handler()
    for i in range(6):
        handler.q.put(i)
    feed = Feed(handler, 3)
    feed.start()
    wait_until("a capacity handed over", lambda: feed.depth() == 3)
    feed.close()  # the thread waits for the loop to take the batch: closing ends it
    assert not feed._thread.is_alive() and feed.depth() == 3 and handler.q.qsize() == 3
