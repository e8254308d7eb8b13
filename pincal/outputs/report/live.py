"""watch.html: the page ``pincal watch`` serves (at ``/`` and ``/watch.html``), updating itself
from watch.json.

A static page, no library: its script fetches watch.json (beside it, on the same 127.0.0.1
server) every half second and redraws, without a reload:

* the predicted error at the task poses (or, with no task, at the captured poses) against the
  number of images used, one point per fit, with the target as a dashed line (an SVG chart;
  the y axis is logarithmic once the figures span more than a factor of 10);
* the latest image, small (``latest.jpg``), with its detected corners drawn and each corner's
  residual (detected minus predicted) as a line ``latest.exaggeration`` times its length, the
  scale said under it;
* what is still seen weakly, as bars: each parameter's predicted std over the std worth
  estimating (the bar passes the line at 1 when it would be worth estimating);
* the next poses to take: the calibrated arm at them, seen from the front and from above
  (``next_sketch``), a link to the report's 3-D view with them drawn in (``next3d.html``), and
  their joint values;
* the images named at once (no board, a rejected reading, a row that is not one) and, folded,
  each image's residual.

It shows ``enough`` once the target is reached. ``data-*`` attributes on the body (images, used,
fits, corners, weak, next, sketch, enough) let a test read what the page drew.
"""

from __future__ import annotations

from pathlib import Path

PAGE = """<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>pincal watch</title>
<style>
body{font-family:system-ui,sans-serif;max-width:1200px;margin:auto;padding:0 12px;color:#222}
h1{font-size:22px;margin:12px 0 4px}h2{font-size:16px;margin:10px 0 6px}
.grid{display:grid;grid-template-columns:minmax(0,1fr) minmax(0,1fr);gap:14px}
.card{border:1px solid #ddd;border-radius:8px;padding:8px 10px;background:#fff;
overflow-x:auto}
.big{font-size:28px;font-weight:600}.muted{color:#666;font-size:13px}
table{border-collapse:collapse;margin:0.4em 0}td,th{border:1px solid #ccc;padding:2px 6px;
font-size:12px;text-align:right}.bad{background:#ffebee}
#enough{display:none;background:#e8f5e9;padding:8px 12px;border-radius:8px;
border:1px solid #66bb6a}#enough h2{margin:2px 0}
svg text{font-size:11px;fill:#444}
#shot{position:relative;display:inline-block}#shot img{display:block;max-width:100%}
#shot svg{position:absolute;left:0;top:0}
</style></head><body>
<h1>pincal watch: <span id="robot"></span></h1>
<p id="status" class="muted">waiting for watch.json ...</p>
<div id="enough"><h2>Enough: the target is reached</h2><p id="enough_text"></p></div>
<div class="grid">
 <div class="card"><h2>Predicted error [mm] against images used</h2>
  <div><span class="big" id="headline">-</span> <span class="muted" id="headline_what"></span></div>
  <svg id="chart" width="540" height="250" role="img" aria-label="predicted error"></svg>
  <p class="muted"><span id="images">0</span> images listed, <span id="used">0</span> used,
  RMS residual <span id="rms_px">-</span> px</p></div>
 <div class="card"><h2>Latest image: <span id="latest_name">-</span></h2>
  <div id="shot"><img id="latest_img" alt="the latest image"><svg id="overlay"></svg></div>
  <p class="muted" id="latest_scale"></p></div>
 <div class="card"><h2>Seen weakly</h2><svg id="weak_bars" width="540" height="40"></svg>
  <ul id="weak" class="muted"></ul></div>
 <div class="card"><h2>Next poses to take</h2><p id="next_note" class="muted"></p>
  <svg id="sketch" width="540" height="250" role="img" aria-label="the next poses"></svg>
  <p class="muted"><a id="next3d" target="_blank">the interactive 3-D view</a> (plotly, opens
  on its own)</p>
  <table id="next"><thead></thead><tbody></tbody></table></div>
</div>
<h2>Named at once</h2>
<table id="rejected"><thead><tr><th>image</th><th>why</th></tr></thead><tbody></tbody></table>
<details><summary>Per image</summary>
<table id="per_image"><thead><tr><th>image</th><th>RMS [px]</th><th>status</th></tr></thead>
<tbody></tbody></table></details>
<script>
var NS = 'http://www.w3.org/2000/svg';
function el(tag, attrs, parent, text) {
  var e = document.createElementNS(NS, tag);
  Object.keys(attrs).forEach(function (k) { e.setAttribute(k, attrs[k]); });
  if (text !== undefined) { e.textContent = text; }
  if (parent) { parent.appendChild(e); } return e;
}
function clear(n) { while (n.firstChild) { n.removeChild(n.firstChild); } }
function cell(row, text, cls) {
  var td = document.createElement('td'); td.textContent = text;
  if (cls) { td.className = cls; } row.appendChild(td); return td;
}
function fill(id, rows, make) {
  var body = document.querySelector('#' + id + ' tbody'); clear(body);
  rows.forEach(function (r) { var tr = document.createElement('tr'); make(tr, r);
                              body.appendChild(tr); });
}
function f(v, n) { return (v === null || v === undefined) ? '-' :
                   String(+Number(v).toPrecision(n)); }
function nice(v) {  // 1, 2 or 5 times a power of ten, at or above v
  var p = Math.pow(10, Math.floor(Math.log10(v))), m = v / p;
  return (m <= 1 ? 1 : m <= 2 ? 2 : m <= 5 ? 5 : 10) * p;
}
function chart(hist, goal) {
  var svg = document.getElementById('chart'); clear(svg);
  var W = 540, H = 250, L = 52, R = 12, T = 10, B = 34;
  var pts = hist.filter(function (h) { return h.mm !== null && h.mm > 0; });
  var ys = pts.map(function (h) { return h.mm; });
  if (goal) { ys.push(goal); }
  if (!pts.length) { el('text', {x: L, y: H / 2}, svg, 'no fit yet'); return 0; }
  var lo = Math.min.apply(null, ys), hi = Math.max.apply(null, ys);
  var log = hi / lo > 10, y0 = log ? Math.floor(Math.log10(lo)) : 0;
  var y1 = log ? Math.ceil(Math.log10(hi)) : hi * 1.1, ticks = [];
  if (log) {
    for (var e = y0; e <= y1; e++) { [1, 2, 5].forEach(function (m) {
      var v = m * Math.pow(10, e);
      if (Math.log10(v) <= y1 + 1e-9 && (y1 - y0 <= 3 || m === 1)) { ticks.push(v); } }); }
  } else {
    var step = nice(y1 / 4);
    y1 = Math.ceil(y1 / step) * step;
    for (var j = 0; j * step <= y1 + 1e-12; j++) { ticks.push(j * step); }
  }
  var xs = pts.map(function (h) { return h.images; });
  var x0 = Math.min.apply(null, xs), x1 = Math.max.apply(null, xs);
  if (x1 === x0) { x1 = x0 + 1; }
  function X(v) { return L + (v - x0) / (x1 - x0) * (W - L - R); }
  function Y(v) { var t = log ? Math.log10(v) : v;
                  return T + (1 - (t - y0) / (y1 - y0)) * (H - T - B); }
  el('line', {x1: L, y1: H - B, x2: W - R, y2: H - B, stroke: '#888'}, svg);
  el('line', {x1: L, y1: T, x2: L, y2: H - B, stroke: '#888'}, svg);
  ticks.forEach(function (v) {
    el('text', {x: L - 4, y: Y(v) + 4, 'text-anchor': 'end'}, svg, String(+v.toPrecision(2)));
    el('line', {x1: L, y1: Y(v), x2: W - R, y2: Y(v), stroke: '#eee'}, svg);
  });
  var xs_step = Math.max(1, nice((x1 - x0) / 5));
  for (var xv = Math.ceil(x0 / xs_step) * xs_step; xv <= x1; xv += xs_step) {
    el('text', {x: X(xv), y: H - B + 14, 'text-anchor': 'middle'}, svg, String(xv));
  }
  el('text', {x: (L + W) / 2, y: H - 4, 'text-anchor': 'middle'}, svg, 'images used');
  if (goal) {
    el('line', {x1: L, y1: Y(goal), x2: W - R, y2: Y(goal), stroke: '#2e7d32',
                'stroke-dasharray': '6 4', 'stroke-width': 2, 'class': 'target'}, svg);
    el('text', {x: W - R - 4, y: Y(goal) - 4, 'text-anchor': 'end', fill: '#2e7d32'}, svg,
       'target ' + f(goal, 3) + ' mm');
  }
  var d = pts.map(function (h, i) { return (i ? 'L' : 'M') + X(h.images) + ' ' + Y(h.mm); });
  el('path', {d: d.join(' '), fill: 'none', stroke: '#1565c0', 'stroke-width': 2}, svg);
  pts.forEach(function (h) { el('circle', {cx: X(h.images), cy: Y(h.mm), r: 3,
                                           fill: '#1565c0', 'class': 'fit'}, svg); });
  return pts.length;
}
function latest(w) {
  var a = w.latest, img = document.getElementById('latest_img');
  var svg = document.getElementById('overlay'); clear(svg);
  img.style.display = a ? 'block' : 'none';
  if (!a) { return 0; }
  document.getElementById('latest_name').textContent = a.image;
  var src = a.src + '?v=' + a.version;
  if (img.getAttribute('src') !== src) { img.setAttribute('src', src); }
  svg.setAttribute('width', a.width); svg.setAttribute('height', a.height);
  img.style.width = a.width + 'px';
  var s = a.scale, E = a.exaggeration, o = a.origin || [0, 0];
  a.corners.forEach(function (c) {
    var u = (c[0] - o[0] + 0.5) * s - 0.5, v = (c[1] - o[1] + 0.5) * s - 0.5;
    el('line', {x1: u, y1: v, x2: u + E * c[2] * s, y2: v + E * c[3] * s, stroke: '#e53935',
                'stroke-width': 1.5, 'class': 'residual'}, svg);
    el('circle', {cx: u, cy: v, r: 2, fill: 'none', stroke: '#43a047', 'class': 'corner'}, svg);
  });
  document.getElementById('latest_scale').textContent = a.corners.length +
    ' corners (green) and their residuals (red: from each detected corner towards where the ' +
    'fit puts it), drawn ' + E + ' times their length: a line 10 px long here is ' +
    f(10 / (E * s), 2) + ' px of the image; this image ' + f(a.rms_px, 3) + ' px RMS';
  return a.corners.length;
}
function bars(weak) {
  var svg = document.getElementById('weak_bars'); clear(svg);
  var H = 18, L = 170, W = 540, R = 110;
  svg.setAttribute('height', Math.max(1, weak.length) * H + 22);
  if (!weak.length) { el('text', {x: 0, y: 14}, svg, 'nothing: every parameter kept is seen');
                      return 0; }
  var top = Math.max(2, Math.max.apply(null, weak.map(function (b) { return b.ratio; })));
  var lg = Math.log10(top), one = L + (W - L - R) / (1 + lg);
  function X(r) { return L + (W - L - R) * (1 + Math.log10(Math.max(r, 0.1))) / (1 + lg); }
  weak.forEach(function (b, i) {
    var y = 4 + i * H;
    el('text', {x: L - 6, y: y + 12, 'text-anchor': 'end'}, svg, b.parameter);
    el('rect', {x: L, y: y, width: Math.max(1, X(b.ratio) - L), height: H - 5,
                fill: '#ffb74d', 'class': 'weak'}, svg);
    el('text', {x: X(b.ratio) + 4, y: y + 12}, svg, f(b.std, 2) + ' ' + b.unit);
  });
  var yb = weak.length * H + 4;
  el('line', {x1: one, y1: 0, x2: one, y2: yb, stroke: '#2e7d32', 'stroke-dasharray': '4 3'},
     svg);
  el('text', {x: one, y: yb + 14, 'text-anchor': 'middle', fill: '#2e7d32'}, svg,
     'worth estimating (std over that, log)');
  return weak.length;
}
function sketch(sk) {
  var svg = document.getElementById('sketch'); clear(svg);
  if (!sk) { el('text', {x: 0, y: 14}, svg, 'the next poses come once a fit stands and no ' +
                'image arrived for a moment'); return 0; }
  var all = [];
  sk.chains.forEach(function (c) { all = all.concat(c.points); });
  if (sk.sensor) { all.push(sk.sensor); }
  var W = 540, H = 250, P = 14, half = (W - 3 * P) / 2;
  var views = [[0, 2, 'front (x right, z up)'], [0, 1, 'top (x right, y up)']];
  var span = 1e-9;
  views.forEach(function (v) { [v[0], v[1]].forEach(function (a) {
    var vals = all.map(function (p) { return p[a]; });
    span = Math.max(span, Math.max.apply(null, vals) - Math.min.apply(null, vals)); }); });
  var k = Math.min(half, H - 2 * P - 16) / span, n = 0;
  views.forEach(function (v, i) {
    var a = v[0], b = v[1], ox = P + i * (half + P);
    var ua = all.map(function (p) { return p[a]; }), ub = all.map(function (p) { return p[b]; });
    var ca = (Math.max.apply(null, ua) + Math.min.apply(null, ua)) / 2;
    var cb = (Math.max.apply(null, ub) + Math.min.apply(null, ub)) / 2;
    function X(p) { return ox + half / 2 + (p[a] - ca) * k; }
    function Y(p) { return 16 + (H - 16) / 2 - (p[b] - cb) * k; }
    el('rect', {x: ox, y: 16, width: half, height: H - 20, fill: 'none', stroke: '#eee'}, svg);
    el('text', {x: ox + 4, y: 12}, svg, v[2]);
    sk.chains.slice().sort(function (c, d) { return d.next - c.next; }).forEach(function (c) {
      var d = c.points.map(function (p, j) { return (j ? 'L' : 'M') + X(p) + ' ' + Y(p); });
      el('path', {d: d.join(' '), fill: 'none',
                  stroke: c.next < 0 ? '#9e9e9e' : (c.next === 0 ? '#2e7d32' : '#a5d6a7'),
                  'stroke-width': c.next === 0 ? 4 : 2, 'class': 'chain'}, svg);
      n += 1;
    });
    if (sk.sensor) {
      el('rect', {x: X(sk.sensor) - 5, y: Y(sk.sensor) - 5, width: 10, height: 10,
                  fill: '#1565c0'}, svg);
    }
  });
  el('text', {x: P, y: H - 6}, svg, 'green: the next pose (bold), then the others; grey: ' +
     'the nearest captured pose' + (sk.sensor ? '; blue: the camera' : ''));
  return n / 2;
}
function draw(w) {
  document.getElementById('robot').textContent = w.robot || '';
  document.getElementById('status').textContent = 'updated ' +
    new Date(w.updated * 1000).toLocaleTimeString() + ' (' + w.state + ')' +
    (w.error ? ': ' + w.error : '');
  document.getElementById('images').textContent = w.images;
  document.getElementById('used').textContent = w.used;
  document.getElementById('rms_px').textContent = f(w.rms_px, 3);
  var p = w.predicted || {}, task = p.task_rms_mm !== null && p.task_rms_mm !== undefined;
  document.getElementById('headline').textContent = task ? f(p.task_rms_mm, 3) + ' mm' :
    (w.captured_rms_mm !== undefined && w.captured_rms_mm !== null ?
     f(w.captured_rms_mm, 3) + ' mm' : '-');
  document.getElementById('headline_what').textContent = task ?
    'predicted RMS at the task poses (1 sigma), target ' + f(p.goal_mm, 3) + ' mm' +
    (w.enough ? ', reached' : '') : (w.accuracy_text || 'no task given');
  var fits = chart(w.history || [], task ? p.goal_mm : null);
  var corners = latest(w);
  var nb = bars(w.weak_bars || []);
  var ul = document.getElementById('weak'); clear(ul);
  (w.weak || []).forEach(function (t) { var li = document.createElement('li');
                                         li.textContent = t; ul.appendChild(li); });
  fill('rejected', w.rejected || [], function (tr, r) {
    cell(tr, r.image); cell(tr, r.reason, 'bad'); });
  var nxt = w.next_poses || [];
  document.getElementById('next_note').textContent = w.next_note || '';
  var link = document.getElementById('next3d');
  if (w.next_view) { link.setAttribute('href', w.next_view); }
  link.parentNode.style.display = w.next_view ? 'block' : 'none';
  var drawn = sketch(w.next_sketch);
  var head = document.querySelector('#next thead'); clear(head);
  if (nxt.length) {
    var tr = document.createElement('tr');
    ['pose'].concat(Object.keys(nxt[0].joints)).concat(['predicted [mm]']).forEach(
      function (h) { var th = document.createElement('th'); th.textContent = h;
                     tr.appendChild(th); });
    head.appendChild(tr);
  }
  fill('next', nxt, function (tr, r) {
    cell(tr, r.image); Object.keys(r.joints).forEach(function (k) {
      cell(tr, f(r.joints[k], 4)); }); cell(tr, f(r.predicted_mm, 3)); });
  fill('per_image', w.per_image || [], function (tr, r) {
    cell(tr, r.image); cell(tr, f(r.rms_px, 3)); cell(tr, r.status,
                                                     r.status === 'used' ? '' : 'bad'); });
  var e = document.getElementById('enough');
  e.style.display = w.enough ? 'block' : 'none';
  document.getElementById('enough_text').textContent = w.enough_text || '';
  var b = document.body;
  b.setAttribute('data-images', w.images); b.setAttribute('data-used', w.used);
  b.setAttribute('data-fits', fits); b.setAttribute('data-corners', corners);
  b.setAttribute('data-weak', nb); b.setAttribute('data-next', nxt.length);
  b.setAttribute('data-sketch', drawn);
  b.setAttribute('data-enough', w.enough ? 'yes' : 'no');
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
