"""schemathesis against the gateway's own OpenAPI document, over real HTTP to a gateway
process with a real router, policy cache and tracker behind it: no 5xx, and every response
conforms to the document (status code, content type, body schema)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis.core.failures import FailureGroup
from schemathesis.specs.openapi.checks import positive_data_acceptance

from tests.gateway.support import Stack, stack
from tests.integration.support import ROWS, publish_rows, wait_until

EXAMPLES = 40


@pytest.fixture(scope="module")
def gw(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    with stack(tmp_path_factory.mktemp("schema")) as s:
        publish_rows(s.session, ["w1", "w2"], range(len(ROWS)), pause_s=0.002)
        wait_until("estimates", lambda: s.http.get("/api/v1/workers/w2").status_code == 200)
        yield s


def operations(gw: Stack) -> list[Any]:
    schema = schemathesis.openapi.from_url(f"{gw.base_url}/openapi.json")
    found = [result.ok() for result in schema.get_all_operations()]
    # the event stream never ends: it has tests of its own
    return [op for op in found if op.path != "/api/v1/events"]


def conformance_check(gw: Stack, op: Any, auth: dict[str, str] | None) -> Any:
    """A hypothesis test of one operation, called with or without a write key."""

    @given(case=op.as_strategy())
    @settings(
        max_examples=EXAMPLES, deadline=None, database=None, suppress_health_check=list(HealthCheck)
    )
    def check(case: Any) -> None:
        response = case.call(base_url=gw.base_url, headers=auth, timeout=15)
        assert response.status_code < 500, (case.as_curl_command(), response.text)
        assert "Traceback" not in response.text
        # every response must be one the document describes; a request the schema allows
        # may still be refused for what only the layout model can judge (a goal in a rack)
        case.validate_response(response, excluded_checks=[positive_data_acceptance])

    return check


def test_every_operation_conforms(gw: Stack) -> None:
    ops = operations(gw)
    assert len(ops) >= 12
    failures: list[str] = []
    for op in ops:
        for auth in (None, gw.write_headers()):
            try:
                conformance_check(gw, op, auth)()
            except (AssertionError, FailureGroup) as exc:
                failures.append(f"{op.method.upper()} {op.path}: {exc}")
    assert not failures, "\n\n".join(failures) + "\n" + gw.logs()[-4000:]


def test_every_link_names_an_operation_of_the_document(gw: Stack) -> None:
    doc = gw.http.get("/openapi.json").json()
    ops = {o["operationId"]: o for path in doc["paths"].values() for o in path.values()}
    found = [
        link
        for op in ops.values()
        for answer in op["responses"].values()
        for link in answer.get("links", {}).values()
    ]
    assert len(found) >= 12
    assert all(link["operationId"] in ops for link in found)


def test_stateful_walks_over_the_links_conform(gw: Stack) -> None:
    """schemathesis' state machine: sequences of calls that follow the links (list workers,
    read one, its history, its layout; register a layout, read it, activate it), each answer
    checked as above."""
    schema = schemathesis.openapi.from_url(f"{gw.base_url}/openapi.json")
    machine = schema.exclude(path="/api/v1/events").as_state_machine()
    auth = gw.write_headers()
    calls: list[tuple[str, int]] = []

    class Walk(machine):  # type: ignore[misc,valid-type]
        def get_call_kwargs(self, case: Any) -> dict[str, Any]:
            return {"base_url": gw.base_url, "headers": auth, "timeout": 15}

        def validate_response(self, response: Any, case: Any, **kwargs: Any) -> None:
            calls.append((f"{case.method.upper()} {case.operation.path}", response.status_code))
            assert response.status_code < 500, (case.as_curl_command(), response.text)
            assert "Traceback" not in response.text
            case.validate_response(response, excluded_checks=[positive_data_acceptance])

    # an id drawn at random names no worker: a 200 there came from following a link. Whether
    # one run's random walks take that link is chance (about one run in three misses it), so
    # up to three runs, each checking every answer; a link that cannot be followed fails all
    followed = ("GET /api/v1/workers/{worker_id}", 200)
    for _ in range(3):
        Walk.run(
            settings=settings(
                max_examples=EXAMPLES, stateful_step_count=6, deadline=None, database=None,
                suppress_health_check=list(HealthCheck),
            )
        )  # fmt: skip
        if followed in calls:
            break
    assert len(calls) > EXAMPLES
    assert followed in calls, sorted(set(calls))
