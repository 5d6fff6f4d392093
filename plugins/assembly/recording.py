"""A Rerun recording of the run, ``RUN/run.rrd``: replay it with ``rerun RUN/run.rrd``.

Needs the optional extra ``replay`` (``rerun-sdk``, tested with 0.46); without it the run goes on and the
report says the recording was skipped. Everything is in the robot base frame, in millimetres, on the
``robot_time`` timeline (seconds of robot time, the trace's and the phases' clock):

* ``world/scan``: the scan (a seeded subsample), coloured by height;
* ``world/parts/<label>``: each matched housing's mesh at its ``T_base_part``;
* ``world/horn``: the horn's mesh, at its matched pose, then carried by the TCP from the grasp to the release;
* ``world/tcp`` (pose over time, with axes) and ``world/tcp_path`` (the whole path);
* ``world/events``: where the guard tripped; ``events/phases`` and ``events/guard``: text logs;
* ``wrench/force/{fx,fy,fz,norm}`` (N), ``wrench/force/limit``, ``wrench/torque/{tx,ty,tz}`` (N·m).
"""

from __future__ import annotations

import contextlib
import os
import shlex
from pathlib import Path
from typing import Any

import numpy as np

from pipeline_core.ending import make_temp

RRD_NAME = "run.rrd"
RRD_SCAN_POINTS = 60_000
POSE_STEP = 5  # every 5th trace sample (10 ms at 500 Hz) for the poses
TIMELINE = "robot_time"
TESTED = "0.46"
COLOURS = {"left_housing": (31, 119, 180), "right_housing": (214, 39, 40), "horn": (44, 160, 44)}


def rerun_version() -> str | None:
    """The installed rerun-sdk's version, or None when it is not installed."""
    try:
        import rerun as rr
    except ImportError:
        return None
    return str(getattr(rr, "__version__", "?"))


def _T(translation: Any, R: np.ndarray) -> dict[str, Any]:
    return {"translation": np.asarray(translation, float).tolist(), "mat3x3": np.asarray(R, float)}


def _tcp_poses_mm(trace: dict) -> tuple[np.ndarray, np.ndarray]:
    from scipy.spatial.transform import Rotation

    p = np.column_stack([trace["x_m"], trace["y_m"], trace["z_m"]]) * 1000.0
    R = Rotation.from_rotvec(np.column_stack([trace["rx_rad"], trace["ry_rad"], trace["rz_rad"]])).as_matrix()
    return p, R


def _phase_span(phases: list[dict], name: str) -> tuple[float, float] | None:
    ph = [p for p in phases if p.get("name") == name]
    return (float(ph[0]["start_s"]), float(ph[-1]["end_s"])) if ph else None


def _log_scene(rec, rr, run) -> None:
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    scan = run.scan_base_mm(RRD_SCAN_POINTS)
    if scan is not None and len(scan):
        z = scan[:, 2]
        g = np.clip((z - z.min()) / max(float(np.ptp(z)), 1e-6), 0, 1)
        colours = np.column_stack([90 + 120 * g, 90 + 120 * g, 110 + 130 * g]).astype(np.uint8)
        rec.log("world/scan", rr.Points3D(scan, colors=colours, radii=0.08), static=True)
    if run.loaded is None:
        return
    from earphone_plugins.parts import part_mesh

    variant, base = run.loaded.recipe.variant, run.loaded.recipe_dir
    for label, m in run.matches.items():
        if not isinstance(m, dict) or not isinstance(m.get("T_base_part"), list):
            continue
        try:
            mesh = part_mesh(variant, label, base, float(m.get("dispensing_deg") or 0.0))
        except (ValueError, OSError):
            continue
        T = np.asarray(m["T_base_part"], float)
        path = "world/horn" if label == "horn" else f"world/parts/{label}"
        rec.log(path, rr.Mesh3D(vertex_positions=mesh.vertices_mm, triangle_indices=mesh.faces,
                                albedo_factor=(*COLOURS.get(label, (150, 150, 150)), 170)), static=True)
        if label != "horn":
            rec.log(path, rr.Transform3D(**_T(T[:3, 3], T[:3, :3])), static=True)


def _log_motion(rec, rr, run) -> None:
    trace, phases = run.trace, run.report.get("phases", [])
    t = trace["t_s"]
    p, R = _tcp_poses_mm(trace)
    rec.log("world/tcp_path", rr.LineStrips3D([p], radii=0.15, colors=[(60, 60, 60)]), static=True)
    rec.log("world/tcp", rr.TransformAxes3D(axis_length=8.0), static=True)
    horn = run.matches.get("horn") if isinstance(run.matches.get("horn"), dict) else None
    T_h = np.asarray(horn["T_base_part"], float) if horn and isinstance(horn.get("T_base_part"), list) else None
    pick, release = _phase_span(phases, "pick"), _phase_span(phases, "release")
    i_grasp = i_release = None
    if T_h is not None and pick is not None:
        in_pick = np.flatnonzero((t >= pick[0]) & (t <= pick[1]))
        if len(in_pick):
            i_grasp = int(in_pick[np.argmin(p[in_pick, 2])])  # the grasp: the TCP's lowest point in the pick
            R_tcp_horn = R[i_grasp].T @ T_h[:3, :3]  # the TCP is at the horn's bottom centre
        if release is not None:
            i_release = int(np.searchsorted(t, release[0]))
    idx = np.arange(0, len(t), POSE_STEP)
    rec.send_columns("world/tcp", indexes=[rr.TimeColumn(TIMELINE, duration=t[idx])],
                     columns=rr.Transform3D.columns(translation=p[idx], mat3x3=R[idx]))
    if T_h is not None:
        # the horn: at its matched pose until the grasp, then carried by the TCP until the release
        carried = idx[(idx >= i_grasp) & (idx <= (len(t) if i_release is None else i_release))] \
            if i_grasp is not None else idx[:0]
        times = np.concatenate([[t[0]], t[carried]])
        trans = np.vstack([T_h[:3, 3], p[carried]])
        rots = np.concatenate([T_h[None, :3, :3], R[carried] @ R_tcp_horn]) if len(carried) else T_h[None, :3, :3]
        rec.send_columns("world/horn", indexes=[rr.TimeColumn(TIMELINE, duration=times)],
                         columns=rr.Transform3D.columns(translation=trans, mat3x3=rots))
    for ph in phases:
        rec.set_time(TIMELINE, duration=float(ph["start_s"]))
        rec.log("events/phases", rr.TextLog(f"phase {ph['name']} starts "
                                            f"({float(ph['end_s']) - float(ph['start_s']):.3f} s)", level="INFO"))
    for ev in run.report.get("safety_events", []):
        if ev.get("t_s") is None:
            continue
        rec.set_time(TIMELINE, duration=float(ev["t_s"]))
        rec.log("events/guard", rr.TextLog(f"{ev.get('rule')} in phase {ev.get('phase')}: {ev.get('detail', '')}",
                                           level="ERROR"))
        k = min(int(np.searchsorted(t, float(ev["t_s"]))), len(t) - 1)
        rec.log("world/events", rr.Points3D([p[k]], radii=1.0, colors=[(220, 0, 0)], labels=[str(ev.get("rule"))]))


def _log_wrench(rec, rr, run, force_limit_n: float | None) -> None:
    trace = run.trace
    times = rr.TimeColumn(TIMELINE, duration=trace["t_s"])
    F = np.column_stack([trace["fx_n"], trace["fy_n"], trace["fz_n"]])
    series = {"wrench/force/fx": F[:, 0], "wrench/force/fy": F[:, 1], "wrench/force/fz": F[:, 2],
              "wrench/force/norm": np.linalg.norm(F, axis=1), "wrench/torque/tx": trace["tx_nm"],
              "wrench/torque/ty": trace["ty_nm"], "wrench/torque/tz": trace["tz_nm"]}
    for path, values in series.items():
        rec.log(path, rr.SeriesLines(names=path.rsplit("/", 1)[1]), static=True)
        rec.send_columns(path, indexes=[times], columns=rr.Scalars.columns(scalars=np.asarray(values, float)))
    if force_limit_n is not None:
        ends = rr.TimeColumn(TIMELINE, duration=[float(trace["t_s"][0]), float(trace["t_s"][-1])])
        rec.log("wrench/force/limit", rr.SeriesLines(names="peak |F| limit", colors=[(180, 0, 0)]), static=True)
        rec.send_columns("wrench/force/limit", indexes=[ends],
                         columns=rr.Scalars.columns(scalars=[force_limit_n, force_limit_n]))


def _blueprint():
    import rerun.blueprint as rrb

    return rrb.Blueprint(rrb.Horizontal(
        rrb.Spatial3DView(origin="world", name="cell (base frame, mm)"),
        rrb.Vertical(rrb.TimeSeriesView(origin="wrench/force", name="force (N)"),
                     rrb.TimeSeriesView(origin="wrench/torque", name="torque (N·m)"),
                     rrb.TextLogView(origin="events", name="phases and guard events")),
        column_shares=[3, 2]))


def write_recording(run, force_limit_n: float | None = None) -> dict[str, str]:
    """Write ``run.out_dir/run.rrd`` atomically (a temporary name, then ``os.replace``). Returns what the report
    says about it: ``file`` (when written), ``note`` (one line), ``rerun_version``."""
    version = rerun_version()
    if version is None:
        return {"note": "replay recording skipped: rerun-sdk is not installed "
                        "(pip install 'earphone-cell[replay]' records RUN/run.rrd)", "rerun_version": ""}
    import rerun as rr

    out = Path(run.out_dir) / RRD_NAME
    fd, tmp = make_temp(out)  # .run.rrd.<pid>.<random>.tmp: one a SIGKILL left, the next run here removes
    os.close(fd)
    rec = rr.RecordingStream("earphone-cell", recording_id=f"{run.report.get('recipe')}-seed{run.report.get('seed')}",
                             send_properties=False)
    try:
        rec.set_log_time_enabled(False)  # robot time only: the same run, the same recording
        rec.set_log_tick_enabled(False)
        rec.save(tmp, default_blueprint=_blueprint())
        rec.send_recording_name(f"{run.report.get('recipe')} seed {run.report.get('seed')}")
        _log_scene(rec, rr, run)
        if run.trace is not None:
            _log_motion(rec, rr, run)
            _log_wrench(rec, rr, run, force_limit_n)
        rec.flush()
        rec.disconnect()
        os.chmod(tmp, 0o644)
        os.replace(tmp, out)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return {"file": RRD_NAME, "rerun_version": version, "command": f"rerun {shlex.quote(str(out))}",
            "note": f"recorded {RRD_NAME} ({out.stat().st_size / 1e6:.1f} MB, rerun-sdk {version}): "
                    f"replay with `rerun {shlex.quote(str(out))}`"}
