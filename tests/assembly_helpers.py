"""A scripted cell for the assembly and safety tests: a kinematic robot and an F/T stream from a
spring contact model, both implementing the pipeline_core backend interfaces.

Not a stand-in for the MuJoCo cell (the end-to-end tests use that): it exists so each phase's exit
condition and each guard rule can be driven by an exactly known sample stream.

Conventions (the same the executor documents): the sensor frame is the TCP frame; the wrench is the
one the environment applies to the tool, in that frame, torque about the TCP.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from pipeline_core.interfaces import ForceTorqueSensor, RobotBackend, WrenchSample

TOOL_DOWN = [0.0, 0.0, 0.0, np.pi, 0.0, 0.0]  # x y z, then tool z pointing down (rotation pi about x)


class ScriptedRobot(RobotBackend):
    """Kinematic TCP that integrates speedL / follows servoL, on simulated time."""

    control_period_s = 0.002

    def __init__(self, pose=None):
        p = list(TOOL_DOWN if pose is None else pose)
        self.pos = np.array(p[:3], float)
        self.rot = Rotation.from_rotvec(p[3:])
        self.v = np.zeros(6)
        self.servo_target: list[float] | None = None
        self.t = 0.0
        self.cycle = 0
        self.stopped = False
        self.stop_cycle: int | None = None
        self.motion_after_stop = 0
        self.calls: list[tuple[int, str]] = []
        self.dout: dict[int, bool] = {}
        self.fail_after_cycle: int | None = None  # raise ConnectionError on any call after this cycle

    def _log(self, name):
        failing = self.fail_after_cycle is not None and self.cycle >= self.fail_after_cycle
        if failing and name != "triggerProtectiveStop":
            raise ConnectionError("RTDE socket closed by peer")
        self.calls.append((self.cycle, name))

    def _motion(self, name):
        self._log(name)
        if self.stopped:
            self.motion_after_stop += 1
            return False
        return True

    def moveL(self, pose, speed=0.25, acceleration=1.2):
        if not self._motion("moveL"):
            return False
        self.pos, self.rot = np.array(pose[:3], float), Rotation.from_rotvec(pose[3:])
        return True

    def moveJ(self, q, speed=1.05, acceleration=1.4):
        return self.moveL(q, speed, acceleration)

    def speedL(self, xd, acceleration=0.25, time=0.0):
        if self._motion("speedL"):
            self.v = np.array(xd, float)
            self.servo_target = None
        return True

    def speedJ(self, qd, acceleration=0.5, time=0.0):
        # this robot's joints are its pose coordinates (getActualQ): a joint rate is a TCP velocity here
        return self.speedL(qd, acceleration, time)

    def servoL(self, pose, speed, acceleration, time, lookahead_time, gain):
        if self._motion("servoL"):
            self.servo_target = list(pose)
        return True

    def stopL(self, a=10.0):
        self._log("stopL")
        self.v = np.zeros(6)

    def triggerProtectiveStop(self):
        self.calls.append((self.cycle, "triggerProtectiveStop"))
        if not self.stopped:
            self.stopped, self.stop_cycle = True, self.cycle
        self.v = np.zeros(6)
        return True

    def zeroFtSensor(self):
        self._log("zeroFtSensor")
        return True

    def setStandardDigitalOut(self, output_id, signal_level):
        if self._motion("setStandardDigitalOut"):
            self.dout[output_id] = bool(signal_level)
        return True

    def initPeriod(self):
        self._log("initPeriod")
        return self.t

    def waitPeriod(self, t_cycle_start):
        self._log("waitPeriod")
        dt = self.control_period_s
        if not self.stopped:
            if self.servo_target is not None:
                self.pos = np.array(self.servo_target[:3], float)
                self.rot = Rotation.from_rotvec(self.servo_target[3:])
            else:
                self.pos = self.pos + self.v[:3] * dt
                self.rot = Rotation.from_rotvec(self.v[3:] * dt) * self.rot
        self.t += dt
        self.cycle += 1

    def getActualTCPPose(self):
        self._log("getActualTCPPose")
        return [*self.pos.tolist(), *self.rot.as_rotvec().tolist()]

    def getActualQ(self):
        return self.getActualTCPPose()

    def getActualTCPForce(self):
        return [0.0] * 6

    def isProtectiveStopped(self):
        self._log("isProtectiveStopped")
        return self.stopped

    def getInverseKinematics(self, pose, qnear=None):
        return list(pose)

    def getForwardKinematics(self, q):
        return list(q)

    def robot_time_s(self):
        return self.t


class PlaneContact:
    """Half-space ``(p - point)·normal < 0`` is solid; a spring pushes the TCP out along ``normal``."""

    def __init__(self, point_m, normal, stiffness_n_per_mm=20.0):
        self.point = np.asarray(point_m, float)
        self.normal = np.asarray(normal, float) / np.linalg.norm(normal)
        self.k_n_per_m = stiffness_n_per_mm * 1000.0

    def __call__(self, robot: ScriptedRobot) -> np.ndarray:
        pen = -float((robot.pos - self.point) @ self.normal)
        f_base = self.normal * self.k_n_per_m * max(pen, 0.0)
        f_tool = robot.rot.inv().apply(f_base)
        return np.concatenate([f_tool, np.zeros(3)])


class ScriptedSensor(ForceTorqueSensor):
    """One fresh sample per robot cycle from ``contacts``; ``fault(cycle, sample)`` may alter or raise."""

    def __init__(self, robot: ScriptedRobot, contacts=(), noise_n=0.0, seed=0,
                 fault: Callable[[int, WrenchSample], WrenchSample] | None = None):
        self.robot = robot
        self.contacts = list(contacts)
        self.noise_n = noise_n
        self.rng = np.random.default_rng(seed)
        self.fault = fault
        self.offset = np.zeros(6)
        self.raw_offset = np.zeros(6)
        self.reads: list[int] = []

    def _raw(self) -> np.ndarray:
        w = np.zeros(6) + self.raw_offset
        for c in self.contacts:
            w = w + c(self.robot)
        if self.noise_n:
            w = w + self.rng.normal(0, self.noise_n, 6) * np.array([1, 1, 1, 0.01, 0.01, 0.01])
        return w

    def read(self) -> WrenchSample:
        cyc = self.robot.cycle
        self.reads.append(cyc)
        s = WrenchSample(seq=cyc, t_s=self.robot.t, wrench=self._raw() - self.offset)
        if self.fault is not None:
            s = self.fault(cyc, s)
        return s

    def bias(self) -> None:
        self.offset = self._raw()


class FixedPredictor:
    """A ThetaPredictor with scripted answers: a list of (theta_deg, std_deg), one per call."""

    method = "scripted"

    def __init__(self, answers):
        self.answers = list(answers)
        self.calls = 0

    def predict(self, wrench):
        W = np.atleast_2d(np.asarray(wrench, float))
        th, sd = self.answers[min(self.calls, len(self.answers) - 1)]
        self.calls += 1
        return np.full(len(W), th, float), np.full(len(W), sd, float)


class GravityLoad:
    """The tool's weight as a wrist sensor reads it: R^T (0, 0, -m g), torque com × F about the sensor."""

    def __init__(self, mass_kg: float, com_sensor_m=(0.0, 0.0, 0.03)):
        self.mass = mass_kg
        self.com = np.asarray(com_sensor_m, float)

    def __call__(self, robot: ScriptedRobot) -> np.ndarray:
        f = robot.rot.inv().apply([0.0, 0.0, -9.80665 * self.mass])
        return np.concatenate([f, np.cross(self.com, f)])


def scripted_ctx(robot, sensor, tmp_path, guard_params=None):
    """A RunContext over the scripted cell, with a wrench guard."""
    import types

    from earphone_plugins.safety.guard import GuardParams, WrenchGuard
    from pipeline_core.context import RunContext
    from pipeline_core.tool import ToolSpec
    from pipeline_core.variant import Variant

    loaded = types.SimpleNamespace(recipe=types.SimpleNamespace(variant=Variant(), tool=ToolSpec()))
    from pipeline_core.plugins import get_plugins

    ctx = RunContext(loaded, tmp_path, 0, {"robot": robot, "ft_sensor": sensor})
    ctx.stage = get_plugins().registry.stage("phase_executor", "six_phase")  # its declared metrics
    ctx.guard = WrenchGuard(guard_params or GuardParams(), robot, sensor, ctx.state)
    return ctx


class RimContact:
    """A housing face z = 0 with a round hole (centre ``hole_xy_m``, radius ``hole_r_m``) under the horn's
    bottom rim (radius ``rim_r_m`` round the TCP, in the tool xy plane): each rim point below the face
    and outside the hole is pushed up by a spring. Torques about the TCP; wrench in the tool frame."""

    def __init__(self, hole_xy_m, hole_r_m=0.00505, rim_r_m=0.005, stiffness_n_per_mm=20.0, n=90):
        self.hole = np.asarray(hole_xy_m, float)
        self.R = hole_r_m
        a = np.linspace(0, 2 * np.pi, n, endpoint=False)
        self.rim = np.column_stack([rim_r_m * np.cos(a), rim_r_m * np.sin(a), np.zeros(n)])
        self.k = stiffness_n_per_mm * 1000.0 / (n / 2)

    def __call__(self, robot: ScriptedRobot) -> np.ndarray:
        pts = robot.pos + robot.rot.apply(self.rim)
        pen = -pts[:, 2]
        outside = np.linalg.norm(pts[:, :2] - self.hole, axis=1) > self.R
        f = np.where((pen > 0) & outside, self.k * pen, 0.0)
        F = np.array([0.0, 0.0, f.sum()])
        T = np.cross(pts - robot.pos, np.column_stack([np.zeros_like(f), np.zeros_like(f), f])).sum(axis=0)
        return np.concatenate([robot.rot.inv().apply(F), robot.rot.inv().apply(T)])


def probe_strategies():
    """The probe strategies of this process's plugin set (what a recipe run with the installed plugins has)."""
    from earphone_plugins.assembly.probes.registry import STRATEGIES
    from pipeline_core.plugins import get_plugins

    return get_plugins().registry.table(STRATEGIES)


def six_phase_params(**params):
    """``six_phase`` params validated by the installed plugin set's model (every probe strategy's block,
    ``probe.wobble`` ..., present with its defaults)."""
    from pipeline_core.plugins import get_plugins

    return get_plugins().registry.stage("phase_executor", "six_phase").params(**params)
