// The revision history: a page of revisions at a time, one revision's file and decision
// diffs on demand, and (with `edit`) a rollback behind a small inline confirm.

import { request, showError, clearError } from "./api.js";
import { can } from "./auth.js";
import { h, fill, DASH } from "./dom.js";

export function mountHistory(host, ctx) {
  const list = h("ul", { id: "revisions", class: "revisions" });
  const more = h("button", { type: "button", id: "revisions-more", hidden: true }, "Older revisions");
  const note = h("p", { class: "muted small", hidden: true });
  const detail = h("div", { id: "revision-detail", tabindex: "-1" });
  let nextBefore = null;
  let newest = null;

  fill(host, h("section", { class: "panel", "aria-labelledby": "history-title" },
    h("h2", { id: "history-title" }, "History"), note, list, more, detail));

  more.addEventListener("click", () => load(nextBefore, true));

  async function load(before, append) {
    try {
      const { data } = await request("/v1/kb/revisions", { query: { before }, signal: ctx.signal });
      if (!append) { list.replaceChildren(); newest = data.kb_revision; }
      for (const r of data.revisions || []) list.append(item(r));
      nextBefore = data.next_before ?? null;
      more.hidden = nextBefore === null;
    } catch (exc) {
      showError(exc);
    }
  }

  function item(r) {
    const n = r.kb_revision;
    const show = h("button", { type: "button", class: "revision-show", dataset: { revision: n }, "aria-controls": "revision-detail" }, "Show");
    show.addEventListener("click", () => open(n));
    const li = h("li", { dataset: { revision: n } },
      h("div", { class: "rev-head" },
        h("strong", {}, `#${n}`), " ", h("time", {}, (r.time || "").replace("T", " ").replace("Z", " UTC")),
        " ", h("span", { class: "muted" }, `by ${r.author ?? "?"}`)),
      h("div", { class: "rev-message" }, r.message || DASH),
      h("div", { class: "rev-files muted small" }, (r.files || []).join(", ")),
      h("div", { class: "row" }, show));
    if (can("edit") && ctx.editor && n !== newest) {
      const rollback = h("button", { type: "button", class: "rollback", dataset: { revision: n } }, `Roll back to #${n}`);
      rollback.addEventListener("click", () => confirmRollback(li, n, rollback));
      li.lastElementChild.append(rollback);
    }
    return li;
  }

  /** An inline confirm (no window.confirm): one question at a time. */
  function confirmRollback(li, n, trigger) {
    document.getElementById("rollback-confirm-box")?.remove();
    const yes = h("button", { type: "button", id: "rollback-confirm", class: "primary" }, `Yes, roll back to #${n}`);
    const no = h("button", { type: "button", id: "rollback-cancel" }, "Cancel");
    const box = h("div", { id: "rollback-confirm-box", class: "confirm", role: "group", "aria-label": "confirm rollback" },
      h("p", {}, `Make a new revision with the content of revision ${n}? The robots get the decisions it gives.`), yes, no);
    no.addEventListener("click", () => { box.remove(); trigger.focus(); });
    yes.addEventListener("click", async () => {
      yes.disabled = true;
      const ok = await ctx.editor.rollback(n);
      box.remove();
      if (!ok) trigger.focus();
    });
    li.append(box);
    yes.focus();
  }

  async function open(n) {
    fill(detail, h("p", { class: "muted" }, `loading revision ${n}…`));
    try {
      clearError();
      const { data } = await request(`/v1/kb/revisions/${n}`, { signal: ctx.signal });
      renderDetail(data);
      detail.focus();
    } catch (exc) {
      fill(detail);
      showError(exc);
    }
  }

  function renderDetail(r) {
    const diff = r.diff || {};
    const parts = [
      h("h3", {}, `Revision ${r.kb_revision}: ${r.message || DASH}`),
      h("p", { class: "muted small" }, `${r.time ?? ""} by ${r.author ?? "?"}; ${diff.from ? `compared with revision ${diff.from}` : "the first revision"}`),
    ];
    const changed = diff.decisions?.changed || [];
    parts.push(h("h4", {}, `Decisions that change (${changed.length})`));
    if (changed.length) {
      parts.push(h("div", { class: "table-box" }, h("table", { class: "grid small", id: "revision-decisions" },
        h("thead", {}, h("tr", {}, ["motion", "task", "before", "after"].map((x) => h("th", { scope: "col" }, x)))),
        // The sensors of the compared case go in the row's title: the column is narrow.
        h("tbody", {}, changed.map((c) => h("tr", { title: `sensors: ${(c.sensors || []).join(", ") || DASH}` },
          h("td", {}, c.motion), h("td", {}, c.task),
          h("td", {}, choice(c.before)), h("td", { class: "after" }, choice(c.after))))))));
    } else parts.push(h("p", { class: "muted small" }, "none"));
    for (const f of diff.files || []) {
      parts.push(h("h4", {}, `${f.path} `, h("span", { class: "muted" }, `(${f.status ?? "changed"})`)));
      parts.push(diffBlock(f.diff || ""));
    }
    fill(detail, ...parts);
  }

  function refresh() {
    if (ctx.readOnly) {
      note.hidden = false;
      note.textContent = "No history: the service serves the packaged knowledge base (read-only).";
      list.replaceChildren();
      more.hidden = true;
      return;
    }
    note.hidden = true;
    load(undefined, false);
  }

  return { refresh };
}

function choice(c) {
  if (!c) return "no decision";
  return `${c.detector ?? DASH} + ${c.controller ?? DASH}`;
}

/** A unified diff in a <pre>, one span per line so + and - lines get their colour. */
function diffBlock(text) {
  const pre = h("pre", { class: "diff" });
  for (const line of text.split("\n")) {
    let cls = "";
    if (line.startsWith("+++") || line.startsWith("---")) cls = "diff-file";
    else if (line.startsWith("@@")) cls = "diff-hunk";
    else if (line.startsWith("+")) cls = "diff-add";
    else if (line.startsWith("-")) cls = "diff-del";
    pre.append(h("span", { class: cls || null }, line), "\n");
  }
  return pre;
}
