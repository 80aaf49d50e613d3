"""The SSE frame log: a bounded ring read with cursors, filtered per worker."""

from __future__ import annotations

import asyncio

import pytest

from services.gateway.events import Behind, EventLog, Notifier, sse_frame


def test_frames_are_read_in_order_from_a_cursor() -> None:
    log = EventLog(8)
    for i in range(5):
        log.append("w1" if i % 2 else "w2", sse_frame("intent", b'{"i":%d}' % i, f"w:{i}"))
    frames, cursor = log.read(2)
    assert cursor == 5
    assert [f.split(b"\n")[1] for f in frames] == [b'data: {"i":2}', b'data: {"i":3}',
                                                   b'data: {"i":4}']  # fmt: skip
    assert log.read(cursor) == ([], 5)


def test_a_worker_filter_keeps_its_events_and_the_site_wide_ones() -> None:
    log = EventLog(8)
    log.append("w1", b"a")
    log.append("w2", b"b")
    log.append(None, b"layout")
    log.append("w1", b"c")
    assert log.read(0, "w1") == ([b"a", b"layout", b"c"], 4)


def test_the_ring_wraps_and_a_cursor_that_fell_out_is_behind() -> None:
    log = EventLog(4)
    for i in range(10):
        log.append(None, str(i).encode())
    assert log.first_index == 6
    assert log.read(6) == ([b"6", b"7", b"8", b"9"], 10)
    assert log.read(8, limit=1) == ([b"8"], 9)
    with pytest.raises(Behind):
        log.read(5)


def test_a_frame_with_line_breaks_stays_one_event() -> None:
    frame = sse_frame("intent", b'{"a":\n1}', "w1:1")
    assert frame.endswith(b"\n\n") and frame.count(b"\n\n") == 1
    assert b'data: {"a":\ndata: 1}' in frame
    assert b"id: w1:1\n" in frame and frame.startswith(b"event: intent\n")


def test_the_notifier_wakes_a_waiter_that_took_its_future_before_the_event() -> None:
    async def scenario() -> tuple[bool, bool]:
        notifier = Notifier(asyncio.get_running_loop())
        future = notifier.current()
        notifier.notify()  # before the wait starts: must not be missed
        woke = await notifier.wait(future, 1.0)
        idle = await notifier.wait(notifier.current(), 0.01)
        return woke, idle

    assert asyncio.run(scenario()) == (True, False)


@pytest.mark.parametrize("event_id", [None, "w1:7"])
def test_the_direct_frame_is_what_fastapis_encoder_writes(event_id: str | None) -> None:
    from fastapi.sse import format_sse_event

    data = '{"worker_id":"w1","probabilities":{"G1":0.5}}'
    expected = format_sse_event(data_str=data, event="intent", id=event_id)
    assert sse_frame("intent", data.encode(), event_id) == expected
