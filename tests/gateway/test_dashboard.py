"""The dashboard in a real browser (Chromium driven by Playwright) against the real stack.

A zenoh router, the policy cache, a tracker and the gateway run as processes on loopback; the
test publishes the paper walk's poses itself and watches the page: the layout is drawn to
scale, the worker's marker moves and takes the colour of its most likely goal (as the gateway's
REST API reports it), alerts appear, and the page recovers by itself when the gateway restarts.

Set ``AISLESIGHT_SCREENSHOT=1`` to also write ``docs/dashboard.png`` (1280x800).
"""

from __future__ import annotations

import json
import os
import shutil
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import pytest

from shared.wire import ActiveLayout, PoseSample, encode
from tests.integration.support import (
    DEFAULT_KEYS,
    LAYOUT,
    ROOT,
    ROWS,
    Proc,
    client,
    free_port,
    paper_records,
    publish_rows,
    start_router,
    start_service,
    wait_until,
)

CHROMIUM = shutil.which("chromium")
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(CHROMIUM is None, reason="no chromium on PATH (apt-get install chromium)"),
]

BROWSER_ARGS = [
    "--no-sandbox", "--disable-gpu", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--no-first-run",
]  # fmt: skip
VIEWPORT = {"width": 1280, "height": 800}
STARTUP_S = 60.0
DOC = json.loads(LAYOUT.read_text())
RACK_CELLS = sum(row.count("#") for row in DOC["grid"])
GOAL_IDS = [g["id"] for g in DOC["goals"]]
WALK_CELLS = [tuple(r["cell"]) for r in paper_records()]


@dataclass
class Stack:
    """The processes behind the page, and a zenoh client session that publishes poses."""

    endpoint: str
    http_port: int
    log_dir: Path
    procs: dict[str, Proc] = field(default_factory=dict)
    session: Any = None

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self.http_port}"

    def start_gateway(self, wait_for: str) -> None:
        """Start the gateway; wait until it is connected to zenoh (``zenoh``), knows the active
        layout (``layout``) or also its ready tables (``tables``)."""
        self.procs["gateway"] = start_service(
            "services.gateway", self.endpoint, self.log_dir,
            "--http-host", "127.0.0.1", "--http-port", str(self.http_port),
        )  # fmt: skip
        self.wait("the gateway to answer", lambda: self._gateway_ready(wait_for), STARTUP_S)

    def kill_gateway(self) -> None:
        proc = self.procs.pop("gateway")
        proc.popen.kill()
        proc.popen.wait()
        self.procs["gateway (killed)"] = proc

    def _gateway_ready(self, wait_for: str) -> bool:
        try:
            if wait_for == "zenoh":
                ready = httpx.get(f"{self.base_url}/readyz", timeout=1.0).json()
                return bool(ready["checks"]["zenoh"])
            active = httpx.get(f"{self.base_url}/api/v1/layouts/active", timeout=1.0)
            if active.status_code != 200:
                return False
            if wait_for == "layout":
                return True
            layout_id = active.json()["layout_id"]
            status = httpx.get(f"{self.base_url}/api/v1/layouts/{layout_id}/status", timeout=1.0)
            return status.status_code == 200 and status.json()["state"] == "ready"
        except (httpx.HTTPError, ValueError, KeyError):
            return False

    def api(self, path: str) -> Any:
        """A GET on the gateway: the JSON body, ``None`` on 404."""
        r = httpx.get(f"{self.base_url}{path}", timeout=5.0)
        if r.status_code == 404:
            return None
        r.raise_for_status()
        return r.json()

    def logs(self) -> str:
        return "\n".join(f"--- {name}\n{p.log()[-4000:]}" for name, p in self.procs.items())

    def wait(self, what: str, condition: Callable[[], Any], timeout_s: float = 20.0) -> Any:
        try:
            return wait_until(what, condition, timeout_s)
        except AssertionError as exc:
            raise AssertionError(f"{exc}\n{self.logs()}") from None


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    base = tmp_path_factory.mktemp("dashboard")
    log_dir = base / "logs"
    log_dir.mkdir()
    st = Stack(f"tcp/127.0.0.1:{free_port()}", free_port(), log_dir)
    st.procs["router"] = start_router(st.endpoint, log_dir)
    try:
        st.session = client(st.endpoint)
        # the gateway first: it hears the policy cache announce the layout and its tables
        st.start_gateway(wait_for="zenoh")
        st.procs["policy_cache"] = start_service(
            "services.policy_cache", st.endpoint, log_dir,
            "--cache-dir", str(base / "cache"), "--layout", str(LAYOUT),
        )  # fmt: skip
        st.procs["tracker"] = start_service("services.tracker", st.endpoint, log_dir)
        st.wait("the tables in the gateway", lambda: st._gateway_ready("tables"), STARTUP_S)
        yield st
    finally:
        if st.session is not None:
            st.session.close()
        for name, proc in reversed(list(st.procs.items())):
            try:
                proc.stop()
            except AssertionError as exc:  # shown, not hidden
                print(f"{name}: {exc}")


# Records every change of the markers' data-cell and of the connection badge, in the page.
WATCH_JS = """() => {
  window.__cellLog = [];
  window.__connLog = [];
  window.__sameDocument = true;
  const cells = new MutationObserver((records) => {
    for (const r of records) {
      const m = r.target.closest ? r.target.closest('g.marker') : null;
      if (m && m.dataset.cell) window.__cellLog.push([m.dataset.worker, m.dataset.cell]);
      for (const n of r.addedNodes || []) {
        if (n.dataset && n.dataset.cell) window.__cellLog.push([n.dataset.worker, n.dataset.cell]);
      }
    }
  });
  cells.observe(document.getElementById('layer-workers'),
    {subtree: true, childList: true, attributes: true, attributeFilter: ['data-cell']});
  const conn = document.getElementById('conn-state');
  window.__connLog.push(conn.dataset.state);
  new MutationObserver(() => window.__connLog.push(conn.dataset.state))
    .observe(conn, {attributes: true, attributeFilter: ['data-state']});
}"""

# The marker of a worker with its fill and the legend colour of its most likely label.
MARKER_JS = """(id) => {
  const m = document.querySelector(`g.marker[data-worker="${id}"]`);
  if (!m) return null;
  const goal = m.dataset.mostLikely;
  const swatch = document.querySelector(`#legend [data-goal="${goal}"] .swatch`);
  return {
    cell: m.dataset.cell, seq: Number(m.dataset.seq), mostLikely: goal,
    fill: getComputedStyle(m).fill,
    dotFill: getComputedStyle(m.querySelector('.dot')).fill,
    legend: swatch ? getComputedStyle(swatch).backgroundColor : null,
  };
}"""


@pytest.fixture(scope="module")
def page(stack: Stack, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=BROWSER_ARGS)
        context = browser.new_context(viewport=VIEWPORT, reduced_motion="reduce")
        pg = context.new_page()
        pg.errors = []  # type: ignore[attr-defined]
        pg.on("pageerror", lambda exc: pg.errors.append(str(exc)))  # type: ignore[attr-defined]
        pg.set_default_timeout(20_000)
        pg.goto(stack.base_url + "/")
        pg.wait_for_function(
            "() => document.getElementById('conn-state').dataset.state === 'connected'"
        )
        pg.evaluate(WATCH_JS)
        try:
            yield pg
        finally:
            context.close()
            browser.close()


def publish_walk(stack: Stack, worker: str, rows: range, pause_s: float = 0.12) -> threading.Thread:
    thread = threading.Thread(
        target=publish_rows, args=(stack.session, [worker], rows, pause_s), daemon=True
    )
    thread.start()
    return thread


def steps_revealed_by(last_row: int) -> int:
    """How many estimates the paper walk's rows ``0..last_row`` yield."""
    t = ROWS[last_row].pose.t_s
    return sum(1 for r in paper_records() if r["detected_t_s"] <= t)


def settled_marker(stack: Stack, page: Any, worker: str, min_seq: int) -> tuple[dict, dict]:
    """The gateway's view of a worker once it has ``min_seq``, and the marker once it shows
    that very estimate."""
    api = stack.wait(
        f"{worker} at seq {min_seq} in the gateway",
        lambda: (w := stack.api(f"/api/v1/workers/{worker}")) and w["seq"] >= min_seq and w,
    )
    page.wait_for_function(
        '([id, seq]) => { const m = document.querySelector(`g.marker[data-worker="${id}"]`);'
        " return m && Number(m.dataset.seq) >= seq; }",
        arg=[worker, api["seq"]],
    )
    marker = page.evaluate(MARKER_JS, worker)
    now = stack.api(f"/api/v1/workers/{worker}")
    assert marker["seq"] == now["seq"], (marker, now)
    return now, marker


def cells_of(page: Any, worker: str) -> list[str]:
    log = page.evaluate("() => window.__cellLog")
    out: list[str] = []
    for w, cell in log:
        if w == worker and (not out or out[-1] != cell):
            out.append(cell)
    return out


def test_layout_is_drawn_to_scale_with_a_legend(page: Any) -> None:
    page.wait_for_function(
        f"() => document.getElementById('map').dataset.rackCells === '{RACK_CELLS}'"
    )
    runs = page.eval_on_selector_all(
        "#layer-floor rect.rack", "els => els.reduce((n, e) => n + Number(e.dataset.run), 0)"
    )
    assert runs == RACK_CELLS
    view_box = page.get_attribute("#map", "viewBox").split()
    rows, cols = len(DOC["grid"]), len(DOC["grid"][0])
    assert (float(view_box[2]), float(view_box[3])) == (cols + 1, rows + 1)  # square cells
    labels = page.eval_on_selector_all(
        "#layer-goals .goal-label", "els => els.map(e => e.textContent)"
    )
    assert labels == GOAL_IDS
    # a goal sits at its cell: [x, y] from the south-west, grid row 0 on top
    for goal in DOC["goals"]:
        x, y = goal["cell"]
        t = page.get_attribute(f'#layer-goals [data-goal-id="{goal["id"]}"]', "transform")
        assert t == f"translate({x + 0.5} {rows - 1 - y + 0.5})"
        assert DOC["grid"][rows - 1 - y][x] == "."
    legend = page.eval_on_selector_all(
        "#legend [data-goal]",
        "els => els.map(e => [e.dataset.goal,"
        " getComputedStyle(e.querySelector('.swatch')).backgroundColor])",
    )
    assert [g for g, _ in legend] == [*GOAL_IDS, "unknown", "irrational"]
    assert len({c for _, c in legend}) == len(legend), legend  # one distinct colour each
    assert page.text_content("#layout-name") == DOC["name"]
    assert page.text_content("#build-state") == "ready"
    # accessibility basics
    assert page.get_attribute("#map", "role") == "img"
    assert "Goals: G1 at (10, 17)" in page.text_content("#map-desc")
    assert page.get_attribute("#alert-list", "aria-live") == "polite"
    assert page.locator("header").count() == 1 and page.locator("main").count() == 1
    assert page.locator("h1").count() == 1 and page.locator("h2").count() == 3


def test_a_worker_moves_in_the_colour_of_its_most_likely_goal(stack: Stack, page: Any) -> None:
    records = paper_records()
    seen_labels = set()
    checkpoints = [9, 20, len(ROWS) - 1]  # G3, G2, then the dead end (irrational)
    first = 0
    for last in checkpoints:
        publish_walk(stack, "w1", range(first, last + 1)).join()
        first = last + 1
        api, marker = settled_marker(stack, page, "w1", steps_revealed_by(last))
        assert (
            api["most_likely"] == records[api["seq"] - 1]["most_likely"]
        )  # the gateway agrees with replay
        assert marker["mostLikely"] == api["most_likely"], (marker, api)
        assert marker["cell"] == "{},{}".format(*api["cell"])
        assert marker["fill"] == marker["dotFill"] == marker["legend"], marker
        seen_labels.add(marker["mostLikely"])
        # its row in the side panel: most likely and one meter per probability
        row = '#worker-list li[data-worker="w1"]'
        page.wait_for_function(
            "([sel, ml]) => document.querySelector(sel)?.dataset.mostLikely === ml",
            arg=[row, api["most_likely"]],
        )
        meters = page.eval_on_selector_all(
            f"{row} [role=meter]",
            "els => els.map(e => [e.dataset.goal, Number(e.getAttribute('aria-valuenow'))])",
        )
        assert [g for g, _ in meters] == list(api["probabilities"])
        for g, v in meters:
            assert v == pytest.approx(api["probabilities"][g], abs=0.001)
    assert seen_labels >= {"G3", "G2", "irrational"}, seen_labels
    walked = cells_of(page, "w1")
    assert len(walked) >= 8, walked
    want = ["{},{}".format(*c) for c in WALK_CELLS]
    assert all(c in want for c in walked), walked
    assert page.get_attribute('g.marker[data-worker="w1"]', "data-heading") == str(
        records[-1]["heading"]
    )
    # P(irrational) >= 0.5 at the dead end: an alert for w1
    page.wait_for_selector('#alert-list li[data-kind="irrational"][data-worker="w1"]')
    # keyboard: the row is focusable, Enter highlights the worker on the map
    page.focus('#worker-list li[data-worker="w1"]')
    page.keyboard.press("Enter")
    page.wait_for_selector('g.marker.selected[data-worker="w1"]')
    assert page.get_attribute('#worker-list li[data-worker="w1"]', "aria-current") == "true"
    assert page.errors == []  # type: ignore[attr-defined]


def test_a_rejected_pose_is_an_alert(stack: Stack, page: Any) -> None:
    body = encode(PoseSample(t_s=1.0, x_m=100.0, y_m=5.5, heading_rad=0.0))
    stack.session.put(DEFAULT_KEYS.worker_pose("w9"), body)
    alert = page.wait_for_selector('#alert-list li[data-kind="rejected"]')
    text = alert.text_content()
    assert "w9" in text and "off_map" in text and "off the map" in text, text
    assert page.locator('g.marker[data-worker="w9"]').count() == 0  # no estimate, no marker


def test_the_page_recovers_when_the_gateway_restarts(stack: Stack, page: Any) -> None:
    page.evaluate("() => { window.__connLog = ['before']; }")
    stack.kill_gateway()
    page.wait_for_function(
        "() => document.getElementById('conn-state').dataset.state === 'reconnecting'"
    )
    # the new gateway asks the policy cache for the active layout and its tables' status
    stack.start_gateway(wait_for="tables")
    page.wait_for_function(
        "() => document.getElementById('conn-state').dataset.state === 'connected'", timeout=30_000
    )
    log = page.evaluate("() => window.__connLog")
    assert log[0] == "before" and "reconnecting" in log and log[-1] == "connected", log
    assert log.index("reconnecting") < len(log) - 1
    assert page.text_content("#build-state") == "ready"
    assert page.text_content("#layout-name") == DOC["name"]
    before = len(cells_of(page, "w2"))
    publish_walk(stack, "w2", range(0, 20)).join()
    api, marker = settled_marker(stack, page, "w2", steps_revealed_by(19))
    assert marker["mostLikely"] == api["most_likely"] and marker["fill"] == marker["legend"]
    moved = cells_of(page, "w2")[before:]
    assert len(moved) >= 5, moved
    assert page.evaluate("() => window.__sameDocument") is True  # no reload
    assert page.errors == []  # type: ignore[attr-defined]


def test_screenshot_and_no_overflow(stack: Stack, page: Any, tmp_path: Path) -> None:
    sim = start_service(
        "services.simulator", stack.endpoint, stack.log_dir,
        "--layout", str(LAYOUT), "--workers", "3", "--rate-hz", "5", "--seed", "3",
    )  # fmt: skip
    stack.procs["simulator"] = sim
    try:
        page.wait_for_function(
            "() => document.querySelectorAll('g.marker[data-worker^=\"sim-\"]').length === 3",
            timeout=30_000,
        )
        # w2 stopped walking before the simulator started: it goes stale (10 s), with its age
        stale = page.wait_for_selector('#alert-list li[data-kind="stale"][data-worker="w2"]')
        assert "no estimate for" in stale.text_content()
        assert page.get_attribute('g.marker[data-worker="w2"]', "class").split().count("stale") == 1
        time.sleep(2.0)  # trails
        for size in (VIEWPORT, {"width": 1920, "height": 1080}):
            page.set_viewport_size(size)
            time.sleep(0.5)
            overflow = page.evaluate(
                "() => [document.documentElement.scrollWidth > innerWidth,"
                " document.documentElement.scrollHeight > innerHeight]"
            )
            assert overflow == [False, False], (size, overflow)
            page.screenshot(path=str(tmp_path / f"dashboard-{size['width']}.png"))
        page.set_viewport_size(VIEWPORT)
        time.sleep(0.5)
        page.screenshot(path=str(tmp_path / "dashboard.png"))
        if os.environ.get("AISLESIGHT_SCREENSHOT") == "1":
            page.screenshot(path=str(ROOT / "docs" / "dashboard.png"))
    finally:
        sim.stop()
        del stack.procs["simulator"]


def test_a_new_active_layout_is_drawn_without_a_reload(stack: Stack, page: Any) -> None:
    small = {
        "name": "aisle-3", "cell_size_m": 1.0, "origin_m": [0.0, 0.0],
        "grid": ["....", ".##.", "...."],
        "goals": [{"id": "north", "cell": [1, 2]}, {"id": "south", "cell": [2, 0]}],
    }  # fmt: skip
    stack.session.put(DEFAULT_KEYS.layout("aisle-3"), json.dumps(small).encode())
    stack.wait(
        "aisle-3 to be registered",
        lambda: (s := stack.api("/api/v1/layouts/aisle-3/status")) and s["state"] == "ready",
    )
    stack.session.put(DEFAULT_KEYS.layouts_active(), encode(ActiveLayout(layout_id="aisle-3")))
    page.wait_for_function("() => document.getElementById('layout-name').textContent === 'aisle-3'")
    assert page.get_attribute("#map", "data-rack-cells") == "2"
    labels = page.eval_on_selector_all(
        "#layer-goals .goal-label", "els => els.map(e => e.textContent)"
    )
    assert labels == ["north", "south"]
    legend = page.eval_on_selector_all("#legend [data-goal]", "els => els.map(e => e.dataset.goal)")
    assert legend == ["north", "south", "unknown", "irrational"]
    # workers estimated on the old layout are not drawn on the new map
    assert page.locator('g.marker[data-worker="w2"]').count() == 0
    page.wait_for_function("() => document.getElementById('build-state').textContent === 'ready'")
    assert page.evaluate("() => window.__sameDocument") is True
    assert page.errors == []  # type: ignore[attr-defined]
