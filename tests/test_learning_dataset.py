"""Taught datasets: a malformed file fails with exit 2 naming the file, row (line) and column;
nothing is written; a good file round-trips with its extra columns and sidecar."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner

from earphone_plugins.learning.dataset import COLUMNS, dataset_csv, load_dataset, write_dataset
from pipeline_core.cli import cli
from pipeline_core.errors import UserInputError

HEADER = ",".join(COLUMNS)
GOOD = [
    "2.0,0.1,-5.0,0.0001,-0.025,0.0004,0.0",
    "2.0,0.3,-5.0,0.0022,-0.025,0.0001,8.0",
    "1.8,0.5,-5.1,0.0062,-0.024,0.0004,16.0",
    "1.8,0.8,-5.0,0.0115,-0.023,0.0001,24.0",
]


def _write(tmp_path, lines, name="data.csv"):
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n")
    return p


def _bad(line_no: int, col: str, new: str):
    rows = list(GOOD)
    cells = rows[line_no - 2].split(",")
    cells[COLUMNS.index(col)] = new
    rows[line_no - 2] = ",".join(cells)
    return [HEADER, *rows]


CASES = {
    # name: (lines, expected line, expected column (1-based) or None, expected field, words in message)
    "nan": (_bad(3, "fy", "nan"), 3, 2, "fy", "not finite"),
    "inf": (_bad(4, "tz", "inf"), 4, 6, "tz", "not finite"),
    "text": (_bad(2, "fz", "abc"), 2, 3, "fz", "not a number"),
    "force_in_mN": (_bad(5, "fx", "2000.0"), 5, 1, "fx", "wrong unit"),
    "torque_in_Nmm": (_bad(3, "ty", "-25.0"), 3, 5, "ty", "wrong unit"),
    "theta_not_degrees": (_bad(4, "theta_deg", "900"), 4, 7, "theta_deg", "not an angle in degrees"),
    "short_row": ([HEADER, GOOD[0], "1.0,2.0,3.0", *GOOD[1:]], 3, 1, "", "fields"),
    "missing_column": ([",".join(c for c in COLUMNS if c != "tx"), *[",".join(r.split(",")[:3] + r.split(",")[4:])
                                                                    for r in GOOD]], 1, 1, "", "missing column(s) tx"),
    "no_header": (GOOD, 1, 1, "", "header row is missing"),
    "wrong_header": (["Fx,Fy,Fz,Mx,My,Mz,theta", *GOOD], 1, 1, "", "missing column(s) tx, ty, tz, theta_deg"),
    "duplicate_column": ([HEADER + ",fx", *[r + ",1" for r in GOOD]], 1, 1, "", "appear twice"),
    "too_few_rows": ([HEADER, GOOD[0]], None, 1, "", "at least 3"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_malformed_dataset_names_row_and_column(tmp_path, case):
    lines, line, col, field, words = CASES[case]
    path = _write(tmp_path, lines)
    with pytest.raises(UserInputError) as ei:
        load_dataset(path)
    assert ei.value.exit_code == 2
    issue = ei.value.issues[0]
    assert issue.path == str(path)
    if line is not None:
        assert issue.line == line, str(issue)
    assert issue.col == col and issue.field == field, str(issue)
    assert words in issue.message, str(issue)


@pytest.mark.parametrize("case", ["nan", "torque_in_Nmm", "short_row", "wrong_header"])
def test_malformed_dataset_exits_2_through_the_cli(tmp_path, case):
    lines, line, col, field, words = CASES[case]
    path = _write(tmp_path, lines)
    out = tmp_path / "m.npz"
    r = CliRunner().invoke(cli, ["train", "--data", str(path), "--method", "svr", "--out", str(out)])
    assert r.exit_code == 2 and not out.exists()
    assert f"{path}:{line}:{col}:" in r.output and words in r.output and "Traceback" not in r.output


def test_radians_column_is_rejected_with_its_column(tmp_path):
    rows = [HEADER] + [f"1.0,0.1,-5.0,0.001,-0.02,0.0,{t:.4f}" for t in np.linspace(0, 6.2, 10)]
    path = _write(tmp_path, rows)
    with pytest.raises(UserInputError) as ei:
        load_dataset(path)
    issue = ei.value.issues[0]
    assert issue.field == "theta_deg" and issue.col == 7 and issue.line == 11 and "radians" in issue.message


def test_every_problem_is_reported_at_once(tmp_path):
    rows = _bad(2, "fx", "nan")
    rows[3] = rows[3].replace("-5.1", "x")
    with pytest.raises(UserInputError) as ei:
        load_dataset(_write(tmp_path, rows))
    assert [(i.line, i.field) for i in ei.value.issues] == [(2, "fx"), (4, "fz")]


def test_train_cli_exits_2_names_the_cell_and_writes_nothing(tmp_path):
    data = _write(tmp_path, _bad(3, "fy", "nan"))
    out = tmp_path / "model.npz"
    r = CliRunner().invoke(cli, ["train", "--data", str(data), "--method", "gpr", "--out", str(out)])
    assert r.exit_code == 2
    assert f"{data}:3:2: fy: not finite" in r.output
    assert "Traceback" not in r.output
    assert not out.exists()


def test_roundtrip_with_extra_columns_and_sidecar(tmp_path):
    rng = np.random.default_rng(0)
    W = rng.normal(size=(5, 6)) * [1, 1, 1, 0.01, 0.01, 0.01]
    theta = np.array([0.0, 90.0, 180.5, 270.25, 359.0])
    path = tmp_path / "taught.csv"
    write_dataset(path, W, theta, {"pose": [0] * 5, "point": list(range(5))}, {"variant": "default", "pose": 0})
    ds = load_dataset(path)
    np.testing.assert_allclose(ds.wrench, W, atol=1e-6)
    np.testing.assert_allclose(ds.theta_deg, theta, atol=1e-4)
    assert ds.extra["point"] == ["0", "1", "2", "3", "4"]
    assert ds.sidecar == {"variant": "default", "pose": 0}
    assert dataset_csv(W, theta).splitlines()[0] == ",".join(COLUMNS)
