"""The gateway app without zenoh: probes, CORS, error bodies, and the SSE stream's treatment of
a client that falls behind (driven directly, with a small log)."""

from __future__ import annotations

import asyncio
from typing import Any

from fastapi.testclient import TestClient

from services.gateway.api import Context
from services.gateway.app import create_app, readiness
from services.gateway.events import Notifier, sse_frame
from services.gateway.ingest import Ingest
from services.gateway.metrics import GatewayMetrics
from services.gateway.security import ApiKeys
from services.gateway.settings import GatewaySettings
from services.gateway.state import GatewayState
from services.gateway.stream import (
    ABORT,
    BoundedEventSourceResponse,
    frames,
    with_abort,
    write_timed_out,
)


def unstarted(**kw: Any) -> TestClient:
    """The app with its lifespan not run: no zenoh session, nothing connected."""
    return TestClient(create_app(GatewaySettings(**kw)))


def test_not_ready_without_zenoh_and_healthy_anyway() -> None:
    client = unstarted()
    assert client.get("/healthz").json() == {"status": "ok"}
    r = client.get("/readyz")
    assert r.status_code == 503
    assert r.json()["reason"] == "not connected to a zenoh router"
    assert r.json()["checks"] == {"zenoh": False, "policy_cache": False, "tables": False}


def test_readiness_names_the_first_missing_piece() -> None:
    settings = GatewaySettings()
    st = GatewayState(4, 10, 16)
    ctx = Context(settings, st, Ingest(settings, st, "i"), ApiKeys((), (), False))
    st.zenoh_connected = True
    assert readiness(ctx).reason == "no policy cache is alive"
    st.on_service_token("policy-cache", "c1", alive=True)
    assert readiness(ctx).reason == "no active layout has been announced"
    st.set_active("L")
    assert readiness(ctx).reason == "no build status of the active layout 'L' yet"
    st.on_status(b'{"schema_version":1,"layout_id":"L","state":"building","phase":"value '
                 b'iteration","progress":0.4}')  # fmt: skip
    assert readiness(ctx).reason == "the tables of layout 'L' are building (value iteration 40%)"
    st.on_status(b'{"schema_version":1,"layout_id":"L","state":"ready","progress":1.0}')
    assert readiness(ctx).ready and readiness(ctx).reason == ""


def test_cors_is_off_unless_configured() -> None:
    pre = {"Origin": "http://wms.local", "Access-Control-Request-Method": "GET"}
    r = unstarted().options("/api/v1/workers", headers=pre)
    assert "access-control-allow-origin" not in r.headers
    r = unstarted(cors_origins=("http://wms.local",)).options("/api/v1/workers", headers=pre)
    assert r.headers["access-control-allow-origin"] == "http://wms.local"
    r = unstarted(cors_origins=("http://wms.local",)).get(
        "/healthz", headers={"Origin": "http://evil.example"}
    )
    assert "access-control-allow-origin" not in r.headers


def test_writes_without_zenoh_are_refused_cleanly_and_errors_are_json() -> None:
    client = unstarted(write_api_keys=("k",))
    r = client.put("/api/v1/layouts/active", json={"layout_id": "L"},
                   headers={"Authorization": "Bearer k"})  # fmt: skip
    assert r.status_code == 503 and r.json()["code"] == "zenoh_unavailable"
    r = client.delete("/api/v1/workers")
    assert r.status_code == 405 and r.json()["code"] == "method_not_allowed"
    r = client.put("/api/v1/layouts/active", content=b"{", headers={"Authorization": "Bearer k",
                   "Content-Type": "application/json"})  # fmt: skip
    assert r.status_code == 422 and r.json()["code"] == "invalid_request"


def test_reads_need_a_key_when_configured() -> None:
    client = unstarted(read_requires_key=True, read_api_keys=("r",))
    assert client.get("/api/v1/workers").status_code == 401
    assert client.get("/api/v1/workers", headers={"Authorization": "Bearer r"}).status_code == 200
    assert client.get("/healthz").status_code == 200  # probes stay open


def test_a_client_that_falls_behind_is_told_and_dropped_while_others_go_on() -> None:
    settings = GatewaySettings(sse_buffer=16, sse_flush_s=0)
    st = GatewayState(4, 10, settings.sse_buffer)
    ctx = Context(settings, st, Ingest(settings, st, "i"), ApiKeys((), (), False))
    metrics = GatewayMetrics(st)

    async def scenario() -> tuple[list[bytes], list[bytes]]:
        notifier = Notifier(asyncio.get_running_loop())
        slow = frames(ctx, notifier, metrics, st.log.next_index, None, None)
        fast = frames(ctx, notifier, metrics, st.log.next_index, None, None)
        slow_got = [await anext(slow)]  # the retry line; then it stops reading
        fast_got = [await anext(fast)]
        for i in range(40):  # more than the log holds, read by the fast client as it comes
            st.log.append("w", sse_frame("intent", b"{}", f"w:{i + 1}"))
            fast_got.append(await anext(fast))
        slow_got += [chunk async for chunk in slow]  # it ends after "dropped"
        await fast.aclose()
        return slow_got, fast_got

    slow_got, fast_got = asyncio.run(scenario())
    assert slow_got[-1].startswith(b"event: dropped\n")
    assert st.counters["sse_clients_dropped"] == 1
    ids = [line for chunk in fast_got for line in chunk.split(b"\n") if line.startswith(b"id: ")]
    assert ids == [f"id: w:{i}".encode() for i in range(1, 41)]


def test_every_response_model_has_an_example_that_validates() -> None:
    from services.gateway import models
    from shared import wire

    schema = create_app(GatewaySettings()).openapi()
    refs = set()
    for path in schema["paths"].values():
        for op in path.values():
            for response in op.get("responses", {}).values():
                for content in response.get("content", {}).values():
                    ref = content.get("schema", {}).get("$ref")
                    if ref:
                        refs.add(ref.rsplit("/", 1)[-1])
    assert {"IntentEstimate", "WorkerPage", "PolicyStatus", "ErrorBody", "Readiness"} <= refs
    for name in refs:
        examples = schema["components"]["schemas"][name].get("examples")
        assert examples, f"{name} has no example"
        model = getattr(models, name, None) or getattr(wire, name)
        for example in examples:
            model.model_validate(example)


def test_paging_a_filtered_listing_visits_every_match_once_in_order() -> None:
    import json

    from tests.gateway.test_state import BASE

    app = create_app(GatewaySettings())
    st = app.state.ctx.state
    for i in range(1500):
        likely = "a" if i % 2 else "unknown"
        body = {**BASE, "worker_id": f"w{i:04d}", "seq": 1, "most_likely": likely}
        st.on_intent(json.dumps(body).encode(), 0.0)
    st.on_expired(b'{"worker_id":"w0003","reason":"gone","idle_s":0,"last_seq":1,"instance":"t"}')
    client = TestClient(app)
    seen: list[str] = []
    cursor = None
    while True:
        params: dict[str, Any] = {"goal": "a", "limit": 100}
        if cursor:
            params["cursor"] = cursor
        page = client.get("/api/v1/workers", params=params).json()
        seen += [w["worker_id"] for w in page["workers"]]
        cursor = page["next"]
        if cursor is None:
            break
    expected = [f"w{i:04d}" for i in range(1500) if i % 2 and i != 3]
    assert seen == expected
    everyone = client.get("/api/v1/workers", params={"limit": 1000}).json()
    assert len(everyone["workers"]) == 1000 and everyone["next"] is not None


def test_a_client_whose_write_never_completes_is_dropped_and_its_connection_aborted() -> None:
    settings = GatewaySettings(sse_write_timeout_s=0.2, sse_flush_s=0)
    st = GatewayState(4, 10, settings.sse_buffer)
    ctx = Context(settings, st, Ingest(settings, st, "i"), ApiKeys((), (), False))
    metrics = GatewayMetrics(st)
    aborted: list[bool] = []
    sent: list[dict[str, Any]] = []

    async def scenario() -> None:
        notifier = Notifier(asyncio.get_running_loop())
        response = BoundedEventSourceResponse(
            frames(ctx, notifier, metrics, st.log.next_index, None, None),
            write_timeout_s=settings.sse_write_timeout_s,
            on_timeout=lambda: write_timed_out(ctx),
        )
        never = asyncio.Event()

        async def send(message: dict[str, Any]) -> None:
            if len(sent) == 2:  # the headers and the retry line went; then the socket is full
                await never.wait()
            sent.append(message)

        async def receive() -> dict[str, Any]:
            await never.wait()  # the client never hangs up
            return {"type": "http.disconnect"}

        scope = {"type": "http", "extensions": {ABORT: lambda: aborted.append(True)}}
        task = asyncio.create_task(response(scope, receive, send))
        await asyncio.sleep(0.05)
        st.log.append("w", sse_frame("intent", b"{}", "w:1"))
        notifier.notify()
        await asyncio.wait_for(task, 5.0)  # it gives up by itself

    asyncio.run(scenario())
    assert aborted == [True]
    assert st.counters["sse_clients_dropped"] == 1
    assert st.counters["sse_write_timeouts"] == 1
    assert metrics.sse_clients._value.get() == 0  # the stream's generator was closed


def test_the_abort_extension_comes_from_the_servers_own_send_only() -> None:
    class Transport:
        def abort(self) -> None: ...

    class Cycle:
        transport = Transport()

        async def send(self, message: Any) -> None: ...

    cycle = Cycle()
    scope = with_abort({"type": "http"}, cycle.send)
    assert scope["extensions"][ABORT] == cycle.transport.abort

    async def plain(message: Any) -> None: ...

    assert ABORT not in with_abort({"type": "http"}, plain).get("extensions", {})
    assert "extensions" not in with_abort({"type": "lifespan"}, cycle.send)
