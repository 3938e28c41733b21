"""The workbench's local web server: the standard library's threading HTTP server and JSON.

Routes (all JSON but the page and its static files):

=======================  =======================================================================
``GET /``                the page (``static/index.html`` with the session token filled in)
``GET /static/NAME``     ``app.js``, ``style.css``
``GET /api/problem``     problem facts, structures, the opening state
``GET /api/bounds``      bound outlines per design frequency, the combined bound, the M-grid
``POST /api/loop``       state -> L0 points, marks, C's coefficients, prefilter view
``POST /api/check``      state -> the checker's certificate summary (409 while a check or a
                         comparison runs)
``GET /api/check``       the running (or last) check's progress: fraction, stage, elapsed
``POST /api/compare``    state -> the ``compare`` table of the page's design beside the
                         synthesised or opened one (400 with key ``compare`` if there is none)
``GET /api/compare``     the comparison's progress, and what it compares with
``POST /api/synth``      ``{"state", "time_limit"}`` -> starts a synthesis (409 if one runs)
``GET /api/synth``       the synthesis' progress and result
``POST /api/design``     a design file's JSON -> the state of that design (400 if not this
                         problem's); it becomes what Compare compares with
``POST /api/elements``   state -> the same controller (and prefilter) as element lists
``POST /api/save``       ``{"state", "name", "overwrite"}`` -> writes the design file
=======================  =======================================================================

Bad input is answered with HTTP 400 and ``{"error": "key: reason"}``; the server keeps
running.  The server listens on 127.0.0.1 only.  POSTs must carry the page's session token in
``X-Qftsynth-Token``: another web site open in the same browser cannot read the token, and a
cross-origin request with that header needs a CORS preflight this server never grants, so it
cannot drive the API (save files) behind the user's back.  The ``Host`` header must name the
loopback address (no DNS rebinding).
"""

from __future__ import annotations

import json
import secrets
import sys
import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any

from ..design import design_from_dict
from ..errors import InputError
from .session import BusyError, Workbench

__all__ = ["WorkbenchServer", "make_server"]

MAX_BODY = 2_000_000
_STATIC = {"app.js": "text/javascript; charset=utf-8", "style.css": "text/css; charset=utf-8"}


def _static(name: str) -> bytes:
    # the package's own data (works from a wheel or a zip as well as from the tree)
    return resources.files(__package__ or "").joinpath("static", name).read_bytes()


class WorkbenchServer(ThreadingHTTPServer):
    """A :class:`ThreadingHTTPServer` holding the :class:`Workbench` and the session token."""

    daemon_threads = True
    #: a fast restart on the same --port must not fail on a socket in TIME_WAIT
    allow_reuse_address = True

    def __init__(self, workbench: Workbench, port: int = 0, *, quiet: bool = True) -> None:
        self.workbench = workbench
        self.token = secrets.token_urlsafe(24)
        self.quiet = quiet
        super().__init__(("127.0.0.1", port), _Handler)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.server_address[1]}/"

    def start_thread(self) -> threading.Thread:
        """Serve in a daemon thread (tests, notebooks); stop with :meth:`stop`."""
        t = threading.Thread(target=self.serve_forever, daemon=True, name="qftsynth-shape")
        t.start()
        return t

    def stop(self) -> None:
        self.shutdown()
        self.server_close()


def make_server(workbench: Workbench, port: int = 0, *, quiet: bool = True) -> WorkbenchServer:
    """A workbench server on 127.0.0.1 (``port`` 0: a free port, see ``server.url``)."""
    return WorkbenchServer(workbench, port, quiet=quiet)


class _Handler(BaseHTTPRequestHandler):
    server: WorkbenchServer
    server_version = "qftsynth-shape"

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - stdlib signature
        if not self.server.quiet:
            sys.stderr.write("qftsynth shape: " + format % args + "\n")

    # -- replies ----------------------------------------------------------------------------

    def _send(self, status: int, body: bytes, ctype: str) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def _json(self, status: int, obj: object) -> None:
        self._send(status, json.dumps(obj, allow_nan=False).encode(), "application/json")

    def _error(self, status: int, message: str) -> None:
        self._json(status, {"error": message})

    def _host_ok(self) -> bool:
        host = (self.headers.get("Host") or "").rsplit(":", 1)[0]
        return host in ("127.0.0.1", "localhost")

    def _body(self) -> object:
        try:
            n = int(self.headers.get("Content-Length") or 0)
        except ValueError:
            raise InputError("bad Content-Length") from None
        if n <= 0:
            raise InputError("the request needs a JSON body")
        if n > MAX_BODY:
            raise InputError("request body too large")
        try:
            return json.loads(self.rfile.read(n).decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as err:
            raise InputError(f"invalid JSON: {err}") from None
        except RecursionError:
            raise InputError("invalid JSON: nested too deeply") from None

    # -- routes -----------------------------------------------------------------------------

    def do_GET(self) -> None:  # noqa: N802 - stdlib name
        if not self._host_ok():
            return self._error(HTTPStatus.FORBIDDEN, "bad Host header")
        wb = self.server.workbench
        path = self.path.split("?", 1)[0]
        try:
            if path in ("/", "/index.html"):
                page = (
                    _static("index.html")
                    .decode("utf-8")
                    .replace("__QFTSYNTH_TOKEN__", self.server.token)
                )
                return self._send(HTTPStatus.OK, page.encode(), "text/html; charset=utf-8")
            if path == "/favicon.ico":
                # the browser asks for one on every page load: none, and no error in its console
                return self._send(HTTPStatus.NO_CONTENT, b"", "image/x-icon")
            if path.startswith("/static/") and path[8:] in _STATIC:
                return self._send(HTTPStatus.OK, _static(path[8:]), _STATIC[path[8:]])
            if path == "/api/problem":
                return self._json(HTTPStatus.OK, wb.problem_json())
            if path == "/api/bounds":
                return self._json(HTTPStatus.OK, wb.bounds_json())
            if path == "/api/synth":
                return self._json(HTTPStatus.OK, wb.synthesis_status())
            if path == "/api/check":
                return self._json(HTTPStatus.OK, wb.check_status())
            if path == "/api/compare":
                return self._json(HTTPStatus.OK, wb.compare_status())
        except Exception as err:  # noqa: BLE001 - one bad request never stops the server
            return self._error(
                HTTPStatus.INTERNAL_SERVER_ERROR, f"internal error: {type(err).__name__}: {err}"
            )
        return self._error(HTTPStatus.NOT_FOUND, f"no such page {path}")

    def do_POST(self) -> None:  # noqa: N802 - stdlib name
        if not self._host_ok():
            return self._error(HTTPStatus.FORBIDDEN, "bad Host header")
        if not secrets.compare_digest(
            self.headers.get("X-Qftsynth-Token") or "", self.server.token
        ):
            return self._error(HTTPStatus.FORBIDDEN, "missing or wrong session token")
        wb = self.server.workbench
        path = self.path.split("?", 1)[0]
        try:
            body = self._body()
            if path == "/api/loop":
                return self._json(HTTPStatus.OK, wb.loop(body))
            if path == "/api/check":
                return self._json(HTTPStatus.OK, wb.check(body))
            if path == "/api/compare":
                return self._json(HTTPStatus.OK, wb.compare(body))
            if path == "/api/synth":
                if not isinstance(body, dict):
                    raise InputError("the request body must be a JSON object")
                if wb.job is not None and wb.job.running:
                    return self._error(HTTPStatus.CONFLICT, "a synthesis is already running")
                return self._json(
                    HTTPStatus.OK, wb.start_synthesis(body.get("state"), body.get("time_limit"))
                )
            if path == "/api/design":
                return self._json(HTTPStatus.OK, {"state": wb.open_design(design_from_dict(body))})
            if path == "/api/elements":
                return self._json(HTTPStatus.OK, {"state": wb.as_elements(body)})
            if path == "/api/save":
                return self._json(HTTPStatus.OK, wb.save(body))
        except BusyError as err:
            return self._error(HTTPStatus.CONFLICT, str(err))
        except InputError as err:
            return self._error(HTTPStatus.BAD_REQUEST, str(err))
        except Exception as err:  # noqa: BLE001 - one bad request never stops the server
            return self._error(
                HTTPStatus.INTERNAL_SERVER_ERROR, f"internal error: {type(err).__name__}: {err}"
            )
        return self._error(HTTPStatus.NOT_FOUND, f"no such endpoint {path}")
