"""Helpers of the cellio tests: a TCP fault proxy, a garbage-speaking server, a fake UR
controller whose method signatures are checked against the installed ur_rtde."""

from __future__ import annotations

import contextlib
import inspect
import re
import socket
import threading
import time

import numpy as np


class TcpProxy:
    """A real TCP relay in front of a server, to inject network faults.

    ``cut()`` drops every open connection (cable pulled mid-cycle); ``refuse`` closes new
    connections at once (peer gone); ``blackhole`` swallows requests (silent peer);
    ``delay_s`` holds replies back (slow peer).
    """

    def __init__(self, upstream: tuple[str, int]):
        self.upstream = upstream
        self.refuse = False
        self.blackhole = False
        self.delay_s = 0.0
        self._lsock = socket.socket()
        self._lsock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._lsock.bind(("127.0.0.1", 0))
        self._lsock.listen(8)
        self._lsock.settimeout(0.05)
        self.port = self._lsock.getsockname()[1]
        self._conns: list[socket.socket] = []
        self._stop = threading.Event()
        self.accepted = 0
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self):
        while not self._stop.is_set():
            try:
                c, _ = self._lsock.accept()
            except (TimeoutError, OSError):
                continue
            self.accepted += 1
            if self.refuse:
                c.close()
                continue
            try:
                u = socket.create_connection(self.upstream, timeout=1.0)
            except OSError:
                c.close()
                continue
            self._conns += [c, u]
            threading.Thread(target=self._pump, args=(c, u, False), daemon=True).start()
            threading.Thread(target=self._pump, args=(u, c, True), daemon=True).start()

    def _pump(self, src, dst, is_reply):
        try:
            while True:
                data = src.recv(4096)
                if not data:
                    break
                if self.blackhole and not is_reply:
                    continue
                if is_reply and self.delay_s:
                    time.sleep(self.delay_s)
                dst.sendall(data)
        except OSError:
            pass
        for s in (src, dst):
            with contextlib.suppress(OSError):  # already closed by the other direction
                s.close()

    def cut(self):
        for s in self._conns:
            try:
                s.shutdown(socket.SHUT_RDWR)
                s.close()
            except OSError:
                pass
        self._conns = []

    def close(self):
        self._stop.set()
        self.cut()
        self._lsock.close()


class GarbageServer:
    """Accepts Modbus/TCP connections and answers every request with ``reply(request)``:
    by default bytes that are no frame."""

    def __init__(self, reply=lambda request: b"\xde\xad\xbe\xef\x00\x01\x02\x03"):
        self.reply = reply
        self._lsock = socket.socket()
        self._lsock.bind(("127.0.0.1", 0))
        self._lsock.listen(4)
        self._lsock.settimeout(0.05)
        self.port = self._lsock.getsockname()[1]
        self._stop = threading.Event()
        threading.Thread(target=self._run, daemon=True).start()

    def _run(self):
        while not self._stop.is_set():
            try:
                c, _ = self._lsock.accept()
            except (TimeoutError, OSError):
                continue
            threading.Thread(target=self._serve, args=(c,), daemon=True).start()

    def _serve(self, c):
        try:
            while request := c.recv(1024):
                c.sendall(self.reply(request))
        except OSError:
            pass
        c.close()

    def close(self):
        self._stop.set()
        self._lsock.close()


def short_reply(request: bytes) -> bytes:
    """A well-formed read reply with one register, whatever count was asked (same transaction id)."""
    return request[:2] + bytes.fromhex("0000 0005") + request[6:8] + bytes.fromhex("02 0000")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# --------------------------------------------------------------------------- fake UR controller


class FakeUr:
    """Controller state shared by the three fake interfaces. A move arrives after ``move_calls``
    pose reads; failures are switched on by the test."""

    def __init__(self):
        self.pose = [0.4, -0.1, 0.3, 0.0, 3.1416, 0.0]
        self.q = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]
        self.target_pose = None
        self.target_q = None
        self.reads_left = 0
        self.move_calls = 3
        self.connected = True
        self.protective_stopped = False
        self.fail: dict[str, object] = {}  # method -> return value, or an exception instance to raise
        self.never_arrive = False
        self.calls: list[tuple] = []
        self.watchdog_kicks = 0
        self.kick_times: list[float] = []
        self.safety_mode = 1  # NORMAL; 3 while protective_stopped
        self.runtime_state = 2  # PLAYING
        self.speed_fraction = 1.0  # the pendant's speed slider
        self.polyscope = "URSoftware 5.11.1.108318 (Mar 22 2021)"  # an e-Series; "URSoftware 3.15.7..." is a CB3
        self.dashboard_up = True
        self.timed = False  # True: a move arrives after its nominal time / speed_fraction (wall clock)
        self.arrive_at = 0.0
        self.force_mode = False
        self.tcp_force = [0.0] * 6

    def record(self, name, *args):
        self.calls.append((name, *args))
        f = self.fail.get(name)
        if isinstance(f, BaseException):
            raise f
        return f

    def names(self):
        return [c[0] for c in self.calls]

    def commanded(self, dist: float, speed: float) -> None:
        self.reads_left = self.move_calls
        self.arrive_at = time.monotonic() + dist / max(speed, 1e-9) / self.speed_fraction

    def advance(self):
        if self.never_arrive:
            return
        if self.timed:
            if time.monotonic() < self.arrive_at:
                return
        elif self.reads_left > 0:
            self.reads_left -= 1
            return
        if self.target_pose is not None:
            self.pose, self.target_pose = list(self.target_pose), None
        if self.target_q is not None:
            self.q, self.target_q = list(self.target_q), None


def make_fake_ur(state: FakeUr):
    class RTDEControlInterface:
        def __init__(self, hostname, frequency=-1.0, flags=1, ur_cap_port=50002, rt_priority=0):
            state.record("control_init", hostname, frequency, flags, ur_cap_port)

        def _r(self, name, *args, default=True):
            out = state.record(name, *args)
            return default if out is None else out

        def moveL(self, pose, speed=0.25, acceleration=1.2, asynchronous=False):
            out = self._r("moveL", pose, speed, acceleration, asynchronous)
            if out:
                state.target_pose = list(pose)
                state.commanded(float(np.linalg.norm(np.subtract(pose[:3], state.pose[:3]))), speed)
            return out

        def moveJ(self, q, speed=1.05, acceleration=1.4, asynchronous=False):
            out = self._r("moveJ", q, speed, acceleration, asynchronous)
            if out:
                state.target_q = list(q)
                state.commanded(float(np.max(np.abs(np.subtract(q, state.q)))), speed)
            return out

        def speedL(self, xd, acceleration=0.25, time=0.0):
            return self._r("speedL", xd, acceleration, time)

        def speedJ(self, qd, acceleration=0.5, time=0.0):
            return self._r("speedJ", qd, acceleration, time)

        def servoL(self, arg0, arg1, arg2, arg3, arg4, arg5):
            return self._r("servoL", arg0, arg1, arg2, arg3, arg4, arg5)

        def stopL(self, a=10.0, asynchronous=False):
            self._r("stopL", a)

        def triggerProtectiveStop(self):
            state.protective_stopped = True
            return self._r("triggerProtectiveStop")

        def stopScript(self):
            self._r("stopScript")

        def zeroFtSensor(self):
            return self._r("zeroFtSensor")

        def setPayload(self, arg0, arg1):
            return self._r("setPayload", arg0, arg1)

        def setWatchdog(self, min_frequency=10.0):
            return self._r("setWatchdog", min_frequency)

        def kickWatchdog(self):
            state.watchdog_kicks += 1
            state.kick_times.append(time.monotonic())
            return True

        def initPeriod(self):
            return time.monotonic()

        def waitPeriod(self, arg0):
            time.sleep(0.0005)

        def isSteady(self):
            return state.target_pose is None and state.target_q is None

        def isConnected(self):
            return state.connected

        def disconnect(self):
            state.record("control_disconnect")

        def forceModeSetDamping(self, arg0):
            return self._r("forceModeSetDamping", arg0)

        def forceModeSetGainScaling(self, arg0):
            return self._r("forceModeSetGainScaling", arg0)

        def forceMode(self, arg0, arg1, arg2, arg3, arg4):
            state.force_mode = True
            return self._r("forceMode", arg0, arg1, arg2, arg3, arg4)

        def forceModeStop(self):
            state.force_mode = False
            return self._r("forceModeStop")

        def teachMode(self):
            return self._r("teachMode")

        def endTeachMode(self):
            return self._r("endTeachMode")

        def moveUntilContact(self, xd, direction=(0.0,) * 6, acceleration=1.2):
            return self._r("moveUntilContact", xd, direction, acceleration)

        def getInverseKinematics(self, x, qnear=(), max_position_error=1e-10, max_orientation_error=1e-10):
            out = state.record("getInverseKinematics", x)
            return list(state.q) if out is None else out

        def getForwardKinematics(self, q=(), tcp_offset=()):
            state.record("getForwardKinematics", list(q), list(tcp_offset))
            return list(state.pose)

        def getInverseKinematicsHasSolution(self, x, qnear=(), max_position_error=1e-10,
                                            max_orientation_error=1e-10):
            out = state.record("getInverseKinematicsHasSolution", x)
            return True if out is None else out

        def getTCPOffset(self):
            return [0.0, 0.0, 0.0933, 0.0, 0.0, 0.0]

        def speedStop(self, a=10.0):
            return self._r("speedStop", a)

        def servoStop(self, a=10.0):
            return self._r("servoStop", a)

    class RTDEReceiveInterface:
        def __init__(self, hostname, frequency=-1.0, variables=(), verbose=False,
                     use_upper_range_registers=False, rt_priority=0):
            state.record("receive_init", hostname, frequency, use_upper_range_registers)
            self._t0 = time.monotonic()

        def getActualTCPPose(self):
            state.advance()
            out = state.record("getActualTCPPose")
            return list(state.pose) if out is None else out

        def getActualQ(self):
            state.advance()
            return list(state.q)

        def getActualTCPForce(self):
            out = state.record("getActualTCPForce")
            return list(state.tcp_force) if out is None else out

        def isProtectiveStopped(self):
            return state.protective_stopped

        def isEmergencyStopped(self):
            return False

        def getRobotMode(self):
            return 7

        def getSafetyMode(self):
            return 3 if state.protective_stopped else state.safety_mode

        def getRuntimeState(self):
            return state.runtime_state

        def getTargetSpeedFraction(self):
            return state.speed_fraction

        def getSpeedScaling(self):
            return 1.0

        def getSpeedScalingCombined(self):
            return state.speed_fraction

        def getTimestamp(self):
            return time.monotonic() - self._t0

        def isConnected(self):
            return state.connected

        def disconnect(self):
            state.record("receive_disconnect")

    class RTDEIOInterface:
        def __init__(self, hostname, verbose=False, use_upper_range_registers=False):
            state.record("io_init", hostname, use_upper_range_registers)

        def setStandardDigitalOut(self, arg0, arg1):
            out = state.record("setStandardDigitalOut", arg0, arg1)
            return True if out is None else out

        def disconnect(self):
            state.record("io_disconnect")

    class DashboardClient:
        def __init__(self, hostname, port=29999, verbose=False):
            self.hostname = hostname

        def connect(self, timeout_ms=2000):
            state.record("dashboard_connect", self.hostname)
            if not state.dashboard_up:
                raise RuntimeError("Failed to connect to dashboard server")

        def disconnect(self):
            state.record("dashboard_disconnect")

        def isConnected(self):
            return state.dashboard_up

        def polyscopeVersion(self):
            return state.polyscope

        def getRobotModel(self):
            return "UR5"

        def getSerialNumber(self):
            return "20185500001"

        def robotmode(self):
            return "Robotmode: RUNNING"

        def safetystatus(self):
            return "Safetystatus: " + ("PROTECTIVE_STOP" if state.protective_stopped else "NORMAL")

        def programState(self):
            return "PLAYING earphone.urp" if state.runtime_state == 2 else "STOPPED earphone.urp"

        def getLoadedProgram(self):
            return "/programs/earphone.urp"

        def isInRemoteControl(self):
            return True

        def powerOn(self):
            state.record("powerOn")

        def powerOff(self):
            state.record("powerOff")

        def brakeRelease(self):
            state.record("brakeRelease")

        def unlockProtectiveStop(self):
            state.record("unlockProtectiveStop")
            state.protective_stopped = False

        def closeSafetyPopup(self):
            state.record("closeSafetyPopup")

    return RTDEControlInterface, RTDEReceiveInterface, RTDEIOInterface, DashboardClient


_SIG = re.compile(r"^(?:\d+\. )?(\w+)\((.*)\) -> ")


def pybind_signatures(real_cls, name: str) -> list[list[tuple[str, bool]]]:
    """Overloads of ``real_cls.name`` parsed from its pybind11 docstring: [(param, has_default)]."""
    doc = getattr(real_cls, name).__doc__ or ""
    out = []
    for line in doc.splitlines():
        m = _SIG.match(line.strip())
        if not m or m.group(1) != name:
            continue
        params, depth, cur = [], 0, ""
        for ch in m.group(2):  # split on top-level commas
            depth += ch in "[(" and 1 or 0
            depth -= ch in "])" and 1 or 0
            if ch == "," and depth == 0:
                params.append(cur.strip())
                cur = ""
            else:
                cur += ch
        if cur.strip():
            params.append(cur.strip())
        parsed = [(p.split(":")[0].strip(), "=" in p) for p in params]
        out.append([p for p in parsed if p[0] != "self"])
    return out


def signature_mismatches(fake_cls, real_cls) -> list[str]:
    """Every public fake method must exist on the real class with a matching overload."""
    problems = []
    for name, fn in inspect.getmembers(fake_cls, inspect.isfunction):
        if name.startswith("_") and name != "__init__":
            continue
        if not hasattr(real_cls, name):
            problems.append(f"{real_cls.__name__} has no {name}")
            continue
        fake = [(p.name, p.default is not inspect.Parameter.empty)
                for p in list(inspect.signature(fn).parameters.values())[1:]]
        overloads = pybind_signatures(real_cls, name)
        if not overloads:
            problems.append(f"{real_cls.__name__}.{name}: no signature in its docstring")
            continue

        def same(real, fake=fake):
            return len(real) == len(fake) and all(
                (rn == fn_ or re.fullmatch(r"arg\d+", rn)) and rd == fd for (rn, rd), (fn_, fd) in zip(real, fake))

        if not any(same(o) for o in overloads):
            problems.append(f"{real_cls.__name__}.{name}: fake {fake} matches none of {overloads}")
    return problems


def wrench_const(values):
    arr = np.asarray(values, dtype=float)
    return lambda t: arr
