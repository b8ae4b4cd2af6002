// Edits from the page (only with `edit`): rank cells become inputs, parameters are set one at
// a time, and all of it collects into one pending list that is previewed (dry run) and then
// applied as one revision. Every write names the revision it was made against (If-Match);
// a 412 means someone else changed the KB first: say so, keep the pending list, never retry.

import { request, showError, clearError, ProblemError } from "./api.js";
import { h, fill, DASH } from "./dom.js";

export function mountEditor(host, ctx) {
  const pending = new Map(); // key -> change
  let version = 0; // bumps on every change to `pending`
  let previewed = -1; // the version a dry run succeeded for
  const ed = { editing: false, writing: null, rankInput, refresh, stale, rollback };

  const toggle = h("button", { type: "button", id: "edit-toggle", "aria-pressed": "false" }, "Edit ranks");
  const component = h("select", { id: "param-component", "aria-label": "component" });
  const paramName = h("select", { id: "param-name", "aria-label": "parameter" });
  const paramValue = h("input", { id: "param-value", type: "text", "aria-label": "value (JSON)", placeholder: "JSON value", size: 18, spellcheck: "false" });
  const paramAdd = h("button", { type: "button", id: "param-add" }, "Add");
  const list = h("ul", { id: "pending", class: "pending", "aria-label": "pending changes" });
  const message = h("input", { id: "edit-message", type: "text", required: true, placeholder: "why (kept in the history)", "aria-label": "message", size: 36, maxlength: 1000 });
  const preview = h("button", { type: "button", id: "edit-preview" }, "Preview");
  const apply = h("button", { type: "button", id: "edit-apply", class: "primary", disabled: true }, "Apply");
  const cancel = h("button", { type: "button", id: "edit-cancel" }, "Cancel");
  const status = h("div", { id: "edit-status", role: "status", "aria-live": "polite" });
  const impact = h("div", { id: "impact" });

  fill(host, h("section", { class: "panel", id: "edit-panel", "aria-labelledby": "edit-title" },
    h("h2", { id: "edit-title" }, "Edit"),
    h("div", { class: "row" }, toggle, h("span", { class: "muted small" }, "turns the rank cells above into inputs; ranks in one context must stay distinct")),
    h("div", { class: "row" }, h("label", { for: "param-component" }, "Parameter"), component, paramName, h("label", { for: "param-value", class: "visually-hidden" }, "value"), paramValue, paramAdd),
    h("h3", {}, "Pending changes"), list,
    h("div", { class: "row" }, h("label", { for: "edit-message" }, "Message"), message),
    h("div", { class: "row" }, preview, apply, cancel),
    status, impact));

  // ---- edit mode ----
  toggle.addEventListener("click", () => {
    ed.editing = !ed.editing;
    toggle.setAttribute("aria-pressed", String(ed.editing));
    toggle.textContent = ed.editing ? "Stop editing ranks" : "Edit ranks";
    ctx.renderMatrices();
  });

  function key(rowKind, row, colKind, col) {
    return `${rowKind}|${row}|${col}`;
  }

  /** The input for one rank cell; shows the pending value when there is one. */
  function rankInput(rowKind, row, colKind, col, original, td) {
    const k = key(rowKind, row, colKind, col);
    const change = pending.get(k);
    const input = h("input", {
      type: "number", min: 1, step: 1, class: "rank-input",
      dataset: { [rowKind]: row, [colKind]: col },
      "aria-label": `rank of ${row} for ${col}`,
    });
    input.value = change ? (change.op.startsWith("remove") ? "" : String(change.rank)) : original === null ? "" : String(original);
    td.classList.toggle("changed", !!change);
    input.addEventListener("input", () => {
      const raw = input.value.trim();
      td.classList.remove("invalid");
      let next = null;
      if (raw === "") {
        if (original !== null) next = rowKind === "detector"
          ? { op: "remove_detector_rank", detector: row, motion: col }
          : { op: "remove_controller_rank", controller: row, task: col };
      } else {
        const rank = Number(raw);
        if (!Number.isInteger(rank) || rank < 1) { td.classList.add("invalid"); return; }
        if (rank !== original) next = rowKind === "detector"
          ? { op: "set_detector_rank", detector: row, motion: col, rank }
          : { op: "set_controller_rank", controller: row, task: col, rank };
      }
      if (next) pending.set(k, next); else pending.delete(k);
      td.classList.toggle("changed", !!next);
      changed();
    });
    return input;
  }

  // ---- parameters ----
  function components() {
    return [...ctx.data.detectors.map((d) => ["detector", d]), ...ctx.data.controllers.map((c) => ["controller", c])];
  }
  function fillComponents() {
    const keep = component.value;
    const groups = { detector: h("optgroup", { label: "detectors" }), controller: h("optgroup", { label: "controllers" }) };
    for (const [kind, c] of components()) groups[kind].append(h("option", { value: c.name }, c.name));
    fill(component, groups.detector, groups.controller);
    if (keep && components().some(([, c]) => c.name === keep)) component.value = keep;
    fillNames();
  }
  function current() {
    return components().find(([, c]) => c.name === component.value)?.[1] ?? null;
  }
  function fillNames() {
    const keep = paramName.value;
    const c = current();
    fill(paramName, ...Object.keys(c?.parameters || {}).map((n) => h("option", { value: n }, n)));
    if (keep && c?.parameters && keep in c.parameters) paramName.value = keep;
    fillValue();
  }
  function fillValue() {
    const c = current();
    const pend = pending.get(`param|${component.value}|${paramName.value}`);
    const v = pend ? pend.value : c?.parameters?.[paramName.value];
    paramValue.value = v === undefined ? "" : JSON.stringify(v);
  }
  component.addEventListener("change", fillNames);
  paramName.addEventListener("change", fillValue);
  paramAdd.addEventListener("click", () => {
    const raw = paramValue.value.trim();
    if (!component.value || !paramName.value || raw === "") { say("bad", "choose a component and a parameter, and give a value"); return; }
    let value;
    try { value = JSON.parse(raw); } catch { value = raw; } // a bare word is a string
    const k = `param|${component.value}|${paramName.value}`;
    const original = current()?.parameters?.[paramName.value];
    if (JSON.stringify(original) === JSON.stringify(value)) pending.delete(k);
    else pending.set(k, { op: "set_parameter", component: component.value, name: paramName.value, value });
    changed();
  });

  // ---- the pending list ----
  function describe(c) {
    switch (c.op) {
      case "set_detector_rank": return `rank of ${c.detector} for ${c.motion} → ${c.rank}`;
      case "set_controller_rank": return `rank of ${c.controller} for ${c.task} → ${c.rank}`;
      case "remove_detector_rank": return `remove rank of ${c.detector} for ${c.motion}`;
      case "remove_controller_rank": return `remove rank of ${c.controller} for ${c.task}`;
      case "set_parameter": return `${c.component}.${c.name} = ${JSON.stringify(c.value)}`;
      default: return JSON.stringify(c);
    }
  }
  function renderPending() {
    const items = [...pending].map(([k, c]) => {
      const remove = h("button", { type: "button", class: "pending-remove", "aria-label": `remove: ${describe(c)}` }, "✕");
      remove.addEventListener("click", () => {
        pending.delete(k);
        changed();
        if (ed.editing) ctx.renderMatrices();
        fillValue();
      });
      return h("li", { dataset: { op: c.op } }, h("span", {}, describe(c)), " ", remove);
    });
    if (!items.length) items.push(h("li", { class: "muted" }, "none"));
    list.replaceChildren(...items);
  }
  function changed() {
    version++;
    renderPending();
    updateButtons();
  }
  function updateButtons() {
    apply.disabled = !(pending.size > 0 && previewed === version);
    preview.disabled = pending.size === 0;
    cancel.disabled = pending.size === 0;
  }

  cancel.addEventListener("click", () => {
    pending.clear();
    impact.replaceChildren();
    say(null, "");
    changed();
    ctx.renderMatrices();
    fillValue();
  });

  // ---- status messages ----
  function say(kind, text, ...extra) {
    status.className = kind ? `status-${kind}` : "";
    fill(status, text ? h("p", {}, text) : null, ...extra);
  }

  // ---- writing ----
  async function write(path, body, dryRun, label) {
    const msg = message.value.trim();
    if (!msg) {
      say("bad", "a message is needed: say why (it is kept in the history)");
      message.focus();
      return null;
    }
    clearError();
    say("busy", `${label}: checking the change against the knowledge base's gate…`);
    let done;
    ed.writing = new Promise((resolve) => { done = resolve; });
    try {
      const { data } = await request(path, {
        method: "POST", body, headers: { "If-Match": ctx.etag },
        query: { dry_run: dryRun ? "true" : undefined, message: msg },
      });
      if (!dryRun) {
        // Reload before releasing `writing`, so our own revision event is seen as ours.
        // The write stands even if the reload fails (that is shown on its own).
        try { await ctx.reload(); } catch (exc) { showError(exc); }
      }
      return data;
    } catch (exc) {
      showError(exc);
      await problem(exc, label);
      return null;
    } finally {
      done();
      ed.writing = null;
    }
  }

  async function problem(exc, label) {
    if (!(exc instanceof ProblemError)) return;
    if (exc.status === 412) {
      let now = null;
      try { now = (await request("/v1/kb")).data; } catch { /* the notice stands without it */ }
      stale(now?.kb_revision, now?.revision?.author);
      return;
    }
    if (exc.status === 422) {
      const errs = (exc.problem.errors || []).map((e) => h("li", {}, h("code", {}, e.field ?? ""), ` ${e.message ?? ""}`));
      say("bad", `${label} rejected: ${exc.problem.detail ?? exc.problem.title}`, h("ul", { class: "errors" }, errs));
      if (exc.problem.impact) renderImpact(exc.problem.impact, "rejected change");
      return;
    }
    say("bad", `${label} failed: ${exc.problem.detail ?? exc.problem.title}`);
  }

  /** Someone else's revision: keep the pending list, offer a reload. */
  function stale(number, author) {
    const reloadButton = h("button", { type: "button", id: "edit-reload" }, "Reload");
    reloadButton.addEventListener("click", async () => {
      reloadButton.disabled = true;
      try {
        await ctx.reload();
        previewed = -1;
        updateButtons();
        impact.replaceChildren();
        say("ok", `reloaded revision ${ctx.revision}; your pending changes are kept: preview them again`);
      } catch (exc) {
        showError(exc);
        reloadButton.disabled = false;
      }
    });
    const now = number !== undefined && number !== null ? ` (now revision ${number}${author ? ` by ${author}` : ""})` : "";
    previewed = -1;
    updateButtons();
    say("stale", `stale: the knowledge base changed since you loaded it${now}: reload to see it; your pending changes are kept`, reloadButton);
  }

  preview.addEventListener("click", async () => {
    const at = version;
    preview.disabled = true;
    const data = await write("/v1/kb/changes", { changes: [...pending.values()] }, true, "preview");
    preview.disabled = pending.size === 0;
    if (!data) { updateButtons(); return; }
    if (at === version) previewed = version;
    renderImpact(data.impact, `dry run against revision ${data.kb_revision}`);
    say("ok", `preview of ${pending.size} change${pending.size === 1 ? "" : "s"}: nothing changed yet; apply to make it revision ${data.kb_revision + 1}`);
    updateButtons();
  });

  apply.addEventListener("click", async () => {
    apply.disabled = true;
    const n = pending.size;
    const data = await write("/v1/kb/changes", { changes: [...pending.values()] }, false, "apply");
    if (!data) { updateButtons(); return; }
    pending.clear();
    previewed = -1;
    message.value = ""; // the next change needs its own reason
    changed();
    ctx.renderMatrices();
    fillValue();
    renderImpact(data.impact, `applied as revision ${data.kb_revision}`);
    if (data.applied === false) say("ok", `nothing changed: revision ${data.kb_revision} already says so`);
    else say("ok", `applied as revision ${data.kb_revision} (${n} change${n === 1 ? "" : "s"}${data.pushed?.length ? `; pushed to ${data.pushed.join(", ")}` : ""})`);
  });

  /** Roll back to an earlier revision (history.js asks after its own confirm). */
  async function rollback(number) {
    const msg = message.value.trim() || `rollback to revision ${number}`;
    if (!message.value.trim()) message.value = msg;
    const data = await write("/v1/kb/rollback", { kb_revision: number }, false, "rollback");
    if (!data) return false;
    renderImpact(data.impact, `rolled back to revision ${number}`);
    if (data.applied === false) say("ok", `nothing to roll back: revision ${data.kb_revision} already has the content of revision ${number}`);
    else say("ok", `rolled back to revision ${number}: applied as revision ${data.kb_revision}`);
    if (message.value === msg) message.value = "";
    return true;
  }

  // ---- the impact of a change ----
  function renderImpact(imp, heading) {
    if (!imp) { impact.replaceChildren(); return; }
    const changedDecisions = imp.decisions?.changed || [];
    const parts = [h("h3", {}, `Impact: ${heading}`)];
    const cases = imp.cases || { passed: 0, failed: [] };
    parts.push(h("p", { class: "small" },
      `${changedDecisions.length} decision${changedDecisions.length === 1 ? "" : "s"} change`,
      imp.decisions ? ` (of ${imp.decisions.compared} compared, strategy ${imp.decisions.strategy})` : "",
      `; decision cases: ${cases.passed} passed, ${(cases.failed || []).length} failed`,
      imp.files?.length ? `; files: ${imp.files.join(", ")}` : ""));
    if (changedDecisions.length) {
      parts.push(h("div", { class: "table-box" }, h("table", { class: "grid small", id: "impact-decisions" },
        h("thead", {}, h("tr", {}, ["motion", "task", "before", "after"].map((x) => h("th", { scope: "col" }, x)))),
        h("tbody", {}, changedDecisions.map((c) => h("tr", { dataset: { motion: c.motion, task: c.task } },
          h("td", {}, c.motion), h("td", {}, c.task), h("td", {}, choice(c.before)), h("td", { class: "after" }, choice(c.after))))))));
    }
    const robots = imp.robots || [];
    parts.push(h("h4", {}, `Robots (${robots.length})`));
    parts.push(h("ul", { id: "impact-robots", class: "small" }, robots.length ? robots.map((r) => h("li", { dataset: { robot: r.robot } },
      h("strong", {}, r.robot), `: ${choice(r.before)} → ${choice(r.after)}`,
      h("span", { class: "muted" }, r.pushed ? " (pushed to its worker)" : r.worker_connected === false ? " (worker offline: not pushed)" : " (not pushed)"))) : h("li", { class: "muted" }, "no robot changes decision")));
    if ((cases.failed || []).length) {
      parts.push(h("h4", {}, "Failed decision cases"), h("ul", { class: "errors small" }, cases.failed.map((p) => h("li", {}, h("code", {}, p.location ?? ""), ` ${p.message ?? ""}`))));
    }
    if ((imp.parameters || []).length) parts.push(h("p", { class: "small" }, `parameters change for: ${imp.parameters.join(", ")}`));
    impact.replaceChildren(...parts);
  }

  function choice(c) {
    if (!c) return "no decision";
    return `${c.detector ?? DASH} + ${c.controller ?? DASH}`;
  }

  function refresh() {
    fillComponents();
    renderPending();
    updateButtons();
  }

  refresh();
  return ed;
}
