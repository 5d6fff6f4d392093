"""The UR backend's controller-side contact primitives and kinematics (a mixin of :class:`UrRtdeRobot`).

* moveUntilContact: the controller's own (e-Series, PolyScope 5.4+). On CB3 ur_rtde strips its script
  lines and the call does nothing and returns True; here it runs as a speedL loop on the controller's wrench
  estimate (``getActualTCPForce``), stopped with speedStop, then a moveL back to where the contact began.
  It blocks the caller: the watchdog is relaxed to its duration while the controller runs it.
* forceMode: damping and gain scaling go to the controller when they change (each is a blocking command of
  2-4 controller cycles), not with every call; on CB3 there is no gain scaling (ur_rtde strips it): a
  ``force_mode_gain_scaling`` other than 1 is refused there.
* FK with the controller's TCP offset passed explicitly (command 44 takes it from the registers, which
  otherwise hold whatever the previous command left there); IK checks ``getInverseKinematicsHasSolution``
  first (an IK without solution is a runtime error that stops the control script).
"""

from __future__ import annotations

import contextlib
import time
from typing import Any

import numpy as np

from pipeline_core.errors import UserInputError


class UrContactMixin:
    # provided by UrRtdeRobot
    p: Any
    label: str
    series: str
    rtde_c: Any
    rtde_r: Any
    kicker: Any
    control_period_s: float
    force_params: tuple[float, float] | None
    in_force_mode: bool
    tcp_offset: list[float] | None
    _check_state: Any
    _do: Any
    _ok: Any
    _fault: Any
    _finite: Any
    _streaming: Any
    _end_streaming: Any
    getActualTCPPose: Any
    getActualTCPForce: Any
    moveL: Any

    def moveUntilContact(self, xd, direction=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0), acceleration=1.2):
        """Guarded move along ``xd``; the robot retracts to the contact point. True on contact."""
        xd, direction = self._finite("moveUntilContact", xd), self._finite("moveUntilContact", direction)
        self._check_state("moveUntilContact")
        self._end_streaming("moveUntilContact")
        if self.series == "cb3":
            return self._contact_loop(xd, direction, acceleration)
        with self._relaxed_watchdog("moveUntilContact", self.p.contact_timeout_s):
            return self._ok("moveUntilContact", self.rtde_c.moveUntilContact, xd, direction, acceleration)

    @contextlib.contextmanager
    def _relaxed_watchdog(self, call: str, duration_s: float):
        """The watchdog at a rate a blocking call of ``duration_s`` does not trip, restored afterwards."""
        if self.kicker is None:
            yield
            return
        self._ok(f"{call}: setWatchdog", self.rtde_c.setWatchdog, 1.0 / (duration_s + 5.0))
        try:
            yield
        finally:
            self._ok(f"{call}: setWatchdog", self.rtde_c.setWatchdog, self.p.watchdog_min_hz)

    def _contact_loop(self, xd, direction, acceleration) -> bool:
        d = np.asarray(direction[:3] if any(direction[:3]) else xd[:3], float)
        if not np.any(d):
            raise ValueError("moveUntilContact needs a nonzero linear speed or direction")
        d /= np.linalg.norm(d)
        threshold = self.p.contact_force_n
        start_pose, t_end = None, time.monotonic() + self.p.contact_timeout_s
        while time.monotonic() < t_end:
            t = self.rtde_c.initPeriod()
            self._check_state("moveUntilContact")
            along = -float(np.asarray(self.getActualTCPForce()[:3]) @ d)  # the obstacle pushes back
            if along < 0.3 * threshold:
                start_pose = None
            elif start_pose is None:
                start_pose = self.getActualTCPPose()
            if along > threshold:
                self._end_streaming("moveUntilContact")
                return bool(self.moveL(start_pose or self.getActualTCPPose(), 0.01, 0.5))
            self._streaming("speed", True)
            self._ok("moveUntilContact: speedL", self.rtde_c.speedL, xd, acceleration, 0.0)
            self.rtde_c.waitPeriod(t)
        self._end_streaming("moveUntilContact")
        return False

    def forceMode(self, task_frame, selection_vector, wrench, type, limits):  # noqa: A002 - ur_rtde name
        """Enter (or update) force mode; damping and gain scaling from the recipe are set first."""
        frame, w, lim = (self._finite("forceMode", v) for v in (task_frame, wrench, limits))
        self._check_state("forceMode")
        wanted = (self.p.force_mode_damping, self.p.force_mode_gain_scaling)
        if self.force_params != wanted:
            if self.series == "cb3" and wanted[1] != 1.0:
                raise UserInputError(f"cell.robot.params.force_mode_gain_scaling: {wanted[1]}, but {self.label} is "
                                     f"a CB3: ur_rtde has no gain scaling there (set 1.0)")
            self._ok("forceModeSetDamping", self.rtde_c.forceModeSetDamping, wanted[0])
            if self.series != "cb3":
                self._ok("forceModeSetGainScaling", self.rtde_c.forceModeSetGainScaling, wanted[1])
            self.force_params = wanted
        self.in_force_mode = True
        return self._ok("forceMode", self.rtde_c.forceMode, frame, [int(v) for v in selection_vector], w,
                        int(type), lim)

    def forceModeStop(self):
        self.in_force_mode = False
        return self._ok("forceModeStop", self.rtde_c.forceModeStop)

    def getInverseKinematics(self, pose, qnear=None):
        pose = self._finite("getInverseKinematics", pose)
        args = [pose] + ([self._finite("getInverseKinematics", qnear)] if qnear is not None else [])
        if not self._do("getInverseKinematicsHasSolution", self.rtde_c.getInverseKinematicsHasSolution, *args):
            raise ValueError(f"{self.label}: no inverse kinematics solution for {pose}")
        q = self._do("getInverseKinematics", self.rtde_c.getInverseKinematics, *args)
        if not q:
            raise self._fault("getInverseKinematics", f"returned no joints for {pose} after a solution was "
                              f"reported (the control script may have stopped)")
        return [float(v) for v in q]

    def getForwardKinematics(self, q):
        q = self._finite("getForwardKinematics", q)
        pose = self._do("getForwardKinematics", self.rtde_c.getForwardKinematics, q, list(self.tcp_offset or []))
        return self._finite("getForwardKinematics", pose)
