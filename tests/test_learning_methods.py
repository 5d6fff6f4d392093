"""The four regressors: wrap handling at 0°/360°, model files (round trip, wrong method, wrong
schema, not a model, no pickle), the regressor stage in a real engine run, std behaviour."""

from __future__ import annotations

import io
import json
import zipfile

import numpy as np
import pytest
from learning_helpers import method

from earphone_plugins.learning.angles import err_deg, wrap180
from earphone_plugins.learning.contact_gpr import ContactGprParams, contact_point, fit_contact_gpr
from earphone_plugins.learning.contact_model import DEFAULT_POSES, PoseSpec, generate
from earphone_plugins.learning.dataset import Dataset, write_dataset
from earphone_plugins.learning.methods import load_predictor, predictor, save, train
from earphone_plugins.learning.modelio import MODEL_SCHEMA_VERSION
from pipeline_core.engine import Engine
from pipeline_core.errors import UserInputError
from pipeline_core.plugins import get_plugins
from pipeline_core.recipe import load_recipe
from pipeline_core.variant import Variant

CLEAN = PoseSpec()  # no outliers
METHODS = ("svr", "gpr", "adaboost_gpr", "contact_gpr")  # the learning plugin's own


def _ds(pose=CLEAN, n=45, spacing=8.0, seed=0, start=0.0):
    d = generate(Variant(), pose, n_points=n, spacing_deg=spacing, seed=seed, start_deg=start)
    return Dataset(d["wrench"], d["theta_deg"], f"<seed {seed}>"), d


@pytest.fixture(scope="module")
def fitted_all():
    ds, _ = _ds()
    return ds, {m: train(method(m), ds) for m in METHODS}


@pytest.mark.parametrize("name", list(METHODS))
def test_angles_straddling_zero(name):
    """Contacts over an arc whose θ' runs 330°..360°/0°..30°: a wrapped error stays small."""
    ds, _ = _ds(n=31, spacing=2.0, start=150.0)  # θ' = 180 - φ, so 330 .. 30 through 0
    assert ds.theta_deg.min() < 5 and ds.theta_deg.max() > 355, "the set must straddle 0°"
    test, _ = _ds(n=15, spacing=4.0, start=151.0, seed=1)
    theta, _ = predictor(train(method(name), ds), method(name)).predict(test.wrench)
    e = err_deg(theta, test.theta_deg)
    assert np.sqrt(np.mean(e**2)) < 8.0, (name, e.round(1))
    assert np.all((theta >= 0) & (theta < 360))


def test_raw_degree_regression_fails_across_zero():
    """Why the wrap matters: a GP on raw degrees averages 359° and 1° into 180°."""
    from sklearn.gaussian_process import GaussianProcessRegressor

    ds, _ = _ds(n=31, spacing=2.0, start=150.0)
    test, _ = _ds(n=15, spacing=4.0, start=151.0, seed=1)
    X = (ds.wrench - ds.wrench.mean(0)) / ds.wrench.std(0)
    gp = GaussianProcessRegressor(normalize_y=True, random_state=0).fit(X, ds.theta_deg)
    raw = gp.predict((test.wrench - ds.wrench.mean(0)) / ds.wrench.std(0))
    assert np.sqrt(np.mean(err_deg(raw, test.theta_deg) ** 2)) > 30.0


@pytest.mark.parametrize("name", list(METHODS))
def test_model_file_roundtrip(tmp_path, fitted_all, name):
    ds, fitted = fitted_all
    path = tmp_path / f"{name}.npz"
    save(fitted[name], path, method(name).params(), ds)
    loaded = load_predictor(path, method(name))
    q = ds.wrench[::5] * 1.01
    a, sa = predictor(fitted[name], method(name)).predict(q)
    b, sb = loaded.predict(q)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(np.isnan(sa), np.isnan(sb))
    assert loaded.method == name and loaded.meta["data"]["n"] == len(ds)
    # .npz without pickle: every member is a plain array
    with zipfile.ZipFile(path) as z:
        for member in z.namelist():
            head = z.read(member)[:128]
            assert b"'descr': '|O'" not in head and b"'descr': 'O'" not in head


def test_loading_another_method_or_schema_fails_clearly(tmp_path, fitted_all):
    ds, fitted = fitted_all
    path = tmp_path / "gpr.npz"
    save(fitted["gpr"], path, method("gpr").params(), ds)
    with pytest.raises(UserInputError) as ei:
        load_predictor(path, method("adaboost_gpr"))
    assert ei.value.issues[0].field == "method" and "'gpr'" in str(ei.value) and str(path) in str(ei.value)
    # rewrite the meta with another schema version
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays.pop("meta")))
    meta["schema_version"] = MODEL_SCHEMA_VERSION + 1
    buf = io.BytesIO()
    np.savez(buf, meta=np.array(json.dumps(meta)), **arrays)
    old = tmp_path / "future.npz"
    old.write_bytes(buf.getvalue())
    with pytest.raises(UserInputError) as ei:
        load_predictor(old, method("gpr"))
    assert ei.value.issues[0].field == "schema_version" and "retrain" in str(ei.value)
    junk = tmp_path / "junk.npz"
    junk.write_text("not a zip")
    with pytest.raises(UserInputError, match="not a model file"):
        load_predictor(junk, method("gpr"))
    with pytest.raises(UserInputError, match="not found"):
        load_predictor(tmp_path / "missing.npz", method("gpr"))


def test_pickled_object_array_is_refused(tmp_path):
    path = tmp_path / "evil.npz"
    np.savez(path, meta=np.array([{"format": "x"}], dtype=object))
    with pytest.raises(UserInputError, match="not a model file"):
        load_predictor(path, method("gpr"))


def test_stage_publishes_theta_model_in_an_engine_run(tmp_path, fitted_all):
    ds, fitted = fitted_all
    save(fitted["contact_gpr"], tmp_path / "models" / "c.npz", method("contact_gpr").params(), ds)
    save(fitted["svr"], tmp_path / "models" / "s.npz", method("svr").params(), ds)
    recipe = tmp_path / "r.yaml"
    recipe.write_text("schema_version: 3\nname: t\nstages:\n"
                      "  - {kind: regressor, plugin: contact_gpr, params: {model: models/c.npz}}\n")
    loaded = load_recipe(recipe, get_plugins().registry)
    code, report = Engine(loaded, get_plugins(), tmp_path / "run").run()
    assert code == 0, report
    assert report["extra"]["theta_model"]["method"] == "contact_gpr"
    # a stage whose model file is of another method stops the run with exit 2, naming the file
    recipe.write_text("schema_version: 3\nname: t\nstages:\n"
                      "  - {kind: regressor, plugin: gpr, params: {model: models/s.npz}}\n")
    with pytest.raises(UserInputError) as ei:
        Engine(load_recipe(recipe, get_plugins().registry), get_plugins(), tmp_path / "run2").run()
    assert ei.value.exit_code == 2 and ei.value.issues[0].path.endswith("s.npz") and "'svr'" in str(ei.value)


def test_gpr_std_grows_away_from_the_data(fitted_all):
    ds, fitted = fitted_all
    pred = predictor(fitted["gpr"], method("gpr"))
    _, near = pred.predict(ds.wrench[:5])
    far = ds.wrench[:5] + 6 * ds.wrench.std(0)
    _, away = pred.predict(far)
    assert np.all(np.isfinite(near)) and np.all(away > 3 * near)
    _, svr_std = predictor(fitted["svr"], method("svr")).predict(ds.wrench[:3])
    assert np.all(np.isnan(svr_std))


def test_contact_point_from_wrench_is_exact_for_a_point_load():
    p = np.array([0.004, -0.003, 0.06])
    F = np.array([0.3, -0.2, -5.0])
    W = np.concatenate([F, np.cross(p, F)])
    np.testing.assert_allclose(contact_point(W, 0.06)[0], p, atol=1e-12)


def test_contact_gpr_rejects_training_outliers_and_beats_adaboost_with_them():
    noisy = PoseSpec(p_line=0.15, p_interference=0.15)
    ds, d = _ds(pose=noisy, seed=11)
    outliers = {i for i, k in enumerate(d["kind"]) if k in ("line", "interference")}
    fitted = fit_contact_gpr(ds.wrench, ds.theta_deg, ContactGprParams())
    dropped = set(fitted.info["outliers"])
    nonpoint = outliers | {i for i, k in enumerate(d["kind"]) if k != "point"}
    assert len(dropped - nonpoint) <= 1, (dropped, nonpoint)  # at most one clean contact lost
    assert len(dropped & outliers) >= len(outliers) / 2, (dropped, outliers)
    assert fitted.info["z_c_mm"] == pytest.approx(Variant().horn.height_mm / 2, abs=1.0)
    assert abs(wrap180(fitted.info["offset_deg"] - 180.0)) < 2.0
    errs = {}
    for name in ("adaboost_gpr", "contact_gpr"):
        pred = predictor(train(method(name), ds), method(name))
        errs[name] = [np.sqrt(np.mean(err_deg(pred.predict(t.wrench)[0], t.theta_deg) ** 2))
                      for t in (_ds(pose=DEFAULT_POSES[k].model_copy(update={"p_line": 0.0, "p_interference": 0.0}),
                                    n=24, spacing=15.0, seed=20 + k)[0] for k in (0, 1, 2))]
    assert all(c < a for c, a in zip(errs["contact_gpr"], errs["adaboost_gpr"])), errs


def test_dataset_files_feed_train(tmp_path):
    ds, d = _ds(n=12, spacing=30.0)
    write_dataset(tmp_path / "d.csv", ds.wrench, ds.theta_deg, {"contact": d["kind"]})
    from earphone_plugins.learning.dataset import load_dataset

    again = load_dataset(tmp_path / "d.csv")
    assert again.extra["contact"] == d["kind"]
