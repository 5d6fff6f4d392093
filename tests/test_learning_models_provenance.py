"""The shipped θ models of the assembly recipes can be traced to, and rebuilt from, the shipped data.

* every model file names its training CSVs by a path relative to the model, with their sha256 (and
  their sidecars'), and the shipped files have those hashes;
* retraining from those CSVs with the recorded parameters (seeded) reproduces the model's predictions;
* left_housing.yaml / right_housing.yaml name model files that exist, load for their stage, and were
  taught on their own side, in Poses 0/1/2 and over the scanner's error range, with the probes their
  phase II makes (``teach --teach protocol=phase2``, ``probe.mode: learned``);
* ``pipeline train`` with several ``--data`` records each file; ``pipeline evaluate --model`` scores
  a model file as it is (over-confidence included).
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from earphone_plugins.learning.angles import err_deg
from earphone_plugins.learning.cli import evaluate_cmd, train_cmd
from earphone_plugins.learning.dataset import load_dataset, load_datasets, sidecar_path
from earphone_plugins.learning.methods import (
    CALIBRATION_QUANTILE,
    calibrate_std,
    load_predictor,
    method,
    parse_params,
    predictor,
    train,
)
from earphone_plugins.learning.modelio import load_model
from pipeline_core.errors import UserInputError
from pipeline_core.plugins import get_plugins
from pipeline_core.recipe import load_recipe

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "recipes" / "models"
SIDES = ("left", "right")


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _files(model: Path) -> list[dict]:
    meta, _ = load_model(model)
    assert meta["data"]["paths_relative_to"] == "model file folder"
    return meta["data"]["files"]


@pytest.mark.parametrize("kind", ("contact_gpr", "phase2_gpr"))
@pytest.mark.parametrize("side", SIDES)
def test_metadata_names_shipped_data_by_relative_path_and_hash(side, kind):
    model = MODELS / f"{side}_{kind}.npz"
    files = _files(model)
    assert len(files) >= 9
    for f in files:
        assert not Path(f["path"]).is_absolute() and not f["path"].startswith("/tmp"), f["path"]
        csv = model.parent / f["path"]
        assert csv.is_file(), f"{model.name} names {f['path']}, which is not shipped"
        assert _sha(csv) == f["sha256"], \
            f"{csv} changed since {model.name} was trained: rerun scripts/make_models.sh --train"
        assert _sha(sidecar_path(csv)) == f["sidecar_sha256"]
        assert f["n"] == len(load_dataset(csv))


@pytest.mark.parametrize("side", SIDES)
def test_models_cover_their_side_poses_and_offsets(side):
    files = _files(MODELS / f"{side}_contact_gpr.npz")
    sides = {f["sidecar"]["variant"]["side"] for f in files}
    poses = {f["sidecar"]["pose"] for f in files}
    offsets = sorted({f["sidecar"]["params"]["offset_mm"] for f in files})
    yaws = {f["sidecar"]["params"]["tool_yaw_deg"] for f in files}
    robot = [f["sidecar"]["recipe"]["cell_params"]["robot"] for f in files]
    assert sides == {side}
    assert poses == {0, 1, 2}
    assert offsets[0] <= 0.3 and offsets[-1] >= 0.9 and len(offsets) >= 3
    assert len(yaws) >= 3  # the executor meets the housing at any tool yaw
    assert {r["housing_pose"] for r in robot} == {"pose0", "pose1", "pose2"}
    assert all(r["scanner_calibration_error"] == [0.0] * 6 for r in robot)  # taught with a calibrated scanner
    assert 100 <= sum(f["n"] for f in files) <= 600  # small enough for the repository


@pytest.mark.parametrize("side", SIDES)
def test_phase2_models_are_taught_with_the_probes_of_phase_ii(side):
    """The models of probe.mode learned: taught by `teach --teach protocol=phase2` with the learned probes, on
    their side, Poses 0/1/2, over the scanner's error range, several tool yaws, a calibrated scanner; one row
    per tilt; retraining from the shipped CSVs with the recorded parameters gives the same predictions."""
    model = MODELS / f"{side}_phase2_gpr.npz"
    meta, _ = load_model(model)
    files = meta["data"]["files"]
    assert {f["sidecar"]["params"]["protocol"] for f in files} == {"phase2"}
    assert {f["sidecar"]["phase2"]["probe_mode"] for f in files} == {"learned"}
    assert {f["sidecar"]["variant"]["side"] for f in files} == {side}
    assert {f["sidecar"]["pose"] for f in files} == {0, 1, 2}
    offsets = sorted({f["sidecar"]["params"]["offset_mm"] for f in files})
    assert offsets[0] <= 0.3 and offsets[-1] >= 1.2 and len(offsets) >= 5
    assert len({f["sidecar"]["params"]["tool_yaw_deg"] for f in files}) >= 5
    robot = [f["sidecar"]["recipe"]["cell_params"]["robot"] for f in files]
    assert all(r["scanner_calibration_error"] == [0.0] * 6 for r in robot)
    assert all(f["n"] == 2 * f["sidecar"]["phase2"]["n_points"] for f in files)  # two tilts per point
    ds = load_datasets([model.parent / f["path"] for f in files])
    params = parse_params(meta["method"], meta["params"])
    rebuilt = predictor(train(meta["method"], ds, params))
    shipped = load_predictor(model, "gpr")
    th_s, sd_s = shipped.predict(ds.wrench)
    th_r, sd_r = rebuilt.predict(ds.wrench)
    assert float(np.max(err_deg(th_s, th_r))) < 0.05
    scale = meta["std_calibration"]["std_scale"]
    np.testing.assert_allclose(np.minimum(sd_r * scale, 180.0), sd_s, rtol=1e-3, atol=1e-3)


@pytest.mark.parametrize("side", SIDES)
def test_retraining_from_shipped_csv_reproduces_the_model(side):
    model = MODELS / f"{side}_contact_gpr.npz"
    meta, _ = load_model(model)
    ds = load_datasets([model.parent / f["path"] for f in meta["data"]["files"]])
    params = parse_params(meta["method"], meta["params"])
    fitted = train(meta["method"], ds, params)
    cal = calibrate_std(meta["method"], ds, params, fitted)
    assert cal["std_scale"] == pytest.approx(meta["std_calibration"]["std_scale"], rel=1e-6)
    shipped, rebuilt = load_predictor(model, "contact_gpr"), predictor(fitted)
    held = sorted((MODELS / "heldout").glob(f"{side}_*.csv"))
    W = np.vstack([ds.wrench, *(load_dataset(h).wrench for h in held)])
    th_s, sd_s = shipped.predict(W)
    th_r, sd_r = rebuilt.predict(W)
    assert float(np.max(err_deg(th_s, th_r))) < 0.05
    np.testing.assert_allclose(sd_r, sd_s, rtol=1e-3, atol=1e-3)
    assert fitted.info["n_outliers"] == meta["info"]["n_outliers"]


@pytest.mark.parametrize("side", SIDES)
def test_recipes_name_their_sides_model_and_it_loads(side):
    loaded = load_recipe(ROOT / "recipes" / f"{side}_housing.yaml", get_plugins().registry, [])
    (stage,) = [s for s in loaded.recipe.stages if s.kind == "regressor"]
    path = (loaded.recipe_dir / stage.params["model"]).resolve()
    assert path == (MODELS / f"{side}_phase2_gpr.npz").resolve()
    pred = load_predictor(path, stage.plugin)
    # phase II of the recipe probes as the model was taught (teach --teach protocol=phase2 with that mode)
    (executor,) = [prm for ref, prm in zip(loaded.recipe.stages, loaded.stage_params) if ref.kind == "phase_executor"]
    assert executor.probe.mode == "learned" and executor.probe.fallback == "wobble"
    files = pred.meta["data"]["files"]
    assert {f["sidecar"]["phase2"]["probe_mode"] for f in files} == {executor.probe.mode}
    now = executor.probe.model_dump(mode="json")
    for f in files:
        taught = f["sidecar"]["phase2"]["probe"]
        # the taught models record an empty `options` block, which the strategies' own blocks replaced
        assert taught.get("options", {}) == {}
        taught = {k: v for k, v in taught.items() if k != "options"}
        assert {k: now[k] for k in taught} == taught
        # keys added after the teaching: the slow-loop minimums (periods), which change nothing at the 500 Hz
        # the models were taught at (docs/assembly.md, "At 125 Hz"), and the settle before a fallback strategy
        # probes (teach probes once per point: it never falls back)
        assert set(now) - set(taught) <= {"min_settle_periods", "min_average_periods", "reseat_settle_s"}
        assert now["reseat_settle_s"] == taught["wobble"]["reseat_settle_s"]  # the same settle as the wobble's
    theta, std = pred.predict(np.array([[-0.25, 0.05, -4.9, -0.0005, 0.0089, 0.0006]]))
    assert 0.0 <= theta[0] < 360.0 and np.isfinite(std[0])
    assert {f["sidecar"]["variant"]["side"] for f in pred.meta["data"]["files"]} == {side}


def test_train_with_several_data_records_each_file_relative_to_the_model(tmp_path):
    src = sorted((MODELS / "taught").glob("right_pose0_*.csv"))[:2]
    data = tmp_path / "data"
    data.mkdir()
    for f in src:
        shutil.copy(f, data / f.name)
        shutil.copy(sidecar_path(f), data / sidecar_path(f).name)
    out = tmp_path / "out" / "m.npz"
    out.parent.mkdir()
    args = ["--method", "contact_gpr", "--out", str(out)]
    for f in src:
        args += ["--data", str(data / f.name)]
    r = CliRunner().invoke(train_cmd, args)
    assert r.exit_code == 0, r.output
    files = _files(out)
    assert [f["path"] for f in files] == [f"../data/{f.name}" for f in src]
    assert [f["n"] for f in files] == [len(load_dataset(f)) for f in src]
    # the folder can move: the provenance still resolves and still matches
    moved = tmp_path / "moved"
    shutil.copytree(tmp_path, moved, ignore=shutil.ignore_patterns("moved"))
    for f in _files(moved / "out" / "m.npz"):
        assert _sha(moved / "out" / f["path"]) == f["sha256"]


def test_train_reports_bad_rows_of_every_file_together(tmp_path):
    good = MODELS / "taught" / "left_pose0_rho0.3.csv"
    bad1, bad2 = tmp_path / "a.csv", tmp_path / "b.csv"
    for bad in (bad1, bad2):
        lines = good.read_text().splitlines()
        lines[2] = lines[2].replace(lines[2].split(",")[0], "nan", 1)
        bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(UserInputError) as exc:
        load_datasets([good, bad1, bad2])
    msg = str(exc.value)
    assert f"{bad1}:3:1: fx: not finite" in msg and f"{bad2}:3:1: fx: not finite" in msg


def test_evaluate_scores_model_files_with_over_confidence(tmp_path):
    test = MODELS / "heldout" / "right_pose1_rho1.0.csv"
    model = MODELS / "right_contact_gpr.npz"
    out = tmp_path / "scores.json"
    r = CliRunner().invoke(evaluate_cmd, ["--model", f"new={model}", "--test", str(test), "--json", str(out)])
    assert r.exit_code == 0, r.output
    row = json.loads(out.read_text())["methods"]["new"]
    theta, std = load_predictor(model).predict(load_dataset(test).wrench)
    e = err_deg(theta, load_dataset(test).theta_deg)
    assert row["rmse_deg"][0] == pytest.approx(float(np.sqrt(np.mean(e**2))))
    assert row["overconfident_frac"][0] == pytest.approx(float(np.mean(e > 2 * std)))
    assert "over-confident" in r.output
    r = CliRunner().invoke(evaluate_cmd, ["--test", str(test)])
    assert r.exit_code != 0 and "--train" in str(r.exception or r.output)


def test_method_without_std_has_no_over_confidence():
    ds = load_dataset(MODELS / "taught" / "right_pose0_rho0.6.csv")
    from earphone_plugins.learning.evaluate import evaluate

    ev = evaluate(ds, [ds], ["svr"], {"svr": method("svr").params()})
    assert np.isnan(ev.methods["svr"]["overconfident_frac"][0])


def test_std_calibration_widens_the_std_to_hold_on_left_out_files():
    files = [load_dataset(f) for f in sorted((MODELS / "taught").glob("left_pose*_rho0.[39].csv"))]
    ds = load_datasets([f.path for f in files])
    p = method("contact_gpr").params(z_min_mm=40.0, z_max_mm=80.0)
    raw = train("contact_gpr", ds, p)
    fitted = train("contact_gpr", ds, p)
    cal = calibrate_std("contact_gpr", ds, p, fitted)
    scale = cal["std_scale"]
    assert scale >= 1.0 and cal["n_files"] == len(files)
    W = np.vstack([f.wrench for f in files])
    th0, sd0 = predictor(raw).predict(W)
    th1, sd1 = predictor(fitted).predict(W)
    np.testing.assert_array_equal(th0, th1)
    np.testing.assert_allclose(sd1, np.minimum(sd0 * scale, 180.0))
    # on each left-out file, with the calibrated scale, at most 1 - quantile of the errors exceed 2·std
    z = []
    for i, held in enumerate(files):
        rest = load_datasets([f.path for j, f in enumerate(files) if j != i])
        th, sd = predictor(train("contact_gpr", rest, p)).predict(held.wrench)
        z.append(err_deg(th, held.theta_deg) / (2 * sd * scale))
    assert float(np.mean(np.concatenate(z) > 1.0 + 1e-9)) <= 1 - CALIBRATION_QUANTILE + 1e-9
    with pytest.raises(UserInputError, match="at least two"):
        calibrate_std("contact_gpr", files[0], p, train("contact_gpr", files[0], p))
