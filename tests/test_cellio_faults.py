"""Every Modbus fault of issue 7 §4 over real sockets: each a clear error naming the peer."""

from __future__ import annotations

import time

import pytest
from cellio_helpers import GarbageServer, TcpProxy, free_port, short_reply

from earphone_plugins.cellio.link import ModbusPlcLink
from earphone_plugins.cellio.params import DEAD_PEER_BUDGET_S, LinkTiming
from earphone_plugins.cellio.regmap import FaultCode, RegisterMap
from earphone_plugins.sim.plc.cell import SimCell
from earphone_plugins.sim.plc.params import SimBehaviour
from pipeline_core.errors import InfrastructureError

POSES = {"horn": [250.0, 200.0, 80.0, 0.0, 3.1416, 0.0]}
DEAD_PEER_S = 0.5


@pytest.fixture
def cell():
    c = SimCell(RegisterMap(), SimBehaviour(brace_delay_s=0.0, brace_interval_s=0.0, scan_travel_s=0.02,
                                            heartbeat_period_s=0.03)).start()
    yield c
    c.close()


@pytest.fixture
def proxied(cell):
    """A link whose three connections run through fault proxies."""
    proxies = {k: TcpProxy(("127.0.0.1", p)) for k, p in cell.ports.items()}
    link = ModbusPlcLink({k: ("127.0.0.1", px.port, 1) for k, px in proxies.items()}, RegisterMap(),
                         LinkTiming(heartbeat_timeout_s=0.2))
    yield link, proxies
    link.close()
    for px in proxies.values():
        px.close()


def _timed_error(fn, match):
    t0 = time.monotonic()
    with pytest.raises(InfrastructureError, match=match) as info:
        fn()
    return time.monotonic() - t0, str(info.value)


def test_server_down_at_start_is_named_within_half_a_second(cell):
    port = free_port()
    endpoints = {"master": ("127.0.0.1", cell.ports["master"], 1), "slave": ("127.0.0.1", port, 1),
                 "robot": ("127.0.0.1", cell.ports["robot"], 1)}
    dt, _ = _timed_error(lambda: ModbusPlcLink(endpoints, RegisterMap(), LinkTiming()),
                         rf"slave PLC at 127.0.0.1:{port} \(unit 1\): cannot connect")
    assert dt < DEAD_PEER_S


def test_silent_peer_is_detected_within_half_a_second(proxied):
    link, proxies = proxied
    job = link.wait_for_brace(1.0)
    proxies["slave"].blackhole = True
    dt, msg = _timed_error(lambda: link.run_scan_axis(job, 5.0), r"slave PLC at .*: no reply to read of slave control")
    assert dt < DEAD_PEER_S, msg


def test_slow_peer_is_reported(proxied):
    link, proxies = proxied
    link.wait_for_brace(1.0)
    proxies["master"].delay_s = 0.4
    dt, _ = _timed_error(lambda: link.state("master"), r"master PLC at .*(no reply|late reply)")
    assert dt < DEAD_PEER_S


def test_slow_handshake_names_what_was_awaited(cell):
    cell.behaviour.robot_ack_delay_s = 0.5
    link = ModbusPlcLink({k: ("127.0.0.1", p, 1) for k, p in cell.ports.items()}, RegisterMap(), LinkTiming())
    try:
        job = link.wait_for_brace(1.0)
        _timed_error(lambda: link.send_poses(job, POSES, 0.1),
                     rf"robot Modbus server at .*: pose_ack={job} not seen within 0.10 s .*pose_trigger=1")
    finally:
        link.close()


def test_modbus_exception_response_is_an_error_not_a_value(proxied, cell):
    link, _ = proxied
    cell.peers["master"].exception_code = 6
    _timed_error(lambda: link.wait_for_brace(1.0),
                 r"master PLC at .*: answered read of master control words .* with Modbus exception 6 \(DEVICE_BUSY\)")
    cell.peers["master"].exception_code = None  # the PLC program kept running: the line recovers
    assert link.wait_for_brace(1.0) == 1


def test_register_outside_the_device_is_illegal_address(cell):
    link = ModbusPlcLink({k: ("127.0.0.1", p, 1) for k, p in cell.ports.items()}, RegisterMap(), LinkTiming())
    try:
        _timed_error(lambda: link.peers["robot"].read(300, 2, "a register the UR does not have"),
                     r"Modbus exception 2 \(ILLEGAL_ADDRESS\)")
    finally:
        link.close()


def test_connection_dropped_between_requests_reconnects(proxied):
    link, proxies = proxied
    job = link.wait_for_brace(1.0)
    proxies["slave"].cut()
    link.run_scan_axis(job, 1.0)  # reconnects with backoff and finishes the handshake
    assert link.peers["slave"].stats["reconnects"] >= 1
    assert proxies["slave"].accepted >= 2


def test_connection_dropped_for_good_mid_cycle_is_named(proxied):
    link, proxies = proxied
    job = link.wait_for_brace(1.0)
    link.run_scan_axis(job, 1.0)
    proxies["robot"].refuse = True
    proxies["robot"].cut()
    dt, _ = _timed_error(lambda: link.send_poses(job, POSES, 1.0),
                         r"robot Modbus server at .*: connection lost during .*3 reconnect attempts failed")
    assert dt < DEAD_PEER_S


@pytest.mark.parametrize("reply, match", [
    (lambda req: b"\xde\xad\xbe\xef\x00\x01\x02\x03", r"sent 8 bytes .* not a valid Modbus/TCP frame: de ad be ef"),
    (short_reply, r"answered a read of 15 registers at 0 with 1 registers \(malformed reply\)"),
])
def test_malformed_frames_are_named(reply, match):
    bad = GarbageServer(reply)
    good = SimCell(RegisterMap(), SimBehaviour()).start()
    try:
        endpoints = {k: ("127.0.0.1", p, 1) for k, p in good.ports.items()}
        endpoints["master"] = ("127.0.0.1", bad.port, 1)
        link = ModbusPlcLink(endpoints, RegisterMap(), LinkTiming())
        try:
            dt, _ = _timed_error(lambda: link.wait_for_brace(1.0), rf"master PLC at 127.0.0.1:{bad.port} .*{match}")
            assert dt < DEAD_PEER_S
        finally:
            link.close()
    finally:
        good.close()
        bad.close()


def test_stuck_heartbeat_means_the_plc_program_stopped():
    """The master's heartbeat frozen: named within 0.5 s. The PLCs' own watch of the PC's heartbeat must not
    fire first on a loaded machine, so here it has its widest limit and the PC beats every 20 ms (25 beats per
    limit, where a starved thread once let the 0.3 s default lapse between 0.1 s beats)."""
    cell = SimCell(RegisterMap(), SimBehaviour(brace_delay_s=0.0, brace_interval_s=0.0, scan_travel_s=0.02,
                                               heartbeat_period_s=0.03, pc_heartbeat_timeout_s=DEAD_PEER_BUDGET_S)
                   ).start()
    link = ModbusPlcLink({k: ("127.0.0.1", p, 1) for k, p in cell.ports.items()}, RegisterMap(),
                         LinkTiming(heartbeat_timeout_s=0.2, pc_heartbeat_period_s=0.02))
    try:
        link.wait_for_brace(1.0)  # job 1 taken; the next brace never comes because no result is reported
        cell.peers["master"].freeze_heartbeat = True
        dt, _ = _timed_error(lambda: link.wait_for_brace(5.0),
                             r"master PLC at .*: heartbeat stuck at \d+ for 0\.2\d s")
        assert dt < DEAD_PEER_S
    finally:
        link.close()
        cell.close()


def test_peer_fault_code_is_reported_by_name(cell):
    cell.behaviour.slave_fault_code = FaultCode.AXIS_FAULT
    link = ModbusPlcLink({k: ("127.0.0.1", p, 1) for k, p in cell.ports.items()}, RegisterMap(), LinkTiming())
    try:
        job = link.wait_for_brace(1.0)
        _timed_error(lambda: link.run_scan_axis(job, 1.0),
                     r"slave PLC at .*: reports FAULT, fault code 2 \(AXIS_FAULT\)")
    finally:
        link.close()


def test_wrong_unit_id_is_an_exception_reply(cell):
    link = ModbusPlcLink({k: ("127.0.0.1", p, 9 if k == "slave" else 1) for k, p in cell.ports.items()},
                         RegisterMap(), LinkTiming())
    try:
        _timed_error(lambda: link.state("slave"),
                     r"slave PLC at .*\(unit 9\).*Modbus exception 11 \(GATEWAY_NO_RESPONSE\)")
    finally:
        link.close()
