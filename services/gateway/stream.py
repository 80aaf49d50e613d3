"""``GET /api/v1/events``: the live events as Server-Sent Events.

Each event is one frame of the gateway's :class:`~services.gateway.events.EventLog`:
``event: intent`` (``id: {worker_id}:{seq}``, data an ``IntentEstimate``), ``event: rejected``
(a ``Rejection``), ``event: expired`` (a ``WorkerExpired``), ``event: layout`` (a
``LayoutEvent``), and ``event: reset`` when a client asked to resume from an event the gateway
no longer holds (refetch the snapshot). Frames that arrived together are sent in one write;
``: ping`` comments keep idle connections open. A client that falls further behind than the
log holds gets ``event: dropped`` and is disconnected (counted); so is one that takes no
write for ``sse_write_timeout_s`` (it stopped reading: a write that cannot complete blocks, so
the stream would never notice it is behind): its connection is aborted
(:class:`BoundedEventSourceResponse`) and counted as dropped and as a write timeout.
"""

from __future__ import annotations

import asyncio
import json
import re
from collections.abc import AsyncIterator, Callable
from typing import Annotated

from fastapi import APIRouter, Header, Query
from fastapi.sse import EventSourceResponse, format_sse_event
from starlette.types import Message, Receive, Scope, Send

from services.gateway.api import Context
from services.gateway.errors import responses
from services.gateway.events import Behind, Notifier
from services.gateway.metrics import GatewayMetrics
from services.gateway.security import READ
from shared.keys import ID_PATTERN

LAST_ID = re.compile(r"^(.{1,128}):([0-9]{1,18})$")  # the id part is checked by resume_index
READ_LIMIT = 4096
ABORT = "aislesight.abort"
"""The scope extension holding the server connection's ``abort()`` (see :func:`with_abort`)."""


class WriteTimeout(Exception):
    """A write to an SSE client did not complete within the write timeout."""


def with_abort(scope: Scope, send: Send) -> Scope:
    """``scope`` with the connection's ``abort`` under ``extensions[ABORT]`` where the server
    gives one: uvicorn's ``send`` is a method of the request cycle, whose ``transport`` is the
    connection's asyncio transport. Closing a transport waits for its buffer to drain, which
    a client that stops reading never lets happen; aborting does not. Called on the server's own
    ``send``, before any middleware wraps it."""
    transport = getattr(getattr(send, "__self__", None), "transport", None)
    abort = getattr(transport, "abort", None)
    if scope["type"] != "http" or not callable(abort):
        return scope
    return {**scope, "extensions": {**(scope.get("extensions") or {}), ABORT: abort}}


class BoundedEventSourceResponse(EventSourceResponse):
    """An event stream each of whose writes must complete within ``write_timeout_s``;
    otherwise the stream ends, ``on_timeout`` is called and the connection is aborted (where
    the server gives a way, :func:`with_abort`; else the response just ends unfinished)."""

    def __init__(
        self,
        content: AsyncIterator[bytes],
        *,
        write_timeout_s: float,
        on_timeout: Callable[[], None],
        headers: dict[str, str] | None = None,
    ) -> None:
        super().__init__(content, headers=headers)
        self.write_timeout_s = write_timeout_s
        self.on_timeout = on_timeout

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        async def bounded(message: Message) -> None:
            try:
                await asyncio.wait_for(send(message), self.write_timeout_s)
            except TimeoutError:
                raise WriteTimeout from None

        try:
            await super().__call__(scope, receive, bounded)
        except WriteTimeout:
            self.on_timeout()
            abort = (scope.get("extensions") or {}).get(ABORT)
            if abort is not None:
                abort()
                await asyncio.sleep(0)  # the server sees the connection lost before the return
        finally:
            await self.body_iterator.aclose()  # type: ignore[attr-defined]


def start_cursor(ctx: Context, last_event_id: str | None) -> tuple[int, str | None]:
    """Where a client starts: after the event it names, else at the live end. The second
    value is why it cannot resume exactly (``None`` when it can, or asked nothing)."""
    log = ctx.state.log
    if not last_event_id:
        return log.next_index, None
    found = LAST_ID.match(last_event_id)
    if found is None:
        return log.next_index, f"Last-Event-ID {last_event_id[:64]!r} is not worker:seq"
    index = ctx.state.resume_index(found.group(1), int(found.group(2)))
    if index is None or index < log.first_index:
        return log.next_index, f"event {last_event_id!r} is no longer held"
    return index, None


def build_stream_router(
    ctx: Context, notifier: list[Notifier], metrics: GatewayMetrics
) -> APIRouter:
    """The event-stream route; ``notifier`` holds the loop's notifier once the app runs."""
    router = APIRouter(prefix="/api/v1")

    @router.get(
        "/events", dependencies=READ if ctx.settings.read_requires_key else [], tags=["events"],
        responses={
            200: {"content": {"text/event-stream": {"schema": {"type": "string"}}},
                  "description": "intent, rejected, expired, layout events"},
            **responses(401, 422),
        },
        summary="Live events (Server-Sent Events), resumable with Last-Event-ID",
    )  # fmt: skip
    async def events(
        worker: Annotated[str | None, Query(pattern=ID_PATTERN)] = None,
        last_event_id: Annotated[str | None, Header(alias="Last-Event-ID", max_length=512)] = None,
    ) -> EventSourceResponse:
        cursor, reset = start_cursor(ctx, last_event_id)
        return BoundedEventSourceResponse(
            frames(ctx, notifier[0], metrics, cursor, worker, reset),
            write_timeout_s=ctx.settings.sse_write_timeout_s,
            on_timeout=lambda: write_timed_out(ctx),
            headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
        )

    return router


def write_timed_out(ctx: Context) -> None:
    """Count a client dropped because a write to it did not complete in time."""
    ctx.state.counters["sse_clients_dropped"] += 1
    ctx.state.counters["sse_write_timeouts"] += 1


async def frames(
    ctx: Context,
    notifier: Notifier,
    metrics: GatewayMetrics,
    cursor: int,
    worker: str | None,
    reset: str | None,
) -> AsyncIterator[bytes]:
    """The bytes of one client's stream."""
    st, settings = ctx.state, ctx.settings
    metrics.sse_clients.inc()
    st.counters["sse_clients_total"] += 1
    try:
        yield format_sse_event(retry=settings.sse_retry_ms, comment="aislesight events")
        if reset is not None:
            yield format_sse_event(event="reset", data_str=json.dumps({"reason": reset}))
        while not st.closing:
            waiter = notifier.current()
            try:
                batch, cursor = st.log.read(cursor, worker, READ_LIMIT)
            except Behind:
                st.counters["sse_clients_dropped"] += 1
                reason = {"reason": f"fell more than {st.log.capacity} events behind"}
                yield format_sse_event(event="dropped", data_str=json.dumps(reason))
                return
            if batch:
                metrics.sse_events.inc(len(batch))
                yield b"".join(batch)
                if settings.sse_flush_s:
                    await asyncio.sleep(settings.sse_flush_s)
                continue
            if cursor < st.log.next_index:
                continue  # events of other workers only: read on
            if not await notifier.wait(waiter, settings.sse_ping_s):
                yield b": ping\n\n"
    finally:
        metrics.sse_clients.dec()
