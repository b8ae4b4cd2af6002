// Who the page is signed in as (GET /v1/whoami) and what that allows. Views render a control
// only when `can(role)` says so: a control the token may not use is not shown at all.

import { request, getToken, setToken, showError, clearError, onProblem, ProblemError } from "./api.js";
import { h, fill } from "./dom.js";

/** The last answer of /v1/whoami (null before the first). */
export let who = null;

const changeListeners = new Set();

/** fn() after every sign-in, sign-out or whoami refresh. */
export function onAuthChange(fn) {
  changeListeners.add(fn);
}

// A 401 from any request (a wrong, expired or revoked token): show it (done by showError),
// drop the token and ask whoami again as nobody, which re-renders the views.
onProblem((err) => {
  if (err instanceof ProblemError && err.status === 401 && getToken()) {
    setToken(null);
    refresh();
  }
});

/** May the current caller do `role` (on `robot`, for plan)? */
export function can(role, robot = null) {
  if (!who) return false;
  if (!who.roles.includes(role)) return false;
  if (role === "plan" && robot !== null && Array.isArray(who.robots)) return who.robots.includes(robot);
  return true;
}

/** Can the page read at all (signed in, local, or anonymous reading allowed)? */
export function canRead() {
  if (!who) return false;
  return who.local || who.authenticated || !who.tokens_required || who.anonymous_read;
}

export async function refresh() {
  try {
    const { data } = await request("/v1/whoami");
    who = normalise(data);
  } catch (exc) {
    if (exc instanceof ProblemError && exc.status === 401 && getToken()) {
      showError(exc); // the listener below drops the token and asks again
      return;
    }
    if (exc instanceof ProblemError && exc.status === 404) {
      // A service older than /v1/whoami has no tokens: everyone is admin.
      who = normalise({ local: true, roles: ["read", "plan", "edit", "admin"] });
      renderBox();
      for (const fn of changeListeners) fn();
      return;
    }
    showError(exc);
    who = normalise({ authenticated: false, roles: [], tokens_required: true, anonymous_read: false, local: false });
  }
  renderBox();
  for (const fn of changeListeners) fn();
}

function normalise(data) {
  return {
    authenticated: !!data.authenticated,
    subject: data.subject ?? null,
    roles: Array.isArray(data.roles) ? data.roles : [],
    robots: Array.isArray(data.robots) ? data.robots : null,
    local: !!data.local,
    tokens_required: !!data.tokens_required,
    anonymous_read: !!data.anonymous_read,
  };
}

/** The sign-in box in the header (#signin). */
function renderBox() {
  const box = document.getElementById("signin");
  if (who.local) {
    fill(box, h("span", { id: "signin-state", class: "muted", text: "local service, no sign-in" }));
    return;
  }
  if (who.authenticated) {
    const roles = who.roles.join(", ") || "no roles";
    fill(box,
      h("span", { id: "signin-state", text: `signed in as ${who.subject ?? "?"} (${roles})` }),
      h("button", { type: "button", id: "signout", on: { click: signOut } }, "Sign out"));
    return;
  }
  const input = h("input", {
    type: "password", id: "token-input", autocomplete: "off", spellcheck: "false",
    placeholder: "token", "aria-label": "access token", size: 22,
  });
  const form = h("form", { id: "signin-form", class: "signin-form" },
    input, h("button", { type: "submit", id: "signin-button" }, "Sign in"));
  form.addEventListener("submit", (ev) => {
    ev.preventDefault();
    const token = input.value.trim();
    if (!token) { input.focus(); return; }
    clearError();
    setToken(token);
    refresh();
  });
  const note = who.anonymous_read ? "read-only without a token" : "a token is needed";
  fill(box, form, h("span", { id: "signin-state", class: "muted", text: note }));
}

function signOut() {
  setToken(null);
  refresh();
}
