"""The PC's heartbeat toward the PLCs over Modbus TCP: the simulated line stops within 0.5 s of a dead PC."""

from __future__ import annotations

import time

import pytest

from earphone_plugins.cellio.regmap import FaultCode, PeerStatus
from earphone_plugins.sim.plc.params import SimBehaviour, SimPlcParams
from pipeline_core.errors import InfrastructureError

pytest.importorskip("pymodbus")


@pytest.fixture
def link():
    from earphone_plugins.sim.plc.cell import SimPlcLink

    lk = SimPlcLink(SimPlcParams(behaviour=SimBehaviour(brace_delay_s=0.0, scan_travel_s=5.0,
                                                        brace_interval_s=0.0)))
    yield lk
    lk.close()


def _image(link, peer):
    return link.cell.call(link.cell.peers[peer].get_all)


def _until(pred, timeout_s):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if pred():
            return True
        time.sleep(0.002)
    return False


def test_pc_heartbeat_runs_during_a_cycle(link):
    job = link.wait_for_brace(2.0)
    beats = link.heartbeat.beats
    assert _until(lambda: link.heartbeat.beats >= beats + 3, 1.0)  # ~0.1 s period
    assert link.heartbeat.failures == 0
    for key in ("master", "slave"):
        assert link.cell.peers[key].pc_seen and link.cell.peers[key].pc_lost_at is None
        assert _image(link, key)["pc_heartbeat"] == link.heartbeat.count or link.heartbeat.alive
    link.report_result(job, True, 0)


def test_killed_pc_heartbeat_stops_the_line_within_half_a_second(link):
    job = link.wait_for_brace(2.0)
    link.write_words("slave", {"scan_job_id": job})
    link.write_words("slave", {"scan_cmd": 1})
    link.wait("slave", lambda s: s["scan_busy"] == 1, 1.0, "scan_busy=1")  # a 5 s pass is under way
    link.heartbeat.stop()  # the PC hangs: its heartbeat thread is gone, nothing else writes pc_heartbeat
    t_dead = time.monotonic()
    slave, master = link.cell.peers["slave"], link.cell.peers["master"]
    assert _until(lambda: slave.pc_lost_at is not None and master.pc_lost_at is not None, 1.0)
    assert slave.pc_lost_at - t_dead < 0.5 and master.pc_lost_at - t_dead < 0.5
    img = _image(link, "slave")
    assert (img["status"], img["fault_code"], img["scan_busy"]) == (PeerStatus.FAULT, FaultCode.PC_HEARTBEAT_LOST, 0)
    img = _image(link, "master")
    assert (img["status"], img["fault_code"], img["brace_ready"]) == (PeerStatus.FAULT, FaultCode.PC_HEARTBEAT_LOST, 0)
    with pytest.raises(InfrastructureError, match=r"slave PLC .* reports FAULT, fault code 9 \(PC_HEARTBEAT_LOST\)"):
        link.state("slave")
    time.sleep(0.1)  # the axis stays stopped
    assert _image(link, "slave")["scan_done"] == 0


def test_line_resumes_when_a_pc_heartbeat_comes_back(link):
    from earphone_plugins.cellio.link import PcHeartbeat
    from earphone_plugins.cellio.peer import ModbusPeer

    link.wait_for_brace(2.0)
    link.heartbeat.stop()
    master = link.cell.peers["master"]
    assert _until(lambda: master.pc_lost_at is not None, 1.0)
    port = link.cell.ports["master"]
    hb = PcHeartbeat({"master": (ModbusPeer("master PLC", "127.0.0.1", port, 1, link.timing),
                                 link.regmap.pdu(link.regmap.master.pc_heartbeat))}, 0.05)
    try:
        assert _until(lambda: master.pc_lost_at is None, 1.0)
        assert _until(lambda: _image(link, "master")["brace_ready"] == 1, 1.0)  # a new brace for the new PC
        assert _image(link, "master")["status"] == PeerStatus.READY
    finally:
        hb.stop()
