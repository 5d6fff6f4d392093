"""Algorithm 1's two readings against hand-computed weights, and the CV-tuned baselines."""

from __future__ import annotations

import numpy as np
import pytest
from learning_helpers import method

from earphone_plugins.learning.adaboost import (
    AdaBoostGprParams,
    AdaBoostGprPredictor,
    boost_step,
    fit_adaboost_gpr,
    member_noise,
)
from earphone_plugins.learning.contact_model import DEFAULT_POSES, generate
from earphone_plugins.learning.dataset import Dataset
from earphone_plugins.learning.methods import predictor, train
from pipeline_core.variant import Variant


def test_boost_step_by_hand():
    D = np.full(4, 0.25)
    miss = np.array([True, False, False, False])
    eps, log_beta, D2 = boost_step(D, miss)
    # ε = 0.25, β = 1/ε² = 16, D2 ∝ [0.25·16, 0.25, 0.25, 0.25] = [4, .25, .25, .25] / 4.75
    assert eps == 0.25 and log_beta == pytest.approx(np.log(16.0))
    np.testing.assert_allclose(D2, np.array([4.0, 0.25, 0.25, 0.25]) / 4.75)
    # guards: nothing missed -> ε clamped to 0.5/n = 0.125, β = 64, stop; everything missed -> no weight, stop
    assert boost_step(D, np.zeros(4, bool)) == (0.0, pytest.approx(np.log(64.0)), None)
    assert boost_step(D, np.ones(4, bool)) == (1.0, 0.0, None)


def test_member_noise_weighting_by_hand():
    D2 = np.array([4.0, 0.25, 0.25, 0.25]) / 4.75
    # noise_var / (n·D): 0.01 / (4·4/4.75) = 0.01·4.75/16, and 0.01·4.75 for the others
    np.testing.assert_allclose(member_noise(D2, 0.01, "weighting"), [0.01 * 4.75 / 16, 0.01 * 4.75, 0.01 * 4.75,
                                                                      0.01 * 4.75])


def test_member_noise_resample_by_hand():
    D2 = np.array([4.0, 0.25, 0.25, 0.25]) / 4.75
    counts = np.random.default_rng(3).multinomial(4, D2)  # the draw the member sees, by hand
    got = member_noise(D2, 0.01, "resample", np.random.default_rng(3))
    want = np.where(counts > 0, 0.01 / np.maximum(counts, 1), np.inf)
    np.testing.assert_array_equal(got, want)
    assert np.isinf(got).any() or counts.max() > 1  # 4 draws by D2: repeats or left-out samples
    # on average a sample is drawn n·D times: the resampling is the noisy version of the weighting
    rng = np.random.default_rng(0)
    mean_counts = np.mean([0.01 / member_noise(D2, 0.01, "resample", rng)[0] for _ in range(4000)])
    assert mean_counts == pytest.approx(4 * D2[0], rel=0.05)
    with pytest.raises(ValueError):
        member_noise(D2, 0.01, "bagging", rng)


@pytest.fixture(scope="module")
def taught():
    d = generate(Variant(), DEFAULT_POSES[1], n_points=30, spacing_deg=12.0, seed=7)
    return d["wrench"], d["theta_deg"]


@pytest.mark.parametrize("algorithm", ["weighting", "resample"])
def test_fit_follows_the_hand_rules(taught, algorithm):
    """Each member's noise is the rule applied to the distribution the fit records, and each next
    distribution is boost_step of the previous one with that member's misses."""
    W, th = taught
    p = AdaBoostGprParams(n_members=5, threshold_deg=1.0, algorithm=algorithm, seed=2)
    f = fit_adaboost_gpr(W, th, p)
    Ds = [np.array(d) for d in f.info["distributions"]]
    rng = np.random.default_rng(2)
    for t, D in enumerate(Ds):
        want = member_noise(D, p.noise_var, algorithm, rng)
        got = np.array([np.inf if v is None else v for v in f.info["member_noise"][t]])
        np.testing.assert_allclose(got, want)
        left_out = np.isinf(want)
        assert np.all(f.arrays["A"][t][left_out] == 0.0)  # a sample not drawn has no weight in the member
        if t + 1 < len(Ds):
            from earphone_plugins.learning.angles import err_deg, from_sincos

            X = (W - f.arrays["x_mean"]) / f.arrays["x_scale"]
            miss = err_deg(from_sincos(f.sklearn[t].predict(X)), th) > p.threshold_deg
            eps, lb, D_next = boost_step(D, miss)
            assert eps == pytest.approx(f.info["eps"][t]) and lb == pytest.approx(f.info["log_beta"][t])
            np.testing.assert_allclose(Ds[t + 1], D_next)
    # the closed form still matches the members (each fitted on its own draw) one by one
    X = (W[:5] - f.arrays["x_mean"]) / f.arrays["x_scale"]
    lb = np.array(f.info["log_beta"])
    ref = sum(b * gp.predict(X) for gp, b in zip(f.sklearn, lb)) / lb.sum()
    np.testing.assert_allclose(AdaBoostGprPredictor(f.arrays).predict_sincos(W[:5]), ref, atol=1e-8)


def test_variants_are_registered_methods(taught):
    W, th = taught
    for name, algorithm in (("adaboost_gpr_weighting", "weighting"), ("adaboost_gpr_resample", "resample")):
        f = train(method(name), Dataset(W, th))
        assert f.method == name and f.info["algorithm"] == algorithm
        theta, _ = predictor(f, method(name)).predict(W)
        assert theta.shape == th.shape


def test_cv_picks_different_hyperparameters_on_differently_scaled_data(taught):
    """Without z-scoring, the same data in N and in 10 N: the chosen RBF γ and Matern l follow the scale."""
    W, th = taught
    chosen = {}
    for scale in (1.0, 10.0):
        for name in ("svr_cv", "gpr_cv"):
            from earphone_plugins.learning.methods import parse_params

            f = train(method(name), Dataset(W * scale, th), parse_params(method(name), {"standardize": False}))
            chosen[name, scale] = f.info["cv"]["best"]
            assert f.info["cv"]["scope"] == "training set only"
    assert chosen["svr_cv", 1.0]["gamma"] > chosen["svr_cv", 10.0]["gamma"]
    assert chosen["gpr_cv", 1.0]["length_scale"] < chosen["gpr_cv", 10.0]["length_scale"]


def test_cv_is_seeded_and_raw_form_is_labelled(taught):
    W, th = taught
    a = train(method("svr_cv"), Dataset(W, th))
    b = train(method("svr_cv"), Dataset(W, th))
    assert a.info["cv"] == b.info["cv"]
    raw = train(method("gpr_cv_raw"), Dataset(W, th))
    assert raw.info["target"] == "raw" and float(raw.arrays["raw"]) == 1.0
    theta, std = predictor(raw, method("gpr_cv_raw")).predict(W)
    assert np.all((theta >= 0) & (theta < 360)) and np.all(np.isfinite(std))
