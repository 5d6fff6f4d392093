"""The live page's server is bounded per request, not per recv (plugins/dashboard/server.py, docs/dashboard.md
"Bounds"): a client dripping its request is cut off at the request deadline, close() returns within its
stated bound whatever the clients do, a run's end is not held by them, and the Host check takes exact names
only. Real sockets on 127.0.0.1."""

from __future__ import annotations

import http.client
import json
import socket
import threading
import time

import pytest
from dashboard_helpers import assert_closed, http_get
from test_dashboard_run import _line_engine
from wire_helpers import wait_until

from earphone_plugins.dashboard import server as server_mod
from earphone_plugins.dashboard.address import parse_address
from earphone_plugins.dashboard.model import LiveModel
from earphone_plugins.dashboard.server import (
    CLOSE_JOIN_S,
    MAX_CONNECTIONS,
    REQUEST_DEADLINE_S,
    DashboardServer,
    host_allowed,
)

REQUEST = b"GET /state HTTP/1.0\r\nHost: 127.0.0.1\r\nX-Slow: " + b"a" * 4096


class Drippers:
    """``n`` connections to ``port`` sending a request one byte every ``every_s`` in a thread of their own,
    for at most ``for_s``; records when the server ended each, from its connection."""

    def __init__(self, port: int, n: int, every_s: float = 0.2, for_s: float = 30.0):
        self.t0 = time.monotonic()
        self.socks, self.t_connected = [], []
        for _ in range(n):
            self.socks.append(socket.create_connection(("127.0.0.1", port), timeout=5))
            self.t_connected.append(time.monotonic())
        self.ended: dict[int, float] = {}
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._drip, args=(every_s, for_s), name="test-drippers", daemon=True)
        self.thread.start()

    def _drip(self, every_s: float, for_s: float) -> None:
        for i in range(len(REQUEST)):
            if self.stop.wait(every_s) or time.monotonic() - self.t0 > for_s:
                return
            for k, s in enumerate(self.socks):
                if k in self.ended:
                    continue
                try:
                    s.sendall(REQUEST[i:i + 1])
                    s.setblocking(False)
                    try:
                        gone = s.recv(1) == b""
                    except BlockingIOError:
                        gone = False
                    finally:
                        s.setblocking(True)
                except OSError:
                    gone = True
                if gone:
                    self.ended[k] = time.monotonic() - self.t_connected[k]
            if len(self.ended) == len(self.socks):
                return

    def wait_all_ended(self, timeout_s: float) -> bool:
        self.thread.join(timeout_s)
        return len(self.ended) == len(self.socks)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5)
        for s in self.socks:
            s.close()


@pytest.fixture
def served():
    before = set(threading.enumerate())
    server = DashboardServer(LiveModel("line", 7), parse_address("127.0.0.1:0"))
    yield server
    server.close(flush_s=0)
    left = [t for t in set(threading.enumerate()) - before if t.is_alive()]
    assert not left, f"threads left after close: {left}"


def test_a_dripped_request_is_cut_off_at_the_request_deadline_and_others_are_served(served):
    drip = Drippers(served.port, 20)
    try:
        assert http_get(served.port, "/state")[0] == 200  # served beside 20 dripping clients
        assert drip.wait_all_ended(REQUEST_DEADLINE_S + 3.0), drip.ended
        # each byte came well within any per-recv timeout; the whole request had REQUEST_DEADLINE_S
        assert all(REQUEST_DEADLINE_S - 0.3 < t < REQUEST_DEADLINE_S + 1.5 for t in drip.ended.values()), drip.ended
        assert wait_until(lambda: served.connections() == 0, 2.0)
    finally:
        drip.close()


def test_more_clients_than_the_limit_evict_the_oldest_and_a_page_is_still_served(served, monkeypatch):
    monkeypatch.setattr(server_mod, "REQUEST_DEADLINE_S", 60.0)  # the drippers would stay but for the limit
    drip = Drippers(served.port, MAX_CONNECTIONS + 8)
    try:
        assert wait_until(lambda: served.evicted >= 8, 5.0)
        assert served.evicted == 8 and served.connections() == MAX_CONNECTIONS
        assert http_get(served.port, "/state")[0] == 200  # evicts one more dripper
        assert served.evicted == 9 and served.connections() <= MAX_CONNECTIONS
        assert wait_until(lambda: len(drip.ended) >= 9, 3.0) and set(drip.ended) >= set(range(9)), drip.ended
    finally:
        drip.close()


def test_close_returns_within_its_bound_while_clients_drip_and_a_stream_stalls(served, monkeypatch):
    monkeypatch.setattr(server_mod, "REQUEST_DEADLINE_S", 60.0)  # only close() can end the drippers now
    drip = Drippers(served.port, 20)
    stalled = socket.create_connection(("127.0.0.1", served.port), timeout=5)
    stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    stalled.sendall(b"GET /events HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n")
    try:
        assert wait_until(lambda: served.model.clients and served.connections() >= 21, 5.0)
        assert served.model.clients == 1 and served.connections() == 21
        served.model.finish()
        t0 = time.monotonic()
        served.close(flush_s=0.5)
        took = time.monotonic() - t0
        bound = 0.5 + 0.1 + CLOSE_JOIN_S  # flush_s + the accept loop's poll + the join limit
        assert took < bound + 0.5, f"close() took {took:.2f} s, bound {bound:.2f} s"
        assert served.connections() == 0
        assert drip.wait_all_ended(3.0), drip.ended
        assert_closed(served.port)
    finally:
        drip.close()
        stalled.close()


@pytest.mark.parametrize("host", ["127.attacker.example", "127.0.0.1.attacker.example", "localhost.attacker.example",
                                  "attacker.example", "[::1].attacker.example", "[::1]x", "localhost:abc",
                                  "localhost:", "localhost:99999", "127.0.0.1:80:80", "::1", "", "localhost."])
def test_a_host_that_is_not_exactly_a_loopback_name_is_refused(served, host):
    assert not host_allowed(host, served.host_names)
    assert http_get(served.port, "/state", host=host)[0] == 403


@pytest.mark.parametrize("host", ["localhost", "LOCALHOST:8050", "127.0.0.1", "127.0.0.1:1", "[::1]", "[::1]:8050",
                                  " localhost "])
def test_exact_loopback_names_with_or_without_port_are_served(served, host):
    assert http_get(served.port, "/state", host=host)[0] == 200


def test_the_bound_host_is_an_accepted_name():
    server = DashboardServer(LiveModel("line", 7), parse_address("127.0.0.2:0"))
    try:
        for host, status in ((f"127.0.0.2:{server.port}", 200), ("localhost", 200), ("127.0.0.3", 403)):
            conn = http.client.HTTPConnection("127.0.0.2", server.port, timeout=5)
            conn.putrequest("GET", "/state", skip_host=True)
            conn.putheader("Host", host)
            conn.endheaders()
            assert conn.getresponse().status == status, host
            conn.close()
    finally:
        server.close(flush_s=0)


def test_a_run_ends_and_writes_its_report_while_clients_drip(tmp_path, fixture_plugins):
    from pipeline_core import hookimpl

    class Opener:
        drip: Drippers | None = None

        @hookimpl(trylast=True)
        def pipeline_cycle_end(self, context, success, failure, error):
            from earphone_plugins.dashboard.live import server_for

            if context.cycle_index == 2:  # the last brace: the drippers are young when the run ends
                self.drip = Drippers(server_for(context).port, 20)

    opener = Opener()
    fixture_plugins.pm.register(opener, "drip_opener")
    try:
        code, report = _line_engine(tmp_path, fixture_plugins, {"dashboard": "127.0.0.1:0"}).run()
        assert opener.drip is not None
        took = time.monotonic() - opener.drip.t0
        assert code == 0 and report["success"] is True
        assert json.loads((tmp_path / "out" / "report.json").read_text())["success"] is True
        # the end is not held by 20 clients dripping for 30 s: close's bound plus the run's own end
        assert took < 0.5 + 0.1 + CLOSE_JOIN_S + 2.0, took
        assert opener.drip.wait_all_ended(3.0)
    finally:
        fixture_plugins.pm.unregister(name="drip_opener")
        if opener.drip is not None:
            opener.drip.close()
