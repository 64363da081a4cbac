// lidarloc monitor page: keeps the robots the server pushes over /ws and draws them.
// Plain JavaScript, no build step, no library. Messages: see daemon/monitor/server.py.
"use strict";

const TRAIL_MAX_POINTS = 5000;
const STALE_AFTER_S = 2.0; // a live robot silent for longer has its age shown in red
const COLOURS = ["#1f6feb", "#d4401c", "#1a7f37", "#8250df", "#bf8700", "#0a7d91"];

const robots = new Map(); // id -> {data, trail, map, receivedAt, card, colour, dirty}
let link = { connected: false, connect: [], error: "" };
let socketOpen = false;
let serverOffsetMs = 0; // server clock minus this browser's, to show the server's times

function fmt(value, digits) {
  return typeof value === "number" && isFinite(value) ? value.toFixed(digits) : "–";
}

function timeOfDay(ms) {
  return new Date(ms - serverOffsetMs).toLocaleTimeString([], { hour12: false });
}

function ageText(seconds) {
  if (seconds < 1) return `${Math.round(seconds * 1000)} ms ago`;
  if (seconds < 120) return `${seconds.toFixed(1)} s ago`;
  return `${Math.round(seconds / 60)} min ago`;
}

function card(robot) {
  let entry = robots.get(robot);
  if (entry) return entry;
  const node = document.getElementById("robot-card").content.firstElementChild.cloneNode(true);
  node.dataset.robot = robot;
  node.querySelector(".name").textContent = robot;
  entry = {
    data: null, trail: [], map: null, receivedAt: 0, card: node,
    colour: COLOURS[robots.size % COLOURS.length], dirty: true,
  };
  robots.set(robot, entry);
  // Keep the cards in id order, whatever order robots appear in.
  const list = document.getElementById("robots");
  const after = [...list.children].find((c) => c.dataset.robot > robot);
  list.insertBefore(node, after || null);
  document.getElementById("empty").hidden = true;
  return entry;
}

function apply(message) {
  serverOffsetMs = message.server_ms - Date.now();
  link = message.zenoh;
  const now = performance.now();
  if (message.type === "hello") {
    // A new connection (or a reconnection): the server resends everything, trails in full.
    for (const entry of robots.values()) entry.trail = [];
  }
  for (const snap of message.robots) {
    const entry = card(snap.robot);
    if (snap.trail.reset) entry.trail = [];
    for (const p of snap.trail.points) entry.trail.push(p);
    if (entry.trail.length > TRAIL_MAX_POINTS) entry.trail.splice(0, entry.trail.length - TRAIL_MAX_POINTS);
    if ("map" in snap) entry.map = snap.map;
    entry.data = snap;
    entry.receivedAt = now;
    entry.dirty = true;
  }
  renderText();
}

function set(node, cls, text, state) {
  const el = node.querySelector(cls);
  el.textContent = text;
  el.className = cls.slice(1) + (state ? ` s-${state}` : "");
}

function renderText() {
  const linkEl = document.getElementById("link");
  const up = socketOpen && link.connected;
  linkEl.className = `link ${up ? "up" : "down"}`;
  linkEl.dataset.state = up ? "up" : "down";
  const where = link.connect.join(", ");
  linkEl.textContent = !socketOpen
    ? "monitor server unreachable: reconnecting…"
    : link.connected ? `Zenoh: ${where}` : `waiting for Zenoh at ${where}${link.error ? ` (${link.error})` : ""}`;
  const now = performance.now();
  let alive = 0, gone = 0;
  for (const [robot, entry] of robots) {
    const d = entry.data;
    if (!d) continue;
    const node = entry.card;
    const elapsed = (now - entry.receivedAt) / 1000;
    const state = d.alive === true ? "alive" : d.alive === false ? "gone" : "unknown";
    node.dataset.state = state;
    if (state === "alive") alive += 1;
    if (state === "gone") gone += 1;
    node.querySelector(".badge").textContent =
      state === "alive" ? "alive" :
      state === "gone" ? `gone at ${timeOfDay(d.gone_at_ms)} (${ageText(d.gone_age_s + elapsed)})` :
      "no liveliness token";
    const s = d.status;
    set(node, ".f-state", s ? s.state : "no status yet", s ? s.state : "");
    set(node, ".f-rate", s ? `${fmt(s.scan_rate_hz, 1)} Hz scans, ${fmt(d.pose_rate_hz, 1)} Hz poses here` : `${fmt(d.pose_rate_hz, 1)} Hz poses here`);
    set(node, ".f-odometry", s ? s.odometry_state + (s.odometry_state === "ok" ? ` (${fmt(s.odometry_age_s, 2)} s old)` : "") : "–", s ? s.odometry_state : "");
    const p = d.pose;
    node.dataset.seq = p ? String(p.seq) : "";
    node.dataset.x = p ? String(p.x) : "";
    node.dataset.y = p ? String(p.y) : "";
    set(node, ".f-pose", p ? `x ${fmt(p.x, 3)} m, y ${fmt(p.y, 3)} m, θ ${fmt(p.theta * 180 / Math.PI, 1)}° (${p.frame}, #${p.seq})` : "none yet");
    set(node, ".f-source", p ? p.source + (p.updated ? "" : ", predicted only") + (p.degenerate ? ", degenerate" : "") : "–");
    set(node, ".f-corners", p ? `${p.corners_seen} seen, ${p.corners_matched} matched, residual ${fmt(p.residual_m * 1000, 1)} mm` : "–");
    if (d.age_s === null) {
      set(node, ".f-age", "nothing received");
    } else {
      const age = d.age_s + elapsed;
      set(node, ".f-age", ageText(age), state === "alive" && age > STALE_AFTER_S ? "old" : "");
    }
    set(node, ".f-device", s ? `${s.device} (lidarloc ${s.version}, up ${fmt(s.uptime_s, 0)} s)` : "–");
    const m = entry.map;
    set(node, ".f-map", m ? `${m.name || "served"} (${m.frame}): ${m.lines.length} lines, ${m.corners.length} corners` : "none served");
    const errors = [s && s.last_error ? s.last_error : "", d.rejected ? `${d.rejected} bad messages` : ""].filter(Boolean);
    set(node, ".f-error", errors.length ? errors.join("; ") : "–", errors.length ? "stale" : "");
  }
  document.getElementById("summary").textContent =
    robots.size ? `${alive} alive, ${gone} gone` : "";
}

// --- drawing ------------------------------------------------------------------------------

function niceStep(span) {
  const raw = span / 6;
  const p = Math.pow(10, Math.floor(Math.log10(raw)));
  for (const m of [1, 2, 5, 10]) if (m * p >= raw) return m * p;
  return 10 * p;
}

// Laser-frame [x, y, ...rest] items to the frame of `pose` (each message's own scan pose).
function toWorld(pose, items) {
  const cos = Math.cos(pose.theta), sin = Math.sin(pose.theta);
  return items.map(([x, y, ...rest]) => [pose.x + cos * x - sin * y, pose.y + sin * x + cos * y, ...rest]);
}

function worldLines(d) {
  const c = d.corners;
  if (!c || !c.lines) return [];
  const ends = toWorld(c.pose, c.lines.flatMap(([x1, y1, x2, y2]) => [[x1, y1], [x2, y2]]));
  const out = [];
  for (let i = 0; i + 1 < ends.length; i += 2) out.push([...ends[i], ...ends[i + 1]]);
  return out;
}

function worldCorners(d) {
  const c = d.corners;
  if (!c) return [];
  const cos = Math.cos(c.pose.theta), sin = Math.sin(c.pose.theta);
  return c.points.map(([x, y, matched]) => [c.pose.x + cos * x - sin * y, c.pose.y + sin * x + cos * y, matched]);
}

function draw(entry) {
  const canvas = entry.card.querySelector("canvas");
  const ctx = canvas.getContext("2d");
  const W = canvas.width, H = canvas.height;
  ctx.clearRect(0, 0, W, H);
  const d = entry.data;
  if (!d) return;
  const corners = worldCorners(d);
  const lines = worldLines(d);
  const points = d.scan ? toWorld(d.scan.pose, d.scan.points) : [];
  const m = entry.map;
  // The view: everything this robot has (its map, its trail, its corners), at least 4 m wide.
  let xs = [], ys = [];
  for (const [x, y] of entry.trail) { xs.push(x); ys.push(y); }
  for (const [x, y] of corners) { xs.push(x); ys.push(y); }
  if (d.pose) { xs.push(d.pose.x); ys.push(d.pose.y); }
  if (m && m.bounds) {
    xs.push(m.bounds.x, m.bounds.x + m.bounds.width_m);
    ys.push(m.bounds.y, m.bounds.y + m.bounds.height_m);
  }
  if (m) for (const [x1, y1, x2, y2] of m.lines) { xs.push(x1, x2); ys.push(y1, y2); }
  if (!xs.length) { xs = [0]; ys = [0]; }
  // Loops, not Math.min(...xs): a large map would exceed the engine's argument limit.
  let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
  for (const x of xs) { if (x < x0) x0 = x; if (x > x1) x1 = x; }
  for (const y of ys) { if (y < y0) y0 = y; if (y > y1) y1 = y; }
  const span = Math.max(4, (x1 - x0) * 1.15, (y1 - y0) * 1.15 * W / H);
  const cx = (x0 + x1) / 2, cy = (y0 + y1) / 2;
  const scale = W / span; // px per m, equal on both axes
  const px = (x) => W / 2 + (x - cx) * scale;
  const py = (y) => H / 2 - (y - cy) * scale; // y up, as in the odom and map frames

  // Grid in metres, with its step written in a corner.
  const step = niceStep(span);
  ctx.strokeStyle = "#e6e8eb"; ctx.lineWidth = 1; ctx.beginPath();
  const left = cx - W / 2 / scale, right = cx + W / 2 / scale;
  const bottom = cy - H / 2 / scale, top = cy + H / 2 / scale;
  for (let gx = Math.ceil(left / step) * step; gx <= right; gx += step) { ctx.moveTo(px(gx), 0); ctx.lineTo(px(gx), H); }
  for (let gy = Math.ceil(bottom / step) * step; gy <= top; gy += step) { ctx.moveTo(0, py(gy)); ctx.lineTo(W, py(gy)); }
  ctx.stroke();
  ctx.fillStyle = "#6b7280"; ctx.font = "11px sans-serif";
  ctx.fillText(`grid ${step} m · ${d.pose ? d.pose.frame : "odom"} frame`, 6, H - 6);

  if (m) {
    if (m.bounds) {
      ctx.strokeStyle = "#9aa1ab"; ctx.setLineDash([4, 3]);
      ctx.strokeRect(px(m.bounds.x), py(m.bounds.y + m.bounds.height_m), m.bounds.width_m * scale, m.bounds.height_m * scale);
      ctx.setLineDash([]);
    }
    ctx.strokeStyle = "#4b5563"; ctx.lineWidth = 2; ctx.beginPath();
    for (const [ax, ay, bx, by] of m.lines) { ctx.moveTo(px(ax), py(ay)); ctx.lineTo(px(bx), py(by)); }
    ctx.stroke();
    ctx.fillStyle = "#4b5563";
    for (const [x, y] of m.corners) ctx.fillRect(px(x) - 2, py(y) - 2, 4, 4);
    ctx.fillStyle = "#c4c9d0";
    for (const [x, y] of m.keyframes) ctx.fillRect(px(x) - 1, py(y) - 1, 2, 2);
  }

  // The trail: one polyline per segment (a set_pose or a device gap starts a new one).
  ctx.strokeStyle = entry.colour; ctx.lineWidth = 1.5; ctx.globalAlpha = 0.7; ctx.beginPath();
  let segment = null;
  for (const [x, y, seg] of entry.trail) {
    if (seg !== segment) { ctx.moveTo(px(x), py(y)); segment = seg; } else ctx.lineTo(px(x), py(y));
  }
  ctx.stroke(); ctx.globalAlpha = 1;

  // The latest scan: its points (grey), the lines they were grouped into (blue).
  ctx.fillStyle = "#9aa1ab";
  for (const [x, y] of points) ctx.fillRect(px(x) - 1, py(y) - 1, 2, 2);
  ctx.strokeStyle = "#2563eb"; ctx.lineWidth = 2; ctx.beginPath();
  for (const [ax, ay, bx, by] of lines) { ctx.moveTo(px(ax), py(ay)); ctx.lineTo(px(bx), py(by)); }
  ctx.stroke();

  // The latest scan's corners: filled when matched with the keyframe's, hollow when not.
  for (const [x, y, matched] of corners) {
    ctx.beginPath(); ctx.arc(px(x), py(y), 4, 0, 2 * Math.PI);
    if (matched) { ctx.fillStyle = "#1a7f37"; ctx.fill(); } else { ctx.strokeStyle = "#d97706"; ctx.lineWidth = 1.5; ctx.stroke(); }
  }

  // The robot: a triangle pointing along its heading.
  if (d.pose) {
    const { x, y, theta } = d.pose;
    ctx.save(); ctx.translate(px(x), py(y)); ctx.rotate(-theta);
    ctx.beginPath(); ctx.moveTo(11, 0); ctx.lineTo(-7, 6); ctx.lineTo(-7, -6); ctx.closePath();
    ctx.fillStyle = d.alive === false ? "#9aa1ab" : entry.colour; ctx.fill();
    ctx.restore();
  }
}

function frame() {
  for (const entry of robots.values()) {
    if (entry.dirty) { entry.dirty = false; draw(entry); }
  }
  requestAnimationFrame(frame);
}

// --- the push channel ---------------------------------------------------------------------

function connect() {
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  const ws = new WebSocket(`${scheme}://${location.host}/ws`);
  ws.onopen = () => { socketOpen = true; renderText(); };
  ws.onmessage = (event) => apply(JSON.parse(event.data));
  ws.onclose = () => {
    socketOpen = false;
    renderText();
    setTimeout(connect, 1000); // the monitor restarts: pick it up again
  };
}

setInterval(() => {
  document.getElementById("clock").textContent = new Date().toLocaleTimeString([], { hour12: false });
  renderText(); // ages keep counting between pushes
}, 250);
requestAnimationFrame(frame);
connect();
