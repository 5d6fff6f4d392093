"""sim_laser: a known box's dimensions, triangulation occlusion, Table I geometry, calibration error."""

import numpy as np
import pytest
from sim_helpers import make_cell

from earphone_plugins.parts import TriMesh
from earphone_plugins.sim.laser import SimLaser
from earphone_plugins.sim.params import SimLaserParams

BOX = (20.0, 12.0, 5.0)  # x, y, z size (mm)


def _box(center, size) -> TriMesh:
    sx, sy, sz = np.asarray(size) / 2
    v = np.array([[x, y, z] for x in (-sx, sx) for y in (-sy, sy) for z in (-sz, sz)]) + center
    f = [(0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3), (0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5),
         (0, 5, 1), (2, 3, 7), (2, 7, 6)]
    return TriMesh(v, np.array(f))


def _scan_box(**laser):
    world, _, _ = make_cell()
    T = world.T_base_scanner_true_mm()
    c = T[:3, 3] + np.array([3.0, -12.0, -106.0])  # 12 mm into the travel, on the working-distance plane
    floor = _box(c + [0, 0, -1.0], (120.0, 80.0, 2.0))
    box = _box(c + [0, 0, BOX[2] / 2], BOX)
    world.set_scan_scene([("floor", floor), ("box", box)])
    # a narrower line (600 of the 2048 px, same pitch) and a short pass keep the test fast
    p = SimLaserParams(**{"profile_pitch_mm": 0.02, "scan_length_mm": 24.0, "n_px": 600, **laser})
    scan = SimLaser(p, world).scan()
    P = scan.points_scanner_mm
    # box corners in the scanner frame (it looks down: z = range, y = travel)
    Tinv = np.linalg.inv(T)
    cc = Tinv[:3, :3] @ c + Tinv[:3, 3]
    return scan, P, cc, p


def test_box_dimensions_within_0_05_mm():
    scan, P, cc, p = _scan_box(noise_z_mm=0.002, dropout_prob=0.0)
    z_floor = np.median(P[np.abs(P[:, 2] - 106.0) < 0.5, 2])
    top = P[np.abs(P[:, 2] - (106.0 - BOX[2])) < 0.5]
    z_top = np.median(top[:, 2])
    # the fan's pixel spacing at the top face's range, and the profile pitch
    sx = p.resolution_x_mm * (z_top + p.fan_apex_mm) / (p.working_distance_mm + p.fan_apex_mm)
    width = np.ptp(top[:, 0]) + sx
    length = np.ptp(top[:, 1]) + p.profile_pitch_mm
    assert width == pytest.approx(BOX[0], abs=0.05)
    assert length == pytest.approx(BOX[1], abs=0.05)
    assert z_floor - z_top == pytest.approx(BOX[2], abs=0.05)
    assert np.mean(top[:, 0]) == pytest.approx(cc[0], abs=0.05)
    # heights are quantised to Table I's 0.00189 mm
    assert np.allclose(P[:, 2] / 0.00189, np.round(P[:, 2] / 0.00189), atol=1e-6)


def _strip_counts(P, cc, side_sign):
    """Floor points in a 2 mm strip beside the box, on the +y (side_sign=1) or -y side in {C}."""
    floor = P[np.abs(P[:, 2] - 106.0) < 0.2]
    edge = cc[1] + side_sign * BOX[1] / 2
    lo, hi = sorted((edge, edge + side_sign * 2.0))
    inx = np.abs(floor[:, 0] - cc[0]) < BOX[0] / 2 - 1.0
    return int(np.sum(inx & (floor[:, 1] > lo + 0.05) & (floor[:, 1] < hi)))


def test_occlusion_on_the_side_facing_away_from_the_camera():
    # camera at -y: the floor behind the box's +y face is hidden (shadow 5 mm * tan 30 = 2.9 mm)
    scan, P, cc, p = _scan_box(camera_side=-1, noise_z_mm=0.0, dropout_prob=0.0, profile_pitch_mm=0.05)
    assert scan.meta["camera_offset_mm"][1] < 0
    away, towards = _strip_counts(P, cc, +1), _strip_counts(P, cc, -1)
    assert away == 0 and towards > 5000
    # the camera on the other side: the shadow moves
    _, P2, cc2, _ = _scan_box(camera_side=1, noise_z_mm=0.0, dropout_prob=0.0, profile_pitch_mm=0.05)
    assert _strip_counts(P2, cc2, -1) == 0 and _strip_counts(P2, cc2, +1) > 5000
    # no occlusion model: both strips are seen
    _, P3, cc3, _ = _scan_box(occlusion=False, noise_z_mm=0.0, dropout_prob=0.0, profile_pitch_mm=0.05)
    assert _strip_counts(P3, cc3, +1) > 5000 and _strip_counts(P3, cc3, -1) > 5000


def test_profile_geometry_follows_table_I():
    world, _, _ = make_cell()
    laser = SimLaser(SimLaserParams(), world)
    ys, o, d = laser.ray_grid()
    assert d.shape == (2048, 3)
    x_at = lambda z: o[:, 0] + d[:, 0] * (z - o[:, 2]) / d[:, 2]
    assert np.ptp(x_at(106.0)) == pytest.approx(2047 * 0.049)  # ~100 mm FOV at the working distance
    assert np.ptp(x_at(86.0)) == pytest.approx(90.0, abs=1.0)
    assert np.ptp(x_at(126.0)) == pytest.approx(110.0, abs=1.0)
    assert ys[1] - ys[0] == pytest.approx(0.1)


def test_brace_scan_sees_the_housings_with_the_calibration_error_and_takes_robot_time():
    err = (0.3, -0.2, 0.1, 0.0, 0.0, 0.2)
    world, _, _ = make_cell(scene={"scanner_calibration_error": err})
    t0 = world.time_s
    lp = SimLaserParams()
    scan = SimLaser(lp, world).scan()
    # the head comes from its park (200 mm at 500 mm/s), then the pass: 72 mm at 100 mm/s
    approach_s = lp.park_travel_mm / lp.traverse_speed_mm_s
    assert scan.meta["t_start_s"] == pytest.approx(t0 + approach_s, abs=0.003)
    assert world.time_s - t0 == pytest.approx(approach_s + 72.0 / 100.0, abs=0.003)
    truth = world.truth()
    assert not np.allclose(scan.T_base_scanner, truth["T_base_scanner_true_mm"])
    P = scan.points_scanner_mm
    T = truth["T_base_scanner_true_mm"]
    Pb = P @ T[:3, :3].T + T[:3, 3]
    for side in ("left", "right"):
        H = truth["T_base_housing_mm"][side]
        r = np.linalg.norm(Pb[:, :2] - H[:2, 3], axis=1)
        top = Pb[(r > 6.0) & (r < 8.0), 2]
        hole = Pb[r < 3.0, 2]
        assert np.median(top) == pytest.approx(H[2, 3], abs=0.02)  # top face of the housing
        assert np.median(hole) == pytest.approx(H[2, 3] - world.variant.housing.hole_depth_mm, abs=0.02)
    # through the believed calibration the same points land off by the recipe's error
    Tb = scan.T_base_scanner
    Pb2 = P @ Tb[:3, :3].T + Tb[:3, 3]
    shift = np.median(Pb2 - Pb, axis=0)
    assert np.linalg.norm(shift) > 0.2
    assert scan.profiles_z_mm.shape == (scan.meta["n_profiles"], 2048)
    assert np.isnan(scan.profiles_z_mm).any()  # occluded / missed pixels read nothing


def test_housing_from_a_mesh_file_is_scanned(tmp_path):
    o3d = pytest.importorskip("open3d")
    from earphone_plugins.parts import housing_mesh
    from pipeline_core.errors import UserInputError
    from pipeline_core.variant import Variant

    # a CAD-like file: the parametric housing with a deeper hole (5 mm), written as STL in mm
    v_file = Variant(housing={"hole_depth_mm": 5.0})
    m = housing_mesh(v_file, "left")
    tm = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(m.vertices_mm), o3d.utility.Vector3iVector(m.faces))
    tm.compute_triangle_normals()
    path = tmp_path / "housing.stl"
    assert o3d.io.write_triangle_mesh(str(path), tm)
    world, _, _ = make_cell(variant=Variant(housing={"model_mesh": str(path)}))
    scan = SimLaser(SimLaserParams(profile_pitch_mm=0.2), world).scan()
    truth = world.truth()
    T = truth["T_base_scanner_true_mm"]
    Pb = scan.points_scanner_mm @ T[:3, :3].T + T[:3, 3]
    H = truth["T_base_housing_mm"]["left"]
    hole = Pb[np.linalg.norm(Pb[:, :2] - H[:2, 3], axis=1) < 3.0, 2]
    assert np.median(hole) == pytest.approx(H[2, 3] - 5.0, abs=0.02)  # the file's hole, not the recipe's 3 mm
    with pytest.raises(UserInputError, match="model_mesh"):
        make_cell(variant=Variant(housing={"model_mesh": str(tmp_path / "missing.stl")}))
