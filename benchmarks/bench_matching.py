"""Benchmark of surface_match against a plain Open3D FPFH + RANSAC + ICP baseline, same scans.

    OMP_NUM_THREADS=1 python -m benchmarks.bench_matching [--scans 20] [--sim 6] [--baseline-scans 10] [--laser K=V]
    OMP_NUM_THREADS=1 python -m benchmarks.bench_matching --braces 20 --sim-braces 6   # line braces, 4 parts

Scans: seeded synthetic brace scans at the sensor's resolution (0.049 mm x 0.1 mm, 3 um range
noise, 1 % dropouts, triangulation shadows; earphone_plugins.matching.synthetic) and, when the
simulated cell is installed, scans of its ``sim_laser`` (random housing pose presets). Both
methods get the same instance points (support plane removed, clustered); the baseline is also
given the correct model (left or right), so it does not pay for telling the two apart, and the
model surface a top-down scanner sees (see ``_model_pcd``).
Time per housing is reported as CPU time of this single-threaded process (``time.process_time``,
robust to other jobs on a shared machine; the 50 ms target is read on it) and as wall time:
ours = its instance's registration + its share of the scan preprocessing (plane fit and clustering,
divided by the three parts); baseline = its registration.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")


def baseline_register(model_pcd, scene_P: np.ndarray, seed: int) -> np.ndarray:
    """Open3D: FPFH features at 1 mm, RANSAC on feature matches, then multi-scale point-to-point
    ICP (2.0 -> 1.0 -> 0.5 mm) at a 0.25 mm voxel. Returns T_P_part (model -> scene)."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    o3d.utility.random.seed(seed)
    scene = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(scene_P))
    feats = []
    downs = []
    for pc in (model_pcd, scene):
        d = pc.voxel_down_sample(1.0)
        d.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2.0, max_nn=30))
        feats.append(reg.compute_fpfh_feature(d, o3d.geometry.KDTreeSearchParamHybrid(radius=5.0, max_nn=100)))
        downs.append(d)
    res = reg.registration_ransac_based_on_feature_matching(
        downs[0], downs[1], feats[0], feats[1], False, 1.5, reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(1.5)],
        reg.RANSACConvergenceCriteria(100000, 0.999))
    T = res.transformation
    # fine: scene -> model (every scene point has a model counterpart; not the converse)
    src, dst = scene.voxel_down_sample(0.25), model_pcd.voxel_down_sample(0.25)
    T_inv = np.linalg.inv(T)
    for r in (2.0, 1.0, 0.5):
        T_inv = reg.registration_icp(src, dst, r, T_inv, reg.TransformationEstimationPointToPoint(),
                                     reg.ICPConvergenceCriteria(max_iteration=30)).transformation
    return np.linalg.inv(T_inv)


def _model_pcd(model):
    """The model surface a top-down scanner can see: uniform samples of the mesh facing up
    (normal z > 0.3) and not covered from above. Giving the baseline the full closed surface
    (bottom, walls) makes its FPFH features unlike the scene's and RANSAC fails outright."""
    import open3d as o3d

    mesh = model.mesh
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh.vertices_mm),
                                  o3d.utility.Vector3iVector(mesh.faces.astype(np.int32)))
    m.compute_triangle_normals()
    pc = m.sample_points_uniformly(number_of_points=60000, use_triangle_normal=True)
    pts, nrm = np.asarray(pc.points), np.asarray(pc.normals)
    up = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    rays = np.hstack([pts + 1e-3 * up, up]).astype(np.float32)
    occluded = model.raycasting_scene().test_occlusions(o3d.core.Tensor(rays)).numpy().astype(bool)
    keep = (nrm[:, 2] > 0.3) & ~occluded
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts[keep]))


def synthetic_cases(n: int):
    from earphone_plugins.matching.synthetic import synthetic_brace_scan
    from pipeline_core.variant import Variant

    v = Variant()
    for seed in range(n):
        sc = synthetic_brace_scan(v, 1000 + seed)
        yield "synthetic", seed, sc.scan, sc.scan.T_base_scanner, {k: sc.T_base_part[k] for k in
                                                                      ("left_housing", "right_housing")}, \
            sc.dispensing_deg


def sim_cases(n: int, laser: dict | None = None):
    try:
        from earphone_plugins.sim.laser import SimLaser
        from earphone_plugins.sim.params import SimLaserParams, SimSceneParams, SimUR5Params
        from earphone_plugins.sim.world import SimWorld
    except ImportError:
        return
    from pipeline_core.variant import Variant

    v = Variant()
    for seed in range(n):
        scene = SimSceneParams(housing_pose=("pose0", "pose1", "pose2")[seed % 3], perturb_xy_mm=2.0,
                               perturb_yaw_deg=20.0)
        w = SimWorld(SimUR5Params(scene=scene), v, 2000 + seed)
        scan = SimLaser(SimLaserParams(**(laser or {})), w).scan()
        tr = w.truth()
        yield "sim_laser", seed, scan, tr["T_base_scanner_true_mm"], {
            f"{s}_housing": tr["T_base_housing_mm"][s] for s in ("left", "right")}, tr["horn_dispensing_deg_base"]
        w.close()


def run(n_scans: int, n_sim: int, n_baseline: int, laser: dict | None = None) -> dict:
    from earphone_plugins.matching.cache import variant_models
    from earphone_plugins.matching.register import rotation_angle_deg
    from earphone_plugins.matching.stage import SurfaceMatchParams, match_brace
    from pipeline_core.variant import Variant

    models = variant_models(Variant())
    pcds = {k: _model_pcd(models[k]) for k in ("left_housing", "right_housing")}
    rows = {"ours": {}, "baseline": {}, "horn": {}}
    for source, seed, scan, T_bs, truth, disp_deg in [*synthetic_cases(n_scans), *sim_cases(n_sim, laser)]:
        poses, rep = match_brace(scan, models, SurfaceMatchParams(min_score=0.0), "left", seed, T_bs)
        rows["horn"].setdefault(source, []).append(abs((poses.horn_dispensing_deg - disp_deg + 180) % 360 - 180))
        pre, pre_wall = rep["preprocess_s"] / 3, rep["preprocess_wall_s"] / 3
        for label, T_true in truth.items():
            m = poses.matches[label]
            err = (np.linalg.norm(m.T_base_part[:3, 3] - T_true[:3, 3]),
                   rotation_angle_deg(m.T_base_part[:3, :3], T_true[:3, :3]))
            rows["ours"].setdefault(source, []).append((*err, m.meta["cpu_s"] + pre, m.meta["wall_s"] + pre_wall))
        if seed >= n_baseline:
            continue
        # baseline on the same instance points, in the same plane frame, with the right model
        from earphone_plugins.matching.brace import match_scene

        R_sb = T_bs[:3, :3].T
        res = match_scene(scan.points_scanner_mm, {"h": [models["left_housing"], models["right_housing"]]},
                          {"h": 2}, seed, up=R_sb @ [0, 0, 1.0], x_hint=R_sb @ [1.0, 0, 0])
        for inst in res.instances:
            cl = res.clusters[inst.cluster].points_P_mm
            T_true_in = np.linalg.inv(T_bs) @ truth[inst.label]
            label = min(truth, key=lambda k: np.linalg.norm((np.linalg.inv(T_bs) @ truth[k])[:3, 3]
                                                            - inst.T_in_part[:3, 3]))
            T_true_P = np.linalg.inv(res.T_in_P) @ np.linalg.inv(T_bs) @ truth[label]
            t0, w0 = time.process_time(), time.perf_counter()
            T_P = baseline_register(pcds[label], cl, seed)
            cpu, wall = time.process_time() - t0, time.perf_counter() - w0
            del T_true_in
            err = (np.linalg.norm(T_P[:3, 3] - T_true_P[:3, 3]), rotation_angle_deg(T_P[:3, :3], T_true_P[:3, :3]))
            rows["baseline"].setdefault(source, []).append((*err, cpu, wall))
    return rows


def two_nest_cases(n: int, n_sim: int):
    """Line braces with 4 parts (2 housings, a horn in each of 2 nests): synthetic, then sim_laser (if
    the simulated cell is installed). Yields (source, seed, scan, T_base_scanner, nests_base_mm, truth
    poses by label, bead angles by label)."""
    from earphone_plugins.matching.synthetic import TWO_NESTS_BASE_MM, synthetic_brace_scan
    from pipeline_core.variant import Variant

    v = Variant()
    for seed in range(n):
        sc = synthetic_brace_scan(v, 3000 + seed, nests_base_mm=TWO_NESTS_BASE_MM)
        yield "synthetic", seed, sc.scan, sc.scan.T_base_scanner, TWO_NESTS_BASE_MM, sc.T_base_part, sc.bead_deg
    if n_sim <= 0:
        return
    try:
        from earphone_plugins.sim.laser import SimLaser
        from earphone_plugins.sim.params import SimLaserParams, SimSceneParams, SimUR5Params
        from earphone_plugins.sim.world import SimWorld
    except ImportError:
        return
    nests_B = {"left": (-16.0, 20.0), "right": (16.0, 20.0)}
    for seed in range(n_sim):
        # the randomisation: housing position up to +-1 mm, yaw up to +-2 deg, bead uniform
        scene = SimSceneParams(housing_pose=("pose0", "pose1", "pose2")[seed % 3], perturb_xy_mm=1.0,
                               perturb_yaw_deg=2.0, horn_nests_mm=nests_B)
        w = SimWorld(SimUR5Params(scene=scene), v, 4000 + seed)
        scan = SimLaser(SimLaserParams(), w).scan()
        tr = w.truth()
        o = np.asarray(scene.brace_origin_mm)  # brace yaw 0: {B} is base shifted
        nests = {k: (o[0] + x, o[1] + y) for k, (x, y) in nests_B.items()}
        truth = {f"{s}_housing": tr["T_base_housing_mm"][s] for s in ("left", "right")}
        truth.update({k: h["T_base_horn_mm"] for k, h in tr["horns"].items()})
        yield "sim_laser", seed, scan, tr["T_base_scanner_true_mm"], nests, truth, \
            {k: h["dispensing_deg_base"] for k, h in tr["horns"].items()}
        w.close()


#: the matcher's settings before the line (issue 14): the horn refined on all 4000 bead-search points
PRE_LINE = {"horn_refine_points": None}


def run_braces(n: int, n_sim: int) -> dict:
    """Per-brace time (CPU and wall) and accuracy of surface_match on 4-part line braces, with the line's
    settings and, interleaved on the same scans in the same process, the settings before the line."""
    from earphone_plugins.matching.cache import variant_models
    from earphone_plugins.matching.register import rotation_angle_deg
    from earphone_plugins.matching.stage import SurfaceMatchParams, match_brace
    from pipeline_core.variant import Variant

    models = variant_models(Variant())
    for m in models.values():  # what the stage's __init__ does once per run
        m.raycasting_scene()
    rows: dict = {}
    for source, seed, scan, T_bs, nests, truth, bead in two_nest_cases(n, n_sim):
        for config, extra in (("line", {}), ("pre-line", PRE_LINE)):
            p = SurfaceMatchParams(min_score=0.0, horn_nests_base_mm={k: list(v) for k, v in nests.items()},
                                   **extra)
            t0, w0 = time.process_time(), time.perf_counter()
            poses, _ = match_brace(scan, models, p, "left", seed, T_bs)
            r = rows.setdefault((source, config), {"cpu": [], "wall": [], "housing": [], "horn_mm": [], "bead": [],
                                                   "missing": 0})
            r["cpu"].append(time.process_time() - t0)
            r["wall"].append(time.perf_counter() - w0)
            for label, T_true in truth.items():
                m = poses.matches.get(label)
                if m is None:
                    r["missing"] += 1
                    continue
                dt = float(np.linalg.norm(m.T_base_part[:3, 3] - T_true[:3, 3]))
                if label.endswith("_housing"):
                    r["housing"].append((dt, rotation_angle_deg(m.T_base_part[:3, :3], T_true[:3, :3])))
                else:
                    r["horn_mm"].append(dt)
                    r["bead"].append(abs((m.meta["bead_deg"] - bead[label] + 180) % 360 - 180))
    return rows


def print_braces(rows: dict) -> None:
    print("\nsurface_match per line brace (4 parts: 2 housings, 2 horns), line settings vs the settings before "
          f"the line {PRE_LINE}, same scans, same process, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}")
    head = (f"{'source':10} {'settings':9} {'braces':>6} {'CPU ms med':>10} {'p90':>6} {'wall ms med':>11} "
            f"{'p90':>6} {'housing mm med/max':>19} {'deg med/max':>15} {'horn mm max':>11} "
            f"{'bead deg med/max':>17} {'missing':>7}")
    print(head)
    print("-" * len(head))
    for (source, config), r in rows.items():
        c, w = 1e3 * np.array(r["cpu"]), 1e3 * np.array(r["wall"])
        h, b = np.array(r["housing"]).reshape(-1, 2), np.array(r["bead"])
        print(f"{source:10} {config:9} {len(c):6d} {np.median(c):10.1f} {np.percentile(c, 90):6.1f} "
              f"{np.median(w):11.1f} {np.percentile(w, 90):6.1f} "
              f"{np.median(h[:, 0]):9.4f}/{h[:, 0].max():.4f} {np.median(h[:, 1]):7.4f}/{h[:, 1].max():.3f} "
              f"{max(r['horn_mm']):11.4f} {np.median(b):8.4f}/{b.max():.3f} {r['missing']:7d}")
    for source in {s for s, _ in rows}:
        a, b = rows.get((source, "line")), rows.get((source, "pre-line"))
        if a and b:
            print(f"{source:10} line / pre-line median CPU time: "
                  f"{np.median(a['cpu']) / np.median(b['cpu']):.2f}")


def _stats(a: list[tuple[float, float, float]]) -> dict:
    x = np.array(a)
    ok = (x[:, 0] <= 0.1) & (x[:, 1] <= 0.5)
    return {"n": len(x), "t_med": np.median(x[:, 0]), "t_max": x[:, 0].max(), "r_med": np.median(x[:, 1]),
            "r_max": x[:, 1].max(), "ms_med": 1e3 * np.median(x[:, 2]), "wall_med": 1e3 * np.median(x[:, 3]),
            "ok": ok.mean()}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scans", type=int, default=20, help="synthetic scans (2 housings each)")
    ap.add_argument("--sim", type=int, default=6, help="sim_laser scans (0 to skip)")
    ap.add_argument("--baseline-scans", type=int, default=10, help="scans per source the baseline also runs on")
    ap.add_argument("--laser", action="append", default=[], metavar="KEY=VALUE",
                    help="a sim_laser parameter for the sim scans, e.g. profile_pitch_mm=0.2 (repeatable)")
    ap.add_argument("--braces", type=int, default=0, help="synthetic line braces with 4 parts (2 housings, 2 "
                    "horns): per-brace time and accuracy, line settings vs before (replaces the housing benchmark)")
    ap.add_argument("--sim-braces", type=int, default=0, help="the same on sim_laser scans of the two-nest cell")
    a = ap.parse_args(argv)
    if a.braces or a.sim_braces:
        print_braces(run_braces(a.braces, a.sim_braces))
        return
    laser = {}
    for kv in a.laser:
        k, _, v = kv.partition("=")
        if not _ or not k:
            ap.error(f"--laser {kv!r}: expected KEY=VALUE")
        laser[k] = float(v)
    rows = run(a.scans, a.sim, a.baseline_scans, laser)
    print(f"\nsurface_match vs Open3D FPFH+RANSAC+ICP baseline (same instance points, one core, "
          f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')})")
    head = f"{'source':10} {'metric':22} {'ours':>10} {'baseline':>10} {'ours/base':>10}  target"
    print(head)
    print("-" * len(head))
    targets = {"t_med": "<= 0.05", "t_max": "<= 0.1", "r_med": "<= 0.2", "r_max": "<= 0.5", "ms_med": "<= 50",
               "ok": "1.0"}
    names = {"t_med": "median transl. mm", "t_max": "worst transl. mm", "r_med": "median rot. deg",
             "r_max": "worst rot. deg", "ms_med": "median CPU ms/housing", "wall_med": "median wall ms/housing",
             "ok": "within 0.1mm & 0.5deg",
             "n": "housings"}
    for source in rows["ours"]:
        o = _stats(rows["ours"][source])
        b = _stats(rows["baseline"][source]) if rows["baseline"].get(source) else None
        for k in ("n", "t_med", "t_max", "r_med", "r_max", "ms_med", "wall_med", "ok"):
            bv = f"{b[k]:10.4g}" if b else f"{'-':>10}"
            ratio = f"{o[k] / b[k]:10.3g}" if b and b[k] else f"{'-':>10}"
            print(f"{source:10} {names[k]:22} {o[k]:10.4g} {bv} {ratio}  {targets.get(k, '')}")
        h = np.array(rows["horn"][source])
        print(f"{source:10} {'horn dispensing deg':22} {np.median(h):10.4g} {'-':>10} {'-':>10}  "
              f"median; worst {h.max():.3g} (the baseline has no bead step)")


def collect(quick: bool = False) -> list:
    """Figures for `python -m benchmarks`: accuracy and time of ours beside the Open3D baseline."""
    from benchmarks.common import Figure

    rows = run(4 if quick else 20, 2 if quick else 6, 2 if quick else 10)
    figs = []
    units = {"t_med": ("median translation error", "mm", "<= 0.05"),
             "t_max": ("worst translation error", "mm", "<= 0.1"),
             "r_med": ("median rotation error", "deg", "<= 0.2"),
             "r_max": ("worst rotation error", "deg", "<= 0.5"),
             "ms_med": ("median CPU time per housing", "ms", "<= 50")}
    for source in rows["ours"]:
        o = _stats(rows["ours"][source])
        b = _stats(rows["baseline"][source]) if rows["baseline"].get(source) else None
        for k, (name, unit, target) in units.items():
            figs.append(Figure("matching", f"{source}: {name} ({o['n']} housings)", float(o[k]), unit,
                               "Open3D FPFH+RANSAC+ICP", float(b[k]) if b else None, target=target))
    return figs


if __name__ == "__main__":
    main()
