"""The full line handshake over TCP on loopback: PC clients against the pymodbus sim servers."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from pydantic import BaseModel, ConfigDict

from earphone_plugins.cellio.link import ModbusPlcLink
from earphone_plugins.cellio.params import LinkTiming
from earphone_plugins.cellio.regmap import RegisterMap
from earphone_plugins.sim.plc.cell import SimCell, SimPlcLink
from earphone_plugins.sim.plc.params import SimBehaviour, SimPlcParams
from pipeline_core import hookimpl
from pipeline_core.errors import InfrastructureError, StageFailed

POSES = {"left_housing": [412.3, -118.0, 31.2, 0.012, 3.1, -2.718], "horn": [250.0, 200.0, 80.0, 0.0, 3.1416, 0.0]}


@pytest.fixture
def link():
    lk = SimPlcLink(SimPlcParams(behaviour=SimBehaviour(brace_delay_s=0.01, brace_interval_s=0.0,
                                                       scan_travel_s=0.03, heartbeat_period_s=0.05)))
    yield lk
    lk.close()


def test_full_cycle_over_tcp(link):
    cell = link.cell
    assert all(p > 0 for p in cell.ports.values()) and len(set(cell.ports.values())) == 3
    job = link.wait_for_brace(1.0)
    assert job == 1
    t0 = time.monotonic()
    link.run_scan_axis(job, 1.0)
    assert time.monotonic() - t0 >= 0.03  # the slave PLC's travel time
    slave = link.state("slave")
    assert slave["scan_done"] == 0 and slave["axis_position"] == 20000  # released; 200 mm in 0.01 mm
    link.send_poses(job, POSES, 1.0)
    got = cell.peers["robot"].received[job]
    assert set(got) == set(POSES)
    for name, pose in POSES.items():
        assert got[name] == pytest.approx(pose, abs=0.05)
    link.report_result(job, False, 17)
    assert cell.peers["master"].results == [{"job_id": 1, "success": False, "code": 17}]


def test_two_nest_labels_reach_the_robot_registers(link):
    """A line brace's poses (both housings, a horn per nest) over TCP: the robot side decodes every label
    from its slot and the valid mask; a slot left empty (a missing housing) is not decoded."""
    from earphone_plugins.cellio.regmap import decode_poses

    poses = {"right_housing": [478.0, -12.0, 6.0, 0.0, 0.0, 0.3], "horn_left": [434.0, 20.0, 0.0, 0.0, 0.0, 0.0],
             "horn_right": [466.1, 19.9, 0.0, 0.0, 0.0, 0.0]}
    job = link.wait_for_brace(1.0)
    link.send_poses(job, poses, 1.0)
    got = link.cell.peers["robot"].received[job]
    assert set(got) == set(poses)
    for name, pose in poses.items():
        assert got[name] == pytest.approx(pose, abs=0.05)
    regmap = link.regmap
    robot = link.state("robot")
    assert robot["pose_valid_mask"] == 0b11010  # right_housing, horn_left, horn_right
    regs = link.peers["robot"].read(regmap.pdu(regmap.robot.poses_start), regmap.pose_block_len, "pose block")
    assert set(decode_poses(regmap, regs, robot["pose_valid_mask"])) == set(poses)


def test_consecutive_cycles_get_new_job_ids_and_close_every_handshake(link):
    jobs = []
    for _ in range(3):
        job = link.wait_for_brace(1.0)
        link.run_scan_axis(job, 1.0)
        link.send_poses(job, POSES, 1.0)
        link.report_result(job, True, 0)
        jobs.append(job)
    assert jobs == [1, 2, 3]
    time.sleep(0.02)
    m, s, r = link.state("master"), link.state("slave"), link.state("robot")
    assert m["brace_ack"] == 0 and m["result_trigger"] == 0 and m["result_ack"] == 0
    assert s["scan_cmd"] == 0 and s["scan_ack"] == 0 and s["scan_done"] == 0
    assert r["pose_trigger"] == 0 and r["pose_ack"] == 0


def test_stale_brace_with_a_taken_job_id_is_not_taken_again(link):
    job = link.wait_for_brace(1.0)
    master = link.cell.peers["master"]
    # a PLC program bug raises brace_ready again with the job id already taken: stale data
    link.cell.call(master._set, {"brace_ready": 1})
    with pytest.raises(InfrastructureError, match=rf"a new brace .*other than 0 and {job}.*brace_job_id={job}"):
        link.wait_for_brace(0.1)


def test_job_id_zero_is_refused(link):
    with pytest.raises(StageFailed, match="job id 0"):
        link.send_poses(0, POSES, 1.0)


def test_a_taken_job_without_result_is_reported_aborted_on_close():
    from earphone_plugins.cellio.link import ABORTED_RESULT_CODE

    lk = SimPlcLink(SimPlcParams(behaviour=SimBehaviour(brace_delay_s=0.0)))
    try:
        job = lk.wait_for_brace(1.0)
        lk.run_scan_axis(job, 1.0)  # ... and the run fails before the executor reports
    finally:
        lk.close()
    assert lk.cell.peers["master"].results == [{"job_id": job, "success": False, "code": ABORTED_RESULT_CODE}]


def test_heartbeats_advance(link):
    h0 = {p: link.state(p)["heartbeat"] for p in ("master", "slave", "robot")}
    time.sleep(0.12)
    h1 = {p: link.state(p)["heartbeat"] for p in ("master", "slave", "robot")}
    assert all(h1[p] != h0[p] for p in h0)


def test_unsendable_pose_fails_the_stage_and_writes_nothing(link):
    job = link.wait_for_brace(1.0)
    before = link.cell.peers["robot"].requests
    with pytest.raises(StageFailed, match="cannot send poses to the robot: pose 'horn' value 2 is nan"):
        link.send_poses(job, {"horn": [0, 0, float("nan"), 0, 0, 0]}, 1.0)
    assert link.cell.peers["robot"].requests == before


@pytest.mark.parametrize("encoding, order", [("float32", "little"), ("fixed_0p1mm_mrad", "big")])
def test_one_based_map_and_both_encodings_end_to_end(encoding, order):
    d = RegisterMap()
    shifted = {peer: {k: v + 1 for k, v in getattr(d, peer).model_dump().items()}
               for peer in ("master", "slave", "robot")}
    regmap = RegisterMap(addressing_base=1, pose_encoding=encoding, float_word_order=order, **shifted)
    cell = SimCell(regmap, SimBehaviour(brace_delay_s=0.0, scan_travel_s=0.0)).start()
    try:
        lk = ModbusPlcLink({k: ("127.0.0.1", p, 1) for k, p in cell.ports.items()}, regmap, LinkTiming())
        try:
            job = lk.wait_for_brace(1.0)
            lk.run_scan_axis(job, 1.0)
            lk.send_poses(job, POSES, 1.0)
            tol = 1e-4 if encoding == "float32" else 0.05
            assert cell.peers["robot"].received[job]["left_housing"] == pytest.approx(POSES["left_housing"], abs=tol)
            # the wire really is shifted: brace_job_id (map address 5) is PDU address 4
            assert lk.peers["master"].read(4, 1, "brace_job_id") == [job]
        finally:
            lk.close()
    finally:
        cell.close()


class NoParams(BaseModel):
    model_config = ConfigDict(extra="forbid")


class HandshakeScanner:
    """A scanner-kind stage of this test: the PLC half of the scanner stage (brace, scan axis)."""

    def __init__(self, params, ctx):
        pass

    def run(self, ctx):
        job = ctx.plc.wait_for_brace(1.0)
        ctx.plc.run_scan_axis(job, 1.0)
        ctx.artifacts["job"] = job
        ctx.plc.send_poses(job, POSES, 1.0)
        ctx.plc.report_result(job, True, 0)
        ctx.state.extra["cellio_handshake"] = {"job_id": job}


class HandshakePlugin:
    @hookimpl
    def pipeline_register_stages(self, register):
        register.stage("scanner", "plc_handshake_test", factory=HandshakeScanner, params=NoParams,
                       produces=["job"], needs_backends=["plc"])


RECIPE = """schema_version: 3
name: cellio-sim-handshake
cell:
  plc:
    plugin: sim_plc
    params:
      behaviour: {brace_delay_s: 0.0, scan_travel_s: 0.01}
      timing: {timeout_s: 0.1, retries: 2}
stages:
  - {kind: scanner, plugin: plc_handshake_test}
"""


def test_sim_plc_recipe_runs_through_the_engine_and_closes_its_servers(tmp_path: Path):
    import threading

    from pipeline_core.engine import Engine
    from pipeline_core.plugins import load_plugins
    from pipeline_core.recipe import load_recipe

    plugins = load_plugins(extra=[("handshake", HandshakePlugin())])
    path = tmp_path / "recipe.yaml"
    path.write_text(RECIPE)
    loaded = load_recipe(path, plugins.registry)
    code, report = Engine(loaded, plugins, tmp_path / "out").run()
    assert code == 0, report["failure"]
    assert report["extra"]["cellio_handshake"] == {"job_id": 1}
    assert loaded.backend_params["plc"].timing.retries == 2
    # nothing is left listening: the ports were closed with the run
    assert not [t for t in threading.enumerate() if t.name == "sim-plc-cell"]


def test_bad_sim_plc_params_are_located_in_the_recipe(tmp_path: Path):
    from pipeline_core.errors import RecipeError
    from pipeline_core.plugins import load_plugins
    from pipeline_core.recipe import load_recipe

    plugins = load_plugins(extra=[("handshake", HandshakePlugin())])
    path = tmp_path / "recipe.yaml"
    path.write_text(RECIPE.replace("retries: 2", "retries: 3, timeout_s: 0.2").replace("timeout_s: 0.1, ", ""))
    with pytest.raises(RecipeError, match=r"recipe.yaml:8:\d+: cell.plc.params.timing: .*within 0.5 s"):
        load_recipe(path, plugins.registry)


def test_shipped_recipe_scans_after_the_plc_handshake(tmp_path: Path):
    """recipes/cellio_sim_scan.yaml: the scanner stage waits for the simulated brace and axis over TCP."""
    from pipeline_core.engine import Engine
    from pipeline_core.plugins import load_plugins
    from pipeline_core.recipe import load_recipe

    plugins = load_plugins()
    recipe = Path(__file__).resolve().parents[1] / "recipes" / "cellio_sim_scan.yaml"
    loaded = load_recipe(recipe, plugins.registry, ["cell.line_scanner.params.profile_pitch_mm=0.5"])
    code, report = Engine(loaded, plugins, tmp_path).run()
    assert code == 0, report["failure"]
    assert report["extra"]["scan"]["job"] == 1


def test_modbus_plc_backend_drives_a_line_by_address():
    """The hardware backend (addresses from the recipe) against servers it did not start."""
    from earphone_plugins.cellio.backends import make_modbus_plc
    from earphone_plugins.cellio.params import ModbusPlcParams

    cell = SimCell(RegisterMap(), SimBehaviour(brace_delay_s=0.0, scan_travel_s=0.0), unit_id=7).start()
    try:
        params = ModbusPlcParams.model_validate(
            {k: {"host": "127.0.0.1", "port": p, "unit_id": 7} for k, p in cell.ports.items()})
        link = make_modbus_plc(params, None)
        try:
            job = link.wait_for_brace(1.0)
            link.run_scan_axis(job, 1.0)
            link.send_poses(job, POSES, 1.0)
            link.report_result(job, True, 0)
        finally:
            link.close()
        assert cell.peers["master"].results == [{"job_id": job, "success": True, "code": 0}]
    finally:
        cell.close()
