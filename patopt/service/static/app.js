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
    const eta = j.progress.eta_seconds;
    return `<progress max="1" value="${f ?? ""}"></progress> ${f != null ? Math.round(100 * f) + " %" : ""}` +
      (eta != null ? ` <small>ETA ${Math.round(eta)} s</small>` : "");
  }
  return j.status === "succeeded" ? "100 %" : "";
}

async function showJobs() {
  timers.forEach(clearInterval);
  timers = [];
  const load = async () => {
    const q = new URLSearchParams();
    if ($("#jobs-command").value) q.set("command", $("#jobs-command").value);
    if ($("#jobs-status").value) q.set("status", $("#jobs-status").value);
    try {
      const data = await api("/jobs?" + q);
      $("#jobs-body").innerHTML = data.jobs.map((j) =>
        `<tr data-id="${esc(j.id)}"><td><a href="#job/${esc(j.id)}">${esc(j.id.slice(0, 8))}</a></td>
         <td>${esc(j.command)}</td><td>${statusBadge(j.status)}</td><td>${progressCell(j)}</td>
         <td>${new Date(j.created_at * 1000).toLocaleString()}</td></tr>`).join("") ||
        `<tr><td colspan="5">no jobs</td></tr>`;
    } catch (e) { $("#jobs-body").innerHTML = `<tr><td colspan="5" class="error">${esc(e.message)}</td></tr>`; }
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
    let html = `<h1>${esc(job.command)} job <small>${esc(job.id.slice(0, 8))}</small> ${statusBadge(job.status)}</h1>
      <div class="noprint">${progressCell(job)} ${job.error ? `<p class="error">${esc(job.error)}</p>` : ""}
      <p>
        ${["queued", "running"].includes(job.status) ? `<button data-act="cancel">Cancel</button>` : ""}
        ${["interrupted", "cancelled"].includes(job.status) ? `<button data-act="resubmit">Resubmit</button>` : ""}
        ${job.status !== "running" ? `<button data-act="delete" class="danger">Delete</button>` : ""}
      </p>
      ${lines ? `<pre class="lines">${esc(lines)}</pre>` : ""}</div>
      <div class="resultview"></div>`;
    el.innerHTML = html;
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

function polarSVG(order, values, label) {
  const n = order.length, size = 520, c = size / 2, R = 165;
  const finite = values.filter((v) => typeof v === "number");
  const lo = Math.min(...finite), hi = Math.max(...finite);
  const rad = (v) => (typeof v === "number" && hi > lo ? R * (0.55 + 0.45 * (v - lo) / (hi - lo)) : R * 0.8);
  let pts = [], dots = "";
  order.forEach((serial, i) => {
    const a = -Math.PI / 2 + 2 * Math.PI * i / n;
    const r = rad(values[i]);
    const x = c + r * Math.cos(a), y = c + r * Math.sin(a);
    pts.push(`${x.toFixed(1)},${y.toFixed(1)}`);
    const lx = c + (R + 34) * Math.cos(a), ly = c + (R + 34) * Math.sin(a);
    dots += `<circle cx="${x.toFixed(1)}" cy="${y.toFixed(1)}" r="5" fill="#0b5cad"/>` +
      `<text x="${lx.toFixed(1)}" y="${ly.toFixed(1)}" font-size="10" text-anchor="middle" dominant-baseline="middle">${i + 1}: ${esc(serial)}</text>`;
  });
  return `<svg class="polar" id="seq-polar" viewBox="0 0 ${size} ${size}" role="img" aria-label="slot map">
    <circle cx="${c}" cy="${c}" r="${R}" fill="none" stroke="#d5dae0"/>
    <circle cx="${c}" cy="${c}" r="${R * 0.55}" fill="none" stroke="#eef1f4"/>
    <polygon points="${pts.join(" ")}" fill="rgba(11,92,173,.08)" stroke="#0b5cad"/>
    ${dots}<text x="${c}" y="${c}" text-anchor="middle" font-size="12" fill="#5b6470">${esc(label)}</text></svg>`;
}

function sequenceView(job, r) {
  const order = r.order || [];
  const asListed = baselineObjective(r.baselines && r.baselines.as_listed);
  const balOnly = baselineObjective(r.baselines && r.baselines.balance_only);
  const rnd = (r.baselines && r.baselines.random) || {};
  const extra = bladeTable ? bladeTable.header.slice(1) : [];
  const bySerial = {};
  if (bladeTable) bladeTable.rows.forEach((row) => (bySerial[row[0]] = row.slice(1)));
  const devs = r.deviations || [];
  const weights = r.moment_weights || [];
  const rows = order.map((s, i) => `<tr><td class="num">${i + 1}</td><td>${esc(s)}</td>` +
    (devs.length ? `<td class="num">${fmt(100 * devs[i], 3)}</td>` : "") +
    (weights.length ? `<td class="num">${fmt(weights[i], 1)}</td>` : "") +
    (!devs.length && bySerial[s] ? bySerial[s].map((v) => `<td class="num">${esc(v)}</td>`).join("") : "") +
    `<td class="sign"></td></tr>`).join("");
  const head = `<th class="num">Slot</th><th>Serial</th>` +
    (devs.length ? `<th class="num">Deviation %</th>` : "") +
    (weights.length ? `<th class="num">Moment weight${r.moment_weight_unit ? " (" + esc(r.moment_weight_unit) + ")" : ""}</th>` : "") +
    (!devs.length ? extra.map((h) => `<th class="num">${esc(h)}</th>`).join("") : "") + `<th>Fitted ✓</th>`;
  const values = devs.length ? devs : order.map((s) => parseFloat((bySerial[s] || [])[0]));
  const ga = gain(asListed, r.objective), gb = gain(balOnly, r.objective);
  const nom = Object.entries(r.nominal_amplification || {}).map(([e, v]) => `${esc(e)}EO ${fmt(v, 3)}`).join(", ");
  return `<div class="sheet-head"><h1>Blade build sheet</h1>
      <p>Job ${esc(job.id)} · ${new Date().toLocaleString()} · ${order.length} slots</p>
      <p>Disc serial: ____________ &nbsp; Fitted by: ____________ &nbsp; Checked by: ____________</p></div>
    <h2>Slot order</h2>
    <div class="grid2">
      <div><table id="seq-table"><thead><tr>${head}</tr></thead><tbody>${rows}</tbody></table></div>
      <div>${polarSVG(order, values, devs.length ? "deviation by slot" : "slot map")}</div>
    </div>
    <h2>Figures</h2>
    <div class="gains">
      <div class="gain">objective<b>${fmt(r.objective)}</b><small>${esc(r.objective_name || "")}</small></div>
      <div class="gain">gain over as-listed<b>${ga == null ? "-" : ga.toFixed(1) + " %"}</b><small>as listed ${fmt(asListed)}</small></div>
      <div class="gain">gain over balance-only<b>${gb == null ? "-" : gb.toFixed(1) + " %"}</b><small>balance only ${fmt(balOnly)}</small></div>
      <div class="gain">unbalance<b>${fmt(r.unbalance, 1)}</b><small>limit ${r.balance_limit == null ? "none" : fmt(r.balance_limit, 1)}</small></div>
      ${rnd.p50 !== undefined ? `<div class="gain">random orders (median)<b>${fmt(rnd.p50)}</b><small>better than ${fmt(100 - (rnd.percentile ?? 0), 0)} % of ${esc(rnd.n)}</small></div>` : ""}
    </div>
    <p>Nominal AF: ${nom}</p>
    ${r.worst ? `<p>Worst balanced order: objective ${fmt(baselineObjective(r.worst))}</p>` : ""}
    <p class="noprint"><button class="print primary">Print build sheet</button></p>`;
}

async function sequenceSubmit(ev) {
  ev.preventDefault();
  const err = $("#seq-error");
  err.hidden = true;
  $("#seq-result").innerHTML = "";
  try {
    const blades = $("#seq-blades").files[0];
    if (!blades) throw new Error("choose the blade CSV");
    const files = { "blades.csv": await readFile(blades) };
    bladeTable = parseCSV(files["blades.csv"]);
    const spares = $("#seq-spares").files[0];
    if (spares) files["spares.csv"] = await readFile(spares);
    const name = $("#seq-config").value;
    if (!name) throw new Error("no model config on the server");
    const options = $("#seq-worst").checked ? { worst: true } : {};
    const { id } = await api("/jobs", { method: "POST", json: { command: "sequence", server_config: name, files, options } });
    $("#seq-status").innerHTML = `<p>Job <a href="#job/${id}">${id.slice(0, 8)}</a> submitted.</p>`;
    showJob(id, $("#seq-result"));
  } catch (e) {
    err.textContent = e.message;
    err.hidden = false;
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
    const { id } = await api("/jobs", { method: "POST", json: Object.assign({ command: $("#sub-command").value, files, options }, source) });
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
    const [{ commands }, { configs }] = await Promise.all([api("/commands"), api("/configs")]);
    $("#sub-command").innerHTML = commands.map((c) => `<option>${esc(c)}</option>`).join("");
    $("#jobs-command").innerHTML = `<option value="">all</option>` + commands.map((c) => `<option>${esc(c)}</option>`).join("");
    $("#sub-config-server").innerHTML = `<option value="">-</option>` + configs.map((c) => `<option>${esc(c)}</option>`).join("");
    const seqConfigs = configs.filter((c) => c.startsWith("sequence")).concat(configs.filter((c) => !c.startsWith("sequence")));
    $("#seq-config").innerHTML = seqConfigs.map((c) => `<option>${esc(c)}</option>`).join("");
  } catch (e) { /* the token bar is shown on 401 */ }
  route();
}

window.addEventListener("hashchange", route);
$("#seq-form").addEventListener("submit", sequenceSubmit);
$("#sub-form").addEventListener("submit", submitJob);
$("#jobs-command").addEventListener("change", showJobs);
$("#jobs-status").addEventListener("change", showJobs);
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
