// The page's entry: hash routes (#/fleet, #/robot/<name>, #/kb), the header's sign-in and
// connection status. Each view gets an AbortSignal that ends its streams when it is left.

import { refresh, onAuthChange, canRead, who } from "./auth.js";
import { onStreamStatus } from "./sse.js";
import { clearError } from "./api.js";
import { h, fill } from "./dom.js";
import { mountFleet, stats } from "./fleet.js";
import { mountRobot } from "./robot.js";
import { mountKb } from "./kb.js";

window.slipkbStats = stats;

const main = document.getElementById("main");
let current = null; // AbortController of the mounted view

function route() {
  const hash = location.hash || "#/fleet";
  const robot = /^#\/robot\/(.+)$/.exec(hash);
  if (robot) {
    let name;
    try { name = decodeURIComponent(robot[1]); } catch { name = robot[1]; }
    return { view: "robot", name };
  }
  if (hash === "#/kb") return { view: "kb" };
  return { view: "fleet" };
}

function mount() {
  current?.abort();
  current = new AbortController();
  const signal = current.signal;
  const r = route();
  for (const a of document.querySelectorAll("#nav a")) {
    const here = a.dataset.view === r.view;
    if (here) a.setAttribute("aria-current", "page");
    else a.removeAttribute("aria-current");
  }
  if (!who) return; // whoami answers first
  if (!canRead()) {
    document.title = "slipkb: sign in";
    fill(main, h("section", { id: "signin-needed", class: "panel" },
      h("h1", {}, "Sign in"),
      h("p", {}, "This service needs a token to read: enter it in the box at the top right. It is kept for this tab only.")));
    document.getElementById("token-input")?.focus();
    return;
  }
  if (r.view === "robot") {
    document.title = `slipkb: ${r.name}`;
    mountRobot(main, r.name, signal);
  } else if (r.view === "kb") {
    document.title = "slipkb: knowledge base";
    mountKb(main, signal);
  } else {
    document.title = "slipkb: fleet";
    mountFleet(main, signal);
  }
}

window.addEventListener("hashchange", () => {
  clearError();
  mount();
  main.focus({ preventScroll: true });
});

onAuthChange(mount);

onStreamStatus((text, level) => {
  const el = document.getElementById("connection");
  el.textContent = text;
  el.dataset.state = level;
});

document.getElementById("error-close").addEventListener("click", clearError);

refresh();
