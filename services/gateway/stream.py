"""``GET /api/v1/events``: the live events as Server-Sent Events.

Each event is one frame of the gateway's :class:`~services.gateway.events.EventLog`:
``event: intent`` (``id: {worker_id}:{seq}``, data an ``IntentEstimate``), ``event: rejected``
(a ``Rejection``), ``event: expired`` (a ``WorkerExpired``), ``event: layout`` (a
``LayoutEvent``), and ``event: reset`` when a client asked to resume from an event the gateway
no longer holds (refetch the snapshot). Frames that arrived together are sent in one write;
``: ping`` comments keep idle connections open. A client that falls further behind than the
log holds gets ``event: dropped`` and is disconnected (counted).
"""

from __future__ import annotations

import asyncio
import json
import re
from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import APIRouter, Header, Query
from fastapi.sse import EventSourceResponse, format_sse_event

from services.gateway.api import Context
from services.gateway.errors import responses
from services.gateway.events import Behind, Notifier
from services.gateway.metrics import GatewayMetrics
from services.gateway.security import READ
from shared.keys import ID_PATTERN

LAST_ID = re.compile(r"^(.{1,128}):([0-9]{1,18})$")  # the id part is checked by resume_index
READ_LIMIT = 4096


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
        return EventSourceResponse(
            frames(ctx, notifier[0], metrics, cursor, worker, reset),
            headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
        )

    return router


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
