// The robot's live timeline on a <canvas>, like `slipkb demo`'s figure: four bands (task,
// motion, detector, controller) over the last 60 s, and below them the slip signal as
// value/threshold (detectors differ in units) with the threshold at ±1, slip events (red)
// and controller actions. X is the service's clock; drawing happens at most once per
// animation frame, and only when something changed or the window slid noticeably.

import { serviceNow } from "./api.js";
import { hue, clock } from "./dom.js";

const WINDOW = 60; // seconds shown
const KEEP = 70; // seconds kept (a little more, so the left edge is never empty)
const BANDS = ["task", "motion", "detector", "controller"];

// Light, readable fills (the demo's palette family); dark text on all of them.
const PALETTE = ["#aec7e8", "#ffbb78", "#98df8a", "#ff9896", "#c5b0d5", "#c49c94", "#f7b6d2", "#dbdb8d", "#9edae5", "#c7c7c7"];
// Stronger colours for lines (one per detector).
const LINES = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#7f7f7f", "#d62728"];

// The names of the packaged knowledge base get the colours of `slipkb demo`'s figure, so the
// page and the PNG read alike; other names get a stable colour from their hash.
const KNOWN_FILL = {
  force_slip_detector: "#ff9896", tactile_slip_detector: "#aec7e8", combined_slip_detector: "#c5b0d5",
  tighten_on_slip_controller: "#98df8a", hand_over_controller: "#ffbb78",
  force_minimising_controller: "#dbdb8d", place_controller: "#9edae5",
  pick: "#dbdb8d", carry: "#9edae5", hand_over: "#f7b6d2", place: "#c49c94",
  hold: "#c7c7c7", grasp: "#98df8a", move_arm: "#c5b0d5", move_base: "#aec7e8", release: "#ffbb78",
};
const KNOWN_LINE = { force_slip_detector: "#d62728", tactile_slip_detector: "#1f77b4", combined_slip_detector: "#9467bd" };

const colourOf = (name, list) => (list === PALETTE ? KNOWN_FILL : KNOWN_LINE)[name] ?? list[hue(name) % list.length];

export class Timeline {
  constructor(canvas) {
    this.canvas = canvas;
    this.bands = Object.fromEntries(BANDS.map((b) => [b, []])); // [{t, name}]
    this.points = []; // {t, y, detector}
    this.slips = []; // {t, kind, detector}
    this.actions = []; // {t, action}
    this.dirty = true;
    this.lastDraw = 0;
    this.frame = 0;
    this.stopped = false;
    this.resize = new ResizeObserver(() => { this.fit(); this.dirty = true; });
    this.resize.observe(canvas.parentElement);
    this.fit();
    this.loop = this.loop.bind(this);
    this.frame = requestAnimationFrame(this.loop);
  }

  stop() {
    this.stopped = true;
    cancelAnimationFrame(this.frame);
    this.resize.disconnect();
  }

  /** Size the backing store by devicePixelRatio so lines stay sharp. */
  fit() {
    const box = this.canvas.parentElement.getBoundingClientRect();
    const width = Math.max(320, Math.floor(box.width));
    const height = 340;
    const dpr = window.devicePixelRatio || 1;
    this.width = width;
    this.height = height;
    this.canvas.width = Math.round(width * dpr);
    this.canvas.height = Math.round(height * dpr);
    this.canvas.style.width = `${width}px`;
    this.canvas.style.height = `${height}px`;
    this.dpr = dpr;
  }

  /** A band's value from time t on (a new segment only when the name changes). */
  set(band, name, t = serviceNow()) {
    const list = this.bands[band];
    const last = list[list.length - 1];
    if (last && last.name === (name ?? null)) return;
    list.push({ t, name: name ?? null });
    this.dirty = true;
  }

  /** Start over from a state: every band begins now with the state's value (the page
   * does not know what came before, so the left of the window stays empty). */
  reset(values) {
    const now = serviceNow();
    for (const b of BANDS) this.bands[b] = [{ t: now, name: values[b] ?? null }];
    this.dirty = true;
  }

  signal(ev) {
    if (!Array.isArray(ev.points) || !ev.points.length) return;
    const threshold = typeof ev.threshold === "number" && ev.threshold !== 0 ? Math.abs(ev.threshold) : null;
    if (threshold === null) return;
    const received = typeof ev.received === "number" ? ev.received : serviceNow();
    const tLast = typeof ev.t === "number" ? ev.t : ev.points[ev.points.length - 1][0];
    for (const [t, value] of ev.points) {
      if (typeof value !== "number") continue;
      this.points.push({ t: received - (tLast - t), y: value / threshold, detector: ev.detector });
    }
    this.dirty = true;
  }

  slip(ev) {
    this.slips.push({ t: typeof ev.received === "number" ? ev.received : serviceNow(), kind: ev.kind, detector: ev.detector });
    this.dirty = true;
  }

  action(ev) {
    this.actions.push({ t: typeof ev.received === "number" ? ev.received : serviceNow(), action: ev.action });
    this.dirty = true;
  }

  prune(now) {
    const cut = now - KEEP;
    const drop = (list) => { let i = 0; while (i < list.length && list[i].t < cut) i++; if (i) list.splice(0, i); };
    drop(this.points);
    drop(this.slips);
    drop(this.actions);
    for (const b of BANDS) {
      const list = this.bands[b];
      // Keep the last segment that began before the cut: it covers the left edge.
      let i = 0;
      while (i + 1 < list.length && list[i + 1].t < cut) i++;
      if (i) list.splice(0, i);
    }
  }

  loop(ts) {
    if (this.stopped) return;
    // Sliding by one pixel takes about WINDOW/width seconds; no need to redraw faster.
    const slide = (WINDOW * 1000) / Math.max(1, this.width - 100);
    if (this.dirty || ts - this.lastDraw > Math.max(50, slide)) {
      this.draw();
      this.lastDraw = ts;
      this.dirty = false;
    }
    this.frame = requestAnimationFrame(this.loop);
  }

  draw() {
    const { canvas, width, height, dpr } = this;
    const ctx = canvas.getContext("2d");
    const css = getComputedStyle(canvas);
    const fg = css.getPropertyValue("--fg").trim() || "#222";
    const muted = css.getPropertyValue("--muted").trim() || "#777";
    const grid = css.getPropertyValue("--grid").trim() || "#ddd";
    const bg = css.getPropertyValue("--panel").trim() || "#fff";
    const slipColour = css.getPropertyValue("--slip").trim() || "#d62728";
    const font = `12px ${css.fontFamily}`;

    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.fillStyle = bg;
    ctx.fillRect(0, 0, width, height);
    ctx.font = font;
    ctx.textBaseline = "middle";

    const now = serviceNow();
    this.prune(now);
    const left = 92, right = width - 12;
    const t0 = now - WINDOW;
    const x = (t) => left + ((t - t0) / WINDOW) * (right - left);

    // ---- bands ----
    const bandH = 22, gap = 4, top = 6;
    BANDS.forEach((band, i) => {
      const y = top + i * (bandH + gap);
      ctx.fillStyle = muted;
      ctx.textAlign = "right";
      ctx.fillText(band, left - 8, y + bandH / 2);
      const list = this.bands[band];
      for (let k = 0; k < list.length; k++) {
        const seg = list[k];
        const a = Math.max(left, x(seg.t));
        const b = Math.min(right, k + 1 < list.length ? x(list[k + 1].t) : right);
        if (b <= a) continue;
        if (seg.name === null) {
          ctx.strokeStyle = grid;
          ctx.strokeRect(a + 0.5, y + 0.5, b - a - 1, bandH - 1);
          continue;
        }
        ctx.fillStyle = colourOf(seg.name, PALETTE);
        ctx.fillRect(a, y, b - a - 1, bandH);
        const label = band === "detector" || band === "controller" ? shortName(seg.name) : seg.name;
        if (b - a > 30) {
          ctx.save();
          ctx.beginPath();
          ctx.rect(a, y, b - a - 1, bandH);
          ctx.clip();
          ctx.fillStyle = "#111";
          ctx.textAlign = "center";
          ctx.fillText(label, (a + b) / 2, y + bandH / 2 + 0.5);
          ctx.restore();
        }
      }
    });

    // ---- signal plot ----
    const plotTop = top + BANDS.length * (bandH + gap) + 14;
    const plotBottom = height - 26;
    const visible = this.points.filter((p) => p.t >= t0);
    let lo = -1.5, hi = 1.5;
    for (const p of visible) { if (p.y < lo) lo = p.y; if (p.y > hi) hi = p.y; }
    lo = Math.max(lo, -10); hi = Math.min(hi, 10);
    const pad = (hi - lo) * 0.05;
    lo -= pad; hi += pad;
    const y = (v) => plotBottom - ((Math.min(hi, Math.max(lo, v)) - lo) / (hi - lo)) * (plotBottom - plotTop);

    ctx.strokeStyle = grid;
    ctx.lineWidth = 1;
    ctx.strokeRect(left + 0.5, plotTop + 0.5, right - left - 1, plotBottom - plotTop);
    // Y ticks
    ctx.fillStyle = muted;
    ctx.textAlign = "right";
    const step = niceStep((hi - lo) / 5);
    for (let v = Math.ceil(lo / step) * step; v <= hi; v += step) {
      const yy = Math.round(y(v)) + 0.5;
      ctx.strokeStyle = grid;
      ctx.beginPath(); ctx.moveTo(left, yy); ctx.lineTo(right, yy); ctx.stroke();
      ctx.fillText(formatTick(v), left - 6, yy);
    }
    ctx.save();
    ctx.translate(14, (plotTop + plotBottom) / 2);
    ctx.rotate(-Math.PI / 2);
    ctx.textAlign = "center";
    ctx.fillText("signal / threshold", 0, 0);
    ctx.restore();
    // Threshold lines at ±1
    ctx.setLineDash([5, 4]);
    ctx.strokeStyle = fg;
    for (const v of [1, -1]) {
      if (v < lo || v > hi) continue;
      const yy = Math.round(y(v)) + 0.5;
      ctx.beginPath(); ctx.moveTo(left, yy); ctx.lineTo(right, yy); ctx.stroke();
    }
    ctx.setLineDash([]);
    ctx.fillStyle = fg;
    ctx.textAlign = "left";
    ctx.fillText("threshold (±1)", left + 6, y(1) - 8);

    // Signal lines, one run per detector, broken at gaps.
    ctx.lineWidth = 1.5;
    let prev = null;
    for (const p of visible) {
      const px = x(p.t), py = y(p.y);
      if (!prev || prev.detector !== p.detector || p.t - prev.t > 1.5) {
        if (prev) ctx.stroke();
        ctx.strokeStyle = colourOf(p.detector || "?", LINES);
        ctx.beginPath();
        ctx.moveTo(px, py);
      } else ctx.lineTo(px, py);
      prev = p;
    }
    if (prev) ctx.stroke();
    ctx.lineWidth = 1;

    // Slip events: red line and triangle at the top.
    for (const s of this.slips) {
      if (s.t < t0) continue;
      const xx = Math.round(x(s.t)) + 0.5;
      ctx.strokeStyle = slipColour;
      ctx.globalAlpha = 0.5;
      ctx.beginPath(); ctx.moveTo(xx, plotTop); ctx.lineTo(xx, plotBottom); ctx.stroke();
      ctx.globalAlpha = 1;
      ctx.fillStyle = slipColour;
      ctx.beginPath();
      ctx.moveTo(xx - 5, plotTop + 1); ctx.lineTo(xx + 5, plotTop + 1); ctx.lineTo(xx, plotTop + 9);
      ctx.closePath(); ctx.fill();
    }
    // Controller actions: diamonds at the bottom with their name.
    ctx.textAlign = "center";
    ctx.font = `11px ${css.fontFamily}`;
    let lastLabel = -Infinity;
    for (const a of this.actions) {
      if (a.t < t0) continue;
      const xx = x(a.t), yy = plotBottom - 8;
      ctx.fillStyle = actionColour(a.action);
      ctx.beginPath();
      ctx.moveTo(xx, yy - 5); ctx.lineTo(xx + 5, yy); ctx.lineTo(xx, yy + 5); ctx.lineTo(xx - 5, yy);
      ctx.closePath(); ctx.fill();
      if (xx - lastLabel > 46) {
        ctx.fillStyle = fg;
        ctx.fillText(a.action, xx, yy - 12);
        lastLabel = xx;
      }
    }
    ctx.font = font;

    // ---- time axis: service clock, a tick every 10 s ----
    ctx.fillStyle = muted;
    ctx.textAlign = "center";
    ctx.strokeStyle = grid;
    for (let t = Math.ceil(t0 / 10) * 10; t <= now; t += 10) {
      const xx = Math.round(x(t)) + 0.5;
      ctx.beginPath(); ctx.moveTo(xx, plotBottom); ctx.lineTo(xx, plotBottom + 4); ctx.stroke();
      ctx.fillText(clock(t), xx, plotBottom + 14);
    }
    if (!visible.length) {
      ctx.fillStyle = muted;
      ctx.textAlign = "center";
      ctx.fillText("no slip signal in the last 60 s (the worker sends it while a detector runs)", (left + right) / 2, (plotTop + plotBottom) / 2 + 16);
    }
  }
}

function shortName(name) {
  return name.replace(/_(slip_detector|controller)$/, "");
}

function actionColour(action) {
  if (action === "release") return "#ff7f0e";
  if (action === "tighten") return "#2ca02c";
  return "#7f7f7f";
}

function niceStep(raw) {
  const p = Math.pow(10, Math.floor(Math.log10(raw)));
  const m = raw / p;
  return (m < 1.5 ? 1 : m < 3.5 ? 2 : m < 7.5 ? 5 : 10) * p;
}

function formatTick(v) {
  const r = Math.round(v * 100) / 100;
  return Object.is(r, -0) ? "0" : String(r);
}
