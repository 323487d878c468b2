// hsc_verify explorer: the page's logic (no framework; Plotly.js for the plots).
//
// State lives in the URL hash (mode, grid, the run's weights and names, the parameter
// panel's changed keys under their configuration names, the pinned runs), so a copied
// address reproduces the view. Every request goes to this page's own server: /api/info,
// /api/map (+ /api/map/progress while it computes) and /api/simulate. A refused or failed
// request shows the server's one-line reason beside the control it names and in the red box.
"use strict";

const COLORS = {
  run: "#1d2330", right: "#c0392b", left: "#2458c6",
  obstacle: "rgba(80, 86, 100, 0.75)", zone: "rgba(80, 86, 100, 0.9)",
};
// the pinned runs' colours and dashes (Okabe & Ito's set, then grey and wine), in pin order
const PIN_COLORS = ["#e69f00", "#009e73", "#cc79a7", "#56b4e9", "#d55e00", "#0072b2",
  "#7f7f7f", "#882255"];
const PIN_DASHES = ["dot", "dashdot", "longdash", "dash", "longdashdot", "dot", "dashdot",
  "longdash"];
const MAX_PINS = PIN_COLORS.length;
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
const NARROW = "(max-width: 900px)";  // one column: a phone

const $ = (id) => document.getElementById(id);
const app = {
  info: null, state: null, run: null, maps: {}, runSeq: 0, mapSeq: 0, mapShown: null,
  bound: new Set(),
  pins: [],  // the pinned runs: { params, data } (data null while it loads)
  diffRef: 0,  // the pin the difference column compares this run with
  // the view the address holds: what the maps and the last successful run show (a value the
  // server refused never gets there)
  committed: null, runAbort: null, mapAbort: null,
  dirty: new Set(),  // inputs typed into since they were last read: a finished run keeps them
  scrollToRun: false,  // a map tap on a phone: show the run once drawn
  cursor: null,  // the keyboard's map cell: { i, j } into the map's w_HR, w_AR
};
// the run's fields of the state (those a refused request must not commit)
const RUN_FIELDS = ["w_hr", "w_ar", "solver", "plant", "policy", "sets"];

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

// The element id of a panel key (plant.v_x -> p-plant-v_x): no dots, a plain CSS selector.
function panelId(key) { return `p-${key.replace(/\./g, "-")}`; }

function escapeRe(text) { return text.replace(/[.*+?^${}()|[\]\\]/g, "\\$&"); }

// the typed inputs of the run fieldset, and every control a refusal can name: its name as
// the server's line starts with it -> the element's id
const TYPED_IDS = ["w_hr", "w_ar"];
function controlIds() {
  const ids = { w_hr: "w_hr", w_ar: "w_ar", solver: "solver", plant: "plant", policy: "policy" };
  for (const f of app.info.panel) ids[f.key] = panelId(f.key);
  return ids;
}
function typedPanelKeys() { return app.info.panel.filter((f) => !f.options).map((f) => f.key); }

function clearFieldErrors() {
  for (const id of Object.values(controlIds())) {
    $(id).classList.remove("invalid");
    $(`${id}-error`).hidden = true;
    $(`${id}-error`).textContent = "";
  }
}

function showFieldError(message) {  // the server's line beside the control it names
  const ids = controlIds();
  const names = Object.keys(ids).sort((a, b) => b.length - a.length).map(escapeRe);
  const m = new RegExp(`^(${names.join("|")}) `).exec(message);
  if (!m) return;
  const id = ids[m[1]];
  $(id).classList.add("invalid");
  $(`${id}-error`).textContent = message;
  $(`${id}-error`).hidden = false;
  const group = $(id).closest("details");
  if (group) group.open = true;  // a refused parameter is never hidden in a closed group
}

function controlsParams() {  // the run the controls describe, typed inputs as typed
  const s = app.state;
  const sets = { ...s.sets };
  for (const key of typedPanelKeys()) {
    const v = $(panelId(key)).value.trim();
    if (v === "" || familyOff(key, s)) delete sets[key]; else sets[key] = v;
  }
  return { mode: s.mode, w_hr: $("w_hr").value.trim(), w_ar: $("w_ar").value.trim(),
    solver: s.solver, plant: s.plant, policy: s.policy, sets: cleanSets(sets) };
}

function runMatchesControls() {  // the run shown is that of the controls
  return !app.run || runKey(controlsParams()) === runKey(app.run.params);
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
// A run as the query string of /api/simulate: its names, then the changed panel keys in
// key order; the same run is always the same text (a pin's key, a link's part).
const RUN_NAMES = ["mode", "w_hr", "w_ar", "solver", "plant", "policy"];

function panelDefault(key) { return app.info.panel.find((f) => f.key === key).value; }

// the changed panel keys only: a key at the configuration's own value is not a change
function cleanSets(sets) {
  const out = {};
  for (const key of Object.keys(sets).sort()) {
    if (sets[key] !== "" && sets[key] !== panelDefault(key)) out[key] = sets[key];
  }
  return out;
}

function runQuery(p) {
  const q = new URLSearchParams();
  for (const k of RUN_NAMES) q.set(k, p[k]);
  for (const [k, v] of Object.entries(cleanSets(p.sets || {}))) q.set(k, v);
  return q.toString();
}

const runKey = runQuery;

function isPanelKey(k) { return app.info.panel.some((f) => f.key === k); }

function parseRunQuery(text) {  // a pin of the address; null if it is no run
  const q = new URLSearchParams(text);
  if (!RUN_NAMES.every((k) => q.has(k))) return null;
  const p = Object.fromEntries(RUN_NAMES.map((k) => [k, q.get(k)]));
  p.sets = {};
  for (const [k, v] of q) if (isPanelKey(k)) p.sets[k] = v;
  p.sets = cleanSets(p.sets);
  return p;
}

function setOf(s, key) { return key in s.sets ? s.sets[key] : panelDefault(key); }

function readHash() {
  const d = app.info.defaults;
  const h = new URLSearchParams(location.hash.replace(/^#/, ""));
  const get = (k, dflt) => (h.has(k) ? h.get(k) : dflt);
  const sets = {};
  for (const f of app.info.panel) if (h.has(f.key)) sets[f.key] = h.get(f.key);
  return {
    mode: get("mode", d.mode), grid: get("grid", String(d.grid)),
    w_hr: get("w_hr", null), w_ar: get("w_ar", null),
    solver: get("solver", d.solver), plant: get("plant", d.plant),
    policy: get("policy", d.policy), sets: cleanSets(sets),
    pins: h.getAll("pin").map(parseRunQuery).filter((p) => p !== null).slice(0, MAX_PINS),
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
  for (const [k, v] of Object.entries(cleanSets(s.sets))) h.set(k, v);
  for (const p of app.pins) h.append("pin", runQuery(p.params));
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
  fillSelect($("solver"), info.solvers.map((s) => ({ value: s.name, label: s.name })));
  fillSelect($("plant"), info.plants.map((p) => ({ value: p, label: p })));
  fillSelect($("policy"), info.policies.map((p) => ({ value: p.name, label: p.label })));
  segmented($("grid-buttons"), info.grids, info.grids.map((g) => `${g} × ${g}`),
            (g) => { app.state.grid = g; app.committed.grid = g; syncControls(); loadMap(); });
  for (const id of ["solver", "plant", "policy"]) {
    $(id).addEventListener("change", () => { app.state[id] = $(id).value; syncControls(); rerun(); });
  }
  buildPanel();
  for (const id of TYPED_IDS) {
    $(id).addEventListener("input", () => { app.dirty.add(id); markRunPanel(); });
  }
  $("controls").addEventListener("submit", (ev) => {
    ev.preventDefault();
    app.state.w_hr = $("w_hr").value.trim();
    app.state.w_ar = $("w_ar").value.trim();
    const before = runKey({ ...app.state, w_hr: "", w_ar: "" });
    readPanelInputs();
    app.dirty.clear();
    if (runKey({ ...app.state, w_hr: "", w_ar: "" }) !== before) loadMap();
    runCurrent();
  });
  buildPins();
  copyButton("copy-command", "run-command");
  copyButton("copy-map-command", "map-command");
  const s = info.sets && info.sets.length ? ` · ${info.sets.join(" ")}` : "";
  $("server-info").textContent = `hsc_verify ${info.version} · config ${info.config}${s} · `
    + `${info.workers ? info.workers + " worker" + (info.workers > 1 ? "s" : "") : "in-process"}`
    + (info.estimation ? " · estimation on" : "");
}

// A button that copies the text of element ``source`` (or selects it where no clipboard).
function copyButton(id, source) {
  const label = $(id).textContent;
  $(id).addEventListener("click", async () => {
    const text = $(source).textContent;
    try {
      await navigator.clipboard.writeText(text);
      $(id).textContent = "Copied ✓";
    } catch (e) {  // no clipboard here: select the text for a manual copy
      const range = document.createRange();
      range.selectNodeContents($(source));
      window.getSelection().removeAllRanges();
      window.getSelection().addRange(range);
      $(id).textContent = "Selected: press Ctrl+C";
    }
    setTimeout(() => { $(id).textContent = label; }, 2500);
  });
}

// The parameter panel: one control per key of /api/info's panel, grouped; a select for a
// choice (its configuration's value first), a typed input otherwise (empty: the
// configuration's value, shown as the placeholder). A select reruns at once; a typed value
// is read by Run. The server checks every value with the rules of --set.
function buildPanel() {
  const host = $("panel-groups");
  host.replaceChildren();
  const groups = new Map();
  for (const f of app.info.panel) {
    if (!groups.has(f.group)) groups.set(f.group, []);
    groups.get(f.group).push(f);
  }
  for (const [group, fields] of groups) {
    const det = el("details", { class: "group" });
    det.appendChild(el("summary", {}, group));
    for (const f of fields) {
      const id = panelId(f.key);
      const label = el("label", { title: f.help });
      label.append(f.label);
      label.appendChild(el("small", {}, [f.unit, f.key].filter(Boolean).join(" · ")));
      let input;
      if (f.options) {
        input = el("select", { id, name: f.key });
        const opts = f.options.map((o, i) => ({ value: o,
          label: (f.labels ? f.labels[i] : o) + (o === f.value ? " (configuration)" : "") }));
        if (!f.options.includes(f.value)) {
          opts.unshift({ value: f.value, label: `${f.value} (configuration)` });
        }
        fillSelect(input, opts);
        input.addEventListener("change", () => {
          app.state.sets = cleanSets({ ...app.state.sets, [f.key]: input.value });
          readPanelInputs();
          syncControls();
          loadMap();
          rerun();
        });
      } else {
        input = el("input", { id, name: f.key, type: "text", inputmode: "decimal",
          spellcheck: "false", placeholder: f.value });
        input.addEventListener("input", () => { app.dirty.add(id); markRunPanel(); });
      }
      label.appendChild(input);
      label.appendChild(el("small", { id: `${id}-error`, class: "field-error", role: "alert",
        hidden: "" }));
      det.appendChild(label);
    }
    host.appendChild(det);
  }
  $("reset-panel").addEventListener("click", () => {
    app.state.sets = {};
    for (const key of typedPanelKeys()) { $(panelId(key)).value = ""; app.dirty.delete(panelId(key)); }
    syncControls();
    loadMap();
    rerun();
  });
}

function readPanelInputs() {  // the typed panel values into the state (a disabled one: none)
  const sets = { ...app.state.sets };
  for (const key of typedPanelKeys()) {
    const v = $(panelId(key)).value.trim();
    if (v === "" || familyOff(key, app.state)) delete sets[key]; else sets[key] = v;
    app.dirty.delete(panelId(key));
  }
  app.state.sets = cleanSets(sets);
}

// the keys a driver family does not read: their inputs are disabled (and not sent)
const FAMILY_ONLY = { "driver.lag": "two_point", "driver.intent_noise": "game" };

function driverOf(s) { return setOf(s, "driver.model"); }

function familyOff(key, s) {  // a key the driver family of ``s`` does not read
  return FAMILY_ONLY[key] !== undefined && driverOf(s) !== FAMILY_ONLY[key];
}

// the solvers of the current prediction; the others disabled, their reason in the label
function syncSolvers(s) {
  const prediction = setOf(s, "mpc.prediction");
  for (const o of $("solver").options) {
    const entry = app.info.solvers.find((x) => x.name === o.value);
    const ok = entry.predictions.includes(prediction);
    o.disabled = !ok;
    o.textContent = ok ? entry.name
      : `${entry.name} (needs mpc.prediction = ${entry.predictions.join(" or ")})`;
  }
  const entry = app.info.solvers.find((x) => x.name === s.solver);
  const note = $("solver-note");
  note.hidden = !entry || entry.predictions.includes(prediction);
  note.textContent = note.hidden ? "" : `${s.solver} cannot run with mpc.prediction = `
    + `${prediction}: pick one of ${app.info.solvers.filter((x) => x.predictions
      .includes(prediction)).map((x) => x.name).join(", ")}.`;
}

function solverRuns(s) {
  const entry = app.info.solvers.find((x) => x.name === s.solver);
  return !entry || entry.predictions.includes(setOf(s, "mpc.prediction"));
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
  let changed = 0;
  for (const f of app.info.panel) {
    const input = $(panelId(f.key));
    if (f.options) input.value = setOf(s, f.key);
    else if (!app.dirty.has(panelId(f.key))) input.value = s.sets[f.key] || "";
    input.disabled = familyOff(f.key, s);
    const set = f.key in s.sets;
    input.closest("label").classList.toggle("changed", set);
    if (set) input.closest("details").open = true;  // a changed key is never out of sight
    changed += set;
  }
  $("panel-count").textContent = changed ? `${changed} changed` : "the configuration's";
  $("reset-panel").disabled = !changed;
  syncSolvers(s);
  const ref = app.info.policies.find((p) => p.name === s.policy);
  const note = $("policy-note");
  note.hidden = !(ref && ref.reference);
  note.className = "note reference";
  note.textContent = "Reference, not deployable: it reads the human's true w_HR.";
  syncPins();
  writeHash();
}

// ------------------------------------------------------------------ pins
// A pinned run is drawn over the current one in its colour and tabled beside it; at most
// MAX_PINS. "All policies at this cell" pins the current cell with every other policy.
function pinLabel(p, data) {
  const parts = [p.mode.replace("_", " "), `w_HR ${p.w_hr}`, `w_AR ${p.w_ar}`,
    data ? data.scene.policy_label : p.policy, p.solver, `${p.plant} plant`];
  parts.push(data ? data.scene.driver_label : `${driverOf(p).replace("_", "-")} driver`);
  const others = Object.entries(p.sets || {}).filter(([k]) => !k.startsWith("driver.")
    && k !== "perception.human.delay");
  for (const [k, v] of others) parts.push(`${k} = ${v}`);
  return parts.join(", ");
}

function buildPins() {
  $("pin").addEventListener("click", () => {
    if (!app.run || app.pins.some((p) => runKey(p.params) === runKey(app.run.params))) return;
    if (app.pins.length >= MAX_PINS) app.pins.shift();  // the oldest goes
    app.pins.push({ ...app.run });
    afterPins();
  });
  $("pin-policies").addEventListener("click", () => {
    if (!app.run) return;
    const base = app.run.params;
    app.pins = app.info.policies.filter((p) => p.name !== base.policy).slice(0, MAX_PINS)
      .map((p) => ({ params: { ...base, policy: p.name }, data: null }));
    app.diffRef = 0;
    afterPins();
    loadPins();
  });
  $("unpin").addEventListener("click", () => { app.pins = []; app.diffRef = 0; afterPins(); });
}

function afterPins() {
  app.diffRef = Math.min(app.diffRef, Math.max(0, app.pins.length - 1));
  syncControls();
  if (app.run) renderRun();
  renderMapMarkers();
}

function syncPins() {
  $("pin").disabled = !app.run;
  $("pin-policies").disabled = !app.run;
  $("unpin").disabled = !app.pins.length;
  const list = $("pin-list");
  list.replaceChildren();
  app.pins.forEach((pin, k) => {
    const li = el("li", { class: "pin-item" });
    const sw = el("span", { class: "swatch", "aria-hidden": "true" });
    sw.style.background = PIN_COLORS[k];
    li.appendChild(sw);
    li.appendChild(el("span", { class: "pin-text" },
      `pin ${k + 1}: ${pinLabel(pin.params, pin.data)}${pin.data ? "" : " (loading…)"}`));
    const rm = el("button", { type: "button", class: "pin-remove",
      "aria-label": `remove pin ${k + 1}`, title: "remove this pin" }, "×");
    rm.addEventListener("click", () => { app.pins.splice(k, 1); afterPins(); });
    li.appendChild(rm);
    list.appendChild(li);
  });
  $("pin-label").textContent = app.pins.length
    ? `${app.pins.length} pinned (at most ${MAX_PINS}); the table's Δ column compares this `
      + `run with pin ${app.diffRef + 1} (click a pin's column head to change).`
    : "Pin runs to overlay the next ones on them.";
}

async function loadPins() {  // the pins without data (a link, "all policies"), side by side
  await Promise.all(app.pins.map(async (pin) => {
    if (pin.data) return;
    try {
      const data = await getJSON(simulateURL(pin.params));
      pin.data = data;
    } catch (e) {
      showError(`pinned run (${pinLabel(pin.params, null)}): ${e.message}`);
      app.pins = app.pins.filter((x) => x !== pin);
    }
    await plotlyReady.catch(() => null);
    syncControls();
    if (app.run) renderRun();
    renderMapMarkers();
  }));
}

function loadedPins() { return app.pins.map((p, k) => ({ ...p, k })).filter((p) => p.data); }

// ------------------------------------------------------------------ maps
function mapURL(mode, grid, what, sets) {
  const q = new URLSearchParams({ mode, grid });
  for (const [k, v] of Object.entries(cleanSets(sets || {}))) q.set(k, v);
  return `/api/${what}?${q.toString()}`;
}

// The command line that writes the map shown (its NetCDF, as the NetCDF link gives it).
function mapCommand(m) {
  const parts = ["hsc-verify map", `--mode ${m.mode}`, `--grid ${m.grid}`];
  for (const kv of app.info.sets || []) parts.push(`--set ${kv}`);
  if (app.info.config && app.info.config !== "default") parts.push(`--config ${app.info.config}`);
  for (const [k, v] of Object.entries(m.sets)) parts.push(`--set ${k}=${v}`);
  return [...parts, `--out map_${m.mode}_${m.grid}.nc`].join(" ");
}

function setsText(sets) {  // "plant.v_x = 15, driver.model = two_point"
  return Object.entries(sets).map(([k, v]) => `${k} = ${v}`).join(", ");
}

function markMaps(note) { markPanel("maps-panel", "maps-stale", note); }

async function loadMap() {
  const { mode, grid } = app.state;
  const sets = cleanSets(app.state.sets);
  const setKey = JSON.stringify(sets);
  const key = `${mode}|${grid}|${setKey}`;
  const seq = ++app.mapSeq;
  if (app.mapAbort) app.mapAbort.abort();  // the server drops a map no client waits for
  app.mapAbort = null;
  if (setOf(app.state, "mpc.prediction") !== "linear") {  // maps solve with exact
    hideMapStatus();
    if (app.mapShown) {
      markMaps("Out of date: maps use the exact solver, which needs mpc.prediction = linear; "
        + "these maps are of another configuration (clicks run nothing).");
    }
    return;
  }
  if (app.maps[key]) {
    hideMapStatus();
    await plotlyReady.catch(() => null);
    if (seq === app.mapSeq) { renderMaps(app.maps[key]); markMaps(null); }
    return;
  }
  const coarser = Object.values(app.maps)
    .filter((m) => m.mode === mode && JSON.stringify(m.sets) === setKey)
    .sort((a, b) => b.grid - a.grid)[0];
  const label = `${mode.replace("_", " ")} ${grid} × ${grid}`;
  if (coarser) {
    renderMaps(coarser);  // the same mode: its cells are right, a click runs what it shows
    markMaps(null);
  } else if (app.mapShown) {
    const other = app.mapShown.mode !== mode ? `the ${app.mapShown.mode.replace("_", " ")} maps`
      : `maps ${Object.keys(app.mapShown.sets).length ? "with " + setsText(app.mapShown.sets)
        : "of the configuration"}`;
    markMaps(`Out of date: these are ${other}; the ${label} map `
      + `${Object.keys(sets).length ? "with " + setsText(sets) + " " : ""}is computing `
      + "(clicks wait for it).");
  }
  showMapStatus(`computing the ${grid} × ${grid} map of ${mode.replace("_", " ")}…`, 0, 1);
  const abort = app.mapAbort = new AbortController();
  const poll = setInterval(async () => {
    try {
      const p = await getJSON(mapURL(mode, grid, "map/progress", sets));
      if (seq === app.mapSeq && p.state === "running") {
        showMapStatus(`computing the ${grid} × ${grid} map: ${p.done} / ${p.total} runs`,
                      p.done, p.total);
      }
    } catch (e) { /* the map request reports its own error */ }
  }, 300);
  try {
    const m = await getJSON(mapURL(mode, grid, "map", sets), abort.signal);
    app.maps[key] = m;
    await plotlyReady.catch(() => null);
    if (seq === app.mapSeq) { renderMaps(m); markMaps(null); clearErrorIfMap(); }
  } catch (e) {
    if (e instanceof Superseded) return;
    if (seq === app.mapSeq) {
      showError(`map: ${e.message}`);
      showFieldError(e.message);
      if (app.mapShown) {
        markMaps(`Out of date: the ${label} map failed (${e.message}); these are the `
          + `${app.mapShown.mode.replace("_", " ")} maps`
          + `${Object.keys(app.mapShown.sets).length ? " with " + setsText(app.mapShown.sets)
            : ""}.`);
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

function markerTraces(m) {
  const out = [];
  const here = (p) => p.mode === m.mode && JSON.stringify(cleanSets(p.sets)) === JSON.stringify(m.sets);
  const add = (run, symbol, color, name) => {
    if (!run || !here(run.params)) return;
    out.push({ type: "scatter", mode: "markers", x: [run.data.w_hr], y: [run.data.w_ar],
      name, hoverinfo: "skip", showlegend: false,
      marker: { symbol, size: 14, color, line: { width: 2.5, color } } });
  };
  for (const pin of loadedPins()) add(pin, "diamond-open", PIN_COLORS[pin.k], `pin ${pin.k + 1}`);
  add(app.run, "circle-open", COLORS.run, "current");
  if (app.cursor) {  // the keyboard's cell
    out.push({ type: "scatter", mode: "markers", x: [m.w_HR[app.cursor.i]],
      y: [m.w_AR[app.cursor.j]], name: "keyboard cell", hoverinfo: "skip", showlegend: false,
      marker: { symbol: "square-open", size: 17, color: "#000000",
        line: { width: 2, color: "#000000" } } });
  }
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
  $("export-map").href = mapURL(m.mode, m.grid, "map.nc", m.sets);
  $("map-export").hidden = false;
  $("map-command").textContent = mapCommand(m);
  $("export-map").title = `the ${m.grid} × ${m.grid} map of ${m.mode.replace("_", " ")} as `
    + "NetCDF (as hsc-verify map writes it)";
  $("maps-empty").hidden = true;
  $("maps-title").textContent = `Convention maps — ${m.mode.replace("_", " ")}, `
    + `${m.grid} × ${m.grid} grid (${m.n_runs} runs, `
    + `${m.mirror_symmetry_used ? "mirror symmetry" : "every point: " + m.no_mirror})`
    + (Object.keys(m.sets).length ? ` · ${setsText(m.sets)}` : "");
  for (const { key, title } of MAP_VARS) {
    const div = $(`map-${key}`);
    const layout = {
      title: { text: title, font: { size: 13 }, x: 0.04, xanchor: "left", y: 0.98,
        pad: { t: titlePad() },
        yanchor: "top" },
      font: FONT, margin: { l: 40, r: 6, t: 28 + titlePad(), b: 112 },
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
    Plotly.react(div, [...mapTraces(m, key), ...markerTraces(m)], layout, PLOT_CONFIG);
    if (!app.bound.has(div.id)) {
      app.bound.add(div.id);
      div.on("plotly_click", (ev) => {
        if (!ev || !ev.points || !ev.points.length) return;
        const p = ev.points[0];
        if (p.x === null || p.y === null || p.x === undefined) return;
        runCell(p.x, p.y);
      });
      div.setAttribute("tabindex", "0");
      div.setAttribute("role", "application");
      div.setAttribute("aria-label", `${key} map: arrow keys move the cell, Enter runs it`);
      div.addEventListener("keydown", mapKey);
      div.addEventListener("focus", () => { if (!app.cursor) placeCursor(); showCursor(); });
    }
  }
}

function mapMatchesControls() {  // the maps shown are those of the controls' mode and panel
  const m = app.mapShown;
  return !!m && m.mode === app.state.mode
    && JSON.stringify(m.sets) === JSON.stringify(cleanSets(app.state.sets))
    && setOf(app.state, "mpc.prediction") === "linear";
}

function runCell(x, y) {
  // a map of another mode or panel than the controls' (out of date) runs nothing
  if (!mapMatchesControls()) return;
  app.state.w_hr = clean(x);
  app.state.w_ar = clean(y);
  app.dirty.delete("w_hr");
  app.dirty.delete("w_ar");
  readPanelInputs();
  syncControls();
  app.scrollToRun = true;  // once it is drawn (scrollToRun)
  scrollToRun();
  runCurrent();
}

// The keyboard's cell: the current run's (or the middle) when a map takes the focus; the
// arrows move it (x: w_HR, y: w_AR), Enter or Space runs it, Escape hides it.
function placeCursor() {
  const m = app.mapShown;
  if (!m) return;
  const near = (axis, v) => axis.reduce((best, w, i) => (Math.abs(w - v)
    < Math.abs(axis[best] - v) ? i : best), 0);
  const h = app.run ? app.run.data.w_hr : 0.5, a = app.run ? app.run.data.w_ar : 0.5;
  app.cursor = { i: near(m.w_HR, h), j: near(m.w_AR, a) };
}

function showCursor() {
  const m = app.mapShown;
  if (!m || !app.cursor) { $("map-cursor").textContent = ""; return; }
  const { i, j } = app.cursor;
  const v = m.variables;
  $("map-cursor").textContent = `cell w_HR = ${clean(m.w_HR[i])}, w_AR = ${clean(m.w_AR[j])}: `
    + `J_coop ${fmt(v.J_coop[i][j])}, J_comp ${fmt(v.J_comp[i][j])}, `
    + `${v.collision[i][j] ? "collision" : "clear"}, ${m.classes[m.class[i][j]]} `
    + "(Enter runs it)";
  renderMapMarkers();
}

function mapKey(ev) {
  const m = app.mapShown;
  if (!m) return;
  if (!app.cursor) placeCursor();
  const c = app.cursor;
  const n = m.w_HR.length, k = m.w_AR.length;
  const moves = { ArrowLeft: [-1, 0], ArrowRight: [1, 0], ArrowDown: [0, -1], ArrowUp: [0, 1] };
  if (moves[ev.key]) {
    c.i = Math.min(n - 1, Math.max(0, c.i + moves[ev.key][0]));
    c.j = Math.min(k - 1, Math.max(0, c.j + moves[ev.key][1]));
    showCursor();
  } else if (ev.key === "Enter" || ev.key === " ") {
    runCell(m.w_HR[c.i], m.w_AR[c.j]);
  } else if (ev.key === "Escape") {
    app.cursor = null;
    showCursor();
  } else {
    return;
  }
  ev.preventDefault();
}

// One column (a phone): the run is below the controls and the maps, out of sight of the
// tap that asked for it; bring it into view (again once drawn: it grows).
function scrollToRun() {
  if (!window.matchMedia("(max-width: 900px)").matches) return;
  $("run-panel").scrollIntoView({ block: "start" });
}

function renderMapMarkers() { if (app.mapShown) renderMaps(app.mapShown); }

// ------------------------------------------------------------------ runs
function simulateURL(p) { return `/api/simulate?${runQuery(p)}`; }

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
    policy: s.policy, sets: cleanSets(s.sets) };
  const fields = Object.fromEntries(RUN_FIELDS.map((k) => [k, s[k]]));
  const seq = ++app.runSeq;
  if (app.runAbort) app.runAbort.abort();  // superseded: the server cancels it, also running
  clearFieldErrors();
  if (!solverRuns(s)) {  // a solver of the other prediction: nothing to ask the server
    app.runAbort = null;
    $("run-status").hidden = true;
    if (app.run) markRunPanel(`Not run: ${$("solver-note").textContent} The panel shows the `
      + "previous run.");
    return;
  }
  const abort = app.runAbort = new AbortController();
  $("run-status").hidden = false;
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

// On a phone a plot's title goes below its mode bar (which covered it) and breaks at " — "
// (the whole title is wider than the screen).
function titlePad() { return window.matchMedia(NARROW).matches ? 36 : 0; }

function plotTitle(text) {
  return window.matchMedia(NARROW).matches ? text.replace(" — ", "<br>") : text;
}

function lineLayout(title, xt, yt, extra) {
  const pad = titlePad();
  return {
    title: { text: plotTitle(title), font: { size: 13 }, x: 0.01, xanchor: "left", y: 0.985,
      yanchor: "top", yref: "container", pad: { t: pad } },
    font: FONT, margin: { l: 56, r: 12, t: 52 + pad, b: 40 }, hovermode: "x unified",
    xaxis: { title: { text: xt, standoff: 4 }, zeroline: false },
    yaxis: { title: { text: yt, standoff: 4 }, zeroline: false },
    legend: { orientation: "h", x: 0, xanchor: "left", y: 1.0, yanchor: "bottom",
      font: { size: 11 } },
    paper_bgcolor: "#ffffff", plot_bgcolor: "#ffffff", ...(extra || {}),
  };
}

function runTraces(run, x, y, name, style) {  // a pin (run.k set) in its colour and dash
  const s = run.data.series;
  const pin = run.k !== undefined;
  return { type: "scatter", mode: "lines", x: s[x], y: s[y], name,
    line: { width: pin ? 1.6 : 2, color: pin ? PIN_COLORS[run.k] : COLORS.run,
      ...(pin ? { dash: PIN_DASHES[run.k] } : {}), ...(style || {}) } };
}

// The command line that gives the run shown (its JSON, with every plant step).
function runCommand(p) {
  const parts = ["hsc-verify simulate", `--mode ${p.mode}`, `--w-hr ${p.w_hr}`,
    `--w-ar ${p.w_ar}`, `--solver ${p.solver}`, `--plant ${p.plant}`, `--policy ${p.policy}`];
  const sets = app.info.sets || [];
  for (const kv of sets) parts.push(`--set ${kv}`);
  if (app.info.config && app.info.config !== "default") parts.push(`--config ${app.info.config}`);
  for (const [k, v] of Object.entries(cleanSets(p.sets))) parts.push(`--set ${k}=${v}`);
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
      name: "model confidence c = P(β = 1)", line: { width: 1.5, color: PIN_COLORS[0] },
      marker: { size: 5, symbol: "square" } });
    extra.yaxis2 = { title: { text: "c", standoff: 4 }, overlaying: "y", side: "right",
      range: [-0.02, 1.02], zeroline: false, showgrid: false };
    extra.margin = { l: 56, r: 40, t: 52 + titlePad(), b: 40 };
  }
  Plotly.react(div, traces, lineLayout("intent filter: belief over w<sub>HR</sub> after each "
    + "decision", "t [s]", "", extra), PLOT_CONFIG);
}

function renderRun() {
  const run = app.run;
  if (!run) return;
  const d = run.data;
  const s = d.series;
  const pins = loadedPins();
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
  // each run named in full (mode, weights, policy, solver, plant, driver, keys); on a phone
  // by its policy (the list under Compare names it in full)
  const named = (r) => (window.matchMedia(NARROW).matches ? r.data.scene.policy_label
    : pinLabel(r.params, r.data));
  for (const pin of pins) yTraces.push(runTraces(pin, "X", "y", `pin ${pin.k + 1}: ${named(pin)}`));
  yTraces.push(runTraces(run, "X", "y", pins.length ? `this run: ${named(run)}` : "y (this run)"));
  // the legend below the plot, one line per run: the plot grows with the pins
  $("plot-y").style.height = `${330 + 21 * (pins.length + 1)}px`;
  Plotly.react($("plot-y"), yTraces, lineLayout("lateral position y(X) — grey: obstacle, "
    + "dotted: collision zone", "X [m]", "y [m]", { shapes, hovermode: "closest",
    legend: { orientation: "h", x: 0, xanchor: "left", y: -0.14, yanchor: "top",
      font: { size: 11 }, traceorder: "normal" },
    margin: { l: 56, r: 12, t: 52 + titlePad(), b: 40 } }), PLOT_CONFIG);

  const tau = [];
  for (const pin of pins) tau.push(runTraces(pin, "t", "tau_T", `pin ${pin.k + 1}`));
  tau.push(runTraces(run, "t", "tau_T", "τ<sub>T</sub>"));
  Plotly.react($("plot-tau"), tau, lineLayout("torque-sensor torque τ<sub>T</sub>(t)", "t [s]",
                                              "τ<sub>T</sub> [N·m]"), PLOT_CONFIG);

  const intents = [];
  for (const pin of pins) {
    intents.push(runTraces(pin, "t", "theta_H", `pin ${pin.k + 1} θ<sub>H</sub>`));
    intents.push(runTraces(pin, "t", "theta_A", `pin ${pin.k + 1} θ<sub>A</sub>`,
                           { width: 1.1 }));
  }
  intents.push(runTraces(run, "t", "theta_H",
                         `θ<sub>H</sub> (${d.driver.replace("_", "-")} driver)`,
                         { color: "#6a3d9a" }));
  intents.push(runTraces(run, "t", "theta_A", "θ<sub>A</sub> (automation)",
                         { color: "#1b9e77", dash: "dash" }));
  Plotly.react($("plot-intent"), intents, lineLayout("intents held between updates", "t [s]",
                                                     "intent [rad]"), PLOT_CONFIG);

  const wt = [];
  for (const pin of pins) {
    wt.push(runTraces(pin, "t_update", "w_AR", `pin ${pin.k + 1} w<sub>AR</sub>`,
                      { shape: "hv" }));
  }
  wt.push(runTraces(run, "t_update", "w_AR", "w<sub>AR</sub> (automation)", { shape: "hv" }));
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

// this run minus the reference pin: a number's difference, else same / differs
function diffCell(a, b) {
  let text = "—";
  if (typeof a === "number" && typeof b === "number") {
    const d = a - b;
    text = d === 0 ? "0" : (d > 0 ? "+" : "−") + fmt(Math.abs(d));
  } else if (a !== undefined && b !== undefined) {
    text = JSON.stringify(a) === JSON.stringify(b) ? "same" : "differs";
  }
  return el("td", { class: "value diff" }, text);
}

// The head of a table with pins: this run, each pin (its head picks the Δ column's pin),
// and the difference column.
function pinHead(table, first, pins) {
  const head = el("thead");
  const tr = el("tr");
  tr.append(el("th", {}, first), el("th", {}, "this run"));
  for (const pin of pins) {
    const th = el("th", { class: "pin-head" });
    const b = el("button", { type: "button", title: `${pinLabel(pin.params, pin.data)} `
      + "(click: the Δ column compares with this pin)" }, `pin ${pin.k + 1}`);
    b.style.borderColor = PIN_COLORS[pin.k];
    if (pin.k === app.diffRef) b.classList.add("ref");
    b.addEventListener("click", () => { app.diffRef = pin.k; syncPins(); renderTables(); });
    th.appendChild(b);
    tr.appendChild(th);
  }
  if (pins.length) {
    tr.appendChild(el("th", { class: "diff" }, pins.some((p) => p.k === app.diffRef)
      ? `Δ this − pin ${app.diffRef + 1}` : `Δ: pin ${app.diffRef + 1} loading…`));
  }
  head.appendChild(tr);
  table.appendChild(head);
}

function renderTables() {
  const d = app.run.data;
  const pins = loadedPins();
  // the chosen pin; while it loads, none (a pin loaded first must not take its place)
  const ref = pins.find((p) => p.k === app.diffRef);
  $("tables").classList.toggle("stacked", pins.length >= 2);  // wide tables: one per row
  const cert = $("certificate");
  cert.replaceChildren();
  if (pins.length) pinHead(cert, "", pins);
  const pc = pins.map((p) => certificateRows(p.data));
  const rc = ref ? certificateRows(ref.data) : null;
  certificateRows(d).forEach(([label, v], i) => {
    const tr = el("tr");
    tr.appendChild(el("th", {}, label));
    tr.appendChild(cell(v, label === "certified" ? "certified" : null, false));
    pc.forEach((rows) => tr.appendChild(cell(rows[i][1], null, true)));
    if (pins.length) tr.appendChild(ref ? diffCell(v, rc[i][1]) : el("td", { class: "diff" }));
    cert.appendChild(tr);
  });

  const t = $("metrics");
  t.replaceChildren();
  pinHead(t, "metric (JSON key)", pins);
  const body = el("tbody");
  for (const [k, v] of Object.entries(d)) {
    if (k === "series" || k === "scene") continue;
    const row = el("tr");
    const th = el("th", {}, METRIC_LABELS[k] || k);
    if (METRIC_LABELS[k]) th.appendChild(el("code", { class: "key" }, k));
    row.appendChild(th);
    row.appendChild(cell(v, k, false));
    for (const pin of pins) row.appendChild(cell(pin.data[k], null, true));
    if (pins.length) row.appendChild(ref ? diffCell(v, ref.data[k]) : el("td", { class: "diff" }));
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
  app.pins = s.pins.map((params) => ({ params, data: null }));
  delete s.pins;
  app.diffRef = 0;
  syncControls();
  loadPins();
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
