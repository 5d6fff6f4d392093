"""The line end to end in the sim (issue 14): recipes/line.yaml through the real Modbus handshakes, the
laser, the matcher, θ prediction, both housings of every brace and the conveyor; a brace with one housing
missing fails that assembly with a clear reason and the line goes on or stops as the recipe says."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import pytest

from pipeline_core.engine import Engine
from pipeline_core.errors import EXIT_FAILED, EXIT_OK
from pipeline_core.plugins import get_plugins
from pipeline_core.recipe import load_recipe

pytest.importorskip("mujoco")
pytest.importorskip("open3d")

ROOT = Path(__file__).resolve().parent.parent
LINE = ROOT / "recipes" / "line.yaml"


def _run(tmp_path: Path, overrides: list[str]) -> tuple[int, dict]:
    plugins = get_plugins()
    loaded = load_recipe(LINE, plugins.registry, overrides)
    return Engine(loaded, plugins, tmp_path / "out").run()


def test_a_three_brace_line_seats_six_horns(tmp_path):
    code, report = _run(tmp_path, ["line.braces=3", "line.exchange_s=0.5"])
    assert code == EXIT_OK, report["failure"]
    line = report["line"]
    assert (line["braces"], line["assemblies"], line["seated"]) == (3, 6, 6)
    assert [c["brace"] for c in report["cycles"]] == [0, 1, 2]
    # every brace: its own job through the handshakes, both sides, each horn seated by its side's rule
    jobs = [c["extra"]["scan"]["job"] for c in report["cycles"]]
    assert len(set(jobs)) == 3 and 0 not in jobs
    for c in report["cycles"]:
        recs = c["extra"]["assemblies"]
        assert sorted(r["side"] for r in recs) == ["left", "right"]
        assert all(r["success"] and r["seated_s"] > r["pick_start_s"] for r in recs)
        assert c["extra"]["line"]["result_reported"]["success"] is True
    # the line's time: the exchanges are in it, so the span covers them; each assembly's own cycle is shorter
    scans = [c["extra"]["scan"]["t_start_s"] for c in report["cycles"]]
    assert scans[1] - scans[0] > 0.5 and scans[2] - scans[1] > 0.5
    assert 0 < max(line["cycle_s"]) < line["takt_s"] * 6
    assert len(line["interval_s"]) == 5 and all(i > 0 for i in line["interval_s"])
    lanes = {e["lane"] for e in line["timeline"]}
    assert lanes == {"conveyor", "scanner", "pc", "robot"}
    assert (tmp_path / "out" / "line_timeline.png").stat().st_size > 10_000
    assert "the line" in (tmp_path / "out" / "report.html").read_text()
    assert json.loads((tmp_path / "out" / "report.json").read_text())["line"]["seated"] == 6


@pytest.mark.parametrize("on_failure", ["continue", "stop"])
def test_a_missing_housing_fails_its_assembly_and_the_line_goes_on_or_stops(tmp_path, on_failure):
    fault = "cell.robot.params.scene.brace_faults=[{brace: 1, missing_housing: left}]"
    code, report = _run(tmp_path, ["line.braces=3", "line.exchange_s=0.2", f"line.on_failure={on_failure}", fault])
    assert code == EXIT_FAILED
    line = report["line"]
    cycles = report["cycles"]
    assert [c["brace"] for c in cycles] == ([0, 1, 2] if on_failure == "continue" else [0, 1])
    assert cycles[0]["success"] is True and cycles[1]["success"] is False
    recs = {r["side"]: r for r in cycles[1]["extra"]["assemblies"]}
    assert recs["right"]["success"] is True  # the other housing of the brace is still assembled
    assert recs["left"]["success"] is False and "left_housing" in recs["left"]["reason"]
    assert not cycles[1]["safety_events"]  # nothing moved towards the empty slot: no protective stop
    [fail] = line["failures"]
    assert fail["brace"] == 1 and fail["side"] == "left"
    assert "--set line.first_brace=1 --set line.braces=1" in fail["replay"]
    assert line["seated"] == (5 if on_failure == "continue" else 3)
    if on_failure == "continue":
        assert cycles[2]["success"] is True
    # the replay command names the same recipe, seed and fault: brace 1 alone fails the same way
    args = shlex.split(fail["replay"])
    sets = [args[i + 1] for i, a in enumerate(args) if a == "--set"]
    assert fault in sets and args[args.index("--seed") + 1] == str(report["seed"])
