"""The dashboard's one page: HTML, CSS and a little JavaScript, all inline (no network).

The script polls ``/status.json`` every second and keeps one card per session (level colour,
latency in frames and ms, confidence, decision, reason, last update, a plot of latency and
confidence over the kept history) and the alarm history. Data is only ever put into the page
as text (``textContent``), never as markup.
"""
from __future__ import annotations

__all__ = ["PAGE"]

PAGE = r"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>actsync live monitor</title>
<style>
:root { --ok: #2e7d32; --warn: #ef8f00; --error: #c62828; --stale: #78909c;
        --ink: #1f2933; --muted: #616e7c; --line: #d9e2ec; --bg: #f5f7fa; }
* { box-sizing: border-box; }
body { margin: 0; font: 14px/1.4 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif;
       color: var(--ink); background: var(--bg); }
header.top { display: flex; align-items: baseline; gap: 16px; padding: 14px 24px;
             background: #fff; border-bottom: 1px solid var(--line); }
header.top h1 { font-size: 18px; margin: 0; }
#conn { color: var(--muted); }
#conn.down { color: var(--error); font-weight: 600; }
main { padding: 18px 24px; }
#cards { display: grid; grid-template-columns: repeat(auto-fill, minmax(380px, 1fr));
         gap: 16px; }
#empty { color: var(--muted); }
.card { background: #fff; border: 1px solid var(--line); border-left: 8px solid var(--stale);
        border-radius: 6px; padding: 12px 16px; }
.card[data-level="OK"] { border-left-color: var(--ok); }
.card[data-level="WARN"] { border-left-color: var(--warn); }
.card[data-level="ERROR"] { border-left-color: var(--error); }
.card header { display: flex; justify-content: space-between; align-items: center; }
.card h2 { font-size: 16px; margin: 0; }
.badge { color: #fff; background: var(--stale); border-radius: 4px; padding: 1px 8px;
         font-weight: 700; font-size: 12px; letter-spacing: .04em; }
.card[data-level="OK"] .badge { background: var(--ok); }
.card[data-level="WARN"] .badge { background: var(--warn); }
.card[data-level="ERROR"] .badge { background: var(--error); }
.big { font-size: 26px; font-weight: 650; margin: 6px 0 0; }
.big .latency { color: var(--muted); font-size: 18px; font-weight: 500; margin-left: 8px; }
.direction { color: var(--muted); margin-bottom: 6px; }
dl { display: grid; grid-template-columns: auto 1fr auto 1fr; gap: 2px 10px; margin: 6px 0; }
dt { color: var(--muted); }
dd { margin: 0; font-variant-numeric: tabular-nums; }
.message { margin: 6px 0 2px; }
.transport { margin: 4px 0 0; color: var(--muted); font-size: 12px; }
.reason { margin: 0 0 6px; color: var(--muted); font-size: 13px; }
svg.plot { width: 100%; height: auto; display: block; }
svg.plot text { font-size: 10px; fill: var(--muted); }
.legend { font-size: 12px; color: var(--muted); }
.legend .lat { color: #1565c0; } .legend .conf { color: #8e24aa; }
.legend a.report { color: var(--muted); }
section.alarms { margin-top: 22px; }
section.alarms h2 { font-size: 15px; }
table { border-collapse: collapse; width: 100%; background: #fff; }
th, td { text-align: left; padding: 4px 8px; border-bottom: 1px solid var(--line); }
th { color: var(--muted); font-weight: 600; }
td.level { font-weight: 700; }
td.level.OK { color: var(--ok); } td.level.WARN { color: var(--warn); }
td.level.ERROR { color: var(--error); } td.level.STALE { color: var(--stale); }
footer { color: var(--muted); padding: 0 24px 18px; font-size: 12px; }
</style>
</head>
<body data-polls="0">
<header class="top"><h1>actsync live monitor</h1><span id="conn">connecting&hellip;</span></header>
<main>
  <div id="cards"></div>
  <p id="empty">No actsync sessions seen on /diagnostics yet. Is <code>actsync monitor</code>
    running on this ROS domain?</p>
  <section class="alarms">
    <h2>Alarm history</h2>
    <table id="alarms"><thead><tr><th>time</th><th>session</th><th>level</th>
      <th>message</th></tr></thead><tbody></tbody></table>
  </section>
</main>
<footer>Data: <a href="status.json">/status.json</a>, refreshed every second.</footer>
<script>
"use strict";
const SVGNS = "http://www.w3.org/2000/svg";
const W = 400, H = 170, L = 46, R = 30, T = 8, B = 24;

function el(tag, cls, text) {
  const e = document.createElement(tag);
  if (cls) e.className = cls;
  if (text !== undefined) e.textContent = text;
  return e;
}
function svg(tag, attrs) {
  const e = document.createElementNS(SVGNS, tag);
  for (const k in attrs) e.setAttribute(k, attrs[k]);
  return e;
}
function fmt(x, digits) {
  return (x === null || x === undefined) ? "n/a" : String(Number(x.toFixed(digits)));
}
function clock(stamp) {
  if (!stamp) return "";
  const d = new Date(stamp * 1000);
  return d.toLocaleTimeString([], {hour12: false});
}
function ago(s) {
  if (s < 60) return s.toFixed(0) + " s ago";
  if (s < 3600) return (s / 60).toFixed(0) + " min ago";
  return (s / 3600).toFixed(1) + " h ago";
}
function direction(f) {
  if (f === null || f === undefined) return "no estimate yet";
  if (f === 0) return "commands and state aligned";
  const n = Math.abs(f);
  return "commands " + (f < 0 ? "lead" : "lag") + " the state by " + n + " frame" +
         (n === 1 ? "" : "s");
}

function transport(t) {
  // one row: the rates, the header-stamp latency, what was dropped, the gaps
  const hz = (x) => x === null || x === undefined ? "n/a" : fmt(x, 1) + " Hz";
  const lat = t.stamp_latency_ms === null || t.stamp_latency_ms === undefined ? "n/a"
    : fmt(t.stamp_latency_ms, 1) + " ms (p95 " + fmt(t.stamp_latency_p95_ms, 1) + ")";
  return "state " + hz(t.state_rate_hz) + " \u00b7 commands " + hz(t.command_rate_hz) +
         " \u00b7 stamp latency " + lat + " \u00b7 dropped " + (t.dropped ?? 0) +
         " \u00b7 gaps " + (t.gaps ?? 0);
}

function card(name) {
  const c = el("section", "card");
  c.dataset.session = name;
  const h = el("header");
  h.append(el("h2", "name", name), el("span", "badge"));
  const big = el("div", "big");
  big.append(el("span", "shift"), el("span", "latency"));
  const dl = el("dl");
  for (const [label, cls] of [["confidence", "confidence"], ["decision", "decision"],
                              ["updated", "updated"], ["stamp", "stamp"]]) {
    dl.append(el("dt", null, label), el("dd", cls));
  }
  const legend = el("div", "legend");
  legend.append(el("span", "lat", "\u2014 latency (ms)"), document.createTextNode("   "),
                el("span", "conf", "- - confidence"));
  const more = el("a", "report", "last audit report (JSON)");
  more.href = "report/" + encodeURIComponent(name) + ".json";
  legend.append(document.createTextNode("   \u00b7   "), more);
  c.append(h, big, el("div", "direction"), dl, el("p", "transport"), el("p", "message"),
           el("p", "reason"),
           svg("svg", {"class": "plot", viewBox: "0 0 " + W + " " + H}), legend);
  return c;
}

function path(points) {
  // points: [x, y|null]; a null breaks the line
  let d = "", pen = false;
  for (const [x, y] of points) {
    if (y === null || !isFinite(y)) { pen = false; continue; }
    d += (pen ? "L" : "M") + x.toFixed(1) + " " + y.toFixed(1) + " ";
    pen = true;
  }
  return d;
}

function plot(node, s, historyS) {
  while (node.firstChild) node.removeChild(node.firstChild);
  const hist = s.history || [];
  const pw = W - L - R, ph = H - T - B;
  node.append(svg("rect", {x: L, y: T, width: pw, height: ph, fill: "#fbfcfd",
                           stroke: "#d9e2ec"}));
  if (!hist.length) return;
  const t1 = hist[hist.length - 1].stamp, t0 = hist[0].stamp;
  const span = Math.min(historyS, Math.max(60, t1 - t0));
  const ms = hist.map(h => (h.shift_s === null || h.shift_s === undefined) ? null
                                                                           : h.shift_s * 1000);
  let m = 50;
  for (const v of ms) if (v !== null) m = Math.max(m, Math.abs(v));
  m *= 1.2;
  let cmax = 1;
  for (const h of hist) if (h.confidence !== null) cmax = Math.max(cmax, h.confidence);
  const X = t => L + pw * (1 - (t1 - t) / span);
  const YL = v => T + ph * (0.5 - v / (2 * m));
  const YC = v => T + ph * (1 - v / cmax);
  node.append(svg("line", {x1: L, x2: L + pw, y1: YL(0), y2: YL(0), stroke: "#bcccdc",
                           "stroke-dasharray": "2 3"}));
  // level strip along the bottom
  const colors = {OK: "#2e7d32", WARN: "#ef8f00", ERROR: "#c62828", STALE: "#78909c"};
  for (let i = 0; i < hist.length; i++) {
    const a = Math.max(L, X(hist[i].stamp));
    const b = i + 1 < hist.length ? X(hist[i + 1].stamp) : L + pw;
    if (b <= L) continue;
    node.append(svg("rect", {x: a, y: T + ph - 4, width: Math.max(1, b - a), height: 4,
                             fill: colors[hist[i].level] || "#78909c"}));
  }
  const lat = hist.map((h, i) => [X(h.stamp), ms[i] === null ? null : YL(ms[i])])
                  .filter(p => p[0] >= L);
  const conf = hist.map(h => [X(h.stamp), h.confidence === null ? null : YC(h.confidence)])
                   .filter(p => p[0] >= L);
  node.append(svg("path", {d: path(conf), fill: "none", stroke: "#8e24aa",
                           "stroke-width": 1.5, "stroke-dasharray": "4 3",
                           "class": "confidence-line"}));
  node.append(svg("path", {d: path(lat), fill: "none", stroke: "#1565c0", "stroke-width": 2,
                           "class": "latency-line"}));
  const label = (x, y, text, anchor) => {
    const t = svg("text", {x: x, y: y, "text-anchor": anchor});
    t.textContent = text;
    node.append(t);
  };
  label(L - 4, YL(m / 1.2) + 3, "+" + (m / 1.2).toFixed(0), "end");
  label(L - 4, YL(0) + 3, "0 ms", "end");
  label(L - 4, YL(-m / 1.2) + 3, "\u2212" + (m / 1.2).toFixed(0), "end");
  label(L + pw + 4, YC(1) + 3, "1.0", "start");
  label(L + pw + 4, YC(0) + 3, "0", "start");
  const minutes = span / 60;
  label(L, H - 8, minutes >= 2 ? "\u2212" + minutes.toFixed(0) + " min" :
                                 "\u2212" + span.toFixed(0) + " s", "start");
  label(L + pw, H - 8, "now", "end");
}

function render(doc) {
  const root = document.getElementById("cards");
  const names = Object.keys(doc.sessions).sort();
  document.getElementById("empty").hidden = names.length > 0;
  const have = {};
  for (const c of root.querySelectorAll(".card")) have[c.dataset.session] = c;
  for (const name of names) {
    const s = doc.sessions[name];
    let c = have[name];
    if (!c) { c = card(name); root.append(c); }
    delete have[name];
    c.dataset.level = s.level;
    c.dataset.stamp = String(s.stamp);
    c.querySelector(".badge").textContent = s.level;
    const f = s.shift_frames;
    c.querySelector(".shift").textContent =
      f === null ? "no estimate"
                 : (f > 0 ? "+" : "") + f + " frame" + (Math.abs(f) === 1 ? "" : "s");
    c.querySelector(".latency").textContent =
      s.latency_ms === null ? "" : (s.latency_ms > 0 ? "+" : "") + fmt(s.latency_ms, 1) + " ms";
    c.querySelector(".direction").textContent = direction(f);
    c.querySelector(".confidence").textContent = fmt(s.confidence, 3);
    c.querySelector(".decision").textContent = s.decision;
    c.querySelector(".updated").textContent = ago(s.age_s);
    c.querySelector(".stamp").textContent = clock(s.stamp);
    c.querySelector(".transport").textContent = transport(s.transport || {});
    c.querySelector(".message").textContent = s.message;
    c.querySelector(".reason").textContent = s.reason ? "reason: " + s.reason : "";
    plot(c.querySelector("svg.plot"), s, doc.history_s || 3600);
  }
  for (const name in have) have[name].remove();
  const body = document.querySelector("#alarms tbody");
  while (body.firstChild) body.removeChild(body.firstChild);
  for (const a of (doc.alarms || []).slice(0, 50)) {
    const tr = el("tr");
    tr.append(el("td", null, clock(a.stamp)), el("td", null, a.session),
              el("td", "level " + a.level, a.level), el("td", null, a.message));
    body.append(tr);
  }
}

async function poll() {
  const conn = document.getElementById("conn");
  try {
    const r = await fetch("status.json", {cache: "no-store"});
    if (!r.ok) throw new Error("HTTP " + r.status);
    const doc = await r.json();
    render(doc);
    conn.className = "";
    conn.textContent = "live \u00b7 " + Object.keys(doc.sessions).length + " session(s) \u00b7 " +
                       new Date().toLocaleTimeString([], {hour12: false});
    document.body.dataset.polls = String(Number(document.body.dataset.polls) + 1);
  } catch (err) {
    conn.className = "down";
    conn.textContent = "dashboard unreachable (" + err.message + "); retrying";
  }
  setTimeout(poll, 1000);
}
poll();
</script>
</body>
</html>
"""
