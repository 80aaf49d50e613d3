// aislesight floor supervisor: the active layout, every worker's most likely goal, alerts.
// Plain ES2020, no dependencies. State lives in `state`; the DOM is updated from it in batches
// (one animation frame for the map, a few times a second for the side panel).
"use strict";

(() => {
  const API = "/api/v1";
  const SVG_NS = "http://www.w3.org/2000/svg";
  const STALE_S = 10;
  const IRRATIONAL_AT = 0.5;
  const TRAIL_CELLS = 10;
  const MAX_ALERTS = 50;
  const MAX_EVENT_ALERTS = 40;
  const RATE_WINDOW_S = 5;
  const HISTORY_MAX_WORKERS = 200;
  const LIST_PERIOD_MS = 250;
  const SORT_PERIOD_MS = 1000;

  // Okabe-Ito first (colour-blind safe), then the distinct Tableau 10 hues. Red/magenta is kept
  // for `irrational`, grey for `unknown`.
  const GOAL_PALETTE = [
    "#0072b2", "#e69f00", "#009e73", "#56b4e9", "#f0e442", "#d55e00",
    "#9c755f", "#76b7b2", "#b07aa1", "#59a14f", "#edc948", "#4e79a7",
  ];
  const UNKNOWN_COLOR = "#8a8f98";
  const IRRATIONAL_COLOR = "#d81b60";
  const OTHER_COLOR = "#5b6474";

  const state = {
    layoutId: null,     // active layout id
    layout: null,       // its document
    status: null,       // its PolicyStatus
    colors: new Map(),  // goal id -> colour
    workers: new Map(), // worker id -> worker record
    selected: null,
    conn: "connecting",
    eventTimes: [],     // arrival times (ms) of intent events, for estimates/s
    alerts: [],         // newest first
    alertSeq: 0,
    resyncStartedAt: 0,
    layoutLoading: null,
    unitsPerPx: 0.05,
  };

  const $ = (id) => document.getElementById(id);
  const el = {
    layoutName: $("layout-name"), buildState: $("build-state"), conn: $("conn-state"),
    count: $("worker-count"), rate: $("rate"), map: $("map"), mapWrap: $("map-wrap"),
    mapDesc: $("map-desc"), mapEmpty: $("map-empty"), mapScale: $("map-scale"),
    floor: $("layer-floor"), goals: $("layer-goals"), trails: $("layer-trails"),
    markers: $("layer-workers"), legend: $("legend"), list: $("worker-list"),
    listEmpty: $("workers-empty"), filter: $("worker-filter"), sort: $("worker-sort"),
    alertList: $("alert-list"), alertsEmpty: $("alerts-empty"), alertCount: $("alert-count"),
  };

  // ---------------------------------------------------------------- helpers

  function svg(tag, attrs = {}) {
    const node = document.createElementNS(SVG_NS, tag);
    for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, String(v));
    return node;
  }

  function html(tag, attrs = {}, text) {
    const node = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, String(v));
    if (text !== undefined) node.textContent = text;
    return node;
  }

  async function getJSON(path, timeoutMs = 8000) {
    const ctrl = new AbortController();
    const timer = setTimeout(() => ctrl.abort(), timeoutMs);
    try {
      const res = await fetch(path, { signal: ctrl.signal, headers: { Accept: "application/json" } });
      let body = null;
      try { body = await res.json(); } catch (_) { body = null; }
      return { ok: res.ok, status: res.status, body };
    } finally {
      clearTimeout(timer);
    }
  }

  const enc = encodeURIComponent;
  const now = () => Date.now();
  const pct = (p) => `${Math.round(p * 100)}%`;

  function colorOf(label) {
    if (label === "unknown") return UNKNOWN_COLOR;
    if (label === "irrational") return IRRATIONAL_COLOR;
    return state.colors.get(label) || OTHER_COLOR;
  }

  // Text colour with AA contrast on a given fill (relative luminance).
  function inkOn(hex) {
    const n = parseInt(hex.slice(1), 16);
    const lin = (c) => { c /= 255; return c <= 0.03928 ? c / 12.92 : ((c + 0.055) / 1.055) ** 2.4; };
    const L = 0.2126 * lin((n >> 16) & 255) + 0.7152 * lin((n >> 8) & 255) + 0.0722 * lin(n & 255);
    return (L + 0.05) / 0.05 > 1.05 / (L + 0.05) ? "#111418" : "#ffffff";
  }

  function ageText(s) {
    if (s < 1) return "now";
    if (s < 60) return `${Math.floor(s)} s ago`;
    if (s < 3600) return `${Math.floor(s / 60)} min ago`;
    return `${Math.floor(s / 3600)} h ago`;
  }

  function clockText(ms) {
    return new Date(ms).toLocaleTimeString([], { hour: "2-digit", minute: "2-digit", second: "2-digit", hour12: false });
  }

  // ---------------------------------------------------------------- layout

  function gridSize(layout) {
    return { w: Math.max(0, ...layout.grid.map((r) => r.length)), h: layout.grid.length };
  }

  // cell [x, y] (x from the west, y from the south) -> centre in SVG units (row 0 on top)
  function centre(cell) {
    const h = state.layout ? state.layout.grid.length : 0;
    return [cell[0] + 0.5, h - 1 - cell[1] + 0.5];
  }

  function drawLayout() {
    const layout = state.layout;
    el.floor.replaceChildren();
    el.goals.replaceChildren();
    el.trails.replaceChildren();
    el.markers.replaceChildren();
    for (const w of state.workers.values()) { w.marker = null; w.trail = null; }
    if (!layout) {
      el.map.setAttribute("viewBox", "0 0 1 1");
      el.map.removeAttribute("data-rack-cells");
      el.mapEmpty.hidden = false;
      el.mapDesc.textContent = "No active layout.";
      el.mapScale.textContent = "";
      renderLegend();
      return;
    }
    el.mapEmpty.hidden = true;
    const { w, h } = gridSize(layout);
    el.map.setAttribute("viewBox", `-0.5 -0.5 ${w + 1} ${h + 1}`);
    el.floor.append(svg("rect", { class: "aisle", x: 0, y: 0, width: w, height: h }));
    el.floor.append(svg("rect", { class: "cell-grid", x: 0, y: 0, width: w, height: h, fill: "url(#cell-grid)" }));
    // racks as horizontal runs: one element per run, data-run = cells in it
    let racks = 0;
    const frag = document.createDocumentFragment();
    layout.grid.forEach((row, r) => {
      let x = 0;
      while (x < row.length) {
        if (row[x] !== "#") { x += 1; continue; }
        let end = x;
        while (end < row.length && row[end] === "#") end += 1;
        frag.append(svg("rect", { class: "rack", x, y: r, width: end - x, height: 1, "data-run": end - x }));
        racks += end - x;
        x = end;
      }
    });
    el.floor.append(frag);
    el.floor.append(svg("rect", { class: "outline", x: 0, y: 0, width: w, height: h }));
    el.map.setAttribute("data-rack-cells", String(racks));
    el.map.setAttribute("data-cols", String(w));
    el.map.setAttribute("data-rows", String(h));

    for (const goal of layout.goals) {
      const [cx, cy] = centre(goal.cell);
      const color = colorOf(goal.id);
      const g = svg("g", { class: "goal", "data-goal-id": goal.id, transform: `translate(${cx} ${cy})` });
      g.append(svg("rect", { class: "goal-cell", x: -0.5, y: -0.5, width: 1, height: 1, fill: color }));
      // the label sits just north of the cell (south of it on the top row): a worker standing
      // on the goal never hides it
      const top = layout.grid.length - 1 - goal.cell[1] === 0;
      const label = svg("text", {
        class: "goal-label", x: 0, y: top ? 0.62 : -0.62, "text-anchor": "middle",
        "dominant-baseline": top ? "hanging" : "alphabetic",
      });
      label.textContent = goal.id;
      g.append(label);
      el.goals.append(g);
    }
    const size = layout.cell_size_m ? `${w} × ${h} cells of ${layout.cell_size_m} m` : `${w} × ${h} cells`;
    el.mapScale.textContent = `${size} · north up`;
    describeMap();
    renderLegend();
    rescale();
  }

  function describeMap() {
    if (!state.layout) return;
    const { w, h } = gridSize(state.layout);
    const goals = state.layout.goals.map((g) => `${g.id} at (${g.cell[0]}, ${g.cell[1]})`).join(", ");
    const shown = [...state.workers.values()].filter(onMap).length;
    el.mapDesc.textContent =
      `Layout ${state.layout.name || state.layoutId}, ${w} by ${h} cells, north up. ` +
      `Racks dark, aisles light. Goals: ${goals}. ${shown} worker${shown === 1 ? "" : "s"} shown.`;
  }

  function renderLegend() {
    el.legend.replaceChildren();
    const entries = (state.layout ? state.layout.goals.map((g) => g.id) : []).concat(["unknown", "irrational"]);
    for (const id of entries) {
      const color = colorOf(id);
      const li = html("li", { "data-goal": id, "data-color": color, style: `--goal-color: ${color}` });
      li.append(html("span", { class: "swatch", style: `background-color: ${color}`, "aria-hidden": "true" }));
      li.append(html("span", { class: "legend-label" }, id));
      el.legend.append(li);
    }
  }

  // Labels and markers keep a readable size in pixels whatever the map's scale.
  function rescale() {
    if (!state.layout) return;
    const { w, h } = gridSize(state.layout);
    const box = el.map.getBoundingClientRect();
    if (!box.width || !box.height) return;
    const upp = Math.max((w + 1) / box.width, (h + 1) / box.height);
    state.unitsPerPx = upp;
    const root = el.map.style;
    root.setProperty("--label-size", `${Math.max(0.5, 12 * upp)}px`);
    root.setProperty("--marker-scale", String(Math.max(1, 14 * upp / 0.7)));
    root.setProperty("--line", `${Math.max(0.02, 1 * upp)}px`);
    el.map.classList.toggle("dense", 1 / upp < 7);
  }

  async function loadLayout(id) {
    if (state.layoutLoading === id) return;
    state.layoutLoading = id;
    try {
      const [doc, status] = await Promise.all([
        getJSON(`${API}/layouts/${enc(id)}`),
        getJSON(`${API}/layouts/${enc(id)}/status`),
      ]);
      if (!doc.ok || !doc.body || !Array.isArray(doc.body.grid)) throw new Error(`layout ${id}: HTTP ${doc.status}`);
      state.layoutId = id;
      state.layout = doc.body;
      state.colors = new Map(doc.body.goals.map((g, i) => [g.id, paletteColor(i)]));
      setStatus(status.ok ? status.body : null);
      el.layoutName.textContent = doc.body.name || id;
      el.layoutName.title = `layout id ${id}`;
      el.layoutName.dataset.state = "ok";
      document.title = `aislesight · ${doc.body.name || id}`;
      drawLayout();
      for (const w of state.workers.values()) markDirty(w);
    } finally {
      state.layoutLoading = null;
    }
  }

  function paletteColor(i) {
    if (i < GOAL_PALETTE.length) return GOAL_PALETTE[i];
    const hue = (i * 137.508) % 360; // golden angle, beyond the palette
    return hslHex(hue, 55, 45);
  }

  function hslHex(hh, s, l) {
    s /= 100; l /= 100;
    const k = (n) => (n + hh / 30) % 12;
    const a = s * Math.min(l, 1 - l);
    const f = (n) => l - a * Math.max(-1, Math.min(k(n) - 3, Math.min(9 - k(n), 1)));
    return "#" + [f(0), f(8), f(4)].map((v) => Math.round(v * 255).toString(16).padStart(2, "0")).join("");
  }

  function clearLayout() {
    state.layoutId = null;
    state.layout = null;
    state.colors = new Map();
    setStatus(null);
    el.layoutName.textContent = "no active layout";
    el.layoutName.dataset.state = "none";
    drawLayout();
  }

  async function syncLayout() {
    const active = await getJSON(`${API}/layouts/active`);
    if (active.status === 404) { clearLayout(); return; }
    if (!active.ok || !active.body) throw new Error(`active layout: HTTP ${active.status}`);
    const id = active.body.layout_id;
    if (id !== state.layoutId || !state.layout) await loadLayout(id);
    else {
      const status = await getJSON(`${API}/layouts/${enc(id)}/status`);
      if (status.ok) setStatus(status.body);
    }
  }

  function setStatus(status) {
    state.status = status;
    const b = el.buildState;
    if (!status) { b.dataset.state = "unknown"; b.textContent = "unknown"; b.title = ""; return; }
    b.dataset.state = status.state;
    if (status.state === "building") {
      const phase = status.phase ? ` ${status.phase}` : "";
      b.textContent = `building${phase} ${pct(status.progress || 0)}`;
    } else if (status.state === "failed") {
      b.textContent = "failed";
    } else {
      b.textContent = status.state;
    }
    b.title = status.message || (status.cached ? "loaded from cache" : "");
  }

  // ---------------------------------------------------------------- workers

  function newWorker(id) {
    return {
      id, est: null, seq: 0, cells: [], lastSeen: 0, receivedAt: 0,
      marker: null, trail: null, row: null, irrational: false, stale: false,
    };
  }

  function onMap(w) {
    return !!(state.layout && w.est && w.est.cell && (!w.est.layout_id || w.est.layout_id === state.layoutId));
  }

  function pushCell(w, cell) {
    const last = w.cells[w.cells.length - 1];
    if (last && last[0] === cell[0] && last[1] === cell[1]) return;
    w.cells.push([cell[0], cell[1]]);
    if (w.cells.length > TRAIL_CELLS) w.cells.splice(0, w.cells.length - TRAIL_CELLS);
  }

  // An IntentEstimate from the stream, the snapshot or a history reply.
  function applyEstimate(est, seenAt, fromStream) {
    let w = state.workers.get(est.worker_id);
    if (!w) { w = newWorker(est.worker_id); state.workers.set(w.id, w); }
    else if (w.est) {
      const newTrack = est.seq === 1 && w.seq !== 1;
      if (!newTrack && est.seq <= w.seq) return false; // duplicate or older
      if (newTrack) w.cells = [];
    }
    w.est = est;
    w.seq = est.seq;
    w.lastSeen = seenAt;
    if (fromStream) w.receivedAt = now();
    if (Array.isArray(est.cell)) pushCell(w, est.cell);
    checkIrrational(w);
    const stale = (now() - seenAt) / 1000 >= STALE_S;
    if (stale !== w.stale) setStale(w, stale);
    markDirty(w);
    return true;
  }

  function removeWorker(id) {
    const w = state.workers.get(id);
    if (!w) return;
    if (w.marker) w.marker.remove();
    if (w.trail) w.trail.remove();
    if (w.row) w.row.remove();
    state.workers.delete(id);
    resolveAlert(`irrational:${id}`);
    resolveAlert(`stale:${id}`);
    if (state.selected === id) state.selected = null;
    listOrderDirty = true;
    scheduleFrame();
  }

  function checkIrrational(w) {
    const p = (w.est.probabilities || {}).irrational || 0;
    const now_ = p >= IRRATIONAL_AT;
    if (now_ && !w.irrational) {
      raiseAlert({
        key: `irrational:${w.id}`, kind: "irrational", worker: w.id,
        title: w.id, detail: `behaving irrationally · P(irrational) ${pct(p)}`,
      });
    } else if (now_) {
      updateAlertDetail(`irrational:${w.id}`, `behaving irrationally · P(irrational) ${pct(p)}`);
    } else if (w.irrational) {
      resolveAlert(`irrational:${w.id}`);
    }
    w.irrational = now_;
  }

  function setStale(w, stale) {
    w.stale = stale;
    if (stale) {
      raiseAlert({
        key: `stale:${w.id}`, kind: "stale", worker: w.id,
        title: w.id, detail: staleDetail(w),
      });
    } else {
      resolveAlert(`stale:${w.id}`);
    }
    markDirty(w);
  }

  const staleDetail = (w) => `no estimate for ${Math.floor((now() - w.lastSeen) / 1000)} s`;

  // ---------------------------------------------------------------- alerts

  function raiseAlert(a) {
    if (a.key) {
      const old = state.alerts.findIndex((x) => x.key === a.key);
      if (old >= 0) state.alerts.splice(old, 1);
    }
    a.id = ++state.alertSeq;
    a.at = now();
    state.alerts.unshift(a);
    const events = state.alerts.filter((x) => !x.key);
    if (events.length > MAX_EVENT_ALERTS) {
      const drop = new Set(events.slice(MAX_EVENT_ALERTS));
      state.alerts = state.alerts.filter((x) => !drop.has(x));
    }
    alertsDirty = true;
    scheduleFrame();
  }

  function resolveAlert(key) {
    const i = state.alerts.findIndex((x) => x.key === key);
    if (i >= 0) { state.alerts.splice(i, 1); alertsDirty = true; scheduleFrame(); }
  }

  function updateAlertDetail(key, detail) {
    const a = state.alerts.find((x) => x.key === key);
    if (a && a.detail !== detail) {
      a.detail = detail;
      const node = el.alertList.querySelector(`[data-alert-id="${a.id}"] .alert-detail`);
      if (node) node.textContent = detail;
    }
  }

  const ALERT_LABEL = { irrational: "Irrational", stale: "Stale", rejected: "Rejected", expired: "Expired" };

  let alertsDirty = true;
  function renderAlerts() {
    if (!alertsDirty) return;
    alertsDirty = false;
    const shown = state.alerts.slice(0, MAX_ALERTS);
    const keep = new Map();
    for (const node of el.alertList.children) keep.set(node.dataset.alertId, node);
    const nodes = shown.map((a) => keep.get(String(a.id)) || alertNode(a));
    const wanted = new Set(nodes);
    for (const node of [...el.alertList.children]) if (!wanted.has(node)) node.remove();
    nodes.forEach((node, i) => {
      if (el.alertList.children[i] !== node) el.alertList.insertBefore(node, el.alertList.children[i] || null);
    });
    el.alertsEmpty.hidden = shown.length > 0;
    const active = state.alerts.filter((a) => a.key).length;
    const more = state.alerts.length - shown.length;
    el.alertCount.textContent = state.alerts.length === 0 ? "none"
      : `${active} active · ${state.alerts.length - active} recent${more > 0 ? ` · ${more} not shown` : ""}`;
  }

  function alertNode(a) {
    const li = html("li", { class: "alert", "data-kind": a.kind, "data-alert-id": a.id });
    if (a.worker) li.dataset.worker = a.worker;
    const head = html("div", { class: "alert-head" });
    head.append(html("span", { class: "alert-kind" }, ALERT_LABEL[a.kind] || a.kind));
    head.append(html("span", { class: "alert-title" }, a.title));
    head.append(html("time", { class: "alert-time", datetime: new Date(a.at).toISOString() }, clockText(a.at)));
    li.append(head);
    if (a.detail) li.append(html("p", { class: "alert-detail" }, a.detail));
    if (a.worker && state.workers.has(a.worker)) {
      li.addEventListener("click", () => select(a.worker, true));
    }
    return li;
  }

  // ---------------------------------------------------------------- rendering

  const dirtyMap = new Set();
  const dirtyList = new Set();
  let listOrderDirty = true;
  let frameQueued = false;
  let listTimer = null;
  let lastListAt = 0;
  let lastSortAt = 0;

  function markDirty(w) {
    dirtyMap.add(w);
    dirtyList.add(w);
    listOrderDirty = listOrderDirty || !w.row;
    scheduleFrame();
  }

  function scheduleFrame() {
    if (frameQueued) return;
    frameQueued = true;
    requestAnimationFrame(frame);
  }

  // The map follows every frame; the side panel at most every LIST_PERIOD_MS.
  function frame() {
    frameQueued = false;
    for (const w of dirtyMap) renderMarker(w);
    dirtyMap.clear();
    const t = now();
    const due = t - lastListAt >= LIST_PERIOD_MS || dirtyList.size < 8;
    if (due) {
      for (const w of dirtyList) renderRow(w);
      dirtyList.clear();
      lastListAt = t;
      if (listOrderDirty || t - lastSortAt >= SORT_PERIOD_MS) orderList();
    } else if (!listTimer) {
      listTimer = setTimeout(() => { listTimer = null; scheduleFrame(); }, LIST_PERIOD_MS);
    }
    renderAlerts();
    el.count.textContent = String(state.workers.size);
    el.map.classList.toggle("few", state.workers.size <= 30);
    const many = state.workers.size > 100; // no movement transitions for large fleets
    el.map.classList.toggle("many", many);
    el.list.classList.toggle("many", many);
  }

  function renderMarker(w) {
    if (!onMap(w)) {
      if (w.marker) { w.marker.remove(); w.marker = null; }
      if (w.trail) { w.trail.remove(); w.trail = null; }
      return;
    }
    const est = w.est;
    const color = colorOf(est.most_likely);
    if (!w.marker) {
      w.marker = svg("g", { class: "marker", "data-worker": w.id });
      const body = svg("g", { class: "marker-body" });
      body.append(svg("circle", { class: "halo", r: 0.62 }));
      body.append(svg("path", { class: "heading", d: "M 0.7 0 L 0.12 -0.3 L 0.12 0.3 Z" }));
      body.append(svg("circle", { class: "dot", r: 0.3 }));
      // below the marker: goal labels sit above their cells
      const label = svg("text", { class: "marker-label", x: 0, y: 0.72, "text-anchor": "middle", "dominant-baseline": "hanging" });
      label.textContent = w.id;
      body.append(label);
      w.marker.append(body);
      w.marker.addEventListener("click", () => select(w.id, true));
      el.markers.append(w.marker);
      w.trail = svg("polyline", { class: "trail", "data-trail": w.id });
      el.trails.append(w.trail);
    }
    const [cx, cy] = centre(est.cell);
    const m = w.marker;
    m.style.transform = `translate(${cx}px, ${cy}px)`;
    m.setAttribute("fill", color);
    m.dataset.mostLikely = est.most_likely;
    m.dataset.cell = `${est.cell[0]},${est.cell[1]}`;
    m.dataset.heading = String(est.heading);
    m.dataset.seq = String(est.seq);
    m.dataset.color = color;
    m.classList.toggle("stale", w.stale);
    m.classList.toggle("selected", state.selected === w.id);
    m.querySelector(".heading").setAttribute("transform", `rotate(${-45 * (est.heading || 0)})`);
    w.trail.setAttribute("points", w.cells.map((c) => centre(c).join(",")).join(" "));
    w.trail.setAttribute("stroke", color);
    w.trail.classList.toggle("selected", state.selected === w.id);
  }

  function rowFor(w) {
    const li = html("li", { class: "worker", tabindex: "0", "data-worker": w.id, "aria-current": "false" });
    const head = html("div", { class: "worker-head" });
    head.append(html("span", { class: "worker-id" }, w.id));
    head.append(html("span", { class: "chip" }));
    head.append(html("span", { class: "worker-age muted" }));
    li.append(head);
    li.append(html("div", { class: "bars" }));
    li.addEventListener("click", () => select(w.id, false));
    li.addEventListener("keydown", (ev) => onRowKey(ev, w.id));
    return li;
  }

  function renderRow(w) {
    if (!state.workers.has(w.id)) return;
    if (!w.row) w.row = rowFor(w);
    const row = w.row;
    const est = w.est;
    if (!est) return;
    const ml = est.most_likely;
    const chip = row.querySelector(".chip");
    chip.textContent = ml;
    chip.style.setProperty("--goal-color", colorOf(ml));
    chip.dataset.goal = ml;
    row.dataset.mostLikely = ml;
    row.classList.toggle("stale", w.stale);
    row.classList.toggle("irrational", w.irrational);
    row.setAttribute("aria-current", String(state.selected === w.id));
    const probs = est.probabilities || {};
    const where = est.cell ? `cell ${est.cell[0]},${est.cell[1]}` : "";
    const other = est.layout_id && state.layoutId && est.layout_id !== state.layoutId ? `, layout ${est.layout_id}` : "";
    row.setAttribute("aria-label", `${w.id}: most likely ${ml} (${pct(probs[ml] || 0)}), ${where}${other}${w.stale ? ", stale" : ""}`);
    updateAge(w);
    const bars = row.querySelector(".bars");
    const labels = Object.keys(probs);
    if (bars.dataset.labels !== labels.join("|")) {
      bars.replaceChildren();
      for (const label of labels) {
        const line = html("div", { class: "bar", role: "meter", "aria-valuemin": "0", "aria-valuemax": "1", "data-goal": label });
        line.append(html("span", { class: "bar-label" }, label));
        const track = html("span", { class: "bar-track", "aria-hidden": "true" });
        track.append(html("span", { class: "bar-fill" }));
        line.append(track);
        line.append(html("span", { class: "bar-value" }));
        bars.append(line);
      }
      bars.dataset.labels = labels.join("|");
    }
    labels.forEach((label, i) => {
      const p = Math.max(0, Math.min(1, Number(probs[label]) || 0));
      const line = bars.children[i];
      line.setAttribute("aria-valuenow", p.toFixed(3));
      line.setAttribute("aria-valuetext", `${label} ${pct(p)}`);
      line.setAttribute("aria-label", `P(${label})`);
      line.classList.toggle("top", label === ml);
      const fill = line.querySelector(".bar-fill");
      fill.style.transform = `scaleX(${p.toFixed(3)})`;
      fill.style.backgroundColor = colorOf(label);
      line.querySelector(".bar-value").textContent = pct(p);
    });
  }

  function updateAge(w) {
    if (!w.row) return;
    const s = Math.max(0, (now() - w.lastSeen) / 1000);
    const node = w.row.querySelector(".worker-age");
    const text = w.stale ? `stale · ${ageText(s)}` : ageText(s);
    if (node.textContent !== text) node.textContent = text;
  }

  function sortKey(mode) {
    const byId = (a, b) => a.id.localeCompare(b.id, undefined, { numeric: true });
    const irr = (w) => (w.est && w.est.probabilities ? w.est.probabilities.irrational || 0 : 0);
    if (mode === "id") return byId;
    if (mode === "recent") return (a, b) => b.lastSeen - a.lastSeen || byId(a, b);
    if (mode === "goal") {
      return (a, b) => String(a.est && a.est.most_likely).localeCompare(String(b.est && b.est.most_likely)) || byId(a, b);
    }
    return (a, b) => (Number(b.irrational) - Number(a.irrational)) || (Number(b.stale) - Number(a.stale))
      || irr(b) - irr(a) || byId(a, b);
  }

  function matches(w, q) {
    if (!q) return true;
    return w.id.toLowerCase().includes(q) || String(w.est && w.est.most_likely).toLowerCase().includes(q);
  }

  // The list holds still while the pointer or the keyboard focus is in it (rows do not jump
  // away from under a click or a focused row); a new sort or filter reorders it at once.
  let listHeld = false;
  let forceOrder = false;

  function orderList() {
    listOrderDirty = false;
    lastSortAt = now();
    const q = el.filter.value.trim().toLowerCase();
    const ws = [...state.workers.values()].filter((w) => w.est);
    const hold = !forceOrder && (listHeld || el.list.contains(document.activeElement));
    forceOrder = false;
    if (hold) {
      const pos = new Map([...el.list.children].map((row, i) => [row, i]));
      const at = (w) => (pos.has(w.row) ? pos.get(w.row) : Infinity);
      ws.sort((a, b) => at(a) - at(b)); // new workers go to the end meanwhile
    } else {
      ws.sort(sortKey(el.sort.value));
    }
    const shown = [];
    for (const w of ws) {
      if (!w.row) renderRow(w);
      const visible = matches(w, q);
      w.row.hidden = !visible;
      if (visible) shown.push(w.row);
    }
    // move rows only where the order changed (keeps focus and avoids layout churn)
    const rows = ws.map((w) => w.row);
    rows.forEach((row, i) => {
      if (el.list.children[i] !== row) el.list.insertBefore(row, el.list.children[i] || null);
    });
    while (el.list.children.length > rows.length) el.list.lastElementChild.remove();
    el.listEmpty.hidden = shown.length > 0;
    el.listEmpty.textContent = ws.length === 0 ? "No workers on the floor." : "No worker matches the filter.";
  }

  function select(id, fromMap) {
    const prev = state.selected;
    state.selected = prev === id && !fromMap ? null : id;
    for (const wid of [prev, state.selected]) {
      const w = wid && state.workers.get(wid);
      if (w) markDirty(w);
    }
    const w = state.selected && state.workers.get(state.selected);
    if (w && w.row && fromMap) {
      if (w.row.hidden) { el.filter.value = ""; forceOrder = true; orderList(); }
      w.row.scrollIntoView({ block: "nearest" });
      w.row.focus({ preventScroll: true });
    }
    if (w && w.marker) el.markers.append(w.marker); // draw on top
    scheduleFrame();
  }

  function onRowKey(ev, id) {
    if (ev.key === "Enter" || ev.key === " ") { ev.preventDefault(); select(id, false); return; }
    if (ev.key === "ArrowDown" || ev.key === "ArrowUp") {
      ev.preventDefault();
      const rows = [...el.list.children].filter((r) => !r.hidden);
      const i = rows.indexOf(ev.currentTarget);
      const next = rows[ev.key === "ArrowDown" ? i + 1 : i - 1];
      if (next) next.focus();
    } else if (ev.key === "Escape" && state.selected) {
      select(state.selected, false);
    }
  }

  // ---------------------------------------------------------------- the live stream

  let source = null;
  let retryMs = 500;
  let retryTimer = null;
  let resyncing = null;

  function setConn(s, detail) {
    state.conn = s;
    el.conn.dataset.state = s;
    el.conn.textContent = s;
    el.conn.title = detail || "";
  }

  function connect() {
    clearTimeout(retryTimer);
    if (source) source.close();
    source = new EventSource(`${API}/events`);
    source.addEventListener("open", onOpen);
    source.addEventListener("error", onError);
    source.addEventListener("intent", (ev) => handle(ev, onIntent));
    source.addEventListener("rejected", (ev) => handle(ev, onRejected));
    source.addEventListener("expired", (ev) => handle(ev, onExpired));
    source.addEventListener("layout", (ev) => handle(ev, onLayout));
    // the gateway could not resume us exactly: the snapshot is the truth again
    source.addEventListener("reset", () => resync());
    source.addEventListener("dropped", () => onError()); // we fell behind: reconnect afresh
  }

  function handle(ev, fn) {
    let data;
    try { data = JSON.parse(ev.data); } catch (_) { console.warn("unreadable event", ev.type, ev.data); return; }
    try { fn(data); } catch (err) { console.error("event", ev.type, err); }
  }

  function onOpen() {
    retryMs = 500;
    setConn("connected");
    resync();
  }

  function onError() {
    // Reconnect on our own schedule: EventSource gives up for good on an HTTP error status.
    if (source) source.close();
    source = null;
    setConn("reconnecting", `retrying in ${(retryMs / 1000).toFixed(1)} s`);
    clearTimeout(retryTimer);
    retryTimer = setTimeout(connect, retryMs);
    retryMs = Math.min(retryMs * 2, 5000);
  }

  // On every (re)connect: the active layout, then every worker (the snapshot is authoritative
  // for what happened while disconnected; events that arrive meanwhile win when newer).
  async function resync() {
    if (resyncing) return resyncing;
    resyncing = (async () => {
      const started = now();
      state.resyncStartedAt = started;
      try {
        await syncLayout();
        const seen = new Set();
        let cursor = null;
        let pages = 0;
        do {
          const q = cursor ? `&cursor=${enc(cursor)}` : "";
          const page = await getJSON(`${API}/workers?limit=1000${q}`);
          if (!page.ok || !page.body) throw new Error(`workers: HTTP ${page.status}`);
          for (const est of page.body.workers || []) {
            seen.add(est.worker_id);
            const w = state.workers.get(est.worker_id);
            if (w && w.receivedAt >= started && w.seq >= est.seq) continue; // newer live event
            if (w && est.seq < w.seq) { w.est = null; w.seq = 0; w.cells = []; } // a new track
            const seenAt = now() - 1000 * (Number(est.age_s) || 0);
            applyEstimate(est, seenAt, false);
          }
          cursor = page.body.next || null;
          pages += 1;
        } while (cursor && pages < 1000);
        for (const w of [...state.workers.values()]) {
          if (!seen.has(w.id) && w.receivedAt < started) removeWorker(w.id);
        }
        loadTrails([...seen]);
        describeMap();
        listOrderDirty = true;
        scheduleFrame();
      } catch (err) {
        console.warn("resync failed", err);
        setTimeout(() => { if (state.conn === "connected") resync(); }, 2000);
      } finally {
        resyncing = null;
      }
    })();
    return resyncing;
  }

  // Trails for workers we know only from the snapshot: their last few estimates.
  async function loadTrails(ids) {
    const todo = ids.filter((id) => {
      const w = state.workers.get(id);
      return w && w.cells.length < 2;
    }).slice(0, HISTORY_MAX_WORKERS);
    const work = async () => {
      while (todo.length) {
        const id = todo.shift();
        let res;
        try { res = await getJSON(`${API}/workers/${enc(id)}/history?limit=${TRAIL_CELLS}`); } catch (_) { continue; }
        const w = state.workers.get(id);
        if (!res.ok || !res.body || !w || !w.est) continue;
        const cells = [];
        for (const est of res.body.estimates || []) {
          if (!Array.isArray(est.cell) || est.seq > w.seq) continue;
          const last = cells[cells.length - 1];
          if (!last || last[0] !== est.cell[0] || last[1] !== est.cell[1]) cells.push(est.cell);
        }
        for (const c of w.cells) {
          const last = cells[cells.length - 1];
          if (!last || last[0] !== c[0] || last[1] !== c[1]) cells.push(c);
        }
        w.cells = cells.slice(-TRAIL_CELLS);
        markDirty(w);
      }
    };
    await Promise.all([work(), work(), work(), work()]);
  }

  function onIntent(est) {
    if (!est || !est.worker_id) return;
    const t = now();
    state.eventTimes.push(t);
    if (applyEstimate(est, t, true) && !state.workers.get(est.worker_id).row) listOrderDirty = true;
  }

  function onRejected(r) {
    const who = r.worker_id || "unknown worker";
    raiseAlert({
      kind: "rejected", worker: r.worker_id || null,
      title: `${who} · ${r.code}`, detail: r.message || r.key || "",
    });
  }

  function onExpired(x) {
    const reason = x.reason === "gone" ? "pose source gone" : `no pose for ${Number(x.idle_s || 0).toFixed(1)} s`;
    removeWorker(x.worker_id);
    raiseAlert({
      kind: "expired", worker: null,
      title: x.worker_id, detail: `track ended: ${reason}, last seq ${x.last_seq ?? "?"}`,
    });
    describeMap();
  }

  function onLayout(ev) {
    const active = ev.active;
    if (active === null || active === undefined) {
      if (state.layoutId) clearLayout();
      return;
    }
    if (active !== state.layoutId) {
      loadLayout(active).catch((err) => console.warn("layout", err));
      return;
    }
    if (ev.layout_id === active && ev.status) {
      const before = state.status;
      setStatus(ev.status);
      // the same id with new tables (the document was replaced): redraw it
      if (ev.status.state === "ready" && before && before.key && ev.status.key && before.key !== ev.status.key) {
        loadLayout(active).catch((err) => console.warn("layout", err));
      }
    }
  }

  // ---------------------------------------------------------------- clocks

  function tick() {
    const t = now();
    const cut = t - RATE_WINDOW_S * 1000;
    let i = 0;
    while (i < state.eventTimes.length && state.eventTimes[i] < cut) i += 1;
    if (i) state.eventTimes.splice(0, i);
    const span = Math.min(RATE_WINDOW_S, Math.max(1, (t - pageStart) / 1000));
    el.rate.textContent = (state.eventTimes.length / span).toFixed(1);
    for (const w of state.workers.values()) {
      if (!w.est) continue;
      const stale = (t - w.lastSeen) / 1000 >= STALE_S;
      if (stale !== w.stale) setStale(w, stale);
      else if (stale) updateAlertDetail(`stale:${w.id}`, staleDetail(w));
      updateAge(w);
    }
    scheduleFrame();
  }

  // ---------------------------------------------------------------- start

  const pageStart = now();
  const reorder = () => { listOrderDirty = true; forceOrder = true; scheduleFrame(); };
  el.filter.addEventListener("input", reorder);
  el.sort.addEventListener("change", reorder);
  el.list.addEventListener("pointerenter", () => { listHeld = true; });
  el.list.addEventListener("pointerleave", () => { listHeld = false; listOrderDirty = true; scheduleFrame(); });
  el.list.addEventListener("focusout", (ev) => {
    if (!el.list.contains(ev.relatedTarget)) { listOrderDirty = true; scheduleFrame(); }
  });
  if (window.ResizeObserver) new ResizeObserver(rescale).observe(el.mapWrap);
  else window.addEventListener("resize", rescale);
  setInterval(tick, 1000);
  renderLegend();
  connect();
})();
