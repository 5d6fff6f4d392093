"""Evaluation against the simulator's ground truth, for reports only (never read by stages)."""

from __future__ import annotations

import math

import numpy as np

from pipeline_core import transforms as tf

from .scene import MM


def _horn_truth(world, h: str) -> dict:
    Th = world.T_base_horn(h)
    a = math.radians(world.layout.horn_dispensing[h])
    bead_dir = Th[:3, :3] @ np.array([math.cos(a), math.sin(a), 0.0])
    Th[:3, 3] /= MM
    Tn = world.layout.T_base_nest[h].copy()
    Tn[:3, 3] /= MM
    return {"T_base_horn_mm": Th, "dispensing_deg_in_horn": world.layout.horn_dispensing[h],
            "dispensing_deg_base": math.degrees(math.atan2(bead_dir[1], bead_dir[0])) % 360.0,
            "grasped": world.grasped_horn == h, "T_base_nest_mm": Tn}


def world_truth(world) -> dict:
    """The :class:`~.world.SimWorld`'s ground truth now (``world.truth()``), for tests and benchmarks.

    ``horns``: per horn label (``horn``, or ``horn_left`` / ``horn_right``) its pose, bead angle (in the horn,
    and in base) and whether it is held. A one-nest cell also has the one horn's keys at the top level."""
    T_h = {}
    for side, T in world.layout.T_base_housing.items():
        Tm = T.copy()
        Tm[:3, 3] /= MM
        T_h[side] = Tm
    horns = {h: _horn_truth(world, h) for h in world.horn_labels}
    out: dict = {
        "brace": world.brace_index,
        "exchanging": world.stream.exchange_t0_s is not None,
        "T_base_housing_mm": T_h,
        "horns": horns,
        "T_base_scanner_true_mm": world.T_base_scanner_true_mm(),
        "T_base_scanner_believed_mm": world.T_base_scanner_believed_mm(),
        "horn_grasped": world.grasped,
        "grasped_horn": world.grasped_horn,
        "max_horn_penetration_mm": world.max_horn_penetration_m / MM,
        "wrench_true_sensor_frame": world.wrench_sensor_frame(),
    }
    if world.horn_labels == ("horn",):
        one = horns["horn"]
        out.update({"T_base_horn_mm": one["T_base_horn_mm"], "horn_dispensing_deg_in_horn":
                    one["dispensing_deg_in_horn"], "horn_dispensing_deg_base": one["dispensing_deg_base"]})
    return out


def true_theta_deg(tcp_pose_base: list[float], T_base_H_mm: np.ndarray) -> float:
    """θ as the executor and `pipeline teach` define it: the direction from the horn axis (the TCP,
    the horn's bottom centre) to the hole centre, in the sensor frame (= tool frame), degrees [0, 360)."""
    T_base_tool = tf.pose_m_to_T_mm(tcp_pose_base)
    v_tool = T_base_tool[:3, :3].T @ (T_base_H_mm[:3, 3] - T_base_tool[:3, 3])
    return float(np.rad2deg(np.arctan2(v_tool[1], v_tool[0])) % 360.0)


def theta_error(world, side: str, assembly: dict, housings_mm: dict | None = None) -> dict:
    """``{"theta_true_deg", "theta_error_deg"}`` for the θ phase II acted on (``assembly`` is the executor's
    report section or one per-assembly record), or {} if it acted on none or that housing is missing.
    ``housings_mm``: T_base_housing (mm) per side of the brace it worked on (default: the world's now)."""
    ph2 = assembly.get("phase_II") or {}
    pose, theta = ph2.get("tcp_pose_base"), ph2.get("theta_deg", assembly.get("theta_deg"))
    housings = world.truth()["T_base_housing_mm"] if housings_mm is None else housings_mm
    if pose is None or theta is None or side not in housings:
        return {}
    true = true_theta_deg(pose, housings[side])
    return {"theta_true_deg": true, "theta_error_deg": float(abs((theta - true + 180.0) % 360.0 - 180.0))}


def brace_theta_truth(world, brace: int, records: list[dict], last: dict, side: str) -> tuple[dict, float | None]:
    """θ truth of one brace's cycle: adds ``theta_true_deg`` / ``theta_error_deg`` to each per-assembly record
    (by its ``side``, against the housings of brace ``brace``, which may have left the stop already), and
    returns (the last assembly's figures for ``extra``, the brace's worst θ error or None)."""
    try:
        housings = world.housings_mm(brace)
    except (AttributeError, KeyError):
        housings = None
    worst: float | None = None
    for rec in records:
        found = theta_error(world, rec.get("side", side), rec, housings)
        rec.update(found)
        e = found.get("theta_error_deg")
        if e is not None and (worst is None or e > worst):
            worst = e
    found_last = theta_error(world, (records[-1].get("side", side) if records else side), last, housings)
    if worst is None:
        worst = found_last.get("theta_error_deg")
    return found_last, worst
