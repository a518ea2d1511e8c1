// p3dof live view: meshcat 3-D rig, uPlot plots, status and controls over the /api endpoints.
// Units: the API is SI (m, rad, s); this page shows mm and degrees, always labelled.
"use strict";

const WINDOW_S = 20;          // rolling plot window [s]
const PLOT_DT_S = 0.02;       // plot resolution: at most 50 points per second per series
const DRAW_MS = 50;           // plots and the 3-D view redraw at most 20 times a second
const STATUS_MS = 250;        // the status table at most 4 times a second
const DEG = 180 / Math.PI;
const params = new URLSearchParams(location.search);
const TOKEN = params.get("token") || "";

const state = {
  fields: null, idx: {}, info: {}, t: [], series: {}, plots: [], viewer: null, sceneReady: false,
  lastStatus: null, frames: 0, ws: null, limitDeg: 45,
};
window.p3dofView = state;  // for scripts and tests: frames received, last status

function $(id) { return document.getElementById(id); }

// ------------------------------------------------------------------------------- controls
async function post(path, body) {
  if (state.finished) return { ok: false, finished: true };  // nothing to control: no failed requests
  const headers = { "Content-Type": "application/json" };
  if (TOKEN) headers["X-P3dof-Token"] = TOKEN;
  try {
    const r = await fetch(path, { method: "POST", headers, body: JSON.stringify(body || {}) });
    const j = await r.json();
    if (!j.ok) note(`${path}: ${j.error || r.status}`, true);
    return j;
  } catch (e) {
    note(`${path}: ${e}`, true);
    return { ok: false };
  }
}

function note(text, bad) {
  const li = document.createElement("li");
  li.textContent = `${new Date().toLocaleTimeString()}  ${text}`;
  if (bad) li.style.color = "#c0392b";
  const ul = $("events");
  ul.insertBefore(li, ul.firstChild);
  while (ul.children.length > 40) ul.removeChild(ul.lastChild);
}

function estop() {
  if (state.finished) return;
  // the open WebSocket first (no new connection to set up), the HTTP endpoint as well
  state.estopAt = Date.now();
  if (state.ws && state.ws.readyState === WebSocket.OPEN) state.ws.send(JSON.stringify({ type: "estop" }));
  post("/api/estop").then(j => j.ok && note("E-STOP latched"));
}
$("btn-estop").addEventListener("pointerdown", estop);  // on press, not on release
$("btn-estop").addEventListener("keydown", ev => { if (ev.key === "Enter" || ev.key === " ") estop(); });
document.addEventListener("keydown", ev => { if (ev.key === "Escape") estop(); });
$("btn-reset").addEventListener("click", () => post("/api/reset").then(j => j.ok && note("e-stop reset: paused")));
$("btn-pause").addEventListener("click", () => post("/api/pause").then(j => j.ok && note("pause")));
$("btn-resume").addEventListener("click", () => post("/api/resume").then(j => j.ok && note("resume")));
$("btn-park").addEventListener("click", () => post("/api/park").then(j => j.ok && note("park")));
$("btn-save").addEventListener("click", () => post("/api/profile").then(j => {
  if (j.ok) { $("save-msg").textContent = `wrote ${j.path}`; note(`profile saved to ${j.path}`); }
}));

const GAIN_LABELS = { master: "intensity (all)", heave: "heave", tilt: "tilt (sustained accel.)", rotation: "rotation (onsets)" };
function buildGains(ranges) {
  const box = $("gains");
  box.textContent = "";
  for (const [name, [lo, hi]] of Object.entries(ranges)) {
    const row = document.createElement("div");
    row.className = "gain";
    const lab = document.createElement("label");
    lab.textContent = GAIN_LABELS[name] || name;
    lab.htmlFor = `gain-${name}`;
    const inp = document.createElement("input");
    Object.assign(inp, { type: "range", min: lo, max: hi, step: 0.05, value: 1, id: `gain-${name}` });
    const val = document.createElement("span");
    val.id = `gain-${name}-val`;
    val.textContent = "1.00×";
    inp.addEventListener("input", () => { val.textContent = `${Number(inp.value).toFixed(2)}×`; });
    inp.addEventListener("change", () => post("/api/gains", { [name]: Number(inp.value) }));
    row.append(lab, inp, val);
    box.append(row);
  }
}

// ------------------------------------------------------------------------------- plots
const PLOTS = [
  { id: "plot-accel", title: "Car acceleration in [m/s²]", y: "m/s²", series: [
    ["ax_mps2", "ax (fwd)", "#d62728"], ["ay_mps2", "ay (left)", "#2ca02c"], ["az_mps2", "az (up)", "#1f77b4"]],
    f: v => v, span: 2 },
  { id: "plot-heave", title: "Heave cue [mm]: before / after the soft limit", y: "mm", series: [
    ["raw_target_heave_m", "heave raw", "#f0a33a", [6, 4]], ["target_heave_m", "heave limited", "#2d6cdf"]],
    f: v => v * 1000, span: 5 },
  { id: "plot-tilt", title: "Roll / pitch cue [deg]: before / after the soft limit", y: "deg", series: [
    ["raw_target_roll_rad", "roll raw", "#e377c2", [6, 4]], ["target_roll_rad", "roll limited", "#9467bd"],
    ["raw_target_pitch_rad", "pitch raw", "#bcbd22", [6, 4]], ["target_pitch_rad", "pitch limited", "#8c564b"]],
    f: v => v * DEG, span: 2 },
  { id: "plot-motors", title: "Motor angles [deg]: desired (dashed) / commanded (thin) / actual, ±limit", y: "deg", series: [
    ["desired1_rad", "m1 desired", "#d62728", [5, 4]], ["commanded1_rad", "m1 cmd", "#d62728", null, 1],
    ["actual1_rad", "m1 actual", "#d62728", null, 2.2],
    ["desired2_rad", "m2 desired", "#2ca02c", [5, 4]], ["commanded2_rad", "m2 cmd", "#2ca02c", null, 1],
    ["actual2_rad", "m2 actual", "#2ca02c", null, 2.2],
    ["desired3_rad", "m3 desired", "#1f77b4", [5, 4]], ["commanded3_rad", "m3 cmd", "#1f77b4", null, 1],
    ["actual3_rad", "m3 actual", "#1f77b4", null, 2.2]],
    f: v => v * DEG, limits: true, span: 10 },
  { id: "plot-latency", title: "Tick latency [ms]", y: "ms", series: [["latency_s", "latency", "#444"]],
    f: v => v * 1000, span: 1, positive: true },
];

function plotWidth(el) { return Math.max(300, el.clientWidth - 6); }

// The value axis always spans at least +-span (a quiet signal still gets a readable scale) and
// gets a tick every ~24 px, each labelled with its number; the unit is in the axis label.
function yRange(p) {
  return (u, lo, hi) => {
    if (lo == null || !isFinite(lo)) { lo = 0; hi = 0; }
    let a = Math.min(lo, p.positive ? 0 : -p.span), b = Math.max(hi, p.span);
    const pad = 0.06 * (b - a);
    return [p.positive ? 0 : a - pad, b + pad];
  };
}

function tickText(v) {
  const a = Math.abs(v);
  if (a === 0) return "0";
  if (a >= 100) return v.toFixed(0);
  if (a >= 10) return Number.isInteger(v) ? String(v) : v.toFixed(1);
  return String(Math.round(v * 1000) / 1000);
}

function buildPlots() {
  for (const p of PLOTS) {
    const el = $(p.id);
    el.textContent = "";
    const series = [{ label: "t [s]" }];
    for (const [, label, color, dash, width] of p.series) {
      series.push({ label, stroke: color, width: width || 1.5, dash: dash || undefined, points: { show: false } });
    }
    if (p.limits) {
      series.push({ label: "+limit", stroke: "#c0392b", dash: [2, 3], width: 1, points: { show: false } });
      series.push({ label: "-limit", stroke: "#c0392b", dash: [2, 3], width: 1, points: { show: false } });
    }
    const opts = {
      title: p.title, width: plotWidth(el), height: p.id === "plot-motors" ? 250 : 200,
      scales: { x: { time: false }, y: { range: yRange(p) } }, series, legend: { live: false },
      axes: [
        { label: "session time [s]", size: 36, space: 50 },
        { label: `[${p.y}]`, size: 58, space: 16, values: (u, vals) => vals.map(tickText) },
      ],
    };
    const data = series.map(() => []);
    p.data = data;
    p.u = new uPlot(opts, data, el);
    state.plots.push(p);
  }
  window.addEventListener("resize", () => { for (const p of state.plots) p.u.setSize({ width: plotWidth($(p.id)), height: p.u.height }); });
}

function addRows(rows) {
  const ti = state.idx.t_s;
  for (const r of rows) {
    const t = r[ti];
    if (state.t.length && t < state.t[state.t.length - 1]) {  // a new run / replay restart
      for (const p of state.plots) for (const d of p.data) d.length = 0;
      state.t.length = 0;
    }
    if (state.t.length && t < state.t[state.t.length - 1] + PLOT_DT_S) continue;  // plot resolution
    state.t.push(t);
    for (const p of state.plots) {
      p.data[0].push(t);
      p.series.forEach(([name], k) => p.data[k + 1].push(p.f(r[state.idx[name]])));
      if (p.limits) { p.data[p.series.length + 1].push(state.limitDeg); p.data[p.series.length + 2].push(-state.limitDeg); }
    }
  }
  const tEnd = state.t[state.t.length - 1];
  let cut = 0;
  while (cut < state.t.length && state.t[cut] < tEnd - WINDOW_S) cut++;
  if (cut) {
    state.t.splice(0, cut);
    for (const p of state.plots) for (const d of p.data) d.splice(0, cut);
  }
}

function redraw() { for (const p of state.plots) p.u.setData(p.data); }

// Drawing is paced by the browser (requestAnimationFrame) and capped at DRAW_MS: frames that
// arrive faster only update the buffers, so a slow machine or phone keeps the page responsive.
let lastDraw = 0, lastStatus = 0;
function drawLoop(ts) {
  requestAnimationFrame(drawLoop);
  if (ts - lastDraw < DRAW_MS) return;
  lastDraw = ts;
  if (state.plotsDirty) { redraw(); state.plotsDirty = false; }
  if (state.pendingScene && state.viewer) {
    for (const [path, matrix] of state.pendingScene) state.viewer.handle_command({ type: "set_transform", path, matrix: new Float32Array(matrix) });
    state.pendingScene = null;
  }
  if (state.pendingUsage) { showUsage(state.pendingUsage); state.pendingUsage = null; }
  if (state.pendingStatus && ts - lastStatus >= STATUS_MS) { showStatus(state.pendingStatus); state.pendingStatus = null; lastStatus = ts; }
}

// ----------------------------------------------------------------------------- usage & status
function buildUsage() {
  const box = $("usage");
  box.textContent = "";
  for (const dof of ["heave", "roll", "pitch"]) {
    const row = document.createElement("div");
    row.className = "meter";
    row.id = `meter-${dof}`;
    row.innerHTML = `<span>${dof}</span><div class="bar"><div class="raw"></div><div class="lim"></div>` +
      `<div class="edge" style="left:calc(100% - 2px)"></div></div><span class="txt">—</span>`;
    box.append(row);
  }
}

function showUsage(u) {
  if (!u) return;
  for (const [dof, v] of Object.entries(u.per_dof)) {
    const row = $(`meter-${dof}`);
    if (!row) continue;
    const raw = Math.abs(v.raw), lim = Math.abs(v.limited);
    row.querySelector(".raw").style.width = `${Math.min(100, raw * 100)}%`;
    row.querySelector(".lim").style.width = `${Math.min(100, lim * 100)}%`;
    row.querySelector(".txt").textContent = `${(lim * 100).toFixed(0)} % (raw ${(raw * 100).toFixed(0)} %)`;
    row.classList.toggle("over", raw > 1);
  }
  $("ray").textContent = u.edge_fraction_raw == null ? "outside" : `${(u.edge_fraction_raw * 100).toFixed(0)} %`;
}

function fmt(v, digits) {
  if (v == null) return "—";
  if (typeof v === "number") return Number.isInteger(v) ? String(v) : v.toFixed(digits == null ? 3 : digits);
  if (typeof v === "object") return Object.entries(v).map(([k, x]) => `${k} ${fmt(x, digits)}`).join(", ") || "none";
  return String(v);
}

function showStatus(s) {
  state.lastStatus = s;
  const c = s.controls || {};
  const mode = $("mode");
  let text = "stopped", cls = "off";
  if (state.finished) { text = "finished"; cls = "done"; }
  else if (state.isReplay) { text = s.replay && !s.replay.playing ? "replay (paused)" : "replay"; cls = "warn"; }
  else if (c.estop) { text = "E-STOP"; cls = "bad"; }
  else if (c.parked) { text = "parked"; cls = "warn"; }
  else if (c.paused) { text = "paused"; cls = "warn"; }
  else if (s.running && s.active) { text = "driving"; cls = "ok"; }
  else if (s.running) { text = `waiting (${s.telemetry_state || "no telemetry"})`; cls = "warn"; }
  mode.textContent = text;
  mode.className = `pill ${cls}`;
  $("btn-estop").classList.toggle("latched", !!c.estop);
  const rows = [];
  const add = (k, v) => rows.push([k, v]);
  if (s.info && s.info.game) add("game", s.info.game);  // --source auto: the game it found
  if (s.source) {
    add("source", `${s.source.description || s.source.url}`);
    add("packets", `${s.source.received} received, ${s.source.accepted} accepted; rejected: ${fmt(s.source.rejected)}`);
  }
  add("telemetry state", s.telemetry_state);
  if (s.watchdog) add("watchdog", `${s.watchdog.tripped ? "TRIPPED" : "ok"} (last sample ${fmt(s.watchdog.age_s, 2)} s ago, timeout ${s.watchdog.timeout_s} s, trips ${s.watchdog.trips})`);
  if (s.pose) add("plate pose", `heave ${(s.pose.heave_m * 1000).toFixed(1)} mm, roll ${(s.pose.roll_rad * DEG).toFixed(2)}°, pitch ${(s.pose.pitch_rad * DEG).toFixed(2)}°; parasitic x ${(s.pose.x_m * 1000).toFixed(2)} mm, y ${(s.pose.y_m * 1000).toFixed(2)} mm, yaw ${(s.pose.yaw_rad * DEG).toFixed(3)}°`);
  if (s.pose_out) {
    const po = s.pose_out, f = po.fields;
    const what = f ? `${po.tracker} → ${po.mapping}: sway ${f.sway_mm.toFixed(2)} mm, surge ${f.surge_mm.toFixed(2)} mm, heave ${f.heave_mm.toFixed(2)} mm, yaw ${f.yaw_deg.toFixed(3)}°, roll ${f.roll_deg.toFixed(2)}°, pitch ${f.pitch_deg.toFixed(2)}°`
      : (po.pose ? `${po.url}: x ${(po.pose.x_m * 1000).toFixed(2)} mm, y ${(po.pose.y_m * 1000).toFixed(2)} mm, z ${(po.pose.z_m * 1000).toFixed(1)} mm` : po.url);
    add("pose out (VR)", `${what}; ${po.sent} written, ${po.skipped} skipped, ${po.errors} errors`);
  }
  if (s.motors_rad) add("motors actual", s.motors_rad.actual.map(v => `${(v * DEG).toFixed(2)}°`).join("  "));
  if (s.datagram_latency) {
    const d = s.datagram_latency;
    add(`datagram → ${d.to}`, `p50 ${fmt(d.p50_ms, 2)} ms, p99 ${fmt(d.p99_ms, 2)} ms, max ${fmt(d.max_ms, 2)} ms (${fmt(d.n, 0)} datagrams, stamped by the ${d.clock === "kernel" ? "kernel" : "reader"})`);
  }
  if (s.latency_ms && s.latency_ms.p50 != null) add("tick latency", `p50 ${fmt(s.latency_ms.p50, 3)} ms, p99 ${fmt(s.latency_ms.p99, 3)} ms, max ${fmt(s.latency_ms.max, 3)} ms`);
  if (s.counters) add("counters", fmt(s.counters, 0));
  if (s.sink) add("sink", s.sink);
  if (s.device && Object.keys(s.device).length) {
    const d = s.device;
    add("device flags", (d.device_flags || []).join(" ") || "—");
    add("link", `sent ${fmt(d.setpoints_sent)}, accepted ${fmt(d.device_accepted)}, lost ${fmt(d.device_lost)}, CRC errors ${fmt(d.device_crc_errors)}, retries ${fmt(d.retries)}, reconnects ${fmt(d.reconnects)}`);
  }
  if (s.gains_in_use) add("gains in use", fmt(s.gains_in_use, 2));
  if (s.view) add("view", `${s.view.clients} client(s), ${s.view.rows_dropped} rows dropped`);
  const tb = $("status");
  tb.textContent = "";
  for (const [k, v] of rows) {
    const tr = document.createElement("tr");
    const a = document.createElement("td"); a.textContent = k;
    const b = document.createElement("td"); b.textContent = v;
    tr.append(a, b);
    tb.append(tr);
  }
}

// ------------------------------------------------------------------------------- replay
function setupReplay(info) {
  $("brand").textContent = "p3dof replay";
  $("conn").textContent = "recorded";
  document.title = "p3dof replay";
  $("replaybar").hidden = false;
  const scrub = $("rp-scrub");
  scrub.addEventListener("pointerdown", () => { state.scrubbing = true; });
  scrub.addEventListener("change", () => {
    state.scrubbing = false;
    post("/api/replay", { seek_s: Number(scrub.value) });
  });
  $("rp-play").addEventListener("click", () => {
    const playing = !(state.replay && state.replay.playing);
    post("/api/replay", { play: playing }).then(j => j.ok && showReplay(j.replay));
  });
  $("rp-speed").addEventListener("change", ev => post("/api/replay", { speed: Number(ev.target.value) }));
  document.addEventListener("keydown", ev => {
    if (ev.key === " " && ev.target.tagName !== "INPUT" && ev.target.tagName !== "SELECT") { ev.preventDefault(); $("rp-play").click(); }
  });
}

function showReplay(r) {
  if (!r) return;
  state.replay = r;
  const scrub = $("rp-scrub");
  scrub.min = r.t0_s; scrub.max = r.t1_s;
  if (!state.scrubbing) scrub.value = r.t_s;
  $("rp-time").textContent = `${r.t_s.toFixed(1)} / ${r.t1_s.toFixed(1)} s`;
  $("rp-play").textContent = r.playing ? "Pause" : "Play";
  const sel = $("rp-speed");
  if (document.activeElement !== sel) sel.value = String(r.speed);
}

// ------------------------------------------------------------------------------- finished
const REASONS = {
  "end of recording": "the recording ended", duration: "the requested duration ran out",
  signal: "stopped with Ctrl-C / a signal", "device lost": "the device was lost", stopped: "stopped",
  "e-stop": "the e-stop was pressed and stayed latched",
};

function showFinished(f) {
  if (state.finished) return;
  state.finished = f;
  const box = $("finished");
  box.hidden = false;
  const s = f.summary || {};
  $("finished-why").textContent = `— ${REASONS[f.reason] || f.reason}, after ${Number(s.sim_time_s || 0).toFixed(1)} s`;
  const ul = $("finished-story");
  ul.textContent = "";
  for (const line of f.story || []) { const li = document.createElement("li"); li.textContent = line; ul.append(li); }
  const files = f.files || [];
  $("finished-files").textContent = files.length ? `files: ${files.join(", ")}` : "no files written (give --out DIR to keep the run)";
  for (const b of document.querySelectorAll("header .buttons button, #gains input, #btn-save")) b.disabled = true;
  const mode = $("mode");
  mode.textContent = "finished";
  mode.className = "pill done";
  $("conn").textContent = "run finished";
  $("conn").className = "pill done";
  note(`run finished: ${REASONS[f.reason] || f.reason}`);
}

// ------------------------------------------------------------------------------- stream
function connect() {
  const proto = location.protocol === "https:" ? "wss" : "ws";
  const ws = new WebSocket(`${proto}://${location.host}/api/stream${TOKEN ? `?token=${encodeURIComponent(TOKEN)}` : ""}`);
  ws.binaryType = "arraybuffer";
  state.ws = ws;
  ws.onopen = () => {
    if (state.finished) return;
    $("conn").textContent = state.isReplay ? "recorded" : "live";
    $("conn").className = "pill ok";
  };
  ws.onclose = () => {
    if (state.finished) return;  // the run is over: the page keeps what it shows, no reconnects
    $("conn").textContent = "offline"; $("conn").className = "pill off";
    setTimeout(connect, 1000);
  };
  ws.onmessage = ev => {
    if (typeof ev.data !== "string") {
      if (state.viewer) state.viewer.handle_command_bytearray(new Uint8Array(ev.data));
      return;
    }
    const m = JSON.parse(ev.data);
    if (m.type === "hello") {
      state.fields = m.fields;
      state.idx = Object.fromEntries(m.fields.map((f, i) => [f, i]));
      state.info = m.info;
      state.limitDeg = m.info.limit_rad * DEG;
      $("what").textContent = `${m.info.source || ""} → ${m.info.solver || ""} → ${m.info.sink || ""}`;
      $("ramp").textContent = m.info.gain_ramp_per_s;
      buildGains(m.info.gain_ranges);
      if (m.info.finished) showFinished(m.info.finished);
      if (m.info.mode === "replay") {  // a recording: nothing to control but the replay itself
        for (const b of document.querySelectorAll("header .buttons button")) b.style.display = "none";
        $("gains").closest(".panel").style.display = "none";
        $("what").textContent = `replay of ${m.info.source}`;
        state.isReplay = true;
        setupReplay(m.info);
      }
    } else if (m.type === "scene_ready") {
      state.sceneReady = true;
    } else if (m.type === "frame") {
      state.frames += 1;
      if (m.finished) showFinished(m.finished);
      if (m.rows && state.fields) { addRows(m.rows); state.plotsDirty = true; }
      if (m.scene) state.pendingScene = m.scene;
      if (m.usage) state.pendingUsage = m.usage;
      if (m.status) { state.pendingStatus = m.status; state.lastStatus = m.status; }
      if (m.status && m.status.replay) showReplay(m.status.replay);
      if (m.status && m.status.controls && state.frames % 15 === 1) syncGains(m.status.controls.gains);
    }
  };
}

function syncGains(g) {  // show what the server holds (another client may have moved a slider)
  for (const [k, v] of Object.entries(g || {})) {
    const inp = $(`gain-${k}`);
    if (inp && document.activeElement !== inp) { inp.value = v; $(`gain-${k}-val`).textContent = `${Number(v).toFixed(2)}×`; }
  }
}

// -------------------------------------------------------------------------------- start
buildPlots();
buildUsage();
state.viewer = new MeshCat.Viewer($("scene"));
connect();
requestAnimationFrame(drawLoop);
