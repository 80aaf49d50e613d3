"""The end-to-end checks of the integration and gateway suites, run against the whole stack on
the chosen target (``AISLESIGHT_TEST_TARGET``: ``local`` processes or ``containers`` of the
project's image): a router (``aislesight router``), the policy cache, two trackers and the
gateway. The paper walk's estimates equal ``aislesight replay``'s, bad poses are rejected, the
gateway serves its API, a killed tracker's workers continue on the other, and every service
stops cleanly on SIGTERM.

The checks are the other suites' own functions, collected here again (in this order: the
gateway's first, since they count the workers the gateway knows)."""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import httpx
import pytest
import zenoh

from services.tracker.membership import owner
from shared.keys import KeySpace
from tests.containers.target import ContainerService, ContainerTarget, Service, Target
from tests.gateway import test_api as api
from tests.gateway.support import READ_KEY, WRITE_KEY, gateway_ready
from tests.integration import test_scale_out as scale
from tests.integration import test_services as services
from tests.integration.support import (
    LAYOUT,
    LAYOUT_ID,
    ROWS,
    Collector,
    TimedCollector,
    by_seq,
    client,
    free_port,
    paper_records,
    publish_rows,
    ready_status,
    replay_fields_equal,
    tokens,
    wait_until,
)

K = KeySpace()
START_TIMEOUT_S = 180.0
"""A first start compiles numba's kernels in the container (its cache starts empty)."""
TRACKERS = ("tracker-a", "tracker-b")


@dataclass
class Deployed:
    """The stack as both suites' checks see it (``System`` of the integration tests,
    ``Stack`` of the gateway's)."""

    target: Target
    endpoint: str
    base_url: str
    cache_dir: Path
    services: dict[str, Service]
    session: zenoh.Session
    http: httpx.Client
    intents: TimedCollector
    rejected: Collector

    def logs(self) -> str:
        return "\n".join(f"--- {n}\n{s.log()}" for n, s in self.services.items())

    def write_headers(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {WRITE_KEY}"}


def start_stack(target: Target, base: Path, services: dict[str, Service]) -> tuple[str, str]:
    """Start every service into ``services``; the zenoh endpoint and the gateway's URL."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    zenoh_args = ["--zenoh-connect", endpoint, "--stats-period-s", "0.5"]
    (base / "cache").mkdir()
    keys = base / "api-keys"
    keys.write_text(f"write {WRITE_KEY}\nread {READ_KEY}\n")
    cache_dir = target.path(base / "cache", writable=True)
    services["router"] = target.start("router", ["router", "--zenoh-listen", endpoint])
    services["cache"] = target.start("cache", [
        "policy-cache", "--instance", "cache", "--cache-dir", cache_dir, "--layout",
        target.path(LAYOUT), *zenoh_args,
    ])  # fmt: skip
    for name in TRACKERS:
        services[name] = target.start(name, [
            "tracker", "--instance", name, "--handover-grace-s", "0.3", *zenoh_args,
        ])  # fmt: skip
    port = free_port()
    services["gateway"] = target.start("gateway", [
        "gateway", "--instance", "gateway", "--http-port", str(port), "--history", "200",
        "--api-keys-file", target.path(keys), *zenoh_args,
    ])  # fmt: skip
    return endpoint, f"http://127.0.0.1:{port}"


@pytest.fixture(scope="module")
def stack(target: Target, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Deployed]:
    base = tmp_path_factory.mktemp(f"stack-{target.name}")
    running: dict[str, Service] = {}
    session = http = None
    try:
        endpoint, base_url = start_stack(target, base, running)
        session = client(endpoint)
        http = httpx.Client(base_url=base_url, timeout=10.0)
        s = Deployed(target, endpoint, base_url, base / "cache", running, session, http,
                     TimedCollector(session, K.all_intents()),
                     Collector(session, K.all_rejected()))  # fmt: skip
        try:
            wait_until("the paper tables", lambda: ready_status(session, K, LAYOUT_ID),
                       timeout_s=START_TIMEOUT_S)  # fmt: skip
            for name in TRACKERS:
                key = K.service("tracker", name)
                wait_until(f"{name}'s token", partial(tokens, session, key))
            wait_until("the gateway to be ready", lambda: gateway_ready(http), timeout_s=60)
        except AssertionError as exc:
            raise AssertionError(f"{exc}\n{s.logs()}") from None
        yield s
        for name in ("gateway", *TRACKERS, "cache", "router"):  # every one stops on SIGTERM
            if name in s.services:
                service = s.services.pop(name)
                assert service.stop() == 0, f"{name}:\n{service.log()}"
    finally:
        if http is not None:
            http.close()
        if session is not None:
            session.close()  # type: ignore[no-untyped-call]
        for service in running.values():
            try:
                service.stop()
            except AssertionError:
                service.kill()


@pytest.fixture(scope="module")
def gw(stack: Deployed) -> Deployed:
    return stack


@pytest.fixture(scope="module")
def system(stack: Deployed) -> Deployed:
    return stack


walked = api.walked
expected = services.expected

# --- the gateway's API (tests/gateway/test_api.py) --------------------------------------------
test_probes = api.test_probes
test_history_and_latest_equal_replay = api.test_history_and_latest_equal_replay
test_worker_list_pages_and_filters = api.test_worker_list_pages_and_filters
test_errors_are_json_with_a_code = api.test_errors_are_json_with_a_code
test_layouts = api.test_layouts
test_services_lists_the_live_instances_with_their_stats = (
    api.test_services_lists_the_live_instances_with_their_stats
)
test_metrics_follow_prometheus_conventions = api.test_metrics_follow_prometheus_conventions
test_writes_need_a_write_key = api.test_writes_need_a_write_key
test_a_bad_layout_is_refused_naming_the_field = api.test_a_bad_layout_is_refused_naming_the_field
test_register_activate_and_come_back = api.test_register_activate_and_come_back
test_events_stream_intents_with_ids_and_a_worker_filter = (
    api.test_events_stream_intents_with_ids_and_a_worker_filter
)
test_a_client_resumes_with_last_event_id = api.test_a_client_resumes_with_last_event_id
test_rejections_reach_the_stream_and_the_metrics = (
    api.test_rejections_reach_the_stream_and_the_metrics
)
test_a_wildcard_status_query_answers_every_layout = (
    api.test_a_wildcard_status_query_answers_every_layout
)

# --- estimates, rejections, the policy cache (tests/integration/test_services.py) -----------
test_intents_equal_replay_and_bad_poses_are_rejected = (
    services.test_intents_equal_replay_and_bad_poses_are_rejected
)
test_policy_cache_answers_errors_and_registrations = (
    services.test_policy_cache_answers_errors_and_registrations
)


def test_the_image_healthcheck_passes_in_every_container(stack: Deployed) -> None:
    if not isinstance(stack.target, ContainerTarget):
        pytest.skip("the image's HEALTHCHECK runs in containers only")
    engine = stack.target.engine
    for name, service in stack.services.items():
        assert isinstance(service, ContainerService)
        out = engine("exec", service.container, "/opt/aislesight/bin/python",
                     "/opt/aislesight/healthcheck.py", check=False)  # fmt: skip
        assert out.returncode == 0, f"{name}: {out.stdout}{out.stderr}"


def test_a_killed_tracker_hands_its_workers_to_the_other(stack: Deployed) -> None:
    """SIGKILL to one tracker (its container, on that target) mid-walk: its workers continue
    on the other, and every walk, deduplicated by seq, equals replay's exactly. The fail-over
    time is printed (``bench/tracker_failover.py`` measures it). Last test of the module: it
    leaves one tracker."""
    want = paper_records()
    on_a, on_b = scale.split_workers("fo", *TRACKERS, 3)
    workers = on_a + on_b

    def owners() -> dict[str, list[str]]:
        return {w: sorted(i) for w, i in scale.tracked(stack.session).items() if w in workers}

    publish_rows(stack.session, workers, range(0, 12))
    shares = {w: [owner(w, set(TRACKERS))] for w in workers}
    wait_until("both trackers track their share", lambda: owners() == shares)
    first_part = sum(1 for r in want if r["detected_t_s"] <= ROWS[11].pose.t_s)

    def first_part_in() -> bool:
        return all(len(by_seq(stack.intents.items(K.worker_intent(w)))) >= first_part
                   for w in workers)  # fmt: skip

    wait_until("the first rows' estimates", first_part_in)
    stack.services.pop("tracker-b").kill()
    killed_at = time.monotonic()
    publish_rows(stack.session, workers, range(12, len(ROWS)))

    def complete() -> bool:
        return all(len(by_seq(stack.intents.items(K.worker_intent(w)))) >= len(want)
                   for w in workers)  # fmt: skip

    wait_until("every worker's estimates", complete)
    for w in workers:
        replay_fields_equal(by_seq(stack.intents.items(K.worker_intent(w))), want)
    for w in on_b:
        first_after = min(t for t, _ in stack.intents.timed(K.worker_intent(w)) if t > killed_at)
        print(f"{w}: first estimate {first_after - killed_at:.2f} s after the kill")
    wait_until(
        "tracker-a owns every worker", lambda: owners() == {w: ["tracker-a"] for w in workers}
    )
    latest = stack.http.get(f"/api/v1/workers/{on_b[0]}").json()
    assert latest["seq"] == len(want)
