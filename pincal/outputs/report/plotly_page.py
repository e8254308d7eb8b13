"""plotly.js in a page of ours: the library embedded once (read from the installed plotly
package, so the page works from disk with no network) and figures given as plain
``{"data", "layout"}`` dicts drawn by ``Plotly.newPlot``.

plotly's own ``write_html`` took 0.1 s for a figure of two points (its template and JSON
machinery); this writes the same kind of page in a few milliseconds.
"""

from __future__ import annotations

import importlib.util
import json
from functools import lru_cache
from pathlib import Path

CONFIG = {"responsive": True, "displaylogo": False}


@lru_cache(maxsize=1)
def plotly_js() -> str:
    """The plotly.js bundle (minified) that ships with the installed plotly package."""
    spec = importlib.util.find_spec("plotly")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError("the plotly package is not installed (pip install plotly)")
    root = Path(next(iter(spec.submodule_search_locations)))
    return (root / "package_data" / "plotly.min.js").read_text(encoding="utf-8")


def script_tag() -> str:
    """A <script> element holding plotly.js."""
    return "<script type='text/javascript'>" + plotly_js() + "</script>"


@lru_cache(maxsize=1)
def _script_bytes() -> bytes:
    return script_tag().encode("utf-8")


SCRIPT = object()
"""Stands for :func:`script_tag` among the parts given to :func:`write_page`."""


def write_page(path: Path, parts: list) -> Path:
    """An HTML page of ``parts`` (str, or ``SCRIPT`` for plotly.js' <script> element) joined by
    newlines, written part by part: plotly.js (4.8 MB) goes as bytes encoded once per process,
    not copied into a page string and encoded again for each page (40 ms for two pages)."""
    with open(path, "wb") as f:
        for k, part in enumerate(parts):
            if k:
                f.write(b"\n")
            f.write(_script_bytes() if part is SCRIPT else part.encode("utf-8"))
    return Path(path)


def figure_json(obj) -> str:
    """A figure's data or layout as JavaScript that is safe inside a <script> element (JSON,
    where a stray NaN is still a valid literal)."""
    return json.dumps(obj, separators=(",", ":")).replace("</", "<\\/")


def figure_script(fig: dict) -> tuple[str, str]:
    """(data, layout) of a figure dict as JavaScript: serialize a figure drawn on two pages
    once."""
    return figure_json(fig["data"]), figure_json(fig["layout"])


def draw_calls(figures: dict) -> str:
    """A <script> element drawing each {div id: figure dict, or its :func:`figure_script`}
    into the element of that id."""
    lines = []
    for div, fig in figures.items():
        data, layout = figure_script(fig) if isinstance(fig, dict) else fig
        lines.append(f"Plotly.newPlot({json.dumps(div)}, {data}, {layout}, "
                     f"{json.dumps(CONFIG)});")
    return "<script type='text/javascript'>\n" + "\n".join(lines) + "\n</script>"
