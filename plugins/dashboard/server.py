"""The live page's HTTP server: stdlib ``ThreadingHTTPServer``, server-sent events, one self-contained page.

Routes: ``/`` the page (no external resources), ``/events`` the event stream (``state`` whenever the state
changed, at most ``rate_hz`` times a second; ``wrench`` with the samples queued since the last send; ``end``
when the run is over), ``/state`` the state as JSON. Read-only; a request whose Host is not a loopback
name (``localhost``, ``127.0.0.1``, ``[::1]``) or the bound host is refused while bound to loopback (DNS
rebinding).

Bounded per request, not per recv: the request line and headers must arrive within ``REQUEST_DEADLINE_S``
of the connection, and a response other than the event stream must be taken within the same deadline; each
write of the stream within ``SOCKET_TIMEOUT_S``. At most ``MAX_CONNECTIONS`` at once: a new one beyond
that shuts the oldest that is not a stream. :meth:`DashboardServer.close` stops the listener, shuts
every connection (a dripping client included) and joins the threads for at most ``CLOSE_JOIN_S``.
"""

from __future__ import annotations

import contextlib
import json
import socket
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from socketserver import TCPServer
from typing import Any

from pipeline_core.netio import deadline_file

from .address import Address, bind_error
from .model import LiveModel

MAX_STREAMS = 16  # concurrent event streams; more get 503
MAX_CONNECTIONS = 64  # connections at once; a new one beyond this shuts the oldest that is not a stream
HEARTBEAT_S = 5.0  # an SSE comment keeps proxies and the browser's connection check happy
SOCKET_TIMEOUT_S = 2.0  # each write of the event stream must be taken within this
REQUEST_DEADLINE_S = 2.0  # request line and headers, and a response other than the stream, within this
CLOSE_JOIN_S = 1.0  # close() waits at most this for the threads once every connection is shut
LOOPBACK_HOSTS = ("localhost", "127.0.0.1", "[::1]")


def page_html() -> bytes:
    return resources.files(__package__).joinpath("page.html").read_bytes()


def host_allowed(header: str | None, names: tuple[str, ...]) -> bool:
    """A ``Host`` header naming one of ``names`` exactly (lower case; an IPv6 address in brackets), with or
    without a port; an absent header (an HTTP/1.0 client; a browser always sends one) is allowed."""
    if header is None:
        return True
    host = header.strip().lower()
    if host.startswith("["):
        name, _, rest = host.partition("]")
        name += "]"
        port = rest[1:] if rest.startswith(":") else None if not rest else "bad"
    else:
        name, sep, port_text = host.partition(":")
        port = port_text if sep else None
    if port is not None and not (port.isdigit() and 0 < int(port) < 65536):
        return False
    return name in names


class _Server(ThreadingHTTPServer):
    daemon_threads = True  # close() shuts every connection and joins the threads with a time limit
    block_on_close = False
    request_queue_size = 64

    def __init__(self, addr: Address, dashboard: DashboardServer):
        self.address_family = addr.family
        self.dashboard = dashboard
        super().__init__((addr.ip, addr.port), _Handler)

    def server_bind(self) -> None:
        # HTTPServer.server_bind looks up the host's FQDN (a DNS query); the page needs no name
        TCPServer.server_bind(self)
        self.server_name, self.server_port = str(self.server_address[0]), int(self.server_address[1])

    def process_request(self, request, client_address) -> None:
        thread = threading.Thread(target=self.process_request_thread, args=(request, client_address),
                                  name=f"dashboard-request-{client_address[1]}", daemon=True)
        if not self.dashboard.enter_connection(thread, request):
            self.shutdown_request(request)  # closing: not served
            return
        thread.start()

    def shutdown_request(self, request) -> None:
        self.dashboard.leave_connection(request)
        super().shutdown_request(request)

    def handle_error(self, request, client_address) -> None:
        if isinstance(sys.exc_info()[1], OSError):
            return  # a client that went away or was cut off at its deadline: nothing to tell the run
        super().handle_error(request, client_address)


class _Handler(BaseHTTPRequestHandler):
    server: _Server
    timeout = SOCKET_TIMEOUT_S
    protocol_version = "HTTP/1.0"  # one request per connection: nothing idles in keep-alive at close
    server_version = "earphone-cell-dashboard"

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - the stdlib's signature
        pass  # quiet: the run's own output is what the terminal shows

    def setup(self) -> None:
        super().setup()
        self.deadline = time.monotonic() + REQUEST_DEADLINE_S
        self.rfile.close()  # the stdlib's reader, replaced by one with the request's deadline
        self.rfile = deadline_file(self.connection, self.deadline)

    def _send(self, code: int, body: bytes, ctype: str) -> None:
        # sendall's timeout bounds the whole write: the response is taken within the request's deadline
        self.connection.settimeout(max(0.05, self.deadline - time.monotonic()))
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _host_ok(self) -> bool:
        dash = self.server.dashboard
        return not dash.address.loopback or host_allowed(self.headers.get("Host"), dash.host_names)

    def do_HEAD(self) -> None:
        self.do_GET()

    def do_GET(self) -> None:
        dash = self.server.dashboard
        if not self._host_ok():
            self._send(403, b"forbidden: this page answers only to its loopback address\n", "text/plain")
            return
        path = self.path.split("?", 1)[0]
        if path in ("/", "/index.html"):
            self._send(200, dash.page, "text/html; charset=utf-8")
        elif path == "/state":
            _, state = dash.model.snapshot()
            self._send(200, json.dumps(state, default=str).encode(), "application/json")
        elif path == "/events" and self.command == "GET":
            self._stream()
        elif path == "/favicon.ico":
            self._send(204, b"", "image/x-icon")
        else:
            self._send(404, b"not found\n", "text/plain")

    def _stream(self) -> None:
        dash = self.server.dashboard
        if not dash.enter_stream(self.connection):
            self._send(503, b"too many live pages open\n", "text/plain")
            return
        model = dash.model
        q = model.add_client()
        self.connection.settimeout(SOCKET_TIMEOUT_S)  # the stream lasts the run; each write is bounded
        try:
            self.send_response(200)
            self.send_header("Content-Type", "text/event-stream; charset=utf-8")
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(b"retry: 2000\n\n")
            sent, last_beat, period = -1, time.monotonic(), 1.0 / dash.rate_hz
            while True:
                t0 = time.monotonic()
                closing = dash.closing.is_set()
                version, state = model.snapshot()
                chunks = []
                if version != sent:
                    chunks.append(_event("state", state))
                    sent = version
                wrench = model.take_wrench(q)
                if wrench is not None:
                    chunks.append(_event("wrench", wrench))
                if state["finished"] or closing:
                    chunks.append(_event("end", {"status": state["status"]}))
                if chunks:
                    self.wfile.write(b"".join(chunks))
                    self.wfile.flush()
                    last_beat = t0
                elif t0 - last_beat > HEARTBEAT_S:
                    self.wfile.write(b": beat\n\n")
                    self.wfile.flush()
                    last_beat = t0
                if state["finished"] or closing:
                    return
                # throttle (at most rate_hz sends a second), then wait for a change or the next wrench batch
                time.sleep(max(0.0, period - (time.monotonic() - t0)))
                q.wake.wait(period)
                q.wake.clear()
        except (OSError, ValueError):
            return  # the page went away (closed tab, reload) or the server is closing its socket
        finally:
            model.remove_client(q)
            dash.leave_stream(self.connection)


def _event(name: str, data: Any) -> bytes:
    # default=str: a value of an odd type (a numpy integer from a plugin's record) is shown, not fatal
    return f"event: {name}\ndata: {json.dumps(data, separators=(',', ':'), default=str)}\n\n".encode()


class DashboardServer:
    """Serve ``model`` at ``address`` in a background thread until :meth:`close`."""

    def __init__(self, model: LiveModel, address: Address, rate_hz: float = 10.0):
        self.model, self.address, self.rate_hz = model, address, rate_hz
        self.page = page_html()
        self.closing = threading.Event()
        self._streams: set[socket.socket] = set()
        self._conns: dict[socket.socket, threading.Thread] = {}  # in the order they came
        self.evicted = 0
        self._lock = threading.Lock()
        self.host_names = names_for(address)
        try:
            self._server = _Server(address, self)
        except OSError as exc:
            raise bind_error(address, exc) from None
        host, port = str(self._server.server_address[0]), int(self._server.server_address[1])
        self.port = port
        shown = f"[{host}]" if self.address.family == socket.AF_INET6 else host
        self.url = f"http://{shown}:{self.port}/"
        self._thread = threading.Thread(target=self._server.serve_forever, kwargs={"poll_interval": 0.1},
                                        name=f"dashboard-{self.port}", daemon=True)
        self._thread.start()

    def enter_connection(self, thread: threading.Thread, conn: socket.socket) -> bool:
        with self._lock:
            if self.closing.is_set():
                return False
            if len(self._conns) >= MAX_CONNECTIONS:
                # the oldest request still being read or answered makes room (streams are limited apart)
                oldest = next((c for c in self._conns if c not in self._streams), None)
                if oldest is None:
                    return False
                del self._conns[oldest]
                with contextlib.suppress(OSError):
                    oldest.shutdown(socket.SHUT_RDWR)  # its thread returns at once
                self.evicted += 1
            self._conns[conn] = thread
            return True

    def leave_connection(self, conn: socket.socket) -> None:
        with self._lock:
            self._conns.pop(conn, None)

    def connections(self) -> int:
        with self._lock:
            return len(self._conns)

    def enter_stream(self, conn: socket.socket) -> bool:
        with self._lock:
            if len(self._streams) >= MAX_STREAMS or self.closing.is_set():
                return False
            self._streams.add(conn)
            return True

    def leave_stream(self, conn: socket.socket) -> None:
        with self._lock:
            self._streams.discard(conn)

    def close(self, flush_s: float = 0.5) -> None:
        """Let open pages receive the last state and ``end`` (up to ``flush_s``), then stop: listener closed,
        every connection shut (a stream, a client still dripping its request), the threads joined for at most
        ``CLOSE_JOIN_S``. Returns within ``flush_s`` + the accept loop's 0.1 s poll + ``CLOSE_JOIN_S``
        whatever the clients do. Idempotent."""
        if self.closing.is_set():
            return
        deadline = time.monotonic() + flush_s
        while self.model.finished and self.model.clients and time.monotonic() < deadline:
            time.sleep(0.02)
        self.closing.set()
        self._server.shutdown()  # serve_forever returns within its poll interval
        self._server.server_close()  # the listener
        with self._lock:
            conns = dict(self._conns)
        for conn in conns:  # a blocked read or write of a handler returns now
            with contextlib.suppress(OSError):
                conn.shutdown(socket.SHUT_RDWR)
        join_by = time.monotonic() + CLOSE_JOIN_S
        for thread in [*conns.values(), self._thread]:
            thread.join(timeout=max(0.0, join_by - time.monotonic()))


def names_for(address: Address) -> tuple[str, ...]:
    """The Host names the page answers to while bound to loopback: the loopback names and the bound host."""
    names = list(LOOPBACK_HOSTS)
    for name in (address.host, address.ip):
        name = name.lower()
        names.append(f"[{name}]" if ":" in name else name)
    return tuple(dict.fromkeys(names))
