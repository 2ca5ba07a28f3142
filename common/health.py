"""A small HTTP endpoint for probes and metrics: each path is answered by a function of no
arguments that returns (status code, body, content type), on a thread of its own, so a busy loop
never makes a probe wait. The learner's telemetry (`/metrics`, `/healthz`, `/readyz`) and the
actor supervisor's health (`/healthz`, `/readyz`) are served this way.

http.server rather than a framework: a probe every few seconds needs nothing more, and nothing
here reads a request body.
"""
from __future__ import annotations

import http.server
import threading
from typing import Callable

Answer = tuple  # (code: int, body: bytes, content type: str)
TEXT = "text/plain; charset=utf-8"


class Endpoint:
    def __init__(self, host: str, port: int, routes: dict[str, Callable[[], Answer]], flag: str):
        """flag: the option that picks the port, named when it cannot be bound."""
        self.host, self.port, self.routes, self.flag = host, port, dict(routes), flag
        self._server = None

    def start(self) -> None:
        routes, known = self.routes, ", ".join(sorted(self.routes))

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self):  # noqa: N802 (the http.server name)
                route = routes.get(self.path.split("?", 1)[0])
                code, body, kind = route() if route is not None else (404, f"try {known}\n".encode(), TEXT)
                self.send_response(code)
                self.send_header("Content-Type", kind)
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, *args):  # probes every few seconds: not worth a log line
                pass

        try:
            self._server = http.server.ThreadingHTTPServer((self.host, self.port), Handler)
        except OSError as e:
            raise SystemExit(f"cannot serve HTTP on {self.host}:{self.port} ({e}); pick another {self.flag}") from None
        self._server.daemon_threads = True
        threading.Thread(target=self._server.serve_forever, name="http", daemon=True).start()

    def stop(self) -> None:
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
            self._server = None
