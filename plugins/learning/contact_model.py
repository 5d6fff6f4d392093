"""Analytic contact model: taught contacts without the simulated cell.

Geometry (documented in docs/learning.md):

* Housing frame {H}: hole of radius R = hole_diameter/2 centred at O' (origin), top face z = 0,
  normal ``n_H`` (z, tilted by the pose's ``tilt_x_deg``/``tilt_y_deg``).
* Sensor frame {S}: UR tool convention, z along the horn axis pointing from the flange into the
  part; before tilting, {S} = {H} rotated 180° about x. The horn's bottom face is the plane
  z_S = ``sensor_to_contact_mm`` (default: half the horn height, {S} at the horn centre as in
  the paper); its rim is the circle of radius r = horn_diameter/2 there.
* Contact point k at φ_k on the circumference: the horn axis O is placed at ρ (the position
  error, ``offset_mm``) from O' towards φ_k, then tilted by ``tilt_deg`` about the axis
  (−sin φ, cos φ, 0) of {H} — a combination of tilts about ±x and ±y — so the rim on the φ
  side goes down (Fig. 6), and pressed until |F| passes ``force_threshold_n``.
* The contact is the rim point lowest along the housing normal. Over the housing face it
  pushes along ``n_H``; if it lies over the hole the face meets the hole's edge instead and
  pushes along the horn axis. Coulomb friction (up to μ·F_n, random direction) is added.
* W = [F, T] in {S}: F the load of the housing on the horn, T = p × F about the {S} origin
  (force and torque balance), plus Gaussian sensor noise (Gamma resolution order).
* θ' = the direction of OO' in {S}: ``atan2(v_y, v_x)`` of v = R_HSᵀ (O' − O), in [0, 360).
  Eq. (1)-(2) give the same direction: OP + OP' is antiparallel to OO' here (γ < 0), and eq. (2)
  ``π − arccos(u·e)`` is its unsigned magnitude; the sign comes from v_y so 45 points at 8°
  cover the full circle. A teaching placement error ``label_noise_deg`` is added.
* Outliers (the paper's): with probability ``p_line`` a non-point (line) contact — the load
  splits between two rim points β* ± Δ; with ``p_interference`` an extra wrench from the
  environment (a force at a random point of the gripper). Relative tilt below 0.3° is a flat
  (face) contact: also a non-point contact. With ``p_off_point`` (default 0) a mis-tilted press as
  ``teach`` scripts it in the sim: the tilt turned by ±``off_point_skew_deg`` about the horn axis, so
  the rim touches beside the taught point (a point contact whose wrench belongs to another θ).

Pose 0 is the flat housing. Poses 1 and 2 are housings whose scanned pose is off by a small
tilt (the robot tilts the horn relative to the *scanned* housing, so only the matcher's
orientation error remains, a few tenths of a degree), with another position error ρ and another contact stiffness in
the brace (``force_scale``: the same force threshold is overshot more or less), and with the
outliers the paper reports (defaults below). Everything is seeded.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from pipeline_core import transforms as tf
from pipeline_core.params import StrictModel
from pipeline_core.variant import Variant


class PoseSpec(StrictModel):
    tilt_x_deg: float = Field(0.0, ge=-20, le=20, description="housing tilt about its x axis")
    tilt_y_deg: float = Field(0.0, ge=-20, le=20, description="housing tilt about its y axis")
    offset_mm: float = Field(0.6, gt=0, le=5, description="ρ: horn axis to hole centre when touching")
    p_line: float = Field(0.0, ge=0, le=1, description="probability of a non-point (line) contact")
    p_interference: float = Field(0.0, ge=0, le=1, description="probability of an interference wrench")
    p_off_point: float = Field(0.0, ge=0, le=1, description="probability of a mis-tilted press: a point contact "
                               "beside the taught point, recorded with the taught θ' (as the sim's off_point)")
    force_scale: float = Field(1.0, gt=0, le=5, description="recorded force level relative to Pose 0 (contact "
                                                             "stiffness of the housing in its brace: overshoot)")


#: Pose 0: flat; Pose 1, 2: tilted housings with other position errors and the outliers of Table III
DEFAULT_POSES: dict[int, PoseSpec] = {
    0: PoseSpec(p_line=0.04, p_interference=0.04),
    1: PoseSpec(tilt_x_deg=0.3, tilt_y_deg=-0.2, offset_mm=0.9, force_scale=1.35, p_line=0.08, p_interference=0.08),
    2: PoseSpec(tilt_x_deg=-0.2, tilt_y_deg=0.35, offset_mm=0.3, force_scale=0.75, p_line=0.06, p_interference=0.06),
}


class ContactModelParams(StrictModel):
    tilt_deg: float = Field(3.0, gt=0, le=15, description="teaching tilt of the horn (Fig. 6)")
    force_threshold_n: float = Field(5.0, gt=0, le=100, description="|F| at which the contact is recorded")
    overshoot: float = Field(0.15, ge=0, le=1, description="recorded |F| in threshold·[1, 1 + overshoot]")
    friction_mu: float = Field(0.2, ge=0, le=1, description="Coulomb friction coefficient (random direction)")
    sensor_to_contact_mm: float | None = Field(None, description="{S} origin to the horn bottom face along z_S; "
                                                                 "default half the horn height")
    force_noise_n: float = Field(0.02, ge=0, description="sensor noise std on Fx, Fy, Fz")
    torque_noise_nm: float = Field(0.0005, ge=0, description="sensor noise std on Tx, Ty, Tz")
    label_noise_deg: float = Field(0.5, ge=0, description="teaching placement error of θ'")
    interference_force_n: tuple[float, float] = Field((0.3, 1.2), description="interference force range")
    gripper_reach_mm: float = Field(30.0, gt=0, description="interference acts within this radius of {S}")
    off_point_skew_deg: float = Field(50.0, gt=0, lt=180, description="a mis-tilted press turns the tilt by ± this "
                                      "about the horn axis (teach's non_point_skew_deg)")


def generate(variant: Variant, pose: PoseSpec, *, n_points: int, spacing_deg: float, seed: int,
             params: ContactModelParams | None = None, start_deg: float = 0.0) -> dict:
    """Taught contacts at φ_k = start + k·spacing. Returns ``wrench`` (n, 6) N/N·m, ``theta_deg``
    (n,), ``phi_deg``, ``kind`` (point / edge / line / flat / interference) per row."""
    p = params or ContactModelParams()
    rng = np.random.default_rng(seed)
    r_m = variant.horn.diameter_mm / 2e3
    R_m = variant.housing.hole_diameter_mm / 2e3
    h_m = (p.sensor_to_contact_mm if p.sensor_to_contact_mm is not None else variant.horn.height_mm / 2) / 1e3
    rho_m = pose.offset_mm / 1e3
    R_tilt_H = (tf.rotvec_to_matrix([np.deg2rad(pose.tilt_x_deg), 0.0, 0.0])
                @ tf.rotvec_to_matrix([0.0, np.deg2rad(pose.tilt_y_deg), 0.0]))
    n_H = R_tilt_H @ np.array([0.0, 0.0, 1.0])
    R0 = np.diag([1.0, -1.0, -1.0])  # tool z down
    W, theta, phis, kinds = [], [], [], []
    for k in range(n_points):
        phi = np.deg2rad(start_deg + k * spacing_deg)
        d = np.array([np.cos(phi), np.sin(phi), 0.0])
        a = phi
        off_point = pose.p_off_point > 0 and rng.random() < pose.p_off_point  # no draw at rate 0: seeds unchanged
        if off_point:
            a = phi + np.deg2rad(p.off_point_skew_deg) * (1.0 if rng.random() < 0.5 else -1.0)
        R_HS = tf.rotvec_to_matrix(np.deg2rad(p.tilt_deg) * np.array([-np.sin(a), np.cos(a), 0.0])) @ R0
        O = rho_m * d  # noqa: E741 - the paper's point O (Fig. 5): horn axis point on the bottom face, in {H}
        n_S = R_HS.T @ n_H
        kind = "off_point" if off_point else "point"
        nxy = np.hypot(n_S[0], n_S[1])
        if nxy < np.sin(np.deg2rad(0.3)):
            kind = "flat"
            beta = rng.uniform(0, 2 * np.pi)
        else:
            beta = np.arctan2(-n_S[1], -n_S[0])  # rim point lowest along the housing normal
        q = np.array([r_m * np.cos(beta), r_m * np.sin(beta), h_m])
        q_H = O + R_HS @ np.array([q[0], q[1], 0.0])
        normal_S = n_S
        if np.hypot(q_H[0], q_H[1]) < R_m:  # over the hole: the face meets the hole edge
            kind = "edge" if kind == "point" else kind
            e = R_m * q_H[:2] / max(np.hypot(q_H[0], q_H[1]), 1e-12)
            e_S = R_HS.T @ (np.array([e[0], e[1], 0.0]) - O)
            q = np.array([e_S[0], e_S[1], h_m])
            normal_S = np.array([0.0, 0.0, -1.0])
        if kind == "flat":
            pts = [q * np.array([0.3, 0.3, 1.0])]  # pressure centre well inside the rim
            shares = [1.0]
        elif rng.random() < pose.p_line:
            kind = "line"
            delta = rng.uniform(np.deg2rad(20), np.deg2rad(70))
            w1 = rng.uniform(0.2, 0.8)
            pts = [np.array([r_m * np.cos(beta + s * delta), r_m * np.sin(beta + s * delta), h_m]) for s in (-1, 1)]
            shares = [w1, 1 - w1]
        else:
            pts, shares = [q], [1.0]
        F_total = p.force_threshold_n * pose.force_scale * (1.0 + rng.uniform(0.0, p.overshoot))
        t = np.cross(normal_S, rng.normal(size=3))
        t /= max(np.linalg.norm(t), 1e-12)
        mu = rng.uniform(0.0, p.friction_mu)
        dir_F = normal_S + mu * t
        F_unit = dir_F / np.linalg.norm(dir_F)
        F = np.zeros(3)
        T = np.zeros(3)
        for pt, s in zip(pts, shares):
            f = F_total * s * F_unit
            F += f
            T += np.cross(pt, f)  # T = p × F
        if rng.random() < pose.p_interference:
            kind = "interference"
            lo, hi = p.interference_force_n
            fi = rng.normal(size=3)
            fi *= rng.uniform(lo, hi) / np.linalg.norm(fi)
            pi = rng.normal(size=3)
            pi *= rng.uniform(0.3, 1.0) * p.gripper_reach_mm / 1e3 / np.linalg.norm(pi)
            F += fi
            T += np.cross(pi, fi)
        F += rng.normal(scale=p.force_noise_n, size=3)
        T += rng.normal(scale=p.torque_noise_nm, size=3)
        v = R_HS.T @ (-O)  # O -> O' in {S}
        th = (np.rad2deg(np.arctan2(v[1], v[0])) + rng.normal(scale=p.label_noise_deg)) % 360.0
        W.append(np.concatenate([F, T]))
        theta.append(th)
        phis.append(np.rad2deg(phi) % 360.0)
        kinds.append(kind)
    return {"wrench": np.array(W), "theta_deg": np.array(theta), "phi_deg": np.array(phis), "kind": kinds}
