"""watch.html: the page ``pincal watch`` serves, updating itself from watch.json.

A static page: its script fetches watch.json (beside it, on the same 127.0.0.1 server) every
half second and redraws the counts, the predicted error at the task poses against the target,
each image's residual (a bad one named with why), what is still seen weakly, and the next poses
to take; no reload, no library. It shows ``enough`` once the target is reached.
"""

from __future__ import annotations

from pathlib import Path

PAGE = """<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>pincal watch</title>
<style>
body{font-family:sans-serif;max-width:1100px;margin:auto}
table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #bbb;padding:2px 6px;
font-size:13px;text-align:right}.bad{background:#ffebee}#enough{display:none;background:#e8f5e9;
padding:8px;border-radius:6px}#status{color:#555}
</style></head><body>
<h1>pincal watch: <span id="robot"></span></h1>
<p id="status">waiting for watch.json ...</p>
<div id="enough"><h2>Enough: the target is reached</h2><p id="enough_text"></p></div>
<h2>Images</h2>
<p><span id="images">0</span> listed, <span id="used">0</span> used by the fit, RMS residual
<span id="rms_px">-</span> px</p>
<h2>Predicted error at the task poses</h2>
<p id="predicted">-</p>
<h2>Named at once</h2>
<table id="rejected"><thead><tr><th>image</th><th>why</th></tr></thead><tbody></tbody></table>
<h2>Seen weakly, or not at all</h2>
<ul id="weak"></ul>
<h2>Next poses to take</h2>
<p id="next_note"></p>
<table id="next"><thead></thead><tbody></tbody></table>
<h2>Per image</h2>
<table id="per_image"><thead><tr><th>image</th><th>RMS [px]</th><th>status</th></tr></thead>
<tbody></tbody></table>
<script>
function cell(row, text, cls) {
  var td = document.createElement('td'); td.textContent = text;
  if (cls) { td.className = cls; } row.appendChild(td); return td;
}
function fill(id, rows, make) {
  var body = document.querySelector('#' + id + ' tbody');
  while (body.firstChild) { body.removeChild(body.firstChild); }
  rows.forEach(function (r) { var tr = document.createElement('tr'); make(tr, r);
                              body.appendChild(tr); });
}
function f(v, n) { return (v === null || v === undefined) ? '-' : Number(v).toFixed(n); }
function draw(w) {
  document.getElementById('robot').textContent = w.robot || '';
  document.getElementById('status').textContent = 'updated ' +
    new Date(w.updated * 1000).toLocaleTimeString() + ' (' + w.state + ')';
  document.getElementById('images').textContent = w.images;
  document.getElementById('used').textContent = w.used;
  document.getElementById('rms_px').textContent = f(w.rms_px, 4);
  var p = w.predicted || {};
  document.getElementById('predicted').textContent = (p.task_rms_mm === null ||
      p.task_rms_mm === undefined) ? (w.accuracy_text || 'no task given') :
    'tool RMS ' + f(p.task_rms_mm, 4) + ' mm, max ' + f(p.task_max_mm, 4) + ' mm; target ' +
    f(p.goal_mm, 4) + ' mm' + (w.enough ? ' (reached)' : '');
  fill('rejected', w.rejected || [], function (tr, r) {
    cell(tr, r.image); cell(tr, r.reason, 'bad'); });
  var ul = document.getElementById('weak');
  while (ul.firstChild) { ul.removeChild(ul.firstChild); }
  (w.weak || []).forEach(function (t) { var li = document.createElement('li');
                                         li.textContent = t; ul.appendChild(li); });
  var nxt = w.next_poses || [];
  document.getElementById('next_note').textContent = w.next_note || '';
  var head = document.querySelector('#next thead');
  while (head.firstChild) { head.removeChild(head.firstChild); }
  if (nxt.length) {
    var tr = document.createElement('tr');
    ['pose'].concat(Object.keys(nxt[0].joints)).concat(['predicted [mm]']).forEach(
      function (h) { var th = document.createElement('th'); th.textContent = h;
                     tr.appendChild(th); });
    head.appendChild(tr);
  }
  fill('next', nxt, function (tr, r) {
    cell(tr, r.image); Object.keys(r.joints).forEach(function (k) {
      cell(tr, f(r.joints[k], 4)); }); cell(tr, f(r.predicted_mm, 4)); });
  fill('per_image', w.per_image || [], function (tr, r) {
    cell(tr, r.image); cell(tr, f(r.rms_px, 4)); cell(tr, r.status,
                                                     r.status === 'used' ? '' : 'bad'); });
  var e = document.getElementById('enough');
  e.style.display = w.enough ? 'block' : 'none';
  document.getElementById('enough_text').textContent = w.enough_text || '';
  document.body.setAttribute('data-images', w.images);
  document.body.setAttribute('data-enough', w.enough ? 'yes' : 'no');
}
function poll() {
  fetch('watch.json?t=' + Date.now()).then(function (r) { return r.json(); })
    .then(draw).catch(function () {}).finally(function () { setTimeout(poll, 500); });
}
poll();
</script></body></html>
"""


def write_live_page(path: Path) -> Path:
    """watch.html (the module docstring)."""
    Path(path).write_text(PAGE)
    return Path(path)
