"""The simulated Modbus servers bound every connection in time and their number without locking a client out
(plugins/cellio/mbserver.py, docs/register_map.md "Connections"): idle sockets and half MBAP headers are
closed after their timeouts, a full server makes room for a new client, 50 concurrent pymodbus clients are
all served. Real sockets on 127.0.0.1 against the simulated cell, a real pymodbus client."""

from __future__ import annotations

import socket
import struct
import time

import pytest
from pymodbus.client import ModbusTcpClient
from wire_helpers import wait_until

from benchmarks.bench_cellio import concurrent_reads
from earphone_plugins.cellio.mbserver import MAX_CLIENTS
from earphone_plugins.cellio.regmap import RegisterMap
from earphone_plugins.sim.plc.cell import SimCell
from earphone_plugins.sim.plc.params import SimBehaviour

MAP = RegisterMap()


@pytest.fixture
def cell():
    c = SimCell(MAP, SimBehaviour(brace_delay_s=0.0, brace_interval_s=0.0, scan_travel_s=0.0)).start()
    yield c
    c.close()


def _sockets(port: int, n: int, first: bytes) -> list[socket.socket]:
    """``n`` connections to ``port``, each having sent ``first`` (b"" = nothing) and then going silent."""
    out = []
    for _ in range(n):
        s = socket.create_connection(("127.0.0.1", port), timeout=5)
        if first:
            s.sendall(first)
        out.append(s)
    return out


def _closed_by_server(s: socket.socket, within_s: float) -> bool:
    s.settimeout(within_s)
    try:
        return s.recv(1) == b""
    except ConnectionResetError:
        return True
    except TimeoutError:
        return False


def _client(port: int) -> ModbusTcpClient:
    client = ModbusTcpClient("127.0.0.1", port=port, timeout=2.0, retries=0)
    assert client.connect(), "a real pymodbus client could not connect"
    return client


def _reads_ok(client: ModbusTcpClient, reads: int = 10) -> int:
    lo, n = MAP.block_pdu("master")
    ok = 0
    for _ in range(reads):
        rr = client.read_holding_registers(lo, count=n, device_id=1)
        ok += (not rr.isError()) and len(rr.registers) == n
    return ok


HALF_HEADER = struct.pack(">HHH", 1, 0, 6)[:5]  # 5 of the 7 MBAP bytes


def test_a_full_server_of_idle_and_half_header_sockets_still_serves_a_pymodbus_client(cell):
    server = cell.peers["master"].server
    port = cell.ports["master"]
    hogs = _sockets(port, MAX_CLIENTS // 2, b"") + _sockets(port, MAX_CLIENTS // 2 + 4, HALF_HEADER)
    client = _client(port)
    try:
        assert _reads_ok(client) == 10
        assert server.connections() == MAX_CLIENTS and server.evicted == 5 and server.refused == 0
        assert all(_closed_by_server(s, 2.0) for s in hogs[:5])  # the oldest hogs made the room
        # more hogs evict hogs (never served), not the client that was served
        hogs += _sockets(port, 20, b"")
        assert wait_until(lambda: server.evicted >= 25, 5.0)
        assert server.evicted == 25
        assert _reads_ok(client) == 10 and client.connected
    finally:
        client.close()
        for s in hogs:
            s.close()


def test_idle_and_half_header_connections_are_closed_after_their_timeouts(cell):
    server = cell.peers["master"].server
    server.idle_timeout_s, server.frame_timeout_s = 1.0, 0.4
    port = cell.ports["master"]
    idle = _sockets(port, 16, b"")
    half = _sockets(port, 16, HALF_HEADER)
    try:
        t0 = time.monotonic()
        assert all(_closed_by_server(s, 2.0) for s in half)
        t_half = time.monotonic() - t0
        assert all(_closed_by_server(s, 3.0) for s in idle)
        t_idle = time.monotonic() - t0
        # closed by the timeouts: half headers after ~0.4 s, idle sockets after ~1 s, not before
        assert 0.3 < t_half < 2.0 and 0.9 < t_idle < 3.0, (t_half, t_idle)
        assert server.timed_out >= 32 and server.connections() == 0
        client = _client(port)
        assert _reads_ok(client) == 10
        client.close()
    finally:
        for s in idle + half:
            s.close()


def test_a_dripped_header_is_closed_at_the_frame_timeout_not_per_byte(cell):
    server = cell.peers["master"].server
    server.frame_timeout_s = 0.5
    s = socket.create_connection(("127.0.0.1", cell.ports["master"]), timeout=5)
    try:
        t0 = time.monotonic()
        closed_at = None
        for byte in struct.pack(">HHHB", 1, 0, 6, 1):  # one byte every 0.2 s: each within any per-byte limit
            try:
                s.sendall(bytes([byte]))
            except (BrokenPipeError, ConnectionResetError):
                closed_at = time.monotonic() - t0
                break
            if _closed_by_server(s, 0.2):
                closed_at = time.monotonic() - t0
                break
        assert closed_at is not None and closed_at < 1.2, closed_at
    finally:
        s.close()


def test_fifty_concurrent_pymodbus_clients_are_all_served(cell):
    lo, n = MAP.block_pdu("master")
    done, errors, _wall = concurrent_reads(cell.ports["master"], lo, n, clients=50, reads=100)
    assert (done, errors) == (5000, 0)
    assert cell.peers["master"].server.evicted == 0
