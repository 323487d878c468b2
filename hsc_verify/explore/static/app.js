// hsc_verify explorer: the page's logic (no framework; Plotly.js for the plots).
//
// State lives in the URL hash (mode, grid, the run's weights and names, its
// driver, the pinned run), so a copied address reproduces the view. Every
// request goes to this page's own server: /api/info, /api/map (+
// /api/map/progress while it computes) and /api/simulate. A refused or failed request shows the server's
// one-line reason in the red box.
"use strict";

const COLORS = {
  run: "#1d2330", pin: "#e07b00", right: "#c0392b", left: "#2458c6",
  obstacle: "rgba(80, 86, 100, 0.75)", zone: "rgba(80, 86, 100, 0.9)",
};
const FLOOR = 1e-16;  // a zero certificate on the log axis
// the classes' colours (Okabe & Ito's colour-blind-safe set: told apart under deuteranopia
// and protanopia, which a test simulates; not in grey): undecided human, uncooperative,
// undecided, cooperative, unclassified
const CLASS_COLORS = ["#bbbbbb", "#d55e00", "#f0e442", "#0072b2", "#56b4e9"];
// no path off this machine: Plotly's "Share chart..." (an upload to its cloud, on by
// default, to plotlyServerURL) is turned off, its button removed and its address emptied
const PLOT_CONFIG = { responsive: true, displaylogo: false, showSendToCloud: false,
  plotlyServerURL: "", toImageButtonOptions: { format: "svg" },  // a vector figure
  modeBarButtonsToRemove: ["select2d", "lasso2d", "autoScale2d", "sendChartToCloud"] };
const FONT = { family: "system-ui, -apple-system, 'Segoe UI', Roboto, 'DejaVu Sans', sans-serif",
  size: 12, color: "#1d2330" };
const MAP_VARS = [
  { key: "J_coop", title: "J<sub>coop</sub> (log<sub>10</sub>)" },
  { key: "J_comp", title: "J<sub>comp</sub>" },
  { key: "collision", title: "collision" },
  { key: "class", title: "interaction class" },
];

const $ = (id) => document.getElementById(id);
const app = {
  info: null, state: null, run: null, pinned: null, maps: {}, runSeq: 0, pinSeq: 0,
  mapSeq: 0, mapShown: null, bound: new Set(),
  // the view the address holds: what the maps and the last successful run show (a value the
  // server refused never gets there)
  committed: null, runAbort: null, mapAbort: null,
  dirty: new Set(),  // inputs typed into since they were last read: a finished run keeps them
  scrollToRun: false,  // a map tap on a phone: show the run once drawn
};
// the run's fields of the state (those a refused request must not commit)
const RUN_FIELDS = ["w_hr", "w_ar", "solver", "plant", "policy", "driver", "delay", "driver_k",
  "lag"];

// Plotly.js loads without blocking the page's first paint (async): the controls are built
// meanwhile, and the plots wait for it
const plotlyReady = new Promise((resolve, reject) => {
  if (typeof Plotly !== "undefined") { resolve(); return; }
  const tag = document.getElementById("plotly-js");
  tag.addEventListener("load", () => (typeof Plotly !== "undefined" ? resolve()
    : reject(new Error("no Plotly"))));
  tag.addEventListener("error", () => reject(new Error("no Plotly")));
});

// ------------------------------------------------------------------ helpers
class RequestError extends Error {}

class Superseded extends Error {}  // a request aborted because a newer one replaced it

async function getJSON(url, signal) {
  let r;
  try {
    r = await fetch(url, { cache: "no-store", signal });
  } catch (e) {
    if (e && e.name === "AbortError") throw new Superseded("superseded");
    throw new RequestError("cannot reach the server (is hsc-verify explore still running?)");
  }
  let body = null;
  try { body = await r.json(); } catch (e) { body = null; }
  if (!r.ok) {
    const line = body && body.error ? body.error : `HTTP ${r.status}`;
    throw new RequestError(String(line).split("\n")[0]);
  }
  return body;
}

function showError(message) {
  const box = $("error");
  box.textContent = message;
  box.title = `${message} (click to dismiss)`;
  box.hidden = false;
}

function clearError() { $("error").hidden = true; $("error").textContent = ""; }

// A panel whose content no longer matches the controls: dimmed, its clicks blocked, a note
// saying why (``note`` null: fresh again).
function markPanel(panelId, noteId, note) {
  $(panelId).classList.toggle("stale", note !== null);
  $(noteId).hidden = note === null;
  $(noteId).textContent = note || "";
}

// the typed inputs, and every control a refusal can name
const TYPED_IDS = ["w_hr", "w_ar", "delay", "driver_k", "lag"];
const CONTROL_IDS = [...TYPED_IDS, "solver", "plant", "policy", "driver"];
const NAMED = new RegExp(`^(${CONTROL_IDS.join("|")}) `);

function clearFieldErrors() {
  for (const id of CONTROL_IDS) {
    $(id).classList.remove("invalid");
    $(`${id}-error`).hidden = true;
    $(`${id}-error`).textContent = "";
  }
}

function showFieldError(message) {  // the server's line beside the control it names
  const m = NAMED.exec(message);
  if (!m) return;
  $(m[1]).classList.add("invalid");
  $(`${m[1]}-error`).textContent = message;
  $(`${m[1]}-error`).hidden = false;
}

function runMatchesControls() {  // the run shown is that of the controls
  if (!app.run) return true;
  const s = { ...app.state };
  for (const id of TYPED_IDS) s[id] = $(id).value.trim();
  const want = { mode: s.mode, w_hr: s.w_hr, w_ar: s.w_ar, solver: s.solver, plant: s.plant,
    policy: s.policy, ...driverParams(s) };
  return runKey(want) === runKey(app.run.params);
}

function clean(w) {  // a grid weight for display: 0.30000000000000004 -> 0.3
  return String(Number(Number(w).toPrecision(12)));
}

function fmt(v) {
  if (v === null || v === undefined) return "—";
  if (typeof v === "boolean") return v ? "true" : "false";
  if (typeof v === "number") {
    if (Number.isInteger(v)) return String(v);
    const a = Math.abs(v);
    if (a >= 1e-3 && a < 1e5) return String(Number(v.toPrecision(6)));
    return v.toExponential(4).replace(/\.?0+e/, "e");
  }
  if (Array.isArray(v)) return "[" + v.map(fmt).join(", ") + "]";
  if (typeof v === "object") {
    return Object.entries(v).map(([k, x]) => `${k}: ${fmt(x)}`).join(", ");
  }
  return String(v);
}

function el(tag, attrs, text) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  return e;
}

// ------------------------------------------------------------------ URL state
// The driver's parameters: "" is absent (the configuration's value: today's run).
const DRIVER_PARAMS = ["driver", "delay", "driver_k", "lag"];

function runKey(s) {
  const names = [s.mode, s.w_hr, s.w_ar, s.solver, s.plant, s.policy];
  const driver = DRIVER_PARAMS.map((k) => s[k] || "");
  return (driver.some((v) => v !== "") ? [...names, ...driver] : names).join(",");
}

function parseRunKey(text) {
  const p = String(text).split(",");
  if (p.length !== 6 && p.length !== 10) return null;
  const out = { mode: p[0], w_hr: p[1], w_ar: p[2], solver: p[3], plant: p[4], policy: p[5] };
  DRIVER_PARAMS.forEach((k, i) => { out[k] = p.length === 10 ? p[6 + i] : ""; });
  return out;
}

function driverOf(s) { return s.driver || app.info.defaults.driver; }

function readHash() {
  const d = app.info.defaults;
  const h = new URLSearchParams(location.hash.replace(/^#/, ""));
  const get = (k, dflt) => (h.has(k) ? h.get(k) : dflt);
  return {
    mode: get("mode", d.mode), grid: get("grid", String(d.grid)),
    w_hr: get("w_hr", null), w_ar: get("w_ar", null),
    solver: get("solver", d.solver), plant: get("plant", d.plant),
    policy: get("policy", d.policy), pin: h.has("pin") ? parseRunKey(h.get("pin")) : null,
    driver: get("driver", ""), delay: get("delay", ""), driver_k: get("driver_k", ""),
    lag: get("lag", ""),
  };
}

function writeHash() {
  const s = app.committed || app.state;
  const h = new URLSearchParams();
  h.set("mode", s.mode);
  h.set("grid", s.grid);
  if (s.w_hr !== null && s.w_ar !== null) { h.set("w_hr", s.w_hr); h.set("w_ar", s.w_ar); }
  h.set("solver", s.solver);
  h.set("plant", s.plant);
  h.set("policy", s.policy);
  const driver = driverParams(s);
  for (const k of DRIVER_PARAMS) if (driver[k]) h.set(k, driver[k]);
  if (s.pin) h.set("pin", runKey(s.pin));
  const text = "#" + h.toString().replace(/%2C/g, ",");
  if (location.hash !== text) history.replaceState(null, "", text);
}

// ------------------------------------------------------------------ controls
function segmented(container, values, labels, onPick) {
  container.replaceChildren();
  values.forEach((v, i) => {
    const b = el("button", { type: "button", "data-value": String(v) }, labels[i]);
    b.addEventListener("click", () => onPick(String(v)));
    container.appendChild(b);
  });
}

function markActive(container, value) {
  for (const b of container.querySelectorAll("button")) {
    b.classList.toggle("active", b.dataset.value === String(value));
  }
}

function fillSelect(select, options) {
  select.replaceChildren();
  for (const o of options) select.appendChild(el("option", { value: o.value }, o.label));
}

function buildControls() {
  const info = app.info;
  segmented($("mode-buttons"), info.modes, info.modes.map((m) => m.replace("_", " ")),
            (m) => { app.state.mode = m; app.committed.mode = m; syncControls(); loadMap();
              rerun(); });
  fillSelect($("solver"), info.solvers.map((s) => ({ value: s, label: s })));
  fillSelect($("plant"), info.plants.map((p) => ({ value: p, label: p })));
  fillSelect($("policy"), info.policies.map((p) => ({ value: p.name, label: p.label })));
  segmented($("grid-buttons"), info.grids, info.grids.map((g) => `${g} × ${g}`),
            (g) => { app.state.grid = g; app.committed.grid = g; syncControls(); loadMap(); });
  for (const id of ["solver", "plant", "policy"]) {
    $(id).addEventListener("change", () => { app.state[id] = $(id).value; syncControls(); rerun(); });
  }
  buildDriverControls();
  for (const id of TYPED_IDS) {
    $(id).addEventListener("input", () => { app.dirty.add(id); markRunPanel(); });
  }
  $("controls").addEventListener("submit", (ev) => {
    ev.preventDefault();
    app.state.w_hr = $("w_hr").value.trim();
    app.state.w_ar = $("w_ar").value.trim();
    readDriverInputs();
    app.dirty.clear();
    runCurrent();
  });
  $("pin").addEventListener("click", () => {
    if (!app.run) return;
    app.pinned = app.run;
    app.state.pin = { ...app.run.params };
    app.committed.pin = app.state.pin;
    syncControls(); renderRun(); renderMapMarkers();
  });
  $("copy-command").addEventListener("click", async () => {
    const text = $("run-command").textContent;
    try {
      await navigator.clipboard.writeText(text);
      $("copy-command").textContent = "Copied ✓";
    } catch (e) {  // no clipboard here: select the text for a manual copy
      const range = document.createRange();
      range.selectNodeContents($("run-command"));
      window.getSelection().removeAllRanges();
      window.getSelection().addRange(range);
      $("copy-command").textContent = "Selected: press Ctrl+C";
    }
    setTimeout(() => { $("copy-command").textContent = "Copy command"; }, 2500);
  });
  $("unpin").addEventListener("click", () => {
    app.pinned = null; app.state.pin = null; app.committed.pin = null;
    syncControls(); renderRun(); renderMapMarkers();
  });
  const s = info.sets && info.sets.length ? ` · ${info.sets.join(" ")}` : "";
  $("server-info").textContent = `hsc_verify ${info.version} · config ${info.config}${s} · `
    + `${info.workers ? info.workers + " worker" + (info.workers > 1 ? "s" : "") : "in-process"}`
    + (info.estimation ? " · estimation on" : "");
}

function buildDriverControls() {
  const info = app.info;
  const d = info.defaults;
  const options = info.drivers.map((f) => ({ value: f.name, label: f.label }));
  if (!options.some((o) => o.value === d.driver)) {
    options.push({ value: d.driver, label: `${d.driver} (the configuration's)` });
  }
  fillSelect($("driver"), options);
  const r = info.driver_ranges;
  // the arrows' steps; the form is not checked by the browser (novalidate): the server's
  // one-line rule is the message
  const limits = { delay: [r.delay[0], r.delay[1], r.delay[2]], driver_k: [...r.driver_k, 0.1],
    lag: [...r.lag, 0.01] };
  for (const [id, [lo, hi, step]] of Object.entries(limits)) {
    Object.assign($(id), { min: lo, max: hi, step });
  }
  $("delay").placeholder = String(d.delay);
  $("driver_k").placeholder = d.driver_k === null ? `${d.human_k} (human.k)` : String(d.driver_k);
  $("lag").placeholder = String(d.lag);
  $("driver").addEventListener("change", () => {
    const v = $("driver").value;
    app.state.driver = v === d.driver ? "" : v;
    readDriverInputs();
    syncControls();
    rerun();
  });
}

function readDriverInputs() {
  for (const id of ["delay", "driver_k", "lag"]) {
    app.state[id] = $(id).value.trim();
    app.dirty.delete(id);
  }
}

function driverParams(s) {  // the run's driver parameters; a lag only for two_point
  const p = { driver: s.driver || "", delay: s.delay || "", driver_k: s.driver_k || "",
    lag: driverOf(s) === "two_point" ? s.lag || "" : "" };
  if (p.lag !== "") p.driver = "two_point";  // the query takes a lag with its family only
  return p;
}

function driverText(p) {
  const parts = [];
  if (p.driver) parts.push(`${p.driver.replace("_", "-")} driver`);
  if (p.delay) parts.push(`delay ${p.delay} s`);
  if (p.driver_k) parts.push(`k ${p.driver_k}`);
  if (p.lag) parts.push(`lag ${p.lag} s`);
  return parts.length ? ", " + parts.join(", ") : "";
}

function syncControls() {
  const s = app.state;
  markActive($("mode-buttons"), s.mode);
  markActive($("grid-buttons"), s.grid);
  $("solver").value = s.solver;
  $("plant").value = s.plant;
  $("policy").value = s.policy;
  // an input typed into and not yet read keeps its text (a run finishing meanwhile)
  if (s.w_hr !== null && !app.dirty.has("w_hr")) $("w_hr").value = s.w_hr;
  if (s.w_ar !== null && !app.dirty.has("w_ar")) $("w_ar").value = s.w_ar;
  $("driver").value = driverOf(s);
  for (const id of ["delay", "driver_k", "lag"]) {
    if (!app.dirty.has(id)) $(id).value = s[id] || "";
  }
  $("lag").disabled = driverOf(s) !== "two_point";
  const ref = app.info.policies.find((p) => p.name === s.policy);
  const note = $("policy-note");
  note.hidden = !(ref && ref.reference);
  note.className = "note reference";
  note.textContent = "Reference, not deployable: it reads the human's true w_HR.";
  $("pin").disabled = !app.run;
  $("unpin").disabled = !s.pin;
  $("pin-label").textContent = s.pin
    ? `Pinned: ${s.pin.mode}, w_HR = ${s.pin.w_hr}, w_AR = ${s.pin.w_ar}, ${s.pin.solver}, `
      + `${s.pin.plant}, ${s.pin.policy}${driverText(s.pin)}`
    : "Pin a run to overlay the next ones on it.";
  writeHash();
}

// ------------------------------------------------------------------ maps
function mapURL(mode, grid, what) {
  return `/api/${what}?mode=${encodeURIComponent(mode)}&grid=${encodeURIComponent(grid)}`;
}

function markMaps(note) { markPanel("maps-panel", "maps-stale", note); }

async function loadMap() {
  const { mode, grid } = app.state;
  const key = `${mode}|${grid}`;
  const seq = ++app.mapSeq;
  if (app.mapAbort) app.mapAbort.abort();  // the server drops a map no client waits for
  app.mapAbort = null;
  if (app.maps[key]) {
    hideMapStatus();
    await plotlyReady.catch(() => null);
    if (seq === app.mapSeq) { renderMaps(app.maps[key]); markMaps(null); }
    return;
  }
  const coarser = Object.values(app.maps).filter((m) => m.mode === mode)
    .sort((a, b) => b.grid - a.grid)[0];
  const label = `${mode.replace("_", " ")} ${grid} × ${grid}`;
  if (coarser) {
    renderMaps(coarser);  // the same mode: its cells are right, a click runs what it shows
    markMaps(null);
  } else if (app.mapShown) {
    markMaps(`Out of date: these are the ${app.mapShown.mode.replace("_", " ")} maps; `
      + `the ${label} map is computing (clicks wait for it).`);
  }
  showMapStatus(`computing the ${grid} × ${grid} map of ${mode.replace("_", " ")}…`, 0, 1);
  const abort = app.mapAbort = new AbortController();
  const poll = setInterval(async () => {
    try {
      const p = await getJSON(mapURL(mode, grid, "map/progress"));
      if (seq === app.mapSeq && p.state === "running") {
        showMapStatus(`computing the ${grid} × ${grid} map: ${p.done} / ${p.total} runs`,
                      p.done, p.total);
      }
    } catch (e) { /* the map request reports its own error */ }
  }, 300);
  try {
    const m = await getJSON(mapURL(mode, grid, "map"), abort.signal);
    app.maps[key] = m;
    await plotlyReady.catch(() => null);
    if (seq === app.mapSeq) { renderMaps(m); markMaps(null); clearErrorIfMap(); }
  } catch (e) {
    if (e instanceof Superseded) return;
    if (seq === app.mapSeq) {
      showError(`map: ${e.message}`);
      if (app.mapShown && app.mapShown.mode !== mode) {
        markMaps(`Out of date: the ${label} map failed (${e.message}); these are the `
          + `${app.mapShown.mode.replace("_", " ")} maps.`);
      }
    }
  } finally {
    clearInterval(poll);
    if (seq === app.mapSeq) hideMapStatus();
  }
}

function clearErrorIfMap() {
  if ($("error").textContent.startsWith("map:")) clearError();
}

function showMapStatus(text, done, total) {
  $("map-status").hidden = false;
  $("map-status-text").textContent = text;
  $("map-progress").max = Math.max(1, total);
  $("map-progress").value = done;
}

function hideMapStatus() { $("map-status").hidden = true; }

function transpose(rows) {  // rows[i][j] at (w_HR[i], w_AR[j]) -> z[j][i] (y = w_AR)
  if (!rows.length) return [];
  return rows[0].map((_, j) => rows.map((row) => row[j]));
}

const HCOLORBAR = { orientation: "h", thickness: 9, len: 0.9, x: 0.5, xanchor: "center",
  y: -0.2, yanchor: "top", outlinewidth: 0, tickfont: { size: 10 } };

function legendTraces(entries) {  // a discrete map's key: one legend entry per colour
  return entries.map(([name, color]) => ({ type: "scatter", mode: "markers", x: [null],
    y: [null], name, hoverinfo: "skip", showlegend: true,
    marker: { symbol: "square", size: 10, color } }));
}

function mapTraces(m, key) {
  const v = m.variables;
  const classes = m.class.map((row) => row.map((c) => m.classes[c]));
  const custom = transpose(m.variables.J_coop.map((row, i) => row.map((x, j) => [
    x, v.J_comp[i][j], v.collision[i][j] ? "collision" : "clear", classes[i][j],
    v.min_clearance[i][j]])));
  const base = {
    type: "heatmap", x: m.w_HR, y: m.w_AR, customdata: custom, xgap: 0.5, ygap: 0.5,
    hovertemplate: "w<sub>HR</sub> = %{x}<br>w<sub>AR</sub> = %{y}<br>"
      + "J<sub>coop</sub> = %{customdata[0]:.4g}<br>J<sub>comp</sub> = %{customdata[1]:.4g}<br>"
      + "%{customdata[2]} (clearance %{customdata[4]:.2f} m)<br>%{customdata[3]}<extra></extra>",
    colorbar: HCOLORBAR, showlegend: false,
  };
  if (key === "J_coop") {
    const z = transpose(v.J_coop.map((row) => row.map((x) => (x > 0 ? Math.log10(x) : null))));
    return [{ ...base, z, colorscale: "Viridis", colorbar: { ...HCOLORBAR,
      title: { text: "log<sub>10</sub> of (J<sub>H</sub> + J<sub>A</sub>) / 2", side: "top",
        font: { size: 10 } } } }];
  }
  if (key === "J_comp") {
    const z = transpose(v.J_comp);
    let lim = 0;
    for (const row of z) for (const x of row) if (x !== null) lim = Math.max(lim, Math.abs(x));
    return [{ ...base, z, colorscale: "RdBu", reversescale: true, zmid: 0,
      zmin: -lim || -1, zmax: lim || 1, colorbar: { ...HCOLORBAR,
        title: { text: "(J<sub>H</sub> − J<sub>A</sub>) / 2; &gt; 0: the human pays more",
          side: "top", font: { size: 10 } } } }];
  }
  if (key === "collision") {
    const z = transpose(v.collision.map((row) => row.map((c) => (c ? 1 : 0))));
    return [{ ...base, z, zmin: 0, zmax: 1, showscale: false,
      colorscale: [[0, "#cfe8d5"], [0.5, "#cfe8d5"], [0.5, "#d7301f"], [1, "#d7301f"]] },
    ...legendTraces([["clear", "#cfe8d5"], ["collision", "#d7301f"]])];
  }
  const n = m.classes.length;
  const scale = [];
  CLASS_COLORS.slice(0, n).forEach((c, i) => { scale.push([i / n, c], [(i + 1) / n, c]); });
  return [{ ...base, z: transpose(m.class), zmin: -0.5, zmax: n - 0.5, colorscale: scale,
    showscale: false },
  ...legendTraces(m.classes.map((c, i) => [c, CLASS_COLORS[i]]))];
}

function markerTraces(mode) {
  const out = [];
  const add = (run, symbol, color, name) => {
    if (!run || run.params.mode !== mode) return;
    out.push({ type: "scatter", mode: "markers", x: [run.data.w_hr], y: [run.data.w_ar],
      name, hoverinfo: "skip", showlegend: false,
      marker: { symbol, size: 14, color, line: { width: 2.5, color } } });
  };
  add(app.pinned, "diamond-open", COLORS.pin, "pinned");
  add(app.run, "circle-open", COLORS.run, "current");
  return out;
}

// The interaction classes as the maps decide them (maps.conventions, first match wins),
// with the configuration's thresholds.
function classRules(th) {
  return "Interaction class, the first that holds (w_HL = 1 − w_HR, w_AL = 1 − w_AR): "
    + `undecided human |w_HR − w_HL| ≤ ${fmt(th.eps_undecided)}; `
    + `uncooperative |w_HR − w_AL| or |w_HL − w_AR| ≤ ${fmt(th.eps_comp)}; `
    + `undecided |w_AR − w_AL| ≤ ${fmt(th.eps_undecided)}; `
    + `cooperative |w_HR − w_AR| or |w_HL − w_AL| ≤ ${fmt(th.eps_coop)}; else unclassified `
    + "(map.eps_undecided, map.eps_comp, map.eps_coop).";
}

function renderMaps(m) {
  app.mapShown = m;
  if (m.thresholds) $("class-rules").textContent = classRules(m.thresholds);
  $("export-map").hidden = false;
  $("export-map").href = mapURL(m.mode, m.grid, "map.nc");
  $("export-map").title = `the ${m.grid} × ${m.grid} map of ${m.mode.replace("_", " ")} as `
    + "NetCDF (as hsc-verify map writes it)";
  $("maps-empty").hidden = true;
  $("maps-title").textContent = `Convention maps — ${m.mode.replace("_", " ")}, `
    + `${m.grid} × ${m.grid} grid (${m.n_runs} runs, mirror symmetry)`;
  for (const { key, title } of MAP_VARS) {
    const div = $(`map-${key}`);
    const layout = {
      title: { text: title, font: { size: 13 }, x: 0.04, xanchor: "left", y: 0.98,
        yanchor: "top" },
      font: FONT, margin: { l: 40, r: 6, t: 28, b: 112 },
      xaxis: { title: { text: "w<sub>HR</sub>", standoff: 2 }, range: [-0.06, 1.06],
        constrain: "domain", zeroline: false, dtick: 0.25, tickfont: { size: 10 } },
      yaxis: { title: { text: "w<sub>AR</sub>", standoff: 2 }, range: [-0.06, 1.06],
        scaleanchor: "x", constrain: "domain", zeroline: false, dtick: 0.25,
        tickfont: { size: 10 } },
      legend: { orientation: "h", x: 0, xanchor: "left", y: -0.19, yanchor: "top",
        font: { size: 9.5 }, itemclick: false, itemdoubleclick: false, itemwidth: 20,
        entrywidth: 0.5, entrywidthmode: "fraction", tracegroupgap: 0 },
      paper_bgcolor: "#ffffff", plot_bgcolor: "#ffffff", showlegend: true,
    };
    Plotly.react(div, [...mapTraces(m, key), ...markerTraces(m.mode)], layout, PLOT_CONFIG);
    if (!app.bound.has(div.id)) {
      app.bound.add(div.id);
      div.on("plotly_click", (ev) => {
        if (!ev || !ev.points || !ev.points.length) return;
        const p = ev.points[0];
        if (p.x === null || p.y === null || p.x === undefined) return;
        // a map of another mode than the controls' (out of date) runs nothing
        if (!app.mapShown || app.mapShown.mode !== app.state.mode) return;
        app.state.w_hr = clean(p.x);
        app.state.w_ar = clean(p.y);
        app.dirty.delete("w_hr");
        app.dirty.delete("w_ar");
        syncControls();
        app.scrollToRun = true;  // once it is drawn (scrollToRun)
        scrollToRun();
        runCurrent();
      });
    }
  }
}

// One column (a phone): the run is below the controls and the maps, out of sight of the
// tap that asked for it; bring it into view (again once drawn: it grows).
function scrollToRun() {
  if (!window.matchMedia("(max-width: 900px)").matches) return;
  $("run-panel").scrollIntoView({ block: "start" });
}

function renderMapMarkers() { if (app.mapShown) renderMaps(app.mapShown); }

// ------------------------------------------------------------------ runs
function simulateURL(p) {
  const q = new URLSearchParams({ mode: p.mode, w_hr: p.w_hr, w_ar: p.w_ar, solver: p.solver,
    plant: p.plant, policy: p.policy });
  for (const k of DRIVER_PARAMS) if (p[k]) q.set(k, p[k]);
  return `/api/simulate?${q.toString()}`;
}

function rerun() { if (app.state.w_hr !== null && app.state.w_ar !== null && app.run) runCurrent(); }

// The run panel against the controls: out of date while they differ from the run it shows.
function markRunPanel(note) {
  if (note === undefined) {
    note = runMatchesControls() ? null
      : "Out of date: the controls differ from this run (press Run).";
  }
  markPanel("run-panel", "run-stale", app.run ? note : null);
}

async function runCurrent() {
  const s = app.state;
  const params = { mode: s.mode, w_hr: s.w_hr, w_ar: s.w_ar, solver: s.solver, plant: s.plant,
    policy: s.policy, ...driverParams(s) };
  const fields = Object.fromEntries(RUN_FIELDS.map((k) => [k, s[k]]));
  const seq = ++app.runSeq;
  if (app.runAbort) app.runAbort.abort();  // superseded: the server cancels it if queued
  const abort = app.runAbort = new AbortController();
  $("run-status").hidden = false;
  clearFieldErrors();
  if (app.run && runKey(params) !== runKey(app.run.params)) {
    markRunPanel("Out of date: the run of the controls is computing.");
  }
  try {
    const data = await getJSON(simulateURL(params), abort.signal);
    await plotlyReady.catch(() => null);
    if (seq !== app.runSeq) return;
    app.run = { params, data };
    Object.assign(app.committed, fields, { mode: s.mode });
    clearError();
    syncControls();
    renderRun();
    renderMapMarkers();
    markRunPanel(null);
    if (app.scrollToRun) { app.scrollToRun = false; scrollToRun(); }
  } catch (e) {
    if (e instanceof Superseded || seq !== app.runSeq) return;
    showError(e.message);
    showFieldError(e.message);
    if (app.run) markRunPanel(`Not updated: ${e.message}. The panel shows the previous run.`);
  } finally {
    if (seq === app.runSeq) $("run-status").hidden = true;
  }
}

async function loadPin(p) {
  const seq = ++app.pinSeq;
  try {
    const data = await getJSON(simulateURL(p));
    await plotlyReady.catch(() => null);
    if (seq !== app.pinSeq) return;
    app.pinned = { params: p, data };
    renderRun(); renderMapMarkers();
  } catch (e) {
    showError(`pinned run: ${e.message}`);
  }
}

function runLabel(run) {
  const p = run.params;
  return `${p.mode.replace("_", " ")}, w_HR ${p.w_hr}, w_AR ${p.w_ar}, `
    + run.data.scene.driver_label;
}

function lineLayout(title, xt, yt, extra) {
  return {
    title: { text: title, font: { size: 13 }, x: 0.01, xanchor: "left", y: 0.985,
      yanchor: "top", yref: "container" },
    font: FONT, margin: { l: 56, r: 12, t: 52, b: 40 }, hovermode: "x unified",
    xaxis: { title: { text: xt, standoff: 4 }, zeroline: false },
    yaxis: { title: { text: yt, standoff: 4 }, zeroline: false },
    legend: { orientation: "h", x: 0, xanchor: "left", y: 1.0, yanchor: "bottom",
      font: { size: 11 } },
    paper_bgcolor: "#ffffff", plot_bgcolor: "#ffffff", ...(extra || {}),
  };
}

function runTraces(run, key, x, y, name, style) {
  const s = run.data.series;
  return { type: "scatter", mode: "lines", x: s[x], y: s[y], name,
    line: { width: key === "pin" ? 1.6 : 2, color: key === "pin" ? COLORS.pin : COLORS.run,
      ...(style || {}) } };
}

// The command line that gives the run shown (its JSON, with every plant step).
function runCommand(p) {
  const parts = ["hsc-verify simulate", `--mode ${p.mode}`, `--w-hr ${p.w_hr}`,
    `--w-ar ${p.w_ar}`, `--solver ${p.solver}`, `--plant ${p.plant}`, `--policy ${p.policy}`];
  const sets = app.info.sets || [];
  for (const kv of sets) parts.push(`--set ${kv}`);
  if (app.info.config && app.info.config !== "default") parts.push(`--config ${app.info.config}`);
  const keys = { driver: "driver.model", delay: "perception.human.delay", driver_k: "driver.k",
    lag: "driver.lag" };
  for (const [k, key] of Object.entries(keys)) if (p[k]) parts.push(`--set ${key}=${p[k]}`);
  return [...parts, "--json --series"].join(" ");
}

function renderExport(run) {
  const url = simulateURL(run.params);
  $("run-export").hidden = false;
  $("export-csv").href = url.replace("/api/simulate?", "/api/simulate.csv?");
  $("export-json").href = url.replace("/api/simulate?", "/api/simulate.json?");
  $("run-command").textContent = runCommand(run.params);
  const s = run.data.series;
  $("decimated").textContent = s.samples < s.of
    ? `The plots draw ${s.samples} of the ${s.of} plant steps (min-max decimation: no peak `
      + "is lost); the files have all of them."
    : `The plots draw all ${s.of} plant steps.`;
}

// The intent filter's belief over w_HR after each decision (infer, robust, a ddpg that
// sees it) with the human's true w_HR, and robust's model confidence; hidden otherwise.
function renderBelief(d) {
  const b = d.series.belief;
  const div = $("plot-belief");
  div.hidden = !b;
  if (!b) { if (div.data) Plotly.purge(div); return; }
  const traces = [
    { type: "scatter", mode: "lines", x: b.t, y: b.hi, line: { width: 0 }, hoverinfo: "skip",
      showlegend: false },
    { type: "scatter", mode: "lines", x: b.t, y: b.lo, fill: "tonexty",
      fillcolor: "rgba(36, 88, 198, 0.18)", line: { width: 0 }, name: "95 % credible interval" },
    { type: "scatter", mode: "lines+markers", x: b.t, y: b.mean, name: "posterior mean",
      line: { width: 2, color: COLORS.left }, marker: { size: 5 } },
    { type: "scatter", mode: "lines", x: [0, b.t[b.t.length - 1]], y: [d.w_hr, d.w_hr],
      name: "true w<sub>HR</sub> (the simulation's; the policy does not read it)",
      line: { dash: "dash", width: 1.5, color: COLORS.run } },
  ];
  const extra = { yaxis: { title: { text: "w<sub>HR</sub>", standoff: 4 }, range: [-0.02, 1.02] } };
  if (b.confidence.some((c) => c !== null)) {
    traces.push({ type: "scatter", mode: "lines+markers", x: b.t, y: b.confidence, yaxis: "y2",
      name: "model confidence c = P(β = 1)", line: { width: 1.5, color: COLORS.pin },
      marker: { size: 5, symbol: "square" } });
    extra.yaxis2 = { title: { text: "c", standoff: 4 }, overlaying: "y", side: "right",
      range: [-0.02, 1.02], zeroline: false, showgrid: false };
    extra.margin = { l: 56, r: 40, t: 52, b: 40 };
  }
  Plotly.react(div, traces, lineLayout("intent filter: belief over w<sub>HR</sub> after each "
    + "decision", "t [s]", "", extra), PLOT_CONFIG);
}

function renderRun() {
  const run = app.run;
  if (!run) return;
  const d = run.data;
  const s = d.series;
  const pin = app.pinned;
  renderExport(run);
  $("run-empty").hidden = true;
  $("plots").hidden = false;
  $("tables").hidden = false;
  $("run-title").textContent = `Run — ${d.mode.replace("_", " ")}, w_HR = ${d.w_hr}, `
    + `w_AR = ${d.w_ar}, ${d.solver}, ${d.plant} plant, ${d.scene.policy_label} · `
    + d.scene.driver_label;
  const cls = $("class-badge");
  cls.hidden = false;
  cls.textContent = d.scene.interaction_class;
  const col = $("collision-badge");
  col.hidden = false;
  col.className = "badge " + (d.collision ? "bad" : "ok");
  col.textContent = d.collision ? "collision"
    : `clear by ${fmt(d.min_clearance)} m`;
  const cert = $("cert-badge");
  cert.hidden = false;
  cert.className = "badge " + (d.certified === true ? "ok" : d.certified === false ? "bad" : "warn");
  cert.textContent = d.certified === true ? "certified ✓"
    : d.certified === false ? "not certified" : "no certificate";

  // y(X): both paths, obstacle, collision zone, the run (and the pinned one)
  const sc = d.scene;
  const shapes = [
    { type: "rect", x0: sc.obstacle.x0, x1: sc.obstacle.x1, y0: sc.obstacle.y0, y1: sc.obstacle.y1,
      fillcolor: COLORS.obstacle, line: { width: 0 }, layer: "below" },
    { type: "rect", x0: sc.collision_zone.x0, x1: sc.collision_zone.x1,
      y0: sc.collision_zone.y0, y1: sc.collision_zone.y1,
      line: { width: 1, dash: "dot", color: COLORS.zone }, layer: "below" },
  ];
  const yTraces = [
    { type: "scatter", mode: "lines", x: s.X, y: s.r_R, name: "r<sub>R</sub> (right path)",
      line: { dash: "dash", width: 1.3, color: COLORS.right } },
    { type: "scatter", mode: "lines", x: s.X, y: s.r_L, name: "r<sub>L</sub> (left path)",
      line: { dash: "dash", width: 1.3, color: COLORS.left } },
  ];
  if (pin) yTraces.push(runTraces(pin, "pin", "X", "y", `pinned: ${runLabel(pin)}`,
                                  { dash: "dot" }));
  yTraces.push(runTraces(run, "run", "X", "y", "y (this run)"));
  Plotly.react($("plot-y"), yTraces, lineLayout("lateral position y(X) — grey: obstacle, "
    + "dotted: collision zone", "X [m]", "y [m]", { shapes, hovermode: "closest" }), PLOT_CONFIG);

  const tau = [];
  if (pin) tau.push(runTraces(pin, "pin", "t", "tau_T", "pinned", { dash: "dot" }));
  tau.push(runTraces(run, "run", "t", "tau_T", "τ<sub>T</sub>"));
  Plotly.react($("plot-tau"), tau, lineLayout("torque-sensor torque τ<sub>T</sub>(t)", "t [s]",
                                              "τ<sub>T</sub> [N·m]"), PLOT_CONFIG);

  const intents = [];
  if (pin) {
    intents.push(runTraces(pin, "pin", "t", "theta_H", "pinned θ<sub>H</sub>", { dash: "dot" }));
    intents.push(runTraces(pin, "pin", "t", "theta_A", "pinned θ<sub>A</sub>",
                           { dash: "dashdot", width: 1.2 }));
  }
  intents.push(runTraces(run, "run", "t", "theta_H",
                         `θ<sub>H</sub> (${d.driver.replace("_", "-")} driver)`,
                         { color: "#6a3d9a" }));
  intents.push(runTraces(run, "run", "t", "theta_A", "θ<sub>A</sub> (automation)",
                         { color: "#1b9e77", dash: "dash" }));
  Plotly.react($("plot-intent"), intents, lineLayout("intents held between updates", "t [s]",
                                                     "intent [rad]"), PLOT_CONFIG);

  const wt = [];
  if (pin) {
    wt.push({ ...runTraces(pin, "pin", "t_update", "w_AR", "pinned w<sub>AR</sub>",
                           { dash: "dot", shape: "hv" }) });
  }
  wt.push({ ...runTraces(run, "run", "t_update", "w_AR", "w<sub>AR</sub> (automation)",
                         { shape: "hv" }) });
  wt.push({ type: "scatter", mode: "lines", x: [s.t_update[0], s.t_update[s.t_update.length - 1]],
    y: [d.w_hr, d.w_hr], name: "w<sub>HR</sub> (human)",
    line: { dash: "dash", width: 1.2, color: "#6a3d9a" } });
  Plotly.react($("plot-w"), wt, lineLayout("automation weight w<sub>AR</sub>(t) (adaptation)",
    "t [s]", "weight on the right path", { yaxis: { range: [-0.05, 1.05],
      title: { text: "weight on right path" } } }), PLOT_CONFIG);

  const tol = d.certify_tolerance || {};
  const gapScale = s.J_H.map((jh, i) => Math.max(1, Math.abs(jh || 0), Math.abs(s.J_A[i] || 0)));
  const certTraces = [
    { type: "scatter", mode: "lines", x: s.t_update,
      y: s.nash_gap.map((g, i) => (g === null ? null : Math.max(g / gapScale[i], FLOOR))),
      name: "Nash gap / max(1, |J|)", line: { width: 1.4, color: "#2458c6" } },
    { type: "scatter", mode: "lines", x: s.t_update,
      y: s.kkt.map((k) => (k === null ? null : Math.max(k, FLOOR))), name: "KKT residual [rad]",
      line: { width: 1.4, color: "#b35c00" } },
  ];
  if (tol.nash_gap_rtol) {
    certTraces.push({ type: "scatter", mode: "lines",
      x: [s.t_update[0], s.t_update[s.t_update.length - 1]],
      y: [tol.nash_gap_rtol, tol.nash_gap_rtol], name: "tolerance",
      line: { dash: "dash", width: 1, color: "#b42318" } });
  }
  Plotly.react($("plot-cert"), certTraces, lineLayout("certificate at each update (zeros drawn "
    + "at 10<sup>-16</sup>)", "t [s]", "", { yaxis: { type: "log", exponentformat: "power" } }),
  PLOT_CONFIG);

  renderBelief(d);

  renderTables();
}

// What each key of simulate --json is, with its unit (the table keeps the key beside it).
const METRIC_LABELS = {
  mode: "interaction mode", w_hr: "human's w_HR (right path)",
  w_ar: "automation's initial w_AR", solver: "equilibrium solver", plant: "plant model",
  policy: "adaptation policy", driver: "simulated driver", estimation: "sensors and filters on",
  y_at_obstacle: "lateral position at the obstacle [m]",
  min_clearance: "least clearance to the obstacle [m] (< 0: overlap)", collision: "collision",
  passed_obstacle: "passed the whole obstacle", max_abs_tau_t: "max |τ_T| [N·m]",
  rms_tau_t: "RMS τ_T [N·m]", int_abs_tau_t: "∫|τ_T| dt [N·m·s]",
  mean_J_H: "mean J_H (human's cost)", mean_J_A: "mean J_A (automation's cost)",
  mean_J_coop: "mean J_coop = (J_H + J_A)/2", mean_J_comp: "mean J_comp = (J_H − J_A)/2",
  max_kkt_residual: "max KKT residual [rad]", max_nash_gap: "max Nash gap (cost units)",
  final_w_AR: "final w_AR", rms_lat_err_human: "RMS lateral error to the human's path [m]",
  detected_at_X_human: "human detects the obstacle at X [m]",
  detected_at_X_automation: "automation detects the obstacle at X [m]",
  certified: "certified (every update within tolerance)",
  certify_tolerance: "certificate tolerances", uncertified_updates: "updates over tolerance",
  worst_update: "worst update (nearest its tolerance)", worst_update_t: "its time [s]",
  worst_nash_gap: "its Nash gap (cost units)", worst_kkt_residual: "its KKT residual [rad]",
  model_confidence: "model confidence c at the end",
};

function certificateRows(d) {
  const tol = d.certify_tolerance || {};
  return [
    ["certified", d.certified],
    ["max Nash gap, over all updates (cost units)", d.max_nash_gap],
    ["max KKT residual, over all updates [rad]", d.max_kkt_residual],
    ["tolerance: Nash gap", tol.nash_gap_rtol !== undefined
      ? `≤ ${fmt(tol.nash_gap_rtol)} · max(1, |J|)` : "—"],
    ["tolerance: KKT [rad]", tol.kkt_atol !== undefined ? `≤ ${fmt(tol.kkt_atol)}` : "—"],
    ["uncertified updates", d.uncertified_updates],
    ["worst update: the nearest its tolerance", d.worst_update === undefined ? null
      : `${d.worst_update} (t = ${fmt(d.worst_update_t)} s)`],
    ["its Nash gap (cost units; at most the max above)", d.worst_nash_gap],
    ["its KKT residual [rad]", d.worst_kkt_residual],
  ];
}

function cell(value, key, pinned) {
  const td = el("td", { class: "value" + (pinned ? " pinned" : "") }, fmt(value));
  if (key && !pinned) {
    td.setAttribute("data-key", key);
    td.setAttribute("data-value", JSON.stringify(value === undefined ? null : value));
  }
  if (value === true && key === "certified") td.classList.add("yes");
  if (value === false && key === "certified") td.classList.add("no");
  return td;
}

function renderTables() {
  const d = app.run.data;
  const p = app.pinned ? app.pinned.data : null;
  const cert = $("certificate");
  cert.replaceChildren();
  const pc = p ? certificateRows(p) : null;
  if (p) {
    const head = el("thead");
    const tr = el("tr");
    tr.append(el("th", {}, ""), el("th", {}, "this run"), el("th", {}, "pinned"));
    head.appendChild(tr);
    cert.appendChild(head);
  }
  certificateRows(d).forEach(([label, v], i) => {
    const tr = el("tr");
    tr.appendChild(el("th", {}, label));
    tr.appendChild(cell(v, label === "certified" ? "certified" : null, false));
    if (p) tr.appendChild(cell(pc[i][1], null, true));
    cert.appendChild(tr);
  });

  const t = $("metrics");
  t.replaceChildren();
  const head = el("thead");
  const tr = el("tr");
  tr.append(el("th", {}, "metric (JSON key)"), el("th", {}, "this run"));
  if (p) tr.appendChild(el("th", {}, "pinned"));
  head.appendChild(tr);
  t.appendChild(head);
  const body = el("tbody");
  for (const [k, v] of Object.entries(d)) {
    if (k === "series" || k === "scene") continue;
    const row = el("tr");
    const th = el("th", {}, METRIC_LABELS[k] || k);
    if (METRIC_LABELS[k]) th.appendChild(el("code", { class: "key" }, k));
    row.appendChild(th);
    row.appendChild(cell(v, k, false));
    if (p) row.appendChild(cell(p[k], null, true));
    body.appendChild(row);
  }
  t.appendChild(body);
}

// ------------------------------------------------------------------ start
function applyState(s) {
  app.state = s;
  app.committed = { ...s };  // the address's own view
  app.dirty.clear();
  syncControls();
  loadMap();
  if (s.w_hr !== null && s.w_ar !== null) runCurrent();
  if (s.pin) loadPin(s.pin); else app.pinned = null;
}

async function start() {
  $("error").addEventListener("click", clearError);  // the banner is dismissed by a click
  plotlyReady.catch(() => showError("Plotly.js did not load (is the plotly package "
    + "installed?): the plots cannot draw"));
  try {
    app.info = await getJSON("/api/info");
  } catch (e) {
    showError(e.message);
    return;
  }
  buildControls();
  const s = readHash();
  if (s.w_hr === null) $("w_hr").value = clean(app.info.defaults.w_hr);
  if (s.w_ar === null) $("w_ar").value = clean(app.info.defaults.w_ar);
  applyState(s);
  window.addEventListener("hashchange", () => applyState(readHash()));
}

start();
