"""The gateway's API keys: every presented key is compared with every configured one by
``hmac.compare_digest`` (no early exit, no ``==``), so the time taken does not tell which key
or how much of one matched; writes are refused unless a write key is configured; keys never
appear in what the gateway shows. (401/403 over real HTTP: ``test_rest_hostile.py``; the
zenoh side: ``tests/deploy/test_hardened_zenoh.py``.)"""

from __future__ import annotations

import hmac

import pytest
from fastapi.security import HTTPAuthorizationCredentials
from fastapi.testclient import TestClient

from services.gateway import security
from services.gateway.app import create_app
from services.gateway.errors import ApiError
from services.gateway.settings import GatewaySettings

WRITE = ("w-0123456789abcdef", "w-fedcba9876543210")
READ = ("r-0123456789abcdef",)


@pytest.mark.parametrize(
    ("presented", "role"),
    [(WRITE[0], "write"), (WRITE[1], "write"), (READ[0], "read"), ("w-0123456789abcdeX", None),
     ("", None), ("w", None), (WRITE[0] * 50, None)],
)  # fmt: skip
def test_every_key_is_compared_in_constant_time_against_all(
    monkeypatch: pytest.MonkeyPatch, presented: str, role: str | None
) -> None:
    calls: list[tuple[bytes, bytes]] = []
    real = hmac.compare_digest

    def counting(a: bytes, b: bytes) -> bool:
        calls.append((a, b))
        return real(a, b)

    monkeypatch.setattr(security.hmac, "compare_digest", counting)
    keys = security.ApiKeys(READ, WRITE, read_requires_key=False)
    assert keys.role_of(presented) == role
    assert len(calls) == len(WRITE) + len(READ)  # whichever matched, and where
    assert {a for a, _ in calls} == {k.encode() for k in (*WRITE, *READ)}


def test_a_read_key_cannot_write_and_nothing_writes_without_a_write_key() -> None:
    keys = security.ApiKeys(READ, WRITE, read_requires_key=False)
    with pytest.raises(ApiError) as exc:
        keys.check(HTTPAuthorizationCredentials(scheme="Bearer", credentials=READ[0]), "write")
    assert exc.value.status == 403
    no_writers = security.ApiKeys(READ, (), read_requires_key=False)
    for key, status in ((READ[0], 403), (WRITE[0], 401), ("", 401)):
        with pytest.raises(ApiError) as exc:
            no_writers.check(
                HTTPAuthorizationCredentials(scheme="Bearer", credentials=key), "write"
            )
        assert exc.value.status == status


def test_keys_never_show_in_the_openapi_document_metrics_or_errors() -> None:
    settings = GatewaySettings(write_api_keys=WRITE, read_api_keys=READ)
    assert all(k not in repr(settings) and k not in str(settings) for k in (*WRITE, *READ))
    with TestClient(create_app(settings)) as client:
        shown = [
            client.get("/openapi.json").text,
            client.get("/metrics").text,
            client.put("/api/v1/layouts/active", json={"layout_id": "x"},
                       headers={"Authorization": f"Bearer {READ[0]}"}).text,
            client.put("/api/v1/layouts/active", json={"layout_id": "x"},
                       headers={"Authorization": f"Bearer {WRITE[0]}x"}).text,
        ]  # fmt: skip
    for text in shown:
        assert all(k not in text for k in (*WRITE, *READ)), text[:300]
