// patopt web page: plain JavaScript over the REST API (/api/v1), no build step.
"use strict";

const API = "/api/v1";
const $ = (sel) => document.querySelector(sel);
const esc = (s) => String(s ?? "").replace(/[&<>"']/g, (c) =>
  ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[c]));
const fmt = (v, d = 4) =>
  typeof v === "number" ? (Number.isInteger(v) ? String(v) : v.toFixed(d)) : (v ?? "-");
let timers = [];

// -- the API -----------------------------------------------------------------------------
async function api(path, opts = {}) {
  const headers = Object.assign({}, opts.headers || {});
  const token = localStorage.getItem("patopt_token");
  if (token) headers["Authorization"] = "Bearer " + token;
  if (opts.json !== undefined) {
    headers["Content-Type"] = "application/json";
    opts.body = JSON.stringify(opts.json);
  }
  const resp = await fetch(API + path, { method: opts.method || "GET", headers, body: opts.body });
  if (resp.status === 401) $("#tokenbar").hidden = false;
  const type = resp.headers.get("content-type") || "";
  const data = type.includes("json") ? await resp.json() : await resp.text();
  if (!resp.ok) {
    const err = new Error(typeof data === "object" && data ? data.detail : String(data));
    err.status = resp.status;
    throw err;
  }
  return data;
}

// a result file as a URL the browser can show (fetched with the token when there is one)
async function fileURL(id, name) {
  const token = localStorage.getItem("patopt_token");
  const url = `${API}/jobs/${id}/files/${encodeURIComponent(name)}`;
  if (!token) return url;
  const resp = await fetch(url, { headers: { Authorization: "Bearer " + token } });
  return URL.createObjectURL(await resp.blob());
}

function readFile(file, binary = false) {
  return new Promise((resolve, reject) => {
    const r = new FileReader();
    r.onerror = () => reject(r.error);
    if (binary) {
      r.onload = () => resolve({ base64: r.result.split(",", 2)[1] || "" });
      r.readAsDataURL(file);
    } else {
      r.onload = () => resolve(r.result);
      r.readAsText(file);
    }
  });
}

// -- tabs --------------------------------------------------------------------------------
function route() {
  timers.forEach(clearInterval);
  timers = [];
  const hash = location.hash.replace(/^#/, "") || "sequence";
  const [tab, arg] = hash.split("/");
  document.querySelectorAll(".tab").forEach((s) => (s.hidden = true));
  document.querySelectorAll("nav a").forEach((a) =>
    a.classList.toggle("active", a.dataset.tab === (tab === "job" ? "jobs" : tab)));
  const section = $("#tab-" + tab) || $("#tab-sequence");
  section.hidden = false;
  if (tab === "jobs") showJobs();
  if (tab === "job" && arg) showJob(arg, $("#job-view"));
}

// -- Jobs --------------------------------------------------------------------------------
function statusBadge(s) { return `<span class="status st-${esc(s)}">${esc(s)}</span>`; }
function progressCell(j) {
  const f = j.progress && j.progress.fraction;
  if (j.status === "running") {
    const eta = j.progress.eta_seconds, phase = j.progress.phase;
    const pct = f != null ? Math.min(100, Math.floor(100 * f)) : null;
    return `<progress max="1" value="${f == null ? "" : Math.min(f, 1)}"></progress> <span class="pct">${pct != null ? pct + " %" : ""}</span>` +
      (phase ? ` <small class="phase">${esc(phase)}</small>` : "") +
      (eta != null ? ` <small class="eta" title="${j.progress.eta_kind === "at_most" ? "the search may converge sooner" : "estimate"}">ETA ${j.progress.eta_kind === "at_most" ? "at most " : ""}${fmtSeconds(eta)}</small>` : "");
  }
  if (j.partial) return "partial";
  return j.status === "succeeded" ? "100 %" : "";
}

function fmtSeconds(s) {
  s = Math.max(0, Math.round(s));
  return s < 90 ? `${s} s` : s < 5400 ? `${Math.round(s / 60)} min` : `${(s / 3600).toFixed(1)} h`;
}

// the job's input file names: the config and the uploads (their own names)
function inputsText(j) {
  const inp = j.inputs || {};
  const files = Object.values(inp.files || {});
  return [inp.config || (inp.files ? "uploaded config" : ""), ...files].filter(Boolean).join(", ");
}

const PAGE = 50;
let jobsOffset = 0;

async function showJobs() {
  timers.forEach(clearInterval);
  timers = [];
  const load = async () => {
    const q = new URLSearchParams({ limit: PAGE, offset: jobsOffset });
    if ($("#jobs-command").value) q.set("command", $("#jobs-command").value);
    if ($("#jobs-status").value) q.set("status", $("#jobs-status").value);
    if ($("#jobs-q").value.trim()) q.set("q", $("#jobs-q").value.trim());
    try {
      const data = await api("/jobs?" + q);
      $("#jobs-body").innerHTML = data.jobs.map((j) =>
        `<tr data-id="${esc(j.id)}"><td><a href="#job/${esc(j.id)}">${esc(j.id.slice(0, 8))}</a></td>
         <td class="label">${esc(j.label || "")}</td><td>${esc(j.command)}</td>
         <td class="inputs">${esc(inputsText(j))}</td><td>${statusBadge(j.status)}</td><td>${progressCell(j)}</td>
         <td>${new Date(j.created_at * 1000).toLocaleString()}</td></tr>`).join("") ||
        `<tr><td colspan="7">no jobs</td></tr>`;
      const last = data.offset + data.jobs.length;
      $("#jobs-page").textContent = data.total ? `${data.offset + 1}-${last} of ${data.total}` : "";
      $("#jobs-prev").disabled = data.offset === 0;
      $("#jobs-next").disabled = data.next_offset == null;
    } catch (e) { $("#jobs-body").innerHTML = `<tr><td colspan="7" class="error">${esc(e.message)}</td></tr>`; }
  };
  await load();
  timers.push(setInterval(load, 2000));
}

async function showJob(id, el, onDone) {
  let shown = null;
  const load = async () => {
    let job;
    try { job = await api(`/jobs/${id}`); } catch (e) {
      el.innerHTML = `<p class="error">${esc(e.message)}</p>`; return true;
    }
    const finished = !["queued", "running"].includes(job.status);
    const key = job.status + ":" + (finished ? "" : JSON.stringify(job.progress));
    if (key === shown) return finished;
    shown = key;
    const lines = (job.progress.lines || []).join("\n");
    let html = `<h1 class="noprint">${esc(job.command)} job <small>${esc(job.id.slice(0, 8))}</small>
        ${job.label ? `<span class="joblabel">${esc(job.label)}</span>` : ""} ${statusBadge(job.status)}</h1>
      <div class="noprint">${inputsText(job) ? `<p class="inputs">Inputs: ${esc(inputsText(job))}</p>` : ""}
      ${progressCell(job)} ${job.error ? `<p class="error">${esc(job.error)}</p>` : ""}
      <p>
        ${["queued", "running"].includes(job.status) ? `<button data-act="cancel">Cancel</button>` : ""}
        ${["interrupted", "cancelled"].includes(job.status) ? `<button data-act="resubmit">Resubmit</button>` : ""}
        ${job.status !== "running" ? `<button data-act="delete" class="danger">Delete</button>` : ""}
        <a class="loglink" data-log href="#">Log</a>
      </p>
      ${lines ? `<pre class="lines">${esc(lines)}</pre>` : ""}</div>
      <div class="resultview"></div>`;
    el.innerHTML = html;
    const log = el.querySelector("a[data-log]");
    if (log) log.onclick = async (ev) => {
      ev.preventDefault();
      const text = await api(`/jobs/${id}/log`);
      const w = window.open("", "_blank");
      if (w) { w.document.body.innerHTML = `<pre>${esc(text || "(empty log)")}</pre>`; }
    };
    el.querySelectorAll("button[data-act]").forEach((b) => b.onclick = async () => {
      const act = b.dataset.act;
      try {
        if (act === "delete") { await api(`/jobs/${id}`, { method: "DELETE" }); location.hash = "#jobs"; return; }
        await api(`/jobs/${id}/${act}`, { method: "POST" });
        shown = null; load();
      } catch (e) { alert(e.message); }
    });
    if (finished) {
      const res = await api(`/jobs/${id}/results`);
      await renderResult(job, res, el.querySelector(".resultview"));
      if (onDone) onDone(job);
    }
    return finished;
  };
  if (!(await load())) {
    const t = setInterval(async () => { if (await load()) clearInterval(t); }, 1000);
    timers.push(t);
  }
}

async function renderResult(job, res, el) {
  let html = "";
  if (job.command === "sequence" && res.result) html += sequenceView(job, res.result);
  else if (res.result) html += summaryTable(job.command, res.result);
  const pngs = res.files.filter((f) => f.name.endsWith(".png"));
  html += `<div class="plots grid2">${pngs.map((f) => `<figure><img data-name="${esc(f.name)}" alt="${esc(f.name)}"><figcaption>${esc(f.name)}</figcaption></figure>`).join("")}</div>`;
  html += `<h2 class="noprint">Downloads</h2><div class="downloads">${res.files.map((f) =>
    `<a data-dl="${esc(f.name)}" href="#">${esc(f.name)} <small>(${f.bytes} B)</small></a>`).join("")}</div>`;
  if (res.result) html += `<details class="noprint"><summary>Result (JSON)</summary><pre class="lines">${esc(JSON.stringify(res.result, null, 2))}</pre></details>`;
  el.innerHTML = html;
  for (const img of el.querySelectorAll("img[data-name]")) img.src = await fileURL(job.id, img.dataset.name);
  el.querySelectorAll("a[data-dl]").forEach((a) => a.onclick = async (ev) => {
    ev.preventDefault();
    const link = document.createElement("a");
    link.href = await fileURL(job.id, a.dataset.dl);
    link.download = a.dataset.dl.split("/").pop();
    document.body.appendChild(link); link.click(); link.remove();
  });
  const print = el.querySelector("button.print");
  if (print) print.onclick = () => window.print();
}

function rowsTable(rows, maxRows = 60) {
  if (!rows || !rows.length) return "";
  // per-blade columns (d_0, d_1, ...) are in the downloads, not on the page
  const cols = Object.keys(rows[0]).filter((c) =>
    (typeof rows[0][c] !== "object" || rows[0][c] === null) && !/^d_\d+$/.test(c));
  return `<div class="scroll"><table><thead><tr>${cols.map((c) => `<th>${esc(c)}</th>`).join("")}</tr></thead><tbody>` +
    rows.slice(0, maxRows).map((r) => `<tr>${cols.map((c) => `<td class="${typeof r[c] === "number" ? "num" : ""}">${esc(fmt(r[c]))}</td>`).join("")}</tr>`).join("") +
    `</tbody></table></div>` + (rows.length > maxRows ? `<p>${rows.length - maxRows} more rows in the downloads</p>` : "");
}

function summaryTable(command, r) {
  if (command === "evaluate" && r.patterns) {
    return `<h2>Amplification factor per engine order</h2>` + rowsTable(r.patterns.map((p) =>
      Object.assign({ pattern: p.name }, ...r.engine_orders.map((e) => ({ [`AF ${e}EO`]: p.amplification[String(e)] })))));
  }
  if (command === "pareto" && r.front) return `<h2>Pareto front</h2>` + rowsTable(r.front);
  if (command === "mc" && r.summary) return `<h2>Monte-Carlo summary</h2>` + rowsTable(r.summary);
  if (command === "study" && r.patterns) return `<h2>Study</h2>` + rowsTable(r.patterns);
  if (command === "run" && r.objective !== undefined) {
    return `<h2>Best pattern</h2><table><tbody>
      <tr><th>family</th><td>${esc(r.family)}</td></tr><tr><th>description</th><td>${esc(r.description)}</td></tr>
      <tr><th>objective</th><td class="num">${fmt(r.objective)}</td></tr>
      <tr><th>blade types</th><td class="num">${esc(r.blade_types)}</td></tr>
      <tr><th>trials</th><td class="num">${esc(r.n_trials)}</td></tr>
      ${Object.entries(r.nominal_amplification || {}).map(([e, v]) => `<tr><th>nominal AF ${esc(e)}EO</th><td class="num">${fmt(v)}</td></tr>`).join("")}
      </tbody></table>`;
  }
  return "";
}

// -- Sequence ----------------------------------------------------------------------------
let bladeTable = null; // the uploaded blade CSV: {header, rows}

function parseCSV(text) {
  const lines = text.split(/\r?\n/).filter((l) => l.trim() && !l.trim().startsWith("#"));
  const split = (l) => l.split(",").map((s) => s.trim());
  const header = split(lines[0] || "");
  return { header, rows: lines.slice(1).map(split) };
}

function baselineObjective(b) {
  if (b == null) return null;
  if (typeof b === "number") return b;
  return typeof b.objective === "number" ? b.objective : null;
}

function gain(base, best) {
  return base && best != null ? 100 * (1 - best / base) : null;
}

// The slot convention (the same in sequence.csv/.json/.md/.png): slots 1..N, slot 1 at
// the reference mark at the top (12 o'clock), counted clockwise viewed from the front of
// the engine (looking aft).
const CONVENTION = "Slot 1 is at the reference mark (top, 12 o'clock); slots count clockwise viewed from the front of the engine (looking aft).";

// the slots of a result: `slots` when the job gives them, else from `order` (index + 1)
function slotsOf(r) {
  const order = r.order || [];
  const n = order.length;
  if (Array.isArray(r.slots) && r.slots.length === n && r.slots.every((s) => Number.isInteger(s.slot))) {
    return r.slots.map((s) => ({ slot: s.slot, serial: s.serial, deviation: s.deviation,
      moment_weight: s.moment_weight, angle_deg: s.angle_deg ?? 360 * (s.slot - 1) / n }));
  }
  const devs = r.deviations || [], weights = r.moment_weights || [];
  return order.map((serial, i) => ({ slot: i + 1, serial, deviation: devs[i], moment_weight: weights[i],
    angle_deg: 360 * i / n }));
}

// a point at `angle` degrees clockwise from the top, `r` from the centre c
function polar(c, r, angle) {
  const a = angle * Math.PI / 180;
  return [c + r * Math.sin(a), c - r * Math.cos(a)];
}

function polarSVG(slots, values, r) {
  const n = slots.length, size = 600, c = size / 2, R = 180;
  const finite = values.filter((v) => typeof v === "number" && isFinite(v));
  const lo = Math.min(...finite), hi = Math.max(...finite);
  const rad = (v) => (typeof v === "number" && isFinite(v) && hi > lo ? R * (0.55 + 0.45 * (v - lo) / (hi - lo)) : R * 0.8);
  const font = n > 48 ? 10 : 13;
  let pts = [], marks = "";
  slots.forEach((s, i) => {
    const [x, y] = polar(c, rad(values[i]), s.angle_deg);
    pts.push(`${x.toFixed(1)},${y.toFixed(1)}`);
    const [nx, ny] = polar(c, R + 16, s.angle_deg);
    const [sx, sy] = polar(c, R + 34, s.angle_deg);
    const sin = Math.sin(s.angle_deg * Math.PI / 180);
    const anchor = Math.abs(sin) < 0.2 ? "middle" : sin > 0 ? "start" : "end";
    marks += `<circle cx="${x.toFixed(1)}" cy="${y.toFixed(1)}" r="4.5" fill="#0b5cad"/>` +
      `<text class="slotno" data-slot="${s.slot}" x="${nx.toFixed(1)}" y="${ny.toFixed(1)}" font-size="${font - 1}" font-weight="700" text-anchor="middle" dominant-baseline="middle">${s.slot}</text>` +
      `<text class="serial" x="${sx.toFixed(1)}" y="${sy.toFixed(1)}" font-size="${font}" text-anchor="${anchor}" dominant-baseline="middle">${esc(s.serial)}</text>`;
  });
  // the reference mark and the direction of counting
  const [tx, ty] = polar(c, R + 62, 0);
  const ref = `<path d="M ${c - 8} ${c - R - 2 - 14} L ${c + 8} ${c - R - 2 - 14} L ${c} ${c - R - 2} Z" fill="#b42318"/>` +
    `<text x="${tx}" y="${ty - 4}" font-size="12" fill="#b42318" text-anchor="middle">reference mark (slot 1)</text>`;
  const [a0x, a0y] = polar(c, R - 22, 8), [a1x, a1y] = polar(c, R - 22, 28);
  const dir = `<path d="M ${a0x.toFixed(1)} ${a0y.toFixed(1)} A ${R - 22} ${R - 22} 0 0 1 ${a1x.toFixed(1)} ${a1y.toFixed(1)}" fill="none" stroke="#5b6470" stroke-width="1.5" marker-end="url(#arrow)"/>` +
    `<text x="${c}" y="${size - 12}" font-size="12" fill="#5b6470" text-anchor="middle">clockwise, viewed from the front (looking aft)</text>`;
  // the residual unbalance vector (against the limit circle when there is a limit)
  let unb = "";
  const U = r.unbalance, lim = r.balance_limit, unit = esc(r.moment_weight_unit || "");
  if (typeof U === "number" && isFinite(U)) {
    const ang = ((r.unbalance_angle_deg ?? 0) % 360 + 360) % 360;
    const len = lim ? Math.min(1.2, U / lim) * 0.5 * R : (U > 0 ? 0.45 * R : 0);
    const [ux, uy] = polar(c, len, ang);
    unb = (lim ? `<circle cx="${c}" cy="${c}" r="${0.5 * R}" fill="none" stroke="#a15c00" stroke-dasharray="4 3"/>` +
      `<text x="${c}" y="${c + 0.5 * R + 14}" font-size="11" fill="#a15c00" text-anchor="middle">limit ${fmt(lim, 3)} ${unit}</text>` : "") +
      (len > 0 ? `<line id="seq-unbalance" x1="${c}" y1="${c}" x2="${ux.toFixed(1)}" y2="${uy.toFixed(1)}" stroke="#b42318" stroke-width="2.5" marker-end="url(#arrowu)"/>` : "") +
      `<text x="${c}" y="${c - 8}" font-size="13" font-weight="700" fill="#b42318" text-anchor="middle">|U| = ${fmt(U, 3)} ${unit}</text>` +
      `<text x="${c}" y="${c + 10}" font-size="12" fill="#b42318" text-anchor="middle">at ${ang.toFixed(0)}° from slot 1, clockwise</text>`;
  }
  return `<svg class="polar" id="seq-polar" viewBox="0 0 ${size} ${size}" role="img" aria-label="slot map: ${esc(CONVENTION)}">
    <defs><marker id="arrow" viewBox="0 0 10 10" refX="8" refY="5" markerWidth="6" markerHeight="6" orient="auto-start-reverse"><path d="M 0 0 L 10 5 L 0 10 z" fill="#5b6470"/></marker>
    <marker id="arrowu" viewBox="0 0 10 10" refX="8" refY="5" markerWidth="5" markerHeight="5" orient="auto-start-reverse"><path d="M 0 0 L 10 5 L 0 10 z" fill="#b42318"/></marker></defs>
    <circle cx="${c}" cy="${c}" r="${R}" fill="none" stroke="#d5dae0"/>
    <circle cx="${c}" cy="${c}" r="${R * 0.55}" fill="none" stroke="#eef1f4"/>
    <polygon points="${pts.join(" ")}" fill="rgba(11,92,173,.08)" stroke="#0b5cad"/>
    ${ref}${dir}${marks}${unb}</svg>`;
}

function sheetHead(job, r, slots) {
  const inp = job.inputs || {};
  const files = inp.files || {};
  const when = job.finished_at || job.created_at;
  return `<div class="sheet-head"><h1>Blade build sheet${job.label ? " - " + esc(job.label) : ""}</h1>
      <table class="meta"><tbody>
        <tr><th>Disc / engine</th><td id="sheet-label">${esc(job.label || "____________")}</td>
            <th>Job</th><td>${esc(job.id)}</td></tr>
        <tr><th>Computed</th><td id="sheet-time">${when ? new Date(when * 1000).toLocaleString() : "-"}</td>
            <th>Slots</th><td>${slots.length}</td></tr>
        <tr><th>Config</th><td id="sheet-config">${esc(inp.config || (r.config ? r.config.split("/").pop() : "uploaded config"))}</td>
            <th>Blade file</th><td id="sheet-blades">${esc(files["blades.csv"] || r.blades || "-")}</td></tr>
      </tbody></table>
      <p>${esc(CONVENTION)}</p>
      <p>Fitted by: ____________ &nbsp; Checked by: ____________ &nbsp; Date: ____________</p></div>`;
}

// the 80 % rule: a searched order not better than balance-only with 80 % probability is
// labelled, and the sheet is the balance-only order (sequence.json recommended/validation)
function labelView(r) {
  const v = r.validation || {};
  if (r.recommended !== "balance_only" && v.better_than_balance_only !== false) return "";
  return `<p class="partial" id="seq-not-better"><b>${esc(v.label || "not better than balance-only")}</b>. ` +
    `The sheet below is the balance-only order.</p>`;
}

const pct = (x, d = 0) => (typeof x === "number" ? (100 * x).toFixed(d) + " %" : "-");
const ci = (c, scale = 1, d = 4) => (c ? `${(scale * c[0]).toFixed(d)} to ${(scale * c[1]).toFixed(d)}` : "-");

// how the order was found: proven optimal (every feasible order evaluated) or a search
function methodView(r) {
  const ex = r.exact;
  if (!ex) return "";
  if (r.optimal && ex.method === "pruned enumeration") return `<p id="seq-method"><b>Proven optimal</b>: every one of the ${esc(ex.n_feasible)} distinct orders within the limit was bounded, and the ${esc(ex.n_evaluated)} whose bound could beat the best were evaluated (the worst is not proven).</p>`;
  if (r.optimal) return `<p id="seq-method"><b>Proven optimal</b>: every one of the ${esc(ex.n_feasible)} distinct orders within the limit was evaluated.</p>`;
  return `<p id="seq-method">Search result (not proven optimal; no bound on the gap): ${esc(ex.n_distinct)} distinct orders${ex.n_feasible == null ? "" : ", " + esc(ex.n_feasible) + " within the limit"}.</p>`;
}

// out of sample: the orders re-scored on fresh draws the search never saw
function validationView(r) {
  const v = r.validation;
  if (!v) return "";
  const row = (name, f, id) => `<tr id="${id}"><th>${esc(name)}</th><td class="num">${f ? fmt(f.mean) : "-"}</td><td>${f ? ci(f.ci95) : "-"}</td></tr>`;
  const pb = v.p_beats_balance_only, pr = v.p_beats_random_median;
  const ins = ((r.baselines || {}).random || {}).percentile;
  return `<h2>Out of sample</h2>
    <p>${esc(v.n_sets)} fresh sets of ${esc(v.n_draws)} draws of the measurement error (frequency uncertainty ±${fmt(100 * v.frequency_uncertainty, 2)} %), never seen by the search; ${esc(v.n_random)} of the random balanced orders.</p>
    <table id="seq-validation"><thead><tr><th>order</th><th class="num">objective on fresh draws (mean)</th><th>95 % interval</th></tr></thead><tbody>
      ${row(r.searched ? "searched (not recommended)" : "recommended", v.recommended, "val-recommended")}
      ${row("balance only", v.balance_only, "val-balance")}
      ${row("random median", v.random_median, "val-random")}
    </tbody></table>
    <ul>
      <li id="val-p-balance">P(searched order beats balance-only on the true disc) <b>${pct(pb.p)}</b> (95 % interval ${pct(pb.ci95[0])} to ${pct(pb.ci95[1])}; needs ${pct(v.threshold)})</li>
      ${pr ? `<li id="val-p-random">P(beats the median random balanced order) <b>${pct(pr.p)}</b> (95 % interval ${pct(pr.ci95[0])} to ${pct(pr.ci95[1])})</li>` : ""}
      ${v.percentile ? `<li id="val-percentile">percentile among random balanced orders: ${fmt(v.percentile.mean, 1)} on fresh draws, ${fmt(ins, 1)} in sample</li>` : ""}
    </ul>`;
}

// why this order: the gain in plain words, the slots that matter most, the nearest pattern
function whyView(r) {
  const w = r.why;
  if (!w) return "";
  const v = r.validation;
  let gainText = "";
  if (v) {
    const g = v.gain_vs_balance_only, pb = v.p_beats_balance_only;
    const size = g.mean >= 0 ? `<b>${fmt(100 * g.mean, 1)} % lower</b> objective than balancing alone`
      : `<b>${fmt(-100 * g.mean, 1)} % higher (worse)</b> objective than balancing alone`;
    gainText = `<p id="why-gain">Expected gain over balancing alone: the searched order has a ${size} on fresh draws (95 % interval of the gain ${ci(g.ci95, 100, 1)} %); on ${pct(pb.p)} of the possible true discs it responds less than the balance-only order (${v.better_than_balance_only ? "enough" : "not enough"}: the rule asks for ${pct(v.threshold)}).</p>`;
  }
  const top = (w.top_slots || []).map((t) => `<tr><td class="num">${esc(t.slot)}</td><td>${esc(t.serial)}</td><td class="num">${(t.sensitivity >= 0 ? "+" : "") + t.sensitivity.toPrecision(3)}</td></tr>`).join("");
  const near = w.nearest_pattern;
  return `<h2>Why this order</h2>${gainText}
    <p>The blades that matter most (the objective's sensitivity to each slot's deviation, per unit deviation):</p>
    <table id="why-top"><thead><tr><th class="num">slot</th><th>serial</th><th class="num">sensitivity</th></tr></thead><tbody>${top}</tbody></table>
    ${near ? `<p id="why-pattern">The arranged deviations resemble the <b>${esc(near.name)}</b> pattern most (correlation ${(near.correlation >= 0 ? "+" : "") + near.correlation.toFixed(2)}): a sanity check against the intentional-mistuning patterns.</p>` : ""}`;
}

function sequenceView(job, r) {
  const slots = slotsOf(r);
  const asListed = baselineObjective(r.baselines && r.baselines.as_listed);
  const balOnly = baselineObjective(r.baselines && r.baselines.balance_only);
  const rnd = (r.baselines && r.baselines.random) || {};
  const hasDev = slots.some((s) => typeof s.deviation === "number");
  const hasW = slots.some((s) => typeof s.moment_weight === "number");
  const extra = bladeTable && !hasDev ? bladeTable.header.slice(1) : [];
  const bySerial = {};
  if (bladeTable) bladeTable.rows.forEach((row) => (bySerial[row[0]] = row.slice(1)));
  const unit = r.moment_weight_unit ? " (" + esc(r.moment_weight_unit) + ")" : "";
  const rows = slots.map((s) => `<tr data-slot="${s.slot}"><td class="num slot">${s.slot}</td><td class="serial">${esc(s.serial)}</td>` +
    (hasDev ? `<td class="num">${fmt(100 * s.deviation, 3)}</td>` : "") +
    (hasW ? `<td class="num">${fmt(s.moment_weight, 1)}</td>` : "") +
    (extra.length ? (bySerial[s.serial] || []).map((v) => `<td class="num">${esc(v)}</td>`).join("") : "") +
    `<td class="sign"></td></tr>`).join("");
  const head = `<th class="num">Slot</th><th>Serial</th>` +
    (hasDev ? `<th class="num">Deviation %</th>` : "") +
    (hasW ? `<th class="num">Moment weight${unit}</th>` : "") +
    extra.map((h) => `<th class="num">${esc(h)}</th>`).join("") + `<th>Fitted ✓</th>`;
  const values = hasDev ? slots.map((s) => s.deviation) : slots.map((s) => parseFloat((bySerial[s.serial] || [])[0]));
  const ga = gain(asListed, r.objective), gb = gain(balOnly, r.objective);
  const nom = Object.entries(r.nominal_amplification || {}).map(([e, v]) => `${esc(e)}EO ${fmt(v, 3)}`).join(", ");
  const partial = job.partial || r.complete === false;
  return sheetHead(job, r, slots) +
    (r.balance_limit == null ? `<p class="partial" id="seq-nolimit"><b>No balance limit</b>: this order was not kept within any unbalance limit (|U| = ${fmt(r.unbalance, 3)} ${esc(r.moment_weight_unit || "")}); use a config with a [sequence] balance_limit before fitting.</p>` : "") +
    labelView(r) +
    (partial ? `<p class="partial" id="seq-partial"><b>Partial result</b>: the job was ${esc(job.status)} before the search finished; this is the best balanced order found so far. Rerun it for the full search before fitting.</p>` : "") +
    `<h2>Slot order</h2>
    <p class="convention">${esc(CONVENTION)}</p>
    <div class="seq-grid">
      <div class="scroll"><table id="seq-table"><thead><tr>${head}</tr></thead><tbody>${rows}</tbody></table></div>
      <div class="seq-map">${polarSVG(slots, values, r)}</div>
    </div>
    <h2>Figures</h2>
    <div class="gains">
      <div class="gain">objective<b>${fmt(r.objective)}</b><small>${esc(r.objective_name || "")}</small></div>
      <div class="gain">gain over as-listed<b>${ga == null ? "-" : ga.toFixed(1) + " %"}</b><small>as listed ${fmt(asListed)}</small></div>
      <div class="gain">gain over balance-only<b>${gb == null ? "-" : gb.toFixed(1) + " %"}</b><small>balance only ${fmt(balOnly)}</small></div>
      <div class="gain">unbalance |U|<b>${fmt(r.unbalance, 3)} <small>${esc(r.moment_weight_unit || "")}</small></b><small>at ${fmt(r.unbalance_angle_deg, 0)}° from slot 1 · limit ${r.balance_limit == null ? "NONE" : fmt(r.balance_limit, 3) + " " + esc(r.moment_weight_unit || "")}</small></div>
      ${rnd.p50 !== undefined ? `<div class="gain">random orders (median)<b>${fmt(rnd.p50)}</b><small>${r.searched ? "searched order " : ""}better than ${fmt(100 - (rnd.percentile ?? 0), 0)} % of ${esc(rnd.n)} (in sample)</small></div>` : ""}
    </div>
    <p>Nominal AF: ${nom}</p>
    ${methodView(r)}
    ${r.worst ? `<p>Worst balanced order: objective ${fmt(baselineObjective(r.worst))}</p>` : ""}
    ${validationView(r)}
    ${whyView(r)}
    <p class="noprint"><button class="print primary">Print build sheet</button></p>`;
}

// one Idempotency-Key per submitted form: a double click (or a retry) sends the same key
// and the server answers the same job; a changed input makes a new key
const submitKeys = {};
function newKey() {
  return (crypto.randomUUID ? crypto.randomUUID() : Date.now().toString(36) + Math.random().toString(36).slice(2));
}
function keyFor(form) { return (submitKeys[form] = submitKeys[form] || newKey()); }
function resetKey(form) { delete submitKeys[form]; }

let seqDetails = {}; // config name -> {sequence: {balance_limit, moment_weight_unit}, n_blades}
function showSeqLimit() {
  const d = seqDetails[$("#seq-config").value];
  const s = d && d.sequence;
  $("#seq-limit").innerHTML = s ? `Balance limit <b>${fmt(s.balance_limit, 3)} ${esc(s.moment_weight_unit)}</b>` +
    `; moment weights in the blade list must be in ${esc(s.moment_weight_unit)}` +
    (d.n_blades ? `; ${d.n_blades} blades` : "") : "";
}

async function sequenceSubmit(ev) {
  ev.preventDefault();
  const err = $("#seq-error");
  const button = $("#seq-form button[type=submit]");
  if (button.disabled) return;
  button.disabled = true;
  err.hidden = true;
  $("#seq-result").innerHTML = "";
  try {
    const blades = $("#seq-blades").files[0];
    if (!blades) throw new Error("choose the blade CSV");
    const files = { "blades.csv": await readFile(blades) };
    const file_names = { "blades.csv": blades.name };
    bladeTable = parseCSV(files["blades.csv"]);
    const spares = $("#seq-spares").files[0];
    if (spares) { files["spares.csv"] = await readFile(spares); file_names["spares.csv"] = spares.name; }
    const name = $("#seq-config").value;
    if (!name) throw new Error("no sequencing config (with a [sequence] balance_limit) on the server");
    const options = $("#seq-worst").checked ? { worst: true } : {};
    const label = $("#seq-label").value.trim() || null;
    const { id } = await api("/jobs", {
      method: "POST", headers: { "Idempotency-Key": keyFor("seq") },
      json: { command: "sequence", server_config: name, files, options, label, file_names },
    });
    resetKey("seq");
    $("#seq-status").innerHTML = `<p>Job <a href="#job/${id}">${id.slice(0, 8)}</a> submitted.</p>`;
    showJob(id, $("#seq-result"));
  } catch (e) {
    err.textContent = e.message;
    err.hidden = false;
  } finally {
    button.disabled = false;
  }
}

// -- Submit ------------------------------------------------------------------------------
let loaded = null; // the server config last loaded into the editor: {name, text}
// where in the TOML text a message "[section] key: ..." points (0-based line or -1)
function locateKey(text, detail) {
  const m = /^\[([^\]]+)\](?:\s+([A-Za-z0-9_]+))?/.exec(detail || "");
  if (!m) return -1;
  const section = m[1].trim(), key = m[2];
  const lines = text.split("\n");
  let current = "", headerLine = -1;
  for (let i = 0; i < lines.length; i++) {
    const h = /^\s*\[\[?\s*([^\]]+?)\s*\]\]?\s*(#.*)?$/.exec(lines[i]);
    if (h) { current = h[1]; if (current === section && headerLine < 0) headerLine = i; continue; }
    if ((current === section || current.startsWith(section + ".")) && key &&
        new RegExp("^\\s*" + key + "\\s*=").test(lines[i])) return i;
  }
  return headerLine;
}

function showSubmitError(text, detail) {
  const at = locateKey(text, detail);
  const box = $("#sub-error");
  if (at < 0 || !text) { box.innerHTML = `<p class="error" id="sub-error-msg">${esc(detail)}</p>`; return; }
  const lines = text.split("\n");
  box.innerHTML = `<p class="error" id="sub-error-msg">${esc(detail)}</p><ol class="listing">` + lines.map((l, i) =>
    i === at ? `<li class="bad" id="sub-error-line">${esc(l)}<span class="keyerror">&uarr; ${esc(detail)}</span></li>` : `<li>${esc(l)}</li>`).join("") + `</ol>`;
  document.getElementById("sub-error-line").scrollIntoView({ block: "center" });
}

async function submitJob(ev) {
  ev.preventDefault();
  $("#sub-error").innerHTML = "";
  const text = $("#sub-config").value;
  let options;
  try { options = JSON.parse($("#sub-options").value || "{}"); } catch (e) {
    showSubmitError("", "options: not valid JSON: " + e.message); return;
  }
  const files = {};
  for (const f of $("#sub-files").files) files[f.name] = await readFile(f, /\.(npy|bin)$/i.test(f.name));
  // a server config, unchanged, goes by name (it may name files next to it on the server)
  const source = loaded && loaded.text === text ? { server_config: loaded.name } : { config: text };
  try {
    const { id } = await api("/jobs", { method: "POST", headers: { "Idempotency-Key": keyFor("sub") },
      json: Object.assign({ command: $("#sub-command").value, files, options }, source) });
    resetKey("sub");
    location.hash = "#job/" + id;
  } catch (e) { showSubmitError(text, e.message); }
}

// -- start -------------------------------------------------------------------------------
async function init() {
  $("#token-save").onclick = () => {
    localStorage.setItem("patopt_token", $("#token").value.trim());
    $("#tokenbar").hidden = true;
    init();
  };
  try {
    const [{ commands }, { configs }, seq] = await Promise.all([
      api("/commands"), api("/configs"), api("/configs?command=sequence")]);
    $("#sub-command").innerHTML = commands.map((c) => `<option>${esc(c)}</option>`).join("");
    $("#jobs-command").innerHTML = `<option value="">all</option>` + commands.map((c) => `<option>${esc(c)}</option>`).join("");
    $("#sub-config-server").innerHTML = `<option value="">-</option>` + configs.map((c) => `<option>${esc(c)}</option>`).join("");
    // only configs a sequence job can run: a [sequence] section with a balance limit
    seqDetails = Object.fromEntries(seq.details.map((d) => [d.name, d]));
    $("#seq-config").innerHTML = seq.configs.map((c) => {
      const s = seqDetails[c].sequence;
      return `<option value="${esc(c)}">${esc(c)} (limit ${fmt(s.balance_limit, 3)} ${esc(s.moment_weight_unit)})</option>`;
    }).join("");
    showSeqLimit();
  } catch (e) { /* the token bar is shown on 401 */ }
  route();
}

window.addEventListener("hashchange", route);
$("#seq-form").addEventListener("submit", sequenceSubmit);
$("#sub-form").addEventListener("submit", submitJob);
const firstPage = () => { jobsOffset = 0; showJobs(); };
$("#jobs-command").addEventListener("change", firstPage);
$("#jobs-status").addEventListener("change", firstPage);
$("#jobs-q").addEventListener("input", firstPage);
$("#jobs-prev").onclick = () => { jobsOffset = Math.max(0, jobsOffset - PAGE); showJobs(); };
$("#jobs-next").onclick = () => { jobsOffset += PAGE; showJobs(); };
$("#seq-config").addEventListener("change", showSeqLimit);
// a changed input is a new request: a new Idempotency-Key
$("#seq-form").addEventListener("change", () => resetKey("seq"));
$("#sub-form").addEventListener("change", () => resetKey("sub"));
$("#jobs-resubmit").onclick = async () => {
  const { ids } = await api("/jobs/resubmit", { method: "POST" });
  alert(`${ids.length} job(s) requeued`);
};
$("#sub-config-file").addEventListener("change", async (ev) => {
  if (ev.target.files[0]) $("#sub-config").value = await readFile(ev.target.files[0]);
});
$("#sub-config-server").addEventListener("change", async (ev) => {
  if (!ev.target.value) return;
  const text = await api(`/configs/${encodeURIComponent(ev.target.value)}`);
  $("#sub-config").value = text;
  loaded = { name: ev.target.value, text };
});
init();
