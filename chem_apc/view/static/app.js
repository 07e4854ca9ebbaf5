// chem_apc operator view: polls /api/state, draws the tables and trends, sends changes
// to /api/action with the token (X-Chem-Apc-Token). Plain JS and SVG, no libraries.
"use strict";

const POLL_MS = 1000;
const TOKEN_KEY = "chem_apc_view_token";
const built = {};  // unit namespace -> {structure key, elements}

function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") node.className = v;
    else if (k.startsWith("on")) node.addEventListener(k.slice(2), v);
    else node.setAttribute(k, v);
  }
  for (const c of children) node.append(c);
  return node;
}

function fmt(x) {
  if (x === null || x === undefined) return "-";
  if (typeof x !== "number") return String(x);
  return Number(x.toPrecision(6)).toString();
}

function simTime(t_ns, unit) {
  if (t_ns === null || t_ns === undefined) return "-";
  const spu = unit.seconds_per_time_unit || 1;
  return `${fmt(t_ns / 1e9 / spu)} ${unit.time_unit} (sim, ${t_ns} ns)`;
}

function token() { return sessionStorage.getItem(TOKEN_KEY) || ""; }

function showResult(ok, message) {
  const box = document.getElementById("result");
  box.textContent = (ok ? "done: " : "refused: ") + message;
  box.className = ok ? "ok" : "refused";
}

async function act(request) {
  let reply;
  try {
    const response = await fetch("api/action", {
      method: "POST",
      headers: {"Content-Type": "application/json", "X-Chem-Apc-Token": token()},
      body: JSON.stringify(request),
    });
    reply = await response.json();
  } catch (err) {
    reply = {ok: false, message: `the view did not answer (${err})`};
  }
  showResult(reply.ok, reply.message);
  return reply;
}

function numberFrom(input) {
  const text = input.value.trim();
  const x = Number(text);
  if (text === "" || Number.isNaN(x)) { showResult(false, `'${text}' is not a number`); return null; }
  return x;
}

function changeCell(unit, action, kind, name, label) {
  const input = el("input", {class: "num", "data-kind": kind, "aria-label": `${label} ${name}`});
  const send = () => {
    const value = numberFrom(input);
    if (value === null) return;
    const request = {unit: unit.namespace, action, name, value};
    if (action === "limit") request.kind = kind;
    act(request).then((r) => { if (r.ok) input.value = ""; });
  };
  input.addEventListener("keydown", (e) => { if (e.key === "Enter") send(); });
  const button = el("button", {"data-kind": kind, onclick: send}, "set");
  const shown = el("span", {class: "shown"});
  return el("td", {class: kind}, shown, " ", input, button);
}

function buildUnit(unit) {
  const cvHead = el("tr", {}, ...["CV", "value", "setpoint", "reachable target", "low limit",
    "high limit", "prediction end", "status", "objective"].map((h) => el("th", {}, h)));
  const mvHead = el("tr", {}, ...["MV", "value", "low limit", "high limit", "target",
    "steady-state target", "status", "service"].map((h) => el("th", {}, h)));
  const cvTable = el("table", {class: "cv", "data-unit": unit.namespace}, cvHead);
  const mvTable = el("table", {class: "mv", "data-unit": unit.namespace}, mvHead);
  for (const cv of unit.cvs) {
    const toggle = el("button", {class: "mode", onclick: () => act({unit: unit.namespace,
      action: "cv_mode", name: cv.name, in_objective: toggle.dataset.next === "in"})}, "");
    cvTable.append(el("tr", {"data-name": cv.name},
      el("td", {class: "name"}, label(cv)), el("td", {class: "value"}),
      changeCell(unit, "setpoint", "setpoint", cv.name, "setpoint"),
      el("td", {class: "target"}),
      changeCell(unit, "limit", "cv_lower", cv.name, "low limit"),
      changeCell(unit, "limit", "cv_upper", cv.name, "high limit"),
      el("td", {class: "prediction_end"}), el("td", {class: "status"}), el("td", {}, toggle)));
  }
  for (const mv of unit.mvs) {
    const toggle = el("button", {class: "mode", onclick: () => act({unit: unit.namespace,
      action: "mv_mode", name: mv.name, in_service: toggle.dataset.next === "in"})}, "");
    mvTable.append(el("tr", {"data-name": mv.name},
      el("td", {class: "name"}, label(mv)), el("td", {class: "value"}),
      changeCell(unit, "limit", "mv_lower", mv.name, "low limit"),
      changeCell(unit, "limit", "mv_upper", mv.name, "high limit"),
      el("td", {class: "target"}), el("td", {class: "steady_state_target"}),
      el("td", {class: "status"}), el("td", {}, toggle)));
  }
  const on = el("button", {class: "enable", onclick: () => act({unit: unit.namespace,
    action: "enable", value: true})}, "controller on");
  const off = el("button", {class: "disable", onclick: () => act({unit: unit.namespace,
    action: "enable", value: false})}, "controller off");
  const controller = el("div", {class: "controller"},
    el("span", {class: "node"}), el("span", {class: "ctl-status"}), el("span", {class: "enabled"}),
    on, off, el("span", {class: "source"}), el("span", {class: "solve"}));
  const section = el("section", {class: "unit", "data-unit": unit.namespace},
    el("h2", {}, `${unit.namespace} (model ${unit.model || "unknown"})`),
    controller, el("div", {class: "message"}),
    el("div", {}, "CVs at ", el("span", {class: "stamp cv-stamp"})), cvTable,
    el("div", {}, "MVs at ", el("span", {class: "stamp mv-stamp"})), mvTable,
    el("div", {class: "rto"}), el("div", {class: "trends"}));
  return section;
}

function label(v) {
  return `${v.name} [${v.unit || "-"}]${v.deviation ? ", deviation" : ""}`;
}

function setCell(row, cls, value) {
  const cell = row.querySelector(`td.${cls}`);
  const target = cell.querySelector(".shown") || cell;
  target.textContent = fmt(value);
  cell.dataset.value = value === null || value === undefined ? "" : String(value);
}

function updateUnit(section, unit) {
  const c = unit.controller;
  section.querySelector(".node").textContent = `controller ${c.node || "(not seen yet)"}`;
  const status = section.querySelector(".ctl-status");
  status.textContent = `${c.status} (${c.level})`;
  status.className = `ctl-status level-${c.level}`;
  section.querySelector(".enabled").textContent = c.enabled ? "ON" : "OFF";
  section.querySelector(".enabled").dataset.enabled = String(c.enabled);
  const source = section.querySelector(".source");
  source.textContent = c.target_source === "operator"
    ? `targets: operator (${c.operator_source || "targets/operator"})`
    : `targets owned by '${c.target_source || "?"}': setpoints cannot be changed here`;
  source.className = c.target_source === "operator" ? "source" : "source owner";
  section.querySelector(".solve").textContent = `solve ${fmt(c.solve_time_ms)} ms`;
  section.querySelector(".message").textContent =
    `last message at ${simTime(c.t_ns, unit)}: ${c.message || "-"}` +
    (c.parameters_error ? `\nparameters: ${c.parameters_error}` : "");
  const cvStamp = section.querySelector(".cv-stamp");
  const t = unit.cvs.length ? unit.cvs[0].t_ns : null;
  cvStamp.textContent = simTime(t, unit);
  cvStamp.dataset.tNs = t === null ? "" : String(t);
  for (const cv of unit.cvs) {
    const row = section.querySelector(`table.cv tr[data-name="${cv.name}"]`);
    for (const k of ["value", "setpoint", "target", "prediction_end", "status"]) setCell(row, k, cv[k]);
    setCell(row, "cv_lower", cv.lower);
    setCell(row, "cv_upper", cv.upper);
    const toggle = row.querySelector("button.mode");
    toggle.textContent = cv.in_objective ? "take out" : "put in";
    toggle.dataset.next = cv.in_objective ? "out" : "in";
  }
  const mvStamp = section.querySelector(".mv-stamp");
  const tm = unit.mvs.length ? unit.mvs[0].t_ns : null;
  mvStamp.textContent = simTime(tm, unit);
  mvStamp.dataset.tNs = tm === null ? "" : String(tm);
  for (const mv of unit.mvs) {
    const row = section.querySelector(`table.mv tr[data-name="${mv.name}"]`);
    for (const k of ["value", "target", "steady_state_target", "status"]) setCell(row, k, mv[k]);
    setCell(row, "mv_lower", mv.lower);
    setCell(row, "mv_upper", mv.upper);
    const toggle = row.querySelector("button.mode");
    toggle.textContent = mv.in_service ? "take out" : "put in";
    toggle.dataset.next = mv.in_service ? "out" : "in";
  }
  drawRto(section.querySelector(".rto"), unit);
  drawTrends(section.querySelector(".trends"), unit);
}

function drawRto(box, unit) {
  const r = unit.rto;
  if (!r) { box.textContent = ""; return; }
  const margins = Object.entries(r.margins || {}).map(([k, v]) => `${k} ${fmt(v)}`).join(", ");
  box.textContent = `RTO: ${r.status} (${r.level}), predicted profit ${fmt(r.profit)}, ` +
    `targets ${r.targets || "-"}, active ${r.active_constraints || "none"}, margins ` +
    `${margins || "-"}, executions ${r.executions || "-"} at ${simTime(r.t_ns, unit)}`;
}

const SVG = "http://www.w3.org/2000/svg";
function svg(tag, attrs) {
  const node = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  return node;
}

function polyline(ts, ys, sx, sy, attrs) {
  const points = [];
  ts.forEach((t, i) => { if (ys[i] !== null) points.push(`${sx(t).toFixed(1)},${sy(ys[i]).toFixed(1)}`); });
  return svg("polyline", {points: points.join(" "), fill: "none", ...attrs});
}

function chart(name, unitName, series, lines, spu, timeUnit) {
  const W = 330, H = 140, L = 48, R = 6, T = 14, B = 18;
  const all = [...series.flatMap((s) => s.y), ...lines.map((l) => l.y)].filter((y) => y !== null);
  const ts = series.flatMap((s) => s.t);
  const root = svg("svg", {class: "trend", width: W, height: H, "data-name": name});
  const title = svg("text", {x: L, y: 11});
  title.textContent = `${name} [${unitName || "-"}]`;
  root.append(title);
  if (!all.length || !ts.length) return root;
  let lo = Math.min(...all), hi = Math.max(...all);
  if (hi - lo < 1e-9) { lo -= 1; hi += 1; }
  const t0 = Math.min(...ts), t1 = Math.max(...ts) > t0 ? Math.max(...ts) : t0 + 1;
  const sx = (t) => L + (t - t0) / (t1 - t0) * (W - L - R);
  const sy = (y) => T + (hi - y) / (hi - lo) * (H - T - B);
  for (const [y, txt] of [[hi, fmt(hi)], [lo, fmt(lo)]]) {
    const label = svg("text", {x: 2, y: sy(y) + 3});
    label.textContent = txt;
    root.append(label);
  }
  const axis = svg("text", {x: L, y: H - 4});
  axis.textContent = `${fmt(t0 / 1e9 / spu)} .. ${fmt(t1 / 1e9 / spu)} ${timeUnit}`;
  root.append(axis);
  for (const l of lines) {
    if (l.y === null) continue;
    root.append(svg("line", {x1: L, x2: W - R, y1: sy(l.y), y2: sy(l.y), stroke: l.color,
      "stroke-dasharray": "4 3", "data-line": l.kind}));
  }
  for (const s of series) root.append(polyline(s.t, s.y, sx, sy, {stroke: s.color,
    "stroke-width": 1.3, "stroke-dasharray": s.dash || "", "data-series": s.kind}));
  return root;
}

function column(trend, name) {
  if (!trend) return null;
  const j = trend.names.indexOf(name);
  if (j < 0) return null;
  return {t: trend.t_ns, y: trend.values.map((row) => row[j])};
}

function drawTrends(box, unit) {
  box.replaceChildren();
  const spu = unit.seconds_per_time_unit || 1;
  for (const cv of unit.cvs) {
    const series = [];
    const meas = column(unit.trends.measurements, cv.name);
    if (meas) series.push({...meas, color: "#1f77b4", kind: "measured"});
    const pred = column(unit.trends.prediction, cv.name);
    if (pred) series.push({...pred, color: "#9467bd", dash: "3 2", kind: "prediction"});
    box.append(chart(cv.name, cv.unit, series, [
      {y: cv.setpoint, color: "#000", kind: "setpoint"},
      {y: cv.lower, color: "#d62728", kind: "low limit"},
      {y: cv.upper, color: "#d62728", kind: "high limit"}], spu, unit.time_unit));
  }
  for (const mv of unit.mvs) {
    const applied = column(unit.trends.mv_applied, mv.name);
    box.append(chart(mv.name, mv.unit, applied ? [{...applied, color: "#2ca02c", kind: "applied"}] : [], [
      {y: mv.lower, color: "#d62728", kind: "low limit"},
      {y: mv.upper, color: "#d62728", kind: "high limit"},
      {y: mv.target, color: "#000", kind: "target"}], spu, unit.time_unit));
  }
}

async function poll() {
  try {
    const response = await fetch("api/state", {cache: "no-store"});
    const state = await response.json();
    const main = document.getElementById("units");
    for (const unit of state.units) {
      const key = JSON.stringify([unit.cvs.map((c) => c.name), unit.mvs.map((m) => m.name), unit.model]);
      let entry = built[unit.namespace];
      if (!entry || entry.key !== key) {
        const section = buildUnit(unit);
        if (entry) entry.section.replaceWith(section); else main.append(section);
        entry = built[unit.namespace] = {key, section};
      }
      updateUnit(entry.section, unit);
    }
    document.getElementById("clock").textContent =
      `page updated ${new Date().toLocaleTimeString()} (trends: last ${fmt(state.history_s)} s of sim time)`;
  } catch (err) {
    document.getElementById("clock").textContent = `the view does not answer (${err})`;
  }
  setTimeout(poll, POLL_MS);
}

function setupToken() {
  const url = new URL(window.location.href);
  const given = url.searchParams.get("token");
  if (given) {
    sessionStorage.setItem(TOKEN_KEY, given);
    url.searchParams.delete("token");
    window.history.replaceState(null, "", url.toString());
  }
  const state = document.getElementById("token-state");
  state.textContent = token() ? "token set" : "no token: read only";
  document.getElementById("token-form").addEventListener("submit", (e) => {
    e.preventDefault();
    sessionStorage.setItem(TOKEN_KEY, document.getElementById("token").value.trim());
    document.getElementById("token").value = "";
    state.textContent = token() ? "token set" : "no token: read only";
  });
}

setupToken();
poll();
