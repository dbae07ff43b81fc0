// skate-coordinator dashboard: reads the coordinator's JSON API (same origin only) every few
// seconds and draws studies, the leaderboard, convergence, the GP posterior and per-trial
// training curves as inline SVG. No libraries, no other network.
//
// Auth: if reads need a token, it comes from the token field (kept in localStorage) or from
// `?token=` on the page's URL (stored, then removed from the address bar) and is sent as
// `Authorization: Bearer <token>`. Artifact links are fetched the same way; uploaded HTML
// (replays) is shown in a sandboxed iframe (opaque origin, cannot read the token).
//
// State that survives polling and reloads lives in the URL hash: #study=ID&trial=ID
// (`&open=replay` or `&open=dircot` also opens that trial's file once the page has loaded).
// Test hooks: data-* attributes on the plots (data-plot, data-role, data-count) and on <body>
// (data-ready, data-study, data-auth).
"use strict";

const POLL_MS = 3000;
const TOKEN_KEY = "skate.coordinator.token";
const SVG_NS = "http://www.w3.org/2000/svg";
const ARTIFACT_LABELS = { checkpoint: "policy", replay: "replay", dircot: "dir. CoT", metrics: "metrics" };
const CURVE_COLORS = ["#2f6fde", "#e4572e", "#1f9d63", "#8a4fd3"];

const state = {
  token: "",
  studies: [],
  studyId: null,
  trialId: null, // trial whose training curves are shown
  detail: null,
  trials: [],
  leaderboard: null,
  posterior: null, // PosteriorView, or {note} when the study has no model yet
  posteriorKey: null,
  metrics: new Map(), // sha256 -> parsed metrics lines (artifacts never change)
  events: [], // the study's latest events (oldest first), fetched incrementally
  eventsAfter: 0,
  eventsStudy: null,
  open: null, // artifact kind to open once loaded (#...&open=replay)
  rankBy: "observed",
  authNeeded: false,
  error: null,
  updated: null,
  rendered: new Map(), // section -> signature of what it shows (skip identical redraws)
};

// ------------------------------------------------------------------ API

class ApiError extends Error {
  constructor(status, code, message) {
    super(message);
    this.status = status;
    this.code = code;
  }
}

async function api(path, as = "json") {
  const headers = {};
  if (state.token) headers.Authorization = `Bearer ${state.token}`;
  const r = await fetch(path, { headers, cache: "no-store" });
  if (!r.ok) {
    let code = `http_${r.status}`;
    let message = `${r.status} ${r.statusText} for ${path}`;
    try {
      const body = await r.json();
      if (body && body.error) ({ code, message } = body.error);
    } catch (_) { /* not a JSON error body */ }
    throw new ApiError(r.status, code, message);
  }
  if (as === "text") return r.text();
  if (as === "blob") return r.blob();
  return r.json();
}

// ------------------------------------------------------------------ URL hash and token

function readHash() {
  const h = new URLSearchParams(location.hash.slice(1));
  const num = (k) => (h.has(k) && /^\d+$/.test(h.get(k)) ? Number(h.get(k)) : null);
  state.studyId = num("study");
  state.trialId = num("trial");
  state.open = h.get("open");
}

function writeHash() {
  const h = new URLSearchParams();
  if (state.studyId != null) h.set("study", state.studyId);
  if (state.trialId != null) h.set("trial", state.trialId);
  const s = `#${h}`;
  if (location.hash !== s) history.replaceState(null, "", s);
}

function initToken() {
  const q = new URLSearchParams(location.search);
  if (q.has("token")) {
    localStorage.setItem(TOKEN_KEY, q.get("token"));
    q.delete("token");
    const rest = q.toString();
    history.replaceState(null, "", location.pathname + (rest ? `?${rest}` : "") + location.hash);
  }
  state.token = localStorage.getItem(TOKEN_KEY) || "";
  document.getElementById("token").value = state.token;
}

// ------------------------------------------------------------------ polling

let timer = null;
let inFlight = false;
let again = false;

async function refresh() {
  if (inFlight) {
    again = true;
    return;
  }
  inFlight = true;
  clearTimeout(timer);
  try {
    state.studies = await api("/v1/studies");
    state.authNeeded = false;
    if (state.studyId == null || !state.studies.some((s) => s.id === state.studyId)) {
      state.studyId = defaultStudy(state.studies);
      state.trialId = null;
    }
    if (state.studyId != null) await loadStudy(state.studyId);
    state.error = null;
    state.updated = new Date();
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) state.authNeeded = true;
    else state.error = e.message || String(e);
  }
  inFlight = false;
  try {
    render();
  } catch (e) {
    state.error = `render: ${e.message}`;
    renderStatus();
  }
  if (again) {
    again = false;
    refresh();
  } else {
    timer = setTimeout(refresh, POLL_MS);
  }
}

/** The first active study, else the newest one. */
function defaultStudy(studies) {
  if (!studies.length) return null;
  const active = studies.find((s) => s.state === "active");
  return (active || studies[studies.length - 1]).id;
}

function finishedCount(counts) {
  return counts.succeeded + counts.failed + counts.infeasible;
}

async function loadStudy(id) {
  const [detail, list, leaderboard] = await Promise.all([
    api(`/v1/studies/${id}`),
    api(`/v1/studies/${id}/trials?limit=10000`),
    api(`/v1/studies/${id}/leaderboard?limit=10`),
  ]);
  if (id !== state.studyId) return; // the selection changed meanwhile
  state.detail = detail;
  state.trials = list.trials;
  state.leaderboard = leaderboard;

  // The posterior changes only when a trial finishes.
  const key = `${id}:${finishedCount(detail.counts)}`;
  if (key !== state.posteriorKey) {
    const points = detail.dim === 1 ? 200 : detail.dim === 2 ? 40 : 80;
    try {
      state.posterior = await api(`/v1/studies/${id}/posterior?points=${points}`);
    } catch (e) {
      if (!(e instanceof ApiError) || e.status === 401 || e.status >= 500) throw e;
      state.posterior = { note: e.message };
    }
    state.posteriorKey = key;
  }

  // Events: only the new ones each time (at most 1000 per poll), the last 50 kept.
  if (state.eventsStudy !== id) {
    state.events = [];
    state.eventsAfter = 0;
    state.eventsStudy = id;
  }
  try {
    const fresh = await api(`/v1/studies/${id}/events?after=${state.eventsAfter}&limit=1000`);
    if (fresh.length) {
      state.events = state.events.concat(fresh).slice(-50);
      state.eventsAfter = fresh[fresh.length - 1].id;
    }
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) throw e;
    // the events are an extra: the rest of the page does not depend on them
  }

  // Training curves: the chosen trial, else the best one with a metrics file.
  const withMetrics = state.trials.filter((t) => artifactOf(t, "metrics"));
  if (!withMetrics.some((t) => t.id === state.trialId)) {
    const best = leaderboard.by_observed.find((e) => withMetrics.some((t) => t.id === e.trial_id));
    state.trialId = best ? best.trial_id : withMetrics.length ? withMetrics[withMetrics.length - 1].id : null;
  }
  const shown = state.trials.find((t) => t.id === state.trialId);
  const m = shown && artifactOf(shown, "metrics");
  if (m && !state.metrics.has(m.sha256)) {
    try {
      state.metrics.set(m.sha256, parseJsonl(await api(m.url, "text")));
    } catch (e) {
      if (e instanceof ApiError && e.status === 401) throw e;
      state.metrics.set(m.sha256, { error: e.message }); // shown in place of the curves
    }
  }
}

function artifactOf(trial, kind) {
  return (trial.artifacts || []).find((a) => a.kind === kind) || null;
}

function parseJsonl(text) {
  const rows = [];
  for (const line of text.split("\n")) {
    if (!line.trim()) continue;
    try {
      const v = JSON.parse(line);
      if (v && typeof v === "object") rows.push(v);
    } catch (_) { /* a torn last line: skip */ }
  }
  return rows;
}

// ------------------------------------------------------------------ DOM helpers

/** An HTML element; strings become text nodes (never parsed as HTML). */
function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  setAttrs(e, attrs);
  e.append(...children.flat().filter((c) => c != null && c !== false).map((c) => (c instanceof Node ? c : String(c))));
  return e;
}

/** An SVG element. */
function svg(tag, attrs = {}, ...children) {
  const e = document.createElementNS(SVG_NS, tag);
  setAttrs(e, attrs);
  e.append(...children.flat().filter((c) => c != null && c !== false).map((c) => (c instanceof Node ? c : String(c))));
  return e;
}

function setAttrs(e, attrs) {
  for (const [k, v] of Object.entries(attrs)) {
    if (v == null || v === false) continue;
    if (k.startsWith("on")) e.addEventListener(k.slice(2), v);
    else e.setAttribute(k, v === true ? "" : String(v));
  }
}

function replace(id, ...children) {
  const e = document.getElementById(id);
  e.replaceChildren(...children.flat().filter((c) => c != null));
  return e;
}

/** Redraw a section only when what it shows changed (keeps hover/scroll/select steady). */
function once(section, signature, draw) {
  if (state.rendered.get(section) === signature) return;
  state.rendered.set(section, signature);
  draw();
}

function fmt(v, digits = 4) {
  if (v == null || Number.isNaN(v)) return "–";
  if (!Number.isFinite(v)) return v > 0 ? "∞" : "-∞";
  const a = Math.abs(v);
  if (a !== 0 && (a >= 1e5 || a < 1e-3)) return v.toExponential(2);
  return Number(v.toPrecision(digits)).toString();
}

function fmtDesign(d) {
  return `[${d.map((x) => fmt(x, 3)).join(", ")}]`;
}

function badge(s) {
  return el("span", { class: `badge ${s}` }, s);
}

function axisNames(summary) {
  const d = summary.dim;
  if (summary.objective === "rl") {
    if (d === 1) return ["ψ (rad)"];
    if (d === 2) return ["ψ front (rad)", "ψ rear (rad)"];
    if (d === 4) return ["ψ FR", "ψ FL", "ψ RR", "ψ RL"];
  }
  return Array.from({ length: d }, (_, i) => `x${i}`);
}

// ------------------------------------------------------------------ plot helpers

/** About n round tick values covering [lo, hi]. */
function ticks(lo, hi, n = 5) {
  if (!(hi > lo)) return [lo];
  const raw = (hi - lo) / n;
  const mag = 10 ** Math.floor(Math.log10(raw));
  // the round step whose tick count is closest to n
  const count = (s) => Math.floor(hi / s) - Math.ceil(lo / s) + 1;
  const step = [1, 2, 2.5, 5, 10]
    .map((m) => m * mag)
    .reduce((best, s) => (Math.abs(count(s) - n) < Math.abs(count(best) - n) ? s : best));
  const out = [];
  for (let t = Math.ceil(lo / step) * step; t <= hi + step * 1e-9; t += step) out.push(Math.abs(t) < step * 1e-9 ? 0 : t);
  return out;
}

function extent(values, pad = 0.06) {
  const v = values.filter(Number.isFinite);
  if (!v.length) return [0, 1];
  let lo = Math.min(...v);
  let hi = Math.max(...v);
  if (hi - lo < 1e-12) {
    const d = Math.abs(lo) * 0.1 || 1;
    lo -= d;
    hi += d;
  }
  const p = (hi - lo) * pad;
  return [lo - p, hi + p];
}

/**
 * An empty plot: axes, grid, tick labels. Returns the <svg>, its plot group and the scales.
 * `log` uses a log10 y axis (all values must be > 0).
 */
function frame({ width = 520, height = 300, x, y, xlabel = "", ylabel = "", log = false, integerX = false, margin = {} }) {
  const m = { l: 56, r: 14, t: 24, b: 38, ...margin };
  const W = width - m.l - m.r;
  const H = height - m.t - m.b;
  const [ylo, yhi] = log ? [Math.log10(y[0]), Math.log10(y[1])] : y;
  const sx = (v) => m.l + ((v - x[0]) / (x[1] - x[0] || 1)) * W;
  const sy = (v) => m.t + H - (((log ? Math.log10(v) : v) - ylo) / (yhi - ylo || 1)) * H;
  const root = svg("svg", { viewBox: `0 0 ${width} ${height}`, role: "img" });
  const axes = svg("g", {});
  let xt = ticks(x[0], x[1], Math.max(3, Math.round(W / 90)));
  if (integerX) xt = xt.filter(Number.isInteger);
  for (const t of xt) {
    axes.append(
      svg("line", { class: "gridline", x1: sx(t), x2: sx(t), y1: m.t, y2: m.t + H }),
      svg("text", { x: sx(t), y: m.t + H + 15, "text-anchor": "middle" }, fmt(t, 3)),
    );
  }
  const yt = log ? logTicks(y[0], y[1]) : ticks(y[0], y[1], Math.max(3, Math.round(H / 50)));
  for (const t of yt) {
    axes.append(
      svg("line", { class: "gridline", x1: m.l, x2: m.l + W, y1: sy(t), y2: sy(t) }),
      svg("text", { x: m.l - 6, y: sy(t) + 4, "text-anchor": "end" }, fmt(t, 3)),
    );
  }
  axes.append(
    svg("line", { class: "axis", x1: m.l, x2: m.l + W, y1: m.t + H, y2: m.t + H }),
    svg("line", { class: "axis", x1: m.l, x2: m.l, y1: m.t, y2: m.t + H }),
    svg("text", { x: m.l + W / 2, y: m.t + H + 30, "text-anchor": "middle" }, xlabel),
    svg("text", { x: 12, y: m.t + H / 2, "text-anchor": "middle", transform: `rotate(-90 12 ${m.t + H / 2})` }, ylabel),
  );
  root.append(axes);
  const clipId = `clip${Math.random().toString(36).slice(2, 9)}`;
  root.append(svg("defs", {}, svg("clipPath", { id: clipId }, svg("rect", { x: m.l, y: m.t, width: W, height: H }))));
  const plot = svg("g", { "clip-path": `url(#${clipId})` });
  root.append(plot);
  return { root, plot, sx, sy, m, W, H };
}

function logTicks(lo, hi) {
  const out = [];
  for (let e = Math.floor(Math.log10(lo)); e <= Math.ceil(Math.log10(hi)); e++) {
    for (const k of [1, 2, 5]) {
      const t = k * 10 ** e;
      if (t >= lo && t <= hi) out.push(t);
    }
  }
  return out.length >= 2 ? out : [lo, hi];
}

function linePath(xs, ys, sx, sy) {
  let d = "";
  for (let i = 0; i < xs.length; i++) {
    if (!Number.isFinite(xs[i]) || !Number.isFinite(ys[i])) continue;
    d += `${d ? "L" : "M"}${sx(xs[i]).toFixed(1)},${sy(ys[i]).toFixed(1)}`;
  }
  return d;
}

/** Viridis, sampled: t in [0, 1] -> CSS color. */
function viridis(t) {
  const stops = [[68, 1, 84], [65, 68, 135], [42, 120, 142], [34, 168, 132], [122, 209, 81], [253, 231, 37]];
  const x = Math.min(1, Math.max(0, Number.isFinite(t) ? t : 0)) * (stops.length - 1);
  const i = Math.min(stops.length - 2, Math.floor(x));
  const f = x - i;
  const c = stops[i].map((a, k) => Math.round(a + (stops[i + 1][k] - a) * f));
  return `rgb(${c.join(",")})`;
}

function empty(text) {
  return el("div", { class: "empty" }, text);
}

// ------------------------------------------------------------------ rendering

function render() {
  renderStatus();
  renderStudies();
  const section = document.getElementById("study");
  const detail = state.detail && state.detail.id === state.studyId ? state.detail : null;
  section.hidden = !detail;
  document.body.dataset.study = detail ? detail.id : "";
  if (detail) {
    renderStudyHead(detail);
    renderConvergence(detail);
    renderPosterior(detail);
    renderLeaderboard(detail);
    renderCurves(detail);
    renderTrials(detail);
    renderEvents(detail);
    document.body.dataset.ready = "1";
    openRequested();
  }
  writeHash();
}

function renderStatus() {
  const s = document.getElementById("status");
  s.classList.toggle("err", Boolean(state.error || state.authNeeded));
  const text = state.authNeeded
    ? "reads need a token"
    : state.error
      ? `error: ${state.error}`
      : state.updated
        ? `updated ${state.updated.toLocaleTimeString()} · every ${POLL_MS / 1000} s`
        : "loading…";
  s.replaceChildren(el("span", { class: "dot" }), text);
  document.getElementById("auth-banner").hidden = !state.authNeeded;
  document.body.dataset.auth = state.authNeeded ? "needed" : "ok";
  const eb = document.getElementById("error-banner");
  eb.hidden = !state.error;
  eb.textContent = state.error ? `Could not refresh: ${state.error}` : "";
}

function renderStudies() {
  const rows = state.studies.map((s) => {
    const done = finishedCount(s.counts);
    return el(
      "tr",
      {
        class: s.id === state.studyId ? "selected" : null,
        "data-study-id": s.id,
        "data-study-name": s.name,
        onclick: () => selectStudy(s.id),
      },
      el("td", { class: "name", title: `${s.name} (study ${s.id})` }, el("div", { class: "study-name" }, s.name), el("div", { class: "study-sub" }, `#${s.id} · ${s.dim}D ${s.objective} `, badge(s.state))),
      el(
        "td",
        { class: "num" },
        `${done} / ${s.trial_budget}`,
        el("div", { class: "bar" }, el("span", { style: `width:${Math.min(100, (100 * done) / Math.max(1, s.trial_budget))}%` })),
      ),
      el("td", { class: "num" }, fmt(s.best_j)),
    );
  });
  document.querySelector("#studies tbody").replaceChildren(...rows);
  document.getElementById("no-studies").hidden = state.studies.length > 0;
}

function selectStudy(id) {
  if (id === state.studyId) return;
  state.studyId = id;
  state.trialId = null;
  state.detail = null;
  state.posterior = null;
  state.posteriorKey = null;
  state.rendered.clear();
  writeHash();
  render();
  refresh();
}

function selectTrial(id) {
  const t = state.trials.find((x) => x.id === id);
  if (!t || !artifactOf(t, "metrics")) return;
  state.trialId = id;
  writeHash();
  refresh();
}

function kv(k, v, small) {
  return el("div", { class: "kv" }, el("span", { class: "k" }, k), el("span", { class: "v" }, v, small ? el("small", {}, ` ${small}`) : null));
}

function renderStudyHead(d) {
  const c = d.counts;
  const obj = d.config.objective || {};
  const what = d.objective === "analytic" ? `analytic · ${obj.function || "?"}` : "RL (PPO + CoT)";
  const lb = state.leaderboard;
  const pb = lb && lb.predicted_best;
  const best = d.best_observed;
  replace(
    "study-head",
    el("div", { class: "title" }, el("h2", { "data-role": "study-name" }, d.name), badge(d.state), el("span", { class: "muted" }, `study ${d.id} · ${what} · ${d.dim}D`)),
    kv("trials done", `${finishedCount(c)} / ${d.trial_budget}`),
    kv("running / queued", `${c.running} / ${c.queued}`),
    kv("failed", `${c.failed + c.infeasible}`, c.cancelled ? `(${c.cancelled} cancelled)` : null),
    kv("best observed J", best ? fmt(best.j) : "–", best ? `trial ${best.number} at ${fmtDesign(best.design)}` : null),
    kv("GP predicted best", pb ? `${fmt(pb.mean)} ± ${fmt(pb.std, 2)}` : "–", pb ? `at ${fmtDesign(pb.design)}` : lb && lb.model_note ? lb.model_note : null),
  );
}

function renderConvergence(d) {
  const done = state.trials.filter((t) => t.state === "succeeded" && Number.isFinite(t.j)).sort((a, b) => a.number - b.number);
  const bad = state.trials.filter((t) => t.state === "failed" || t.state === "infeasible");
  const sig = JSON.stringify([d.id, d.trial_budget, done.map((t) => [t.number, t.j]), bad.map((t) => t.number), state.trialId]);
  once("convergence", sig, () => {
    if (!done.length) {
      replace("convergence", empty("No completed trial yet."));
      return;
    }
    const js = done.map((t) => t.j);
    const positive = js.every((j) => j > 0);
    const log = positive && Math.max(...js) / Math.min(...js) > 50;
    const y = log ? [Math.min(...js) / 1.3, Math.max(...js) * 1.3] : extent(js);
    const maxN = Math.max(d.trial_budget - 1, ...state.trials.map((t) => t.number), 1);
    const f = frame({ x: [-0.5, maxN + 0.5], y, xlabel: "trial number", ylabel: log ? "J (log scale)" : "J", log, integerX: true });
    // best so far: a step line through the trials in number order
    let best = Infinity;
    let path = "";
    for (const t of done) {
      const prev = best;
      best = Math.min(best, t.j);
      if (!path) path = `M${f.sx(t.number).toFixed(1)},${f.sy(best).toFixed(1)}`;
      else path += `H${f.sx(t.number).toFixed(1)}` + (best < prev ? `V${f.sy(best).toFixed(1)}` : "");
    }
    path += `H${f.sx(maxN + 0.5).toFixed(1)}`;
    f.plot.append(svg("path", { class: "best-line", d: path, "data-role": "best-so-far" }));
    const bestJ = Math.min(...js);
    const points = svg("g", { "data-role": "observations", "data-count": done.length });
    for (const t of done) {
      const isBest = t.j === bestJ;
      points.append(
        svg(
          "circle",
          {
            class: `obs clickable${isBest ? " best" : ""}`,
            cx: f.sx(t.number),
            cy: f.sy(t.j),
            r: t.id === state.trialId ? 6 : isBest ? 5 : 3.6,
            "data-role": "obs",
            "data-trial": t.number,
            onclick: () => selectTrial(t.id),
          },
          svg("title", {}, `trial ${t.number}: J = ${fmt(t.j)} at ${fmtDesign(t.design)}`),
        ),
      );
    }
    for (const t of bad) {
      const x = f.sx(t.number);
      const y0 = f.m.t + 8;
      points.append(
        svg("path", { class: "failed", d: `M${x - 4},${y0 - 4}L${x + 4},${y0 + 4}M${x - 4},${y0 + 4}L${x + 4},${y0 - 4}`, "data-role": "failed" }, svg("title", {}, `trial ${t.number}: ${t.state}${t.error ? `: ${t.error}` : ""}`)),
      );
    }
    f.root.append(points);
    f.root.append(legend(f, [["best-line", "best so far"], ["obs", "trial J"]].concat(bad.length ? [["failed", "failed"]] : [])));
    f.root.setAttribute("data-plot", "convergence");
    replace("convergence", f.root);
  });
}

/** A small legend in the top right corner of a frame. */
function legend(f, items) {
  const g = svg("g", { class: "legend" });
  let x = f.m.l + f.W - 8;
  for (const [cls, label] of items.slice().reverse()) {
    const w = label.length * 6.2 + 28;
    x -= w;
    const y = f.m.t - 12;
    if (cls === "obs") g.append(svg("circle", { class: "obs", cx: x + 6, cy: y, r: 3.6 }));
    else if (cls === "failed") g.append(svg("path", { class: "failed", d: `M${x + 3},${y - 3}L${x + 9},${y + 3}M${x + 3},${y + 3}L${x + 9},${y - 3}` }));
    else if (cls === "band") g.append(svg("rect", { class: "band", x, y: y - 5, width: 13, height: 10 }));
    else if (cls === "pbest") g.append(svg("path", { class: "pbest", d: `M${x + 6},${y - 5}L${x + 11},${y}L${x + 6},${y + 5}L${x + 1},${y}Z` }));
    else g.append(svg("line", { class: cls, x1: x, x2: x + 13, y1: y, y2: y, style: cls === "curve" ? "stroke:#2f6fde" : null }));
    g.append(svg("text", { x: x + 17, y: y + 4 }, label));
  }
  return g;
}

function renderPosterior(d) {
  const p = state.posterior;
  const pb = state.leaderboard && state.leaderboard.predicted_best;
  const sig = JSON.stringify([d.id, state.posteriorKey, pb && pb.design]);
  once("posterior", sig, () => {
    const hint = document.getElementById("posterior-hint");
    if (!p || !p.slices) {
      hint.textContent = "";
      replace("posterior", empty(p && p.note ? p.note : "No model yet."));
      return;
    }
    const names = axisNames(d);
    const bestJ = Math.min(...p.observations.map((o) => o[1]));
    if (p.bounds.length === 1) {
      hint.textContent = `mean ± 2 sd, ${p.n_observations} observations`;
      replace("posterior", posterior1d(p.slices[0], p.observations, p.bounds[0], names[0], pb, bestJ, {}));
    } else if (p.bounds.length === 2) {
      hint.textContent = `mean and sd over the design box, ${p.n_observations} observations`;
      replace("posterior", posterior2d(p, names, pb, bestJ));
    } else {
      hint.textContent = `${p.bounds.length}D: one slice per coordinate through the predicted best (others fixed), mean ± 2 sd`;
      const grid = el("div", { class: "slices", style: "display:grid;grid-template-columns:1fr 1fr;gap:4px", "data-plot": "posterior", "data-dim": p.bounds.length });
      for (const s of p.slices) {
        const a = s.axes[0];
        grid.append(posterior1d(s, [], p.bounds[a], names[a], pb, bestJ, { width: 300, height: 190, slice: a }));
      }
      replace("posterior", grid);
    }
  });
}

/** A 1D posterior: mean line, ±2 sd band, observations, predicted best. */
function posterior1d(slice, observations, bounds, name, pb, bestJ, { width = 520, height = 300, slice: sliceAxis = null }) {
  const a = slice.axes[0];
  const xs = slice.points.map((pt) => pt[a]);
  const lo = slice.mean.map((m, i) => m - 2 * slice.std[i]);
  const hi = slice.mean.map((m, i) => m + 2 * slice.std[i]);
  const obsX = observations.map((o) => o[0][a]);
  const obsY = observations.map((o) => o[1]);
  const f = frame({ width, height, x: bounds, y: extent(lo.concat(hi, obsY), 0.04), xlabel: name, ylabel: sliceAxis == null ? "J (GP)" : "J" });
  const band =
    linePath(xs, hi, f.sx, f.sy) +
    linePath(xs.slice().reverse(), lo.slice().reverse(), f.sx, f.sy).replace(/^M/, "L") +
    "Z";
  f.plot.append(svg("path", { class: "band", d: band, "data-role": "band" }));
  f.plot.append(svg("path", { class: "mean", d: linePath(xs, slice.mean, f.sx, f.sy), "data-role": "mean" }));
  const g = svg("g", { "data-role": "observations", "data-count": observations.length });
  observations.forEach((o, i) => {
    g.append(svg("circle", { class: `obs${obsY[i] === bestJ ? " best" : ""}`, cx: f.sx(obsX[i]), cy: f.sy(obsY[i]), r: 4, "data-role": "obs" }, svg("title", {}, `${fmtDesign(o[0])}: J = ${fmt(o[1])}`)));
  });
  f.root.append(g);
  if (pb && sliceAxis != null) {
    // the slice passes through the predicted best: mark where
    const x = f.sx(pb.design[a]);
    f.root.append(svg("line", { class: "pbest", x1: x, x2: x, y1: f.m.t, y2: f.m.t + f.H, "stroke-dasharray": "4 3", "data-role": "predicted-best" }, svg("title", {}, `predicted best: ${name} = ${fmt(pb.design[a])}`)));
  } else if (pb) {
    const x = f.sx(pb.design[a]);
    const y = f.sy(pb.mean);
    f.root.append(svg("path", { class: "pbest", d: `M${x},${y - 7}L${x + 7},${y}L${x},${y + 7}L${x - 7},${y}Z`, "data-role": "predicted-best" }, svg("title", {}, `GP predicted best: ${fmt(pb.mean)} ± ${fmt(pb.std, 2)} at ${fmtDesign(pb.design)}`)));
  }
  if (sliceAxis == null) {
    f.root.append(legend(f, [["mean", "GP mean"], ["band", "± 2 sd"], ["obs", "observed J"]].concat(pb ? [["pbest", "predicted best"]] : [])));
    f.root.setAttribute("data-plot", "posterior");
    f.root.setAttribute("data-dim", "1");
  } else {
    f.root.setAttribute("data-slice", sliceAxis);
  }
  return f.root;
}

/** A 2D posterior: heat maps of the mean and the sd with the observations on top. */
function posterior2d(p, names, pb, bestJ) {
  const s = p.slices[0];
  const wrap = el("div", { "data-plot": "posterior", "data-dim": "2", style: "display:grid;grid-template-columns:1fr 1fr;gap:6px" });
  wrap.append(heatmap(s, s.mean, "GP mean of J", p, names, pb, bestJ, "mean"));
  wrap.append(heatmap(s, s.std, "GP sd", p, names, pb, bestJ, "std"));
  return wrap;
}

function heatmap(s, values, title, p, names, pb, bestJ, role) {
  const width = 270;
  const height = 300;
  const xs = [...new Set(s.points.map((q) => q[0]))].sort((a, b) => a - b);
  const ys = [...new Set(s.points.map((q) => q[1]))].sort((a, b) => a - b);
  const dx = xs.length > 1 ? xs[1] - xs[0] : p.bounds[0][1] - p.bounds[0][0];
  const dy = ys.length > 1 ? ys[1] - ys[0] : p.bounds[1][1] - p.bounds[1][0];
  const x = [p.bounds[0][0] - dx / 2, p.bounds[0][1] + dx / 2];
  const y = [p.bounds[1][0] - dy / 2, p.bounds[1][1] + dy / 2];
  const f = frame({ width, height, x, y, xlabel: names[0], ylabel: names[1], margin: { l: 46, r: 8, t: 22, b: 66 } });
  const fin = values.filter(Number.isFinite);
  const vlo = Math.min(...fin);
  const vhi = Math.max(...fin);
  const scale = colorScale(fin, vlo, vhi);
  const cells = svg("g", { "data-role": `heatmap-${role}`, "data-count": values.length });
  const cw = Math.abs(f.sx(dx) - f.sx(0)) + 0.6;
  const ch = Math.abs(f.sy(dy) - f.sy(0)) + 0.6;
  s.points.forEach((q, i) => {
    cells.append(svg("rect", { x: (f.sx(q[0]) - cw / 2).toFixed(1), y: (f.sy(q[1]) - ch / 2).toFixed(1), width: cw.toFixed(1), height: ch.toFixed(1), fill: viridis(scale.t(values[i])) }));
  });
  f.plot.prepend(cells);
  const g = svg("g", { "data-role": "observations", "data-count": p.observations.length });
  for (const [d, j] of p.observations) {
    g.append(svg("circle", { class: `obs-map${j === bestJ ? " best" : ""}`, cx: f.sx(d[0]), cy: f.sy(d[1]), r: j === bestJ ? 5 : 3.5, "data-role": "obs" }, svg("title", {}, `${fmtDesign(d)}: J = ${fmt(j)}`)));
  }
  f.root.append(g); // unclipped: a marker on the boundary stays whole
  if (pb) {
    const cx = f.sx(pb.design[0]);
    const cy = f.sy(pb.design[1]);
    f.root.append(svg("path", { class: "pbest", style: "stroke:#fff", d: `M${cx - 7},${cy}H${cx + 7}M${cx},${cy - 7}V${cy + 7}`, "data-role": "predicted-best" }, svg("title", {}, `GP predicted best at ${fmtDesign(pb.design)}`)));
  }
  f.root.append(svg("text", { class: "title", x: f.m.l, y: 14 }, title));
  // colour bar
  const bw = f.W;
  const by = height - 14;
  const grad = `grad${role}${Math.random().toString(36).slice(2, 7)}`;
  const stops = [0, 0.2, 0.4, 0.6, 0.8, 1].map((t) => svg("stop", { offset: t, "stop-color": viridis(t) }));
  f.root.append(svg("defs", {}, svg("linearGradient", { id: grad }, stops)));
  f.root.append(svg("rect", { x: f.m.l, y: by, width: bw, height: 7, fill: `url(#${grad})` }));
  f.root.append(svg("text", { x: f.m.l, y: by - 3 }, fmt(vlo, 3)));
  f.root.append(svg("text", { x: f.m.l + bw / 2, y: by - 3, "text-anchor": "middle" }, `${fmt(scale.mid, 3)}${scale.compressed ? " (log-like)" : ""}`));
  f.root.append(svg("text", { x: f.m.l + bw, y: by - 3, "text-anchor": "end" }, fmt(vhi, 3)));
  return f.root;
}

/**
 * Value -> [0, 1] for a heat map: linear, or, when most values crowd the low end (a minimum
 * in a big range, e.g. Branin), log-like in the distance from the minimum so the low region,
 * the interesting one, keeps its detail. `mid` is the value at the middle of the colour bar.
 */
function colorScale(values, lo, hi) {
  const span = hi - lo || 1;
  const sorted = values.slice().sort((a, b) => a - b);
  const median = sorted[Math.floor(sorted.length / 2)];
  if ((median - lo) / span >= 0.2) return { t: (v) => (v - lo) / span, mid: lo + span / 2, compressed: false };
  const c = span / 200;
  const k = Math.log1p(span / c);
  return { t: (v) => Math.log1p(Math.max(0, v - lo) / c) / k, mid: lo + c * Math.expm1(k / 2), compressed: true };
}

function artifactLinks(trial) {
  const order = ["checkpoint", "replay", "dircot", "metrics"];
  const list = (trial.artifacts || []).slice().sort((a, b) => {
    const ia = order.indexOf(a.kind);
    const ib = order.indexOf(b.kind);
    return (ia < 0 ? 99 : ia) - (ib < 0 ? 99 : ib) || a.kind.localeCompare(b.kind);
  });
  return el(
    "span",
    { class: "files" },
    list.map((a) =>
      el(
        "a",
        {
          href: a.url,
          "data-artifact": a.kind,
          title: `${a.kind} (sha256 ${a.sha256.slice(0, 12)}…)`,
          onclick: (ev) => {
            ev.preventDefault();
            ev.stopPropagation();
            openArtifact(trial, a);
          },
        },
        ARTIFACT_LABELS[a.kind] || a.kind,
      ),
    ),
  );
}

function renderLeaderboard(d) {
  const lb = state.leaderboard;
  const byId = new Map(state.trials.map((t) => [t.id, t]));
  const entries = lb ? (state.rankBy === "predicted" && lb.by_predicted.length ? lb.by_predicted : lb.by_observed) : [];
  const sig = JSON.stringify([d.id, state.rankBy, entries, state.trialId, entries.map((e) => byId.get(e.trial_id)?.artifacts)]);
  once("leaderboard", sig, () => {
    document.querySelectorAll("#rank-toggle button").forEach((b) => b.classList.toggle("on", b.dataset.rank === state.rankBy));
    const rows = entries.map((e) => {
      const t = byId.get(e.trial_id) || { id: e.trial_id, artifacts: [] };
      return el(
        "tr",
        { class: e.trial_id === state.trialId ? "selected" : null, "data-trial-id": e.trial_id, onclick: () => selectTrial(e.trial_id) },
        el("td", { title: `rank ${e.rank}` }, e.number),
        el("td", { class: "design" }, fmtDesign(e.design)),
        el("td", { class: "num" }, fmt(e.j), e.j_sem != null ? el("span", { class: "muted" }, ` ± ${fmt(e.j_sem, 2)}`) : null),
        el("td", { class: "num" }, e.predicted_j != null ? `${fmt(e.predicted_j)}` : "–", e.predicted_std != null ? el("span", { class: "muted" }, ` ± ${fmt(e.predicted_std, 2)}`) : null),
        el(
          "td",
          { class: "num", title: "the trained policy on commands of its training distribution: linear error (m/s), yaw-rate error (rad/s), falls" },
          e.tracking ? `${fmt(e.tracking.lin_vel_error, 3)} / ${fmt(e.tracking.yaw_rate_error, 3)} / ${fmt(100 * e.tracking.fall_rate, 1)} %` : "–",
        ),
        el("td", { class: "fidelity" }, e.fidelity || "–"),
        el("td", {}, artifactLinks(t)),
      );
    });
    document.querySelector("#leaderboard tbody").replaceChildren(...rows);
    const note = [];
    if (!entries.length) note.push("No completed trial yet.");
    if (lb && lb.model_note) note.push(lb.model_note);
    document.getElementById("leaderboard-note").textContent = note.join(" ");
  });
  renderReplicated();
}

/** Designs with several runs (confirmation runs or enqueued replicates): J over the seeds. */
function renderReplicated() {
  const lb = state.leaderboard;
  const reps = (lb && lb.replicated) || [];
  const conf = lb && lb.confirmation;
  once("replicated", JSON.stringify([reps, conf]), () => {
    document.getElementById("replicated-box").hidden = !reps.length && !conf;
    const rows = reps.map((r) =>
      el(
        "tr",
        {},
        el("td", { class: "design", title: `trials ${r.trial_numbers.join(", ")}` }, fmtDesign(r.design)),
        el("td", { class: "num" }, r.trial_numbers.length),
        el("td", { class: "num" }, fmt(r.mean_j), el("span", { class: "muted" }, ` [${fmt(r.ci_low, 2)}, ${fmt(r.ci_high, 2)}]`)),
        el("td", { class: "num" }, fmt(r.seed_std, 3)),
        el("td", { class: "num" }, r.predicted_j != null ? fmt(r.predicted_j) : "–"),
        el(
          "td",
          { class: "num" },
          r.tracking ? `${fmt(r.tracking.lin_vel_error, 3)} / ${fmt(r.tracking.yaw_rate_error, 3)} / ${fmt(100 * r.tracking.fall_rate, 1)} %` : "–",
        ),
      ),
    );
    document.querySelector("#replicated tbody").replaceChildren(...rows);
    document.getElementById("confirmation-note").textContent = conf
      ? `Confirmation phase: the GP's top ${conf.designs.length} design(s), ${conf.seeds} more seed(s) each (trials ${conf.trial_ids.join(", ")}).`
      : "";
  });
}

/** The known metrics.jsonl fields (crates/trainer IterationMetrics) in three small plots. */
const CURVE_PANELS = [
  { title: "mean reward", series: [["mean_reward", "mean reward"]] },
  { title: "J and CoT", series: [["j", "J (window)"], ["cot", "CoT (iteration)"]] },
  { title: "fall rate", series: [["fall_rate", "fall rate"]] },
];

function renderCurves(d) {
  const withMetrics = state.trials.filter((t) => artifactOf(t, "metrics"));
  const trial = withMetrics.find((t) => t.id === state.trialId);
  const m = trial && artifactOf(trial, "metrics");
  const rows = m ? state.metrics.get(m.sha256) : null;
  once("curves", JSON.stringify([d.id, withMetrics.map((t) => t.id), state.trialId, m && m.sha256, rows ? rows.length : -1]), () => {
    const sel = document.getElementById("curve-trial");
    sel.replaceChildren(...withMetrics.map((t) => el("option", { value: t.id, selected: t.id === state.trialId }, `trial ${t.number}${t.j != null ? ` · J ${fmt(t.j)}` : ""}`)));
    sel.hidden = !withMetrics.length;
    sel.onchange = () => selectTrial(Number(sel.value));
    if (!trial) {
      replace("curves", empty("No trial has uploaded a metrics file yet."));
      return;
    }
    if (!rows) {
      replace("curves", empty("loading metrics…"));
      return;
    }
    if (rows.error) {
      replace("curves", empty(`Could not load the metrics file of trial ${trial.number}: ${rows.error}`));
      return;
    }
    const out = [el("div", { class: "muted" }, `trial ${trial.number} at ${fmtDesign(trial.design)} · ${rows.length} PPO iterations (x axis) · `, artifactLinks(trial))];
    let drawn = 0;
    for (const panel of CURVE_PANELS) {
      const series = panel.series.filter(([k]) => rows.some((r) => Number.isFinite(r[k])));
      if (!series.length) continue;
      out.push(curvePanel(rows, panel.title, series));
      drawn++;
    }
    if (!drawn) {
      const fields = [...new Set(rows.flatMap((r) => Object.keys(r)))].join(", ");
      out.push(empty(`This metrics file has no training curves (fields: ${fields || "none"}).`));
    }
    replace("curves", out);
  });
}

function curvePanel(rows, title, series) {
  const iters = rows.map((r, i) => (Number.isFinite(r.iteration) ? r.iteration : i));
  const all = series.flatMap(([k]) => rows.map((r) => r[k]));
  const f = frame({ width: 520, height: 116, x: extent(iters, 0), y: extent(all, 0.08), xlabel: "", ylabel: "", integerX: true, margin: { l: 48, t: 18, b: 18 } });
  series.forEach(([k], i) => {
    const ys = rows.map((r) => (Number.isFinite(r[k]) ? r[k] : NaN));
    f.plot.append(svg("path", { class: "curve", d: linePath(iters, ys, f.sx, f.sy), style: `stroke:${CURVE_COLORS[i]}`, "data-role": "curve", "data-series": k, "data-count": ys.filter(Number.isFinite).length }));
  });
  f.root.append(svg("text", { class: "title", x: f.m.l, y: 12 }, title));
  const g = svg("g", { class: "legend" });
  let x = f.m.l + f.W;
  series.slice().reverse().forEach(([, label], ri) => {
    const i = series.length - 1 - ri;
    x -= label.length * 6 + 24;
    g.append(svg("line", { x1: x, x2: x + 14, y1: 9, y2: 9, style: `stroke:${CURVE_COLORS[i]};stroke-width:2` }), svg("text", { x: x + 18, y: 12 }, label));
  });
  f.root.append(g);
  f.root.setAttribute("data-plot", `curve-${series[0][0]}`);
  return f.root;
}

function renderTrials(d) {
  const list = state.trials.slice().sort((a, b) => b.number - a.number);
  const sig = JSON.stringify([d.id, state.trialId, list.map((t) => [t.id, t.state, t.j, t.attempts, t.attempt_iterations, t.worker, t.progress, t.artifacts.length])]);
  once("trials", sig, () => {
    document.getElementById("trial-count").textContent = `${list.length} trials, newest first`;
    const rows = list.map((t) => {
      const prog = t.progress || {};
      const frac = Number.isFinite(prog.iteration) && Number.isFinite(prog.total) && prog.total > 0 ? prog.iteration / prog.total : null;
      const who = t.state === "running"
        ? [t.worker || "", frac != null ? el("span", { class: "progress" }, el("div", { class: "bar" }, el("span", { style: `width:${(100 * frac).toFixed(0)}%` }))) : null, frac != null ? el("span", { class: "muted" }, ` ${prog.iteration}/${prog.total}`) : null]
        : t.error
          ? el("span", { class: "muted", title: t.error }, t.error.length > 40 ? `${t.error.slice(0, 40)}…` : t.error)
          : el("span", { class: "muted" }, t.worker || "");
      return el(
        "tr",
        { class: t.id === state.trialId ? "selected" : null, "data-trial-id": t.id, "data-state": t.state, onclick: () => selectTrial(t.id) },
        el("td", {}, t.number),
        el("td", {}, badge(t.state)),
        el("td", { class: "muted" }, t.source),
        el("td", { class: "design" }, fmtDesign(t.design)),
        el("td", { class: "num" }, fmt(t.j)),
        el(
          "td",
          { class: "num", title: (t.attempt_iterations || []).map((a) => `attempt ${a.attempt}: iterations ${a.from_iteration}-${a.to_iteration}`).join("\n") || null },
          t.attempts,
          (t.attempt_iterations || []).length > 1 ? el("span", { class: "muted" }, ` (${t.attempt_iterations.map((a) => `${a.from_iteration}-${a.to_iteration}`).join(", ")})`) : null,
        ),
        el("td", {}, who),
        el("td", {}, artifactLinks(t)),
      );
    });
    document.querySelector("#trials tbody").replaceChildren(...rows);
  });
}

function renderEvents(d) {
  const last = state.events.slice(-14).reverse();
  once("events", JSON.stringify([d.id, last.map((e) => e.id)]), () => {
    document.getElementById("events-card").hidden = !last.length;
    document.getElementById("events").replaceChildren(
      ...last.map((e) =>
        el(
          "li",
          { "data-event-id": e.id },
          el("span", { class: "when" }, new Date(e.at_ms).toLocaleTimeString([], { hour12: false })),
          el("span", { class: `kind ${e.kind}` }, e.kind.replace(/_/g, " ")),
          el("span", {}, ""),
          // long floats of designs shortened for reading (the title keeps them whole)
          el("span", { class: "msg", title: e.message }, e.message.replace(/-?\d+\.\d{4,}(e-?\d+)?/g, (m) => fmt(Number(m), 3))),
        ),
      ),
    );
  });
}

// ------------------------------------------------------------------ artifacts

async function openArtifact(trial, a) {
  try {
    if (a.kind === "replay") {
      const html = await api(a.url, "text");
      // An opaque-origin sandbox: the replay's scripts run, but cannot reach this page's
      // storage (the token) or the API with its credentials.
      showViewer(`replay · trial ${trial.number}`, el("iframe", { sandbox: "allow-scripts", srcdoc: html, title: "replay", "data-role": "replay-frame" }));
    } else if (a.kind === "dircot") {
      const blob = await api(a.url, "blob");
      const url = URL.createObjectURL(new Blob([blob], { type: "image/svg+xml" }));
      // An <img> never runs scripts inside the SVG.
      showViewer(`directional CoT · trial ${trial.number}`, el("img", { src: url, alt: "directional cost of transport" }), () => URL.revokeObjectURL(url));
    } else {
      const blob = await api(a.url, "blob");
      const url = URL.createObjectURL(blob);
      const ext = a.kind === "metrics" ? ".jsonl" : a.kind === "checkpoint" ? ((await blob.slice(0, 1).text()) === "{" ? ".json" : ".safetensors") : "";
      const link = el("a", { href: url, download: `trial-${trial.number}-${a.kind === "checkpoint" ? "policy" : a.kind}${ext}` });
      document.body.append(link);
      link.click();
      link.remove();
      setTimeout(() => URL.revokeObjectURL(url), 10000);
    }
  } catch (e) {
    state.error = `download of ${a.kind}: ${e.message}`;
    renderStatus();
  }
}

/** `#...&open=KIND` on the page's URL: open that file of the shown trial, once. */
function openRequested() {
  const kind = state.open;
  if (!kind) return;
  state.open = null;
  const t = state.trials.find((x) => x.id === state.trialId);
  const a = t && artifactOf(t, kind);
  if (a) openArtifact(t, a);
}

let viewerCleanup = null;

function showViewer(title, content, cleanup) {
  closeViewer();
  document.getElementById("viewer-title").textContent = title;
  replace("viewer-body", content);
  document.getElementById("viewer").hidden = false;
  viewerCleanup = cleanup || null;
}

function closeViewer() {
  document.getElementById("viewer").hidden = true;
  replace("viewer-body");
  if (viewerCleanup) viewerCleanup();
  viewerCleanup = null;
}

// ------------------------------------------------------------------ start

function start() {
  initToken();
  readHash();
  document.getElementById("token-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    state.token = document.getElementById("token").value.trim();
    if (state.token) localStorage.setItem(TOKEN_KEY, state.token);
    else localStorage.removeItem(TOKEN_KEY);
    state.rendered.clear();
    refresh();
  });
  document.getElementById("token-clear").addEventListener("click", () => {
    document.getElementById("token").value = "";
    state.token = "";
    localStorage.removeItem(TOKEN_KEY);
    refresh();
  });
  document.querySelectorAll("#rank-toggle button").forEach((b) =>
    b.addEventListener("click", () => {
      state.rankBy = b.dataset.rank;
      render();
    }),
  );
  document.getElementById("viewer-close").addEventListener("click", closeViewer);
  document.getElementById("viewer").addEventListener("click", (ev) => {
    if (ev.target.id === "viewer") closeViewer();
  });
  document.addEventListener("keydown", (ev) => {
    if (ev.key === "Escape") closeViewer();
  });
  window.addEventListener("hashchange", () => {
    const before = state.studyId;
    readHash();
    if (state.studyId !== before) {
      const id = state.studyId;
      state.studyId = before;
      if (id != null) selectStudy(id);
    } else {
      refresh();
    }
  });
  refresh();
}

start();
