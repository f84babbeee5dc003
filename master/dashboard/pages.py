"""The dashboard's two pages, whole: HTML with its style and a small script inline (no file
fetched from anywhere but this server). The script asks the server for the state every
second and redraws the numbers; the figures are SVG images the server draws, fetched again
when the run moved on (at most every few seconds)."""

from __future__ import annotations

import html

STYLE = """
body { font-family: system-ui, sans-serif; margin: 1.2em auto; max-width: 74em; color: #222;
       padding: 0 1em; }
h1 { font-size: 1.3em; margin: 0.2em 0; }
h2 { font-size: 1.05em; margin: 1.2em 0 0.4em; }
a { color: #1f5fa8; }
table { border-collapse: collapse; }
td, th { padding: 0.15em 0.8em 0.15em 0; text-align: left; vertical-align: top; }
th { font-weight: 600; border-bottom: 1px solid #bbb; }
td.num, th.num { text-align: right; }
td.name { white-space: nowrap; }
.badge { display: inline-block; padding: 0.05em 0.6em; border-radius: 0.8em; background: #ddd;
         font-size: 0.9em; }
.running { background: #cde8c8; } .done { background: #d4e2f4; }
.interrupted, .unfinished { background: #f3e2b8; } .failed { background: #f2c4c0; }
.barbox { width: 22em; height: 0.9em; background: #eee; display: inline-block;
          vertical-align: middle; margin-right: 0.6em; }
.bar { display: block; height: 100%; background: #4a7fc1; width: 0; }
.muted { color: #777; font-size: 0.9em; }
.grid { display: grid; grid-template-columns: repeat(auto-fit, minmax(34em, 1fr)); gap: 1em; }
figure { margin: 0; } figure img { width: 100%; height: auto; border: 1px solid #eee; }
#conn { color: #a33; }
"""

HEAD = """<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<link rel="icon" href="data:,">
<title>{title}</title><style>{style}</style></head><body>
"""

#: what both pages' scripts use: cells, and asking the server again and again
COMMON_SCRIPT = """<script>
"use strict";
const $ = (id) => document.getElementById(id);
function cell(row, text, cls) {
  const td = row.insertCell(); td.textContent = text; if (cls) td.className = cls; return td;
}
async function poll(url, show, every_ms) {
  try {
    const answer = await fetch(url, {cache: "no-store"});
    if (!answer.ok) throw new Error("HTTP " + answer.status);
    show(await answer.json());
    $("conn").textContent = "";
  } catch (err) {
    $("conn").textContent = "(no answer from the dashboard: " + err.message + ")";
  }
  setTimeout(() => poll(url, show, every_ms), every_ms);
}
</script>
"""

RUN_BODY = """
<p class="muted">{back}evo dashboard of <code>{path}</code>
 <span id="conn"></span></p>
<h1>{title} <span id="status" class="badge">…</span></h1>
<p><span class="barbox"><span id="bar" class="bar"></span></span><span id="budget">…</span></p>
<table><tbody id="panel"></tbody></table>
<p class="muted">evaluations <b id="evaluations">0</b> · hypervolume
 <b id="hypervolume">-</b> · last event <span id="age">-</span></p>
<div class="grid">
 <section><h2>Steps saved so far, against no stopping (ws0bs0)</h2>
  <table><thead><tr><th>stopping</th><th class="num">saved</th><th></th></tr></thead>
  <tbody id="saved"></tbody></table></section>
 <section><h2>Workers (throughput over the last minute of the run's clock)</h2>
  <table><thead><tr><th>worker</th><th class="num">evaluations</th><th class="num">eval/s</th>
  <th class="num">steps/s</th><th class="num">last result</th></tr></thead>
  <tbody id="workers"></tbody></table>
  <p class="muted" id="alive"></p></section>
</div>
<div class="grid">
 <figure><h2>Environments conquered against steps</h2>
  <img id="plot-conquered" data-src="plots/conquered.svg" alt="conquered against steps"></figure>
 <figure><h2>The front in objective space</h2>
  <img id="plot-front" data-src="plots/front.svg" alt="the front in objective space"></figure>
 <figure><h2>Hypervolume over time</h2>
  <img id="plot-hypervolume" data-src="plots/hypervolume.svg" alt="hypervolume"></figure>
</div>
{common}<script>
"use strict";
const PLOT_EVERY_MS = 3000;  // a figure is fetched again at most this often
const plotted = {};  // figure -> [the version shown, when it was fetched]
function fill(id, rows, make) {
  const body = $(id); body.replaceChildren();
  for (const r of rows) make(body.insertRow(), r);
}
function pct(v) { return v === null || v === undefined ? "-" : v.toFixed(1) + "%"; }
function show(s) {
  $("status").textContent = s.status; $("status").className = "badge " + s.status;
  $("budget").textContent = s.budget.text;
  $("bar").style.width = (100 * (s.budget.fraction || 0)).toFixed(1) + "%";
  $("evaluations").textContent = s.evaluations;
  $("hypervolume").textContent = s.hypervolume === null ? "-" : s.hypervolume.toPrecision(4);
  $("age").textContent = s.last_event_s_ago === null ? "-"
    : s.last_event_s_ago.toFixed(0) + " s ago";
  fill("panel", s.rows, (tr, r) => { cell(tr, r[0]).style.fontWeight = 600; cell(tr, r[1]); });
  fill("saved", Object.entries(s.saved), (tr, [k, v]) => {
    cell(tr, k); cell(tr, pct(v), "num");
    const box = document.createElement("span"); box.className = "barbox";
    const bar = document.createElement("span"); bar.className = "bar";
    bar.style.width = Math.max(0, Math.min(100, v || 0)).toFixed(1) + "%";
    box.appendChild(bar); tr.insertCell().appendChild(box);
  });
  fill("workers", s.workers, (tr, w) => {
    cell(tr, w.worker); cell(tr, w.evaluations, "num");
    cell(tr, w.evaluations_per_s.toFixed(2), "num"); cell(tr, w.steps_per_s.toFixed(0), "num");
    cell(tr, w.last_result_s_ago.toFixed(0) + " s ago", "num");
  });
  $("alive").textContent = s.workers_alive === null ? "serial run: no remote workers"
    : s.workers_alive + " workers alive";
  const now = Date.now();
  for (const [kind, version] of Object.entries(s.figures)) {
    const img = $("plot-" + kind), last = plotted[kind];
    if (img && (!last || (last[0] !== version && now - last[1] >= PLOT_EVERY_MS))) {
      img.src = img.dataset.src + "?v=" + version;
      plotted[kind] = [version, now];
    }
  }
}
poll("state.json", show, 1000);
</script></body></html>
"""

CAMPAIGN_BODY = """
<p class="muted">evo dashboard of the campaign <code>{path}</code> <span id="conn"></span></p>
<h1>Campaign {title} <span id="alive" class="badge">…</span></h1>
<p id="counts"></p>
<table><thead><tr><th>run</th><th>task</th><th>preset</th><th class="num">seed</th>
<th>stopping</th><th>set</th><th>status</th><th class="num">evaluations</th>
<th class="num">steps</th><th class="num">saved (ws1bs1)</th><th>success</th></tr></thead>
<tbody id="runs"></tbody></table>
{common}<script>
"use strict";
function value(v) { return v === null || v === undefined ? "-" : String(v); }
function show(c) {
  $("alive").textContent = c.alive ? "running" : "not running";
  $("alive").className = "badge " + (c.alive ? "running" : "done");
  $("counts").textContent = Object.entries(c.counts).map(([k, n]) => k + " " + n).join(", ");
  const body = $("runs"); body.replaceChildren();
  for (const r of c.runs) {
    const tr = body.insertRow();
    const name = tr.insertCell(); name.className = "name";
    if (r.started) {
      const a = document.createElement("a"); a.href = "runs/" + encodeURIComponent(r.name) + "/";
      a.textContent = r.name; name.appendChild(a);
    } else { name.textContent = r.name; }
    cell(tr, r.task); cell(tr, r.preset); cell(tr, value(r.seed), "num"); cell(tr, r.stopping);
    cell(tr, r.set);
    const st = cell(tr, r.status); st.className = "badge " + r.status;
    cell(tr, value(r.evaluations), "num"); cell(tr, value(r.steps_simulated), "num");
    cell(tr, r.saved === null ? "-" : r.saved.toFixed(1) + "%", "num");
    cell(tr, value(r.success));
  }
}
poll("campaign.json", show, 2000);
</script></body></html>
"""


def _head(title: str) -> str:
    return HEAD.format(title=html.escape(title), style=STYLE)


def run_page(title: str, path: str, in_campaign: bool) -> str:
    back = '<a href="../../">← the campaign</a> · ' if in_campaign else ""
    body = RUN_BODY.replace("{back}", back).replace("{path}", html.escape(path))
    body = body.replace("{common}", COMMON_SCRIPT)
    return _head(title) + body.replace("{title}", html.escape(title))


def campaign_page(name: str, path: str) -> str:
    body = CAMPAIGN_BODY.replace("{path}", html.escape(path)).replace("{title}", html.escape(name))
    body = body.replace("{common}", COMMON_SCRIPT)
    return _head(f"campaign {name}") + body


def message_page(text: str) -> str:
    return _head("evo dashboard") + f"<p>{html.escape(text)}</p></body></html>"
