// The robot view: the current decision and why, its contexts, the planner's task control
// (only with `plan` on this robot), the live timeline and the newest events.

import { follow } from "./sse.js";
import { request, showError, clearError, observeServiceTime, serviceNow } from "./api.js";
import { can } from "./auth.js";
import { h, fill, clock, age, DASH } from "./dom.js";
import { Timeline } from "./timeline.js";

const MAX_EVENTS = 50;

export function mountRobot(root, name, signal) {
  let state = null;

  const title = h("h1", { id: "robot-title" }, name);
  const registration = h("span", { id: "robot-registration", class: "badge" });
  const field = (id) => h("dd", { id }, DASH);
  const contexts = {
    task: field("robot-task"),
    motion: field("robot-motion"),
    worker: field("robot-worker"),
    sensors: field("robot-sensors"),
    kb_revision: field("robot-kb-revision"),
    decision_seq: field("robot-decision-seq"),
    strategy: field("robot-strategy"),
    acknowledged: field("robot-acknowledged"),
    last_slip: field("robot-last-slip"),
  };
  const dl = h("dl", { class: "facts" },
    h("dt", {}, "Task"), contexts.task,
    h("dt", {}, "Motion"), contexts.motion,
    h("dt", {}, "Worker"), contexts.worker,
    h("dt", {}, "Sensors"), contexts.sensors,
    h("dt", {}, "KB revision"), contexts.kb_revision,
    h("dt", {}, "Decision"), contexts.decision_seq,
    h("dt", {}, "Strategy"), contexts.strategy,
    h("dt", {}, "Acknowledged"), contexts.acknowledged,
    h("dt", {}, "Last slip"), contexts.last_slip);

  const detector = h("span", { id: "decision-detector", class: "choice" }, DASH);
  const controller = h("span", { id: "decision-controller", class: "choice" }, DASH);
  const summary = h("p", { id: "decision-summary" });
  const explanation = h("ul", { id: "explanation", class: "candidates" });

  const planner = h("div", { id: "planner", class: "planner" });
  const canvas = h("canvas", { id: "timeline", role: "img", "aria-label": `live timeline of ${name}: task, motion, detector and controller bands, slip signal against its threshold, slip events and controller actions, last 60 seconds` });
  const events = h("ul", { id: "robot-events", class: "events" });

  const section = h("section", { id: "robot-view", dataset: { robot: name }, "aria-labelledby": "robot-title" },
    h("div", { class: "toolbar" }, h("a", { href: "#/fleet", class: "back" }, "← Fleet"), title, registration),
    h("div", { class: "robot-grid" },
      h("section", { class: "panel", "aria-labelledby": "decision-title" },
        h("h2", { id: "decision-title" }, "Current decision"),
        h("p", { class: "decision-line" }, h("span", { class: "muted" }, "detector "), detector, h("span", { class: "muted" }, "  controller "), controller),
        summary,
        h("h3", {}, "Candidates"),
        explanation),
      h("section", { class: "panel", "aria-labelledby": "contexts-title" },
        h("h2", { id: "contexts-title" }, "Contexts"), dl, planner)),
    h("section", { class: "panel", "aria-labelledby": "timeline-title" },
      h("h2", { id: "timeline-title" }, "Last 60 s"),
      h("div", { class: "timeline-box" }, canvas),
      h("p", { class: "legend muted" },
        h("span", { class: "key key-slip" }, "▼ slip event"), " · ",
        h("span", { class: "key key-action" }, "◆ controller action"), " · ",
        "line: the detector's signal / its threshold (dashed: ±1)")),
    h("section", { class: "panel", "aria-labelledby": "events-title" },
      h("h2", { id: "events-title" }, "Events (newest first)"), events));
  fill(root, section);

  const timeline = new Timeline(canvas);
  signal.addEventListener("abort", () => timeline.stop());

  // ---- planner controls: only with `plan` on this robot ----
  if (can("plan", name)) {
    const select = h("select", { id: "task-select", "aria-label": "task context" });
    const button = h("button", { type: "button", id: "task-set" }, "Set task");
    fill(planner, h("h3", {}, "Planner"), h("div", { class: "row" }, h("label", { for: "task-select" }, "Task "), select, button));
    request("/v1/task-contexts", { signal }).then(({ data }) => {
      for (const tc of data.task_contexts || []) select.append(h("option", { value: tc.name }, tc.name));
      if (state?.task) select.value = state.task;
    }).catch(showError);
    button.addEventListener("click", async () => {
      button.disabled = true;
      try {
        clearError();
        const { data } = await request(`/v1/robots/${encodeURIComponent(name)}/task`, { method: "PUT", body: { task: select.value } });
        if (data && data.robot) applyState(data, false);
      } catch (exc) {
        showError(exc);
      } finally {
        button.disabled = false;
      }
    });
  }

  // ---- rendering ----
  function applyState(s, resetTimeline) {
    state = s;
    const registered = s.registered !== null && s.registered !== undefined;
    registration.textContent = registered ? `registered ${clock(s.registered)}` : "not registered (yet)";
    registration.dataset.state = registered ? "ok" : "bad";
    renderContexts();
    renderDecision(s.decision);
    if (resetTimeline) {
      timeline.reset({ task: s.task, motion: s.motion ?? s.decision?.motion, detector: s.decision?.detector, controller: s.decision?.controller });
    }
    const select = document.getElementById("task-select");
    if (select && s.task && document.activeElement !== select) select.value = s.task;
  }

  function renderContexts() {
    const s = state;
    contexts.task.textContent = s.task ?? DASH;
    const extra = [s.motion_source, typeof s.confidence === "number" ? s.confidence.toFixed(2) : null].filter(Boolean).join(" ");
    contexts.motion.textContent = (s.motion ?? DASH) + (extra ? ` · ${extra}` : "");
    contexts.motion.title = s.motion_note ?? "";
    contexts.worker.textContent = s.worker_connected ? "connected" : "offline";
    contexts.worker.dataset.state = s.worker_connected ? "ok" : "bad";
    const sick = Object.values(s.sensor_health || {});
    contexts.sensors.textContent = (s.sensors && s.sensors.length ? s.sensors.join(", ") : DASH)
      + (sick.length ? ` · not healthy: ${sick.join("; ")}` : "");
    contexts.kb_revision.textContent = s.kb_revision ?? DASH;
    contexts.decision_seq.textContent = s.decision_seq ?? DASH;
    contexts.strategy.textContent = s.strategy ?? s.decision?.strategy ?? DASH;
    const ack = s.acknowledged;
    contexts.acknowledged.textContent = ack ? `#${ack.decision_seq}: ${ack.detector ?? DASH} + ${ack.controller ?? DASH}` : DASH;
    renderLastSlip();
  }

  function renderLastSlip() {
    const slip = state?.last_slip;
    const t = slip ? (slip.received ?? slip.seen) : null;
    contexts.last_slip.textContent = slip ? `${slip.kind} by ${slip.detector} (value ${num(slip.value)}), ${age(serviceNow() - t)}` : DASH;
  }

  function renderDecision(d) {
    if (!d) {
      detector.textContent = DASH;
      controller.textContent = DASH;
      summary.textContent = "No decision yet.";
      explanation.replaceChildren();
      return;
    }
    detector.textContent = d.detector ?? "none";
    controller.textContent = d.controller ?? "none";
    summary.textContent = d.explanation?.summary ?? "";
    const items = [];
    for (const c of d.explanation?.candidates || []) {
      const li = h("li", { class: c.selected ? "selected" : "rejected", dataset: { candidate: c.name, kind: c.kind } },
        h("span", { class: "cand-kind" }, c.kind),
        h("span", { class: "cand-name" }, c.name),
        h("span", { class: "cand-score" }, c.score === null || c.score === undefined ? "no score" : `score ${c.score}`),
        h("span", { class: "cand-reason" }, c.selected ? "selected" : c.reason || "not selected"));
      items.push(li);
    }
    explanation.replaceChildren(...items);
  }

  function addEvent(type, t, text) {
    const li = h("li", { class: `event-${type}` }, h("time", {}, clock(t)), " ", text);
    events.prepend(li);
    while (events.children.length > MAX_EVENTS) events.lastElementChild.remove();
  }

  // ---- the stream ----
  let connected = false;
  function onEvent(type, data) {
    if (type === "state") {
      // The first state starts the timeline; after a reconnect the state replaces the
      // contexts, and the timeline keeps what it drew (the bands continue from now).
      applyState(data, !connected);
      if (connected) {
        const t = serviceNow();
        timeline.set("task", data.task ?? null, t);
        timeline.set("motion", data.motion ?? data.decision?.motion ?? null, t);
        timeline.set("detector", data.decision?.detector ?? null, t);
        timeline.set("controller", data.decision?.controller ?? null, t);
      }
      connected = true;
      return;
    }
    if (!data || (data.robot && data.robot !== name)) return;
    const serviceT = type === "slip" || type === "action" || type === "signal"
      ? (typeof data.received === "number" ? data.received : serviceNow())
      : data.t ?? serviceNow();
    if (type !== "slip" && type !== "action" && type !== "signal") observeServiceTime(data.t);
    else observeServiceTime(data.received);
    if (!state) state = { robot: name, registered: null };
    switch (type) {
      case "decision": {
        const d = data.decision || null;
        state.decision = d;
        state.task = data.task ?? state.task;
        state.motion = data.motion ?? state.motion;
        if ("sensors" in data) state.sensors = data.sensors;
        if ("kb_revision" in data) state.kb_revision = data.kb_revision;
        if ("decision_seq" in data) state.decision_seq = data.decision_seq;
        if ("strategy" in data) state.strategy = data.strategy;
        renderContexts();
        renderDecision(d);
        timeline.set("task", state.task, serviceT);
        timeline.set("motion", state.motion, serviceT);
        timeline.set("detector", d?.detector ?? null, serviceT);
        timeline.set("controller", d?.controller ?? null, serviceT);
        addEvent("decision", serviceT, `decision #${data.decision_seq ?? "?"}: ${d?.detector ?? "no detector"} + ${d?.controller ?? "no controller"} (motion ${data.motion ?? DASH}, task ${data.task ?? DASH})`);
        break;
      }
      case "task":
        state.task = data.task ?? null;
        renderContexts();
        timeline.set("task", state.task, serviceT);
        addEvent("task", serviceT, `task ${data.task ?? "none"}`);
        break;
      case "motion":
        state.motion = data.motion ?? state.motion;
        if ("confidence" in data) state.confidence = data.confidence;
        if ("source" in data) state.motion_source = data.source;
        if ("note" in data) state.motion_note = data.note;
        renderContexts();
        timeline.set("motion", state.motion, serviceT);
        addEvent("motion", serviceT, `motion ${data.motion}${data.source ? ` (${data.source}${typeof data.confidence === "number" ? ` ${data.confidence.toFixed(2)}` : ""})` : ""}${data.note ? `: ${data.note}` : ""}`);
        break;
      case "worker":
        state.worker_connected = !!data.connected;
        if (Array.isArray(data.sensors)) state.sensors = data.sensors;
        renderContexts();
        addEvent("worker", serviceT, `worker ${data.connected ? "connected" : "disconnected"}`);
        break;
      case "sensors": {
        if (Array.isArray(data.sensors)) state.sensors = data.sensors;
        state.sensor_health = data.sensor_health || {};
        renderContexts();
        const sick = Object.values(state.sensor_health);
        addEvent("sensors", serviceT, `sensors ${(state.sensors || []).join(", ") || "none"}${sick.length ? ` · not healthy: ${sick.join("; ")}` : ""}`);
        break;
      }
      case "slip":
        state.last_slip = { detector: data.detector, kind: data.kind, value: data.value, t: data.t, received: data.received, seen: serviceT };
        renderLastSlip();
        timeline.slip(data);
        // Seen across dropped frames or a pause: the slip happened while nobody watched.
        const gap = data.across_gap
          ? `, seen across a gap (${data.gap_frames} frames dropped, ${num(data.gap_seconds)} s)` : "";
        addEvent("slip", serviceT, `slip ${data.kind} by ${data.detector} (value ${num(data.value)})${gap}`);
        break;
      case "action":
        timeline.action(data);
        addEvent("action", serviceT, `action ${data.action} by ${data.controller}${typeof data.grip === "number" ? ` (grip ${num(data.grip)})` : ""}`);
        break;
      case "signal":
        timeline.signal(data);
        break;
      case "registered":
        state.registered = data.t ?? serviceNow();
        registration.textContent = `registered ${clock(state.registered)}`;
        registration.dataset.state = "ok";
        addEvent("worker", serviceT, "registered");
        break;
      case "removed":
        state.registered = null;
        registration.textContent = "not registered (yet)";
        registration.dataset.state = "bad";
        addEvent("worker", serviceT, "removed");
        break;
      default:
        break;
    }
  }

  const ticker = setInterval(() => { if (state) renderLastSlip(); }, 1000);
  signal.addEventListener("abort", () => clearInterval(ticker));

  follow(`/v1/robots/${encodeURIComponent(name)}/events`, { onEvent, onProblem: showError }, signal);
}

function num(v) {
  if (typeof v !== "number") return String(v ?? DASH);
  if (v !== 0 && (Math.abs(v) < 0.01 || Math.abs(v) >= 1e5)) return v.toExponential(2);
  return String(Math.round(v * 1000) / 1000);
}
