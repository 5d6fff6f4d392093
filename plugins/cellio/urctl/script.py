"""The model of ur_rtde's control script (``rtde_control.script``) as the controller runs it.

Once per cycle the main loop reads the command register ``input_int_register_<offset>`` once: the
streaming commands (forceMode 6, speedJ 9, speedL 10, servoJ 11, servoL 24) are processed every cycle they
are there and answered with "ready" (output int 1); any other command runs once and is answered with
"done" (2) until the client clears the register (0), then "ready" again. Blocking commands (a synchronous
moveJ/moveL, stops, moveUntilContact) hold the main loop until they finish. The register offset (0 or 24)
and the commands the controller's version has (ur_rtde strips ``$5.x`` lines on CB3) are read from the
script text itself. ``rtde_set_watchdog`` watches that the command register is written often enough.
"""

from __future__ import annotations

import re
import time
from collections import Counter
from typing import Any

import numpy as np

from pipeline_core import transforms as tf

from .controller import RUNTIME_PLAYING, Controller, ScriptError
from .motion import Motion

STREAMING = {6: "forceMode", 9: "speedJ", 10: "speedL", 11: "servoJ", 24: "servoL", 25: "toolContact",
             26: "getStepTime", 27: "getActualJointPositionsHistory", 38: "getJointTorques",
             58: "getActualToolFlangePose"}
NAMES = {1: "moveJ", 3: "moveL", 7: "forceModeStop", 8: "zeroFtSensor", 15: "speedStop", 16: "servoStop",
         17: "setPayload", 18: "teachMode", 19: "endTeachMode", 20: "forceModeSetDamping",
         21: "forceModeSetGainScaling", 29: "setTcp", 30: "getInverseKinematics", 31: "triggerProtectiveStop",
         33: "stopL", 34: "stopJ", 35: "setWatchdog", 40: "getTCPOffset", 43: "getForwardKinematics",
         44: "getForwardKinematics", 46: "getInverseKinematics", 47: "isSteady", 51: "moveUntilContact",
         60: "getInverseKinematicsHasSolution", 61: "getInverseKinematicsHasSolution", 255: "stopScript",
         **STREAMING}
#: a command whose implementing line is absent from the script text (stripped for this version) is a no-op
NEEDS_LINE = {51: "tool_contact(direction=contact_dir)", 21: "force_mode_set_gain_scaling(scaling)",
              20: "force_mode_set_damping(damping)", 31: "protective_stop()"}


class ScriptModel:
    def __init__(self, ctl: Controller, text: str, T_flange_tcp: np.ndarray):
        self.ctl = ctl
        m = re.search(r"reg_offset_int\s*=\s*(\d+)", text)
        self.offset = int(m.group(1)) if m else 0
        self.has_line = {cmd: line in text for cmd, line in NEEDS_LINE.items()}
        self.cmd_field = f"input_int_register_{self.offset}"
        self.motion = Motion(ctl.arm, ctl.world, T_flange_tcp, ctl.period_s)
        self.executing = False
        self.blocking: Any = None  # the main thread's blocking command (a generator), or None
        self.watchdog_hz = 0.0
        self.payload_kg = 0.0
        self.received: Counter[str] = Counter()  # streaming command packages that reached the controller
        self.executed: Counter[str] = Counter()  # ... that the script read (once each)
        self.exec_delay_s: dict[str, list[float]] = {}
        self.commands: Counter[str] = Counter()  # the other commands, each time the script ran one
        self._pending: tuple[int, int, float] | None = None  # (seq, cmd, arrival) of the newest command package
        self._seen_seq = -1
        ctl.out_int[self.offset] = 1  # signal_ready()

    # ------------------------------------------------------------------ what the controller hands over
    @property
    def qd(self):
        return self.motion.qd

    @property
    def q_cmd(self):
        return self.motion.q_cmd

    @property
    def xd(self):
        return self.motion.xd

    def reset_arm(self, arm) -> None:
        self.motion.reset_arm(arm)

    def halt(self) -> None:
        self.motion.kill_all()
        self.blocking = None
        self.watchdog_hz = 0.0

    def on_inputs(self, fields: dict, seq: int, now: float) -> None:
        if self.cmd_field in fields:
            cmd = int(fields[self.cmd_field])
            self._pending = (seq, cmd, now)
            if cmd in STREAMING:
                self.received[STREAMING[cmd]] += 1

    def watchdog_expired(self, now: float) -> str | None:
        if self.watchdog_hz <= 0:
            return None
        # counted in controller cycles: an emulator running late on a loaded machine (fewer cycles than wall
        # time) is not mistaken for a PC that stopped sending
        quiet_s = (self.ctl.cycles - self.ctl.input_cycles.get(self.cmd_field, 0)) * self.ctl.period_s
        if quiet_s > 1.0 / self.watchdog_hz:
            return (f"RTDE watchdog: {self.cmd_field} not updated for {quiet_s:.3f} s (minimum "
                    f"{self.watchdog_hz:g} Hz): program stopped")
        return None

    # ------------------------------------------------------------------ registers
    def ireg(self, i: int) -> int:
        return int(self.ctl.inputs.get(f"input_int_register_{i + self.offset}", 0))

    def freg(self, i: int) -> float:
        return float(self.ctl.inputs.get(f"input_double_register_{i + self.offset}", 0.0))

    def fvec(self, i: int, n: int = 6) -> list[float]:
        return [self.freg(i + k) for k in range(n)]

    def out_i(self, i: int, v: int) -> None:
        self.ctl.out_int[i + self.offset] = int(v)

    def out_vec(self, i: int, values) -> None:
        for k, v in enumerate(values):
            self.ctl.out_double[i + k + self.offset] = float(v)

    # ------------------------------------------------------------------ the main loop, one cycle
    def step(self) -> None:
        scale = self.ctl.speed_scaling_combined
        if self.blocking is not None:
            try:
                next(self.blocking)
            except StopIteration:
                self.blocking = None
                self.out_i(0, 2)  # signal_done_with_cmd
        else:
            cmd = self.ireg(0)
            self._count(cmd)
            if cmd in STREAMING:
                self.process(cmd)
                self.out_i(0, 1)
            elif cmd == 0:
                self.executing = False
                self.out_i(0, 1)
            elif not self.executing:
                self.executing = True
                self.process(cmd)
                if self.blocking is None and self.ctl.program is self and self.ctl.runtime_state == RUNTIME_PLAYING:
                    self.out_i(0, 2)  # a protective stop or a stop halted the script inside the command
        if self.ctl.program is self:
            self.motion.step(scale)

    def _count(self, cmd: int) -> None:
        p = self._pending
        if p is not None and p[0] != self._seen_seq and cmd in STREAMING and p[1] == cmd:
            self._seen_seq = p[0]
            name = STREAMING[cmd]
            self.executed[name] += 1
            self.exec_delay_s.setdefault(name, []).append(time.monotonic() - p[2])
            del self.exec_delay_s[name][:-10000]

    def _wait_motion(self):
        while self.motion.move is not None and not self.motion.move.done:
            yield
        self.motion.move = None

    def _wait_stop(self):
        while self.motion.stop is not None:
            yield

    # ------------------------------------------------------------------ commands
    def process(self, cmd: int) -> None:
        mo = self.motion
        if cmd not in STREAMING:
            self.commands[NAMES.get(cmd, str(cmd))] += 1
        if cmd in NEEDS_LINE and not self.has_line[cmd]:
            return  # the line is not in this controller's script: the command does nothing
        if cmd in (1, 3):
            target = self.fvec(0)
            speed, accel, is_async = self.freg(6), self.freg(7), self.ireg(1) == 1
            if cmd == 3:
                mo.tcp_T_of(target)
            mo.start_move("j" if cmd == 1 else "l", target, speed, accel, "move" if is_async else "main")
            if not is_async:
                self.blocking = self._wait_motion()
        elif cmd == 6:
            mo.force = {"type": self.ireg(1), "sel": [self.ireg(2 + k) for k in range(6)], "frame": self.fvec(0),
                        "wrench": self.fvec(6), "limits": self.fvec(12)}
        elif cmd == 7:
            mo.force = None
            mo.v_force[:] = 0.0
            mo.start_stop("l", 10.0)
            self.blocking = self._wait_stop()
        elif cmd == 8:
            self.ctl.arm.zeroFtSensor()
        elif cmd in (9, 10):
            if mo.speed is None:
                mo.claim("speed thread")
            mo.speed = {"type": "j" if cmd == 9 else "l", "target": self.fvec(0), "acc": self.freg(6),
                        "time": self.freg(7)}
        elif cmd in (11, 24):
            if cmd == 11:
                q = np.asarray(self.fvec(0))
            else:
                q = mo.ik_T(mo.tcp_T_of(self.fvec(0)), mo.servo["q"] if mo.servo else mo.q_cmd)
            if mo.servo is None:
                mo.claim("servo thread")
            mo.servo = {"q": q, "time": self.freg(8), "lookahead": self.freg(9), "gain": self.freg(10)}
        elif cmd in (15, 16):
            if cmd == 15:
                mo.speed = None
            else:
                mo.servo = None
            mo.start_stop("l" if cmd == 16 or (mo.xd[:3] != 0).any() else "j", self.freg(0))
            self.blocking = self._wait_stop()
        elif cmd == 17:
            self.payload_kg = self.freg(0)
        elif cmd == 20:
            mo.damping = float(np.clip(self.freg(0), 0.0, 1.0))
        elif cmd == 21:
            mo.gain_scaling = float(np.clip(self.freg(0), 0.0, 2.0))
        elif cmd == 29:
            mo.T_flange_tcp = mo.tcp_T_of(self.fvec(0))
        elif cmd in (30, 46):
            qnear = self.fvec(6) if cmd == 30 else mo.q_cmd
            self.out_vec(0, mo.ik_T(mo.tcp_T_of(self.fvec(0)), qnear))
        elif cmd in (60, 61):
            qnear = self.fvec(6) if cmd == 61 else mo.q_cmd
            self.out_i(1, 1 if mo.ik_exists(self.fvec(0), qnear) else 0)
        elif cmd == 31:
            self.ctl.protective_stop("protective_stop() from the control script")
        elif cmd in (33, 34):
            mo.start_stop("l" if cmd == 33 else "j", self.freg(0))
            if self.ireg(1) != 1:
                self.blocking = self._wait_stop()
        elif cmd == 35:
            self.watchdog_hz = self.freg(0)
            self.ctl.input_cycles[self.cmd_field] = self.ctl.cycles
        elif cmd == 40:
            self.out_vec(0, tf.T_to_pose(mo.T_flange_tcp))
        elif cmd == 43:
            self.out_vec(0, tf.T_to_pose(mo.pose_T(mo.q_cmd)))
        elif cmd == 44:
            q, tcp = np.asarray(self.fvec(0)), mo.tcp_T_of(self.fvec(6))
            self.out_vec(0, tf.T_to_pose(mo.pose_T(q, tcp)))
        elif cmd == 47:
            self.out_i(1, 1 if mo.is_steady() else 0)
        elif cmd == 51:
            self.blocking = self._move_until_contact(self.fvec(0), self.fvec(6), self.freg(12))
        elif cmd == 255:
            self.ctl.stop_program("Received stop script!")
        elif cmd in (18, 19, 25, 26, 27, 38, 58):
            pass  # teach mode and the e-Series queries: accepted, nothing to model
        else:
            raise ScriptError(f"unknown command {cmd}")

    def _move_until_contact(self, xd, direction, acc):
        """speedl along ``xd`` until the tool force against ``direction`` (or the motion) passes the contact
        threshold, then stopl(3) and a movel back to where the contact began."""
        mo = self.motion
        d = np.asarray(direction[:3], float)
        if not d.any():
            d = np.asarray(xd[:3], float)
        n = float(np.linalg.norm(d))
        if n == 0.0:
            raise ScriptError("tool_contact: no direction")
        d /= n
        mo.claim("main thread")
        mo.speed = {"type": "l", "target": list(xd), "acc": max(acc, 1e-3), "time": 0.0}
        start_pose = None
        threshold = self.ctl.contact_force_n
        while True:
            F = np.asarray(self.ctl.arm.getActualTCPForce(), float)[:3]
            along = float(F @ -d)
            if along < 0.3 * threshold:
                start_pose = None
            elif start_pose is None:
                start_pose = list(self.ctl.tcp)
            if along > threshold:
                break
            yield
        mo.speed = None
        mo.start_stop("l", 3.0)
        while mo.stop is not None:
            yield
        mo.start_move("l", start_pose or list(self.ctl.tcp), 0.01, 0.5, "main")
        yield from self._wait_motion()
