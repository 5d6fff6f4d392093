"""`pipeline serve sim-cell` as a separate process: a PLC-side client completes a cycle against it."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from earphone_plugins.cellio.link import ModbusPlcLink
from earphone_plugins.cellio.params import LinkTiming
from earphone_plugins.cellio.regmap import RegisterMap

PIPELINE = str(Path(sys.executable).with_name("pipeline"))


def _start(*args):
    proc = subprocess.Popen([PIPELINE, "serve", "sim-cell", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    ports, lines = {}, []
    deadline = time.monotonic() + 20
    while len(ports) < 3 and time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        m = re.match(r"(master PLC|slave PLC|robot Modbus server): 127\.0\.0\.1:(\d+) unit 1", line)
        if m:
            ports[m.group(1)] = int(m.group(2))
    return proc, ports, lines


def test_serve_sim_cell_runs_a_cycle_and_stops_on_ctrl_c():
    proc, ports, lines = _start("--scan-travel-s", "0.02", "--brace-interval-s", "0.0")
    try:
        assert len(ports) == 3, lines
        keys = {"master": "master PLC", "slave": "slave PLC", "robot": "robot Modbus server"}
        link = ModbusPlcLink({k: ("127.0.0.1", ports[v], 1) for k, v in keys.items()}, RegisterMap(), LinkTiming())
        try:
            job = link.wait_for_brace(2.0)
            link.run_scan_axis(job, 2.0)
            link.send_poses(job, {"horn": [1.0, 2.0, 3.0, 0.0, 0.0, 0.0]}, 1.0)
            link.report_result(job, True, 0)
        finally:
            link.close()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=10)
        assert proc.returncode == 0, err
        assert f"result: job {job} success=True code=0" in out and "stopping" in out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def test_serve_sim_cell_port_in_use_exits_3_naming_the_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        proc = subprocess.run([PIPELINE, "serve", "sim-cell", "--port", str(port)], capture_output=True, text=True,
                              timeout=20)
    assert proc.returncode == 3
    assert "could not listen on 127.0.0.1" in proc.stderr and str(port) in proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize("bad", [["--port", "70000"], ["--port", "abc"]])
def test_serve_sim_cell_bad_port_is_exit_2(bad):
    proc = subprocess.run([PIPELINE, "serve", "sim-cell", *bad], capture_output=True, text=True, timeout=20)
    assert proc.returncode == 2 and "--port" in proc.stderr
