"""The dashboard server (TCP 29999) with the replies UR documents, and the script port (30003) that
receives ur_rtde's control script.

Dashboard: one line per command, one line per reply, a greeting on connect. Commands a real controller
refuses are refused in its words ("Failed to execute: play", "Cannot unlock protective stop until 5s ...",
"could not understand: ..."). PolyScope 5.x answers "is in remote control" and "get serial number";
CB3 3.15 answers neither ("could not understand").
"""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from typing import Any

from . import controller as c

DASHBOARD_PORT = 29999
SCRIPT_PORT = 30003


class LineServer:
    """A threaded TCP server handing each connection to ``handler(conn)``."""

    def __init__(self, host: str, port: int, handler: Any, name: str):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind((host, port))
        self.sock.listen(8)
        self.port = self.sock.getsockname()[1]
        self._handler = handler
        self._conns: list[socket.socket] = []
        self._lock = threading.Lock()
        threading.Thread(target=self._accept, name=name, daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            with self._lock:
                self._conns.append(conn)
            threading.Thread(target=self._run, args=(conn,), daemon=True).start()

    def _run(self, conn: socket.socket) -> None:
        try:
            self._handler(conn)
        except OSError:
            pass
        finally:
            with self._lock:
                if conn in self._conns:
                    self._conns.remove(conn)
            conn.close()

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.sock.close()
        with self._lock:
            conns = list(self._conns)
        for conn in conns:
            with contextlib.suppress(OSError):
                conn.shutdown(socket.SHUT_RDWR)


def _lines(conn: socket.socket):
    buf = b""
    while True:
        data = conn.recv(4096)
        if not data:
            return
        buf += data
        while b"\n" in buf:
            line, buf = buf.split(b"\n", 1)
            yield line.decode("utf-8", "replace").strip()


def dashboard_reply(ctl: c.Controller, line: str) -> str:
    """The controller's answer to one dashboard command."""
    cmd = line.strip()
    low = cmd.lower()
    e_series = ctl.version[0] >= 5
    with ctl.lock:
        if low == "polyscopeversion":
            return ctl.series.polyscope
        if low == "get serial number" and e_series:
            return "20185500" + "0042"
        if low == "get robot model":
            return "UR5"
        if low == "robotmode":
            return f"Robotmode: {c.ROBOT_MODE_NAMES.get(ctl.robot_mode, 'RUNNING')}"
        if low in ("safetymode", "safetystatus"):
            return f"{'Safetymode' if low == 'safetymode' else 'Safetystatus'}: {c.SAFETY_NAMES[ctl.safety_mode]}"
        if low == "is in remote control" and e_series:
            return "true" if ctl.remote_control else "false"
        remote_needed = e_series and not ctl.remote_control and low in (
            "power on", "power off", "brake release", "play", "stop", "pause", "unlock protective stop")
        if remote_needed:
            return "Command is not allowed due to safety reasons"  # local control: the pendant owns the arm
        if low == "power on":
            if ctl.safety_mode == c.SAFETY_ESTOP:
                return "Powering on"  # accepted, but the arm stays off while the e-stop is pressed
            if ctl.robot_mode == c.ROBOT_POWER_OFF:
                ctl.robot_mode = c.ROBOT_IDLE
            return "Powering on"
        if low == "power off":
            ctl.robot_mode = c.ROBOT_POWER_OFF
            ctl.stop_program("power off: program stopped")
            return "Powering off"
        if low == "brake release":
            if ctl.robot_mode == c.ROBOT_IDLE and ctl.safety_mode != c.SAFETY_ESTOP:
                ctl.robot_mode = c.ROBOT_RUNNING
            return "Brake releasing"
        if low == "unlock protective stop":
            return ctl.unlock_protective_stop()
        if low == "close safety popup":
            return "closing safety popup"
        if low == "close popup":
            return "closing popup"
        if low.startswith("popup "):
            return "showing popup"
        if low == "play":
            if ctl.program is not None and ctl.runtime_state == c.RUNTIME_PAUSED and ctl.safety_mode == c.SAFETY_NORMAL:
                ctl.runtime_state = c.RUNTIME_PLAYING
                return "Starting program"
            return "Failed to execute: play"
        if low == "stop":
            if ctl.program is None:
                return "Failed to execute: stop"
            ctl.stop_program("stopped from the dashboard")
            return "Stopped"
        if low == "pause":
            if ctl.program is None or ctl.runtime_state != c.RUNTIME_PLAYING:
                return "Failed to execute: pause"
            ctl.runtime_state = c.RUNTIME_PAUSED
            ctl.program.motion.kill_all()
            return "Pausing program"
        if low == "running":
            return f"Program running: {'true' if ctl.runtime_state == c.RUNTIME_PLAYING else 'false'}"
        if low == "programstate":
            state = {c.RUNTIME_PLAYING: "PLAYING", c.RUNTIME_PAUSED: "PAUSED"}.get(ctl.runtime_state, "STOPPED")
            return f"{state} {ctl.program_name}"
        if low == "get loaded program":
            return "No program loaded"
        if low.startswith("load "):
            return f"File not found: {cmd[5:]}"
        if low == "isprogramsaved":
            return f"false {ctl.program_name}"
        if low.startswith("addtolog "):
            ctl.log(cmd[9:])
            return "Added log message"
        if low == "restart safety":
            return "Restarting safety"
        if low == "quit":
            return "Disconnected"
    return f"could not understand: '{cmd}'"


def serve_dashboard(ctl: c.Controller):
    def handler(conn: socket.socket) -> None:
        conn.sendall(b"Connected: Universal Robots Dashboard Server\n")
        for line in _lines(conn):
            if not line:
                continue
            reply = dashboard_reply(ctl, line)
            conn.sendall(reply.encode() + b"\n")
            if reply == "Disconnected":
                return

    return handler


def serve_script(ctl: c.Controller, make_program: Any):
    """Port 30003: a script ends with a top-level ``end``; the controller then compiles and runs it."""

    def handler(conn: socket.socket) -> None:
        buf = ""
        while True:
            data = conn.recv(65536)
            if not data:
                return
            buf += data.decode("utf-8", "replace")
            while "\nend\n" in buf or buf.startswith("end\n"):
                idx = buf.find("\nend\n") + 5
                script, buf = buf[:idx], buf[idx:]
                if script.lstrip().startswith("def "):
                    with ctl.lock:
                        ctl.last_script = script
                        ctl.program_name = script.lstrip()[4:].split("(", 1)[0]
                        why = ctl.start_program(make_program(script))
                        if why:
                            ctl.log(why)
                else:
                    with ctl.lock:
                        ctl.log(f"secondary script ignored ({len(script)} chars)")
            time.sleep(0)

    return handler
