// The fleet view: one row per robot, live from /v1/events.
// Built for 500 robots x 1 change/s: events only update a model and mark the robot dirty;
// one requestAnimationFrame per frame writes the changed cells (text compared first), and
// re-sorts only when a sorted column's value changed.

import { follow } from "./sse.js";
import { request, showError, observeServiceTime, serviceNow } from "./api.js";
import { h, fill, age, DASH } from "./dom.js";

const COLUMNS = [
  { key: "robot", label: "Robot" },
  { key: "task", label: "Task" },
  { key: "motion", label: "Motion" },
  { key: "detector", label: "Detector" },
  { key: "controller", label: "Controller" },
  { key: "kb_revision", label: "KB rev." },
  { key: "worker", label: "Worker" },
  { key: "sensors", label: "Sensors", sortable: false },
  { key: "last_slip", label: "Last slip" },
];

// Events whose `t` is the worker's clock (the service's receive time is `received`).
const WORKER_CLOCK = new Set(["slip", "action", "signal"]);

export const stats = {
  fleetEvents: 0,
  fleetRendered: 0,
  firstRenderMs: null,
  lagMs: [],
  maxLagMs: 0,
  streamConnects: 0,
  streamLost: 0, // `lost` events: the service dropped events because the page read too slowly
};
window.slipkbStats = stats;

function recordLag(ms) {
  stats.lagMs.push(ms);
  if (stats.lagMs.length > 1000) stats.lagMs.splice(0, stats.lagMs.length - 1000);
  if (ms > stats.maxLagMs) stats.maxLagMs = ms;
}

/** Display text of each column for a robot state. */
function cellValues(r) {
  const d = r.decision || {};
  let motion = r.motion ?? d.motion ?? null;
  if (motion !== null) {
    const extra = [r.motion_source, typeof r.confidence === "number" ? r.confidence.toFixed(2) : null].filter(Boolean).join(" ");
    if (extra) motion += ` · ${extra}`;
  }
  const slip = r.last_slip;
  return {
    robot: r.robot,
    task: r.task ?? DASH,
    motion: motion ?? DASH,
    detector: d.detector ?? DASH,
    controller: d.controller ?? DASH,
    kb_revision: r.kb_revision === null || r.kb_revision === undefined ? DASH : String(r.kb_revision),
    worker: r.registered === null ? "not registered" : r.worker_connected ? "connected" : "offline",
    sensors: sensorText(r),
    last_slip: slip ? `${slip.kind} · ${slip.detector} · ${age(serviceNow() - slipTime(slip))}` : DASH,
  };
}

// Every sensor some detector of the knowledge base needs (GET /v1/detectors, once per
// mount): a connected worker without one of them runs degraded, and the cell says which.
let kbSensors = [];

function sensorText(r) {
  const have = r.sensors || [];
  let text = have.length ? have.join(", ") : DASH;
  if (r.worker_connected && kbSensors.length) {
    const missing = kbSensors.filter((x) => !have.includes(x));
    if (missing.length) text += ` · missing ${missing.join(", ")}`;
  }
  // Why the worker left a sensor out (its health check's reasons, sensor names included).
  const sick = Object.values(r.sensor_health || {});
  if (sick.length) text += ` · ${sick.join("; ")}`;
  return text;
}

function slipTime(slip) {
  return typeof slip.received === "number" ? slip.received : slip.seen;
}

/** Sort keys: strings compare as text, kb_revision as a number, last_slip by time. */
function sortKey(r, key) {
  switch (key) {
    case "robot": return r.robot;
    case "task": return r.task ?? "";
    case "motion": return r.motion ?? "";
    case "detector": return r.decision?.detector ?? "";
    case "controller": return r.decision?.controller ?? "";
    case "kb_revision": return r.kb_revision ?? -1;
    case "worker": return r.worker_connected ? 1 : 0;
    case "last_slip": return r.last_slip ? slipTime(r.last_slip) : 0;
    default: return "";
  }
}

export function mountFleet(root, signal) {
  const rows = new Map(); // name -> {tr, cells, values, state}
  const dirty = new Map(); // name -> [service t of each event since the last frame]
  let frame = 0;
  let resort = false;
  let sort = { key: "robot", dir: 1 };
  let filter = "";

  // ---- static structure ----
  const count = h("span", { id: "fleet-count", class: "count", "aria-live": "polite" }, "loading…");
  const filterInput = h("input", {
    type: "search", id: "fleet-filter", placeholder: "filter: robot, task, motion, detector, controller",
    "aria-label": "filter robots", size: 40,
  });
  const headRow = h("tr");
  for (const col of COLUMNS) {
    const th = h("th", { scope: "col", dataset: { col: col.key } });
    if (col.sortable === false) th.textContent = col.label;
    else th.append(h("button", { type: "button", class: "sort", dataset: { sort: col.key } }, col.label, h("span", { class: "sort-mark", "aria-hidden": "true" })));
    headRow.append(th);
  }
  const tbody = h("tbody");
  const table = h("table", { id: "fleet-table", class: "grid" }, h("caption", { class: "visually-hidden" }, "Robots of the fleet"), h("thead", {}, headRow), tbody);
  const empty = h("p", { id: "fleet-empty", class: "muted", hidden: true }, "No robots registered yet.");
  fill(root,
    h("section", { id: "fleet-view", "aria-labelledby": "fleet-title" },
      h("div", { class: "toolbar" },
        h("h1", { id: "fleet-title" }, "Fleet"), count, h("span", { class: "spacer" }), filterInput),
      h("div", { class: "table-box" }, table),
      empty));

  headRow.addEventListener("click", (ev) => {
    const button = ev.target.closest("button[data-sort]");
    if (!button) return;
    const key = button.dataset.sort;
    sort = sort.key === key ? { key, dir: -sort.dir } : { key, dir: 1 };
    markSortHeaders();
    resort = true;
    schedule();
  });
  function markSortHeaders() {
    for (const th of headRow.children) {
      const key = th.dataset.col;
      if (key === sort.key) th.setAttribute("aria-sort", sort.dir > 0 ? "ascending" : "descending");
      else th.removeAttribute("aria-sort");
      const mark = th.querySelector(".sort-mark");
      if (mark) mark.textContent = key === sort.key ? (sort.dir > 0 ? " ▲" : " ▼") : "";
    }
  }
  markSortHeaders();

  filterInput.addEventListener("input", () => {
    filter = filterInput.value.trim().toLowerCase();
    for (const row of rows.values()) applyFilter(row);
    updateCount();
  });

  function matches(row) {
    if (!filter) return true;
    const v = row.values;
    return [v.robot, v.task, v.motion, v.detector, v.controller].some((x) => x.toLowerCase().includes(filter));
  }
  function applyFilter(row) {
    const hide = !matches(row);
    if (row.tr.hidden !== hide) row.tr.hidden = hide;
  }
  function updateCount() {
    const n = rows.size;
    let text = `${n} robot${n === 1 ? "" : "s"}`;
    if (filter) {
      let shown = 0;
      for (const row of rows.values()) if (!row.tr.hidden) shown++;
      text += `, ${shown} shown`;
    }
    if (count.textContent !== text) count.textContent = text;
    empty.hidden = n > 0;
  }

  // ---- rows ----
  function makeRow(state) {
    const tr = h("tr", { dataset: { robot: state.robot } });
    const cells = {};
    for (const col of COLUMNS) {
      const td = col.key === "robot" ? h("th", { scope: "row", dataset: { col: col.key } }) : h("td", { dataset: { col: col.key } });
      cells[col.key] = td;
      tr.append(td);
    }
    // The stale mark is drawn by CSS (tr.stale), so the cell's text stays the robot's name.
    const link = h("a", { href: `#/robot/${encodeURIComponent(state.robot)}` });
    cells.robot.append(link);
    const row = { tr, cells, link, values: {}, state };
    write(row);
    return row;
  }

  /** Write the cells whose text changed. */
  function write(row) {
    const values = cellValues(row.state);
    for (const key in values) {
      const v = values[key];
      if (row.values[key] === v) continue;
      if (key === "robot") row.link.textContent = v;
      else row.cells[key].textContent = v;
    }
    row.values = values;
    const stale = row.state.registered !== null && !row.state.worker_connected;
    if (row.tr.classList.contains("stale") !== stale) row.tr.classList.toggle("stale", stale);
    const degraded = row.values.sensors.includes(" · missing ");
    if (row.cells.sensors.classList.contains("degraded") !== degraded) row.cells.sensors.classList.toggle("degraded", degraded);
    const w = row.cells.worker;
    const wc = row.state.worker_connected ? "ok" : "bad";
    if (w.dataset.state !== wc) w.dataset.state = wc;
  }

  function replaceAll(robots) {
    const seen = new Set();
    const fragment = document.createDocumentFragment();
    for (const state of robots) {
      seen.add(state.robot);
      const old = rows.get(state.robot);
      if (old) { old.state = state; write(old); }
      else { const row = makeRow(state); rows.set(state.robot, row); fragment.append(row.tr); }
    }
    for (const [name, row] of rows) if (!seen.has(name)) { row.tr.remove(); rows.delete(name); }
    tbody.append(fragment);
    unplaced.clear(); // the full sort below places every row
    for (const times of dirty.values()) stats.fleetRendered += times.length; // superseded
    dirty.clear();
    stats.fleetRendered++; // the state event itself
    for (const row of rows.values()) applyFilter(row);
    sortRows();
    updateCount();
    if (stats.firstRenderMs === null && robots.length > 0) stats.firstRenderMs = performance.now();
  }

  // Rows in display order. A full sort only when the sort column or the whole fleet changes;
  // otherwise a row whose sort key changed is taken out and put back where it belongs
  // (binary search), so a frame moves as many <tr>s as robots changed, not all those between.
  let order = [];
  const unplaced = new Set(); // rows whose sort key changed, not yet moved
  const MOVE_EVERY = 250;
  let lastMove = -Infinity;
  let moveTimer = 0;

  function compare(a, b) {
    const dir = sort.dir;
    if (a.key < b.key) return -dir;
    if (a.key > b.key) return dir;
    return a.state.robot < b.state.robot ? -1 : a.state.robot > b.state.robot ? 1 : 0;
  }

  function sortRows() {
    order = [...rows.values()];
    for (const row of order) row.key = sortKey(row.state, sort.key);
    order.sort(compare);
    let cursor = tbody.firstElementChild;
    for (const row of order) {
      if (row.tr === cursor) cursor = cursor.nextElementSibling;
      else tbody.insertBefore(row.tr, cursor);
    }
  }

  /** Put rows (new ones, or ones whose sort key changed) in place. */
  function place(moved) {
    if (moved.length > order.length / 2) { sortRows(); return; }
    const set = new Set(moved);
    order = order.filter((row) => !set.has(row) && rows.get(row.state.robot) === row);
    for (const row of moved) {
      if (rows.get(row.state.robot) !== row) continue; // removed meanwhile
      row.key = sortKey(row.state, sort.key);
      let lo = 0, hi = order.length;
      while (lo < hi) {
        const mid = (lo + hi) >> 1;
        if (compare(order[mid], row) < 0) lo = mid + 1; else hi = mid;
      }
      order.splice(lo, 0, row);
      const next = order[lo + 1]?.tr ?? null;
      if (row.tr.nextElementSibling !== next || !row.tr.isConnected) tbody.insertBefore(row.tr, next);
    }
  }

  function schedule() {
    if (!frame) frame = requestAnimationFrame(render);
  }

  function render() {
    frame = 0;
    const now = Date.now();
    const moved = [];
    for (const [name, times] of dirty) {
      const row = rows.get(name);
      if (!row) continue;
      write(row);
      if (!row.tr.isConnected || sortKey(row.state, sort.key) !== row.key) moved.push(row);
      if (filter) applyFilter(row);
      for (const t of times) if (t !== null) recordLag(now - t * 1000);
      stats.fleetRendered += times.length;
    }
    dirty.clear();
    for (const row of moved) unplaced.add(row);
    // Moving a <tr> makes the browser lay out the whole table again, so moves are batched:
    // at most one batch per MOVE_EVERY ms (values still change every frame).
    const since = performance.now() - lastMove;
    if (resort) { sortRows(); unplaced.clear(); lastMove = performance.now(); }
    else if (unplaced.size && (since >= MOVE_EVERY || [...unplaced].some((r) => !r.tr.isConnected))) {
      place([...unplaced]);
      unplaced.clear();
      lastMove = performance.now();
    } else if (unplaced.size && !moveTimer) {
      moveTimer = setTimeout(() => { moveTimer = 0; schedule(); }, MOVE_EVERY - since);
    }
    resort = false;
    updateCount();
  }

  function touch(name, t) {
    let list = dirty.get(name);
    if (!list) dirty.set(name, (list = []));
    list.push(t);
    schedule();
  }

  function onEvent(type, data) {
    if (type === "state") {
      stats.fleetEvents++;
      const robots = data.robots || [];
      replaceAll(robots);
      return;
    }
    if (!data || !data.robot) return; // `revision` and other fleet-wide events
    stats.fleetEvents++;
    const t = WORKER_CLOCK.has(type) ? (typeof data.received === "number" ? data.received : null) : data.t;
    if (t !== null) observeServiceTime(t);
    const name = data.robot;
    let row = rows.get(name);
    if (type === "removed") {
      if (row) {
        row.tr.remove();
        rows.delete(name);
        dirty.delete(name);
        unplaced.delete(row);
        order = order.filter((r) => r !== row);
        updateCount();
      }
      return;
    }
    if (!row) {
      const state = { robot: name, registered: data.t ?? null, task: null, motion: null, confidence: null, motion_source: null, sensors: [], sensor_health: {}, kb_revision: null, decision: null, worker_connected: false, last_slip: null };
      row = makeRow(state);
      rows.set(name, row);
      // Appended (and sorted into place) in the next frame.
    }
    const s = row.state;
    switch (type) {
      case "registered":
        if (s.registered === null) s.registered = data.t ?? serviceNow();
        break;
      case "task":
        s.task = data.task ?? null;
        break;
      case "decision":
        if (data.decision) s.decision = data.decision;
        if ("task" in data) s.task = data.task;
        if ("motion" in data) s.motion = data.motion;
        if ("sensors" in data) s.sensors = data.sensors;
        if ("kb_revision" in data) s.kb_revision = data.kb_revision;
        if ("decision_seq" in data) s.decision_seq = data.decision_seq;
        if ("confidence" in data) s.confidence = data.confidence;
        if ("motion_source" in data) s.motion_source = data.motion_source;
        break;
      case "motion":
        s.motion = data.motion ?? s.motion;
        if ("confidence" in data) s.confidence = data.confidence;
        if ("source" in data) s.motion_source = data.source;
        break;
      case "worker":
        s.worker_connected = !!data.connected;
        if (Array.isArray(data.sensors)) s.sensors = data.sensors;
        break;
      case "sensors":
        if (Array.isArray(data.sensors)) s.sensors = data.sensors;
        s.sensor_health = data.sensor_health || {};
        break;
      case "slip":
        s.last_slip = { detector: data.detector, kind: data.kind, value: data.value, t: data.t, received: data.received, seen: serviceNow() };
        break;
      default:
        break;
    }
    touch(name, t);
  }

  // Ages of last slips tick once a second (only cells whose text changes are written).
  const ticker = setInterval(() => {
    for (const row of rows.values()) {
      if (!row.state.last_slip) continue;
      const v = cellValues(row.state).last_slip;
      if (row.values.last_slip !== v) {
        row.values.last_slip = v;
        row.cells.last_slip.textContent = v;
      }
    }
  }, 1000);
  signal.addEventListener("abort", () => {
    clearInterval(ticker);
    clearTimeout(moveTimer);
    if (frame) cancelAnimationFrame(frame);
  });

  request("/v1/detectors", { signal }).then(({ data }) => {
    kbSensors = [...new Set((data.detectors || []).flatMap((d) => d.sensors || []))].sort();
    for (const row of rows.values()) write(row);
  }).catch(showError);

  follow("/v1/events", {
    onConnect: () => { stats.streamConnects++; },
    onLost: () => { stats.streamLost++; },
    onEvent,
    onProblem: showError,
  }, signal);

}
