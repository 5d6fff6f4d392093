"""Line mode: the simulated PLC's real Modbus handshakes drive the sim world's conveyor (sim/plc/conveyor.py)."""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np
import pytest
from sim_helpers import make_cell

from earphone_plugins.sim.backends import make_sim_plc
from earphone_plugins.sim.plc.cell import SimPlcLink
from earphone_plugins.sim.plc.conveyor import ConveyorSimPlcLink
from earphone_plugins.sim.plc.params import SimBehaviour, SimPlcParams
from pipeline_core.context import BackendContext
from pipeline_core.recipe import LineBlock
from pipeline_core.variant import Variant

PLC = SimPlcParams(behaviour=SimBehaviour(brace_delay_s=0.0, brace_interval_s=0.0, scan_travel_s=0.01))


def _bctx(stack, line, world=None) -> BackendContext:
    bctx = BackendContext(0, Path("."), Variant(), stack, line=line)
    if world is not None:
        bctx.shared("sim.world", lambda: world)
    return bctx


def test_each_brace_after_the_first_arrives_after_the_exchange_and_the_last_stays():
    world, _, _ = make_cell(seed=3, first_brace=5, scene={"perturb_xy_mm": 0.5})
    with contextlib.ExitStack() as stack:
        link = make_sim_plc(PLC, _bctx(stack, LineBlock(braces=3, exchange_s=0.4, first_brace=5), world))
        stack.callback(link.close)
        assert isinstance(link, ConveyorSimPlcLink)
        jobs = []
        for k in (5, 6, 7):
            t0 = world.time_s
            job = link.wait_for_brace(2.0)
            jobs.append(job)
            assert world.brace_index == k and not world.truth()["exchanging"]
            if k > 5:
                assert world.time_s - t0 == pytest.approx(0.4, abs=world.p.control_period_s + 1e-9)
            link.run_scan_axis(job, 2.0)
            link.report_result(job, True, 0)
            assert world.truth()["exchanging"] == (k < 7)  # the last brace does not leave: the line is done
        assert len(set(jobs)) == 3
        assert [r["job_id"] for r in link.cell.peers["master"].results] == jobs  # the handshakes were real
        replay, _, _ = make_cell(seed=3, first_brace=7, scene={"perturb_xy_mm": 0.5})
        for side, T in world.truth()["T_base_housing_mm"].items():
            np.testing.assert_allclose(T, replay.truth()["T_base_housing_mm"][side], atol=1e-9)


def test_without_a_line_or_a_world_the_handshakes_run_alone():
    with contextlib.ExitStack() as stack:
        plain = make_sim_plc(PLC, _bctx(stack, None))
        stack.callback(plain.close)
        assert type(plain) is SimPlcLink
        alone = make_sim_plc(PLC, _bctx(stack, LineBlock(braces=2, exchange_s=0.1)))
        stack.callback(alone.close)
        for _ in range(2):
            job = alone.wait_for_brace(2.0)
            alone.report_result(job, True, 0)
        assert len(alone.cell.peers["master"].results) == 2


def test_a_line_run_exchanges_braces_and_a_missing_housing_fails_only_its_brace(tmp_path):
    """recipes/left_housing.yaml as a three-brace line: brace 1 has no left housing (brace_faults)."""
    from pipeline_core.engine import Engine
    from pipeline_core.plugins import load_plugins
    from pipeline_core.recipe import load_recipe

    plugins = load_plugins()
    recipe = Path(__file__).resolve().parents[1] / "recipes" / "left_housing.yaml"
    loaded = load_recipe(recipe, plugins.registry, [
        "line.braces=3", "line.exchange_s=0.5",
        "cell.robot.params.scene.brace_faults=[{brace: 1, missing_housing: left}]"])
    code, report = Engine(loaded, plugins, tmp_path / "out").run()
    assert code == 1
    cycles = report["cycles"]
    assert [c["success"] for c in cycles] == [True, False, True]
    assert "no left_housing found" in cycles[1]["failure"]
    # brace 1 failed at matching: the robot did not move, so brace 2 arrived exactly exchange_s after
    # brace 1's scan (its result followed at once) and its scan began then
    scan1, scan2 = cycles[1]["extra"]["scan"], cycles[2]["extra"]["scan"]
    # (each pass begins with the scanner head's approach from its park: docs/simulation.md)
    from earphone_plugins.sim.params import SimLaserParams

    lp = SimLaserParams()
    approach_s = lp.park_travel_mm / lp.traverse_speed_mm_s
    # ... and the line sends the head back to the pass's start during the exchange (LineScanner.prepare),
    # so at most its approach is left when the brace arrives
    t_arrive = scan1["t_start_s"] + approach_s + scan1["duration_s"] + 0.5
    assert t_arrive - approach_s - 0.01 <= scan2["t_start_s"] <= t_arrive + 0.01
    assert cycles[1]["extra"]["scan"]["t_start_s"] > cycles[0]["cycle_end_s"] + 0.5 - 0.01
