// The live view: one WebSocket (/ws) from the station, a `hello` then one `update` per guidance
// update (schema: docs/guide/web-view.md). Draws at the display's frame rate from the newest
// update, at most DRAW_EVERY_MS apart (software-rendered canvases are the page's main cost, and
// a browser on the station's machine competes with it for the CPU); the tables are refreshed
// ten times a second. window.__web holds counters for tests.
// A replay (`gcs replay RUN_DIR --web`, hil/replay.py) sends the same messages with a `replay`
// object on each: the page then shows a time slider, play/pause and the speed, and sends
// {"type": "seek" | "pause" | "play" | "speed", ...} back on the same WebSocket; an update
// marked `cut` (after a seek) starts the trails afresh.
import { Extent, colour, drawChannel, drawFormation, drawGround, drawTimeline } from "./views.js";

const DRAW_EVERY_MS = 40, TRAIL_FORM = 250, TRAIL_GROUND = 1500, TABLE_EVERY_MS = 100, CHANNEL_EVERY_S = 0.5, CHANNEL_KEEP = 240;
const $ = (id) => document.getElementById(id);
const st = {
  hello: null, msg: null, dirty: false, trails: [], ground: [], channel: [], lastChannel: null,
  extents: { plan: new Extent(8), side: new Extent(8), ground: new Extent(30) }, tableAt: 0, drawAt: 0,
  ws: null, dragging: false, framePending: false, timer: null, alarmsKey: null,
};
window.__web = { updates: 0, seq: null, latencies_ms: [], hello: null, replay: null };

const fmt = (x, d = 2, unit = "") => (x === null || x === undefined ? "–" : `${x.toFixed(d)}${unit}`);
// A DOM write only when it changes something: each write costs the browser a style, layout and
// paint pass, and most cells stay the same from one refresh to the next.
const setText = (el, text) => { if (el.textContent !== text) el.textContent = text; };
const setClass = (el, name) => { if (el.className !== name) el.className = name; };

function onHello(h) {
  st.hello = h; window.__web.hello = h;
  $("fleet").textContent = `${h.fleet}`;
  $("schema").textContent = h.schema;
  st.trails = h.vehicles.map(() => []); st.ground = h.vehicles.map(() => []);
  st.channel = []; st.lastChannel = null;
  const rows = (tbody, cells) => {
    tbody.replaceChildren(...h.vehicles.map((v, i) => {
      const tr = document.createElement("tr"); tr.dataset.name = v.name;
      cells.forEach((c) => { const td = document.createElement("td"); td.className = c; tr.append(td); });
      tr.cells[0].innerHTML = `<span class="swatch" style="background:${colour(i)}"></span>`;
      tr.cells[0].append(v.name);
      return tr;
    }));
  };
  setupReplay(h.replay);
  rows($("vehicles").tBodies[0], ["name", "sysid num", "mode", "link", "shape num", "rho num", "north num", "east num", "speed num"]);
  rows($("link").tBodies[0], ["name", "age num", "latency num", "link", "mode"]);
  [...$("vehicles").tBodies[0].rows].forEach((tr, i) => { tr.cells[1].textContent = h.vehicles[i].sysid; });
}

function onUpdate(m) {
  const w = window.__web;
  w.updates += 1; w.seq = m.seq; w.last_ms = Date.now();
  const lat = Date.now() - m.wall_s * 1000;
  w.latencies_ms.push(lat); if (w.latencies_ms.length > 2000) w.latencies_ms.shift();
  if (m.replay) {
    w.replay = m.replay;
    if (m.replay.cut) { st.trails = st.hello.vehicles.map(() => []); st.ground = st.hello.vehicles.map(() => []); st.channel = []; st.lastChannel = null; }
    showReplay(m.replay);
  }
  st.msg = m; st.dirty = true; schedule();
  m.vehicles.forEach((v, i) => {
    const t = st.trails[i], g = st.ground[i];
    if (!t || !v.rel_ned_m || !v.ned_m) return;
    t.push(v.rel_ned_m); if (t.length > TRAIL_FORM) t.shift();
    const last = g[g.length - 1];
    if (!last || Math.hypot(v.ned_m[0] - last[0], v.ned_m[1] - last[1]) > 0.5) { g.push(v.ned_m); if (g.length > TRAIL_GROUND) g.shift(); }
  });
  const L = m.link || {};
  const prev = st.channel[st.channel.length - 1];
  if (!prev || m.station_s - prev.t >= CHANNEL_EVERY_S) {
    const dc = L.collisions !== null && L.collisions !== undefined && st.lastChannel !== null ? L.collisions - st.lastChannel : 0;
    if (L.collisions !== null && L.collisions !== undefined) st.lastChannel = L.collisions;
    st.channel.push({ t: m.station_s, u: L.channel_utilisation, dc });
    if (st.channel.length > CHANNEL_KEEP) st.channel.shift();
  }
}

function refreshTables(m) {
  setText($("clock"), `station ${m.station_s.toFixed(2)} s · formation ${m.t_form_s.toFixed(2)} s · phase ${m.phase} (ρd ${m.rho_d} m) · update ${m.seq}`);
  setText($("next-change"), m.next_change
    ? `next: ρd ${m.next_change.rho_d} m at ${m.next_change.at_s} s (in ${m.next_change.in_s.toFixed(1)} s)`
    : "last phase");
  const vrows = $("vehicles").tBodies[0].rows, lrows = $("link").tBodies[0].rows;
  m.vehicles.forEach((v, i) => {
    const r = vrows[i], l = lrows[i];
    if (!r) return;
    setText(r.cells[2], v.mode ?? "–");
    setText(r.cells[3], v.link); setClass(r.cells[3], `link state-${v.link}`);
    setText(r.cells[4], fmt(v.shape_err_m, 2, " m"));
    setText(r.cells[5], fmt(v.rho_err_m, 2, " m"));
    setText(r.cells[6], v.ned_m ? fmt(v.ned_m[0], 1, " m") : "–");
    setText(r.cells[7], v.ned_m ? fmt(v.ned_m[1], 1, " m") : "–");
    setText(r.cells[8], fmt(v.U_mps, 2, " m/s"));
    setText(l.cells[1], fmt(v.age_s, 2, " s"));
    setText(l.cells[2], v.setpoint_latency_s === null ? "–" : fmt(v.setpoint_latency_s * 1000, 0, " ms"));
    setText(l.cells[3], v.link); setClass(l.cells[3], `link state-${v.link}`);
    setText(l.cells[4], v.mode ?? "–");
  });
  const L = m.link || {};
  setText($("channel-note"), L.channel_utilisation === null || L.channel_utilisation === undefined
    ? "no radio model on this link (no channel figures)" +
      (L.min_separation_m !== null && L.min_separation_m !== undefined ? ` · min separation ${L.min_separation_m.toFixed(2)} m` : "")
    : `utilisation ${(100 * L.channel_utilisation).toFixed(1)} % · collisions ${L.collisions ?? "–"}` +
      (L.min_separation_m !== null && L.min_separation_m !== undefined ? ` · min separation ${L.min_separation_m.toFixed(2)} m` : ""));
  const lines = (m.alarms || []).slice(-10).reverse()
    .map((a) => (typeof a === "string" ? a : `[${a.t_s.toFixed(2)} s] ${a.who} ${a.kind}: ${a.text}`));
  const key = lines.join("\n");
  if (key !== st.alarmsKey) {  // the list is rebuilt only when an alarm came
    st.alarmsKey = key;
    $("alarms").replaceChildren(...lines.map((t) => { const li = document.createElement("li"); li.textContent = t; return li; }));
  }
}

// The replay's controls (hidden for a live run).
function setupReplay(r) {
  const bar = $("replay-bar");
  bar.hidden = !r;
  if (!r) return;
  const slider = $("replay-slider"), play = $("replay-play"), speed = $("replay-speed");
  slider.min = r.start_s; slider.max = r.end_s; slider.step = Math.max(0.001, 1 / st.hello.guidance_rate_hz);
  $("connection").className = "replay";
  document.title = `formation-hil: replay of ${st.hello.fleet}`;
  if (![...speed.options].some((o) => Number(o.value) === r.speed)) speed.add(new Option(`×${r.speed}`, String(r.speed)));
  speed.value = String(r.speed);
  if (bar.dataset.wired) return;
  bar.dataset.wired = "1";
  slider.addEventListener("pointerdown", () => { st.dragging = true; });
  slider.addEventListener("pointerup", () => { st.dragging = false; });
  slider.addEventListener("input", () => send({ type: "seek", t_s: Number(slider.value) }));
  slider.addEventListener("change", () => { st.dragging = false; send({ type: "seek", t_s: Number(slider.value) }); });
  play.addEventListener("click", () => send({ type: window.__web.replay && window.__web.replay.paused ? "play" : "pause" }));
  speed.addEventListener("change", () => send({ type: "speed", speed: Number(speed.value) }));
}

function send(obj) { if (st.ws && st.ws.readyState === WebSocket.OPEN) st.ws.send(JSON.stringify(obj)); }

function showReplay(r) {
  const h = st.hello.replay;
  const slider = $("replay-slider");
  if (!st.dragging && Number(slider.value) !== r.t_s) slider.value = r.t_s;
  setText($("replay-play"), r.paused ? "play" : "pause");
  setText($("replay-time"), `replay ${r.t_s.toFixed(2)} of ${h.start_s.toFixed(1)}–${h.end_s.toFixed(1)} s · ×${r.speed}` + (r.paused ? " · paused" : ""));
  setText($("connection"), `replay of ${h.run} (${h.runner})`);
}

// Frames are asked for only when an update came (a standing requestAnimationFrame loop makes
// the browser run its whole frame pipeline 60 times a second for nothing), and drawn at most
// every DRAW_EVERY_MS.
function schedule() {
  if (!st.framePending) { st.framePending = true; requestAnimationFrame(frame); }
}

function frame(now) {
  st.framePending = false;
  if (!st.dirty || !st.msg) return;
  const wait = DRAW_EVERY_MS - (now - st.drawAt);
  if (wait > 0) { if (!st.timer) st.timer = setTimeout(() => { st.timer = null; schedule(); }, wait); return; }
  st.dirty = false; st.drawAt = now;
  const m = st.msg;
  drawFormation($("plan"), st.hello, m, st.trails, st.extents.plan, "plan");
  drawFormation($("side"), st.hello, m, st.trails, st.extents.side, "side");
  drawGround($("ground"), st.hello, m, st.ground, st.extents.ground);
  drawTimeline($("timeline"), st.hello, m.t_form_s);
  drawChannel($("channel"), st.channel);
  if (now - st.tableAt >= TABLE_EVERY_MS) { st.tableAt = now; refreshTables(m); }
}

function connect() {
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
  st.ws = ws;
  const conn = $("connection");
  ws.onopen = () => { if (!(st.hello && st.hello.replay)) { conn.textContent = "live"; conn.className = "live"; } };
  ws.onmessage = (e) => {
    const m = JSON.parse(e.data);
    if (m.type === "hello") onHello(m); else if (m.type === "update" && st.hello) onUpdate(m);
  };
  ws.onclose = () => { conn.textContent = "disconnected: retrying"; conn.className = "lost"; setTimeout(connect, 1000); };
}

connect();
