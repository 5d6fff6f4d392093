"""The simulated PLC and robot servers answer as docs/register_map.md documents, to a raw
socket client: FC 3 and 16 only, exact exception bytes for everything else, pipelined requests
all answered, gateway codes for other unit ids, latched faults cleared by fault_reset, writes
only from allowed clients, loopback unless told otherwise (issue 19, items 4 and 5)."""

from __future__ import annotations

import asyncio
import os
import socket
import struct
import subprocess
import sys
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from earphone_plugins.cellio.link import ModbusPlcLink
from earphone_plugins.cellio.mbserver import HoldingRegisterServer, client_filter
from earphone_plugins.cellio.params import LinkTiming
from earphone_plugins.cellio.regmap import FaultCode, PeerStatus, RegisterMap
from earphone_plugins.sim.plc.cell import SimCell
from earphone_plugins.sim.plc.params import SimBehaviour, SimPlcParams

MAP = RegisterMap()
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture
def cell():
    c = SimCell(MAP, SimBehaviour(brace_delay_s=0.0, brace_interval_s=0.0, scan_travel_s=0.01,
                                  heartbeat_period_s=0.05)).start()
    yield c
    c.close()


def frame(tid: int, pdu: bytes, unit: int = 1, length: int | None = None, proto: int = 0) -> bytes:
    return struct.pack(">HHHB", tid, proto, len(pdu) + 1 if length is None else length, unit) + pdu


class Raw:
    """A Modbus/TCP client of raw bytes."""

    def __init__(self, port: int):
        self.s = socket.create_connection(("127.0.0.1", port), timeout=2.0)

    def send(self, data: bytes) -> None:
        self.s.sendall(data)

    def _exact(self, n: int) -> bytes:
        buf = b""
        while len(buf) < n:
            chunk = self.s.recv(n - len(buf))
            if not chunk:
                return buf
            buf += chunk
        return buf

    def reply(self) -> tuple[int, int, bytes]:
        """(transaction id, unit, PDU) of the next reply."""
        head = self._exact(7)
        assert len(head) == 7, f"connection closed, got {head!r}"
        tid, proto, length, unit = struct.unpack(">HHHB", head)
        assert proto == 0
        return tid, unit, self._exact(length - 1)

    def closed(self) -> bool:
        try:
            return self.s.recv(1) == b""
        except (ConnectionResetError, TimeoutError):
            return True

    def close(self) -> None:
        self.s.close()


def read_pdu(address: int, count: int) -> bytes:
    return struct.pack(">BHH", 3, address, count)


def write_pdu(address: int, values: list[int]) -> bytes:
    return struct.pack(f">BHHB{len(values)}H", 16, address, len(values), 2 * len(values), *values)


def test_every_undocumented_function_code_is_illegal_function(cell):
    """FC 1..127 except 3 and 16, all in one TCP segment: one exception per request, FC|0x80 then 01."""
    for key in ("master", "slave", "robot"):
        raw = Raw(cell.ports[key])
        try:
            fcs = [fc for fc in range(1, 128) if fc not in (3, 16)]
            raw.send(b"".join(frame(fc, bytes([fc]) + b"\x00\x00\x00\x01") for fc in fcs))
            for fc in fcs:
                assert raw.reply() == (fc, 1, bytes([fc | 0x80, 0x01])), fc
        finally:
            raw.close()
    # the coil write (FC 5) that used to fault the master did nothing
    assert cell.call(cell.peers["master"].get_all)["status"] == PeerStatus.READY


@pytest.mark.parametrize("pdu, reply", [
    (read_pdu(0, 0), b"\x83\x03"),
    (read_pdu(0, 126), b"\x83\x03"),
    (read_pdu(0, 2000), b"\x83\x03"),
    (read_pdu(15, 1), b"\x83\x02"),  # master serves 0..14
    (read_pdu(10, 6), b"\x83\x02"),
    (b"\x03\x00", b"\x83\x03"),  # PDU cut short
    (read_pdu(0, 1) + b"\x00", b"\x83\x03"),  # PDU too long
    (write_pdu(8, [1])[:-1], b"\x90\x03"),  # byte count says 2, one byte follows
    (struct.pack(">BHHB", 16, 8, 2, 2) + b"\x00\x01", b"\x90\x03"),  # byte count != 2 x quantity
    (struct.pack(">BHHB", 16, 8, 0, 0), b"\x90\x03"),
    (struct.pack(">BHHB", 16, 0, 124, 248) + b"\x00" * 240, b"\x90\x03"),  # quantity 124 > 123
    (write_pdu(14, [0, 0]), b"\x90\x02"),
    (b"\x06\x00\x08\x00\x01", b"\x86\x01"),  # FC 6 is not documented
    (b"\x80", b"\x80\x01"),
    (b"\xff\x00", b"\xff\x01"),
])
def test_malformed_requests_get_the_exact_exception(cell, pdu, reply):
    raw = Raw(cell.ports["master"])
    try:
        raw.send(frame(7, pdu))
        assert raw.reply() == (7, 1, reply)
        raw.send(frame(8, read_pdu(0, 2)))  # the connection still works
        tid, _, ok = raw.reply()
        assert tid == 8 and ok[:2] == b"\x03\x04"
    finally:
        raw.close()


def test_valid_read_and_write_answers(cell):
    raw = Raw(cell.ports["master"])
    try:
        raw.send(frame(1, write_pdu(10, [5, 1, 9])))
        assert raw.reply() == (1, 1, struct.pack(">BHH", 16, 10, 3))
        raw.send(frame(2, read_pdu(10, 3)))
        assert raw.reply() == (2, 1, b"\x03\x06" + struct.pack(">3H", 5, 1, 9))
    finally:
        raw.close()


def test_pipelined_requests_are_all_answered_in_order(cell):
    raw = Raw(cell.ports["slave"])
    try:
        reqs = [frame(100 + i, read_pdu(0, 3)) for i in range(3)] + [frame(200, b"\x05\x00\x00\xff\x00")]
        raw.send(b"".join(reqs))  # one segment
        got = [raw.reply() for _ in reqs]
        assert [g[0] for g in got] == [100, 101, 102, 200]
        assert all(g[2][:2] == b"\x03\x06" for g in got[:3]) and got[3][2] == b"\x85\x01"
    finally:
        raw.close()


@pytest.mark.parametrize("unit, code", [(9, 0x0B), (247, 0x0B), (0, 0x0A), (248, 0x0A), (255, 0x0A)])
def test_other_unit_ids_get_gateway_exceptions(cell, unit, code):
    raw = Raw(cell.ports["robot"])
    try:
        raw.send(frame(3, read_pdu(128, 4), unit=unit))
        assert raw.reply() == (3, unit, bytes([0x83, code]))
    finally:
        raw.close()


@pytest.mark.parametrize("data", [frame(1, read_pdu(0, 1), length=1), frame(1, read_pdu(0, 1), length=0),
                                  frame(1, read_pdu(0, 1), proto=1), frame(1, read_pdu(0, 1), length=300)])
def test_undelimitable_frames_close_the_connection(cell, data):
    raw = Raw(cell.ports["master"])
    try:
        raw.send(data)
        assert raw.closed()
    finally:
        raw.close()
    raw = Raw(cell.ports["master"])  # the server itself is fine
    try:
        raw.send(frame(1, read_pdu(0, 1)))
        assert raw.reply()[2][:2] == b"\x03\x02"
    finally:
        raw.close()


def test_fault_is_latched_until_fault_reset_and_then_code_is_0(cell):
    link = ModbusPlcLink({k: ("127.0.0.1", p, 1) for k, p in cell.ports.items()}, MAP, LinkTiming())
    try:
        job = link.wait_for_brace(1.0)
        link.write_words("slave", {"scan_job_id": 0})
        link.write_words("slave", {"scan_cmd": 1})  # job id 0: BAD_JOB_ID
        deadline = time.monotonic() + 1.0
        while link._read_words("slave")["status"] != PeerStatus.FAULT and time.monotonic() < deadline:
            time.sleep(0.005)
        st = link._read_words("slave")
        assert (st["status"], st["fault_code"]) == (PeerStatus.FAULT, FaultCode.BAD_JOB_ID)
        link.write_words("slave", {"scan_cmd": 0})
        link.write_words("slave", {"scan_job_id": job})
        link.write_words("slave", {"scan_cmd": 1})  # a FAULTed PLC does not run a pass
        time.sleep(0.1)
        st = link._read_words("slave")
        assert st["status"] == PeerStatus.FAULT and st["scan_ack"] == 0 and st["scan_busy"] == 0
        link.write_words("slave", {"scan_cmd": 0})
        link.reset_fault("slave")
        st = link.state("slave")
        assert (st["status"], st["fault_code"], st["fault_reset"]) == (PeerStatus.READY, 0, 0)
        link.run_scan_axis(job, 1.0)
        st = link.state("slave")
        assert (st["status"], st["fault_code"]) == (PeerStatus.READY, 0)
    finally:
        link.close()


def test_writes_only_from_allowed_clients():
    c = SimCell(MAP, SimBehaviour(brace_delay_s=0.0), write_clients=["10.9.9.0/24"]).start()
    try:
        raw = Raw(c.ports["robot"])
        try:
            raw.send(frame(1, write_pdu(140, [1, 2, 3])))  # the pose block, from 127.0.0.1
            assert raw.reply() == (1, 1, b"\x90\x01")
            raw.send(frame(2, write_pdu(136, [1])))  # the trigger
            assert raw.reply() == (2, 1, b"\x90\x01")
            raw.send(frame(3, read_pdu(136, 1) + b""))  # reading is allowed
            assert raw.reply() == (3, 1, b"\x03\x02\x00\x00")
        finally:
            raw.close()
        assert c.call(c.peers["robot"].read_block, 140, 3) == [0, 0, 0]
    finally:
        c.close()
    allowed = client_filter(["127.0.0.1", "10.0.0.0/8"])
    assert allowed("127.0.0.1") and allowed("10.1.2.3") and allowed("::ffff:10.0.0.1") and not allowed("11.0.0.1")
    with pytest.raises(ValidationError, match="not an IP address"):
        SimPlcParams(write_clients=["robot.local"])


def test_non_loopback_bind_needs_an_explicit_option():
    with pytest.raises(ValidationError, match="not loopback.*allow_remote"):
        SimPlcParams(host="0.0.0.0")
    assert SimPlcParams(host="0.0.0.0", allow_remote=True).allow_remote
    cmd = [sys.executable, "-m", "pipeline_core.cli", "serve", "sim-cell"]
    r = subprocess.run([*cmd, "--host", "0.0.0.0"], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 2 and "--host: 0.0.0.0: host '0.0.0.0' is not loopback" in r.stderr
    assert "--allow-remote" in r.stderr and "Traceback" not in r.stderr
    p = subprocess.Popen([*cmd, "--host", "0.0.0.0", "--allow-remote"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        line = p.stderr.readline()
        assert line.startswith("warning: bound to 0.0.0.0: master PLC (port ")
        assert "slave PLC" in line and "robot Modbus server" in line and "reachable from the network" in line
        assert "accepted only from 127.0.0.0/8, ::1/128" in line
    finally:
        p.terminate()
        p.wait(10)


# ------------------------------------------------------------------ property: any frame gets a valid answer

PDUS = st.one_of(
    st.binary(min_size=1, max_size=20),
    st.builds(read_pdu, st.integers(0, 0xFFFF), st.integers(0, 0xFFFF)),
    st.builds(lambda a, v: write_pdu(a, v), st.integers(0, 0xFFFF), st.lists(st.integers(0, 0xFFFF), max_size=130)),
)


@settings(max_examples=300, derandomize=True, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.integers(0, 255), PDUS)
def test_every_request_pdu_gets_a_response_or_exact_exception(unit, pdu):
    srv = HoldingRegisterServer(1, 0, 14, write_allowed=lambda h: True)
    reply = asyncio.run(srv.handle(unit, pdu, "127.0.0.1"))
    fc = pdu[0]
    if reply[0] & 0x80 or fc >= 0x80:
        assert len(reply) == 2 and reply[0] == (fc | 0x80) & 0xFF
        assert reply[1] in (1, 2, 3, 0x0A, 0x0B)
        if unit != 1:
            assert reply[1] == (0x0B if 1 <= unit <= 247 else 0x0A)
        elif fc not in (3, 16):
            assert reply[1] == 1
    else:
        assert unit == 1 and fc in (3, 16)
        if fc == 3:
            n = struct.unpack(">H", pdu[3:5])[0]
            assert reply[1] == 2 * n and len(reply) == 2 + 2 * n
        else:
            assert reply == pdu[:5]


@settings(max_examples=25, derandomize=True, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.lists(PDUS, min_size=1, max_size=8))
def test_pipelined_random_requests_over_tcp_all_answered(cell_for_property, pdus):
    raw = Raw(cell_for_property.ports["master"])
    try:
        raw.send(b"".join(frame(i, p) for i, p in enumerate(pdus)))
        assert [raw.reply()[0] for _ in pdus] == list(range(len(pdus)))
    finally:
        raw.close()


@pytest.fixture(scope="module")
def cell_for_property():
    c = SimCell(MAP, SimBehaviour(brace_delay_s=60.0), write_clients=["10.255.255.255"]).start()
    yield c
    c.close()


# ------------------------------------------------------------------ the devices' own words

def _owned_by_device(peer: str) -> list[str]:
    return [k for k in MAP.peer_words_pdu(peer) if k not in getattr(MAP, peer).PC_WORDS]


@pytest.mark.parametrize("peer", ["master", "slave", "robot"])
def test_a_client_cannot_write_the_devices_own_words(cell, peer):
    """pymodbus as an independent client: every PLC- or robot-owned word answers exception 2 (illegal data
    address) and keeps its value; a write spanning a PC word and a device word writes neither; the PC's
    words (and the robot's pose block) stay writable."""
    from pymodbus.client import ModbusTcpClient

    words = MAP.peer_words_pdu(peer)
    client = ModbusTcpClient("127.0.0.1", port=cell.ports[peer], timeout=1.0, retries=0)
    assert client.connect()
    try:
        for name in _owned_by_device(peer):
            before = client.read_holding_registers(words[name], count=1, device_id=1).registers[0]
            rr = client.write_registers(words[name], [(before + 7) & 0xFFFF], device_id=1)
            assert rr.isError() and rr.exception_code == 2, (peer, name, rr)
            if name != "heartbeat":  # the program itself moves its heartbeat on
                assert client.read_holding_registers(words[name], count=1, device_id=1).registers[0] == before
        pc, own = words[getattr(MAP, peer).PC_WORDS[0]], words[_owned_by_device(peer)[0]]
        span = range(min(pc, own), max(pc, own) + 1)  # a PC word and a device word in one request
        rr = client.write_registers(span[0], [0] * len(span), device_id=1)
        assert rr.isError() and rr.exception_code == 2
        target = {"master": "result_code", "slave": "scan_job_id", "robot": "pose_valid_mask"}[peer]
        assert not client.write_registers(words[target], [3], device_id=1).isError()
        assert client.read_holding_registers(words[target], count=1, device_id=1).registers == [3]
        if peer == "robot":
            p0 = MAP.pdu(MAP.robot.poses_start)
            assert not client.write_registers(p0, [1, 2, 3], device_id=1).isError()
    finally:
        client.close()


def test_the_link_still_runs_every_handshake_with_owned_words_enforced(cell):
    link = ModbusPlcLink({k: ("127.0.0.1", p, 1) for k, p in cell.ports.items()}, MAP, LinkTiming())
    try:
        job = link.wait_for_brace(1.0)
        link.run_scan_axis(job, 1.0)
        link.send_poses(job, {"horn": [250.0, 200.0, 80.0, 0.0, 3.1416, 0.0]}, 1.0)
        link.report_result(job, True, 0)
    finally:
        link.close()
    assert cell.peers["master"].results == [{"job_id": job, "success": True, "code": 0}]
