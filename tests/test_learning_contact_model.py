"""The analytic contact model the Table III reproduction runs on: its θ' is eq. (1)-(2)'s direction,
its point contacts obey T = p × F at the rim, its outliers are what it says, and it is seeded."""

from __future__ import annotations

import numpy as np

from earphone_plugins.learning.angles import err_deg
from earphone_plugins.learning.contact_gpr import contact_point
from earphone_plugins.learning.contact_model import ContactModelParams, PoseSpec, generate
from pipeline_core.variant import Variant

EXACT = ContactModelParams(force_noise_n=0.0, torque_noise_nm=0.0, label_noise_deg=0.0)


def test_theta_prime_is_the_direction_of_oo_prime_in_the_sensor_frame():
    d = generate(Variant(), PoseSpec(), n_points=45, spacing_deg=8.0, seed=0, params=EXACT)
    # tool z down mirrors y: the hole centre seen from the horn lies at 180° − φ in {S}
    assert np.all(err_deg(d["theta_deg"], 180.0 - d["phi_deg"]) < 1e-6)
    # eq. (2): θ = π − arccos(u·e), u along OP + OP' (here P = P', the single rim contact): the unsigned angle
    p = contact_point(d["wrench"], Variant().horn.height_mm / 2e3)
    u = p[:, :2] / np.linalg.norm(p[:, :2], axis=1)[:, None]
    eq2 = np.degrees(np.pi - np.arccos(np.clip(u[:, 0], -1, 1)))
    unsigned = np.abs((d["theta_deg"] + 180.0) % 360.0 - 180.0)
    assert np.all(np.abs(eq2 - unsigned) < 1.0)


def test_point_contacts_sit_on_the_rim_and_obey_t_equals_p_cross_f():
    v = Variant()
    d = generate(v, PoseSpec(), n_points=24, spacing_deg=15.0, seed=1, params=EXACT)
    assert set(d["kind"]) == {"point"}
    p = contact_point(d["wrench"], v.horn.height_mm / 2e3)
    np.testing.assert_allclose(np.linalg.norm(p[:, :2], axis=1), v.horn.diameter_mm / 2e3, rtol=1e-9)
    F = np.linalg.norm(d["wrench"][:, :3], axis=1)
    assert np.all((F >= 5.0 - 1e-9) & (F <= 5.0 * 1.15 + 1e-9))


def test_outliers_and_seeding():
    pose = PoseSpec(p_line=0.3, p_interference=0.3)
    a = generate(Variant(), pose, n_points=40, spacing_deg=9.0, seed=3)
    b = generate(Variant(), pose, n_points=40, spacing_deg=9.0, seed=3)
    c = generate(Variant(), pose, n_points=40, spacing_deg=9.0, seed=4)
    np.testing.assert_array_equal(a["wrench"], b["wrench"])
    assert not np.array_equal(a["wrench"], c["wrench"])
    assert {"line", "interference"} <= set(a["kind"])
    # an interference or line contact moves the torque-derived contact off the rim
    v = Variant()
    r = np.linalg.norm(contact_point(a["wrench"], v.horn.height_mm / 2e3)[:, :2], axis=1) * 1e3
    bad = np.array([k in ("line", "interference") for k in a["kind"]])
    assert np.median(np.abs(r[bad] - 5.0)) > 5 * np.median(np.abs(r[~bad] - 5.0))
