// The nest's live dashboard: a snapshot from /state, then server-sent `update` events.
// The stream is read with fetch() rather than EventSource so the viewer token travels in the
// Authorization header (never in a URL). Coordinates are metres; the SVG world is y-up.
"use strict";
const API = "/api/v1";
const SVGNS = "http://www.w3.org/2000/svg";
const TRACK_POINTS = 600;
const COLOURS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
                 "#7f7f7f", "#bcbd22", "#17becf"];

const params = new URLSearchParams(location.hash.slice(1));
const token = params.get("token") || sessionStorage.getItem("nest-token") || "";
if (params.get("token")) sessionStorage.setItem("nest-token", token);
const fixedRun = params.get("run") || new URLSearchParams(location.search).get("run");

const view = { run: null, robots: new Map(), tags: new Map(), collected: [], pheromones: [],
               cursor: { pose: 0, claim: 0 }, tick: 0 };
window.nestDashboard = view;  // for people (and tests) inspecting the page

const $ = (id) => document.getElementById(id);
function headers() { return token ? { Authorization: "Bearer " + token } : {}; }
function el(name, attrs, parent) {
  const e = document.createElementNS(SVGNS, name);
  for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
  if (parent) parent.appendChild(e);
  return e;
}
function message(text) { $("message").textContent = text || ""; }

async function api(path) {
  const r = await fetch(API + path, { headers: headers(), cache: "no-store" });
  if (!r.ok) {
    let detail = r.statusText;
    try { detail = (await r.json()).detail; } catch (e) { /* not JSON */ }
    throw new Error(`${r.status}: ${typeof detail === "string" ? detail : JSON.stringify(detail)}`);
  }
  return r.json();
}

async function pickRun() {
  if (fixedRun) return fixedRun;
  const runs = await api("/runs");
  const running = runs.find((r) => r.status === "running");
  return (running || runs[0] || {}).name || null;
}

function setupArena(run) {
  const w = run.arena.width_m, h = run.arena.height_m, m = Math.max(w, h) * 0.03;
  $("map").setAttribute("viewBox", `${-w / 2 - m} ${-h / 2 - m} ${w + 2 * m} ${h + 2 * m}`);
  Object.entries({ x: -w / 2, y: -h / 2, width: w, height: h, "stroke-width": w / 400 })
    .forEach(([k, v]) => $("arena").setAttribute(k, v));
  const g = $("gridlines"); g.textContent = "";
  for (let x = Math.ceil(-w / 2); x <= w / 2; x++)
    el("line", { class: "gridline", x1: x, x2: x, y1: -h / 2, y2: h / 2, "stroke-width": w / 1000 }, g);
  for (let y = Math.ceil(-h / 2); y <= h / 2; y++)
    el("line", { class: "gridline", y1: y, y2: y, x1: -w / 2, x2: w / 2, "stroke-width": w / 1000 }, g);
  view.scale = Math.max(w, h);
  const nest = $("nest").firstElementChild;  // the beacon (8.9 cm), drawn large enough to see
  nest.setAttribute("r", Math.max(0.089, view.scale / 70));
  nest.setAttribute("stroke-width", view.scale / 800);
}

function robotEntry(name) {
  let r = view.robots.get(name);
  if (r) return r;
  const colour = COLOURS[view.robots.size % COLOURS.length], s = view.scale;
  r = { name, track: [], claims: 0, pheromones: 0, colour,
        trackEl: el("polyline", { class: "track", "data-robot": name, stroke: colour,
                                  "stroke-width": s / 500 }, $("tracks")),
        group: el("g", { class: "robot-group", "data-robot": name }, $("robots")) };
  r.dot = el("circle", { class: "robot", "data-robot": name, r: s / 100, fill: colour,
                         "stroke-width": s / 1000 }, r.group);
  r.headingEl = el("line", { class: "heading", "stroke-width": s / 600 }, r.group);
  const title = el("title", {}, r.dot); title.textContent = name;
  r.row = document.createElement("tr");
  r.row.dataset.robot = name;
  $("robot-table").tBodies[0].appendChild(r.row);
  view.robots.set(name, r);
  return r;
}

function movePose(r, p) {
  r.x = p.x; r.y = p.y; r.heading_deg = p.heading_deg; r.state = p.state; r.tick = p.tick;
  r.track.push([p.x, p.y]);
  if (r.track.length > TRACK_POINTS) r.track.splice(0, r.track.length - TRACK_POINTS);
}

function drawRobot(r) {
  r.dot.setAttribute("cx", r.x); r.dot.setAttribute("cy", r.y);
  const a = (r.heading_deg || 0) * Math.PI / 180, len = view.scale / 40;  // compass: 0 = +y
  r.headingEl.setAttribute("x1", r.x); r.headingEl.setAttribute("y1", r.y);
  r.headingEl.setAttribute("x2", r.x + len * Math.sin(a)); r.headingEl.setAttribute("y2", r.y + len * Math.cos(a));
  r.trackEl.setAttribute("points", r.track.map((q) => q.join(",")).join(" "));
  const cells = [r.name, r.state, r.x.toFixed(2), r.y.toFixed(2), Math.round(r.heading_deg) + "°",
                 r.tick.toFixed(0), r.claims, r.pheromones];
  r.row.innerHTML = "";
  for (const c of cells) { const td = document.createElement("td"); td.textContent = c; r.row.appendChild(td); }
  r.row.children[0].style.color = r.colour;
}

function addTag(c) {
  if (view.tags.has(c.tag)) return false;
  const size = view.scale / 125;  // one simulator cell (8 cm in the standard arena)
  const e = el("rect", { class: "tag collected", "data-tag": c.tag, x: c.x - size / 2, y: c.y - size / 2,
                         width: size, height: size }, $("tags"));
  const title = el("title", {}, e); title.textContent = `tag ${c.tag} read by ${c.robot}`;
  view.tags.set(c.tag, c);
  view.collected.push(c.tick);
  const r = view.robots.get(c.robot);
  if (r) r.claims += 1;
  return true;
}

function drawPheromones(list) {
  view.pheromones = list;
  const g = $("pheromones"); g.textContent = "";
  for (const w of list) {
    el("circle", { class: "pheromone", "data-id": w.id, cx: w.x, cy: w.y,
                   r: view.scale / 200 + view.scale / 40 * w.strength,
                   "stroke-opacity": Math.max(0.15, w.strength), "stroke-width": view.scale / 500,
                   "data-strength": w.strength }, g);
  }
}

function drawChart() {
  const ticks = view.collected.slice().sort((a, b) => a - b);
  const xmax = Math.max(view.tick, ticks[ticks.length - 1] || 0, 1), ymax = Math.max(ticks.length, 1);
  const pts = ["0,160"];
  ticks.forEach((t, i) => {
    const x = 320 * t / xmax;
    pts.push(`${x},${160 - 150 * i / ymax}`, `${x},${160 - 150 * (i + 1) / ymax}`);
  });
  pts.push(`320,${160 - 150 * ticks.length / ymax}`);
  $("chart-line").setAttribute("points", pts.join(" "));
  $("chart-ymax").textContent = ticks.length;
  $("chart-xmax").textContent = (xmax * (view.run ? view.run.tick_seconds : 0.5) / 60).toFixed(1);
  $("collected-count").textContent = ticks.length;
}

function showRun(run, tick) {
  view.run = run; view.tick = tick;
  $("run-name").textContent = run.name + " (" + run.distribution + ")";
  $("run-status").textContent = run.status;
  $("run-status").className = "status " + run.status;
  $("run-tick").textContent = tick.toFixed(1);
}

async function loadSnapshot(name) {
  const s = await api(`/runs/${encodeURIComponent(name)}/state?track=${TRACK_POINTS}`);
  setupArena(s.run);
  for (const r of view.robots.values()) { r.trackEl.remove(); r.group.remove(); r.row.remove(); }
  view.robots.clear(); view.tags.clear(); view.collected = [];
  $("tags").textContent = "";
  showRun(s.run, s.tick);
  for (const rs of s.robots) {
    const r = robotEntry(rs.name);
    Object.assign(r, { x: rs.x, y: rs.y, heading_deg: rs.heading_deg, state: rs.state, tick: rs.tick,
                       pheromones: rs.pheromones, track: rs.track.slice() });
  }
  for (const c of s.tags) addTag(c);
  for (const r of view.robots.values()) drawRobot(r);
  drawPheromones(s.pheromones);
  drawChart();
  view.cursor = { pose: s.last_pose_id, claim: s.tags.length ? Math.max(...s.tags.map((t) => t.id)) : 0 };
}

function applyUpdate(u) {
  showRun(u.run, u.tick);
  const touched = new Set();
  for (const p of u.poses) { const r = robotEntry(p.robot); movePose(r, p); touched.add(r); view.cursor.pose = Math.max(view.cursor.pose, p.id); }
  for (const c of u.claims) { addTag(c); view.cursor.claim = Math.max(view.cursor.claim, c.id); const r = view.robots.get(c.robot); if (r) touched.add(r); }
  // Waypoints laid so far, per robot (decayed ones included, as in the snapshot).
  for (const [name, n] of Object.entries(u.laid || {})) {
    const r = view.robots.get(name);
    if (r && r.pheromones !== n) { r.pheromones = n; touched.add(r); }
  }
  for (const r of touched) if (r.x !== undefined) drawRobot(r);
  drawPheromones(u.pheromones);
  drawChart();
}

async function follow(name) {
  const q = `after_pose=${view.cursor.pose}&after_claim=${view.cursor.claim}`;
  const r = await fetch(`${API}/runs/${encodeURIComponent(name)}/stream?${q}`,
                        { headers: headers(), cache: "no-store" });
  if (!r.ok) throw new Error(`${r.status}: stream refused`);
  $("connection").textContent = "live"; $("connection").className = "connection live";
  const reader = r.body.pipeThrough(new TextDecoderStream()).getReader();
  let buffer = "";
  for (;;) {
    const { value, done } = await reader.read();
    if (done) throw new Error("stream ended");
    buffer += value;
    let cut;
    while ((cut = buffer.indexOf("\n\n")) >= 0) {
      const block = buffer.slice(0, cut); buffer = buffer.slice(cut + 2);
      let event = "message", data = "";
      for (const line of block.split("\n")) {
        if (line.startsWith("event:")) event = line.slice(6).trim();
        else if (line.startsWith("data:")) data += line.slice(5).trim();
      }
      if (event === "update" && data) applyUpdate(JSON.parse(data));
    }
  }
}

async function main() {
  for (;;) {
    try {
      const name = await pickRun();
      if (!name) { message("no run yet: an operator starts one (POST /api/v1/runs)"); await sleep(2000); continue; }
      message("");
      if (!view.run || view.run.name !== name) await loadSnapshot(name);
      await follow(name);
    } catch (e) {
      $("connection").textContent = "disconnected"; $("connection").className = "connection down";
      message(String(e.message || e) + (token ? "" : " (open the page as /dashboard#token=VIEWER_TOKEN)"));
      view.run = fixedRun ? view.run : null;  // look again for the newest run
      await sleep(2000);
    }
  }
}
function sleep(ms) { return new Promise((r) => setTimeout(r, ms)); }
main();
