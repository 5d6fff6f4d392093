"""Net F/T client over real UDP against the RDT emulator (and its netftapi2.xml over HTTP)."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest
from cellio_helpers import free_port, wrench_const

from earphone_plugins.cellio.netft import NetFtSensor
from earphone_plugins.cellio.netft_emulator import RdtEmulator
from earphone_plugins.cellio.params import NetFtParams
from earphone_plugins.cellio.rdt import CMD_SET_SOFTWARE_BIAS, CMD_START_REALTIME, CMD_STOP, seq_delta
from pipeline_core.errors import InfrastructureError

W = [1.5, -2.25, 10.0, 0.125, -0.05, 0.02]


@pytest.fixture
def emu():
    e = RdtEmulator(rate_hz=500, counts_per_force=1_000_000, counts_per_torque=250_000, wrench_fn=wrench_const(W))
    yield e
    e.close()


def _params(e, **kw):
    return NetFtParams(host=e.host, port=e.port, config_url=e.config_url, **kw)


def _wait(pred, timeout=1.0):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if pred():
            return True
        time.sleep(0.005)
    return False


def test_counts_per_unit_from_netftapi2_xml_scale_the_wrench(emu):
    s = NetFtSensor(_params(emu))
    try:
        assert (s.counts_per_force, s.counts_per_torque) == (1_000_000, 250_000)
        w = s.read()
        np.testing.assert_allclose(w.wrench, W, atol=1e-5)
        assert w.status == 0 and not w.overload
        first = w.seq
        assert _wait(lambda: s.read().seq > first + 5)
        assert emu.commands.count(CMD_START_REALTIME) == 3  # sent more than once: UDP may lose one
    finally:
        s.close()
    assert _wait(lambda: emu.commands[-1] == CMD_STOP)  # the emulator takes it on its next loop


def test_counts_from_recipe_override_the_box(emu):
    s = NetFtSensor(NetFtParams(host=emu.host, port=emu.port, counts_per_force=500_000, counts_per_torque=250_000,
                                config_url="http://127.0.0.1:1/never-fetched"))
    try:
        np.testing.assert_allclose(s.read().wrench[:3], np.array(W[:3]) * 2, atol=1e-5)
    finally:
        s.close()


def test_loss_and_reordering_are_counted_and_old_records_dropped(emu):
    s = NetFtSensor(_params(emu, max_loss_fraction=0.9))
    try:
        emu.drop_every, emu.swap_every = 10, 7
        base_lost, base_ooo = s.lost, s.out_of_order
        seqs = set()
        t_end = time.monotonic() + 0.4
        while time.monotonic() < t_end:
            seqs.add(s.read().seq)
            time.sleep(0.002)
        assert s.lost - base_lost >= 10
        assert s.out_of_order - base_ooo >= 5
        ordered = sorted(seqs)
        assert all(b > a for a, b in zip(ordered, ordered[1:]))
    finally:
        s.close()


def test_status_word_is_passed_to_the_sample(emu):
    s = NetFtSensor(_params(emu))
    try:
        emu.status_word = 0x80010000
        assert _wait(lambda: s.read().status == 0x80010000)
    finally:
        s.close()


def test_stale_stream_raises_naming_the_box(emu):
    s = NetFtSensor(_params(emu, stale_timeout_s=0.03))
    try:
        emu.silent = True
        time.sleep(0.08)
        with pytest.raises(InfrastructureError, match=rf"Net F/T at 127.0.0.1:{emu.port}: .*ms old.*stream stopped"):
            s.read()
    finally:
        s.close()


def test_rebooted_box_is_restarted_with_backoff_and_resynchronised(emu):
    s = NetFtSensor(_params(emu, stale_timeout_s=0.03))
    try:
        assert _wait(lambda: s.read().seq > 100)
        emu.deaf = True  # booting: ignores the start requests
        emu.reboot()  # stream stops, sequence restarts at 0
        time.sleep(0.1)
        with pytest.raises(InfrastructureError, match="stream stopped"):
            s.read()  # stale data is never served while it is down
        emu.deaf = False
        assert _wait(lambda: not _raises(s) and s.read().seq < 100, timeout=1.0)
        assert s.restarts >= 1 and s.resyncs == 1
        np.testing.assert_allclose(s.read().wrench, W, atol=1e-5)
    finally:
        s.close()


def test_high_loss_rate_is_a_fault(emu):
    s = NetFtSensor(_params(emu, loss_window=50, max_loss_fraction=0.2))
    try:
        emu.drop_every = 2
        assert _wait(lambda: _raises(s), timeout=1.5)
        with pytest.raises(InfrastructureError, match=r"lost \d+ of \d+ RDT records"):
            s.read()
    finally:
        s.close()


def _raises(s) -> bool:
    try:
        s.read()
    except InfrastructureError:
        return True
    return False


def test_garbage_datagrams_are_not_taken_as_samples(emu):
    s = NetFtSensor(_params(emu, stale_timeout_s=0.05))
    try:
        emu.garbage = True
        assert _wait(lambda: s.malformed > 3)
        time.sleep(0.06)
        with pytest.raises(InfrastructureError, match="stream stopped"):
            s.read()
    finally:
        s.close()


def test_bias_command_tares_on_the_box(emu):
    s = NetFtSensor(_params(emu))
    try:
        s.bias()
        assert CMD_SET_SOFTWARE_BIAS in emu.commands
        assert _wait(lambda: np.allclose(s.read().wrench, 0, atol=1e-6))
    finally:
        s.close()


def test_no_box_is_detected_at_start():
    port = free_port()
    t0 = time.monotonic()
    with pytest.raises(InfrastructureError, match=rf"Net F/T at 127.0.0.1:{port}: (port unreachable|no RDT record)"):
        NetFtSensor(NetFtParams(host="127.0.0.1", port=port, counts_per_force=1e6, counts_per_torque=1e6))
    assert time.monotonic() - t0 < 0.5


def test_box_that_never_streams_times_out():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))  # listens, never answers
    try:
        with pytest.raises(InfrastructureError, match="no RDT record within 0.1 s"):
            NetFtSensor(NetFtParams(host="127.0.0.1", port=sock.getsockname()[1], counts_per_force=1e6,
                                    counts_per_torque=1e6, start_timeout_s=0.1))
    finally:
        sock.close()


@pytest.mark.parametrize("xml, msg", [
    ("<netft><cfgcpt>1000000</cfgcpt></netft>", "element <cfgcpf> is missing"),
    ("<netft><cfgcpf>-5</cfgcpf><cfgcpt>1</cfgcpt></netft>",
     "<cfgcpf> is '-5', expected counts per unit from 1 to 1e\\+09"),
    ("<netft><cfgcpf>", "not valid XML"),
])
def test_bad_netftapi2_xml_is_named(xml, msg):
    e = RdtEmulator(rate_hz=200, xml_override=xml)
    try:
        with pytest.raises(InfrastructureError, match=msg):
            NetFtSensor(NetFtParams(host=e.host, port=e.port, config_url=e.config_url))
    finally:
        e.close()


def test_unreachable_config_url_suggests_recipe_counts():
    with pytest.raises(InfrastructureError, match="cannot fetch.*counts_per_force"):
        NetFtSensor(NetFtParams(host="127.0.0.1", port=free_port(), config_url=f"http://127.0.0.1:{free_port()}/x",
                                http_timeout_s=0.2))


def test_sequence_wraps_at_32_bits():
    assert seq_delta(0, 2**32 - 1) == 1
    assert seq_delta(5, 7) == -2
    assert seq_delta(7, 7) == 0


def test_ft_sequence_counts_the_boxs_internal_samples_not_records(emu):
    """A plain UDP client: rdt_sequence steps by one per record, ft_sequence by the 7 kHz internal samples
    between records (about 14 at 500 Hz), tracking the wall clock; a reboot restarts it from 0."""
    import struct

    from earphone_plugins.cellio.netft_emulator import INTERNAL_RATE_HZ

    def stream(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.settimeout(1.0)
        s.sendto(struct.pack(">HHI", 0x1234, 0x0002, n), (emu.host, emu.port))
        got = []
        for _ in range(n):
            rdt_seq, ft_seq, _status, *_ = struct.unpack(">IIIiiiiii", s.recv(64))
            got.append((time.monotonic(), rdt_seq, ft_seq))
        s.close()
        return got

    got = stream(100)
    rdt_steps = {b[1] - a[1] for a, b in zip(got, got[1:])}
    ft_steps = [b[2] - a[2] for a, b in zip(got, got[1:])]
    assert rdt_steps == {1}
    assert min(ft_steps) >= 0 and float(np.median(ft_steps)) >= 7  # 14 internal samples per 2 ms record
    elapsed_s = got[-1][0] - got[0][0]
    assert (got[-1][2] - got[0][2]) / INTERNAL_RATE_HZ == pytest.approx(elapsed_s, abs=0.05 + 0.1 * elapsed_s)
    emu.reboot()
    assert stream(1)[0][2] < 0.5 * INTERNAL_RATE_HZ  # counted from the power cycle, not from before
