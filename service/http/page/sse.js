// Server-sent events read through fetch(): EventSource cannot send an Authorization header.
// Every (re)connect starts with a `state` event that replaces what the view had, so a
// reconnect after a drop or after `lost` needs nothing but reconnecting.

import { authHeaders, ProblemError } from "./api.js";

const status = { streams: new Map(), listeners: new Set() };

/** Subscribe to the connection status of all streams: fn(summaryText, level). */
export function onStreamStatus(fn) {
  status.listeners.add(fn);
  fn(...summary());
}

function summary() {
  const states = [...status.streams.values()];
  if (!states.length) return ["no live stream", "idle"];
  if (states.every((s) => s.state === "open")) return ["live", "open"];
  const bad = states.find((s) => s.state !== "open");
  return [bad.text, bad.state];
}

function report(id, state, text) {
  if (state === null) status.streams.delete(id);
  else status.streams.set(id, { state, text });
  const [t, level] = summary();
  for (const fn of status.listeners) fn(t, level);
}

let nextId = 1;

/**
 * Follow an SSE stream until `signal` aborts.
 * handlers: onEvent(type, data, id), onConnect() (before the first event of each connection),
 * onProblem(ProblemError) for an HTTP error answer (401, 403, ...).
 * Reconnects after 1 s, 2 s, ... up to 10 s.
 */
export function follow(path, handlers, signal) {
  const id = nextId++;
  let attempt = 0;
  const name = path;

  async function once() {
    const response = await fetch(path, {
      headers: authHeaders({ Accept: "text/event-stream" }),
      cache: "no-store",
      signal,
    });
    if (!response.ok) {
      let problem;
      try { problem = await response.json(); } catch { problem = { title: response.statusText, detail: `GET ${path}: HTTP ${response.status}` }; }
      throw new ProblemError(response.status, problem, response.headers);
    }
    report(id, "open", `live (${name})`);
    attempt = 0;
    handlers.onConnect?.();
    const reader = response.body.getReader();
    const decoder = new TextDecoder();
    let buffer = "";
    for (;;) {
      const { value, done } = await reader.read();
      if (done) break;
      buffer += decoder.decode(value, { stream: true });
      // Events end with a blank line; the last piece may be incomplete.
      let cut;
      while ((cut = blankLine(buffer)) !== null) {
        const [end, skip] = cut;
        const block = buffer.slice(0, end);
        buffer = buffer.slice(end + skip);
        if (dispatch(block) === "lost") { handlers.onLost?.(); return "lost"; }
      }
    }
    return "ended";
  }

  function dispatch(block) {
    let type = "message";
    let data = "";
    let eventId = null;
    for (const line of block.split(/\r\n|\r|\n/)) {
      if (!line || line.startsWith(":")) continue; // heartbeat / comment
      const colon = line.indexOf(":");
      const field = colon < 0 ? line : line.slice(0, colon);
      let value = colon < 0 ? "" : line.slice(colon + 1);
      if (value.startsWith(" ")) value = value.slice(1);
      if (field === "event") type = value;
      else if (field === "data") data += (data ? "\n" : "") + value;
      else if (field === "id") eventId = value;
    }
    if (!data && type === "message") return null;
    if (type === "lost") return "lost"; // fell behind: reconnect for a fresh state
    let parsed = null;
    try { parsed = data ? JSON.parse(data) : null; } catch { return null; }
    handlers.onEvent(type, parsed, eventId);
    return null;
  }

  signal.addEventListener("abort", () => report(id, null), { once: true });
  (async () => {
    while (!signal.aborted) {
      try {
        report(id, "connecting", `connecting (${name})`);
        const why = await once();
        if (signal.aborted) break;
        report(id, "retry", why === "lost" ? `fell behind, refetching (${name})` : `stream ended, reconnecting (${name})`);
        if (why === "lost") { attempt = 0; continue; }
      } catch (exc) {
        if (signal.aborted || exc.name === "AbortError") break;
        if (exc instanceof ProblemError) handlers.onProblem?.(exc);
        report(id, "retry", `disconnected: ${exc.message} (${name})`);
        if (exc instanceof ProblemError && exc.status >= 400 && exc.status < 500 && exc.status !== 408 && exc.status !== 429) {
          // Asking again cannot help (a wrong token, no such route or robot name); the
          // sign-in or the next view starts a new stream.
          report(id, "error", `stopped: ${exc.message}`);
          return;
        }
      }
      attempt += 1;
      const wait = Math.min(10, attempt) * 1000;
      await sleep(wait, signal);
    }
  })();
}

function blankLine(buffer) {
  const m = /\r\n\r\n|\n\n|\r\r/.exec(buffer);
  return m ? [m.index, m[0].length] : null;
}

function sleep(ms, signal) {
  return new Promise((resolve) => {
    const timer = setTimeout(resolve, ms);
    signal.addEventListener("abort", () => { clearTimeout(timer); resolve(); }, { once: true });
  });
}
