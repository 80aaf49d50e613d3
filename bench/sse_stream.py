"""The gateway's Server-Sent Events as the benchmarks read them: one stream over a raw socket,
whole frames as they arrive, and the ``id: {worker}:{seq}`` of each estimate."""

from __future__ import annotations

import asyncio
import re
from collections.abc import AsyncIterator, Callable

SSE_ID = re.compile(rb"\nid: ([^\n:]+):(\d+)\n")
"""An estimate's ``id`` line: groups worker id and ``seq`` (bytes)."""


async def open_events(port: int) -> tuple[asyncio.StreamReader, asyncio.StreamWriter]:
    """``GET /api/v1/events`` on 127.0.0.1:``port``; returns once the response headers are in."""
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    writer.write(b"GET /api/v1/events HTTP/1.1\r\nHost: bench\r\n\r\n")
    await reader.readuntil(b"\r\n\r\n")
    return reader, writer


async def frames(
    reader: asyncio.StreamReader, poll_s: float, keep_going: Callable[[], bool]
) -> AsyncIterator[bytes]:
    """Whole frames as they arrive (all those of one read joined, each ending in a blank
    line), while ``keep_going()`` holds (asked at least every ``poll_s`` seconds) and until
    the stream ends."""
    carry = b""
    while keep_going():
        try:
            chunk = await asyncio.wait_for(reader.read(1 << 20), poll_s)
        except TimeoutError:
            continue
        if not chunk:
            return
        data = carry + chunk
        cut = data.rfind(b"\n\n")
        if cut < 0:
            carry = data
            continue
        yield data[: cut + 2]
        carry = data[cut + 2 :]
