// The knowledge-base view: ranking matrices, strategy, history, detectors (perception graphs),
// controllers and contexts. Edits (edits.js) and the history (history.js) hang off the same
// context object, so a reload after an apply redraws everything from one place.

import { request, showError, clearError, ProblemError } from "./api.js";
import { can } from "./auth.js";
import { follow } from "./sse.js";
import { h, fill, DASH } from "./dom.js";
import { perceptionGraph } from "./graph.js";
import { mountEditor } from "./edits.js";
import { mountHistory } from "./history.js";

export function mountKb(root, signal) {
  const ctx = {
    data: null, // {detectors, controllers, motions, tasks, strategies, kb}
    etag: null, // ETag of GET /v1/kb when the view (re)loaded: the revision edits are made against
    revision: null, // its number
    readOnly: false, // the packaged KB: no history, no edits
    signal,
    reload,
    editor: null,
    history: null,
  };

  const info = h("p", { id: "kb-revision", class: "muted" }, "loading…");
  const readOnlyNote = h("p", { id: "kb-readonly", class: "note", hidden: true });
  const rankDetectors = h("div", { class: "table-box" });
  const rankControllers = h("div", { class: "table-box" });
  const strategy = h("div", { id: "strategy" });
  const detectors = h("div", { id: "detectors", class: "cards" });
  const controllers = h("div", { id: "controllers", class: "cards" });
  const contexts = h("div", { id: "contexts", class: "cards" });
  const editHost = h("div", { id: "edit-host" });
  const historyHost = h("div", { id: "history-host" });

  fill(root,
    h("section", { id: "kb-view", "aria-labelledby": "kb-title" },
      h("div", { class: "toolbar" }, h("h1", { id: "kb-title" }, "Knowledge base"), info),
      readOnlyNote,
      h("div", { class: "kb-grid" },
        h("div", { class: "kb-main" },
          h("section", { class: "panel", "aria-labelledby": "rank-title" },
            h("h2", { id: "rank-title" }, "Ranking matrices"),
            h("p", { class: "muted small" }, "Rank 1 is preferred. Hover (or focus) a cell for its counts and provenance."),
            h("h3", {}, "Detectors × motion contexts"), rankDetectors,
            h("h3", {}, "Controllers × task contexts"), rankControllers),
          editHost),
        h("div", { class: "kb-side" },
          h("section", { class: "panel", "aria-labelledby": "strategy-title" }, h("h2", { id: "strategy-title" }, "Strategy"), strategy),
          historyHost)),
      h("section", { class: "panel", "aria-labelledby": "detectors-title" }, h("h2", { id: "detectors-title" }, "Detectors"), detectors),
      h("section", { class: "panel", "aria-labelledby": "controllers-title" }, h("h2", { id: "controllers-title" }, "Controllers"), controllers),
      h("section", { class: "panel", "aria-labelledby": "contexts-title" }, h("h2", { id: "contexts-title" }, "Contexts"), contexts)));

  async function reload() {
    const get = (path) => request(path, { signal });
    const [d, c, m, t, st] = await Promise.all([
      get("/v1/detectors"), get("/v1/controllers"), get("/v1/motion-contexts"), get("/v1/task-contexts"), get("/v1/strategies"),
    ]);
    let kb = null;
    try {
      const answer = await get("/v1/kb");
      kb = answer.data;
      ctx.etag = answer.headers.get("ETag");
      ctx.revision = kb.kb_revision;
      ctx.readOnly = false;
    } catch (exc) {
      if (!(exc instanceof ProblemError && exc.status === 409)) throw exc;
      ctx.readOnly = true;
      ctx.etag = null;
      ctx.revision = null;
      readOnlyNote.textContent = `Read-only: ${exc.problem.detail || exc.problem.title}`;
    }
    readOnlyNote.hidden = !ctx.readOnly;
    ctx.data = {
      detectors: d.data.detectors || [],
      controllers: c.data.controllers || [],
      motions: (m.data.motion_contexts || []).map((x) => x.name),
      tasks: (t.data.task_contexts || []).map((x) => x.name),
      motionContexts: m.data.motion_contexts || [],
      taskContexts: t.data.task_contexts || [],
      strategies: st.data,
      kb,
    };
    render();
  }
  ctx.renderMatrices = renderMatrices;

  function render() {
    const { kb } = ctx.data;
    if (kb) {
      const r = kb.revision || {};
      info.textContent = `revision ${kb.kb_revision} (${kb.kb_hash}) by ${r.author ?? "?"}, ${r.time ?? ""}: ${r.message ?? ""}`;
      if (kb.disk && kb.disk.status !== "clean") {
        info.textContent += ` — hand edits on disk refused: ${(kb.disk.files || []).join(", ")}`;
      }
    } else {
      info.textContent = `packaged knowledge base (${ctx.data.strategies.kb_hash ?? "?"})`;
    }
    renderMatrices();
    renderStrategy();
    renderDetectors();
    renderControllers();
    renderContexts();
    if (!ctx.editor && can("edit") && !ctx.readOnly) ctx.editor = mountEditor(editHost, ctx);
    else if (ctx.editor) ctx.editor.refresh();
    if (!ctx.history) ctx.history = mountHistory(historyHost, ctx);
    ctx.history.refresh();
  }

  // ---- ranking matrices ----
  function renderMatrices() {
    const { detectors: ds, controllers: cs, motions, tasks } = ctx.data;
    const editing = ctx.editor?.editing ?? false;
    fill(rankDetectors, matrix("rank-detectors", "detector", "motion", ds, motions, editing));
    fill(rankControllers, matrix("rank-controllers", "controller", "task", cs, tasks, editing));
  }

  function matrix(id, rowKind, colKind, items, columns, editing) {
    const head = h("tr", {}, h("th", { scope: "col" }, `${rowKind} \\ ${colKind}`), columns.map((c) => h("th", { scope: "col" }, c)));
    const body = h("tbody");
    for (const item of items) {
      const ranks = new Map((item.rankings || []).map((r) => [r.context, r]));
      const tr = h("tr", {}, h("th", { scope: "row" }, item.name));
      for (const col of columns) {
        const r = ranks.get(col) || null;
        const td = h("td", { class: "rank", dataset: { [rowKind]: item.name, [colKind]: col }, title: provenance(r) });
        if (editing) td.append(ctx.editor.rankInput(rowKind, item.name, colKind, col, r ? r.rank : null, td));
        else {
          td.textContent = r ? String(r.rank) : "";
          if (r) td.tabIndex = 0; // the title shows on hover; focus makes it reachable by keyboard
        }
        if (r && r.rank === 1) td.classList.add("best");
        tr.append(td);
      }
      body.append(tr);
    }
    return h("table", { id, class: "grid matrix" }, h("thead", {}, head), body);
  }

  function provenance(r) {
    if (!r) return "no rank";
    const count = (a, b) => (a === null || a === undefined ? "—" : `${a}/${b ?? "—"}`);
    const lines = [`rank ${r.rank}`];
    if (r.false_positives !== null || r.true_positives !== null) {
      lines.push(`false positives / negative trials: ${count(r.false_positives, r.negative_trials)}`);
      lines.push(`true positives / positive trials: ${count(r.true_positives, r.positive_trials)}`);
    } else lines.push("no trial counts");
    if (r.source) lines.push(`source: ${r.source}`);
    return lines.join("\n");
  }

  // ---- strategy ----
  function renderStrategy() {
    const st = ctx.data.strategies;
    const children = [
      h("p", {}, "current ", h("strong", { id: "strategy-current" }, st.current ?? DASH), h("span", { class: "muted" }, ` (default ${st.default ?? DASH})`)),
      h("p", { class: "muted small" }, `available: ${(st.strategies || []).join(", ")}`),
    ];
    if (can("admin")) {
      const select = h("select", { id: "strategy-select", "aria-label": "strategy" }, (st.strategies || []).map((n) => h("option", { value: n }, n)));
      select.value = st.current;
      const button = h("button", { type: "button", id: "strategy-set" }, "Switch");
      button.addEventListener("click", async () => {
        button.disabled = true;
        try {
          clearError();
          await request("/v1/strategy", { method: "PUT", body: { strategy: select.value } });
          const { data } = await request("/v1/strategies", { signal });
          ctx.data.strategies = data;
          renderStrategy();
        } catch (exc) {
          showError(exc);
          button.disabled = false;
        }
      });
      children.push(h("div", { class: "row" }, h("label", { for: "strategy-select" }, "Switch to "), select, button));
    }
    fill(strategy, ...children);
  }

  // ---- detectors, controllers, contexts ----
  function renderDetectors() {
    // A graph of three or more layers needs the whole row to be readable.
    fill(detectors, ...ctx.data.detectors.map((d) => h("figure", { class: layers(d) >= 3 ? "card wide" : "card", dataset: { detector: d.name } },
      h("figcaption", {}, h("strong", {}, d.name), h("span", { class: "muted" }, ` → ${d.output_type ?? "?"}; sensors: ${(d.sensors || []).join(", ") || DASH}`)),
      h("div", { class: "graph-box" }, perceptionGraph(d)),
      parameterTable(d.parameters))));
  }

  function layers(d) {
    // Components that feed and are fed make a third layer (sensor -> processing -> fusion).
    const fed = new Set((d.connections || []).map((c) => c.target));
    const feeds = new Set((d.connections || []).map((c) => c.source));
    return (d.components || []).some((c) => fed.has(c.name) && feeds.has(c.name)) ? 3 : 2;
  }

  function renderControllers() {
    fill(controllers, ...ctx.data.controllers.map((c) => h("figure", { class: "card", dataset: { controller: c.name } },
      h("figcaption", {}, h("strong", {}, c.name)),
      h("p", { class: "small" }, "input ", h("code", {}, c.input?.port ?? DASH), ": ", h("span", { class: "type" }, c.input?.data_type ?? DASH)),
      parameterTable(c.parameters))));
  }

  function renderContexts() {
    const motion = h("table", { class: "grid small" },
      h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "motion context"), h("th", { scope: "col" }, "label"))),
      h("tbody", {}, ctx.data.motionContexts.map((m) => h("tr", {}, h("th", { scope: "row" }, m.name), h("td", {}, m.label ?? "")))));
    const task = h("table", { class: "grid small" },
      h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "task context"), h("th", { scope: "col" }, "label"), h("th", { scope: "col" }, "miss cost"), h("th", { scope: "col" }, "false-alarm cost"))),
      h("tbody", {}, ctx.data.taskContexts.map((t) => h("tr", {}, h("th", { scope: "row" }, t.name), h("td", {}, t.label ?? ""), h("td", { class: "num" }, String(t.miss_cost ?? DASH)), h("td", { class: "num" }, String(t.false_alarm_cost ?? DASH))))));
    fill(contexts, h("div", { class: "table-box" }, motion), h("div", { class: "table-box" }, task));
  }

  // ---- a new revision while the view is open ----
  follow("/v1/events", {
    onEvent: (type, data) => {
      if (type !== "revision" || !data) return;
      const number = data.kb_revision ?? data.revision?.kb_revision;
      Promise.resolve(ctx.editor?.writing).then(() => {
        if (signal.aborted || number === undefined || (ctx.revision !== null && number <= ctx.revision)) return;
        if (ctx.editor) ctx.editor.stale(number, data.revision?.author);
        else reload().catch(showError);
      });
    },
    onProblem: showError,
  }, signal);

  reload().catch(showError);
}

export function parameterTable(parameters) {
  const entries = Object.entries(parameters || {});
  if (!entries.length) return h("p", { class: "muted small" }, "no parameters");
  return h("div", { class: "table-box" }, h("table", { class: "grid small params" },
    h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "parameter"), h("th", { scope: "col" }, "value"))),
    h("tbody", {}, entries.map(([k, v]) => h("tr", {}, h("th", { scope: "row" }, k), h("td", {}, h("code", {}, JSON.stringify(v))))))));
}
