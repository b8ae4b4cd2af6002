// Talking to the service: the token (for this tab only), JSON requests, RFC 9457 problems,
// the #error banner, and the service's clock as seen from here.

const TOKEN_KEY = "slipkb.token";

export function getToken() {
  return sessionStorage.getItem(TOKEN_KEY);
}

export function setToken(token) {
  if (token) sessionStorage.setItem(TOKEN_KEY, token);
  else sessionStorage.removeItem(TOKEN_KEY);
}

/** Headers every request carries: the bearer token when there is one. */
export function authHeaders(extra = {}) {
  const headers = { Accept: "application/json", ...extra };
  const token = getToken();
  if (token) headers.Authorization = `Bearer ${token}`;
  return headers;
}

/** An error answer: `problem` is the RFC 9457 body (or one made up for a network failure). */
export class ProblemError extends Error {
  constructor(status, problem, headers) {
    super(problem.detail || problem.title || `HTTP ${status}`);
    this.status = status;
    this.problem = problem;
    this.headers = headers;
  }
}

/**
 * One request. Returns {data, headers, status}; throws ProblemError for any non-2xx answer.
 * opts: method, body (JSON-encoded), headers, query (object), signal.
 */
export async function request(path, opts = {}) {
  const { method = "GET", body, headers = {}, query, signal } = opts;
  let url = path;
  if (query) {
    const params = new URLSearchParams();
    for (const [k, v] of Object.entries(query)) if (v !== undefined && v !== null) params.set(k, v);
    const qs = params.toString();
    if (qs) url += (url.includes("?") ? "&" : "?") + qs;
  }
  const init = { method, headers: authHeaders(headers), signal, cache: "no-store" };
  if (body !== undefined) {
    init.body = JSON.stringify(body);
    init.headers["Content-Type"] = "application/json";
  }
  let response;
  try {
    response = await fetch(url, init);
  } catch (exc) {
    if (exc.name === "AbortError") throw exc;
    throw new ProblemError(0, { title: "Network error", detail: `${method} ${path}: the service did not answer (${exc.message})` }, new Headers());
  }
  const text = await response.text();
  let data = null;
  if (text) {
    try { data = JSON.parse(text); } catch { data = text; }
  }
  if (!response.ok) {
    const problem = data && typeof data === "object" ? data
      : { title: response.statusText, status: response.status, detail: `${method} ${path}: HTTP ${response.status}` };
    throw new ProblemError(response.status, problem, response.headers);
  }
  return { data, headers: response.headers, status: response.status };
}

// ---- the #error banner --------------------------------------------------------------------

const listeners = new Set();

/** Called with every problem shown (auth uses it to drop a wrong token). */
export function onProblem(fn) {
  listeners.add(fn);
}

/** Show a problem (or any error) in #error; never swallowed. */
export function showError(err) {
  if (err && err.name === "AbortError") return;
  const banner = document.getElementById("error");
  const problem = err instanceof ProblemError ? err.problem : { title: "Error", detail: String(err && err.message || err) };
  const status = err instanceof ProblemError ? err.status : null;
  const title = banner.querySelector(".error-title");
  const detail = banner.querySelector(".error-detail");
  const list = banner.querySelector(".error-list");
  title.textContent = [status ? String(status) : null, problem.title].filter(Boolean).join(" ");
  detail.textContent = problem.detail || "";
  list.replaceChildren();
  for (const e of problem.errors || []) {
    const li = document.createElement("li");
    const field = document.createElement("code");
    field.textContent = e.field ?? "";
    li.append(field, ` ${e.message ?? ""}`);
    if (e.valid && e.valid.length) li.append(` (valid: ${[].concat(e.valid).join(", ")})`);
    list.append(li);
  }
  banner.hidden = false;
  for (const fn of listeners) fn(err);
}

export function clearError() {
  document.getElementById("error").hidden = true;
}

// ---- the service's clock --------------------------------------------------------------------

// Events carry `t` in the service's Unix seconds; the page draws "now" on that clock, so a
// browser whose clock is off by seconds still slides the timeline and ages slips right.
let offset = 0; // service - browser, seconds
let haveOffset = false;

/** Learn from a service timestamp just received (takes the smallest lag seen, roughly). */
export function observeServiceTime(t) {
  if (typeof t !== "number" || !isFinite(t) || t < 1e9) return;
  const candidate = t - Date.now() / 1000;
  // An event can only be older than "now", so the largest candidate is the closest to the truth.
  if (!haveOffset || candidate > offset) {
    offset = candidate;
    haveOffset = true;
  } else {
    offset += (candidate - offset) * 0.01; // drift slowly towards later answers
  }
}

/** The service's "now", Unix seconds. */
export function serviceNow() {
  return Date.now() / 1000 + offset;
}
