// A detector's perception graph as SVG: components as boxes (sensors and processing styled
// apart), typed ports on their edges (in on the left, out on the right), connections as
// arrows from port to port, the detector's output port marked. Layered left to right by the
// longest path from the components nothing feeds (the sensors); 2-5 components need no more.

import { s } from "./dom.js";

const BOX_W = 196;
const GAP_X = 64;
const GAP_Y = 18;
const HEAD = 24;
const ROW = 16;
const PAD = 14;
const OUT_LABEL = 64; // room right of the last layer for the "output" mark

let serial = 0;

export function perceptionGraph(detector) {
  const comps = detector.components || [];
  const conns = detector.connections || [];
  const byName = new Map(comps.map((c) => [c.name, c]));

  // Longest path from a component without inputs (memoised, cycle-safe).
  const layer = new Map();
  const visiting = new Set();
  const depth = (name) => {
    if (layer.has(name)) return layer.get(name);
    if (visiting.has(name)) return 0;
    visiting.add(name);
    let d = 0;
    for (const c of conns) if (c.target === name && byName.has(c.source)) d = Math.max(d, depth(c.source) + 1);
    visiting.delete(name);
    layer.set(name, d);
    return d;
  };
  comps.forEach((c) => depth(c.name));

  const layers = [];
  for (const c of comps) (layers[layer.get(c.name)] ||= []).push(c);

  // Place: boxes of one layer stacked; order by where their sources sit (one barycentre pass).
  const pos = new Map(); // name -> {x, y, w, h, ports: Map(port -> {x, y, dir})}
  const sizes = (c) => {
    const ins = c.ports.filter((p) => p.direction === "in");
    const outs = c.ports.filter((p) => p.direction !== "in");
    return { ins, outs, h: HEAD + (ins.length + outs.length) * ROW + 8 };
  };
  let height = 0;
  const columnHeights = layers.map((list) => list.reduce((sum, c) => sum + sizes(c).h, 0) + GAP_Y * (list.length - 1));
  const tallest = Math.max(0, ...columnHeights);
  layers.forEach((list, i) => {
    if (i > 0) {
      const centre = (c) => {
        const ys = conns.filter((k) => k.target === c.name && pos.has(k.source)).map((k) => pos.get(k.source).y);
        return ys.length ? ys.reduce((a, b) => a + b, 0) / ys.length : 0;
      };
      list.sort((a, b) => centre(a) - centre(b) || a.name.localeCompare(b.name));
    } else {
      list.sort((a, b) => a.name.localeCompare(b.name));
    }
    let y = PAD + (tallest - columnHeights[i]) / 2;
    const x = PAD + i * (BOX_W + GAP_X);
    for (const c of list) {
      const { ins, outs, h } = sizes(c);
      const ports = new Map();
      ins.forEach((p, k) => ports.set(p.name, { x, y: y + HEAD + k * ROW + ROW / 2, dir: "in", port: p }));
      outs.forEach((p, k) => ports.set(p.name, { x: x + BOX_W, y: y + HEAD + (ins.length + k) * ROW + ROW / 2, dir: "out", port: p }));
      pos.set(c.name, { x, y, w: BOX_W, h, ports, comp: c });
      y += h + GAP_Y;
    }
    height = Math.max(height, y - GAP_Y + PAD);
  });
  const width = PAD * 2 + layers.length * BOX_W + Math.max(0, layers.length - 1) * GAP_X + OUT_LABEL;

  const id = `arrow-${++serial}`;
  const svg = s("svg", {
    class: "graph", viewBox: `0 0 ${width} ${Math.max(height, 40)}`, width, height: Math.max(height, 40),
    role: "img", "aria-label": `perception graph of ${detector.name}: ${comps.length} components, ${conns.length} connections`,
  });
  svg.append(s("defs", {}, s("marker", { id, viewBox: "0 0 10 10", refX: 9, refY: 5, markerWidth: 7, markerHeight: 7, orient: "auto-start-reverse" },
    s("path", { d: "M0,0 L10,5 L0,10 z", class: "arrow-head" }))));

  // Connections first, so boxes and ports sit on top.
  for (const c of conns) {
    const a = pos.get(c.source)?.ports.get(c.source_port);
    const b = pos.get(c.target)?.ports.get(c.target_port);
    if (!a || !b) continue;
    const dx = Math.max(24, (b.x - a.x) / 2);
    const path = s("path", { class: "edge", d: `M${a.x + 4},${a.y} C${a.x + dx},${a.y} ${b.x - dx},${b.y} ${b.x - 5},${b.y}`, "marker-end": `url(#${id})` });
    path.append(s("title", { text: `${c.source}.${c.source_port} → ${c.target}.${c.target_port} (${a.port.data_type})` }));
    svg.append(path);
  }

  const output = detector.output || {};
  for (const { x, y, w, h, ports, comp } of pos.values()) {
    const g = s("g", { class: `comp comp-${comp.kind === "sensor" ? "sensor" : "processing"}` });
    g.append(s("title", { text: `${comp.name} (${comp.kind})` }));
    g.append(s("rect", { x, y, width: w, height: h, rx: comp.kind === "sensor" ? 12 : 3 }));
    g.append(s("text", { x: x + 8, y: y + 16, class: "comp-name", text: comp.name }));
    g.append(s("text", { x: x + w - 8, y: y + 16, class: "comp-kind", "text-anchor": "end", text: comp.kind }));
    for (const [name, p] of ports) {
      const isOutput = comp.name === output.component && name === output.port;
      const port = s("g", { class: `port port-${p.dir}${isOutput ? " port-output" : ""}` });
      port.append(s("title", { text: `${name}: ${p.port.data_type} (${p.dir})` }));
      port.append(s("rect", { x: p.x - 4, y: p.y - 4, width: 8, height: 8 }));
      port.append(s("text", {
        x: p.dir === "in" ? p.x + 9 : p.x - 9, y: p.y + 4, class: "port-type",
        "text-anchor": p.dir === "in" ? "start" : "end", text: p.port.data_type,
      }));
      if (isOutput) port.append(s("text", { x: p.x + 10, y: p.y + 4, class: "output-mark", text: "▶ output" }));
      g.append(port);
    }
    svg.append(g);
  }
  return svg;
}
