"""The gateway's FastAPI app, built by :func:`create_app` from explicit settings: probes and
metrics at the root, resources under ``/api/v1``, the dashboard at ``/``. The zenoh session
lives in the app's lifespan (opened on the ingest thread, closed on shutdown)."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI, Response
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest
from starlette.types import Receive, Scope, Send

from services.gateway import errors
from services.gateway.api import Context, build_router
from services.gateway.errors import BodyLimitMiddleware, error_response
from services.gateway.events import Notifier
from services.gateway.ingest import Ingest
from services.gateway.metrics import GatewayMetrics, HttpMetricsMiddleware
from services.gateway.models import Health, Readiness
from services.gateway.security import ApiKeys
from services.gateway.settings import GatewaySettings
from services.gateway.state import GatewayState
from services.gateway.stream import build_stream_router, with_abort
from services.session import default_instance

log = logging.getLogger("aislesight.gateway")
STATIC = Path(__file__).resolve().parent / "static"
DESCRIPTION = """Intent estimates of every worker on the floor, for warehouse software that does
not speak zenoh: REST queries, live Server-Sent Events, Prometheus metrics and a dashboard.
Payloads passed on from zenoh are those of the zenoh contract (`docs/contract.md`)."""


def readiness(ctx: Context) -> Readiness:
    """Ready when zenoh is connected, a policy cache is alive and the active layout's tables
    are ready; otherwise the first reason why not."""
    st = ctx.state
    active = st.active
    status = None if active is None else st.layout_status(active)
    checks = {
        "zenoh": st.zenoh_connected,
        "policy_cache": st.service_alive("policy-cache"),
        "tables": status is not None and status.state == "ready",
    }
    if not checks["zenoh"]:
        reason = "not connected to a zenoh router"
    elif not checks["policy_cache"]:
        reason = "no policy cache is alive"
    elif active is None:
        reason = "no active layout has been announced"
    elif status is None:
        reason = f"no build status of the active layout {active!r} yet"
    elif status.state == "building":
        reason = (
            f"the tables of layout {active!r} are building "
            f"({status.phase or 'queued'} {status.progress:.0%})"
        )
    elif status.state == "failed":
        reason = f"the tables of layout {active!r} failed to build: {status.message}"
    else:
        reason = ""
    return Readiness(ready=all(checks.values()), reason=reason, checks=checks, active_layout=active)


class Gateway(FastAPI):
    """The FastAPI app, given the server's ``send`` before any middleware wraps it, so that
    an event stream can abort a connection that stopped reading (:func:`with_abort`)."""

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        await super().__call__(with_abort(scope, send), receive, send)


def create_app(settings: GatewaySettings) -> FastAPI:
    """A gateway app: nothing is opened until its lifespan starts."""
    instance = settings.instance or default_instance()
    state = GatewayState(settings.history, settings.max_workers, settings.sse_buffer)
    metrics = GatewayMetrics(state)
    notifier: list[Notifier] = []

    def notify() -> None:
        if notifier:
            notifier[0].notify()

    ingest = Ingest(settings, state, instance, notify, metrics.estimate_age.observe)
    read_keys, write_keys = settings.api_keys()
    ctx = Context(
        settings, state, ingest, ApiKeys(read_keys, write_keys, settings.read_requires_key)
    )

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        notifier.append(Notifier(asyncio.get_running_loop()))
        ingest.start()
        log.info("gateway %s up; zenoh %s", instance, ", ".join(settings.zenoh_connect))
        try:
            yield
        finally:
            await asyncio.to_thread(ingest.close)
            log.info("gateway stopped")

    app = Gateway(
        title="aislesight gateway",
        version="1",
        description=DESCRIPTION,
        lifespan=lifespan,
    )

    def close_streams() -> None:
        """End every open event stream (called from any thread when shutdown begins), so that
        a graceful shutdown does not wait for clients that never hang up."""
        state.closing = True
        notify()

    app.state.close_streams = close_streams
    app.state.ctx = ctx
    app.state.api_keys = ctx.api_keys
    app.state.metrics = metrics
    errors.install(app)
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=list(settings.cors_origins),
            allow_methods=["GET", "POST", "PUT"],
            allow_headers=["Authorization", "Content-Type", "Last-Event-ID"],
        )
    app.add_middleware(BodyLimitMiddleware, limit=settings.max_body_bytes)
    app.add_middleware(HttpMetricsMiddleware, metrics=metrics)

    @app.get("/healthz", response_model=Health, tags=["probes"], summary="The process is up")
    async def healthz() -> Health:
        return Health()

    @app.get(
        "/readyz", response_model=Readiness, tags=["probes"],
        responses={503: {"model": Readiness, "description": "not ready, with the reason"}},
        summary="Ready to serve: zenoh connected, a policy cache alive, the tables ready",
    )  # fmt: skip
    async def readyz() -> Response:
        ready = readiness(ctx)
        return Response(
            ready.model_dump_json(), status_code=200 if ready.ready else 503,
            media_type="application/json",
        )  # fmt: skip

    @app.get(
        "/metrics", tags=["probes"], response_class=Response,
        responses={200: {"content": {CONTENT_TYPE_LATEST: {"schema": {"type": "string"}}},
                         "description": "Prometheus text exposition"}},
        summary="Prometheus metrics",
    )  # fmt: skip
    async def prometheus() -> Response:
        body = await asyncio.to_thread(generate_latest, metrics.registry)
        return Response(body, media_type=CONTENT_TYPE_LATEST)

    app.include_router(build_router(ctx))
    app.include_router(build_stream_router(ctx, notifier, metrics))

    @app.get("/", include_in_schema=False)
    async def dashboard() -> Response:
        index = STATIC / "index.html"
        if not index.is_file():
            return error_response(404, "no_dashboard", "the dashboard files are not installed")
        return FileResponse(index, headers={"Cache-Control": "no-cache"})

    if STATIC.is_dir():
        app.mount("/static", StaticFiles(directory=STATIC), name="static")
    return app
