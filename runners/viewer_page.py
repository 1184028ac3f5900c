"""The HTML and script of the ``catomnav view`` page (``runners.viewer`` fills in plotly.js and the run's data).

The script keeps the Catoms' positions at the slider's step: forward it applies each step's motions,
backward it starts again from the nearest checkpoint (one every ``CHECK`` steps). On every change it
redraws the 3D scene (Catoms by group, the Catoms moving in this step ringed, trails, MM frames, the
target's frames, faults, the goal) and moves the cursor on the counters chart. When the page has drawn
it sets ``data-status="drawn"`` on ``<body>``; any script error, rejected promise or ``console.error`` sets
``data-status="error"`` and shows it (a headless browser test reads both).
"""

from __future__ import annotations

PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta http-equiv="Content-Security-Policy"
  content="default-src 'none'; script-src 'unsafe-inline' 'unsafe-eval'; style-src 'unsafe-inline'; img-src data: blob:">
<title>catomnav view</title>
<style>
body { font-family: sans-serif; margin: 8px; }
#controls { display: flex; gap: 10px; align-items: center; margin: 6px 0; }
#slider { flex: 1; }
#scene { width: 100%; height: 560px; }
#chart { width: 100%; height: 220px; }
#info { font-size: 13px; white-space: pre-wrap; min-height: 3em; }
#errors { color: #b00; }
</style></head>
<body data-status="loading">
<h3 id="title"></h3>
<div id="controls"><button id="play" type="button">play</button>
<input id="slider" type="range" min="0" value="0" step="1">
<span id="where"></span>
<select id="speed"><option value="400">slow</option><option value="120" selected>normal</option>
<option value="20">fast</option></select>
</div>
<div id="info"></div><div id="errors"></div>
<div id="scene"></div><div id="chart"></div>
<script>(function () {
  function failed(text) {
    document.body.dataset.status = "error";
    document.getElementById("errors").textContent += "error: " + text + "\\n";
  }
  window.addEventListener("error", function (e) { failed(e.message); });
  window.addEventListener("unhandledrejection", function (e) { failed(String(e.reason)); });
  const consoleError = console.error;
  console.error = function () { failed(Array.prototype.join.call(arguments, " ")); consoleError.apply(console, arguments); };
})();</script>
<script>@@PLOTLY@@</script>
<script type="application/json" id="data">@@DATA@@</script>
<script>
"use strict";
const D = JSON.parse(document.getElementById("data").textContent);
const N = D.t.length, CHECK = 64;
const start = D.pos.map(function (p) { return p.slice(); });
const checkpoints = [start];
let pos = start.map(function (p) { return p.slice(); }), at = 0, timer = null;
const trails = [];  // [step, catom, x, y, z] of every motion, in order (for the trails)
D.moves.forEach(function (flat, k) {
  for (let i = 0; i < flat.length; i += 4) trails.push([k + 1, flat[i], flat[i + 1], flat[i + 2], flat[i + 3]]);
});
function apply(k) {  // the motions of slider step k (1-based) onto pos
  const flat = D.moves[k - 1];
  for (let i = 0; i < flat.length; i += 4) pos[flat[i]] = [flat[i + 1], flat[i + 2], flat[i + 3]];
}
function seek(k) {
  if (k < at) {
    const c = Math.floor(k / CHECK);
    pos = checkpoints[Math.min(c, checkpoints.length - 1)].map(function (p) { return p.slice(); });
    at = Math.min(c, checkpoints.length - 1) * CHECK;
  }
  while (at < k) {
    at += 1; apply(at);
    if (at % CHECK === 0 && checkpoints.length === at / CHECK) checkpoints.push(pos.map(function (p) { return p.slice(); }));
  }
}
function xyz(points) {
  const x = [], y = [], z = [];
  points.forEach(function (p) { x.push(p ? p[0] : null); y.push(p ? p[1] : null); z.push(p ? p[2] : null); });
  return {x: x, y: y, z: z};
}
function scene3d() {
  const traces = [];
  if (D.frames.length) traces.push(Object.assign({type: "scatter3d", mode: "lines", name: "MM frames (start)",
    line: {color: "#888", width: 2}, hoverinfo: "skip"}, xyz(D.frames)));
  if (D.targets.length) traces.push(Object.assign({type: "scatter3d", mode: "lines", name: "MM frames (target)",
    line: {color: "#2ca02c", width: 3, dash: "dash"}, hoverinfo: "skip", visible: "legendonly"}, xyz(D.targets)));
  const byGroup = D.groups.map(function () { return []; }), names = D.groups.map(function () { return []; });
  pos.forEach(function (p, i) { byGroup[D.group[i]].push(p); names[D.group[i]].push("Catom " + D.ids[i]); });
  D.groups.forEach(function (g, k) {
    if (!byGroup[k].length) return;
    traces.push(Object.assign({type: "scatter3d", mode: "markers", name: g.name, text: names[k], hoverinfo: "text",
      marker: {size: k === 0 ? 5 : 7, color: g.colour, opacity: k === 0 ? 0.45 : 0.95, line: {color: "#444", width: 1}}},
      xyz(byGroup[k])));
  });
  const upto = trails.filter(function (m) { return m[0] <= at; }), shown = upto.slice(-D.trail_motions);
  const trimmed = shown.length < upto.length, path = {};
  shown.forEach(function (m) { (path[m[1]] = path[m[1]] || []).push([m[2], m[3], m[4]]); });
  const lines = D.groups.map(function () { return []; });
  Object.keys(path).forEach(function (i) {
    const line = lines[D.group[i]];
    if (!trimmed) line.push(D.pos[i]);
    path[i].forEach(function (p) { line.push(p); });
    line.push(null);
  });
  lines.forEach(function (l, k) {
    if (l.length) traces.push(Object.assign({type: "scatter3d", mode: "lines", name: D.groups[k].name + " paths",
      showlegend: false, line: {color: D.groups[k].colour, width: 3}, hoverinfo: "skip"}, xyz(l)));
  });
  if (at > 0 && D.moves[at - 1].length) {
    const now = [];
    for (let i = 0; i < D.moves[at - 1].length; i += 4) now.push(pos[D.moves[at - 1][i]]);
    traces.push(Object.assign({type: "scatter3d", mode: "markers", name: "moving in this step",
      marker: {size: 10, color: "rgba(0,0,0,0)", line: {color: "#000", width: 3}}, hoverinfo: "skip"}, xyz(now)));
  }
  const kinds = {connector: ["broken connectors", "diamond"], cell: ["faulty cells", "x"], module: ["dead modules", "square"]};
  Object.keys(kinds).forEach(function (kind) {
    const f = D.faults.filter(function (f) { return f.kind === kind && f.from <= at; });
    if (f.length) traces.push(Object.assign({type: "scatter3d", mode: "markers", name: kinds[kind][0],
      text: f.map(function (x) { return x.text; }), hoverinfo: "text",
      marker: {size: 6, symbol: kinds[kind][1], color: "#d62728"}}, xyz(f.map(function (x) { return x.at; }))));
  });
  if (D.goal) traces.push(Object.assign({type: "scatter3d", mode: "markers", name: "goal",
    marker: {size: 9, symbol: "diamond-open", color: "#daa520", line: {width: 3}}}, xyz([D.goal])));
  return traces;
}
const sceneLayout = {margin: {l: 0, r: 0, t: 0, b: 0}, uirevision: "keep", legend: {x: 0, y: 1},
  scene: {aspectmode: "data", xaxis: {title: "x"}, yaxis: {title: "y"}, zaxis: {title: "z"},
          camera: {eye: {x: 1.4, y: -1.6, z: 0.9}}}};
function chartData() {
  const t = D.t, motions = D.moves.map(function (m) { return m.length / 4; });
  const data = [
    {type: "bar", x: t, y: D.messages, name: "messages", marker: {color: "#9ecae1"}},
    {type: "scatter", mode: "lines", x: t, y: motions, name: "motions", yaxis: "y2", line: {color: "#e6550d"}},
  ];
  if (D.denied.some(function (n) { return n > 0; }))
    data.push({type: "scatter", mode: "lines", x: t, y: D.denied, name: "denied", yaxis: "y2",
      line: {color: "#756bb1", dash: "dot"}});
  return data;
}
const mostMotions = D.moves.reduce(function (most, m) { return Math.max(most, m.length / 4); }, 1);
function chartLayout() {
  const x = at > 0 ? D.t[at - 1] : 0;
  return {margin: {l: 50, r: 50, t: 10, b: 35}, legend: {orientation: "h"},
    xaxis: {title: D.time_unit + (D.every > 1 ? " (steps merged by " + D.every + ")" : "")},
    yaxis: {title: "messages"},
    yaxis2: {title: "motions", overlaying: "y", side: "right", rangemode: "tozero", dtick: mostMotions <= 10 ? 1 : null},
    shapes: [{type: "line", x0: x, x1: x, yref: "paper", y0: 0, y1: 1, line: {color: "#000", width: 1}}]};
}
function info() {
  const c = at > 0 ? D.counters[at - 1] : {}, kinds = at > 0 ? D.by_kind[at - 1] : {};
  const parts = Object.keys(kinds).map(function (k) { return k + " " + kinds[k]; });
  let text = D.time_unit + " " + (at > 0 ? D.t[at - 1] : 0) + " of " + (N ? D.t[N - 1] : 0);
  if (at > 0) text += ": " + D.moves[at - 1].length / 4 + " motion(s), " + D.messages[at - 1] + " message(s)"
    + (parts.length ? " (" + parts.join(", ") + ")" : "");
  const totals = Object.keys(c).map(function (k) { return k.replace(/_/g, " ") + " " + c[k]; });
  if (totals.length) text += "\\nso far: " + totals.join(", ");
  if (D.units) text += "  [" + D.units + " units]";
  if (at === N && D.result) text += "\\nresult: " + JSON.stringify(D.result);
  if (at === N && !D.result) text += "\\nthe run was interrupted (no result line)";
  return text;
}
function show(k) {
  seek(k);
  document.getElementById("slider").value = String(at);
  document.getElementById("where").textContent = D.time_unit + " " + (at > 0 ? D.t[at - 1] : 0);
  document.getElementById("info").textContent = info();
  return Promise.all([Plotly.react("scene", scene3d(), sceneLayout), Plotly.react("chart", chartData(), chartLayout())]);
}
function play() {
  const button = document.getElementById("play");
  if (timer !== null) { clearInterval(timer); timer = null; button.textContent = "play"; return; }
  if (at >= N) show(0);
  button.textContent = "pause";
  timer = setInterval(function () {
    if (at >= N) { play(); return; }
    show(at + 1);
  }, Number(document.getElementById("speed").value));
}
document.getElementById("title").textContent = D.title;
const slider = document.getElementById("slider");
slider.max = String(N);
slider.addEventListener("input", function () { show(Number(slider.value)); });
document.getElementById("play").addEventListener("click", play);
const first = Number((location.hash.match(/step=(\\d+)/) || [0, N])[1]);
show(Math.min(first, N)).then(function () {
  if (document.body.dataset.status !== "error") document.body.dataset.status = "drawn";
}, function (e) { document.body.dataset.status = "error"; document.getElementById("errors").textContent += String(e); });
</script>
</body></html>
"""


def page_html(plotly_js: str, data_json: str) -> str:
    """The page: ``plotly_js`` and ``data_json`` (a JSON text) embedded, nothing to fetch."""
    if "</script" in plotly_js.lower():
        raise ValueError("the plotly bundle holds a closing script tag")
    safe = data_json.replace("<", "\\u003c")  # no "</script>" can end the data block early
    before, rest = PAGE.split("@@PLOTLY@@")
    middle, after = rest.split("@@DATA@@")
    return before + plotly_js + middle + safe + after
