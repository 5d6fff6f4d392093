"""``six_phase``: pick each horn per the side rule, insert it in phases I-VI, check and report.

One housing (the variant's side) as before, or a brace's two (``sides: [left, right]``): the horns are
shared out and the assemblies ordered by :func:`.brace.plan_brace`, each runs with its side's θ model
(:func:`pipeline_core.artifacts.theta_model_for`) and leaves a record in ``ctx.state.extra["assemblies"]``
(docs/line.md). A side that cannot be assembled (no housing found) fails with its reason and no motion; the
others still run; the stage then fails naming the failed side(s).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from pipeline_core.artifacts import AssemblyResult, PartPoses, theta_model_for
from pipeline_core.errors import InfrastructureError, StageFailed
from pipeline_core.files import write_atomic

from .brace import Assembly, plan_brace, side_rule_turn_deg, yaw_of
from .freemoves import FreeMoves
from .motion import ControlLoop, make_pose, pose_R, tool_down
from .params import SixPhaseParams
from .phases import EZ, PhaseError, Phases
from .probes.base import ProbeStrategies, check_probe_strategies, installed_strategies

MM = 1e-3


def side_rule_rotation_deg(poses: PartPoses, side: str, T_base_housing: np.ndarray, T_base_horn: np.ndarray,
                           target_deg: float | None) -> float:
    """Rotation about base z (deg) to apply between pick and place so the bead faces the side.

    The matcher's ``gripper_rotation_deg`` wins; otherwise it is computed from the bead's angle in
    the horn frame and the target direction in the housing frame (left: 180°, right: 0° by default).
    """
    if poses.gripper_rotation_deg is not None:
        return float(poses.gripper_rotation_deg)
    if poses.horn_dispensing_deg is None:
        return 0.0
    return side_rule_turn_deg(poses.horn_dispensing_deg, side, T_base_housing, T_base_horn, target_deg)


class SixPhaseExecutor:
    """The phase executor stage (kind phase_executor); built once per run (line mode: once for all braces)."""

    def __init__(self, params: SixPhaseParams, ctx, strategies: ProbeStrategies | None = None):
        self.p = params
        self.strategies = strategies if strategies is not None else installed_strategies()
        check_probe_strategies(params, self.strategies, ctx)
        if params.motion.blend:
            try:
                import ruckig  # noqa: F401 - the blended free moves need it; say so before anything moves
            except ImportError as exc:
                raise InfrastructureError(f"six_phase: motion.blend needs ruckig ({exc}): pip install "
                                          "'earphone-cell[sim]' (or [hardware]), or set motion.blend: false") from None
        #: where the robot waited when the run's first assembly started (line mode returns there)
        self.wait: dict | None = None

    # ------------------------------------------------------------------ stage entry
    def run(self, ctx) -> None:
        if ctx.guard is None:
            raise StageFailed("six_phase: no safety guard in ctx.guard; the recipe needs a `guard:` block")
        p = self.p
        poses: PartPoses = ctx.artifacts["poses"]
        model = ctx.artifacts["theta_model"]
        sides = list(p.sides) if p.sides else [ctx.variant.side]
        loop = ControlLoop(ctx, ctx.guard, p)
        moves = FreeMoves(loop, p)
        robot = loop.robot
        tcp = robot.getActualTCPPose()
        if self.wait is None:
            self.wait = {"q": [float(v) for v in robot.getActualQ()], "tcp_pose_base": [float(v) for v in tcp]}
        ctx.state.extra["wait_pose"] = dict(self.wait)
        plan = plan_brace(poses, sides, p.nests_base_mm, p.nest_base_mm, p.dispensing_target_deg,
                          np.asarray(tcp[:3], float) / MM)
        if len(sides) == 1 and plan[0].reason:  # one housing, as before: nothing to assemble is a failure
            raise StageFailed(f"six_phase: {plan[0].reason}")
        records: list[dict] = []
        ctx.state.extra["assemblies"] = records
        ctx.state.extra["assembly"] = {}
        results: list[AssemblyResult] = []
        try:
            for a in plan:
                results.append(self._one(ctx, loop, moves, a, model, records))
        finally:
            self._finish(ctx, loop, records, results)
        failed = [r for r in records if not r["success"]]
        if failed:
            why = "; ".join(f"{r['side']}: {r['reason']}" for r in failed)
            raise StageFailed(why if len(sides) == 1 else f"six_phase: {len(failed)} of {len(records)} assemblies "
                              f"failed ({', '.join(r['side'] for r in failed)}): {why}", phase="check")

    def _one(self, ctx, loop: ControlLoop, moves: FreeMoves, a: Assembly, model, records: list[dict]) -> AssemblyResult:
        """One housing: its record in ``records``, ``extra["assembly"]`` its section (the last one's stays)."""
        robot = loop.robot
        section: dict = {"side": a.side, "nest": a.nest}
        ctx.state.extra["assembly"] = section
        rec: dict[str, Any] = {"side": a.side, "nest": a.nest, "pick_start_s": None, "seated_s": None, "end_s": None,
               "success": False, "reason": a.reason, "theta_deg": None, "probe_mode": None, "probe_fallback": False,
               "peak_force_n": None, "seated_depth_mm": None, "axis_error_deg": None, "turn_deg": a.turn_deg,
               "planning_wall_s": 0.0}
        records.append(rec)
        result = AssemblyResult(success=False, reason=a.reason)
        if a.reason:  # nothing to assemble on this side: no motion
            rec["end_s"] = float(robot.robot_time_s())
            section.update({"success": False, "reason": a.reason})
            return result
        loop.side = a.side
        phases = Phases(loop, self.p, ctx, self.strategies)
        n_phases, i_trace, plan_s = len(ctx.state.phases), len(loop.trace.t_s), moves.planning_wall_s
        n_moves = len(moves.log)
        try:
            result = self._assemble(ctx, loop, moves, phases, a, theta_model_for(model, a.side), rec, i_trace)
        except PhaseError as exc:
            result.reason = str(exc)
            section["failed_phase"] = exc.phase
            ctx.guard.trip("phase_failed", str(exc), loop.last.w if loop.last else None)
        except TimeoutError as exc:
            result.reason = str(exc)
            ctx.guard.trip("phase_failed", f"{loop.phase}: {exc}", loop.last.w if loop.last else None)
        finally:
            for ph in ctx.state.phases[n_phases:]:
                ph.setdefault("side", a.side)
            section.update({
                "success": result.success, "reason": result.reason, "theta_deg": result.theta_deg,
                "seated_depth_mm": result.seated_depth_mm, "axis_error_deg": result.axis_error_deg,
                "peak_force_n": result.peak_force_n, "turn_deg": a.turn_deg, "free_moves": moves.log[n_moves:],
                **result.meta})
            chk = section.get("check", {})  # the seat check's figures, also when it tripped
            ph2 = section.get("phase_II") or {}
            rec.update({"success": result.success, "reason": result.reason, "theta_deg": result.theta_deg,
                        "end_s": float(robot.robot_time_s()), "probe_mode": ph2.get("probe_mode"),
                        "probe_fallback": bool(ph2.get("probe_fallback", False)),
                        "peak_force_n": chk.get("peak_force_n", result.peak_force_n),
                        "seated_depth_mm": chk.get("seated_depth_mm", result.seated_depth_mm),
                        "axis_error_deg": chk.get("axis_error_deg", result.axis_error_deg),
                        "planning_wall_s": moves.planning_wall_s - plan_s, "free_moves": moves.log[n_moves:],
                        **({"phase_II": ph2} if ph2 else {})})
        return result

    def _finish(self, ctx, loop: ControlLoop, records: list[dict], results: list[AssemblyResult]) -> None:
        """The stage's artifact, metrics (worst over the brace's assemblies) and trace."""
        last = results[-1] if results else AssemblyResult(success=False)
        bad = [r for r in records if not r["success"]]
        ctx.artifacts["assembly"] = AssemblyResult(
            success=bool(records) and not bad, reason="; ".join(f"{r['side']}: {r['reason']}" for r in bad),
            theta_deg=last.theta_deg, seated_depth_mm=last.seated_depth_mm, axis_error_deg=last.axis_error_deg,
            peak_force_n=last.peak_force_n, meta={**last.meta, "assemblies": len(records)})
        ctx.state.extra["assembly"]["max_abs_wrench"] = loop.max_abs_wrench.tolist()
        peaks = [r["peak_force_n"] for r in records if r["peak_force_n"] is not None]
        ctx.report_metric("peak_force_n", max(peaks) if peaks else float(np.max(loop.max_abs_wrench[:3])))
        hole = float(ctx.variant.housing.hole_depth_mm)
        depths = [r["seated_depth_mm"] for r in records if r["seated_depth_mm"] is not None]
        ctx.report_metric("seated_depth_mm", max(depths, key=lambda d: abs(d - hole)) if depths else None)
        axes = [r["axis_error_deg"] for r in records if r["axis_error_deg"] is not None]
        ctx.report_metric("axis_error_deg", max(axes) if axes else None)
        self._write_trace(ctx, loop)

    # ------------------------------------------------------------------ the cycle
    def _assemble(self, ctx, loop: ControlLoop, moves: FreeMoves, ph: Phases, a: Assembly, model, rec: dict,
                  i_trace: int) -> AssemblyResult:
        p = self.p
        robot = loop.robot
        assert a.T_housing is not None and a.horn_mm is not None
        T_h = a.T_housing
        c = T_h[:3, 3] * MM  # hole opening centre, base (m)
        horn = a.horn_mm * MM  # horn bottom centre in the nest (m)
        hole_depth = float(ctx.variant.housing.hole_depth_mm)
        rot_deg = a.turn_deg
        # pick: any gripper yaw works for a round horn; keep the tool's current yaw, turn by the rule after
        yaw0 = yaw_of(pose_R(robot.getActualTCPPose()).as_matrix() @ np.diag([1.0, -1.0, -1.0]))
        # ... turned on the way to the nest (empty gripper, within the time the other joints need) so the wrist
        # ends the placement nearer its wait angle: no winding up over the braces, a shorter way back
        yaw0 += moves.pick_yaw_offset(horn, yaw0, np.deg2rad(rot_deg), self.wait["q"][5] if self.wait else None)
        R_pick = tool_down(yaw0)
        R_place = tool_down(yaw0 + np.deg2rad(rot_deg))
        loop.set_task_frame(np.zeros(3), Rotation.identity())  # free moves start in the base frame
        t0 = robot.robot_time_s()
        rec["pick_start_s"] = float(t0)
        loop.set_phase("pick")
        robot.setStandardDigitalOut(p.gripper_output, False)
        moves.to_grasp(horn, R_pick)
        robot.setStandardDigitalOut(p.gripper_output, True)
        loop.hold(p.gripper_close_s)
        # lift out of the nest, at least to the transfer height above the housing's top (a level transfer)
        lift_mm = max(p.lift_mm, (c[2] - horn[2]) / MM + p.transfer_height_mm)
        t1 = [0.0]

        def lifted() -> None:  # the pick ends where the lift point is passed, the transfer starts
            t1[0] = robot.robot_time_s()
            ctx.record_phase("pick", t0, t1[0], gripper_rotation_deg=rot_deg)
            loop.set_phase("transfer")
        # the transfer is planned in the housing frame {H}: z is the hole's axis, out of it
        R_base_H = Rotation.from_matrix(T_h[:3, :3])
        loop.set_task_frame(c, R_base_H)
        x_tool = (R_base_H.inv() * R_place).apply([1.0, 0.0, 0.0])
        R_place = tool_down(float(np.arctan2(x_tool[1], x_tool[0])))  # tool z along -z_H, bead kept
        origin = np.zeros(3)
        # over the housing turning the horn by the side rule (blended: the wrist turns while the other joints
        # move), then the short, precise descent to the approach height
        moves.to_housing(horn, R_pick, lift_mm, R_place, lifted)
        loop.tare()  # sensor tared in free space, tool still, right before contact
        ctx.record_phase("transfer", t1[0], robot.robot_time_s())

        meta: dict = {"insert_attempts": 0}
        theta = None
        for attempt in range(p.max_insert_attempts):
            meta["insert_attempts"] = attempt + 1
            if attempt:  # lift off where the horn is and start again from phase I (a fresh position error)
                loop.set_phase("retry")
                pose = loop.pose()
                loop.move_to(make_pose([pose[0], pose[1], p.approach_height_mm * MM], R_place), p.grasp_speed_mm_s,
                             tol_mm=0.02, tol_deg=0.05)
            try:
                contact = ph.approach(origin, hole_depth)
                meta["phase_I"] = {k: v for k, v in contact.items() if k != "wrench"}
                if contact["position_error"]:
                    est = ph.estimate_theta(model)
                    theta = est["theta_deg"]
                    meta["phase_II"] = {k: v for k, v in est.items() if k != "attempts"}
                    meta["phase_II"]["attempts"] = len(est["attempts"])
                    u = ph.rotate_theta(theta)
                    R_untilted = ph.tilt(u)
                    # nearly all of the rim over the hole: the horn is barely off it and θ is loosely
                    # determined; a short slide, then (no face) a fresh try from phase I where it got to
                    arc = est.get("unsupported_arc_deg")
                    short = arc is not None and arc >= p.barely_off_arc_deg
                    meta["phase_IV"] = ph.slide(u, p.barely_off_slide_mm if short else None)
                    meta["phase_V"] = ph.align(R_place, u, R_untilted)
                seat = ph.insert(origin, hole_depth)
            except PhaseError as exc:
                if exc.phase in ("IV", "V") and exc.retryable and attempt + 1 < p.max_insert_attempts:
                    meta.setdefault("retries", []).append(str(exc))
                    continue
                raise
            if abs(-seat["pose"][2] / MM - hole_depth) <= p.seat_tol_mm or attempt + 1 >= p.max_insert_attempts:
                break
            meta.setdefault("retries", []).append(f"shallow seat at {-seat['pose'][2] / MM:.3f} mm")
        ctx.state.cycle_end_s = seat["t_seated_s"]
        rec["seated_s"] = float(seat["t_seated_s"])
        # success check: depth, axes, peak force (all in {H})
        depth = float(-seat["pose"][2] / MM)
        R_now = pose_R(seat["pose"])
        axis_err = float(np.rad2deg(np.arccos(np.clip(R_now.apply([0, 0, 1.0]) @ np.array([0, 0, -1.0]), -1, 1))))
        # peak over the contact phases (before the tare the reading still holds gravity and bias)
        i0 = loop.trace.phase.index("I", i_trace)  # this assembly's first contact
        fnorm = np.linalg.norm(np.asarray(loop.trace.w[i0:])[:, :3], axis=1)
        k = max(1, int(round(p.peak_force_window_s / loop.dt)))  # the part feels a sustained force, not a 2 ms pop
        fnorm = np.convolve(fnorm, np.ones(k) / k, mode="valid") if len(fnorm) >= k else fnorm
        peak = float(np.max(fnorm))
        meta["peak_force_phase"] = loop.trace.phase[i0 + int(np.argmax(fnorm))]
        ok_depth = abs(depth - hole_depth) <= p.seat_tol_mm
        ok_axis = axis_err <= p.align_tol_deg
        ok_peak = peak <= p.peak_force_limit_n
        reasons = []
        if not ok_depth:
            reasons.append(f"seated depth {depth:.3f} mm, expected {hole_depth} ± {p.seat_tol_mm} mm")
        if not ok_axis:
            reasons.append(f"axis error {axis_err:.2f}°")
        if not ok_peak:
            reasons.append(f"peak force {peak:.1f} N > {p.peak_force_limit_n} N")
        ctx.state.extra["assembly"]["check"] = {"seated_depth_mm": depth, "axis_error_deg": axis_err,
                                                "peak_force_n": peak}  # the report's figures if the check trips
        if reasons:
            # seated wrongly while pressing on the part: stop, do not retract blindly
            loop.guard.trip("seat_check", "; ".join(reasons), loop.last.w if loop.last else None)
        # release and retract
        loop.set_phase("release")
        t2 = robot.robot_time_s()
        robot.setStandardDigitalOut(p.gripper_output, False)
        loop.hold(p.gripper_close_s)
        pose = loop.pose()
        loop.move_to(make_pose(np.asarray(pose[:3]) + EZ * p.retract_mm * MM, pose_R(pose)),
                     p.grasp_speed_mm_s * 2, tol_mm=0.3, tol_deg=0.5)
        ctx.record_phase("release", t2, robot.robot_time_s())
        return AssemblyResult(success=True, theta_deg=theta, seated_depth_mm=depth, axis_error_deg=axis_err,
                              peak_force_n=peak, meta=meta)

    # ------------------------------------------------------------------ outputs
    def _write_trace(self, ctx, loop: ControlLoop) -> None:
        write_atomic(ctx.out_dir / self.p.trace_file, loop.trace.csv())
        ctx.state.extra.setdefault("assembly", {})["trace_file"] = self.p.trace_file


__all__ = ["SixPhaseExecutor", "side_rule_rotation_deg"]
