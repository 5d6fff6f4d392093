"""`pipeline serve sim-cell` as a separate process: a PLC-side client completes a cycle against it."""

from __future__ import annotations

import os
import queue
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from earphone_plugins.cellio.link import ModbusPlcLink
from earphone_plugins.cellio.params import LinkTiming
from earphone_plugins.cellio.regmap import RegisterMap

PIPELINE = str(Path(sys.executable).with_name("pipeline"))

#: `serve sim-cell` is a process of its own: on a loaded machine its replies may come later than the link's
#: dead-peer budget (0.5 s, tested in test_cellio_faults.py). What these tests check is the command, so their
#: link waits up to 2 s per request (built past the budget's validator on purpose).
PATIENT = LinkTiming.model_construct(**{**LinkTiming().model_dump(), "timeout_s": 1.0, "retries": 1})


def _start(*args, timeout_s: float = 20.0):
    """Start the server; returns (process, ports by peer name, lines read so far, line queue).
    Output is read by a thread, so a server that prints less than expected cannot hang the test."""
    # the child gets Ctrl-C's default action: a library imported into the test process may have set SIGINT to
    # "ignored", which a child inherits (and Python then installs no KeyboardInterrupt handler)
    proc = subprocess.Popen([PIPELINE, "serve", "sim-cell", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    lines_q: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines_q.put(line) for line in proc.stdout], daemon=True).start()
    ports, lines = {}, []
    deadline = time.monotonic() + timeout_s
    while len(ports) < 4 and time.monotonic() < deadline:
        try:
            line = lines_q.get(timeout=max(0.01, deadline - time.monotonic()))
        except queue.Empty:
            break
        lines.append(line)
        m = re.match(r"(master PLC|slave PLC|robot Modbus server): 127\.0\.0\.1:(\d+) unit \d+", line)
        if m:
            ports[m.group(1)] = int(m.group(2))
        if line.startswith("register map:"):
            break
    return proc, ports, lines, lines_q


def _stop(proc) -> None:
    """Ctrl-C, then wait (stdout belongs to the reader thread: no communicate()); 30 s, as a loaded
    2-core machine needed more than 10 s once."""
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def iter_queue(q: queue.Queue, timeout_s: float = 0.5):
    while True:
        try:
            yield q.get(timeout=timeout_s)
        except queue.Empty:
            return


def test_serve_sim_cell_runs_a_cycle_and_stops_on_ctrl_c():
    proc, ports, lines, lines_q = _start("--scan-travel-s", "0.02", "--brace-interval-s", "0.0")
    try:
        assert len(ports) == 3, lines
        keys = {"master": "master PLC", "slave": "slave PLC", "robot": "robot Modbus server"}
        link = ModbusPlcLink({k: ("127.0.0.1", ports[v], 1) for k, v in keys.items()}, RegisterMap(), PATIENT)
        try:
            job = link.wait_for_brace(2.0)
            link.run_scan_axis(job, 2.0)
            link.send_poses(job, {"horn": [1.0, 2.0, 3.0, 0.0, 0.0, 0.0]}, 1.0)
            link.report_result(job, True, 0)
        finally:
            link.close()
        _stop(proc)
        out = "".join(iter_queue(lines_q))
        assert proc.returncode == 0, proc.stderr.read()
        assert f"result: job {job} success=True code=0" in out and "stopping" in out
    finally:
        if proc.poll() is None:
            _stop(proc)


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


def test_serve_sim_cell_takes_the_register_map_from_a_recipe(tmp_path):
    d = RegisterMap()
    shifted = {peer: {k: v + 1 for k, v in getattr(d, peer).model_dump().items()}
               for peer in ("master", "slave", "robot")}
    regmap = RegisterMap(addressing_base=1, pose_encoding="float32", float_word_order="little", **shifted)
    recipe = tmp_path / "line.yaml"
    recipe.write_text(yaml.safe_dump({
        "schema_version": 3, "name": "line", "stages": [{"kind": "scanner", "plugin": "line_scan"}],
        "cell": {"line_scanner": {"plugin": "sim_laser"}, "robot": {"plugin": "sim_ur5"},
                 "plc": {"plugin": "modbus_plc", "params": {
                     "master": {"host": "10.0.0.20", "unit_id": 3}, "slave": {"host": "10.0.0.21"},
                     "robot": {"host": "10.0.0.10"}, "register_map": regmap.model_dump()}}},
        "guard": {"plugin": "wrench_guard"}}))
    proc, ports, lines, _ = _start("--recipe", str(recipe), "--scan-travel-s", "0.0", "--unit-id", "3")
    try:
        assert len(ports) == 3, lines
        assert "unit 3" in lines[0]
        assert "addressing base 1, poses float32 (little word order)" in lines[-1]
        keys = {"master": "master PLC", "slave": "slave PLC", "robot": "robot Modbus server"}
        link = ModbusPlcLink({k: ("127.0.0.1", ports[v], 3) for k, v in keys.items()}, regmap, PATIENT)
        try:
            job = link.wait_for_brace(3.0)
            link.run_scan_axis(job, 2.0)
            link.send_poses(job, {"horn": [1.0, 2.0, 3.0, 0.0, 0.0, 0.0]}, 1.0)
        finally:
            link.close()
    finally:
        _stop(proc)


def test_serve_sim_cell_recipe_without_plc_is_exit_2(tmp_path):
    recipe = tmp_path / "noplc.yaml"
    recipe.write_text("schema_version: 3\nname: x\ncell: {line_scanner: {plugin: sim_laser}}\n"
                      "stages: [{kind: scanner, plugin: line_scan}]\n")
    proc = subprocess.run([PIPELINE, "serve", "sim-cell", "--recipe", str(recipe)], capture_output=True, text=True,
                          timeout=30)
    assert proc.returncode == 2
    assert f"{recipe}: cell.plc: no sim_plc or modbus_plc block" in proc.stderr


@pytest.mark.parametrize("bad", [["--port", "70000"], ["--port", "abc"]])
def test_serve_sim_cell_bad_port_is_exit_2(bad):
    proc = subprocess.run([PIPELINE, "serve", "sim-cell", *bad], capture_output=True, text=True, timeout=20)
    assert proc.returncode == 2 and "--port" in proc.stderr
