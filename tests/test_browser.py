"""report.html in a real browser (headless Chromium, installed by .ci/run): it renders, every
figure is drawn (plotly.js, in the page), every image loads, and the page logs no script
error."""

import re
import shutil
import subprocess

import matplotlib.image as mpimg
import pytest

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]

PROBE = """<script>
window.__errors = [];
window.addEventListener('error', function (e) { window.__errors.push(String(e.message)); });
window.addEventListener('load', function () {
  var imgs = Array.prototype.slice.call(document.images);
  var broken = imgs.filter(function (i) { return !(i.complete && i.naturalWidth > 0); });
  var charts = document.querySelectorAll('.chart').length;
  var drawn = document.querySelectorAll('.chart .main-svg').length;
  var out = document.createElement('pre');
  out.id = 'probe';
  out.textContent = 'PROBE charts=' + charts + ' drawn=' + drawn +
    ' images=' + imgs.length + ' broken=' + broken.length +
    ' errors=' + window.__errors.length + ' ' + window.__errors.join('|') + ' END';
  document.body.appendChild(out);
});
</script>"""


def _chromium(tmp_path, *runs):
    """Each run's (stdout, stderr): the browsers started at once, each with a profile of its
    own (a headless Chromium spends most of its ~5 s a page waiting, not computing)."""
    procs = [subprocess.Popen([CHROMIUM, *FLAGS, f"--user-data-dir={tmp_path / f'profile{k}'}",
                               *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for k, args in enumerate(runs)]
    try:
        return [p.communicate(timeout=120) for p in procs]
    finally:
        for p in procs:
            p.kill()


@pytest.mark.skipif(CHROMIUM is None, reason="no Chromium here (.ci/run installs it)")
def test_report_page_in_a_real_browser(fit_offset7, tmp_path):
    _, rep, out = fit_offset7
    page = tmp_path / "page"
    shutil.copytree(out, page)
    html = (page / "report.html").read_text()
    # the probe goes first in <head>: it sees every script error of the page and, once loaded,
    # writes how many images it has and how many did not load
    (page / "probed.html").write_text(html.replace("<head>", "<head>" + PROBE, 1))
    (page / "bad.html").write_text("<html><head>" + PROBE + "</head><body><img src='none.png'>"
                                   "<script>undefined_function();</script></body></html>")
    view = (page / "view3d.html").read_text()
    (page / "view_probed.html").write_text(view.replace("<head>", "<head>" + PROBE, 1))
    # three browsers: the page after its scripts ran with a screenshot of its top (the probe's
    # line goes at the page's end, far below it), the 3-D view, and the probe's own check
    shot = tmp_path / "shot.png"
    (page_out, page_err), (view_out, view_err), (bad_out, _) = _chromium(
        tmp_path,
        ("--virtual-time-budget=10000", "--window-size=1200,2000", f"--screenshot={shot}",
         "--dump-dom", (page / "probed.html").as_uri()),
        ("--virtual-time-budget=15000", "--dump-dom", (page / "view_probed.html").as_uri()),
        ("--virtual-time-budget=10000", "--dump-dom", (page / "bad.html").as_uri()))
    m = re.search(r"PROBE charts=(\d+) drawn=(\d+) images=(\d+) broken=(\d+) errors=(\d+) "
                  r"(.*?) END", page_out, re.S)
    assert m, page_out[-2000:] + page_err[-2000:]
    charts, drawn, broken, errors = (int(m.group(k)) for k in (1, 2, 4, 5))
    # the 3-D view and the five figures, each with plotly's SVG layers drawn
    assert charts == 6 and drawn >= charts and broken == 0, m.group(0)
    assert errors == 0, m.group(6)
    # the screenshot: not blank
    img = mpimg.imread(shot)
    assert img.shape[0] >= 1000 and img.shape[1] >= 1000
    assert img.std() > 0.05  # text, tables and figures, not a blank page
    assert f"{rep['residuals_px']['mean_after']:.3f}" in page_out
    # the interactive 3-D view (plotly, offline): it draws, with no script error
    m = re.search(r"PROBE charts=\d+ drawn=\d+ images=(\d+) broken=(\d+) errors=(\d+) (.*?) END",
                  view_out, re.S)
    assert m and int(m.group(3)) == 0, (m and m.group(0), view_err[-1000:])
    assert "plot-container" in view_out and "calibrated chain" in view_out
    assert "calibrated links" in view_out and '"type":"mesh3d"' in view.replace(" ", "")
    # the probe itself: a planted missing image and script error are seen
    assert re.search(r"PROBE charts=0 drawn=0 images=1 broken=1 errors=1 ", bad_out), \
        bad_out[-1000:]
