"""Issue 17: active teaching — `pipeline select` on a recorded pool, the point-contact screen, and the
outlier sweep command."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from learning_helpers import installed

from earphone_plugins.learning.active import point_contact_screen, select
from earphone_plugins.learning.contact_model import DEFAULT_POSES, generate
from earphone_plugins.learning.dataset import load_dataset, write_dataset
from pipeline_core.cli import cli
from pipeline_core.variant import Variant

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def pool(tmp_path_factory):
    g = generate(Variant(), DEFAULT_POSES[0], n_points=45, spacing_deg=8.0, seed=6)
    path = tmp_path_factory.mktemp("pool") / "pool.csv"
    write_dataset(path, g["wrench"], g["theta_deg"], {"point": list(range(45)), "contact": g["kind"]})
    return path, g


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def rows_of(path):
    with open(path, newline="") as f:
        return list(csv.reader(f))


@pytest.mark.parametrize("criterion", ["std", "variance", "random"])
def test_select_is_deterministic_with_a_seed_and_returns_k_distinct_pool_rows(tmp_path, pool, criterion):
    path, _ = pool
    outs = []
    for name, seed in (("a", 4), ("b", 4), ("c", 5)):
        out = tmp_path / f"{name}.csv"
        r = run("select", "--pool", path, "--k", 12, "--out", out, "--seed", seed, "--criterion", criterion,
                "--method", "gpr")
        assert r.exit_code == 0, r.output
        outs.append(out)
    a, b, c = (rows_of(o) for o in outs)
    assert a == b, "same seed, same rows"
    assert a != c or criterion != "random", "another seed draws other rows"
    pool_rows = rows_of(path)
    assert a[0] == pool_rows[0]  # same columns
    body = [tuple(r) for r in a[1:]]
    assert len(body) == 12 and len(set(body)) == 12  # K distinct rows ...
    assert set(body) <= {tuple(r) for r in pool_rows[1:]}  # ... of the pool, as written there
    side = json.loads(outs[0].with_suffix(".json").read_text())
    assert sorted(side["order_chosen"]) == side["rows"] and len(set(side["rows"])) == 12
    assert len(load_dataset(outs[0])) == 12  # trains as any taught CSV


def test_select_rejects_k_larger_than_the_pool(tmp_path, pool):
    path, _ = pool
    out = tmp_path / "x.csv"
    r = run("select", "--pool", path, "--k", 46, "--out", out)
    assert r.exit_code == 2 and "45" in r.output and "--k" in r.output
    assert not out.exists() and not out.with_suffix(".json").exists()  # nothing written
    assert run("select", "--pool", path, "--k", 0, "--out", out).exit_code == 2
    assert run("select", "--pool", tmp_path / "missing.csv", "--k", 3, "--out", out).exit_code == 2
    r = run("select", "--pool", path, "--k", 3, "--out", out, "--method", "gpz")
    assert r.exit_code == 2 and "did you mean 'gpr'" in r.output


def test_the_screen_flags_the_outliers_of_the_pool(pool):
    _, g = pool
    ok, info = point_contact_screen(g["wrench"])
    kinds = np.array(g["kind"])
    outliers = np.isin(kinds, ["line", "interference"])
    assert outliers.sum() >= 3, "the pool must hold the paper's outliers"
    assert np.mean(~ok[outliers]) >= 0.75  # most outliers are flagged
    assert np.mean(~ok[~outliers]) <= 0.1  # few point contacts are
    assert info["z_c_mm"] == pytest.approx(2.0, abs=1.0)  # the model's sensor-to-rim distance, found label-free
    chosen = select(g["wrench"], 15, seed=0, criterion="variance", label=g["theta_deg"])
    assert not set(chosen) & set(info["flagged"])


def test_select_never_reads_the_label_of_a_candidate(pool):
    _, g = pool
    asked = []

    def label(i):
        asked.append(i)
        return float(g["theta_deg"][i])

    chosen = select(g["wrench"], 10, seed=1, criterion="std", method="gpr", label=label, methods=installed())
    assert asked == chosen  # a label is read only once its row is chosen, in that order


def test_outlier_sweep_writes_scores_and_a_plot(tmp_path):
    js, png = tmp_path / "s.json", tmp_path / "s.png"
    r = run("outlier-sweep", ROOT / "recipes" / "table3.yaml", "--rates", "0,0.3", "--repeats", 1,
            "--methods", "gpr,contact_gpr", "--kinds", "non_point", "--json", js, "--plot", png)
    assert r.exit_code == 0, r.output
    res = json.loads(js.read_text())
    assert res["rates"] == [0.0, 0.3] and set(res["rmse"]["non_point"]) == {"gpr", "contact_gpr"}
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert run("outlier-sweep", ROOT / "recipes" / "table3.yaml", "--rates", "0,2").exit_code == 2
    assert run("outlier-sweep", ROOT / "recipes" / "table3.yaml", "--kinds", "dust").exit_code == 2


def _press(phi, k, pose=DEFAULT_POSES[0]):
    """The analytic contact model as the cell: the contact taught at φ (press k seeds its noise and outliers)."""
    g = generate(Variant(), pose, n_points=1, spacing_deg=1.0, start_deg=phi, seed=1000 + k)
    return g["wrench"][0], float(g["theta_deg"][0]), g["kind"][0]


def test_active_plan_spreads_then_follows_the_std_and_drops_outliers():
    from earphone_plugins.learning.active_teach import MIN_CHECK, ActivePlan

    plan = ActivePlan(8.0, 0.0, method=installed()["gpr"], seed=0)
    assert plan.next_phi() == plan.next_phi() == 0.0  # asking does not advance
    pressed = []
    for k in range(15):
        phi = plan.next_phi()
        w, th, _ = _press(phi, k)
        plan.record(phi, w, th)
        pressed.append(phi)
    assert pressed[:3] == [0.0, 120.0, 240.0]  # spread evenly first
    assert len(set(plan.phi)) == len(plan.phi)  # each point kept once
    assert len(plan.phi) + len(plan.rejected) == 15  # every press either kept or listed as dropped
    assert all(s["std_deg"] > 0 for s in plan.scores)
    # a wrench that is no point contact (an interference) is dropped and its point taught again
    bad = DEFAULT_POSES[0].model_copy(update={"p_interference": 1.0, "p_line": 0.0})
    assert len(plan.W) >= MIN_CHECK
    phi = plan.next_phi()
    w, th, kind = _press(phi, 99, bad)
    assert kind == "interference"
    if not plan.record(phi, w, th):  # the screen may pass a weak interference; a strong one it drops
        assert plan.rejected[-1]["action"] == "taught again" and plan.next_phi() == phi
        w2, th2, _ = _press(phi, 100)
        assert plan.record(phi, w2, th2)  # the second press is a point contact
    big = w.copy()
    big[3:] += 0.02  # 20 mN·m more torque: the contact point far off the rim
    phi2 = plan.next_phi()
    assert not plan.record(phi2, big, th)
    assert plan.next_phi() == phi2  # retried once ...
    assert not plan.record(phi2, big, th)
    assert plan.rejected[-1]["action"] == "given up" and plan.next_phi() != phi2  # ... then given up


def test_teach_active_on_the_sim_cell(tmp_path):
    """`pipeline teach --active` presses the points its plan chooses, drops the flagged presses and says so."""
    out = tmp_path / "act.csv"
    r = run("teach", ROOT / "recipes" / "table3_sim.yaml", "--out", out, "--pose", 0, "--active",
            "--teach", "n_points=13", "--teach", "non_point_prob=0.1", "--teach", "interference_prob=0.1",
            "--teach", "seed=3")
    assert r.exit_code == 0, r.output
    ds = load_dataset(out)
    side = json.loads(out.with_suffix(".json").read_text())
    act = side["active"]
    phis = [float(x) for x in ds.extra["phi_deg"]]
    assert phis == pytest.approx(act["order_phi_deg"], abs=0.05)  # the rows are the plan's, in its order
    assert len(set(phis)) == len(phis) and len(ds) + len(act["rejected"]) == 13  # every press counted once
    assert set(phis[:2]) <= {0.0, 120.0, 240.0}
    assert all(r_["action"] in ("taught again", "given up") for r_ in act["rejected"])
    assert act["rejected"], "seed 3 presses mis-tilted points that the check drops"
    assert all(k != "off_point" for k in ds.extra["contact"][3:])  # dropped and taught again as point contacts
