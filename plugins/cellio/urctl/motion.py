"""The control script's motion "threads" and what the arm does in one controller cycle.

A real control script runs its moves in URScript threads (move, speed, servo, force) and a robot can be
controlled by one of them at a time: a second one issuing motion is a runtime error ("Another thread is
already controlling the robot") that stops the program. Here each thread is a small state; every cycle
:meth:`Motion.step` turns the controlling one into one period of joint velocity, sent to the sim arm as a
``speedJ`` (integrated exactly over the period) and stepped with ``waitPeriod``. Trajectories advance at the
pendant's speed slider times the safety scaling (UR's speed scaling).

Modelled: trapezoidal moveJ (joint space) and moveL (straight line, rotation vector interpolated);
speedJ/speedL ramps at their acceleration; servoJ/servoL as a first-order follower with time constant
``lookahead_time`` scaled by ``300 / gain``; stopL/stopJ ramps; force mode as a compliance law on the
selected axes of the task frame (speed = gain * 0.01 m/s per N of wrench error, limited by ``limits``,
low-passed by damping). Not modelled: the controller's dynamics, blending, the exact servo filter.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from earphone_plugins.sim.trajectory import trapezoid
from pipeline_core import transforms as tf

from .controller import ScriptError

FORCE_GAIN_M_S_PER_N = 0.01


class Move:
    """A moveJ or moveL in progress (``owner``: "move" thread or the blocking "main" thread)."""

    def __init__(self, kind: str, motion: Motion, target, speed: float, accel: float, owner: str):
        self.kind, self.owner, self.tau = kind, owner, 0.0
        if not (math.isfinite(speed) and speed > 0 and math.isfinite(accel) and accel > 0):
            raise ScriptError(f"move{kind}: speed and acceleration must be > 0")
        q0 = motion.q_cmd.copy()
        if kind == "j":
            goal = np.asarray(target, float)
            self.duration, s = trapezoid(float(np.max(np.abs(goal - q0))), speed, accel)
            self.q_at = lambda tau: q0 + (goal - q0) * s(tau)
        else:
            T0 = motion.pose_T(q0)
            T1 = motion.tcp_T_of(target)
            dp = T1[:3, 3] - T0[:3, 3]
            rv = tf.rotvec_between(T0[:3, :3], T1[:3, :3])
            dl, sl = trapezoid(float(np.linalg.norm(dp)), speed, accel)
            da, sa = trapezoid(float(np.linalg.norm(rv)), speed, accel)
            self.duration, s = (dl, sl) if dl >= da else (da, sa)

            def q_at(tau: float) -> np.ndarray:
                x = s(tau)
                T = np.eye(4)
                T[:3, :3] = tf.rotvec_to_matrix(rv * x) @ T0[:3, :3]
                T[:3, 3] = T0[:3, 3] + dp * x
                return motion.ik_T(T, motion.q_cmd)

            self.q_at = q_at

    def next_q(self, dt: float) -> np.ndarray:
        self.tau += dt
        return self.q_at(min(self.tau, self.duration))

    @property
    def done(self) -> bool:
        return self.tau >= self.duration


class Motion:
    """The arm as the control script commands it: commanded joints, velocities, the motion threads."""

    def __init__(self, arm: Any, world: Any, T_flange_tcp: np.ndarray, period_s: float):
        self.world = world
        self.dt = period_s
        self.T_flange_simtcp = T_flange_tcp
        self.T_flange_tcp = T_flange_tcp.copy()  # the active TCP (set_tcp changes it)
        self.reset_arm(arm)
        self.move: Move | None = None
        self.speed: dict | None = None
        self.servo: dict | None = None
        self.force: dict | None = None
        self.stop: dict | None = None
        self.damping, self.gain_scaling = 0.025, 0.5
        self.v_force = np.zeros(6)

    def reset_arm(self, arm: Any) -> None:
        self.arm = arm
        self.q_cmd = np.asarray(arm.getActualQ(), float)
        self.qd = np.zeros(6)
        self.xd = np.zeros(6)

    # ------------------------------------------------------------------ kinematics with the active TCP
    def flange_T(self, q) -> np.ndarray:
        return tf.pose_to_T(self.arm.getForwardKinematics(list(q))) @ np.linalg.inv(self.T_flange_simtcp)

    def pose_T(self, q, tcp: np.ndarray | None = None) -> np.ndarray:
        return self.flange_T(q) @ (self.T_flange_tcp if tcp is None else tcp)

    def tcp_T_of(self, pose) -> np.ndarray:
        v = np.asarray(pose, float)
        if v.shape != (6,) or not np.all(np.isfinite(v)):
            raise ScriptError(f"invalid pose {list(pose)}")
        return tf.pose_to_T(v)

    def ik_T(self, T_tcp: np.ndarray, qnear, tcp: np.ndarray | None = None) -> np.ndarray:
        """Joints reaching TCP pose ``T_tcp``; ScriptError ("Inverse kinematics failed") when none."""
        T_sim = T_tcp @ np.linalg.inv(self.T_flange_tcp if tcp is None else tcp) @ self.T_flange_simtcp
        try:
            return np.asarray(self.arm.getInverseKinematics(tf.T_to_pose(T_sim), list(qnear)), float)
        except ValueError as exc:
            raise ScriptError(f"Inverse kinematics failed: {exc}") from None

    def ik_exists(self, pose, qnear) -> bool:
        try:
            self.ik_T(self.tcp_T_of(pose), qnear)
            return True
        except ScriptError:
            return False

    # ------------------------------------------------------------------ threads
    def controlling(self) -> str | None:
        if self.move is not None:
            return self.move.owner + " thread" if self.move.owner == "move" else "main thread"
        if self.speed is not None:
            return "speed thread"
        if self.servo is not None:
            return "servo thread"
        return None

    def claim(self, who: str) -> None:
        """``who`` starts issuing motion; another controlling thread makes it a runtime error."""
        other = self.controlling()
        if other is not None and other != who:
            raise ScriptError(f"Another thread is already controlling the robot ({other}; {who} tried to move)")

    def start_move(self, kind: str, target, speed: float, accel: float, owner: str) -> Move:
        self.move = None
        self.claim("move thread" if owner == "move" else "main thread")
        self.stop = None
        self.move = Move(kind, self, target, speed, accel, owner)
        return self.move

    def start_stop(self, kind: str, decel: float) -> None:
        """stopL / stopJ: ramp the commanded velocity to zero (when the main thread controls the arm)."""
        self.move = None
        if self.controlling() is not None:
            return  # a speed or servo thread keeps control: the stop in the main thread has no effect
        a = max(decel, 1e-6)
        v = float(np.linalg.norm(self.xd[:3])) if kind == "l" else float(np.max(np.abs(self.qd)))
        t_stop = v / a
        self.stop = {"qd0": self.qd.copy(), "T": t_stop, "t": 0.0} if t_stop > 0 else None

    def kill_all(self) -> None:
        self.move = self.speed = self.servo = self.force = self.stop = None
        self.qd = np.zeros(6)
        self.xd = np.zeros(6)

    # ------------------------------------------------------------------ one cycle
    def step(self, scale: float) -> None:
        dt = self.dt
        qd = np.zeros(6)
        if self.stop is not None:
            st = self.stop
            st["t"] += dt
            frac = max(0.0, 1.0 - st["t"] / st["T"]) if st["T"] > 0 else 0.0
            qd = st["qd0"] * frac
            if frac <= 0.0:
                self.stop = None
        elif self.move is not None:
            q_next = self.move.next_q(dt * scale)
            qd = (q_next - self.q_cmd) / dt
            if self.move.done and self.move.owner == "move":
                self.move = None
        elif self.servo is not None:
            sv = self.servo
            tau = max(sv["lookahead"], 1e-3) * 300.0 / max(sv["gain"], 1.0)
            qd = (sv["q"] - self.q_cmd) * min(1.0, dt / tau) / dt * scale
        elif self.speed is not None and self.speed["type"] == "j":
            qd = self._ramp(self.qd, np.asarray(self.speed["target"]) * scale, self.speed["acc"], "max")
        elif self.speed is not None or self.force is not None:
            xd = self._ramp(self.xd, np.asarray(self.speed["target"]) * scale if self.speed else np.zeros(6),
                            self.speed["acc"] if self.speed else 10.0, "norm")
            self.xd = xd
            xd = xd + self._force_velocity(xd)
            try:
                qd = np.linalg.solve(self.world.tcp_jacobian(), xd)
            except np.linalg.LinAlgError:
                raise ScriptError("speedl: singularity") from None
        self._apply(qd)

    def _ramp(self, cur: np.ndarray, target: np.ndarray, acc: float, how: str) -> np.ndarray:
        step = target - cur
        lim = max(acc, 1e-6) * self.dt
        m = float(np.max(np.abs(step))) if how == "max" else float(np.linalg.norm(step[:3]))
        return target.copy() if m <= lim else cur + step * (lim / m)

    def _force_velocity(self, xd_motion: np.ndarray) -> np.ndarray:
        """Force mode: the compliance velocity on the selected axes (base frame); the motion's own velocity
        on those axes is replaced."""
        fm = self.force
        if fm is None:
            return np.zeros(6)
        R = tf.rotvec_to_matrix(fm["frame"][3:])
        F = np.asarray(self.arm.getActualTCPForce(), float)
        F_task = np.concatenate([R.T @ F[:3], R.T @ F[3:]])
        x_task = np.concatenate([R.T @ xd_motion[:3], R.T @ xd_motion[3:]])
        sel = np.asarray(fm["sel"], bool)
        err = np.asarray(fm["wrench"], float) + F_task  # the wrench applied to the environment is -F
        v_target = np.clip(FORCE_GAIN_M_S_PER_N * self.gain_scaling * err, -np.abs(fm["limits"]),
                           np.abs(fm["limits"]))
        tau = 0.02 + 0.2 * (1.0 - self.damping)
        self.v_force += (np.where(sel, v_target, 0.0) - self.v_force) * min(1.0, self.dt / tau)
        corr = np.where(sel, self.v_force - x_task, 0.0)
        return np.concatenate([R @ corr[:3], R @ corr[3:]])

    def _apply(self, qd: np.ndarray) -> None:
        if not np.all(np.isfinite(qd)):
            raise ScriptError("motion produced a non-finite joint speed")
        self.arm.speedJ(qd.tolist(), 1e6, 0.0)
        self.arm.waitPeriod(0.0)
        self.qd = qd
        self.q_cmd = self.q_cmd + qd * self.dt
        if self.speed is None and self.force is None:
            try:
                self.xd = self.world.tcp_jacobian() @ qd
            except Exception:  # noqa: BLE001 - the TCP speed is reported best effort
                self.xd = np.zeros(6)

    def is_steady(self) -> bool:
        return (self.move is None and self.stop is None and self.speed is None and self.servo is None
                and float(np.max(np.abs(self.qd))) < 1e-4 and float(np.max(np.abs(self.world.qd()))) < 1e-3)
