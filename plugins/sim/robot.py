"""``sim_ur5``: the simulated UR5 behind the RobotBackend interface (ur_rtde names, SI units).

Joint servos (MuJoCo position + velocity actuators, gravity compensated) track targets from
the analytic IK; moves block while simulated time advances; speedL/speedJ/servoL targets are
integrated by ``waitPeriod`` over one control period. A protective stop freezes the arm
until the run ends.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from pipeline_core import transforms as tf
from pipeline_core.interfaces import RobotBackend

from . import kinematics as kin
from .params import SimUR5Params
from .scene import MM
from .trajectory import check_motion, check_pose, trapezoid

GRAVITY = np.array([0.0, 0.0, -9.81])


class SimUR5(RobotBackend):
    """A UR5 in the MuJoCo cell. ``world`` is the shared :class:`SimWorld`."""

    simulated = True

    def __init__(self, params: SimUR5Params, world):
        self.p = params
        self.world = world
        self.control_period_s = params.control_period_s
        self._limits = np.array(params.joint_limits_rad, float)
        self._lo, self._hi = self._limits[:, 0].copy(), self._limits[:, 1].copy()
        self._branch: int | None = None
        self._J_q: np.ndarray | None = None
        self._J_inv: np.ndarray | None = None
        self._T_flange_tcp = np.eye(4)
        self._T_flange_tcp[2, 3] = (params.ft_sensor_height_mm + params.gripper_length_mm) * MM
        self._T_tcp_flange = np.linalg.inv(self._T_flange_tcp)
        self._q_cmd = world.q()
        self._mode = "idle"
        self._xd_target = np.zeros(6)
        self._xd = np.zeros(6)
        self._speed_acc = 0.25
        self._speed_until_s = math.inf
        self._qd_target = np.zeros(6)
        self._qd = np.zeros(6)
        self._servo_q = self._q_cmd.copy()
        self._stopped = False
        self.protective_stop_reason: str | None = None
        self._ft_zero = np.zeros(6)
        self.digital_out: dict[int, bool] = {}
        self.payload_kg = params.gripper_mass_kg
        self.gripper_output = 0

    # ------------------------------------------------------------------ kinematics
    def _fk(self, q) -> np.ndarray:
        return kin.fk_flange(q) @ self._T_flange_tcp

    def _ik(self, T_base_tcp: np.ndarray, q_near) -> np.ndarray:
        T06 = T_base_tcp @ self._T_tcp_flange
        q, branch = kin.ik_near(T06, q_near, self._limits, self._branch)
        if q is None:
            if not kin.ik_flange_all(T06):
                raise ValueError(f"pose {tf.T_to_pose(T_base_tcp)} is out of the UR5's reach")
            raise ValueError(f"pose {tf.T_to_pose(T_base_tcp)} needs joints outside the joint limits")
        self._branch = branch
        return q

    def getInverseKinematics(self, pose: list[float], qnear: list[float] | None = None) -> list[float]:
        near = self.world.q() if qnear is None else np.asarray(qnear, float)
        if near.shape != (6,) or not np.all(np.isfinite(near)):
            raise ValueError(f"getInverseKinematics needs 6 finite joints in qnear, got {qnear!r}")
        return self._ik(tf.pose_to_T(check_pose(pose, "getInverseKinematics")), near).tolist()

    def getForwardKinematics(self, q: list[float]) -> list[float]:
        return tf.T_to_pose(self._fk(np.asarray(q, float)))

    # ------------------------------------------------------------------ stepping
    def _external_force_base(self) -> np.ndarray:
        """The force on the tool in base axes minus the payload's weight (gripper, and the horn when held)."""
        w = self.world
        mass = self.payload_kg + (w.variant.horn.mass_g * 1e-3 if w.grasped else 0.0)
        return w.ft_site_R() @ w.wrench_sensor_frame()[:3] - mass * GRAVITY

    def _external_force_n(self) -> float:
        """|F| at the tool minus the payload's weight (what the controller's stop watches)."""
        if self.world.data.ncon == 0:
            return 0.0  # nothing touches anything: only gravity and inertia load the tool
        F_base = self._external_force_base()
        return float(np.sqrt(F_base @ F_base))

    def _period(self, q_des, qd_des) -> bool:
        """Servo to ``q_des`` for one period; False if a protective stop happened."""
        w = self.world
        if self._stopped:
            w.step_period()
            return False
        w.set_servo(q_des, qd_des)
        w.step_period()
        self._q_cmd = np.asarray(q_des, float)
        if self._collided():
            return False
        f = self._external_force_n()
        if f > self.p.protective_stop_force_n:
            self._protective_stop(f"external force {f:.1f} N > {self.p.protective_stop_force_n} N")
            return False
        return True

    def _protective_stop(self, reason: str) -> None:
        if self._stopped:
            return
        self._stopped = True
        self.protective_stop_reason = reason
        self._mode = "idle"
        self.world.brake()
        self._q_cmd = self.world.q()

    def _settle(self, q_goal) -> None:
        for _ in range(int(0.2 / self.control_period_s)):
            if np.max(np.abs(self.world.q() - q_goal)) < 1e-6 or not self._period(q_goal, np.zeros(6)):
                return

    # ------------------------------------------------------------------ control
    def moveJ(self, q: list[float], speed: float = 1.05, acceleration: float = 1.4) -> bool:
        q_goal = np.asarray(q, dtype=float)
        if q_goal.shape != (6,) or not np.all(np.isfinite(q_goal)):
            raise ValueError(f"moveJ needs 6 finite joint values, got {q!r}")
        check_motion(speed, acceleration, "moveJ")
        bad = [i for i in range(6) if not self._limits[i, 0] <= q_goal[i] <= self._limits[i, 1]]
        if bad:
            raise ValueError(f"moveJ target violates the limits of joint(s) {[i + 1 for i in bad]}: {q_goal.tolist()}")
        if self._stopped:
            return False
        self._mode = "idle"
        q0 = self._q_cmd.copy()
        dq = q_goal - q0
        dist = float(np.max(np.abs(dq)))
        T, s = trapezoid(dist, min(speed, self.p.max_joint_speed_rad_s), acceleration)
        dt = self.control_period_s
        n = int(math.ceil(T / dt))
        prev = q0
        for k in range(1, n + 1):
            qk = q0 + dq * s(k * dt)
            if not self._period(qk, (qk - prev) / dt):
                return False
            prev = qk
        self._settle(q_goal)
        return not self._stopped

    def moveL(self, pose: list[float], speed: float = 0.25, acceleration: float = 1.2) -> bool:
        T_goal = tf.pose_to_T(check_pose(pose, "moveL"))
        check_motion(speed, acceleration, "moveL")
        T0 = self._fk(self._q_cmd)
        dp = T_goal[:3, 3] - T0[:3, 3]
        rv = tf.rotvec_between(T0[:3, :3], T_goal[:3, :3])
        lin, ang = float(np.linalg.norm(dp)), float(np.linalg.norm(rv))
        # ur_rtde: `speed` is m/s for translation and, for rotation, rad/s
        Tl, sl = trapezoid(lin, speed, acceleration)
        Ta, sa = trapezoid(ang, speed, acceleration)
        s = sl if Tl >= Ta else sa
        dur = max(Tl, Ta)
        dt = self.control_period_s
        n = max(int(math.ceil(dur / dt)), 1)

        def T_at(x: float) -> np.ndarray:
            T = np.eye(4)
            T[:3, :3] = tf.rotvec_to_matrix(rv * x) @ T0[:3, :3]
            T[:3, 3] = T0[:3, 3] + dp * x
            return T

        # check the whole path before moving: reachable, within limits, no jump through a singularity
        path = [self._q_cmd.copy()]
        checks = max(8, min(200, int(lin / 0.002) + int(ang / 0.02)))
        for j in range(1, checks + 1):
            qj = self._ik(T_at(j / checks), path[-1])
            if np.max(np.abs(qj - path[-1])) > 0.5:
                raise ValueError(f"moveL to {list(pose)} passes through a singularity (joint jump)")
            path.append(qj)
        if self._stopped:
            return False
        self._mode = "idle"
        prev = self._q_cmd.copy()
        for k in range(1, n + 1):
            qk = self._ik(T_at(s(k * dt)), prev)
            if not self._period(qk, (qk - prev) / dt):
                return False
            prev = qk
        self._settle(prev)
        return not self._stopped

    def speedL(self, xd: list[float], acceleration: float = 0.25, time: float = 0.0) -> bool:
        v = np.asarray(xd, dtype=float)
        if v.shape != (6,) or not np.all(np.isfinite(v)) or not (math.isfinite(acceleration) and acceleration > 0):
            raise ValueError(f"speedL needs 6 finite values and an acceleration > 0, got {v!r}, {acceleration!r}")
        if self._stopped:
            return False
        if self._mode != "speed":
            self._xd = np.zeros(6) if self._mode != "speedj" else self.world.tcp_jacobian() @ self._qd
        self._mode = "speed"
        self._xd_target = v
        self._speed_acc = max(acceleration, 1e-6)
        self._speed_until_s = self.world.time_s + time if time > 0 else math.inf
        return True

    def speedJ(self, qd: list[float], acceleration: float = 0.5, time: float = 0.0) -> bool:
        v = np.asarray(qd, dtype=float)
        if v.shape != (6,) or not np.all(np.isfinite(v)) or not (math.isfinite(acceleration) and acceleration > 0):
            raise ValueError(f"speedJ needs 6 finite joint speeds and an acceleration > 0, got {qd!r}, "
                             f"{acceleration!r}")
        if self._stopped:
            return False
        if self._mode != "speedj":
            self._qd = np.zeros(6) if self._mode != "speed" else self._jinv_xd()
        self._mode = "speedj"
        self._qd_target = v
        self._speed_acc = max(acceleration, 1e-6)
        self._speed_until_s = self.world.time_s + time if time > 0 else math.inf
        return True

    def _jinv_xd(self) -> np.ndarray:
        Jinv = self._jinv()
        return np.zeros(6) if Jinv is None else Jinv @ self._xd

    def _speedj_update(self) -> None:
        """One period of speedJ: ramp the joint speeds (the leading joint at the acceleration), integrate."""
        dt = self.control_period_s
        target = self._qd_target if self.world.time_s < self._speed_until_s else np.zeros(6)
        step = target - self._qd
        lim = self._speed_acc * dt
        m = float(np.abs(step).max())
        self._qd = target.copy() if m <= lim else self._qd + step * (lim / m)
        if float(np.abs(self._qd).max()) > self.p.max_joint_speed_rad_s:
            self._protective_stop("speedJ: joint speed limit")
            self.world.step_period()
            return
        q = self._q_cmd + self._qd * dt
        if ((q < self._lo) | (q > self._hi)).any():
            self._protective_stop("speedJ: joint limit reached")
            self.world.step_period()
            return
        self._period(q, self._qd)

    def servoL(self, pose, speed, acceleration, time, lookahead_time, gain) -> bool:
        T = tf.pose_to_T(check_pose(pose, "servoL"))
        if self._stopped:
            return False
        near = self._servo_q if self._mode == "servo" else self._q_cmd
        self._servo_q = self._ik(T, near)
        self._mode = "servo"
        return True

    def stopL(self, a: float = 10.0) -> None:
        if not self._stopped and self._mode in ("speed", "speedj"):  # ramp down (speedJ: a in rad/s², leading joint)
            joint = self._mode == "speedj"
            if joint:
                self._qd_target = np.zeros(6)
            else:
                self._xd_target = np.zeros(6)
            self._speed_acc = max(a, 1e-6)
            update = self._speedj_update if joint else self._speed_update
            for _ in range(int(2.0 / self.control_period_s)):
                if not np.any(self._qd if joint else self._xd):
                    break
                update()
        self._mode = "idle"

    def _speed_update(self) -> None:
        """One period of speedL: ramp the TCP velocity, map it to joint velocities (J^-1), integrate."""
        dt = self.control_period_s
        target = self._xd_target if self.world.time_s < self._speed_until_s else np.zeros(6)
        step = target - self._xd
        lim = self._speed_acc * dt
        nrm = math.sqrt(float(step @ step))
        self._xd = target.copy() if nrm <= lim else self._xd + step * (lim / nrm)
        Jinv = self._jinv()
        qd = None if Jinv is None else Jinv @ self._xd
        if qd is None or float(np.abs(qd).max()) > self.p.max_joint_speed_rad_s:
            self._protective_stop("speedL: joint speed limit or singularity")
            self.world.step_period()
            return
        q = self._q_cmd + qd * dt
        if ((q < self._lo) | (q > self._hi)).any():
            self._protective_stop("speedL: joint limit reached")
            self.world.step_period()
            return
        self._period(q, qd)

    def _jinv(self) -> np.ndarray | None:
        """J^-1 at the commanded joints, recomputed when they moved > 1 mrad (speedL's velocity map)."""
        if self._J_q is None or float(np.abs(self._q_cmd - self._J_q).max()) > 1e-3:
            try:
                self._J_inv = np.linalg.inv(self.world.tcp_jacobian())
            except np.linalg.LinAlgError:
                self._J_inv = None
            self._J_q = self._q_cmd.copy()
        return self._J_inv

    def moveUntilContact(self, xd: list[float], direction: Sequence[float] = (0.0,) * 6,
                         acceleration: float = 1.2) -> bool:
        """ur_rtde semantics: move at ``xd`` until contact, then retract to where contact began.

        Contact = payload-compensated tool force along the detection direction (``direction``, or
        the motion itself when all zero) above ``contact_detect_force_n``. False on timeout/stop.
        """
        v = np.asarray(xd, dtype=float)
        dvec = np.asarray(direction, dtype=float)[:3]
        if not np.any(dvec):
            dvec = v[:3]
        n = float(np.linalg.norm(dvec))
        if v.shape != (6,) or n == 0.0:
            raise ValueError(f"moveUntilContact needs a nonzero linear speed or direction, got {list(v)}")
        dvec = dvec / n
        start_pose, t0 = None, self.world.time_s
        self.speedL(v.tolist(), acceleration)
        while not self._stopped and self.world.time_s - t0 < self.p.contact_timeout_s:
            pose = self.getActualTCPPose()
            self.waitPeriod(self.initPeriod())
            along = -float(self._external_force_base() @ dvec)  # the obstacle pushes back against the motion
            if along <= 0.3 * self.p.contact_detect_force_n:
                start_pose = None  # transients while the speed ramps are not contact
            elif start_pose is None:
                start_pose = pose
            if along > self.p.contact_detect_force_n:
                self.stopL(max(acceleration, 10.0))
                return self.moveL(start_pose or pose, 0.01, 0.5)
        self.stopL(max(acceleration, 10.0))
        return False

    def triggerProtectiveStop(self) -> bool:
        self._protective_stop("triggerProtectiveStop")
        return True

    def isProtectiveStopped(self) -> bool:
        self._collided()
        return self._stopped

    # ------------------------------------------------------------------ the scanner as an obstacle
    def obstacle_contacts(self) -> list[tuple[str, str]] | None:
        """Contacts with the scanner head, carriage or axis: the ones the arm stopped on, else those now."""
        hit = self.world.scanner.collision
        return list(hit) if hit is not None else self.world.scanner_contacts()

    def _collided(self) -> bool:
        """A contact with the scanner (the world braked on it): the controller's protective stop."""
        hit = self.world.scanner.collision
        if hit is not None and not self._stopped:
            self._protective_stop("collision with the scanner: " + ", ".join(f"{a} touches {b}" for a, b in hit))
        return hit is not None

    def zeroFtSensor(self) -> bool:
        self._ft_zero = self.world.wrench_base_at_tcp()
        return True

    def setStandardDigitalOut(self, output_id: int, signal_level: bool) -> bool:
        self.digital_out[int(output_id)] = bool(signal_level)
        if int(output_id) == self.gripper_output:
            return self.world.set_gripper(bool(signal_level))
        return True

    def initPeriod(self) -> float:
        return self.world.time_s

    def waitPeriod(self, t_cycle_start: float) -> None:
        if self._stopped or self._mode == "idle":
            self._period(self._q_cmd, np.zeros(6))
        elif self._mode == "speed":
            self._speed_update()
        elif self._mode == "speedj":
            self._speedj_update()
        else:  # servo: rate-limited towards the servo target
            dt = self.control_period_s
            dq = self._servo_q - self._q_cmd
            lim = self.p.max_joint_speed_rad_s * dt
            m = float(np.max(np.abs(dq)))
            q = self._servo_q if m <= lim else self._q_cmd + dq * (lim / m)
            self._period(q, (q - self._q_cmd) / dt)

    # ------------------------------------------------------------------ receive
    def getActualTCPPose(self) -> list[float]:
        return self.world.tcp_pose()

    def getActualQ(self) -> list[float]:
        return self.world.q().tolist()

    def getActualTCPForce(self) -> list[float]:
        return (self.world.wrench_base_at_tcp() - self._ft_zero).tolist()

    def robot_time_s(self) -> float:
        return self.world.time_s
