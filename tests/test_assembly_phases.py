"""Each phase's exit condition on a scripted contact (spring planes), the admittance law,
gravity compensation, and phase II's handling of uncertain predictions."""

from __future__ import annotations

import numpy as np
import pytest
from assembly_helpers import (
    TOOL_DOWN,
    FixedPredictor,
    GravityLoad,
    PlaneContact,
    RimContact,
    ScriptedRobot,
    ScriptedSensor,
    probe_strategies,
    scripted_ctx,
)
from scipy.spatial.transform import Rotation

from earphone_plugins.assembly.control_loop import Admittance, ControlLoop, pose_R
from earphone_plugins.assembly.params import AdmittanceGains, SixPhaseParams
from earphone_plugins.assembly.phases import PhaseError, Phases
from earphone_plugins.safety.guard import GuardParams
from pipeline_core.errors import SafetyStop
from pipeline_core.tool import ToolSpec

K_N_PER_MM = 20.0


def cell(tmp_path, contacts, z0_mm=2.0, params=None, guard=None, **sensor_kw):
    robot = ScriptedRobot([0.0, 0.0, z0_mm / 1000.0, *TOOL_DOWN[3:]])
    sensor = ScriptedSensor(robot, contacts, **sensor_kw)
    ctx = scripted_ctx(robot, sensor, tmp_path, guard)
    p = params or SixPhaseParams()
    loop = ControlLoop(ctx, ctx.guard, p)
    return robot, sensor, ctx, loop, Phases(loop, p, ctx, probe_strategies())


def test_admittance_follows_force_error():
    dt = 0.002
    adm = Admittance(AdmittanceGains(max_speed_mm_s=1000), dt)
    axes = np.array([1, 0, 0, 0, 0, 0], bool)
    for _ in range(2000):
        v = adm.step(np.array([4.0, 9, 9, 9, 9, 9]), axes)
    assert v[0] == pytest.approx(4.0 / AdmittanceGains().damping[0], rel=1e-6)  # steady state ẋ = F / D
    assert np.all(v[1:] == 0)  # axes outside the selection never move
    adm = Admittance(AdmittanceGains(stiffness=(2000.0, 0, 0, 0, 0, 0), max_speed_mm_s=1000), dt)
    for _ in range(15000):  # 30 s: twenty time constants D/K
        adm.step(np.array([4.0, 0, 0, 0, 0, 0]), axes)
    assert adm.x[0] == pytest.approx(4.0 / 2000.0, rel=1e-3)  # spring equilibrium x = F / K


def test_phase_I_exits_on_contact_at_the_top_face_and_flags_a_position_error(tmp_path):
    robot, _, ctx, loop, ph = cell(tmp_path, [PlaneContact([0, 0, 0], [0, 0, 1], K_N_PER_MM)])
    p = ph.p
    out = ph.approach(np.zeros(3), hole_depth_mm=3.0)
    # exits in the first cycle over the threshold: at most one cycle of travel (0.04 mm -> 0.8 N) past it
    assert p.contact_force_n <= out["contact_force_n"] <= p.contact_force_n + 0.8 + 0.5
    assert out["contact_depth_mm"] == pytest.approx(p.contact_force_n / K_N_PER_MM, abs=0.06)
    assert out["position_error"] is True
    assert ctx.state.phases[-1]["name"] == "I"


FAST_I = SixPhaseParams(approach_speed_mm_s=10.0)


def test_phase_I_in_the_hole_goes_straight_to_VI(tmp_path):
    robot, _, ctx, loop, ph = cell(tmp_path, [PlaneContact([0, 0, -0.003], [0, 0, 1], K_N_PER_MM)], params=FAST_I)
    out = ph.approach(np.zeros(3), hole_depth_mm=3.0)
    assert out["position_error"] is False
    assert out["contact_depth_mm"] == pytest.approx(3.0 + ph.p.contact_force_n / K_N_PER_MM, abs=0.12)


def test_phase_I_without_a_part_fails(tmp_path):
    robot, _, ctx, loop, ph = cell(tmp_path, [], params=FAST_I)
    with pytest.raises(PhaseError, match="misplaced"):
        ph.approach(np.zeros(3), hole_depth_mm=3.0)
    assert robot.pos[2] < -0.003  # it stopped only past the expected seat, 1 mm margin
    assert robot.pos[2] > -0.0055


def test_phase_IV_exits_on_a_face_that_gives_way_only_at_the_hard_push(tmp_path):
    """A soft face (20 N/mm) 1 mm ahead keeps yielding under the slide: the horn never stalls, the phase
    ends when the push back passes wall_force_hard_n."""
    u = np.array([np.cos(0.4), np.sin(0.4), 0.0])
    wall = PlaneContact(u * 0.001, -u, K_N_PER_MM)  # inside face 1 mm ahead along u
    floor = PlaneContact([0, 0, 0], [0, 0, 1], K_N_PER_MM)
    robot, _, ctx, loop, ph = cell(tmp_path, [wall, floor], z0_mm=-0.1)
    out = ph.slide(u)
    assert ctx.state.phases[-1]["exit"] == "hard_push"
    # the moving mean lags the push by half its window: a few cycles of travel at slide speed
    assert out["travel_mm"] == pytest.approx(1.0 + ph.p.wall_force_hard_n / K_N_PER_MM, abs=0.1)
    # pressed lightly down while sliding: the floor force settles to press_force_n
    fz = np.asarray(loop.trace.w)[-20:, 2]
    assert np.all(np.abs(fz - ph.p.press_force_n) < 0.5)


def test_phase_IV_exits_on_a_stiff_face_at_once(tmp_path):
    """The rim already inside the hole (e.g. on a jam): a stiff face 0.02 mm ahead stops the slide; the
    phase ends within a few cycles, it does not push on to its timeout."""
    u = np.array([1.0, 0.0, 0.0])
    wall = PlaneContact(u * 0.00002, -u, 100 * K_N_PER_MM)
    floor = PlaneContact([0, 0, 0], [0, 0, 1], K_N_PER_MM)
    robot, _, ctx, loop, ph = cell(tmp_path, [wall, floor], z0_mm=-0.1)
    t0 = robot.robot_time_s()
    out = ph.slide(u)
    assert out["travel_mm"] < 0.1
    assert robot.robot_time_s() - t0 < ph.p.wall_stall_s + 0.05  # not the 1 s phase timeout
    assert ctx.state.phases[-1]["exit"] in ("stalled", "hard_push")
    assert -float(loop.trace.w[-1][:3] @ u) >= ph.p.wall_force_n


def test_phase_IV_stalled_on_a_face_that_holds_below_the_hard_push(tmp_path):
    """A face that holds the horn at a push between wall_force_n and wall_force_hard_n (a rigid face met
    gently): the stall rule ends the phase."""
    u = np.array([0.0, 1.0, 0.0])
    p = SixPhaseParams(slide_speed_mm_s=1.0, wall_force_hard_n=40.0)  # slow: the admittance balances the face
    wall = PlaneContact(u * 0.0002, -u, 100 * K_N_PER_MM)
    floor = PlaneContact([0, 0, 0], [0, 0, 1], K_N_PER_MM)
    robot, _, ctx, loop, ph = cell(tmp_path, [wall, floor], z0_mm=-0.1, params=p)
    ph.slide(u)
    assert ctx.state.phases[-1]["exit"] == "stalled"


def test_phase_IV_does_not_slide_in_the_air_and_ends_when_the_horn_drops_in(tmp_path):
    """No face under the horn (it is over the hole): it does not glide sideways while not pressed; it
    sinks until its bottom centre is drop_in_mm below the top face, then phase IV is over."""
    robot, _, ctx, loop, ph = cell(tmp_path, [], z0_mm=0.05)
    out = ph.slide(np.array([1.0, 0.0, 0.0]))
    assert ctx.state.phases[-1]["exit"] == "dropped_in"
    assert abs(out["travel_mm"]) < 0.01
    assert robot.pos[2] * 1000.0 < -ph.p.drop_in_mm


def test_phase_IV_without_an_inside_face_fails_at_the_travel_limit(tmp_path):
    robot, _, ctx, loop, ph = cell(tmp_path, [PlaneContact([0, 0, 0], [0, 0, 1], K_N_PER_MM)], z0_mm=-0.1,
                                   params=SixPhaseParams(max_position_error_mm=5.0))
    with pytest.raises(PhaseError, match="no inside face"):
        ph.slide(np.array([1.0, 0, 0]))


def test_phase_IV_stops_without_retry_once_off_the_matched_axis_beyond_the_scanner_error(tmp_path):
    robot, _, ctx, loop, ph = cell(tmp_path, [PlaneContact([0, 0, 0], [0, 0, 1], K_N_PER_MM)], z0_mm=-0.1)
    with pytest.raises(PhaseError, match="misplaced") as exc:
        ph.slide(np.array([0.6, 0.8, 0]))
    assert exc.value.retryable is False
    off_mm = float(np.linalg.norm(robot.pos[:2])) * 1000.0
    assert ph.p.max_position_error_mm < off_mm < ph.p.max_position_error_mm + 0.05  # stopped at the limit


def test_phase_VI_exits_at_the_seat_force_and_reports_depth(tmp_path):
    robot, _, ctx, loop, ph = cell(tmp_path, [PlaneContact([0, 0, -0.003], [0, 0, 1], K_N_PER_MM)], z0_mm=0.0)
    out = ph.insert(np.zeros(3), hole_depth_mm=3.0)
    assert ph.p.insert_force_n <= float(np.asarray(loop.trace.w)[-1, 2]) <= ph.p.insert_force_n + 0.7
    assert out["depth_mm"] == pytest.approx(3.0 + ph.p.insert_force_n / K_N_PER_MM, abs=0.05)


def test_phase_VI_guard_trip_is_a_protective_stop_in_phase_VI(tmp_path):
    floor = PlaneContact([0, 0, -0.003], [0, 0, 1], K_N_PER_MM)
    guard = GuardParams(wrench_limits=[130, 130, 5.0, 10, 10, 10])
    robot, _, ctx, loop, ph = cell(tmp_path, [floor], z0_mm=0.0, guard=guard)
    with pytest.raises(SafetyStop) as ei:
        ph.insert(np.zeros(3), hole_depth_mm=3.0)
    assert ei.value.event["phase"] == "VI" and ei.value.event["rule"] == "wrench_limit"
    assert robot.stopped and robot.motion_after_stop == 0


def _on_rim(tmp_path, theta_true_deg, e_mm=0.8, params=None):
    """The horn resting on the face, its axis e_mm from the hole's; returns the cell and the phases."""
    # tool z down: tool x = base x, tool y = -base y, so the hole lies at (cos θ, -sin θ) in the base
    t = np.deg2rad(theta_true_deg)
    hole = np.array([np.cos(t), -np.sin(t)]) * e_mm / 1000.0
    # a stiff face (300 N/mm): the admittance settles within a probe, as on the cell's parts
    robot, sensor, ctx, loop, ph = cell(tmp_path, [RimContact(hole, stiffness_n_per_mm=300.0)], z0_mm=-0.02,
                                        params=params)
    loop.hold(0.02)
    return robot, ctx, loop, ph


@pytest.mark.parametrize("mode", ["wobble", "tilt_steps"])
@pytest.mark.parametrize("theta_true", [30.0, 145.0, 250.0])
def test_phase_II_finds_theta_from_the_probes_and_the_regressor(tmp_path, theta_true, mode):
    robot, ctx, loop, ph = _on_rim(tmp_path, theta_true, params=SixPhaseParams(probe={"mode": mode}))
    model = FixedPredictor([(theta_true + 4.0, 5.0)])
    est = ph.estimate_theta(model)
    err = lambda a: abs((a - theta_true + 180.0) % 360.0 - 180.0)
    # the probes' support pattern alone: eight probes alias the profile's sharp edges to within 20°
    assert err(est["theta_contact_deg"]) < 20.0
    assert err(est["theta_deg"]) < 8.0 and model.calls == 1  # the confident regressor dominates the fusion
    assert est["std_deg"] <= min(5.0, est["std_contact_deg"])  # fusion never worse than either input
    assert ctx.state.phases[-1]["name"] == "II" and ctx.state.phases[-1]["reprobes"] == 0
    back = pose_R(robot.getActualTCPPose()) * Rotation.from_rotvec(TOOL_DOWN[3:]).inv()
    assert np.rad2deg(back.magnitude()) < 0.2  # back flat


def test_phase_II_reprobes_then_fails_when_the_regressor_contradicts_the_contact(tmp_path):
    robot, ctx, loop, ph = _on_rim(tmp_path, 60.0)
    model = FixedPredictor([(240.0, 2.0)])  # confident, and opposite to what the contact says
    with pytest.raises(PhaseError, match="uncertain"):
        ph.estimate_theta(model)
    assert model.calls == ph.p.max_reprobes + 1
    info = ctx.state.phases[-1]
    assert info["uncertain"] and info["attempts"][1]["tilt_deg"] > info["attempts"][0]["tilt_deg"]


def test_phase_II_regressor_outside_its_teaching_abstains_and_the_contact_decides(tmp_path):
    robot, ctx, loop, ph = _on_rim(tmp_path, 60.0)
    model = FixedPredictor([(240.0, 180.0)])  # the GP prior: "not taught here"; its mean is meaningless
    est = ph.estimate_theta(model)
    assert est["regressor_abstains"] is True
    assert abs((est["theta_deg"] - 60.0 + 180.0) % 360.0 - 180.0) <= 20.0  # the probes' estimate, not 240°
    assert est["std_deg"] <= ph.p.theta_std_max_deg


def test_phase_II_without_a_side_to_rest_on_is_uncertain(tmp_path):
    # no hole under the horn: every probe rests alike, the rise shows no side
    robot, sensor, ctx, loop, ph = cell(tmp_path, [RimContact([0.05, 0.05], stiffness_n_per_mm=300.0)], z0_mm=-0.02)
    with pytest.raises(PhaseError, match="uncertain"):
        ph.estimate_theta(FixedPredictor([(0.0, 2.0)]))


def test_probe_tilts_the_rim_at_psi_down(tmp_path):
    robot, ctx, loop, ph = _on_rim(tmp_path, 200.0)
    R_flat = pose_R(loop.pose())
    ph.m.point_contact(90.0, 3.0, R_flat)
    rim_90 = robot.pos + robot.rot.apply([0.0, 0.005, 0.0])  # tool +y rim point
    rim_270 = robot.pos + robot.rot.apply([0.0, -0.005, 0.0])
    assert rim_90[2] < rim_270[2] - 2 * 0.005 * np.sin(np.deg2rad(3.0)) * 0.9
    assert np.rad2deg(np.linalg.norm((R_flat.inv() * pose_R(loop.pose())).as_rotvec())) == pytest.approx(3.0, abs=0.15)


def test_tool_gravity_is_compensated_after_the_tare(tmp_path):
    p = SixPhaseParams().with_tool(ToolSpec(mass_kg=0.35, com_in_sensor_mm=(0, 0, 30)))
    robot, sensor, ctx, loop, ph = cell(tmp_path, [GravityLoad(0.35, (0, 0, 0.03))], z0_mm=50.0, params=p)
    loop.tare()
    R_t = pose_R(robot.getActualTCPPose()) * Rotation.from_euler("xy", [8, -5], degrees=True)
    ph.m.rotate_to(R_t, 60.0)
    w = loop.hold(0.01).w
    assert np.all(np.abs(w[:3]) < 1e-6) and np.all(np.abs(w[3:]) < 1e-6)
    # without the model, the tilt shows up as a spurious lateral force of m g sin(angle)
    raw = loop.last.w_sensor
    assert np.linalg.norm(raw[:3]) > 0.3


def test_phase_IV_short_slide_for_a_horn_barely_off_the_hole_is_retryable(tmp_path):
    """A wobble that found almost all of the rim over the hole limits the slide (θ is loosely known there):
    past the limit phase IV fails retryably, so phases I-VI start again from where the horn got to."""
    robot, _, ctx, loop, ph = cell(tmp_path, [PlaneContact([0, 0, 0], [0, 0, 1], K_N_PER_MM)], z0_mm=-0.1)
    with pytest.raises(PhaseError, match="within 0.4 mm") as exc:
        ph.slide(np.array([1.0, 0, 0]), max_slide_mm=0.4)
    assert exc.value.retryable is True
    assert 0.4 <= robot.pos[0] * 1000.0 < 0.45


def test_a_yawed_sensor_is_turned_into_the_tool_axes(tmp_path):
    """The sensor's x axis at 30° from the tool's: wrench, centre of mass and TCP are given in its own axes;
    with sensor_yaw_deg the gravity change of a tilt is compensated (an off-axis centre of mass), without it
    a residual remains."""
    yaw = Rotation.from_euler("z", 30, degrees=True)  # R_tool_sensor
    com_tool = np.array([0.01, 0.0, 0.03])
    com_sensor_mm = tuple(yaw.inv().apply(com_tool) * 1000)

    def yawed(robot):
        w = GravityLoad(0.35, com_tool)(robot)  # tool axes
        return np.concatenate([yaw.inv().apply(w[:3]), yaw.inv().apply(w[3:])])  # as the sensor reads it

    residual = {}
    for yaw_deg in (30.0, 0.0):
        p = SixPhaseParams().with_tool(ToolSpec(mass_kg=0.35, com_in_sensor_mm=com_sensor_mm, sensor_yaw_deg=yaw_deg))
        robot, sensor, ctx, loop, ph = cell(tmp_path / str(yaw_deg), [yawed], z0_mm=50.0, params=p)
        loop.tare()
        R_t = pose_R(robot.getActualTCPPose()) * Rotation.from_euler("xy", [8, -5], degrees=True)
        ph.m.rotate_to(R_t, 60.0)
        residual[yaw_deg] = np.abs(loop.hold(0.01).w)
    assert np.all(residual[30.0] < 1e-6)
    assert residual[0.0].max() > 1e-3


def test_a_slow_control_loop_scales_the_contact_speeds_and_the_damping():
    p = SixPhaseParams()
    assert p.contact_scale(0.002) == 1.0  # 500 Hz: as set
    assert p.contact_scale(0.004) == 1.0  # the reference rate itself
    assert p.contact_scale(0.008) == pytest.approx(0.5)  # a CB3's 125 Hz
    assert SixPhaseParams(contact_reference_rate_hz=500).contact_scale(0.008) == pytest.approx(0.25)
    axes = np.array([1, 0, 0, 0, 0, 0], bool)
    fast = Admittance(AdmittanceGains(max_speed_mm_s=1000), 0.008)
    slow = Admittance(AdmittanceGains(max_speed_mm_s=1000), 0.008, 1.0 / p.contact_scale(0.008))
    for _ in range(500):
        v_fast = fast.step(np.array([4.0, 0, 0, 0, 0, 0]), axes)
        v_slow = slow.step(np.array([4.0, 0, 0, 0, 0, 0]), axes)
    assert v_slow[0] == pytest.approx(v_fast[0] / 2.0, rel=1e-6)  # twice the damping: half the yield speed


def _phase_I_at_125_hz(tmp_path, params):
    """Phase I onto a stiff top face (0.5 N/µm) at the CB3's 8 ms period: the peak axial force and the forces of
    the hold after the contact."""
    robot, _, ctx, loop, ph = cell(tmp_path, [PlaneContact([0, 0, 0], [0, 0, 1], 500.0)], z0_mm=0.4,
                                   params=params)
    robot.control_period_s = 0.008
    loop.dt = 0.008
    loop.adm = Admittance(params.gains, 0.008, 1.0 / params.contact_scale(0.008))
    out = ph.approach(np.zeros(3), hole_depth_mm=3.0)
    fz = np.array([w[2] for w, phase in zip(loop.trace.w, loop.trace.phase) if phase == "I"])
    first = int(np.argmax(fz >= params.contact_force_n))
    return out, float(fz.max()), fz[first + 1:]


def test_phase_I_at_125_hz_touches_a_stiff_face_gently_and_stays_on_it(tmp_path):
    # the shipped setting (scaled below 250 Hz) against the 500 Hz tuning used as is at 125 Hz
    out, peak, after = _phase_I_at_125_hz(tmp_path / "scaled", SixPhaseParams())
    _, peak_unscaled, after_unscaled = _phase_I_at_125_hz(tmp_path / "unscaled",
                                                          SixPhaseParams(contact_reference_rate_hz=125))
    assert out["position_error"] is True
    assert peak <= 0.6 * peak_unscaled  # half the touch speed for the last approach_zone_mm: half the overshoot
    assert peak <= 20.0 + 1e-6  # the loop senses the touch a period late: two 8 ms periods at 2.5 mm/s into 0.5 N/µm
    assert np.all(after > 0.5)  # the force-held contact converges on the face: the horn never leaves it
    assert out["contact_force_n"] == pytest.approx(SixPhaseParams().contact_force_n, abs=1.5)
    assert np.any(after_unscaled <= 0.5)  # the 500 Hz damping at 8 ms (k·dt/D = 1.3, from 40 N) bounces off the face
