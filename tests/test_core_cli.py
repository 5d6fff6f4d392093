"""The `pipeline` CLI as a user meets it: exit codes, messages without tracebacks, plugin listing,
schema, and the core importing without any heavy library."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PIPELINE = [sys.executable, "-m", "pipeline_core.cli"]
HEAVY = ["mujoco", "open3d", "rtde_control", "rtde_receive", "pymodbus", "sklearn", "matplotlib", "scipy", "gi"]


def cli(*args, cwd=None, env=None):
    return subprocess.run([*PIPELINE, *args], capture_output=True, text=True, cwd=cwd or ROOT,
                          env={**os.environ, **(env or {})}, timeout=120)


def test_plugins_lists_builtin_and_example_with_provider():
    r = cli("plugins", "--json")
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout)
    knn = [x for x in rows if x["name"] == "knn_theta"]
    assert knn and knn[0]["kind"] == "regressor" and "earphone-cell-knn 0.1.0" in knn[0]["provider"]
    builtin = [x for x in rows if "earphone-cell 0.1.0" in x["provider"]]
    assert builtin, "no built-in plugin registered through the entry-point group"


def test_autoload_switch_disables_entry_points():
    r = cli("plugins", "--json", env={"EARPHONE_CELL_DISABLE_PLUGIN_AUTOLOAD": "1"})
    assert r.returncode == 0 and json.loads(r.stdout) == []
    # knn registers a theta method, a hook of the learning plugin: alone it adds nothing (optionalhook)
    r = cli("plugins", "--json", env={"EARPHONE_CELL_DISABLE_PLUGIN_AUTOLOAD": "1", "EARPHONE_CELL_PLUGINS": "knn"})
    assert r.returncode == 0 and json.loads(r.stdout) == [], r.stderr
    r = cli("plugins", "--json",
            env={"EARPHONE_CELL_DISABLE_PLUGIN_AUTOLOAD": "1", "EARPHONE_CELL_PLUGINS": "knn,learning"})
    names = sorted(x["name"] for x in json.loads(r.stdout))
    assert names == ["adaboost_gpr", "adaboost_gpr_resample", "adaboost_gpr_weighting", "contact_gpr", "gpr", "gpr_cv",
                     "gpr_cv_raw", "knn_theta", "svr", "svr_cv", "svr_cv_raw"]


def test_example_recipe_runs_through_the_entry_point(tmp_path):
    r = cli("run", "examples/earphone-cell-knn/recipes/knn_only.yaml", "--out", str(tmp_path / "run"))
    assert r.returncode == 0, r.stdout + r.stderr
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    assert report["success"] is True and report["extra"]["theta_model"]["n_train"] == 45
    assert report["stages"][0]["plugin"] == "knn_theta"


def test_invalid_recipe_exit_2_no_traceback_nothing_written(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("schema_version: 3\nname: x\nstages:\n  - kind: regressor\n    plugin: knn_theta\n"
                   "    params: {data: t.csv, kk: 3}\n")
    out = tmp_path / "run"
    r = cli("run", str(bad), "--out", str(out))
    assert r.returncode == 2
    assert f"{bad}:6:27: stages.0.params.kk: unknown key 'kk'; did you mean 'k'?" in r.stderr
    assert "Traceback" not in r.stderr + r.stdout
    assert not out.exists()


def test_bad_data_file_exit_2_names_row_and_column(tmp_path):
    (tmp_path / "t.csv").write_text("fx,fy,fz,tx,ty,tz,theta_deg\n1,2,3,4,5,6,7\n1,2,nan,4,5,6,7\n")
    r_ = tmp_path / "r.yaml"
    r_.write_text("schema_version: 3\nname: x\nstages:\n"
                  "  - {kind: regressor, plugin: knn_theta, params: {data: t.csv}}\n")
    r = cli("run", str(r_), "--out", str(tmp_path / "o"))
    assert r.returncode == 2, r.stdout + r.stderr
    assert f"{tmp_path / 't.csv'}:3:3: fz: not finite: 'nan'" in r.stderr
    assert "Traceback" not in r.stderr


def test_validate_reports_all_files_and_bad_cli_argument(tmp_path):
    a = tmp_path / "a.yaml"
    a.write_text("schema_version: 3\nname: a\nstages: []\n")
    b = tmp_path / "b.yaml"
    b.write_text("schema_version: 3\nname: b\nstages:\n  - {kind: regressor, plugin: knnn_theta}\n")
    r = cli("validate", str(a), str(b))
    assert r.returncode == 2
    assert f"{a}:3:9: stages:" in r.stderr
    assert f"{b}:4:31: stages.0.plugin: unknown regressor stage 'knnn_theta'" in r.stderr
    r = cli("run", str(a), "--seed", "many")
    assert r.returncode == 2 and "Traceback" not in r.stderr and "many" in r.stderr


def test_schema_includes_plugin_parameters():
    r = cli("schema")
    assert r.returncode == 0
    schema = json.loads(r.stdout)
    alts = schema["properties"]["stages"]["items"]["anyOf"]
    knn = [a for a in alts if a["properties"]["plugin"].get("const") == "knn_theta"]
    assert knn and "k" in knn[0]["properties"]["params"]["properties"]


def test_docs_recipe_reference_is_generated_and_current(tmp_path):
    out = tmp_path / "recipes.md"
    assert cli("schema", "--markdown", str(out)).returncode == 0
    assert (ROOT / "docs" / "recipes.md").read_text() == out.read_text(), \
        "docs/recipes.md is stale: run `pipeline schema --markdown docs/recipes.md`"


def test_every_shipped_recipe_validates():
    recipes = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "recipes").rglob("*.yaml"))
    recipes += sorted(str(p.relative_to(ROOT)) for p in (ROOT / "examples").rglob("recipes/*.yaml"))
    assert recipes
    r = cli("validate", *recipes)
    assert r.returncode == 0, r.stderr


BLOCKER = textwrap.dedent(f"""
    import sys, importlib.abc
    HEAVY = {HEAVY!r}
    class Block(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split('.')[0] in HEAVY:
                raise ImportError(f'blocked heavy import: {{name}}')
    sys.meta_path.insert(0, Block())
""")


def test_core_and_plugin_registration_import_without_heavy_libraries():
    code = BLOCKER + textwrap.dedent("""
        import pkgutil, importlib, pipeline_core
        for m in pkgutil.walk_packages(pipeline_core.__path__, 'pipeline_core.'):
            importlib.import_module(m.name)
        from pipeline_core.plugins import load_plugins
        plugins = load_plugins()   # every plugin's registration module must be light
        print(len(plugins.registry.stages) + len(plugins.registry.backends))
        print(sorted(k for k in sys.modules if k.split('.')[0] in HEAVY))
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    n, mods = r.stdout.strip().splitlines()
    assert int(n) > 0 and mods == "[]"


@pytest.mark.parametrize("args", [["--help"], ["run", "--help"], ["plugins"]])
def test_cli_works_without_heavy_libraries(args):
    code = BLOCKER + f"import sys; from pipeline_core.cli import main; sys.argv=['pipeline', *{args!r}]; main()"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
