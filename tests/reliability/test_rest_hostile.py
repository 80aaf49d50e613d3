"""Hostile requests to the gateway, over real HTTP to a gateway process with a router, policy
cache and tracker behind it: oversized bodies (declared and streamed), bodies that are not
JSON or nested too deeply, bad cursors, limits and ids, bad credentials, invalid
``Last-Event-ID``s. Each gets its documented status and a JSON ``{"code", "message"}`` body,
never a 5xx or a stack trace; the gateway is still ready afterwards."""

from __future__ import annotations

import json
from collections.abc import Iterator

import httpx
import pytest

from tests.gateway.support import READ_KEY, Stack, stack
from tests.integration.support import ROWS, publish_rows, wait_until

MAX_BODY = 4 * 1024 * 1024
JSON = {"Content-Type": "application/json"}


@pytest.fixture(scope="module")
def gw(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    with stack(tmp_path_factory.mktemp("rest")) as s:
        publish_rows(s.session, ["w1"], range(len(ROWS)), pause_s=0.002)
        wait_until("w1's estimates", lambda: s.http.get("/api/v1/workers/w1").status_code == 200)
        yield s


def check_error(response: httpx.Response, status: int, code: str | None = None) -> None:
    """The documented status, a JSON error body with a code and a message, no stack trace."""
    assert response.status_code == status, (response.status_code, response.text[:500])
    body = response.json()
    assert set(body) == {"code", "message"} and body["message"], body
    assert code is None or body["code"] == code, body
    assert "Traceback" not in response.text and 'File "' not in response.text


def test_bodies_over_the_limit_are_refused_with_413(gw: Stack) -> None:
    auth = {**gw.write_headers(), **JSON}
    big = b'{"name": "' + b"x" * MAX_BODY + b'"}'
    check_error(gw.http.post("/api/v1/layouts", content=big, headers=auth), 413, "body_too_large")

    def chunks() -> Iterator[bytes]:  # no Content-Length: refused once the bytes pass it
        yield b'{"name": "'
        for _ in range(MAX_BODY // 65536 + 2):
            yield b"y" * 65536

    streamed = gw.http.post("/api/v1/layouts", content=chunks(), headers=auth)
    check_error(streamed, 413, "body_too_large")
    put = gw.http.put("/api/v1/layouts/active", content=big, headers=auth)
    check_error(put, 413, "body_too_large")
    # without a key, a body over the limit is refused before anything reads it
    check_error(gw.http.post("/api/v1/layouts", content=big, headers=JSON), 413)


@pytest.mark.parametrize(
    "body",
    [b"[" * 100_000, b'{"a": ' * 100_000, b"\xff\xfe\x00", b"{", b"[]", b"null", b'"x"', b""],
    ids=["deep-array", "deep-object", "binary", "truncated", "array", "null", "string", "empty"],
)
@pytest.mark.parametrize("route", ["POST /api/v1/layouts", "PUT /api/v1/layouts/active"])
def test_a_body_that_is_no_document_is_a_422(gw: Stack, route: str, body: bytes) -> None:
    method, path = route.split()
    r = gw.http.request(method, path, content=body, headers={**gw.write_headers(), **JSON})
    check_error(r, 422, "invalid_request")


@pytest.mark.parametrize(
    ("url", "status"),
    [
        ("/api/v1/workers?cursor=zz", 422),
        ("/api/v1/workers?cursor=abc", 422),
        ("/api/v1/workers?cursor=" + "ab" * 129, 422),
        ("/api/v1/workers?cursor=%00%ff", 422),
        ("/api/v1/workers?cursor=", 422),
        ("/api/v1/workers?cursor=ffffffff", 200),
        ("/api/v1/workers?limit=0", 422),
        ("/api/v1/workers?limit=-1", 422),
        ("/api/v1/workers?limit=99999999999999999999999", 422),
        ("/api/v1/workers?limit=1e3", 422),
        ("/api/v1/workers?stale=maybe", 422),
        ("/api/v1/workers?state=sleepy", 422),
        ("/api/v1/workers/" + "x" * 129, 422),
        ("/api/v1/workers/%00", 422),
        ("/api/v1/workers/@w1", 422),
        ("/api/v1/workers/nobody", 404),
        ("/api/v1/workers/w1/history?limit=-5", 422),
        ("/api/v1/workers/w1/history?limit=abc", 422),
        ("/api/v1/layouts/" + "y" * 300, 422),
        ("/api/v1/layouts/nope/status", 404),
        ("/api/v1/events?worker=a%20b", 422),
        ("/api/v1/../../etc/passwd", 404),
        ("/api/v1/workers/w1/%2e%2e/%2e%2e/%2e%2e/metrics", 404),
    ],
)
def test_bad_query_values_and_ids_get_their_status(gw: Stack, url: str, status: int) -> None:
    r = gw.http.get(url)
    if status == 200:
        assert r.status_code == 200 and "Traceback" not in r.text
        if "cursor=ffffffff" in url:
            assert r.json() == {"workers": [], "next": None}
    else:
        check_error(r, status)


@pytest.mark.parametrize(
    ("headers", "status"),
    [
        ({}, 401),
        ({"Authorization": "Bearer"}, 401),
        ({"Authorization": "Basic dXNlcjpwYXNz"}, 401),
        ({"Authorization": "Bearer " + "k" * 8000}, 401),
        ({"Authorization": "Bearer wrong-key"}, 401),
        ({"Authorization": f"Bearer {READ_KEY}"}, 403),
        ({"Authorization": f"bearer {READ_KEY}x"}, 401),
    ],
)
def test_writes_with_bad_credentials_are_refused(
    gw: Stack, headers: dict[str, str], status: int
) -> None:
    body = json.dumps({"layout_id": "paper-20x20"}).encode()
    r = gw.http.put("/api/v1/layouts/active", content=body, headers={**headers, **JSON})
    check_error(r, status)
    if status == 401:
        assert r.headers["WWW-Authenticate"] == "Bearer"


def first_frames(gw: Stack, last_event_id: str | bytes, n: int = 2) -> tuple[int, list[str]]:
    """The status and the first ``n`` frames of an event stream opened with ``last_event_id``."""
    with gw.http.stream(
        "GET", "/api/v1/events", headers={"Last-Event-ID": last_event_id}, timeout=10
    ) as r:
        if r.status_code != 200:
            r.read()
            return r.status_code, [r.text]
        frames: list[str] = []
        buf = ""
        for text in r.iter_text():
            buf += text
            while "\n\n" in buf and len(frames) < n:
                frame, buf = buf.split("\n\n", 1)
                frames.append(frame)
            if len(frames) >= n:
                break
        return 200, frames


@pytest.mark.parametrize(
    "last_event_id",
    ["garbage", "w1:", ":5", "w1:-1", "w1:abc", "w1:99999999999999999999", "nobody:3",
     "x" * 129 + ":1", "w1:1:2", "\u00e9:1", "w1:0"],
)  # fmt: skip
def test_an_invalid_last_event_id_starts_live_with_a_reset(gw: Stack, last_event_id: str) -> None:
    status, frames = first_frames(gw, last_event_id.encode("utf-8"))  # raw bytes on the wire
    assert status == 200, frames
    assert "retry: " in frames[0]
    assert frames[1].startswith("event: reset"), frames
    data = json.loads(frames[1].split("data: ", 1)[1])
    assert data["reason"]


def test_an_over_long_last_event_id_is_a_422(gw: Stack) -> None:
    status, body = first_frames(gw, "w1:" + "1" * 600)
    assert status == 422 and "Traceback" not in body[0]
    assert json.loads(body[0])["code"] == "invalid_request"


def test_the_gateway_is_still_ready_and_counted_no_internal_error(gw: Stack) -> None:
    assert gw.http.get("/readyz").status_code == 200
    metrics = gw.http.get("/metrics").text
    assert 'status="500"' not in metrics
    assert gw.procs["gateway"].popen.poll() is None
    assert "unexpected error" not in gw.procs["gateway"].log()
