"""The REST resources under ``/api/v1``: workers, layouts, services (the live event stream is
in :mod:`services.gateway.stream`). Reads come from the in-memory state; writes go to the
policy cache over zenoh, exactly as any zenoh client would send them."""

from __future__ import annotations

import asyncio
import json
import time
from dataclasses import dataclass
from typing import Annotated, Literal

from fastapi import APIRouter, Path, Query, Response

from services.gateway import links
from services.gateway.errors import ApiError, responses
from services.gateway.ingest import Ingest
from services.gateway.models import (
    ActiveRequest,
    LayoutDocument,
    LayoutEntry,
    LayoutList,
    LayoutRegistration,
    Registered,
    ServiceInstance,
    ServiceList,
    WorkerHistory,
    WorkerPage,
    WorkerSummary,
)
from services.gateway.security import READ, WRITE, ApiKeys
from services.gateway.settings import GatewaySettings
from services.gateway.state import GatewayState, WorkerEntry
from shared.keys import ACTIVE, ID_PATTERN, check_id
from shared.layout_file import layout_from_doc
from shared.wire import (
    ActiveLayout,
    ErrorReply,
    IntentEstimate,
    PolicyStatus,
    WireError,
    decode,
    encode,
)

JSON = "application/json"
WorkerId = Annotated[str, Path(pattern=ID_PATTERN, description="a worker id")]
LayoutId = Annotated[str, Path(pattern=ID_PATTERN, description="a layout id")]
POLL_S = 0.02
PAGE_SCAN = 512
"""Workers looked at per step of a filtered listing (the loop yields between steps)."""


@dataclass(frozen=True)
class Context:
    """What the routes work with (built by the app factory)."""

    settings: GatewaySettings
    state: GatewayState
    ingest: Ingest
    api_keys: ApiKeys


def summary(entry: WorkerEntry, now_s: float, stale_after_s: float) -> WorkerSummary:
    """The short form of a worker's newest estimate."""
    e = entry.latest
    age = max(0.0, now_s - entry.received_s)
    return WorkerSummary(
        worker_id=e.worker_id, layout_id=e.layout_id, seq=e.seq, step=e.step, t_s=e.t_s,
        detected_t_s=e.detected_t_s, cell=e.cell, heading=e.heading, action=e.action,
        most_likely=e.most_likely, probabilities=e.probabilities, stale=age > stale_after_s,
        age_s=age,
    )  # fmt: skip


CURSOR_PATTERN = r"^([0-9a-f]{2}){1,128}$"


def encode_cursor(worker_id: str) -> str:
    """An opaque cursor: the last worker id of a page, hex of its UTF-8 bytes."""
    return worker_id.encode().hex()


def decode_cursor(cursor: str) -> bytes:
    """What a cursor continues after (pages are ordered by the ids' UTF-8 bytes).

    Raises:
        ApiError: 422 ``invalid_cursor`` (the route's pattern already refuses most).
    """
    try:
        return bytes.fromhex(cursor)
    except ValueError:
        raise ApiError(422, "invalid_cursor", f"cursor {cursor[:64]!r} is not one this "
                       "gateway gave out") from None  # fmt: skip


def build_router(ctx: Context) -> APIRouter:
    """Every ``/api/v1`` route except the event stream."""
    router = APIRouter(prefix="/api/v1")
    # reads declare (and check) the bearer scheme only when they need a key
    read, write = (READ if ctx.settings.read_requires_key else []), WRITE
    st, settings = ctx.state, ctx.settings

    # --- workers ------------------------------------------------------------------------
    @router.get(
        "/workers", response_model=WorkerPage, dependencies=read, tags=["workers"],
        responses={**responses(401, 422), **links.WORKERS},
        summary="Every known worker, newest estimate in short",
    )  # fmt: skip
    async def list_workers(
        goal: Annotated[str | None, Query(max_length=128, description="most likely goal")] = None,
        state: Annotated[Literal["irrational", "unknown"] | None, Query()] = None,
        stale: Annotated[bool | None, Query()] = None,
        limit: Annotated[int, Query(ge=1, le=1000)] = 100,
        cursor: Annotated[
            str | None, Query(pattern=CURSOR_PATTERN, description="`next` of the previous page")
        ] = None,
    ) -> WorkerPage:
        after = decode_cursor(cursor) if cursor else None
        now = time.monotonic()
        wanted = goal if goal is not None else state
        page: list[WorkerSummary] = []
        next_cursor = None
        while len(page) <= limit:
            chunk = st.workers_after(after, PAGE_SCAN)
            for entry in chunk:
                item = summary(entry, now, settings.stale_after_s)
                after = item.worker_id.encode()
                if wanted is not None and item.most_likely != wanted:
                    continue
                if stale is not None and item.stale != stale:
                    continue
                if len(page) == limit:
                    next_cursor = encode_cursor(page[-1].worker_id)
                    break
                page.append(item)
            if next_cursor is not None or len(chunk) < PAGE_SCAN:
                break
            await asyncio.sleep(0)  # a long filtered scan lets other requests in
        return WorkerPage(workers=page, next=next_cursor)

    @router.get(
        "/workers/{worker_id}", response_model=IntentEstimate, dependencies=read,
        tags=["workers"], responses={**responses(401, 404, 422), **links.WORKER},
        summary="The worker's latest estimate, as the tracker published it",
    )  # fmt: skip
    async def get_worker(worker_id: WorkerId) -> Response:
        entry = st.worker(worker_id)
        if entry is None:
            raise ApiError(404, "unknown_worker", f"no estimate of worker {worker_id!r}")
        return Response(entry.latest_json, media_type=JSON)

    @router.get(
        "/workers/{worker_id}/history", response_model=WorkerHistory, dependencies=read,
        tags=["workers"], responses=responses(401, 404, 422),
        summary="The worker's recent estimates, oldest first",
    )  # fmt: skip
    async def get_history(
        worker_id: WorkerId, limit: Annotated[int, Query(ge=1, le=10_000)] = 64
    ) -> Response:
        found = st.history(worker_id, limit)
        if found is None:
            raise ApiError(404, "unknown_worker", f"no estimate of worker {worker_id!r}")
        head = b'{"worker_id":' + encode_json_str(worker_id) + b',"estimates":['
        return Response(head + b",".join(found) + b"]}", media_type=JSON)

    # --- layouts ------------------------------------------------------------------------
    @router.get(
        "/layouts", response_model=LayoutList, dependencies=read, tags=["layouts"],
        responses={**responses(401), **links.LAYOUTS},
        summary="Layouts the policy cache announced",
    )  # fmt: skip
    async def list_layouts() -> LayoutList:
        active = st.active
        entries = [
            LayoutEntry(layout_id=lid, active=lid == active, status=status)
            for lid, status in sorted(st.layouts().items())
        ]
        if active is not None and active not in st.layouts():
            entries.insert(0, LayoutEntry(layout_id=active, active=True))
        return LayoutList(active=active, layouts=entries)

    @router.get(
        "/layouts/active", response_model=ActiveLayout, dependencies=read, tags=["layouts"],
        responses={**responses(401, 404), **links.ACTIVE}, summary="The active layout",
    )  # fmt: skip
    async def get_active() -> ActiveLayout:
        if st.active is None:
            raise ApiError(404, "no_active_layout", "no active layout has been announced yet")
        return ActiveLayout(layout_id=st.active)

    @router.put(
        "/layouts/active", response_model=ActiveLayout, dependencies=write, tags=["layouts"],
        responses={**responses(401, 403, 404, 422, 503, 504), **links.ACTIVE},
        summary="Activate a registered layout (answered once the policy cache announced it)",
    )  # fmt: skip
    async def put_active(body: ActiveRequest) -> ActiveLayout:
        check_cache(ctx)
        if body.layout_id == ACTIVE:
            raise ApiError(422, "invalid_layout_id", f"{ACTIVE!r} is not a layout id")
        if st.layout_status(body.layout_id) is None:
            await fetch_document(ctx, body.layout_id)  # 404 unless the cache knows it
        await send(
            ctx, ctx.ingest.keys.layouts_active(), encode(ActiveLayout(layout_id=body.layout_id))
        )
        deadline = time.monotonic() + settings.request_timeout_s
        while st.active != body.layout_id:
            if time.monotonic() > deadline:
                raise ApiError(504, "timeout", "the policy cache did not announce the layout "
                               f"within {settings.request_timeout_s} s")  # fmt: skip
            await asyncio.sleep(POLL_S)
        return ActiveLayout(layout_id=body.layout_id)

    @router.get(
        "/layouts/{layout_id}", response_model=LayoutDocument, dependencies=read, tags=["layouts"],
        responses=responses(401, 404, 422, 502, 503), summary="A registered layout document",
    )  # fmt: skip
    async def get_layout(layout_id: LayoutId) -> Response:
        return Response(await fetch_document(ctx, layout_id), media_type=JSON)

    @router.get(
        "/layouts/{layout_id}/status", response_model=PolicyStatus, dependencies=read,
        tags=["layouts"], responses=responses(401, 404, 422),
        summary="The build state and progress of a layout's tables",
    )  # fmt: skip
    async def get_status(layout_id: LayoutId) -> PolicyStatus:
        status = st.layout_status(layout_id)
        if status is None:
            raise ApiError(404, "unknown_layout", f"no status of layout {layout_id!r}")
        return status

    @router.post(
        "/layouts", response_model=Registered, status_code=202, dependencies=write,
        tags=["layouts"], responses={**responses(401, 403, 413, 422, 503), **links.REGISTERED},
        summary="Register (or replace) a layout; the policy cache builds its tables",
    )  # fmt: skip
    async def post_layout(
        doc: LayoutRegistration,
        layout_id: Annotated[
            str | None, Query(pattern=ID_PATTERN, description="default: the document's name")
        ] = None,
    ) -> Registered:
        lid = layout_id or doc.name
        try:
            check_id(lid, "layout id")
            if lid == ACTIVE:
                raise ValueError(f"{ACTIVE!r} is reserved and cannot be a layout id")
        except ValueError as exc:
            raise ApiError(422, "invalid_layout_id", str(exc)) from None
        try:
            layout_from_doc(doc)
        except ValueError as exc:
            raise ApiError(422, "invalid_layout", str(exc)) from None
        check_cache(ctx)
        seen = st.status_seen[lid]
        refused = len(st.site_rejections)
        key = ctx.ingest.keys.layout(lid)
        await send(ctx, key, doc.model_dump_json(exclude_unset=True).encode())
        deadline = time.monotonic() + settings.request_timeout_s
        while time.monotonic() < deadline:
            if st.status_seen[lid] > seen:
                return Registered(layout_id=lid, status=st.layout_status(lid))
            for rej in list(st.site_rejections)[refused:]:
                if rej.key == key:
                    raise ApiError(422, rej.code, rej.message)
            await asyncio.sleep(POLL_S)
        return Registered(layout_id=lid, status=None)

    # --- services -----------------------------------------------------------------------
    @router.get(
        "/services", response_model=ServiceList, dependencies=read, tags=["services"],
        responses=responses(401), summary="Live service instances and their last stats",
    )  # fmt: skip
    async def list_services() -> ServiceList:
        now = time.monotonic()
        return ServiceList(
            services=[
                ServiceInstance(
                    service=e.service,
                    instance=e.instance,
                    stats=e.stats,
                    stats_age_s=None if e.stats_received_s is None else now - e.stats_received_s,
                )
                for e in st.live_services()
            ]
        )

    return router


def encode_json_str(value: str) -> bytes:
    return json.dumps(value).encode()


def check_cache(ctx: Context) -> None:
    """Raise 503 unless zenoh is connected and a policy cache is alive."""
    if ctx.ingest.session is None or not ctx.state.zenoh_connected:
        raise ApiError(503, "zenoh_unavailable", "the gateway is not connected to a router")
    if not ctx.state.service_alive("policy-cache"):
        raise ApiError(503, "no_policy_cache", "no policy cache is alive")


async def send(ctx: Context, key: str, body: bytes) -> None:
    try:
        await asyncio.to_thread(ctx.ingest.put, key, body)
    except ConnectionError as exc:
        raise ApiError(503, "zenoh_unavailable", str(exc)) from None


async def fetch_document(ctx: Context, layout_id: str) -> bytes:
    """The registered document of ``layout_id``, asked of the policy cache.

    Raises:
        ApiError: 404 for a layout the cache does not know, 503 when nobody answered.
    """
    try:
        found = await asyncio.to_thread(
            ctx.ingest.get, ctx.ingest.keys.layout(layout_id), ctx.settings.request_timeout_s
        )
    except ConnectionError as exc:
        raise ApiError(503, "zenoh_unavailable", str(exc)) from None
    except ValueError as exc:
        raise ApiError(422, "invalid_layout_id", str(exc)) from None
    if found is None:
        raise ApiError(503, "no_policy_cache", "no policy cache answered")
    ok, payload = found
    if ok:
        return payload
    try:
        err = decode(ErrorReply, payload)
    except WireError:
        raise ApiError(502, "bad_reply", "the policy cache's answer did not decode") from None
    if err.code in ("unknown_layout", "failed", "invalid_layout"):
        raise ApiError(404, err.code, err.message)
    raise ApiError(502, err.code, err.message)
