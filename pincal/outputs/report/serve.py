"""The live page's server (``pincal watch``): the files of one folder (OUT/) on
127.0.0.1:port only, in a daemon thread; no listing, no path out of the folder, ``/`` the page.
"""

from __future__ import annotations

import os
import threading
from functools import partial
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

from ...errors import InputError

PAGE_NAME = "watch.html"
"""The page ``/`` serves."""


class _Handler(SimpleHTTPRequestHandler):
    """Files of one folder (OUT/), nothing else: no listing, no path out of it; ``/`` is the
    page (:data:`PAGE_NAME`)."""

    def _page_at_root(self) -> None:
        path, sep, query = self.path.partition("?")
        if path in ("", "/"):
            self.path = "/" + PAGE_NAME + sep + query

    def do_GET(self):  # noqa: N802 (http.server's name)
        self._page_at_root()
        super().do_GET()

    def do_HEAD(self):  # noqa: N802
        self._page_at_root()
        super().do_HEAD()

    def list_directory(self, path):
        self.send_error(404, "no listing")
        return None

    def translate_path(self, path):
        p = super().translate_path(path)
        root = os.path.realpath(self.directory)
        real = os.path.realpath(p)
        return real if real == root or real.startswith(root + os.sep) else os.path.join(
            root, "__outside__")

    def log_message(self, *args):  # quiet: the terminal shows the fit
        pass


def serve(out: Path, port: int) -> ThreadingHTTPServer:
    """The page's server on 127.0.0.1:port, serving OUT/ only, in a daemon thread; a port in
    use is bad input."""
    try:
        server = ThreadingHTTPServer(("127.0.0.1", port),
                                     partial(_Handler, directory=str(out)))
    except OSError as exc:
        raise InputError(f"--port {port}: cannot serve the page on 127.0.0.1:{port} ({exc}); "
                         "choose another --port, or --no-page", culprit="--port") from None
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server
