"""Hostile teaching data and model files: bounded reads, exit 2 naming file, line and limit, no
traceback, nothing written; GP training bounded by max_rows, prediction batched (issue 19, item 3)."""

from __future__ import annotations

import io
import json
import zipfile

import numpy as np
import pytest
from hostile_helpers import ROOT, assert_refused, baseline_mb, run_limited
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline_core.errors import UserInputError

HEADER = "fx,fy,fz,tx,ty,tz,theta_deg\n"
GOOD = ROOT / "recipes" / "models" / "taught" / "left_pose0_rho0.3.csv"


def good_rows(n: int, seed: int = 0) -> str:
    rng = np.random.default_rng(seed)
    w = rng.normal(0, [2, 2, 5, 0.01, 0.01, 0.001], size=(n, 6))
    th = rng.uniform(0, 360, n)
    return "".join(",".join(f"{x:.6f}" for x in (*r, t)) + "\n" for r, t in zip(w, th))


def train(tmp_path, csv_path, *extra, env=None, method="gpr", as_mb=2048):
    out = tmp_path / "model.npz"
    r = run_limited(["train", "--data", str(csv_path), "--method", method, "--out", str(out), *extra],
                    env=env, as_mb=as_mb, timeout=120)
    return r, out


def test_long_line_is_refused_at_its_line(tmp_path):
    f = tmp_path / "long.csv"
    f.write_text(HEADER + good_rows(3) + "1," * 20_000 + "\n")
    r, out = train(tmp_path, f, env={"EARPHONE_CELL_LIMIT_CSV_LINE_BYTES": "1000"})
    assert_refused(r, f"{f}:5:1:", "line 5 is longer than 1000 characters", "limit csv_line_bytes = 1000",
                   peak_mb=300)
    assert not out.exists()


def test_csv_field_over_csvs_own_limit_is_no_traceback(tmp_path):
    f = tmp_path / "field.csv"  # one field of 200 kB: over the csv module's own 128 kB field limit
    f.write_text(HEADER + good_rows(3) + '"' + "x" * 200_000 + '",1,2,3,4,5,6\n')
    r, out = train(tmp_path, f, env={"EARPHONE_CELL_LIMIT_CSV_LINE_BYTES": "1000000"})
    assert_refused(r, f"{f}:5:1:")
    assert not out.exists()


def test_many_nan_rows_stop_early_in_bounded_memory(tmp_path):
    f = tmp_path / "nan.csv"
    f.write_text(HEADER + "nan,0,0,0,0,0,0\n" * 20_000)
    r, out = train(tmp_path, f, env={"EARPHONE_CELL_LIMIT_CSV_ISSUES": "10"})
    assert_refused(r, f"{f}:2:1: fx: not finite", "stopped reading after 10 problems", "limit csv_issues = 10",
                   peak_mb=300)
    assert r.stderr.count("not finite") == 10 and not out.exists()


def test_too_many_rows_and_columns(tmp_path):
    f = tmp_path / "rows.csv"
    f.write_text(HEADER + good_rows(60))
    r, out = train(tmp_path, f, env={"EARPHONE_CELL_LIMIT_CSV_ROWS": "50"})
    assert_refused(r, f"{f}:52:1:", "more than 50 data rows", "limit csv_rows = 50")
    wide = tmp_path / "wide.csv"
    wide.write_text(HEADER.strip() + "".join(f",c{i}" for i in range(300)) + "\n")
    r, out = train(tmp_path, wide)
    assert_refused(r, f"{wide}:1:1:", "the header has 307 columns", "limit csv_columns = 64")
    assert not out.exists()
    big = tmp_path / "big.csv"
    big.write_text(HEADER + good_rows(100))
    r, out = train(tmp_path, big, env={"EARPHONE_CELL_LIMIT_CSV_BYTES": "1000"})
    assert_refused(r, str(big), "limit csv_bytes = 1000 bytes")


def test_gp_training_refuses_or_subsamples_past_max_rows(tmp_path):
    f = tmp_path / "many.csv"
    f.write_text(HEADER + good_rows(400))
    r, out = train(tmp_path, f, env={"EARPHONE_CELL_LIMIT_GP_TRAIN_ROWS": "100"}, as_mb=3072)
    assert_refused(r, "--param: max_rows:", "400 training rows exceed max_rows = 100",
                   "over_max_rows=subsample", peak_mb=400)
    assert not out.exists()
    r, out = train(tmp_path, f, "--param", "max_rows=100", "--param", "over_max_rows=subsample", as_mb=3072)
    assert r.returncode == 0, r.stderr
    from earphone_plugins.learning.methods import load_predictor

    pred = load_predictor(out, "gpr")
    assert pred.meta["info"]["subsampled"] == {"rows": 400, "kept": 100, "seed": 0}
    assert len(pred.a["X"]) == 100


def test_prediction_is_batched_and_equal(monkeypatch):
    from earphone_plugins.learning.dataset import load_dataset
    from earphone_plugins.learning.methods import predictor
    from earphone_plugins.learning.methods import train as fit

    ds = load_dataset(GOOD)
    rng = np.random.default_rng(1)
    Q = ds.wrench[rng.integers(0, len(ds), 500)] * rng.uniform(0.9, 1.1, (500, 6))
    for name in ("svr", "gpr", "adaboost_gpr", "contact_gpr"):
        pred = predictor(fit(name, ds))
        whole = pred.predict(Q)
        monkeypatch.setenv("EARPHONE_CELL_LIMIT_PREDICT_BATCH_BYTES", "20000")  # a few rows per batch
        batched = pred.predict(Q)
        monkeypatch.delenv("EARPHONE_CELL_LIMIT_PREDICT_BATCH_BYTES")
        np.testing.assert_allclose(batched[0], whole[0], atol=1e-9)
        np.testing.assert_allclose(batched[1], whole[1], atol=1e-9)


def test_evaluate_many_test_rows_in_bounded_memory(tmp_path):
    test = tmp_path / "test.csv"
    test.write_text(HEADER + good_rows(20_000, seed=3))
    r = run_limited(["evaluate", "--train", str(GOOD), "--test", str(test), "--methods", "gpr"],
                    env={"EARPHONE_CELL_LIMIT_PREDICT_BATCH_BYTES": str(8 << 20)}, as_mb=3072, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.peak_mb < baseline_mb() + 700, (r.peak_mb, baseline_mb())


# ------------------------------------------------------------------ model files


def npz_bytes(members: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for k, v in members.items():
            zf.writestr(k, v)
    return buf.getvalue()


def npy_header(shape, dtype="<f8") -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": dtype, "fortran_order": False, "shape": shape})
    return buf.getvalue()


def test_npz_declaring_a_huge_array_is_refused_from_its_header(tmp_path):
    meta = io.BytesIO()
    np.save(meta, np.array(json.dumps({"format": "earphone-cell theta model", "schema_version": 1, "method": "gpr"})))
    body = npy_header((200_000_000,)) + b"\0" * 1_600_000  # 1.6 MB of zeros "holding" 1.6 GB
    model = tmp_path / "forged.npz"
    model.write_bytes(npz_bytes({"meta.npy": meta.getvalue(), "X.npy": body}))
    assert model.stat().st_size < 100_000
    r = run_limited(["evaluate", "--model", str(model), "--test", str(GOOD)], as_mb=1024)
    assert_refused(r, str(model), "X: ", "declares shape (200000000,) (1600000000 bytes)",
                   "limit model_array_bytes", peak_mb=400)  # 1.6 GB never allocated
    from earphone_plugins.learning.methods import load_predictor

    with pytest.raises(UserInputError, match="limit model_array_bytes"):
        load_predictor(model, "gpr")


def test_npz_torn_or_oddly_named_members_are_refused(tmp_path, monkeypatch):
    meta = io.BytesIO()
    np.save(meta, np.array("{}"))
    from earphone_plugins.learning.methods import load_predictor

    cases = {
        "torn": {"meta.npy": meta.getvalue(), "X.npy": npy_header((10, 6)) + b"\0" * 80},
        "path": {"meta.npy": meta.getvalue(), "../x.npy": npy_header((1,)) + b"\0" * 8},
        "int": {"meta.npy": meta.getvalue(), "X.npy": npy_header((1,), "<i8") + b"\0" * 8},
        "nohdr": {"meta.npy": meta.getvalue(), "X.npy": b"garbage"},
    }
    msgs = {"torn": "torn or forged", "path": "is not an array", "int": "expected floating point",
            "nohdr": "no valid .npy header"}
    for name, members in cases.items():
        f = tmp_path / f"{name}.npz"
        f.write_bytes(npz_bytes(members))
        with pytest.raises(UserInputError, match=msgs[name]):
            load_predictor(f, "gpr")
    monkeypatch.setenv("EARPHONE_CELL_LIMIT_MODEL_MEMBERS", "1")
    with pytest.raises(UserInputError, match="limit model_members = 1"):
        load_predictor(ROOT / "recipes" / "models" / "table3_gpr.npz", "gpr")


# ------------------------------------------------------------------ property: the CSV reader never crashes

CELLS = st.sampled_from(["0", "1.5", "-2e-3", "nan", "inf", "", " ", "x", '"', '""', "1,2", "\x00", "1e999",
                         "theta_deg", "fx", "\r", "\u00e9", "9" * 400])


@settings(max_examples=120, derandomize=True, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.lists(st.lists(CELLS, max_size=9).map(",".join), max_size=8))
def test_dataset_reader_returns_data_or_user_error(tmp_path_factory, rows):
    from earphone_plugins.learning.dataset import load_dataset

    f = tmp_path_factory.mktemp("csv") / "d.csv"
    text = (HEADER if rows and rows[0] != "x" else "") + "\n".join(rows)
    f.write_text(text, encoding="utf-8")
    try:
        ds = load_dataset(f)
    except UserInputError as exc:
        assert all(i.path == str(f) or i.path.startswith("EARPHONE") for i in exc.issues)
    else:
        assert ds.wrench.shape == (len(ds), 6) and np.all(np.isfinite(ds.wrench))


def test_npz_with_shapes_that_do_not_fit_is_refused(tmp_path):
    from earphone_plugins.learning.methods import load_predictor
    from earphone_plugins.learning.modelio import load_model, save_model

    meta, arrays = load_model(ROOT / "recipes" / "models" / "table3_gpr.npz")
    arrays["L"] = arrays["L"][:10, :10]
    f = tmp_path / "forged.npz"
    save_model(f, "gpr", arrays, {k: v for k, v in meta.items() if k not in ("format", "schema_version", "method")})
    with pytest.raises(UserInputError, match=r"L has shape \(10, 10\), expected \(45, 45\)"):
        load_predictor(f, "gpr")


def _forge(tmp_path, model: str, change) -> tuple[str, object]:
    from earphone_plugins.learning.modelio import load_model, save_model

    meta, arrays = load_model(ROOT / "recipes" / "models" / model)
    change(arrays)
    f = tmp_path / f"forged_{model}"
    save_model(f, meta["method"], arrays,
               {k: v for k, v in meta.items() if k not in ("format", "schema_version", "method")})
    return str(f), meta["method"]


def _set(name, index, value):
    def change(arrays):
        a = np.array(arrays[name], dtype=float)
        a[index] = value
        arrays[name] = a
    return change


@pytest.mark.parametrize("model, change, match", [
    ("table3_gpr.npz", _set("alpha", (3, 1), np.nan), r": alpha: alpha\[3, 1\] = nan is not finite"),
    ("table3_gpr.npz", _set("alpha", (0, 0), 1e300), r"alpha\[0, 0\] = 1e\+300 exceeds 1e\+09"),
    ("table3_gpr.npz", _set("x_scale", 2, 0.0), r"x_scale\[2\] = 0.0 must be > 0"),
    ("table3_gpr.npz", _set("length", (), np.nan), r": length: length = nan is not finite"),
    ("table3_gpr.npz", _set("L", (4, 4), 0.0), r"L\[4\] = 0.0 on the diagonal must be > 0"),
    ("table3_svr.npz", _set("gamma", (), -1.0), r"gamma = -1.0 must be > 0"),
    ("table3_adaboost_gpr.npz", _set("A", (1, 2, 0), np.inf), r"A\[1, 2, 0\] = inf is not finite"),
    ("table3_contact_gpr.npz", _set("radius_mad", (), 0.0), r"radius_mad = 0.0 must be > 0"),
    ("table3_contact_gpr.npz", _set("noise", (), -0.5), r"noise = -0.5 must be >= 0"),
])
def test_npz_with_values_that_mean_nothing_is_refused_by_field(tmp_path, model, change, match):
    from earphone_plugins.learning.methods import load_predictor

    f, name = _forge(tmp_path, model, change)
    with pytest.raises(UserInputError, match=match) as info:
        load_predictor(f, name)
    assert f in str(info.value) and "retrain with `pipeline train`" in str(info.value)


def test_cli_refuses_a_nan_length_scale_without_traceback(tmp_path):
    f, _ = _forge(tmp_path, "table3_gpr.npz", _set("length", (), np.nan))
    test_csv = tmp_path / "test.csv"
    test_csv.write_text(good_rows(20))
    r = run_limited(["evaluate", "--model", f, "--test", str(test_csv)])
    assert_refused(r, f, "length = nan is not finite")
