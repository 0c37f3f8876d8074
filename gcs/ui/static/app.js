// uavbs-gcs operator view. One code path for a live run and a replayed log: every flight-log record
// (as gcs/ui/records.py projects it: x/y in metres east/north of the fence's centre) goes through
// apply(state, record); the page draws the state at the timeline's cursor. No build step, no CDN.
"use strict";

const G = (window.gcsui = {
  hello: null, records: [], report: null, live: null, state: null,
  cursor: -1, follow: true, synced: false, playing: false, gaps: 0,
  view: null, userMoved: false, mapSize: "", tiles: new Map(),
  stats: { renders: 0, firstFullRenderMs: null, uesDrawn: 0, predDrawn: 0, targetsDrawn: 0, fenceDrawn: false, chartPoints: 0 },
});
const $ = (id) => document.getElementById(id);
const TRAIL_MAX = 900;          // points kept per UAV-BS trail
const UE_DRAW_MAX = 20000;      // above this, UEs are decimated (every k-th drawn)
const EVENTS_MAX = 300;
const STATE_COLORS = {
  flying: "#4fb3ff", arrived: "#3ccf7c", rtl: "#f0b429", low_battery: "#f0b429", link_lost: "#ff5c5c",
  wedged: "#ff5c5c", refusing: "#ff5c5c", degraded: "#ffe08a", grounded: "#8a97a6", preflight: "#8a97a6",
};

// ---------------------------------------------------------------------------------- state
function newState() {
  return { start: null, ui: null, period: null, feedT: null, wallT: null, plan: null, periodCmds: [],
    prediction: null, ues: null, fixes: null, end: null, exit: null, uav: {}, events: [], index: -1, t0: null };
}

function uavOf(s, id) {
  if (!s.uav[id]) {
    const home = s.ui && s.ui.homes ? s.ui.homes[id] : null;
    s.uav[id] = { id, home, x: home ? home[0] : null, y: home ? home[1] : null, alt: null, batt: null,
      role: "grounded", inAir: false, cmd: null, arrival: null, safety: null, trail: [], fromState: false, exitAction: null };
  }
  return s.uav[id];
}

function event(s, r, kind, uav, detail, level) {
  s.events.push({ feedT: r.feed_t ?? s.feedT, wallT: r.wall_t, kind, uav: uav || "", detail: detail || "", level: level || "" });
  if (s.events.length > EVENTS_MAX) s.events.shift();
}

const SAFETY_LEVEL = { link_back: "ok", recovered: "ok", fence_moved: "warn" };

function apply(s, r) {
  s.index += 1;
  if (r.feed_t != null) s.feedT = r.feed_t;
  if (r.wall_t != null) s.wallT = r.wall_t;
  switch (r.type) {
    case "start":
      s.start = r; s.ui = r.ui || null;
      for (const id of (s.ui && s.ui.vehicles) || []) uavOf(s, id);
      event(s, r, "start", "", `${r.mode || ""} run, predictor ${r.predictor || "?"}`, "ok");
      break;
    case "preflight":
      for (const [id, v] of Object.entries(r.vehicles || {})) {
        const u = uavOf(s, id);
        u.role = v.ok ? "active" : "grounded";
        if (!v.ok) event(s, r, "preflight", id, `${v.failed || "failed"}: ${v.note || ""}`, "bad");
      }
      { const all = Object.values(r.vehicles || {}), ok = all.filter((v) => v.ok).length;
        event(s, r, "preflight", "", `${ok}/${all.length} ready${r.mode === "live" ? ", airborne" : " (dry-run)"}`, ok === all.length ? "ok" : "warn"); }
      break;
    case "state":
      for (const [id, v] of Object.entries(r.vehicles || {})) {
        const u = uavOf(s, id);
        if (v.x != null) {
          u.x = v.x; u.y = v.y; u.fromState = true;
          const last = u.trail[u.trail.length - 1];
          if (v.in_air && (!last || Math.hypot(last[0] - v.x, last[1] - v.y) > 0.5)) {
            u.trail.push([v.x, v.y]);
            if (u.trail.length > TRAIL_MAX) u.trail.shift();
          }
        }
        u.alt = v.rel_alt_m ?? u.alt; u.batt = v.battery_pct ?? u.batt; u.inAir = !!v.in_air;
        if (v.role) u.role = v.role;
        u.mode = v.flight_mode; u.linkAge = v.link_age_s;
      }
      break;
    case "plan":
      s.plan = r; s.period = r.period; s.periodCmds = [];
      if (s.t0 == null && r.feed_t != null) s.t0 = r.feed_t;
      if (r.skipped) event(s, r, "plan skipped", "", r.skipped, "warn");
      break;
    case "command": {
      const u = uavOf(s, r.uav);
      u.cmd = r;
      if (r.cmd === "reposition" && s.plan && r.period === s.plan.period) s.periodCmds.push(r);
      if (!u.fromState && r.ok && r.x != null && r.cmd === "reposition") { u.x = r.x; u.y = r.y; } // dry-run: assumed there
      if (!r.ok) event(s, r, `${r.cmd} ${r.result}`, r.uav, r.detail || "", "bad");
      else if (r.cmd !== "reposition") event(s, r, r.cmd, r.uav, r.reason || "", "warn");
      break;
    }
    case "arrival": {
      const u = uavOf(s, r.uav);
      u.arrival = r;
      if (!r.arrived && r.why && r.why !== "new target") event(s, r, "not arrived", r.uav, `${r.why}, ${r.miss_m} m off`, "warn");
      break;
    }
    case "safety": {
      const u = uavOf(s, r.uav);
      u.safety = r;
      if (r.kind === "low_battery" || r.kind === "battery_infeasible") u.role = "returning";
      else if (r.kind === "link_lost") u.role = "lost";
      else if (r.kind === "wedged" || r.kind === "refusing" || r.kind === "degraded") u.role = r.kind;
      else if (r.kind === "link_back" || r.kind === "recovered") u.role = "active";
      event(s, r, r.kind, r.uav, r.detail, SAFETY_LEVEL[r.kind] || "bad");
      break;
    }
    case "ues": if (r.cols && r.cols.length) s.ues = r; break;
    case "prediction": s.prediction = r; break;
    case "fixes": s.fixes = r; break;
    case "exit":
      s.exit = r;
      for (const [id, v] of Object.entries(r.results || {})) {
        const u = uavOf(s, id);
        if (v && v.ok) u.exitAction = r.action;
        event(s, r, `exit ${r.action}`, id, v ? (v.result || "") : "", v && v.ok ? "ok" : "bad");
      }
      break;
    case "end": s.end = r; event(s, r, "end", "", r.reason || "", "ok"); break;
  }
}

function displayState(u) {
  if (u.exitAction === "rtl" || u.exitAction === "land") return u.exitAction === "rtl" ? "rtl" : "grounded";
  switch (u.role) {
    case "grounded": return "grounded";
    case "lost": return "link_lost";
    case "degraded": case "wedged": case "refusing": return u.role;
    case "returning": return u.safety && u.safety.kind === "low_battery" ? "low_battery" : "rtl";
    case "active": {
      const c = u.cmd, a = u.arrival;
      if (c && a && a.period === c.period && a.arrived) return "arrived";
      return u.inAir || !u.fromState ? "flying" : "preflight";
    }
  }
  return u.role || "preflight";
}

function replay(upto) {
  const s = newState();
  for (let i = 0; i <= upto && i < G.records.length; i++) apply(s, G.records[i]);
  return s;
}

// ---------------------------------------------------------------------------------- stream
function connect() {
  const es = new EventSource("events");
  es.onopen = () => { $("conn").textContent = "● connected"; $("conn").className = "conn on"; };
  es.onerror = () => {
    if (G.live && G.live.end) {  // the run is over and its log complete: nothing more will come
      es.close(); $("conn").textContent = "● run ended"; $("conn").className = "conn"; return;
    }
    $("conn").textContent = G.hello && G.hello.mode === "replay" ? "● loaded (server gone)" : "○ disconnected, retrying";
    $("conn").className = "conn off";
  };
  es.onmessage = (m) => receive(JSON.parse(m.data));
}

function receive(r) {
  switch (r.type) {
    case "ui_hello":   // (re)connected: the backlog follows, start over
      G.hello = r; G.records = []; G.live = newState(); G.synced = false; G.report = null;
      $("mode").textContent = r.mode; $("mode").className = `badge ${r.mode}`;
      $("title").textContent = r.title || "";
      G.follow = true;
      $("live").hidden = r.mode !== "live";
      return;
    case "ui_synced":
      G.synced = true;
      setCursor(G.records.length - 1);
      return;
    case "ui_report": G.report = r; drawChart(); return;
    case "ui_gap": G.gaps += 1; return;   // the server ends the stream; EventSource reconnects
  }
  G.records.push(r);
  apply(G.live, r);
  if (!G.synced) return;
  $("scrub").max = String(G.records.length - 1);
  if (G.follow) setCursor(G.records.length - 1);
  else updateCursorLabel();
}

// ---------------------------------------------------------------------------------- timeline
function setCursor(i, fromUser) {
  const last = G.records.length - 1;
  i = Math.max(0, Math.min(last, i));
  if (fromUser) G.follow = i === last;
  G.cursor = i;
  G.state = i === last ? G.live : replay(i);
  $("scrub").max = String(last);
  $("scrub").value = String(i);
  $("live").classList.toggle("on", G.follow);
  updateCursorLabel();
  requestDraw();
}

function updateCursorLabel() {
  const r = G.records[G.cursor];
  if (!r) return;
  const t0 = G.records[0] && G.records[0].wall_t;
  const clock = r.wall_t ? new Date(r.wall_t * 1000).toLocaleTimeString() : "";
  $("cursor-label").textContent = `record ${G.cursor + 1}/${G.records.length} · ${r.type} · ${clock}` +
    (t0 && r.wall_t ? ` (+${(r.wall_t - t0).toFixed(1)} s)` : "");
}

function wireTimeline() {
  $("scrub").addEventListener("input", (e) => { G.playing = false; setCursor(+e.target.value, true); });
  $("live").addEventListener("click", () => { G.follow = true; G.playing = false; setCursor(G.records.length - 1); });
  $("play").addEventListener("click", () => {
    G.playing = !G.playing; G.follow = false;
    if (G.playing && G.cursor >= G.records.length - 1) setCursor(0, true);
    $("play").textContent = G.playing ? "⏸" : "▶";
    if (G.playing) stepPlay();
  });
}

function stepPlay() {
  if (!G.playing) { $("play").textContent = "▶"; return; }
  if (G.cursor >= G.records.length - 1) { G.playing = false; $("play").textContent = "▶"; return; }
  // incremental: apply the next few records to the current snapshot instead of replaying from 0
  const s = G.state === G.live ? replay(G.cursor) : G.state;
  const n = Math.max(1, Math.round(G.records.length / 600));
  for (let k = 0; k < n && G.cursor < G.records.length - 1; k++) { G.cursor += 1; apply(s, G.records[G.cursor]); }
  G.state = s; $("scrub").value = String(G.cursor); updateCursorLabel(); requestDraw();
  setTimeout(stepPlay, 30);
}

// ---------------------------------------------------------------------------------- map
const map = $("map"), mctx = map.getContext("2d");

function fitView() {
  const s = G.state, ui = s && s.ui;
  if (!ui) return;
  const pts = [...(ui.inclusion || []), ...Object.values(ui.homes || {}).filter(Boolean)];
  if (!pts.length) pts.push([-500, -500], [500, 500]);
  let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
  for (const [x, y] of pts) { x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y); }
  const w = map.clientWidth, h = map.clientHeight, pad = 40;
  const scale = Math.min((w - 2 * pad) / Math.max(x1 - x0, 10), (h - 2 * pad) / Math.max(y1 - y0, 10));
  G.view = { cx: (x0 + x1) / 2, cy: (y0 + y1) / 2, scale };
}

function toScreen(x, y) {
  const v = G.view;
  return [map.clientWidth / 2 + (x - v.cx) * v.scale, map.clientHeight / 2 - (y - v.cy) * v.scale];
}

function wireMap() {
  let drag = null;
  map.addEventListener("mousedown", (e) => { drag = [e.clientX, e.clientY]; map.style.cursor = "grabbing"; });
  window.addEventListener("mouseup", () => { drag = null; map.style.cursor = "grab"; });
  window.addEventListener("mousemove", (e) => {
    if (!drag || !G.view) return;
    G.userMoved = true;
    G.view.cx -= (e.clientX - drag[0]) / G.view.scale; G.view.cy += (e.clientY - drag[1]) / G.view.scale;
    drag = [e.clientX, e.clientY]; requestDraw();
  });
  map.addEventListener("wheel", (e) => {
    if (!G.view) return;
    e.preventDefault();
    const rect = map.getBoundingClientRect(), v = G.view;
    const mx = e.clientX - rect.left - map.clientWidth / 2, my = e.clientY - rect.top - map.clientHeight / 2;
    const wx = v.cx + mx / v.scale, wy = v.cy - my / v.scale, f = Math.exp(-e.deltaY * 0.0015);
    G.userMoved = true;
    v.scale *= f; v.cx = wx - mx / v.scale; v.cy = wy + my / v.scale; requestDraw();
  }, { passive: false });
  const refit = () => { G.userMoved = false; fitView(); requestDraw(); };
  map.addEventListener("dblclick", refit);
  $("fit").addEventListener("click", refit);
  for (const id of ["t-ues", "t-pred", "t-disks", "t-lines", "t-trails", "t-tiles"]) $(id).addEventListener("change", requestDraw);
  window.addEventListener("resize", requestDraw);
}

let drawPending = false;
function requestDraw() {
  if (drawPending) return;
  drawPending = true;
  requestAnimationFrame(() => { drawPending = false; draw(); });
}

function draw() {
  const s = G.state;
  if (!s) return;
  drawMap(s); drawFleet(s); drawEvents(s); drawPeriod(s); drawHeader(s); drawChart();
  G.stats.renders += 1;
  if (G.synced && G.stats.firstFullRenderMs === null) G.stats.firstFullRenderMs = performance.now();
}

function sizeCanvas(c, ctx) {
  const dpr = window.devicePixelRatio || 1, w = c.clientWidth, h = c.clientHeight;
  if (c.width !== Math.round(w * dpr) || c.height !== Math.round(h * dpr)) { c.width = Math.round(w * dpr); c.height = Math.round(h * dpr); }
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  return [w, h];
}

function pathRing(ctx, ring) {
  ring.forEach(([x, y], i) => { const [sx, sy] = toScreen(x, y); i ? ctx.lineTo(sx, sy) : ctx.moveTo(sx, sy); });
  ctx.closePath();
}

function drawPoints(ctx, xs, ys, size, color, hollow) {
  const n = xs.length, step = n > UE_DRAW_MAX ? Math.ceil(n / UE_DRAW_MAX) : 1, v = G.view;
  const ox = map.clientWidth / 2 - v.cx * v.scale, oy = map.clientHeight / 2 + v.cy * v.scale, k = v.scale, h = size / 2;
  ctx.beginPath();
  let drawn = 0;
  for (let i = 0; i < n; i += step) {
    const x = xs[i], y = ys[i];
    if (x == null || y == null) continue;
    const sx = ox + x * k, sy = oy - y * k;
    if (hollow) { ctx.moveTo(sx + h, sy); ctx.arc(sx, sy, h, 0, 6.2832); } else ctx.rect(sx - h, sy - h, size, size);
    drawn++;
  }
  if (hollow) { ctx.strokeStyle = color; ctx.lineWidth = 1; ctx.stroke(); } else { ctx.fillStyle = color; ctx.fill(); }
  return drawn;
}

function drawMap(s) {
  const [w, h] = sizeCanvas(map, mctx), ctx = mctx, ui = s.ui;
  if (G.mapSize !== `${w}x${h}`) { G.mapSize = `${w}x${h}`; if (!G.userMoved) G.view = null; }
  ctx.fillStyle = "#0d1217"; ctx.fillRect(0, 0, w, h);
  if (!ui) { ctx.fillStyle = "#8a97a6"; ctx.fillText("waiting for the flight's start record …", 20, 60); return; }
  if (!G.view) fitView();
  drawTiles(ctx, ui, w, h);
  drawGrid(ctx, w, h);
  // fence: inclusion filled, exclusions hatched red, the margin line dashed
  if (ui.inclusion && ui.inclusion.length) {
    ctx.beginPath(); pathRing(ctx, ui.inclusion);
    ctx.fillStyle = "rgba(79,179,255,0.035)"; ctx.fill();
    ctx.strokeStyle = "#9fb3c8"; ctx.lineWidth = 2; ctx.stroke();
  }
  for (const z of ui.exclusions || []) {
    ctx.beginPath(); pathRing(ctx, z); ctx.fillStyle = "rgba(255,92,92,0.22)"; ctx.fill();
    ctx.strokeStyle = "#ff5c5c"; ctx.lineWidth = 1.5; ctx.stroke();
  }
  if (ui.margin_rings && ui.margin_rings.length) {
    ctx.setLineDash([6, 5]); ctx.strokeStyle = "#6c8299"; ctx.lineWidth = 1;
    for (const r of ui.margin_rings) { ctx.beginPath(); pathRing(ctx, r); ctx.stroke(); }
    ctx.setLineDash([]);
  }
  G.stats.fenceDrawn = !!(ui.inclusion && ui.inclusion.length) || (ui.exclusions || []).length > 0;
  const targets = (s.plan && s.plan.targets) || [];
  // coverage disks of this period's targets
  if ($("t-disks").checked) {
    for (const t of targets) {
      if (t.x == null) continue;
      const [sx, sy] = toScreen(t.x, t.y), r = (t.coverage_radius_m || ui.radius_m) * G.view.scale;
      ctx.beginPath(); ctx.arc(sx, sy, r, 0, 6.2832);
      ctx.fillStyle = "rgba(79,179,255,0.10)"; ctx.fill(); ctx.strokeStyle = "rgba(79,179,255,0.65)"; ctx.lineWidth = 1.2; ctx.stroke();
    }
  }
  // UEs: the latest sampled positions (and the predicted ones for this period)
  G.stats.uesDrawn = 0; G.stats.predDrawn = 0;
  if ($("t-ues").checked && s.ues) {
    const col = s.ues.cols[s.ues.cols.length - 1];
    const size = col.x.length > 3000 ? 2 : 3.5;
    G.stats.uesDrawn = drawPoints(ctx, col.x, col.y, size, "rgba(127,214,194,0.9)", false);
  }
  if ($("t-pred").checked && s.prediction && s.prediction.px) {
    G.stats.predDrawn = drawPoints(ctx, s.prediction.px, s.prediction.py, 5, "rgba(215,124,255,0.8)", true);
  }
  // trails
  if ($("t-trails").checked) {
    for (const u of Object.values(s.uav)) {
      if (u.trail.length < 2) continue;
      ctx.beginPath();
      u.trail.forEach(([x, y], i) => { const [sx, sy] = toScreen(x, y); i ? ctx.lineTo(sx, sy) : ctx.moveTo(sx, sy); });
      ctx.strokeStyle = "rgba(200,215,230,0.35)"; ctx.lineWidth = 1.2; ctx.stroke();
    }
  }
  // assignment lines UAV-BS -> target
  const byTarget = new Map(targets.map((t) => [t.id, t]));
  if ($("t-lines").checked && s.plan) {
    ctx.setLineDash([5, 4]); ctx.lineWidth = 1.3; ctx.strokeStyle = "rgba(240,180,41,0.9)";
    for (const p of s.plan.pairs || []) {
      const u = s.uav[p.uav], t = byTarget.get(p.target);
      if (!u || u.x == null || !t || t.x == null) continue;
      const [ax, ay] = toScreen(u.x, u.y), [bx, by] = toScreen(t.x, t.y);
      ctx.beginPath(); ctx.moveTo(ax, ay); ctx.lineTo(bx, by); ctx.stroke();
    }
    ctx.setLineDash([]);
  }
  // targets: cross + served count (labels thinned when many vehicles crowd the view)
  const crowded = Object.keys(s.uav).length > 12 && G.view.scale < 1.5;
  ctx.font = "11px system-ui, sans-serif";
  for (const t of targets) {
    if (t.x == null) continue;
    const [sx, sy] = toScreen(t.x, t.y);
    ctx.strokeStyle = "#4fb3ff"; ctx.lineWidth = 1.5; ctx.beginPath();
    ctx.moveTo(sx - 5, sy); ctx.lineTo(sx + 5, sy); ctx.moveTo(sx, sy - 5); ctx.lineTo(sx, sy + 5); ctx.stroke();
    label(ctx, crowded ? `${t.ues_covered}` : `T${t.id} · ${t.ues_covered} UEs`, sx + 7, sy + 14, "#8fd0ff");
  }
  G.stats.targetsDrawn = targets.filter((t) => t.x != null).length;
  // homes
  for (const [id, p] of Object.entries(ui.homes || {})) {
    if (!p) continue;
    const [sx, sy] = toScreen(p[0], p[1]);
    ctx.strokeStyle = "#cfd8e3"; ctx.lineWidth = 1.2; ctx.strokeRect(sx - 4, sy - 4, 8, 8);
    if (G.view.scale > 0.6) { ctx.fillStyle = "#8a97a6"; ctx.fillText("H", sx - 3.5, sy + 16); }
  }
  // UAV-BSs
  for (const u of Object.values(s.uav)) {
    if (u.x == null) continue;
    const st = displayState(u), [sx, sy] = toScreen(u.x, u.y), c = STATE_COLORS[st] || "#ccc";
    ctx.beginPath(); ctx.moveTo(sx, sy - 8); ctx.lineTo(sx + 7, sy + 6); ctx.lineTo(sx, sy + 3); ctx.lineTo(sx - 7, sy + 6); ctx.closePath();
    ctx.fillStyle = c; ctx.fill(); ctx.strokeStyle = "#0b1015"; ctx.lineWidth = 1; ctx.stroke();
    const extra = [u.alt != null ? `${fmt(u.alt)} m` : null, u.batt != null ? `${fmt(u.batt)}%` : null].filter(Boolean).join(" · ");
    if (!crowded) label(ctx, `${u.id}${extra ? "  " + extra : ""}`, sx + 10, sy - 6, "#e8eef5");
    if (st !== "flying" && st !== "arrived") label(ctx, crowded ? `${u.id} ${st}` : st, sx + 10, sy + 7, c);
  }
  drawScaleAndNorth(ctx, w, h);
}

function label(ctx, text, x, y, color) {
  text = clip(text);
  ctx.font = "11px system-ui, sans-serif";
  const w = ctx.measureText(text).width;
  ctx.fillStyle = "rgba(11,16,21,0.72)"; ctx.fillRect(x - 2, y - 10, w + 4, 13);
  ctx.fillStyle = color; ctx.fillText(text, x, y);
}

function niceStep(m) {
  const p = Math.pow(10, Math.floor(Math.log10(m))), f = m / p;
  return (f < 1.5 ? 1 : f < 3.5 ? 2 : f < 7.5 ? 5 : 10) * p;
}

function drawGrid(ctx, w, h) {
  const v = G.view, step = niceStep(90 / v.scale);
  const xa = v.cx - w / 2 / v.scale, xb = v.cx + w / 2 / v.scale, ya = v.cy - h / 2 / v.scale, yb = v.cy + h / 2 / v.scale;
  ctx.strokeStyle = "rgba(138,151,166,0.08)"; ctx.lineWidth = 1; ctx.beginPath();
  for (let x = Math.ceil(xa / step) * step; x < xb; x += step) { const [sx] = toScreen(x, 0); ctx.moveTo(sx, 0); ctx.lineTo(sx, h); }
  for (let y = Math.ceil(ya / step) * step; y < yb; y += step) { const [, sy] = toScreen(0, y); ctx.moveTo(0, sy); ctx.lineTo(w, sy); }
  ctx.stroke();
}

function drawScaleAndNorth(ctx, w, h) {
  const m = niceStep(120 / G.view.scale), px = m * G.view.scale, x = w - px - 24, y = h - 44;
  ctx.fillStyle = "rgba(11,16,21,0.8)"; ctx.fillRect(x - 10, y - 18, px + 24, 30);
  ctx.strokeStyle = "#d7dee6"; ctx.lineWidth = 2; ctx.beginPath();
  ctx.moveTo(x, y - 4); ctx.lineTo(x, y + 4); ctx.moveTo(x, y); ctx.lineTo(x + px, y); ctx.moveTo(x + px, y - 4); ctx.lineTo(x + px, y + 4); ctx.stroke();
  ctx.fillStyle = "#d7dee6"; ctx.font = "11px system-ui, sans-serif";
  ctx.fillText(m >= 1000 ? `${m / 1000} km` : `${m} m`, x + px / 2 - 12, y - 6);
  // north arrow: the local frame's y axis is true north
  const nx = w - 30, ny = 66;
  ctx.beginPath(); ctx.moveTo(nx, ny - 22); ctx.lineTo(nx + 8, ny); ctx.lineTo(nx, ny - 5); ctx.lineTo(nx - 8, ny); ctx.closePath();
  ctx.fillStyle = "#d7dee6"; ctx.fill();
  ctx.fillText("N", nx - 4, ny + 14);
}

// optional XYZ tiles (--tiles): Web Mercator tiles placed through the affine map the server fitted
function drawTiles(ctx, ui, w, h) {
  const tpl = G.hello && G.hello.tiles;
  $("l-tiles").hidden = !tpl;
  if (!tpl || !$("t-tiles").checked || !ui.mercator) return;
  const f = ui.mercator.to_mercator, R = 20037508.342789244;
  const toM = (x, y) => [f[0] * x + f[1] * y + f[2], f[3] * x + f[4] * y + f[5]];
  const g = ui.mercator.from_mercator, fromM = (mx, my) => [g[0] * mx + g[1] * my + g[2], g[3] * mx + g[4] * my + g[5]];
  const v = G.view, mpp = 1 / v.scale;
  const z = Math.max(0, Math.min(19, Math.round(Math.log2((2 * R) / (256 * mpp)))));
  const size = (2 * R) / 2 ** z;
  const [ax, ay] = toM(v.cx - w / 2 * mpp, v.cy + h / 2 * mpp), [bx, by] = toM(v.cx + w / 2 * mpp, v.cy - h / 2 * mpp);
  const tx0 = Math.floor((Math.min(ax, bx) + R) / size), tx1 = Math.floor((Math.max(ax, bx) + R) / size);
  const ty0 = Math.floor((R - Math.max(ay, by)) / size), ty1 = Math.floor((R - Math.min(ay, by)) / size);
  if ((tx1 - tx0 + 1) * (ty1 - ty0 + 1) > 80) return;
  ctx.globalAlpha = 0.55;
  for (let tx = tx0; tx <= tx1; tx++) for (let ty = ty0; ty <= ty1; ty++) {
    const url = tpl.replace("{z}", z).replace("{x}", tx).replace("{y}", ty).replace("{s}", "abc"[(tx + ty) % 3]);
    let img = G.tiles.get(url);
    if (!img) { img = new Image(); img.onload = requestDraw; img.src = url; G.tiles.set(url, img); }
    if (!img.complete || !img.naturalWidth) continue;
    const [lx0, ly0] = fromM(tx * size - R, R - ty * size), [lx1, ly1] = fromM((tx + 1) * size - R, R - (ty + 1) * size);
    const [sx0, sy0] = toScreen(lx0, ly0), [sx1, sy1] = toScreen(lx1, ly1);
    ctx.drawImage(img, sx0, sy0, sx1 - sx0, sy1 - sy0);
  }
  ctx.globalAlpha = 1;
}

// ---------------------------------------------------------------------------------- panels
function fmt(x, d = 0) { return x == null || !isFinite(x) ? "–" : Number(x).toFixed(d); }
function pct(x) { return x == null || !isFinite(x) ? "–" : `${(100 * x).toFixed(1)}%`; }
const TEXT_MAX = 200;            // a log string longer than this is shown cut, with "…"
function clip(t) { const v = String(t ?? ""); return v.length > TEXT_MAX ? v.slice(0, TEXT_MAX) + "…" : v; }

// Every log-derived string reaches the page as text (DOM nodes, textContent), never as markup, and every
// style through the CSSOM (element.style), which the page's Content-Security-Policy allows.
function h(tag, cls, ...kids) {
  const e = document.createElement(tag);
  if (cls) e.className = cls;
  for (const k of kids) if (k != null) e.append(k instanceof Node ? k : clip(k));
  return e;
}

function battery(pctValue) {
  if (pctValue == null || !isFinite(pctValue)) return h("td", "", "–");
  const v = Math.max(0, Math.min(100, Number(pctValue)));
  const bar = h("i", v < 30 ? "low" : v < 50 ? "mid" : "");
  bar.style.width = `${v}%`;
  return h("td", "", h("span", "batt", bar), `${fmt(pctValue)}%`);
}

function drawFleet(s) {
  const rows = Object.values(s.uav).map((u) => {
    const st = displayState(u), c = u.cmd;
    const cmd = h("td", "");
    if (c) {
      if (c.cmd !== "reposition") cmd.append(clip(c.cmd), " ");
      cmd.append(h("span", c.ok ? "res-ok" : "res-bad", c.result));
      if (c.latency_ms != null) cmd.append(" ", h("span", "dim", `${fmt(c.latency_ms)} ms`));
      cmd.append(" ", h("span", "dim", `#${clip(c.period)}`));
    } else cmd.append("–");
    const tr = h("tr", "", h("td", "", u.id), h("td", "", h("span", STATE_COLORS[st] ? `st st-${st}` : "st", st)),
      h("td", "num", fmt(u.alt, 1)), battery(u.batt), cmd);
    tr.dataset.uav = clip(u.id); tr.dataset.state = clip(st);
    return tr;
  });
  $("fleet").tBodies[0].replaceChildren(...rows);
}

function clockOf(e) {
  return e.wallT ? new Date(e.wallT * 1000).toLocaleTimeString([], { hour12: false }) : "";
}

function drawEvents(s) {
  const items = s.events.slice().reverse().map((e) =>
    h("li", `ev-${e.level}`, h("span", "t", clockOf(e)), h("span", "kind", `${clip(e.kind)}${e.uav ? " · " + clip(e.uav) : ""}`), h("span", "", e.detail)));
  $("events").replaceChildren(...items);
  $("ev-count").textContent = `(${s.events.length})`;
}

function ll(p) { return p ? `${Number(p[0]).toFixed(6)},${Number(p[1]).toFixed(6)}` : "–"; }

function drawPeriod(s) {
  const p = s.plan;
  if (!p) { $("period-head").textContent = "Period"; return; }
  const byTarget = new Map((p.targets || []).map((t) => [t.id, t]));
  let dist = 0, energy = 0;
  const rows = s.periodCmds.map((c) => {
    dist += Number(c.distance_m) || 0; energy += Number(c.energy_j) || 0;
    const t = byTarget.get(c.target);
    return h("tr", "", h("td", "", c.uav), h("td", "", ll(c.from_latlon)), h("td", "", ll([c.lat, c.lon])),
      h("td", "num", fmt(c.distance_m, 1)), h("td", "num", fmt((c.energy_j || 0) / 1e3, 2)),
      h("td", "num", t ? t.ues_covered : "–"), h("td", c.ok ? "res-ok" : "res-bad", c.result));
  });
  $("period").tBodies[0].replaceChildren(...rows);
  $("period").tFoot.replaceChildren(h("tr", "", h("td", "", "total"), h("td"), h("td"), h("td", "num", fmt(dist, 1)),
    h("td", "num", fmt(energy / 1e3, 2)), h("td"), h("td")));
  const pred = s.prediction && s.prediction.period === p.period ? ` · predicted ${fmt(s.prediction.lead_s)} s ahead, mean shift ${fmt(s.prediction.mean_shift_m)} m` : "";
  $("period-head").textContent = `Period ${p.period} · feed t=${fmt(p.feed_t - (s.t0 ?? p.feed_t))} s · coverage ${pct(p.coverage_ratio)} (planned on ${p.period ? "predicted" : "current"} UEs) · plan ${fmt(p.plan_ms, 1)} ms${pred}`;
  $("period-notes").textContent = [...(p.notes || []), p.skipped || ""].filter(Boolean).map((n) => `note: ${n}`).join("  ");
}

function drawHeader(s) {
  $("s-period").textContent = s.period ?? "–";
  $("s-feedt").textContent = s.feedT != null && s.t0 != null ? `${fmt(s.feedT - s.t0)} s` : "–";
  const n = s.ues ? s.ues.n_ues : null;
  $("s-ues").textContent = n ?? "–";
  $("s-cov").textContent = s.plan ? pct(s.plan.coverage_ratio) : "–";
  const f = s.fixes;
  $("s-fixes").textContent = f ? `${f.accepted ?? "–"} ok, ${Object.values(f.dropped || {}).reduce((a, b) => a + b, 0)} dropped` : "–";
}

// coverage over time: the ui_report the server computes with gcs report's own code
const chart = $("chart"), cctx = chart.getContext("2d");
function drawChart() {
  const [w, h] = sizeCanvas(chart, cctx), ctx = cctx, rep = G.report;
  ctx.clearRect(0, 0, w, h);
  const L = 34, R = 8, T = 8, B = 20, pw = w - L - R, ph = h - T - B;
  ctx.strokeStyle = "#263241"; ctx.fillStyle = "#8a97a6"; ctx.font = "10px system-ui, sans-serif"; ctx.lineWidth = 1;
  for (const v of [0, 25, 50, 75, 100]) {
    const y = T + ph * (1 - v / 100);
    ctx.beginPath(); ctx.moveTo(L, y); ctx.lineTo(L + pw, y); ctx.stroke(); ctx.fillText(`${v}%`, 2, y + 3);
  }
  G.stats.chartPoints = 0;
  if (!rep || !rep.coverage_over_time || !rep.coverage_over_time.t_s.length) {
    ctx.fillText("coverage appears after the first period's UE samples", L + 8, T + ph / 2);
    $("cov-means").textContent = "";
    return;
  }
  const c = rep.coverage_over_time, t = c.t_s, t0 = t[0], t1 = Math.max(t[t.length - 1], t0 + 1);
  const X = (x) => L + ((x - t0) / (t1 - t0)) * pw, Y = (v) => T + ph * (1 - v);
  for (const p of rep.per_period || []) {
    ctx.strokeStyle = "rgba(138,151,166,0.25)"; ctx.beginPath(); ctx.moveTo(X(p.feed_t), T); ctx.lineTo(X(p.feed_t), T + ph); ctx.stroke();
  }
  const series = (vals, color, dash) => {
    ctx.strokeStyle = color; ctx.lineWidth = 1.6; ctx.setLineDash(dash || []); ctx.beginPath();
    let pen = false, n = 0;
    vals.forEach((v, i) => {
      if (v == null || !isFinite(v)) { pen = false; return; }
      pen ? ctx.lineTo(X(t[i]), Y(v)) : ctx.moveTo(X(t[i]), Y(v)); pen = true; n++;
    });
    ctx.stroke(); ctx.setLineDash([]);
    return n;
  };
  G.stats.chartPoints = series(c.reactive, "#f0b429", [4, 3]) + series(c.planned, "#4fb3ff");
  if (c.flown && c.flown.some((v) => v != null)) G.stats.chartPoints += series(c.flown, "#3ccf7c");
  ctx.fillStyle = "#8a97a6";
  ctx.fillText("0 s", L, h - 5); ctx.fillText(`${fmt(t1 - t0)} s of feed time`, L + pw - 90, h - 5);
  const cur = G.state && G.state.feedT;
  if (cur != null && cur >= t0 && cur <= t1 && G.cursor < G.records.length - 1) {
    ctx.fillStyle = "rgba(13,18,23,0.55)"; ctx.fillRect(X(cur), T, L + pw - X(cur), ph);  // after the cursor: dimmed
    ctx.strokeStyle = "#d7dee6"; ctx.beginPath(); ctx.moveTo(X(cur), T); ctx.lineTo(X(cur), T + ph); ctx.stroke();
  }
  $("cov-means").textContent = `mean: predictive ${pct(rep.predictive.mean_coverage_planned)}` +
    (rep.predictive.mean_coverage_flown != null ? ` (flown ${pct(rep.predictive.mean_coverage_flown)})` : "") +
    ` · reactive ${pct(rep.reactive.mean_coverage)}`;
}

// ---------------------------------------------------------------------------------- test hook
// A read-only summary of what is on screen, for the browser tests and `gcs bench ui`.
G.snapshot = () => {
  const s = G.state || newState();
  return {
    synced: G.synced, mode: G.hello && G.hello.mode, records: G.records.length, cursor: G.cursor,
    period: s.period, feedT: s.feedT, lastType: G.records[G.cursor] ? G.records[G.cursor].type : null,
    uavs: Object.values(s.uav).map((u) => ({ id: u.id, x: u.x, y: u.y, state: displayState(u), alt: u.alt, batt: u.batt })),
    stats: { ...G.stats }, gaps: G.gaps, events: s.events.length,
  };
};

// Mean time of a full synchronous redraw (map + panels + chart), for `gcs bench ui`.
G.redrawMs = (n) => {
  const t = performance.now();
  for (let i = 0; i < n; i++) draw();
  return (performance.now() - t) / n;
};

wireMap();
wireTimeline();
connect();
