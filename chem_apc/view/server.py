"""The operator page's HTTP server (standard library only; no ROS here).

- ``GET /``, ``/app.js``, ``/style.css``: the page, shipped in this package (no CDN, works
  without internet);
- ``GET /api/state``: :meth:`chem_apc.view.state.ViewState.snapshot` as JSON (readable by
  anyone who reaches the port: bind it to 127.0.0.1, the default, unless the process
  values may be seen by the network);
- ``POST /api/action``: a change (``{"unit", "action", ...}``), only with the token in the
  ``X-Chem-Apc-Token`` header; the bridge's answer (``ok``, ``message``: the node's own
  reason when it refused) comes back as JSON. Without the right token: 403, nothing done.

Requests whose ``Host`` header names another host are refused (421), so that a web page
elsewhere cannot reach the server through a DNS name it rebinds to 127.0.0.1.
"""

from __future__ import annotations

import hmac
import json
import secrets
import threading
from collections.abc import Callable
from dataclasses import dataclass
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
from typing import Any

from chem_apc.errors import ConfigError

__all__ = ["ActionResult", "ViewServer", "load_token"]

TOKEN_HEADER = "X-Chem-Apc-Token"
MAX_BODY = 64 * 1024
ASSETS = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/index.html": ("index.html", "text/html; charset=utf-8"),
    "/app.js": ("app.js", "text/javascript; charset=utf-8"),
    "/style.css": ("style.css", "text/css; charset=utf-8"),
}


@dataclass
class ActionResult:
    """The answer to a change: done or refused, and why (the node's reason)."""

    ok: bool
    message: str


def load_token(path: str) -> str:
    """The token: the first line of the file ``path``, or a new random one when ``path``
    is empty.

    Raises:
        ConfigError: the file cannot be read or holds no token of at least 16 characters.
    """
    if not path:
        return secrets.token_urlsafe(24)
    try:
        token = Path(path).read_text().splitlines()[0].strip() if Path(path).stat().st_size else ""
    except (OSError, IndexError) as exc:
        raise ConfigError(f"token_file {path!r} cannot be read ({exc}): name a file") from exc
    if len(token) < 16:
        raise ConfigError(
            f"token_file {path!r}: its first line must hold a token of at least 16 characters "
            "(for example: python -c 'import secrets; print(secrets.token_urlsafe(24))')"
        )
    return token


def _asset(name: str) -> bytes:
    return resources.files("chem_apc.view").joinpath("static", name).read_bytes()


class ViewServer:
    """Serves the page and the API on ``host:port`` in a thread of its own.

    Args:
        snapshot: returns the JSON-ready state.
        act: ``act(request)`` performs a change and answers; called only with the token.
        token: the secret a change needs.
        host, port: where to listen (port 0: any free port; see :attr:`port`).
    """

    def __init__(
        self,
        snapshot: Callable[[], dict[str, Any]],
        act: Callable[[dict[str, Any]], ActionResult],
        token: str,
        host: str = "127.0.0.1",
        port: int = 8770,
    ) -> None:
        self.snapshot, self.act, self.token = snapshot, act, token
        handler = _handler_class(self)
        self.httpd = ThreadingHTTPServer((host, port), handler)
        self.httpd.daemon_threads = True
        self.host, self.port = host, int(self.httpd.server_address[1])
        self.thread = threading.Thread(target=self.httpd.serve_forever, name="view", daemon=True)

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    def start(self) -> None:
        self.thread.start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()

    def allowed_host(self, header: str | None) -> bool:
        if not header:
            return False
        name = (
            header.rsplit(":", 1)[0].strip("[]")
            if not header.startswith("[")
            else (header[1:].split("]")[0])
        )
        allowed = {self.host, "localhost", "127.0.0.1", "::1"}
        return name in allowed or self.host in ("0.0.0.0", "::")

    def token_ok(self, given: str | None) -> bool:
        return bool(given) and hmac.compare_digest(str(given).encode(), self.token.encode())


def _handler_class(server: ViewServer) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        server_version = "chem_apc_view"

        def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - stdlib name
            return  # no request log on stderr (the node logs what matters)

        def _send(self, status: int, body: bytes, ctype: str) -> None:
            self.send_response(status)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.send_header("X-Content-Type-Options", "nosniff")
            self.send_header("Content-Security-Policy", "default-src 'self'")
            self.end_headers()
            self.wfile.write(body)

        def _json(self, status: int, value: Any) -> None:
            self._send(status, json.dumps(value).encode(), "application/json")

        def do_GET(self) -> None:  # noqa: N802 - stdlib name
            if not server.allowed_host(self.headers.get("Host")):
                self._json(HTTPStatus.MISDIRECTED_REQUEST, {"error": "unknown Host"})
                return
            path = self.path.split("?", 1)[0]
            if path == "/api/state":
                self._json(HTTPStatus.OK, server.snapshot())
            elif path in ASSETS:
                name, ctype = ASSETS[path]
                self._send(HTTPStatus.OK, _asset(name), ctype)
            else:
                self._json(HTTPStatus.NOT_FOUND, {"error": f"no page {path}"})

        def do_POST(self) -> None:  # noqa: N802 - stdlib name
            if not server.allowed_host(self.headers.get("Host")):
                self._json(HTTPStatus.MISDIRECTED_REQUEST, {"error": "unknown Host"})
                return
            if self.path != "/api/action":
                self._json(HTTPStatus.NOT_FOUND, {"ok": False, "message": "no such action"})
                return
            if not server.token_ok(self.headers.get(TOKEN_HEADER)):
                self._json(
                    HTTPStatus.FORBIDDEN,
                    {
                        "ok": False,
                        "message": "no valid token (the view prints its token at start, "
                        "or reads it from its token_file)",
                    },
                )
                return
            try:
                length = int(self.headers.get("Content-Length", "0"))
                if not 0 < length <= MAX_BODY:
                    raise ValueError(f"a body of 1..{MAX_BODY} bytes is needed")
                request = json.loads(self.rfile.read(length))
                if not isinstance(request, dict):
                    raise ValueError("the body must be a JSON object")
            except ValueError as exc:
                self._json(HTTPStatus.BAD_REQUEST, {"ok": False, "message": f"bad request: {exc}"})
                return
            try:
                result = server.act(request)
            except Exception as exc:  # noqa: BLE001 - the page gets the reason, the view lives
                result = ActionResult(False, f"{type(exc).__name__}: {exc}")
            status = HTTPStatus.OK if result.ok else HTTPStatus.CONFLICT
            self._json(status, {"ok": result.ok, "message": result.message})

    return Handler
