"""surface_match inside a recipe run on the simulated cell: report fields, failures, bad params."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import pytest

from pipeline_core.engine import Engine
from pipeline_core.errors import EXIT_FAILED, EXIT_INVALID, EXIT_OK, RecipeError, UserInputError
from pipeline_core.plugins import load_plugins
from pipeline_core.recipe import load_recipe

RECIPES = Path(__file__).resolve().parent.parent / "recipes"
pytest.importorskip("earphone_plugins.sim")


def run(tmp_path, body: str):
    p = tmp_path / "r.yaml"
    p.write_text(f"extends: {RECIPES / 'sim_match.yaml'}\nschema_version: 3\nname: t\n" + textwrap.dedent(body))
    plugins = load_plugins()
    return Engine(load_recipe(p, plugins.registry), plugins, tmp_path / "out").run()


def test_scan_and_match_reports_every_part(tmp_path):
    code, report = run(tmp_path, "")
    assert code == EXIT_OK, report["failure"]
    m = report["extra"]["matches"]
    for label in ("left_housing", "right_housing", "horn"):
        assert m[label]["score"] >= 0.9
        assert 0.0 <= m[label]["ambiguity"] < 0.985 and m[label]["ambiguous"] is False
        assert len(m[label]["T_base_part"]) == 4
    assert -180.0 < m["side_rule"]["gripper_rotation_deg"] <= 180.0
    on_disk = json.loads((tmp_path / "out" / "report.json").read_text())
    assert on_disk["extra"]["matches"]["horn"]["bead_found"] is True


def test_missing_part_fails_the_run_with_the_reason(tmp_path):
    code, report = run(tmp_path, """
        stages:
          - kind: matcher
            name: match
            plugin: surface_match
            params: {roi_base_mm: [0, 1, 0, 1, 0, 1]}
        """)
    assert code == EXIT_FAILED
    assert "surface_match" in report["failure"] and "nothing to match" in report["failure"]


def test_missing_calibration_file_is_bad_input(tmp_path):
    with pytest.raises(UserInputError) as exc:
        run(tmp_path, """
            stages:
              - kind: matcher
                name: match
                plugin: surface_match
                params: {calibration_file: no_such_calib.json}
            """)
    assert exc.value.exit_code == EXIT_INVALID
    assert "no_such_calib.json" in str(exc.value) and "not found" in str(exc.value)
    assert not (tmp_path / "out" / "report.json").exists()  # bad input: nothing written


def test_bad_params_name_the_line(tmp_path):
    with pytest.raises(RecipeError) as exc:
        run(tmp_path, """
            stages:
              - kind: matcher
                name: match
                plugin: surface_match
                params: {min_score: 1.5, required: [left_housing, lid]}
            """)
    text = str(exc.value)
    assert "min_score" in text and "required" in text and "lid" in text
    assert "r.yaml:" in text


TWO_NESTS = """
    cell:
      robot:
        params:
          scene:
            horn_nests_mm: {left: [-16, 20], right: [16, 20]}
            brace_faults: [{brace: 0, missing_housing: left}]
    stages:
      - kind: matcher
        name: match
        plugin: surface_match
        params:
          horn_nests_base_mm: {left: [434, 20], right: [466, 20]}
    """


def test_two_nests_and_an_empty_housing_slot_in_a_recipe(tmp_path):
    """The sim's brace without its left housing: allowed, the run goes on without it and says why; required
    (the default), the stage fails naming it."""
    (tmp_path / "a").mkdir(), (tmp_path / "b").mkdir()
    code, report = run(tmp_path / "a", TWO_NESTS.replace("horn_nests_base_mm:", "optional: [left_housing, "
                                                         "right_housing]\n          horn_nests_base_mm:"))
    assert code == EXIT_OK, report["failure"]
    m = report["extra"]["matches"]
    assert m["absent"] == ["left_housing"] and m["left_housing"]["found"] is False
    assert "no left_housing found" in m["left_housing"]["reason"]
    for label in ("right_housing", "horn_left", "horn_right"):
        assert m[label]["score"] >= 0.9
    assert m["horn_left"]["bead_found"] and m["horn_right"]["nest"] == "right"
    code, report = run(tmp_path / "b", TWO_NESTS)
    assert code == EXIT_FAILED and "no left_housing found" in report["failure"]
