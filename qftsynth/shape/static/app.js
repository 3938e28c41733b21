// qftsynth shape: the Nichols workbench page.  Plain JavaScript and SVG, no library, no build:
// the server computes (bounds once, L0 per edit, check, synthesis); this file only draws and
// edits.  window.qft exposes the state and timings to the browser test.
"use strict";

const TOKEN = document.querySelector('meta[name="qftsynth-token"]').content;
const COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b",
                "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"];
const DASHES = ["", "6 3", "2 3", "8 3 2 3"];
const SVGNS = "http://www.w3.org/2000/svg";

const ELEMENT_FIELDS = {
  gain: {k: "gain"}, integrator: {}, differentiator: {},
  real_zero: {w: "ω rad/s"}, real_pole: {w: "ω rad/s"},
  complex_zero: {zeta: "ζ", wn: "ωn rad/s"}, complex_pole: {zeta: "ζ", wn: "ωn rad/s"},
  lead_lag: {phase: "φmax °", w: "ω rad/s"},
  notch: {w: "ω rad/s", zeta_z: "ζ zero", zeta_p: "ζ pole"},
};
const ELEMENT_DEFAULTS = {
  gain: {k: 1}, integrator: {}, differentiator: {}, real_zero: {w: 1}, real_pole: {w: 10},
  complex_zero: {zeta: 0.5, wn: 10}, complex_pole: {zeta: 0.5, wn: 10},
  lead_lag: {phase: 30, w: 10}, notch: {w: 10, zeta_z: 0.05, zeta_p: 0.5},
};

// the field of each element that is its corner frequency: what dragging its marker changes
const ELEMENT_FREQ = {real_zero: "w", real_pole: "w", complex_zero: "wn", complex_pole: "wn",
                      lead_lag: "w", notch: "w"};

const qft = window.qft = {
  problem: null, bounds: null, loop: null, state: null, check: null, ready: false,
  latencies: [], loopCount: 0, loadMs: null, history: [],
  compare: null, compareWith: null, progressSeen: [],
};

// -- API --------------------------------------------------------------------------------------

async function api(path, body) {
  const opts = body === undefined ? {} : {
    method: "POST", body: JSON.stringify(body),
    headers: {"Content-Type": "application/json", "X-Qftsynth-Token": TOKEN},
  };
  const resp = await fetch(path, opts);
  let data;
  try { data = await resp.json(); } catch (e) { data = {error: `HTTP ${resp.status}`}; }
  if (!resp.ok) throw new Error(data.error || `HTTP ${resp.status}`);
  return data;
}

function message(text, kind) {
  const m = document.getElementById("message");
  m.textContent = text;
  m.className = "message " + (kind || "");
}

function el(tag, attrs, parent) {
  const e = document.createElementNS(SVGNS, tag);
  for (const k in attrs || {}) e.setAttribute(k, attrs[k]);
  if (parent) parent.appendChild(e);
  return e;
}

function h(tag, attrs, text) {
  const e = document.createElement(tag);
  for (const k in attrs || {}) e.setAttribute(k, attrs[k]);
  if (text !== undefined) e.textContent = text;
  return e;
}

// a number box's text as a number: the whole text (spaces around allowed) must be one decimal
// number — "1,5", "2..5", "1e", "0x10" are NaN, never silently reread as something else
const NUMBER_RE = /^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$/;
function parseStrict(text) {
  const t = String(text).trim();
  if (!NUMBER_RE.test(t)) return NaN;
  const v = Number(t);
  return isFinite(v) ? v : NaN;
}

function numberBox(id, value) {
  // a text box, not <input type=number>: the browser's number box hides what was typed
  // (its value is "" for "1e") and some builds drop a comma; the page parses strictly
  const num = h("input", {type: "text", inputmode: "decimal", class: "num", id, autocomplete: "off"});
  num.value = +Number(value).toPrecision(6);
  return num;
}

function boxError(num, text) {
  // the red state and message of one number box (text null: clear it); kept until fixed
  const err = document.getElementById(`${num.id}-error`);
  num.classList.toggle("invalid", !!text);
  num.setAttribute("aria-invalid", text ? "true" : "false");
  if (err) { err.textContent = text || ""; err.hidden = !text; }
}

function bindNumber(num, {key, current, validate, apply}) {
  // typed edits of one box: strictly parsed, validated here (nothing is sent until the box
  // holds a valid value: the design keeps its value meanwhile), one Undo step per commit
  const refuse = text => {
    // an edit that ends on a refused text changes nothing: back to the value before it
    // (typing "1e" sent 1 on the first keystroke; the design returns to what it was)
    if (num._editing && num._before !== undefined && current() !== num._before) {
      apply(num._before);
      edited();
    }
    boxError(num, `${text} — the design keeps ${+Number(current()).toPrecision(6)}`);
  };
  num.addEventListener("input", () => {
    const v = parseStrict(num.value);
    if (isNaN(v)) { refuse("not a number"); return; }
    const bad = validate ? validate(v) : null;
    if (bad) {
      refuse(bad);
      message(`${key}: ${bad}`, "error");
      return;
    }
    boxError(num, null);
    if (document.getElementById("message").classList.contains("error")) message("");
    if (!num._editing) num._before = current();
    beginEdit(num);
    apply(v);
    edited();
  });
  num.addEventListener("change", () => endEdit(num));
}

const fmt = (x, d = 4) => (x === null || x === undefined) ? "–" : Number(x).toPrecision(d);

// -- Nichols chart geometry -------------------------------------------------------------------

const chart = {x0: -360, x1: 0, y0: -40, y1: 40, W: 800, H: 600, m: {l: 52, r: 10, t: 10, b: 36}};
function sx(ph) { const c = chart; return c.m.l + (ph - c.x0) / (c.x1 - c.x0) * (c.W - c.m.l - c.m.r); }
function sy(db) { const c = chart; return c.m.t + (c.y1 - db) / (c.y1 - c.y0) * (c.H - c.m.t - c.m.b); }
function ix(px) { const c = chart; return c.x0 + (px - c.m.l) / (c.W - c.m.l - c.m.r) * (c.x1 - c.x0); }
function iy(py) { const c = chart; return c.y1 - (py - c.m.t) / (c.H - c.m.t - c.m.b) * (c.y1 - c.y0); }

function pathOf(xs, ys, fx, fy) {
  // a polyline as one SVG path; gaps (null) and jumps of the wrapped phase start a new piece
  let d = "", pen = false;
  for (let i = 0; i < xs.length; i++) {
    const x = xs[i], y = ys[i];
    if (x === null || y === null || !isFinite(x) || !isFinite(y)) { pen = false; continue; }
    const X = fx(x), Y = fy(y);
    if (Math.abs(X) > 1e6 || Math.abs(Y) > 1e6) { pen = false; continue; }
    d += (pen ? "L" : "M") + X.toFixed(1) + " " + Y.toFixed(1);
    pen = true;
  }
  return d;
}

function niceTicks(lo, hi, n) {
  const span = hi - lo, raw = span / n, mag = Math.pow(10, Math.floor(Math.log10(raw)));
  const step = [1, 2, 5, 10].map(s => s * mag).find(s => span / s <= n) || 10 * mag;
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + 1e-9; v += step) out.push(+v.toFixed(10));
  return out;
}

function defaultView() {
  chart.x0 = -360; chart.x1 = 0;
  const mags = (qft.loop ? qft.loop.mag : []).filter(v => v !== null).sort((a, b) => a - b);
  let lo = -40, hi = 40;
  if (mags.length) {
    lo = Math.max(-60, mags[Math.floor(0.02 * mags.length)] - 10);
    hi = Math.min(120, mags[Math.floor(0.98 * (mags.length - 1))] + 10);
  }
  chart.y0 = Math.min(lo, -30); chart.y1 = Math.max(hi, 30);
}

// -- drawing ------------------------------------------------------------------------------------

function drawNichols() {
  const svg = document.getElementById("nichols");
  const r = svg.getBoundingClientRect();
  chart.W = Math.max(400, r.width); chart.H = Math.max(300, r.height);
  svg.setAttribute("viewBox", `0 0 ${chart.W} ${chart.H}`);
  svg.innerHTML = "";
  el("clipPath", {id: "plotclip"}, el("defs", {}, svg)).appendChild(el("rect", {
    x: chart.m.l, y: chart.m.t, width: chart.W - chart.m.l - chart.m.r,
    height: chart.H - chart.m.t - chart.m.b}));
  const axes = el("g", {id: "axes"}, svg);
  for (const v of niceTicks(chart.x0, chart.x1, 9)) {
    el("line", {x1: sx(v), x2: sx(v), y1: chart.m.t, y2: chart.H - chart.m.b, stroke: "#eee"}, axes);
    el("text", {x: sx(v), y: chart.H - chart.m.b + 14, "text-anchor": "middle", "font-size": 11}, axes).textContent = v;
  }
  for (const v of niceTicks(chart.y0, chart.y1, 10)) {
    el("line", {x1: chart.m.l, x2: chart.W - chart.m.r, y1: sy(v), y2: sy(v), stroke: "#eee"}, axes);
    el("text", {x: chart.m.l - 4, y: sy(v) + 4, "text-anchor": "end", "font-size": 11}, axes).textContent = v;
  }
  el("text", {x: (chart.W + chart.m.l) / 2, y: chart.H - 4, "text-anchor": "middle", "font-size": 12}, axes).textContent = "open-loop phase (deg)";
  el("text", {x: 12, y: chart.H / 2, "text-anchor": "middle", "font-size": 12,
              transform: `rotate(-90 12 ${chart.H / 2})`}, axes).textContent = "open-loop magnitude (dB)";
  el("rect", {x: chart.m.l, y: chart.m.t, width: chart.W - chart.m.l - chart.m.r,
              height: chart.H - chart.m.t - chart.m.b, fill: "none", stroke: "#999"}, axes);
  const plot = el("g", {"clip-path": "url(#plotclip)", id: "plot"}, svg);
  // the background catches pan gestures (bounds and grid let them through)
  el("rect", {id: "bg", x: chart.m.l, y: chart.m.t, width: chart.W - chart.m.l - chart.m.r,
              height: chart.H - chart.m.t - chart.m.b, fill: "transparent"}, plot);
  const grid = el("g", {id: "grid", "pointer-events": "none"}, plot);
  for (const g of (qft.bounds ? qft.bounds.grid : [])) {
    el("path", {d: pathOf(g.phase, g.mag, sx, sy), stroke: "#d6d6d6", fill: "none",
                "stroke-width": g.level === 0 ? 1.0 : 0.6}, grid);
  }
  for (const mg of [-12, -6, -3, 0, 3, 6, 12]) {
    // a label on each M-contour at the −180° line's neighbourhood
    const lines = (qft.bounds ? qft.bounds.grid : []).filter(g => g.level === mg);
    if (!lines.length) continue;
    const g = lines[0], k = Math.floor(g.phase.length / 2);
    el("text", {x: sx(g.phase[k]), y: sy(g.mag[k]), "font-size": 9, fill: "#aaa"}, grid).textContent = mg + " dB";
  }
  const bg = el("g", {id: "bounds", "pointer-events": "none"}, plot);
  const showSpecs = document.getElementById("show-specs").checked;
  const showComb = document.getElementById("show-combined").checked;
  const labels = qft.bounds ? qft.bounds.labels : [];
  (qft.bounds ? qft.bounds.frequencies : []).forEach((f, k) => {
    const color = COLORS[k % COLORS.length];
    if (showComb) {
      for (const ln of f.combined) {
        el("path", {d: pathOf(ln.phase, ln.mag, sx, sy), stroke: color, fill: "none",
                    "stroke-width": 3, "stroke-opacity": 0.35, class: "bound-combined",
                    "data-omega": f.omega}, bg);
      }
    }
    if (showSpecs) {
      for (const s of f.specs) {
        const j = labels.indexOf(s.label);
        for (const ln of s.lines) {
          el("path", {d: pathOf(ln.phase, ln.mag, sx, sy), stroke: color, fill: "none",
                      "stroke-width": 1.1, "stroke-dasharray": DASHES[j % 4], class: "bound",
                      "data-omega": f.omega, "data-spec": s.label}, bg);
        }
      }
    }
  });
  const mg = el("g", {id: "margins", "pointer-events": "none"}, plot);
  const marg = qft.problem ? qft.problem.margins : {};
  if (marg.gain_db !== null && marg.gain_db !== undefined) {
    el("line", {x1: sx(-180), x2: sx(-180), y1: sy(-marg.gain_db), y2: sy(marg.gain_db),
                stroke: "crimson", "stroke-width": 4, class: "margin-cross"}, mg);
  }
  if (marg.phase_deg !== null && marg.phase_deg !== undefined) {
    el("line", {x1: sx(-180 - marg.phase_deg), x2: sx(-180 + marg.phase_deg), y1: sy(0), y2: sy(0),
                stroke: "darkorange", "stroke-width": 4, class: "margin-cross"}, mg);
  }
  el("g", {id: "loop"}, plot);
  el("g", {id: "violations", "pointer-events": "none"}, plot);
  drawLoop();
  drawViolations();
}

function drawLoop() {
  const g = document.getElementById("loop");
  if (!g || !qft.loop) return;
  g.innerHTML = "";
  const L = qft.loop;
  // a fat transparent copy makes the thin line easy to grab for the gain drag
  el("path", {d: pathOf(L.phase, L.mag, sx, sy), stroke: "transparent", "stroke-width": 10,
              fill: "none", id: "l0-grab", style: "cursor: ns-resize"}, g);
  el("path", {d: pathOf(L.phase, L.mag, sx, sy), stroke: "#000", "stroke-width": 1.6,
              fill: "none", id: "l0", "pointer-events": "none"}, g);
  L.marks.forEach((m, k) => {
    el("circle", {cx: sx(m.phase), cy: sy(m.mag), r: 5.5, fill: COLORS[k % COLORS.length],
                  stroke: m.violated.length ? "#d00" : "#000",
                  "stroke-width": m.violated.length ? 3 : 1, class: "mark",
                  "data-omega": m.omega, "pointer-events": "none"}, g);
  });
  drawElementMarkers(g);
}

function physicalOmega(v) {
  // on a sampled-data problem the elements are the w-plane's: ν ↦ ω = (2/Ts)·atan(νTs/2)
  const smp = qft.problem && qft.problem.sampling;
  return smp ? 2 / smp.dt * Math.atan(v * smp.dt / 2) : v;
}

function loopAt(w) {
  // L0 at ω, linear in log ω between the drawing grid's points (null outside the grid)
  const L = qft.loop, om = L.omega;
  if (!(w >= om[0] && w <= om[om.length - 1])) return null;
  let lo = 0, hi = om.length - 1;
  while (hi - lo > 1) { const mid = (lo + hi) >> 1; if (om[mid] <= w) lo = mid; else hi = mid; }
  const t = om[hi] > om[lo] ? Math.log(w / om[lo]) / Math.log(om[hi] / om[lo]) : 0;
  const [p0, p1, m0, m1] = [L.phase[lo], L.phase[hi], L.mag[lo], L.mag[hi]];
  if (p0 === null || p1 === null || m0 === null || m1 === null) return null;
  // the wrapped phase may jump between neighbours: take the nearer point there
  if (Math.abs(p1 - p0) > 180) return t < 0.5 ? {phase: p0, mag: m0, k: lo} : {phase: p1, mag: m1, k: hi};
  return {phase: p0 + t * (p1 - p0), mag: m0 + t * (m1 - m0), k: t < 0.5 ? lo : hi};
}

function elementMarkers() {
  // one marker per controller element with a corner frequency, at L0(jω_element); on a
  // structure, its poles and zeros as the server found them, with the parameter moving each
  const st = qft.state && qft.state.controller;
  if (!st || !qft.loop) return [];
  const out = [];
  if (st.mode === "structure") {
    (qft.loop.structure_markers || []).forEach((m, i) => {
      const w = physicalOmega(Math.abs(m.w));
      const at = loopAt(w);
      if (at) out.push(Object.assign({index: i, type: m.type, omega: w, value: m.w, param: m.param,
                                      exponent: m.exponent, structure: true}, at));
    });
    return out;
  }
  st.elements.forEach((e, i) => {
    const f = ELEMENT_FREQ[e.type];
    if (!f || !isFinite(e[f]) || e[f] === 0) return;
    const w = physicalOmega(Math.abs(e[f]));
    const at = loopAt(w);
    if (at) out.push(Object.assign({index: i, field: f, type: e.type, omega: w, value: e[f]}, at));
  });
  return out;
}

function drawElementMarkers(g) {
  for (const m of elementMarkers()) {
    const X = sx(m.phase), Y = sy(m.mag);
    const fixed = m.structure && !m.param;
    const gm = el("g", {class: "element-marker" + (fixed ? " fixed" : ""), "data-index": m.index,
                        "data-type": m.type, "data-omega": m.omega,
                        "data-param": m.param || ""}, g);
    el("title", {}, gm).textContent = `${m.type.replace("_", " ")} at ${fmt(m.value)} rad/s` +
      (qft.problem.sampling ? " (w-plane)" : "") + (fixed
        ? ": no single parameter of the structure moves it alone (Edit as elements to drag it)"
        : m.structure ? `: drag sideways along L0 to change ${m.param}` : ": drag sideways along L0 to move it");
    // a wide transparent disc: easy to grab
    el("circle", {cx: X, cy: Y, r: 10, fill: "transparent", stroke: "none"}, gm);
    const zero = m.type.endsWith("zero"), pole = m.type.endsWith("pole");
    const col = zero ? "#0a5" : pole ? "#c40" : "#63c";
    if (zero) {
      el("circle", {cx: X, cy: Y, r: 6, fill: "#fff", stroke: col, "stroke-width": 2}, gm);
      if (m.type.startsWith("complex")) el("circle", {cx: X, cy: Y, r: 2.5, fill: col}, gm);
    } else if (pole) {
      // a cross in a square: not to be taken for the red × of a violation
      el("rect", {x: X - 6, y: Y - 6, width: 12, height: 12, fill: "#fff", stroke: col, "stroke-width": 1.2}, gm);
      el("path", {d: `M${X - 4} ${Y - 4}L${X + 4} ${Y + 4}M${X - 4} ${Y + 4}L${X + 4} ${Y - 4}`,
                  stroke: col, "stroke-width": 2}, gm);
      if (m.type.startsWith("complex")) el("rect", {x: X - 8.5, y: Y - 8.5, width: 17, height: 17, fill: "none", stroke: col, "stroke-width": 1}, gm);
    } else if (m.type === "lead_lag") {
      el("path", {d: `M${X} ${Y - 7}L${X + 7} ${Y}L${X} ${Y + 7}L${X - 7} ${Y}Z`, fill: "#fff", stroke: col, "stroke-width": 2}, gm);
    } else {
      el("path", {d: `M${X} ${Y + 7}L${X + 7} ${Y - 5}L${X - 7} ${Y - 5}Z`, fill: "#fff", stroke: col, "stroke-width": 2}, gm);
    }
  }
}

function phaseRate(w) {
  // dφ/dlog10ω of L0 near ω (degrees per decade): how far along the curve a sideways drag goes
  const L = qft.loop, at = loopAt(w);
  let rate = -60;
  if (at) {
    const a = Math.max(0, at.k - 3), b = Math.min(L.omega.length - 1, at.k + 3);
    const dp = L.phase[b] - L.phase[a], dl = Math.log10(L.omega[b] / L.omega[a]);
    if (L.phase[a] !== null && L.phase[b] !== null && Math.abs(dp) < 180 && dl > 0) rate = dp / dl;
  }
  // a flat stretch of phase would make a small drag a huge jump: at least 30°/decade
  if (Math.abs(rate) < 30) rate = rate > 0 ? 30 : -30;
  return rate;
}

function drawViolations() {
  const g = document.getElementById("violations");
  if (!g) return;
  g.innerHTML = "";
  // the marks of a check of another design go with it
  if (!qft.check || !qft.loop || qft.checkStale) return;
  // each violated spec at its worst ω, on the nominal loop (the worst plant is named in the table)
  for (const s of qft.check.specs) {
    if (s.met || s.at_omega === null) continue;
    const w = qft.loop.omega;
    let k = 0;
    for (let i = 1; i < w.length; i++) {
      if (Math.abs(Math.log(w[i] / s.at_omega)) < Math.abs(Math.log(w[k] / s.at_omega))) k = i;
    }
    const X = sx(qft.loop.phase[k]), Y = sy(qft.loop.mag[k]);
    el("path", {d: `M${X - 6} ${Y - 6}L${X + 6} ${Y + 6}M${X - 6} ${Y + 6}L${X + 6} ${Y - 6}`,
                stroke: "#d00", "stroke-width": 2.5, class: "violation"}, g);
    const t = el("text", {x: X + 8, y: Y - 8, fill: "#d00", "font-size": 11, class: "violation-label"}, g);
    t.textContent = `${s.name}: +${s.worst_excess_db.toFixed(2)} dB at ${fmt(s.at_omega, 3)} rad/s`;
    // near the right edge the label goes to the left of its mark (else it is cut off)
    const right = chart.W - chart.m.r - 2;
    let width = 0;
    try { width = t.getComputedTextLength(); } catch (e) { width = 6.2 * t.textContent.length; }
    if (X + 8 + width > right) { t.setAttribute("x", X - 8); t.setAttribute("text-anchor", "end"); }
  }
}

function drawLegend() {
  const lg = document.getElementById("legend");
  lg.innerHTML = "";
  (qft.problem.design_frequencies).forEach((w, k) => {
    const s = h("span"); const sw = h("span", {class: "sw", style: `border-color: ${COLORS[k % COLORS.length]}`});
    s.append(sw, `ω = ${w} rad/s`); lg.append(s);
  });
  (qft.bounds.labels).forEach((label, j) => {
    const s = h("span");
    const sw = h("span", {class: "sw", style: `border-top: 2px ${j % 4 === 0 ? "solid" : j % 4 === 1 ? "dashed" : "dotted"} #444`});
    s.append(sw, `bound: ${label}`); lg.append(s);
  });
  const c = h("span"); c.append(h("span", {class: "sw", style: "border-top: 4px solid rgba(0,0,0,0.3)"}), "combined bound (per ω)"); lg.append(c);
  const l = h("span"); l.append(h("span", {class: "sw", style: "border-color: #000"}), "L0(jω) = P0·C·H, dots at the design ω (red ring: inside a bound)"); lg.append(l);
  lg.append(h("span", {}, "markers on L0 at each corner: ○ zero, ⊠ pole (doubled: complex pair), ◇ lead/lag, ▽ notch — drag sideways to move"));
  const marg = qft.problem.margins;
  if (marg.gain_db !== null) { const g = h("span"); g.append(h("span", {class: "sw", style: "border-top: 4px solid crimson"}), `excluded: gain margin ${marg.gain_db.toFixed(2)} dB`); lg.append(g); }
  if (marg.phase_deg !== null) { const g = h("span"); g.append(h("span", {class: "sw", style: "border-top: 4px solid darkorange"}), `excluded: phase margin ${marg.phase_deg}°`); lg.append(g); }
}

// -- prefilter view -----------------------------------------------------------------------------

function drawPrefilter() {
  const svg = document.getElementById("prefilter-chart");
  const tv = qft.loop && qft.loop.tracking;
  const note = document.getElementById("prefilter-note");
  if (!tv) { note.textContent = "This problem has no tracking spec: no prefilter view."; return; }
  note.textContent = `|F·T| over the ${tv.plants} plants of the design sample: band = min..max, ` +
    "black = nominal; dashed: tracking bounds |T_U| (red) and |T_L| (blue) in their band.";
  const r = svg.getBoundingClientRect();
  const W = Math.max(400, r.width), H = Math.max(300, r.height), m = {l: 52, r: 10, t: 10, b: 36};
  svg.setAttribute("viewBox", `0 0 ${W} ${H}`);
  svg.innerHTML = "";
  const w = qft.loop.omega;
  const lx0 = Math.log10(w[0]), lx1 = Math.log10(w[w.length - 1]);
  // the range of the tracking bounds decides the scale: that is where |F·T| must lie
  const all = [];
  for (const s of tv.specs) for (const a of [s.upper, s.lower]) if (a) a.forEach(v => v !== null && all.push(v));
  if (!all.length) tv.max.forEach(v => v !== null && all.push(v));
  const finite = all.filter(isFinite);
  let y1 = Math.min(30, Math.max(...finite) + 5), y0 = Math.max(-100, Math.min(...finite) - 15);
  if (!(y1 > y0)) { y0 = -60; y1 = 10; }
  const fx = x => m.l + (Math.log10(x) - lx0) / (lx1 - lx0) * (W - m.l - m.r);
  const fy = y => m.t + (y1 - Math.max(y0 - 50, Math.min(y1 + 50, y))) / (y1 - y0) * (H - m.t - m.b);
  const ax = el("g", {}, svg);
  for (let e = Math.ceil(lx0); e <= lx1; e++) {
    el("line", {x1: fx(10 ** e), x2: fx(10 ** e), y1: m.t, y2: H - m.b, stroke: "#eee"}, ax);
    el("text", {x: fx(10 ** e), y: H - m.b + 14, "text-anchor": "middle", "font-size": 11}, ax).textContent = `1e${e}`;
  }
  for (const v of niceTicks(y0, y1, 10)) {
    el("line", {x1: m.l, x2: W - m.r, y1: fy(v), y2: fy(v), stroke: "#eee"}, ax);
    el("text", {x: m.l - 4, y: fy(v) + 4, "text-anchor": "end", "font-size": 11}, ax).textContent = v;
  }
  el("text", {x: (W + m.l) / 2, y: H - 4, "text-anchor": "middle", "font-size": 12}, ax).textContent = "frequency (rad/s)";
  el("text", {x: 12, y: H / 2, "text-anchor": "middle", "font-size": 12, transform: `rotate(-90 12 ${H / 2})`}, ax).textContent = "|F·T| (dB)";
  el("rect", {x: m.l, y: m.t, width: W - m.l - m.r, height: H - m.t - m.b, fill: "none", stroke: "#999"}, ax);
  const clip = el("clipPath", {id: "pfclip"}, el("defs", {}, svg));
  el("rect", {x: m.l, y: m.t, width: W - m.l - m.r, height: H - m.t - m.b}, clip);
  const g = el("g", {"clip-path": "url(#pfclip)"}, svg);
  // the family's band as one polygon: max forward, min backward
  let d = "";
  for (let i = 0; i < w.length; i++) if (tv.max[i] !== null) d += (d ? "L" : "M") + fx(w[i]).toFixed(1) + " " + fy(tv.max[i]).toFixed(1);
  for (let i = w.length - 1; i >= 0; i--) if (tv.min[i] !== null) d += "L" + fx(w[i]).toFixed(1) + " " + fy(tv.min[i]).toFixed(1);
  el("path", {d: d + "Z", fill: "rgba(120,120,120,0.25)", stroke: "#888", "stroke-width": 0.8, id: "ft-band"}, g);
  el("path", {d: pathOf(w, tv.nominal, fx, fy), stroke: "#000", fill: "none", "stroke-width": 1.4, id: "ft-nominal"}, g);
  for (const s of tv.specs) {
    if (s.upper) el("path", {d: pathOf(w, s.upper, fx, fy), stroke: "#d62728", fill: "none", "stroke-width": 1.6, "stroke-dasharray": "6 3", class: "tracking-upper"}, g);
    if (s.lower) el("path", {d: pathOf(w, s.lower, fx, fy), stroke: "#1f77b4", fill: "none", "stroke-width": 1.6, "stroke-dasharray": "6 3", class: "tracking-lower"}, g);
  }
}

// -- editors -------------------------------------------------------------------------------------

function logSlider(lo, hi, log) {
  // sliders run on 0..1000; log-scaled parameters map it to log(value)
  const toS = v => log ? 1000 * (Math.log(v) - Math.log(lo)) / (Math.log(hi) - Math.log(lo))
                       : 1000 * (v - lo) / (hi - lo);
  const fromS = s => log ? Math.exp(Math.log(lo) + s / 1000 * (Math.log(hi) - Math.log(lo)))
                         : lo + s / 1000 * (hi - lo);
  return [toS, fromS];
}

function buildStructureEditor(part, info, values, getSt) {
  // getSt: the state object holding the values (qft.state[part], or the ESO's feed-forward)
  getSt = getSt || (() => qft.state[part]);
  const box = document.getElementById(`${part}-editor`);
  box.innerHTML = "";
  document.getElementById(`${part}-expr`).textContent = info.expression;
  for (const p of info.params) {
    const fixed = p.lo === p.hi;
    const row = h("div", {class: "row"});
    const [toS, fromS] = logSlider(p.lo, p.hi, p.log);
    const slider = h("input", {type: "range", min: 0, max: 1000, step: 1, id: `slider-${part}-${p.name}`});
    const num = numberBox(`param-${part}-${p.name}`, values[p.name]);
    slider.value = toS(values[p.name]);
    if (fixed) { slider.disabled = true; num.disabled = true; }
    slider.addEventListener("input", () => {
      beginEdit(slider);
      const v = +fromS(+slider.value).toPrecision(6);
      num.value = v; boxError(num, null); getSt().values[p.name] = v; edited();
    });
    slider.addEventListener("change", () => endEdit(slider));
    // refused at the box, in the server's words: the design keeps its last valid value
    bindNumber(num, {key: `${part}.values.${p.name}`, current: () => getSt().values[p.name],
                     validate: v => (v >= p.lo && v <= p.hi) ? null : `${v} outside the structure's range [${p.lo}, ${p.hi}]`,
                     apply: v => { getSt().values[p.name] = v; slider.value = toS(v); }});
    row.append(h("label", {for: num.id}, p.name), slider, num);
    box.append(row, h("div", {class: "field-error", id: `${num.id}-error`, hidden: ""}),
               h("div", {class: "range"}, `[${p.lo}, ${p.hi}]${p.log ? " log" : ""}`));
  }
}

function buildElementEditor(part, getSt) {
  getSt = getSt || (() => qft.state[part]);
  const box = document.getElementById(`${part}-editor`);
  box.innerHTML = "";
  const els = getSt().elements;
  els.forEach((e, i) => {
    const d = h("div", {class: "el", "data-index": i});
    const head = h("div", {class: "head"});
    head.append(h("span", {}, e.type.replace("_", " ")));
    const rm = h("button", {title: "remove this element", id: `remove-${part}-${i}`}, "×");
    rm.addEventListener("click", () => { pushHistory(); els.splice(i, 1); buildElementEditor(part, getSt); edited(); });
    head.append(rm); d.append(head);
    if ((qft.problem.rhp_types || []).includes(e.type)) {
      // a right-half-plane root is this explicit tick, never the sign of ω
      const cb = h("input", {type: "checkbox", id: `el-${part}-${i}-rhp`});
      cb.checked = !!e.rhp;
      cb.addEventListener("change", () => {
        pushHistory();
        if (cb.checked) e.rhp = true; else delete e.rhp;
        d.classList.toggle("rhp", cb.checked);
        edited();
      });
      const lab = h("label", {class: "rhp", for: cb.id, title: "the root at +ω (factor −s/ω + 1): non-minimum-phase"});
      lab.append(cb, " right-half-plane");
      d.classList.toggle("rhp", !!e.rhp);
      d.append(lab);
    }
    for (const [f, label] of Object.entries(ELEMENT_FIELDS[e.type] || {})) {
      const row = h("div", {class: "row"});
      const num = numberBox(`el-${part}-${i}-${f}`, e[f]);
      const range = ((qft.problem.element_fields || {})[e.type] || {})[f];
      bindNumber(num, {key: `${part}.elements[${i}].${f}`, current: () => e[f],
                       validate: v => elementFieldError(e.type, f, v, range),
                       apply: v => { e[f] = v; if (!slider.disabled) slider.value = toS(v); }});
      // a log slider for frequencies and gains: the usual way to sweep them by hand
      const positive = f === "w" || f === "wn" || (f === "k" && e[f] > 0);
      const slider = h("input", {type: "range", min: 0, max: 1000, step: 1});
      const [lo, hi] = f === "k" ? [1e-4, 1e8] : f === "phase" ? [-89, 89] : f.startsWith("zeta") ? [0, 2] : [1e-3, 1e5];
      const [toS, fromS] = logSlider(lo, hi, positive);
      if (f === "k" && !positive) slider.disabled = true;
      slider.value = toS(e[f]);
      slider.addEventListener("input", () => { beginEdit(slider); const v = +fromS(+slider.value).toPrecision(6); e[f] = v; num.value = v; boxError(num, null); edited(); });
      slider.addEventListener("change", () => endEdit(slider));
      row.append(h("label", {for: num.id}, label), slider, num);
      d.append(row, h("div", {class: "field-error", id: `${num.id}-error`, hidden: ""}));
    }
    box.append(d);
  });
  const add = h("select", {id: `add-${part}`});
  add.append(h("option", {value: ""}, "add element…"));
  for (const t of Object.keys(ELEMENT_FIELDS)) add.append(h("option", {value: t}, t.replace("_", " ")));
  add.addEventListener("change", () => {
    if (!add.value) return;
    pushHistory();
    els.push(Object.assign({type: add.value}, ELEMENT_DEFAULTS[add.value]));
    buildElementEditor(part, getSt); edited();
  });
  box.append(add);
}

function elementFieldError(type, f, v, range) {
  // the checks of qftsynth.shape.elements.check_elements, at the box (the server repeats them)
  if ((f === "w" || f === "wn") && v <= 0) return `${v}: a frequency must be > 0 (tick right-half-plane for a root at +ω)`;
  if (f.startsWith("zeta") && v < 0) return `${v}: a damping ratio must be ≥ 0 (tick right-half-plane for an unstable pair)`;
  if (type === "gain" && v === 0) return "a zero gain opens the loop";
  if (range && !(v >= range[0] && v <= range[1])) return `${v} outside [${range[0]}, ${range[1]}]`;
  return null;
}

function buildEditors() {
  const pr = qft.problem;
  for (const part of ["controller", "prefilter"]) {
    const st = qft.state[part];
    if (part === "prefilter") document.getElementById("prefilter-section").hidden = !st;
    if (!st) continue;
    if (st.mode === "structure") buildStructureEditor(part, pr[part], st.values);
    else {
      document.getElementById(`${part}-expr`).textContent = pr[part]
        ? `free element list (instead of the structure ${pr[part].expression})`
        : "free element list (the problem states no structure)";
      buildElementEditor(part);
    }
  }
  buildEsoEditor();
}

function buildEsoEditor() {
  // b0 and ω0 within the problem's ranges, and the feed-forward F_o: the rest of C_total
  const pr = qft.problem, st = qft.state.eso;
  document.getElementById("eso-section").hidden = !st;
  if (!st) return;
  document.getElementById("eso-order").textContent = pr.eso.order;
  const box = document.getElementById("eso-editor");
  box.innerHTML = "";
  for (const name of ["b0", "omega0"]) {
    const [lo, hi] = pr.eso[name];
    const row = h("div", {class: "row"});
    const [toS, fromS] = logSlider(lo, hi, lo > 0);
    const slider = h("input", {type: "range", min: 0, max: 1000, step: 1, id: `slider-eso-${name}`});
    const num = numberBox(`param-eso-${name}`, st[name]);
    slider.value = toS(st[name]);
    if (lo === hi) { slider.disabled = true; num.disabled = true; }
    slider.addEventListener("input", () => { beginEdit(slider); const v = +fromS(+slider.value).toPrecision(6); num.value = v; boxError(num, null); qft.state.eso[name] = v; edited(); });
    slider.addEventListener("change", () => endEdit(slider));
    bindNumber(num, {key: `eso.${name}`, current: () => qft.state.eso[name],
                     validate: v => (v >= lo && v <= hi) ? null : `${v} outside the problem's range [${lo}, ${hi}]`,
                     apply: v => { qft.state.eso[name] = v; slider.value = toS(v); }});
    row.append(h("label", {for: num.id}, name === "omega0" ? "ω0" : "b0"), slider, num);
    box.append(row, h("div", {class: "field-error", id: `${num.id}-error`, hidden: ""}),
               h("div", {class: "range"}, `[${lo}, ${hi}]`));
  }
  const ff = st.feedforward, get = () => qft.state.eso.feedforward;
  if (ff.mode === "structure") buildStructureEditor("eso.feedforward", pr.eso.feedforward, ff.values, get);
  else {
    document.getElementById("eso.feedforward-expr").textContent = `free element list (instead of ${pr.eso.feedforward.expression})`;
    buildElementEditor("eso.feedforward", get);
  }
}

// -- history -------------------------------------------------------------------------------------

// One Undo step per committed change: the state before it is pushed when the change starts
// (a drag's pointerdown, a button, a box's or slider's first valid input), and a box's or
// slider's later inputs belong to the same step until it is committed ("change": Enter, Tab,
// release).  Steps that changed nothing are skipped; the button is off when none is left.

function pushHistory() {
  const s = JSON.stringify(qft.state);
  if (qft.history[qft.history.length - 1] !== s) qft.history.push(s);
  if (qft.history.length > 200) qft.history.shift();
  updateUndoButton();
}

function beginEdit(input) {
  if (input._editing) return;
  input._editing = true;
  pushHistory();
}

function endEdit(input) { input._editing = false; }

function canUndo() {
  const s = JSON.stringify(qft.state);
  return qft.history.some(x => x !== s);
}
qft.canUndo = canUndo;

function updateUndoButton() {
  const b = document.getElementById("btn-undo");
  if (b) b.disabled = !canUndo();
}

function undo() {
  const cur = JSON.stringify(qft.state);
  // an entry equal to what is on screen (a click on a marker without a move) is no step
  while (qft.history.length && qft.history[qft.history.length - 1] === cur) qft.history.pop();
  if (!qft.history.length) { message("nothing to undo"); updateUndoButton(); return; }
  qft.state = JSON.parse(qft.history.pop());
  for (const x of document.querySelectorAll("#panel input")) x._editing = false;
  buildEditors(); edited();
}

// -- results of another design: Check and Compare go stale when the design changes ------------

function markStale() {
  const cur = JSON.stringify(qft.state);
  for (const [what, id, sent, label] of [["check", "check-result", qft.checkState, "Check"],
                                         ["compare", "compare-result", qft.compareState, "Compare"]]) {
    const box = document.getElementById(id);
    const stale = !!qft[what] && sent !== undefined && cur !== sent;
    const was = box.classList.contains("stale");
    box.classList.toggle("stale", stale);
    let note = document.getElementById(`${what}-stale`);
    if (stale && !note) {
      note = h("p", {class: "stale-note", id: `${what}-stale`},
               `This ${label} result is for the previous design — run ${label} again.`);
      box.prepend(note);
    } else if (!stale && note) note.remove();
    if (stale && !was) {
      const m = document.getElementById("message");
      if (what === "check" && /^check (passed|failed)/.test(m.textContent)) message("");
      if (what === "compare" && /^compared with/.test(m.textContent)) message("");
    }
  }
  qft.checkStale = !!qft.check && cur !== qft.checkState;
  drawViolations();
}

// -- the loop round trip ---------------------------------------------------------------------------

let inFlight = false, pending = null;
// for the browser test: no loop request in flight or queued (the chart shows the last edit)
qft.idle = () => !inFlight && pending === null;

function edited() {
  // coalesce edits: one request in flight, the newest state queued behind it
  pending = performance.now();
  markStale();
  updateUndoButton();
  if (!inFlight) requestLoop();
}

async function requestLoop() {
  const tEdit = pending;
  pending = null; inFlight = true;
  try {
    const L = await api("/api/loop", qft.state);
    qft.loop = L; qft.loopCount++;
    drawLoop();
    drawViolations();
    refreshTooltip();
    if (!document.getElementById("view-prefilter").hidden) drawPrefilter();
    if (!document.getElementById("view-magnitudes").hidden) drawMagnitudes();
    const c = L.controller;
    document.getElementById("coefficients").textContent =
      `C: num [${c.num.map(v => fmt(v, 5)).join(", ")}]  den [${c.den.map(v => fmt(v, 5)).join(", ")}]` +
      (L.prefilter ? `   F: num [${L.prefilter.num.map(v => fmt(v, 5)).join(", ")}]  den [${L.prefilter.den.map(v => fmt(v, 5)).join(", ")}]` : "");
    const ms = performance.now() - tEdit;
    qft.latencies.push(ms);
    document.getElementById("timing").textContent =
      `redraw ${ms.toFixed(1)} ms after the edit (server ${L.ms} ms)` +
      (qft.loadMs !== null ? ` · page load ${qft.loadMs.toFixed(0)} ms` : "");
    if (document.getElementById("message").classList.contains("error")) message("");
  } catch (err) {
    message(err.message, "error");
  } finally {
    inFlight = false;
    if (pending !== null) requestLoop();
  }
}

// -- check, synthesise, save -------------------------------------------------------------------------

function setProgress(fraction, text) {
  document.getElementById("progress").hidden = false;
  document.getElementById("progress-bar").style.width = `${(100 * Math.max(0, Math.min(1, fraction))).toFixed(1)}%`;
  document.getElementById("progress-text").textContent = text;
}

async function withProgress(path, body, label) {
  // the POST answers when the work is done; meanwhile GET on the same route tells the
  // checker's progress (stage, fraction), polled five times a second
  let done = false;
  const t0 = performance.now();
  setProgress(0, `${label}: starting…`);
  const poll = async () => {
    if (done) return;
    try {
      const s = await api(path);
      if (!done && s.state === "running") {
        qft.progressSeen.push(s.fraction);
        setProgress(s.fraction, `${label}: ${s.stage} — ${Math.round(100 * s.fraction)} % (${s.elapsed} s)`);
      }
    } catch (err) { /* the answer to the POST reports errors */ }
    if (!done) setTimeout(poll, 200);
  };
  setTimeout(poll, 100);
  try {
    const r = await api(path, body);
    setProgress(1, `${label} done in ${((performance.now() - t0) / 1000).toFixed(1)} s`);
    return r;
  } catch (err) {
    // the message line says why (bad input, nothing to compare with, busy): no bar to show
    document.getElementById("progress").hidden = true;
    throw err;
  } finally {
    done = true;
  }
}

async function runCheck() {
  const btn = document.getElementById("btn-check");
  btn.disabled = true;
  message("checking on the dense grid and the plant sample…");
  const box = document.getElementById("check-result");
  const sent = JSON.stringify(qft.state);
  try {
    const c = await withProgress("/api/check", qft.state, "check");
    qft.check = c; qft.checkState = sent;
    box.innerHTML = "";
    box.classList.remove("stale");
    box.append(h("p", {}, `${c.verdict}: ${c.plants_checked} plants × ${c.frequencies_checked} frequencies, ` +
      (c.stable ? "every sampled closed loop stable" : `${c.unstable_plants} unstable`) + ` (${c.seconds} s)`));
    const t = h("table", {class: "cert", id: "cert-table"});
    t.append(Object.assign(h("tr"), {innerHTML: "<th>spec</th><th>worst excess dB</th><th>at ω</th><th>at plant</th><th></th>"}));
    for (const s of c.specs) {
      const tr = h("tr", {class: s.met ? "met" : "violated", "data-spec": s.name,
                          "data-excess": s.worst_excess_db === null ? "" : s.worst_excess_db});
      const cells = s.applicable ? [s.name, s.worst_excess_db === null ? "–" : s.worst_excess_db.toFixed(3),
                                     fmt(s.at_omega), s.at_plant, s.met ? "met" : "VIOLATED"]
                                 : [s.name, "n/a", "", "", s.note || "not applicable"];
      for (const v of cells) tr.append(h("td", {}, v));
      t.append(tr);
    }
    box.append(t);
    for (const n of c.notes) box.append(h("p", {class: "note"}, n));
    message(c.passed ? "check passed" : "check failed: violated specs are marked on the chart",
            c.passed ? "ok" : "error");
    // edited while it ran: the result is already the previous design's
    markStale();
  } catch (err) {
    message(err.message, "error");
  } finally {
    btn.disabled = false;
  }
}

async function runSynth() {
  const btn = document.getElementById("btn-synth");
  const box = document.getElementById("synth-result");
  try {
    const limit = parseFloat(document.getElementById("synth-limit").value);
    const r = await api("/api/synth", {state: qft.state, time_limit: isFinite(limit) ? limit : null});
    btn.disabled = true;
    box.textContent = `synthesis started (${r.note})…`;
    const poll = async () => {
      let s;
      try { s = await api("/api/synth"); } catch (err) { box.textContent = err.message; btn.disabled = false; return; }
      if (s.state === "running") { box.textContent = `synthesis running… ${s.elapsed} s`; setTimeout(poll, 1000); return; }
      btn.disabled = false;
      if (s.state === "error") { box.textContent = `synthesis: ${s.error}`; message("synthesis ended without a design", "error"); return; }
      const res = s.result;
      pushHistory();
      qft.state = res.state;
      buildEditors(); edited();
      box.textContent = `synthesis ${res.status} in ${s.elapsed} s, certificate ${res.certificate.status}, ` +
        `high-frequency gain ${res.hf_gain_db.toFixed(2)} dB; loaded into the editor (Undo returns to yours)`;
      box.setAttribute("data-status", res.status);
      qft.compareWith = "synthesised";
      updateCompareButton();
      message("synthesised design loaded (Compare sets it beside yours)", "ok");
    };
    setTimeout(poll, 500);
  } catch (err) {
    message(err.message, "error");
  }
}

function updateCompareButton() {
  document.getElementById("btn-compare").title = qft.compareWith
    ? `the page's design beside "${qft.compareWith}": the table of qftsynth compare`
    : "nothing to compare with yet: run Synthesise from here, or open a design file";
}

async function runCompare() {
  const btn = document.getElementById("btn-compare");
  const box = document.getElementById("compare-result");
  btn.disabled = true;
  box.innerHTML = "";
  box.classList.remove("stale");
  qft.compare = null;
  message("comparing: the same dense check for both designs…");
  const sent = JSON.stringify(qft.state);
  try {
    const r = await withProgress("/api/compare", qft.state, "compare");
    qft.compare = r; qft.compareState = sent;
    box.append(h("h2", {}, `Compare: hand vs ${r.against}`));
    const table = (id, header, rows) => {
      const t = h("table", {class: "cmp", id});
      const hr = h("tr");
      for (const c of header) hr.append(h("th", {}, c));
      t.append(hr);
      for (const row of rows) {
        const tr = h("tr", {"data-spec": row[0]});
        for (const c of row) {
          const bad = /^(VIOLATED|UNSTABLE|FAIL|NO,)/.test(String(c));
          tr.append(h("td", bad ? {class: "bad"} : {}, c));
        }
        t.append(tr);
      }
      return t;
    };
    const ct = table("compare-table", r.header, r.rows);
    // the objectives (qftsynth.synth.objectives, the synthesis' own): what the synthesis
    // minimises, beside the specs
    for (const row of r.objective_rows || []) {
      const tr = h("tr", {"data-spec": row[0], class: "objective"});
      for (const c of row) tr.append(h("td", {}, c));
      ct.append(tr);
    }
    box.append(ct);
    r.extras.forEach((x, i) => {
      box.append(h("p", {class: "note"}, `${x.title} (${x.summary})`));
      box.append(table(`compare-extra-${i}`, x.header, x.rows));
    });
    box.append(h("p", {class: "note"}, "Worst excess per spec (dB; ≤ 0 is met) from the same checker run on both, " +
      "as `qftsynth compare PROBLEM hand.json other.json` prints it." + ` (${r.seconds} s)`));
    message(`compared with ${r.against}`, "ok");
    markStale();
  } catch (err) {
    if (/^compare: nothing to compare/.test(err.message)) {
      box.append(h("p", {class: "none", id: "compare-none"}, err.message.replace(/^compare: /, "Compare: ")));
    }
    message(err.message, "error");
  } finally {
    btn.disabled = false;
  }
}

async function runSave() {
  try {
    const name = document.getElementById("save-name").value.trim();
    const r = await api("/api/save", {state: qft.state, name: name || null,
                                      overwrite: document.getElementById("save-overwrite").checked});
    message(`saved ${r.path}`, "ok");
  } catch (err) {
    message(err.message, "error");
  }
}

async function openDesign(file) {
  // a design file read in the browser; the server validates it (and that it is this problem's)
  try {
    let data;
    try { data = JSON.parse(await file.text()); } catch (e) { throw new Error(`${file.name}: invalid JSON: ${e.message}`); }
    const r = await api("/api/design", data);
    pushHistory();
    qft.state = r.state;
    buildEditors(); edited();
    qft.compareWith = data.name || "opened design";
    updateCompareButton();
    message(`opened ${file.name} (Compare sets it beside your edits)`, "ok");
  } catch (err) {
    message(err.message, "error");
  }
}

async function toElements() {
  try {
    const r = await api("/api/elements", qft.state);
    pushHistory();
    qft.state = r.state;
    buildEditors(); edited();
    message("controller as free elements (Undo returns to the structure)", "ok");
  } catch (err) {
    message(err.message, "error");
  }
}

// -- interaction on the chart ----------------------------------------------------------------------

function svgPoint(evt) {
  const svg = document.getElementById("nichols");
  const r = svg.getBoundingClientRect();
  return [(evt.clientX - r.left) * chart.W / r.width, (evt.clientY - r.top) * chart.H / r.height];
}

function gainTarget() {
  // what dragging L0 changes: the structure's gain parameter, else the first gain element
  const st = qft.state.controller;
  if (st.mode === "structure") {
    const g = qft.problem.controller && qft.problem.controller.gain;
    if (!g) return null;
    const p = qft.problem.controller.params.find(q => q.name === g);
    return {get: () => st.values[g], set: v => { st.values[g] = Math.min(p.hi, Math.max(p.lo, v)); }};
  }
  const e = st.elements.find(x => x.type === "gain");
  return e ? {get: () => e.k, set: v => { e.k = v; }} : null;
}

function setupInteraction() {
  const svg = document.getElementById("nichols");
  const tip = document.getElementById("tooltip");
  let drag = null;
  svg.addEventListener("wheel", evt => {
    evt.preventDefault();
    const [px, py] = svgPoint(evt), x = ix(px), y = iy(py), f = evt.deltaY > 0 ? 1.15 : 1 / 1.15;
    chart.x0 = x + (chart.x0 - x) * f; chart.x1 = x + (chart.x1 - x) * f;
    chart.y0 = y + (chart.y0 - y) * f; chart.y1 = y + (chart.y1 - y) * f;
    drawNichols();
  }, {passive: false});
  svg.addEventListener("dblclick", () => { defaultView(); drawNichols(); });
  svg.addEventListener("pointerdown", evt => {
    const [px, py] = svgPoint(evt);
    const em = evt.target.closest ? evt.target.closest(".element-marker") : null;
    if (em && qft.state.controller.mode === "structure") {
      const m = (qft.loop.structure_markers || [])[+em.dataset.index];
      if (!m || !m.param) { message("this pole/zero is not one parameter of the structure: Edit as elements to drag it"); return; }
      const p = qft.problem.controller.params.find(q => q.name === m.param);
      pushHistory();
      // the parameter moves the corner as its power `exponent`: ω ∝ param^exponent
      drag = {kind: "param", px, p, v0: qft.state.controller.values[m.param], exponent: m.exponent,
              rate: phaseRate(physicalOmega(Math.abs(m.w)))};
    } else if (em) {
      const e = qft.state.controller.elements[+em.dataset.index];
      const f = ELEMENT_FREQ[e.type];
      pushHistory();
      drag = {kind: "element", px, e, f, v0: e[f], rate: phaseRate(physicalOmega(Math.abs(e[f])))};
    } else if (evt.target.id === "l0-grab") {
      const g = gainTarget();
      if (!g) { message("no gain to drag: add a gain element"); return; }
      pushHistory();
      drag = {kind: "gain", py, y: iy(py), k0: g.get(), g};
    } else {
      drag = {kind: "pan", px, py, v: [chart.x0, chart.x1, chart.y0, chart.y1]};
    }
    svg.setPointerCapture(evt.pointerId);
  });
  svg.addEventListener("pointerup", () => { drag = null; });
  svg.addEventListener("pointermove", evt => {
    const [px, py] = svgPoint(evt);
    lastPointer = {px, py, clientX: evt.clientX, clientY: evt.clientY};
    if (drag && drag.kind === "pan") {
      const dx = ix(px) - ix(drag.px), dy = iy(py) - iy(drag.py);
      [chart.x0, chart.x1, chart.y0, chart.y1] = [drag.v[0] - dx, drag.v[1] - dx, drag.v[2] - dy, drag.v[3] - dy];
      drawNichols();
      return;
    }
    if (drag && drag.kind === "param") {
      const dlog = Math.max(-4, Math.min(4, (ix(px) - ix(drag.px)) / drag.rate));
      const v = drag.v0 * Math.pow(10, dlog / drag.exponent);
      qft.state.controller.values[drag.p.name] = +Math.min(drag.p.hi, Math.max(drag.p.lo, v)).toPrecision(6);
      syncEditorsFromState();
      edited();
      return;
    }
    if (drag && drag.kind === "element") {
      // sideways along the loop: the phase moved, over the loop's local dφ/dlogω, in decades
      const dlog = Math.max(-4, Math.min(4, (ix(px) - ix(drag.px)) / drag.rate));
      const v = drag.v0 * Math.pow(10, dlog);     // ω > 0: the side of the plane is the rhp tick
      drag.e[drag.f] = +Math.min(1e8, Math.max(1e-6, v)).toPrecision(6);
      syncEditorsFromState();
      edited();
      return;
    }
    if (drag && drag.kind === "gain") {
      const ddb = iy(py) - drag.y;
      drag.g.set(drag.k0 * Math.pow(10, ddb / 20));
      syncEditorsFromState();
      edited();
      return;
    }
    hover(px, py, evt);
  });
  svg.addEventListener("pointerleave", () => { tip.hidden = true; lastPointer = null; });
}

// the pointer's last place on the chart: the read-out follows the loop as a drag redraws it
let lastPointer = null;
function refreshTooltip() {
  const tip = document.getElementById("tooltip");
  if (lastPointer && !tip.hidden) hover(lastPointer.px, lastPointer.py, lastPointer);
}

function hover(px, py, evt) {
  const tip = document.getElementById("tooltip");
  const L = qft.loop;
  if (!L) return;
  let best = -1, bd = 1e9;
  for (let i = 0; i < L.phase.length; i++) {
    if (L.phase[i] === null || L.mag[i] === null) continue;
    const d = Math.hypot(sx(L.phase[i]) - px, sy(L.mag[i]) - py);
    if (d < bd) { bd = d; best = i; }
  }
  if (best < 0 || bd > 25) { tip.hidden = true; return; }
  const w = L.omega[best];
  // the design frequency nearest on a log scale: its bounds are the ones that bind here
  let km = 0;
  L.marks.forEach((m, k) => { if (Math.abs(Math.log(m.omega / w)) < Math.abs(Math.log(L.marks[km].omega / w))) km = k; });
  const m = L.marks[km];
  tip.textContent = `ω = ${fmt(w)} rad/s\n|L0| = ${L.mag[best].toFixed(2)} dB\n∠L0 = ${L.phase[best].toFixed(1)}°\n` +
    `nearest design ω = ${m.omega}: ` + (m.violated.length ? `inside ${m.violated.join(", ")}` : "clears every bound");
  const r = document.getElementById("view-nichols").getBoundingClientRect();
  tip.style.left = (evt.clientX - r.left + 14) + "px";
  tip.style.top = (evt.clientY - r.top + 14) + "px";
  tip.hidden = false;
}

function syncEditorsFromState() {
  for (const part of ["controller", "prefilter"]) {
    const st = qft.state[part];
    if (!st) continue;
    if (st.mode === "structure") {
      for (const p of qft.problem[part].params) {
        const num = document.getElementById(`param-${part}-${p.name}`);
        const sl = document.getElementById(`slider-${part}-${p.name}`);
        if (num) num.value = +Number(st.values[p.name]).toPrecision(6);
        if (sl) sl.value = logSlider(p.lo, p.hi, p.log)[0](st.values[p.name]);
      }
    } else {
      st.elements.forEach((e, i) => {
        for (const f of Object.keys(ELEMENT_FIELDS[e.type] || {})) {
          const num = document.getElementById(`el-${part}-${i}-${f}`);
          if (num) num.value = +Number(e[f]).toPrecision(6);
        }
      });
    }
  }
}

function drawMagnitudes() {
  // the specs without a Nichols bound: |q| of their closed-loop map over the design sample
  // (band from the smallest to the largest, nominal black) against the bound (dashed)
  const box = document.getElementById("magnitude-charts");
  const mv = qft.loop && qft.loop.magnitudes;
  const note = document.getElementById("magnitudes-note");
  if (!mv || !mv.length) { box.innerHTML = ""; note.textContent = "Every frequency-domain spec of this problem has a Nichols bound: nothing to show here."; return; }
  note.textContent = "Specs without a Nichols bound on L0: the magnitude of each one's closed-loop map over the " +
    `${mv[0].plants || ""} plants of the design sample (grey band: smallest to largest, black: nominal) against its bound ` +
    "(red dashed: upper, blue dashed: lower), in its band. A bound that differs between members is drawn as |q|/W against 0 dB. " +
    "Check verifies them on the dense grid.";
  if (box.children.length !== mv.length) {
    box.innerHTML = "";
    mv.forEach((m, i) => box.append(el("svg", {class: "mag-chart", id: `mag-${i}`, "data-spec": m.label})));
  }
  const w = qft.loop.omega;
  mv.forEach((m, i) => drawMagChart(document.getElementById(`mag-${i}`), w, m));
}

function drawMagChart(svg, w, m) {
  const r = svg.getBoundingClientRect();
  const W = Math.max(400, r.width), H = Math.max(200, r.height), mg = {l: 52, r: 10, t: 18, b: 30};
  svg.setAttribute("viewBox", `0 0 ${W} ${H}`);
  svg.innerHTML = "";
  const title = el("text", {x: mg.l, y: 13, "font-size": 12, "font-weight": "bold"}, svg);
  title.textContent = `${m.label}: ${m.map}` + (m.normalised ? " — drawn as |q|/W in dB" : "");
  if (!m.max) { el("text", {x: mg.l, y: 40, "font-size": 12}, svg).textContent = m.note || "nothing to draw"; return; }
  const lx0 = Math.log10(w[0]), lx1 = Math.log10(w[w.length - 1]);
  const vals = [];
  for (const a of [m.upper, m.lower]) if (a) a.forEach(v => v !== null && isFinite(v) && vals.push(v));
  // the scale follows the bound where there is one (that is where |q| must lie)
  const ref = vals.length ? vals : m.max.filter(v => v !== null && isFinite(v));
  let y1 = Math.max(...ref) + 15, y0 = Math.min(...ref) - 25;
  if (!(y1 > y0) || !isFinite(y0) || !isFinite(y1)) { y0 = -60; y1 = 20; }
  const fx = x => mg.l + (Math.log10(x) - lx0) / (lx1 - lx0) * (W - mg.l - mg.r);
  const fy = y => mg.t + (y1 - Math.max(y0 - 50, Math.min(y1 + 50, y))) / (y1 - y0) * (H - mg.t - mg.b);
  const ax = el("g", {}, svg);
  for (let e = Math.ceil(lx0); e <= lx1; e++) {
    el("line", {x1: fx(10 ** e), x2: fx(10 ** e), y1: mg.t, y2: H - mg.b, stroke: "#eee"}, ax);
    el("text", {x: fx(10 ** e), y: H - mg.b + 13, "text-anchor": "middle", "font-size": 10}, ax).textContent = `1e${e}`;
  }
  for (const v of niceTicks(y0, y1, 6)) {
    el("line", {x1: mg.l, x2: W - mg.r, y1: fy(v), y2: fy(v), stroke: "#eee"}, ax);
    el("text", {x: mg.l - 4, y: fy(v) + 4, "text-anchor": "end", "font-size": 10}, ax).textContent = v;
  }
  el("text", {x: (W + mg.l) / 2, y: H - 3, "text-anchor": "middle", "font-size": 11}, ax).textContent = "frequency (rad/s)";
  el("rect", {x: mg.l, y: mg.t, width: W - mg.l - mg.r, height: H - mg.t - mg.b, fill: "none", stroke: "#999"}, ax);
  const cid = `${svg.id}-clip`;
  el("rect", {x: mg.l, y: mg.t, width: W - mg.l - mg.r, height: H - mg.t - mg.b}, el("clipPath", {id: cid}, el("defs", {}, svg)));
  const g = el("g", {"clip-path": `url(#${cid})`}, svg);
  let d = "";
  for (let i = 0; i < w.length; i++) if (m.max[i] !== null && isFinite(m.max[i])) d += (d ? "L" : "M") + fx(w[i]).toFixed(1) + " " + fy(m.max[i]).toFixed(1);
  for (let i = w.length - 1; i >= 0; i--) if (m.min[i] !== null && isFinite(m.min[i])) d += "L" + fx(w[i]).toFixed(1) + " " + fy(m.min[i]).toFixed(1);
  if (d) el("path", {d: d + "Z", fill: "rgba(120,120,120,0.25)", stroke: "#888", "stroke-width": 0.8, class: "mag-band"}, g);
  el("path", {d: pathOf(w, m.nominal, fx, fy), stroke: "#000", fill: "none", "stroke-width": 1.3, class: "mag-nominal"}, g);
  if (m.upper) el("path", {d: pathOf(w, m.upper, fx, fy), stroke: "#d62728", fill: "none", "stroke-width": 1.6, "stroke-dasharray": "6 3", class: "mag-upper"}, g);
  if (m.lower) el("path", {d: pathOf(w, m.lower, fx, fy), stroke: "#1f77b4", fill: "none", "stroke-width": 1.6, "stroke-dasharray": "6 3", class: "mag-lower"}, g);
}

function showView(view) {
  for (const v of ["nichols", "prefilter", "magnitudes"]) {
    document.getElementById(`view-${v}`).hidden = v !== view;
    document.getElementById(`tab-${v}`).classList.toggle("active", v === view);
  }
  // the legend is the Nichols chart's (frequencies and bounds)
  document.getElementById("legend").hidden = view !== "nichols";
  if (view === "prefilter") drawPrefilter();
  else if (view === "magnitudes") drawMagnitudes();
  else drawNichols();
}

// -- start ---------------------------------------------------------------------------------------------

async function start() {
  try {
    const [pr, b] = await Promise.all([api("/api/problem"), api("/api/bounds")]);
    qft.problem = pr; qft.bounds = b;
    qft.state = JSON.parse(JSON.stringify(pr.state));
    document.getElementById("problem-name").textContent = pr.name;
    document.getElementById("problem-description").textContent = pr.description;
    document.getElementById("save-name").value = pr.save_to.split(/[\\/]/).pop();
    document.getElementById("tab-prefilter").disabled = !pr.tracking.length;
    document.getElementById("tab-magnitudes").disabled = !pr.specs.some(s => s.magnitude);
    document.getElementById("loop-note").textContent = pr.loop + (pr.sampling ? ` — ${pr.sampling.text}` : "");
    qft.compareWith = pr.compare_with;
    updateCompareButton();
    const list = document.getElementById("spec-list");
    for (const s of pr.specs) {
      const li = h("li", {"data-spec": s.name, class: s.nichols ? "nichols" : "no-nichols"}, `${s.name} (${s.kind})`);
      if (!s.nichols) li.append(h("span", {class: "note"}, ` — no Nichols bound: ${s.note}`));
      list.append(li);
    }
    buildEditors();
    drawLegend();
    qft.loop = await api("/api/loop", qft.state);
    defaultView();
    drawNichols();
    // from navigation start: the HTML, the script, the bounds, the first loop and drawing
    qft.loadMs = performance.now();
    document.getElementById("timing").textContent = `page load ${qft.loadMs.toFixed(0)} ms (bounds computed in ${b.ms} ms, once)`;
    qft.ready = true;
  } catch (err) {
    message(err.message, "error");
  }
}

document.getElementById("btn-check").addEventListener("click", runCheck);
document.getElementById("btn-synth").addEventListener("click", runSynth);
document.getElementById("btn-save").addEventListener("click", runSave);
document.getElementById("btn-compare").addEventListener("click", runCompare);
document.getElementById("btn-undo").addEventListener("click", undo);
document.getElementById("btn-elements").addEventListener("click", toElements);
document.getElementById("open-design").addEventListener("change", evt => {
  if (evt.target.files.length) openDesign(evt.target.files[0]);
  evt.target.value = "";
});
document.getElementById("show-combined").addEventListener("change", drawNichols);
document.getElementById("show-specs").addEventListener("change", drawNichols);
for (const b of document.querySelectorAll(".tab")) b.addEventListener("click", () => showView(b.dataset.view));
window.addEventListener("resize", () => {
  if (!qft.ready) return;
  showView(["prefilter", "magnitudes"].find(v => !document.getElementById(`view-${v}`).hidden) || "nichols");
});
setupInteraction();
updateUndoButton();
start();
