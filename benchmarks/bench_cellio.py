"""Cell I/O soak: >= 10,000 Modbus handshakes on loopback against the simulated PLCs and robot
registers, with round-trip latency percentiles beside a bare pymodbus read measured on the same
servers in the same process; dead-peer detection against pymodbus defaults; the simulated servers'
throughput with 50 concurrent pymodbus clients beside one client; Net F/T stream.

    OMP_NUM_THREADS=1 python -m benchmarks.bench_cellio [--quick] [--handshakes N]
"""

from __future__ import annotations

import argparse
import contextlib
import socket
import threading
import time

import numpy as np

from benchmarks.common import Figure, print_table

POSES = {"left_housing": [412.3, -118.0, 31.2, 0.012, 3.1, -2.718], "horn": [250.0, 200.0, 80.0, 0.0, 3.1416, 0.0]}


def _pct(xs, q):
    return float(np.percentile(np.asarray(xs) * 1000.0, q))


def soak(handshakes: int) -> tuple[dict[str, list[float]], list[float], int, float]:
    """Run full cycles (4 handshakes each); returns latencies per handshake, bare reads, errors, wall."""
    from pymodbus.client import ModbusTcpClient

    from earphone_plugins.sim.plc.cell import SimPlcLink
    from earphone_plugins.sim.plc.params import SimBehaviour, SimPlcParams
    from pipeline_core.errors import PipelineError

    params = SimPlcParams(behaviour=SimBehaviour(brace_delay_s=0.0, brace_interval_s=0.0, scan_travel_s=0.0))
    link = SimPlcLink(params)
    errors = 0
    try:
        # baseline: one bare read of the same 13 control words, same server, same process
        lo, n = params.register_map.block_pdu("master")
        bare_client = ModbusTcpClient("127.0.0.1", port=link.cell.ports["master"], timeout=0.5, retries=0)
        bare_client.connect()
        bare = []
        for _ in range(max(1000, handshakes // 4)):
            t0 = time.perf_counter()
            rr = bare_client.read_holding_registers(lo, count=n, device_id=1)
            bare.append(time.perf_counter() - t0)
            errors += rr.isError()
        bare_client.close()
        t_start = time.perf_counter()
        cycles = (handshakes + 3) // 4
        for _ in range(cycles):
            try:
                job = link.wait_for_brace(2.0)
                link.run_scan_axis(job, 2.0)
                link.send_poses(job, POSES, 2.0)
                link.report_result(job, True, 0)
            except PipelineError as exc:
                errors += 1
                print(f"soak error: {exc}")
                break
        wall = time.perf_counter() - t_start
        results = link.cell.peers["master"].results
        if len(results) != cycles or any(not r["success"] for r in results):
            errors += 1
        return link.latencies_s, bare, errors, wall
    finally:
        link.close()


def concurrent_reads(port: int, address: int, count: int, clients: int, reads: int,
                     timeout_s: float = 5.0) -> tuple[int, int, float]:
    """``clients`` pymodbus clients, one thread and connection each, all reading ``reads`` times at once
    from ``port``; returns (reads answered with ``count`` registers, errors, wall s from the common start)."""
    from pymodbus.client import ModbusTcpClient
    from pymodbus.exceptions import ModbusException

    from earphone_plugins.cellio.peer import quiet_pymodbus

    quiet_pymodbus()
    start = threading.Barrier(clients + 1)
    done, errors = [0] * clients, [0] * clients

    def client(i: int) -> None:
        c = ModbusTcpClient("127.0.0.1", port=port, timeout=timeout_s, retries=0)
        try:
            c.connect()
            start.wait()
            for _ in range(reads):
                try:
                    rr = c.read_holding_registers(address, count=count, device_id=1)
                except ModbusException:
                    errors[i] += 1
                    continue
                if rr.isError() or len(rr.registers) != count:
                    errors[i] += 1
                else:
                    done[i] += 1
        finally:
            c.close()

    threads = [threading.Thread(target=client, args=(i,), name=f"bench-client-{i}") for i in range(clients)]
    for t in threads:
        t.start()
    start.wait()
    t0 = time.perf_counter()
    for t in threads:
        t.join()
    return sum(done), sum(errors), time.perf_counter() - t0


def server_throughput(clients: int, reads: int) -> tuple[float, int, float, int]:
    """Reads/s of the simulated master PLC (``pipeline serve sim-cell``, a process of its own, as a PLC is
    another machine) with ``clients`` concurrent clients and with one (same reads in all), and the errors
    of each."""
    import re
    import signal
    import subprocess
    import sys
    from pathlib import Path

    from earphone_plugins.cellio.regmap import RegisterMap

    lo, n = RegisterMap().block_pdu("master")
    proc = subprocess.Popen([str(Path(sys.executable).with_name("pipeline")), "serve", "sim-cell"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert proc.stdout is not None
        port = None
        for line in proc.stdout:  # the master's address comes first
            m = re.match(r"master PLC: 127\.0\.0\.1:(\d+) ", line)
            if m:
                port = int(m.group(1))
                break
        if port is None:
            raise RuntimeError("pipeline serve sim-cell printed no master address")
        one_done, one_err, one_wall = concurrent_reads(port, lo, n, 1, clients * reads)
        many_done, many_err, many_wall = concurrent_reads(port, lo, n, clients, reads)
        return many_done / many_wall, many_err, one_done / one_wall, one_err
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def dead_peer_s(timeout_s: float, retries: int) -> float:
    """Time until a client notices a peer that accepts the connection and never answers."""
    from pymodbus.client import ModbusTcpClient
    from pymodbus.exceptions import ModbusException

    from earphone_plugins.cellio.peer import quiet_pymodbus

    quiet_pymodbus()
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    client = ModbusTcpClient("127.0.0.1", port=srv.getsockname()[1], timeout=timeout_s, retries=retries)
    try:
        client.connect()
        t0 = time.perf_counter()
        with contextlib.suppress(ModbusException):  # the timeout is what is measured
            client.read_holding_registers(0, count=1, device_id=1)
        return time.perf_counter() - t0
    finally:
        client.close()
        srv.close()


def netft_stream(seconds: float, rate_hz: float = 1000.0) -> tuple[float, int, int]:
    from earphone_plugins.cellio.netft import NetFtSensor
    from earphone_plugins.cellio.netft_emulator import RdtEmulator
    from earphone_plugins.cellio.params import NetFtParams

    emu = RdtEmulator(rate_hz=rate_hz)
    try:
        s = NetFtSensor(NetFtParams(host=emu.host, port=emu.port, config_url=emu.config_url))
        r0, t0 = s.received, time.perf_counter()
        sent0 = emu.sent
        time.sleep(seconds)
        got, sent = s.received - r0, emu.sent - sent0
        wall = time.perf_counter() - t0
        s.close()
        return got / wall, got, sent
    finally:
        emu.close()


def collect(quick: bool = False, handshakes: int | None = None) -> list[Figure]:
    from earphone_plugins.cellio.params import LinkTiming

    n = handshakes or (1000 if quick else 10_000)
    lat, bare, errors, wall = soak(n)
    done = sum(len(v) for v in lat.values())
    figs = [Figure("cellio", f"handshakes completed (of {n})", done, "", "requested", n, better="higher",
                   target=">= 10,000 in the full run"),
            Figure("cellio", "soak errors", errors, "", "", None, target="0"),
            Figure("cellio", "handshake rate", done / wall, "1/s", "bare reads/s", 1.0 / float(np.mean(bare)),
                   better="higher")]
    for q in (50, 95, 99):
        figs.append(Figure("cellio", f"bare pymodbus read p{q}", _pct(bare, q), "ms", "", None))
    for name, xs in lat.items():
        for q in (50, 95, 99, 100):
            figs.append(Figure("cellio", f"{name} handshake p{q if q < 100 else 'max'}", _pct(xs, q), "ms",
                               f"bare read p{min(q, 99)}", _pct(bare, min(q, 99)),
                               target="" if name != "scan" else "travel 0 s"))
    t = LinkTiming()
    ours = dead_peer_s(t.timeout_s, t.retries)
    default = dead_peer_s(3.0, 3) if not quick else None
    figs.append(Figure("cellio", "dead peer detected after", ours, "s", "pymodbus defaults (3 s, 3 retries)",
                       default, target="< 0.5 s"))
    clients = 50
    many, many_err, one, one_err = server_throughput(clients, 20 if quick else 100)
    figs.append(Figure("cellio", f"sim PLC reads/s, {clients} concurrent clients", many, "1/s",
                       "reads/s, 1 client", one, better="higher"))
    figs.append(Figure("cellio", f"sim PLC read errors, {clients} concurrent clients", many_err + one_err, "",
                       "", None, target="0"))
    rate, got, sent = netft_stream(0.5 if quick else 2.0)
    figs.append(Figure("cellio", "Net F/T records received / s (1 kHz emulator)", rate, "1/s", "records sent / s",
                       rate * sent / max(got, 1), better="higher"))
    return figs


def main() -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.bench_cellio")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--handshakes", type=int, default=None)
    a = ap.parse_args()
    print_table(collect(a.quick, a.handshakes), "cellio benchmark")


if __name__ == "__main__":
    main()
