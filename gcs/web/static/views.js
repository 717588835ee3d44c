// The page's drawings, on canvases: the formation frame (plan and side), the ground, the
// channel chart and the phase timeline. Plain ES module, no dependencies.

export const COLOURS = ["#4fc3f7", "#ffb74d", "#aed581", "#f06292", "#ba68c8", "#fff176", "#4db6ac", "#e57373",
  "#9575cd", "#81c784", "#ff8a65", "#90a4ae"];
export const colour = (i) => COLOURS[i % COLOURS.length];
const GRID = "#2a3644", DIM = "#8797a8", FG = "#dfe6ee", TARGET = "#6fdc8c";

// A canvas sized to its box in device pixels; returns the 2-D context in CSS pixels.
function prepare(canvas) {
  const r = canvas.getBoundingClientRect();
  const dpr = window.devicePixelRatio || 1;
  const w = Math.max(1, Math.round(r.width * dpr)), h = Math.max(1, Math.round(r.height * dpr));
  if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
  const g = canvas.getContext("2d");
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  g.clearRect(0, 0, r.width, r.height);
  return { g, w: r.width, h: r.height };
}

// A "nice" step (1, 2 or 5 times a power of ten) near span / n.
export function niceStep(span, n = 5) {
  const raw = span / n, p = Math.pow(10, Math.floor(Math.log10(raw)));
  for (const m of [1, 2, 5, 10]) if (m * p >= raw) return m * p;
  return 10 * p;
}

// The view's half-width in metres: grows at once, shrinks slowly (no jumping while flying).
export class Extent {
  constructor(min) { this.min = min; this.value = min; }
  update(need) {
    need = Math.max(this.min, need * 1.15);
    this.value = need > this.value ? need : this.value + (need - this.value) * 0.02;
    return this.value;
  }
}

// Axes: world (a, b) -> canvas (x right, y up) about a centre (ca, cb), half-width `half`.
function frame(w, h, ca, cb, half) {
  const s = Math.min(w, h) / (2 * half);
  return { s, x: (a) => w / 2 + (a - ca) * s, y: (b) => h / 2 - (b - cb) * s };
}

function grid(g, w, h, f, ca, cb, half, labels) {
  const step = niceStep(2 * half, 6);
  g.strokeStyle = GRID; g.lineWidth = 1; g.fillStyle = DIM; g.font = "10px system-ui";
  const span = half * Math.max(w, h) / Math.min(w, h);
  for (let a = Math.ceil((ca - span) / step) * step; a <= ca + span; a += step) {
    g.beginPath(); g.moveTo(f.x(a), 0); g.lineTo(f.x(a), h); g.stroke();
  }
  for (let b = Math.ceil((cb - span) / step) * step; b <= cb + span; b += step) {
    g.beginPath(); g.moveTo(0, f.y(b)); g.lineTo(w, f.y(b)); g.stroke();
  }
  g.fillText(labels, 4, h - 4);
  return step;
}

function scaleBar(g, w, h, f, step) {
  const px = step * f.s, x0 = w - px - 10, y0 = h - 12;
  g.strokeStyle = FG; g.lineWidth = 2;
  g.beginPath(); g.moveTo(x0, y0 - 4); g.lineTo(x0, y0); g.lineTo(x0 + px, y0); g.lineTo(x0 + px, y0 - 4); g.stroke();
  g.fillStyle = FG; g.font = "11px system-ui"; g.textAlign = "center";
  g.fillText(`${step} m`, x0 + px / 2, y0 - 6); g.textAlign = "left";
}

// The pattern of Eq. 7 in 3-D: the points r (NED, about the centre) with T . [l, x'] = rho_d
// in the formation plane (r' = R r, z' = 0): a ring (T = [1 0]), a line (T = [0 1]), or the
// cluster (rho_d = 0 on a ring: one point).
export function patternPoints(phase, reach) {
  const [T0, T1] = phase.T, rho = phase.rho_d, R = phase.R;
  const pts = [];
  if (Math.abs(T0) < 1e-9) {                      // a line: x' = rho_d / T1, along y'
    const x = rho / T1;
    for (let k = 0; k <= 40; k++) pts.push([x, -reach + (2 * reach * k) / 40, 0]);
  } else {
    for (let k = 0; k <= 120; k++) {
      const th = (2 * Math.PI * k) / 120, den = T0 + T1 * Math.cos(th);
      if (den <= 1e-9) { pts.push(null); continue; }
      const r = rho / den;
      if (r < 0 || r > 4 * reach) { pts.push(null); continue; }
      pts.push([r * Math.cos(th), r * Math.sin(th), 0]);
    }
  }
  // r = R^T r'
  return pts.map((p) => p && [0, 1, 2].map((i) => R[0][i] * p[0] + R[1][i] * p[1] + R[2][i] * p[2]));
}

function polyline(g, pts, fx, fy) {
  let pen = false;
  g.beginPath();
  for (const p of pts) {
    if (!p) { pen = false; continue; }
    if (pen) g.lineTo(fx(p), fy(p)); else { g.moveTo(fx(p), fy(p)); pen = true; }
  }
  g.stroke();
}

// The formation frame: each vehicle's position about the moving centre, its trail, the
// target pattern and the safety circles. `axes`: "plan" (east, north) or "side" (north, up).
export function drawFormation(canvas, hello, msg, trails, extent, axes) {
  const { g, w, h } = prepare(canvas);
  if (!hello || !msg) return;
  const phase = hello.phases[msg.phase];
  const A = axes === "plan" ? (p) => p[1] : (p) => p[0];
  const B = axes === "plan" ? (p) => p[0] : (p) => -p[2];
  let need = Math.max(phase.rho_d, hello.safety_m * 2, 5);
  for (const v of msg.vehicles) if (v.rel_ned_m) need = Math.max(need, Math.abs(A(v.rel_ned_m)), Math.abs(B(v.rel_ned_m)));
  const half = extent.update(need);
  const f = frame(w, h, 0, 0, half);
  const step = grid(g, w, h, f, 0, 0, half, axes === "plan" ? "E → , N ↑" : "N → , up ↑");
  scaleBar(g, w, h, f, step);
  // the target pattern
  g.strokeStyle = TARGET; g.lineWidth = 2; g.setLineDash([]);
  const pts = patternPoints(phase, half * 1.5);
  const live = pts.filter(Boolean);
  const spread = live.length ? Math.max(...live.map((p) => Math.hypot(A(p), B(p)))) : 0;
  if (spread < 0.3) {
    g.fillStyle = TARGET; g.beginPath(); g.arc(f.x(0), f.y(0), 4, 0, 2 * Math.PI); g.fill();
  } else polyline(g, pts, (p) => f.x(A(p)), (p) => f.y(B(p)));
  // the centre
  g.strokeStyle = FG; g.lineWidth = 1;
  g.beginPath(); g.moveTo(f.x(0) - 6, f.y(0)); g.lineTo(f.x(0) + 6, f.y(0));
  g.moveTo(f.x(0), f.y(0) - 6); g.lineTo(f.x(0), f.y(0) + 6); g.stroke();
  msg.vehicles.forEach((v, i) => {
    const c = colour(i);
    const tr = trails[i] || [];
    g.strokeStyle = c; g.globalAlpha = 0.45; g.lineWidth = 1.2;
    polyline(g, tr, (p) => f.x(A(p)), (p) => f.y(B(p)));
    g.globalAlpha = 1;
    if (!v.rel_ned_m) return;  // no report yet (a replay's start)
    const x = f.x(A(v.rel_ned_m)), y = f.y(B(v.rel_ned_m));
    if (axes === "plan") {  // the repulsion's safety circle: two circles touch at the safety distance
      g.setLineDash([4, 4]); g.strokeStyle = c; g.lineWidth = 1;
      g.beginPath(); g.arc(x, y, (hello.safety_m / 2) * f.s, 0, 2 * Math.PI); g.stroke(); g.setLineDash([]);
    }
    g.fillStyle = c; g.beginPath(); g.arc(x, y, 5, 0, 2 * Math.PI); g.fill();
    g.fillStyle = FG; g.font = "11px system-ui"; g.fillText(v.name, x + 7, y - 7);
  });
}

// Positions over ground (north up, east right) about the origin, with trails, a grid and a scale bar.
export function drawGround(canvas, hello, msg, trails, extent) {
  const { g, w, h } = prepare(canvas);
  if (!hello || !msg) return;
  let need = 20;
  for (const v of msg.vehicles) if (v.ned_m) need = Math.max(need, Math.abs(v.ned_m[0]), Math.abs(v.ned_m[1]));
  const half = extent.update(need);
  const f = frame(w, h, 0, 0, half);
  const step = grid(g, w, h, f, 0, 0, half, `E → , N ↑  origin ${hello.origin_lla[0].toFixed(5)}°, ${hello.origin_lla[1].toFixed(5)}°`);
  scaleBar(g, w, h, f, step);
  g.strokeStyle = DIM; g.beginPath(); g.arc(f.x(0), f.y(0), 4, 0, 2 * Math.PI); g.stroke();
  const c0 = msg.centre_ned_m;
  g.strokeStyle = TARGET; g.beginPath(); g.arc(f.x(c0[1]), f.y(c0[0]), 3, 0, 2 * Math.PI); g.stroke();
  msg.vehicles.forEach((v, i) => {
    const c = colour(i), tr = trails[i] || [];
    g.strokeStyle = c; g.globalAlpha = 0.6; g.lineWidth = 1.2;
    polyline(g, tr, (p) => f.x(p[1]), (p) => f.y(p[0]));
    g.globalAlpha = 1; g.fillStyle = c;
    if (!v.ned_m) return;
    const x = f.x(v.ned_m[1]), y = f.y(v.ned_m[0]);
    g.beginPath(); g.arc(x, y, 4, 0, 2 * Math.PI); g.fill();
    g.fillStyle = FG; g.font = "11px system-ui"; g.fillText(v.name, x + 6, y - 6);
  });
}

// The channel over time: utilisation (0..1, a line) and collisions per sample (bars).
export function drawChannel(canvas, history) {
  const { g, w, h } = prepare(canvas);
  g.strokeStyle = GRID; g.strokeRect(0.5, 0.5, w - 1, h - 1);
  g.fillStyle = DIM; g.font = "10px system-ui";
  g.fillText("utilisation (line, 0-100 %), collisions per 0.5 s (bars)", 4, 11);
  if (history.length < 2) return;
  const t0 = history[0].t, t1 = history[history.length - 1].t, span = Math.max(1, t1 - t0);
  const X = (t) => ((t - t0) / span) * (w - 8) + 4;
  const maxC = Math.max(1, ...history.map((p) => p.dc || 0));
  g.fillStyle = "#ff5c5c";
  for (const p of history) if (p.dc) { const bh = (p.dc / maxC) * (h - 20); g.fillRect(X(p.t) - 1, h - bh, 2, bh); }
  g.strokeStyle = "#4fc3f7"; g.lineWidth = 1.5; g.beginPath();
  history.forEach((p, k) => { const y = h - 2 - (p.u ?? 0) * (h - 18); if (k) g.lineTo(X(p.t), y); else g.moveTo(X(p.t), y); });
  g.stroke();
}

// The schedule: one segment per phase (its rho_d), the cursor at formation time t.
export function drawTimeline(canvas, hello, t) {
  const { g, w, h } = prepare(canvas);
  if (!hello) return;
  const dur = Math.max(hello.duration_s, t, 1e-6);
  const X = (s) => 6 + (Math.max(0, s) / dur) * (w - 12);
  hello.phases.forEach((ph, k) => {
    const end = k + 1 < hello.phases.length ? hello.phases[k + 1].start_s : dur;
    g.fillStyle = k % 2 ? "#23404a" : "#2c5060";
    g.fillRect(X(ph.start_s), 8, X(end) - X(ph.start_s), 18);
    g.fillStyle = FG; g.font = "11px system-ui";
    const kind = Math.abs(ph.T[0]) < 1e-9 ? "line" : ph.rho_d === 0 ? "cluster" : "ring";
    g.fillText(`${k}: ${kind} ${ph.rho_d} m`, X(ph.start_s) + 4, 21);
    g.fillStyle = DIM; g.fillText(`${ph.start_s} s`, X(ph.start_s), 40);
  });
  g.strokeStyle = "#ffb347"; g.lineWidth = 2;
  g.beginPath(); g.moveTo(X(t), 2); g.lineTo(X(t), 32); g.stroke();
}
