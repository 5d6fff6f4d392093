"""The robot-control / line design (docs/hardware.md): the PC is the PLCs' only Modbus client and drives the
arm through ur_rtde, so no cycle waits on a PolyScope thread that ur_rtde's control script replaced. A full
cycle over real Modbus TCP (simulated PLCs) with the ur_rtde backend on the fake controller."""

from __future__ import annotations

from pathlib import Path

import pytest
from cellio_helpers import FakeUr, make_fake_ur
from line_helpers import FixedMatcher, Opts, TinyScanner

from earphone_plugins.cellio import ur_robot
from earphone_plugins.cellio.netft_emulator import RdtEmulator
from earphone_plugins.cellio.params import ModbusPlcParams
from pipeline_core import hookimpl
from pipeline_core.engine import Engine
from pipeline_core.plugins import load_plugins
from pipeline_core.recipe import load_recipe
from pipeline_core.transforms import T_mm_to_pose_m

pytest.importorskip("pymodbus")


class MoveExecutor:
    """Drives the arm over the matched part through ctx.robot (ur_rtde), as the six-phase executor would."""

    def __init__(self, p, ctx):
        pass

    def run(self, ctx):
        pose = T_mm_to_pose_m(ctx.artifacts["poses"].matches["left_housing"].T_base_part)
        above = [pose[0], pose[1], pose[2] + 0.05, 0.0, 3.1416, 0.0]
        assert ctx.robot.moveL(above, 0.25, 1.2)
        ctx.artifacts["assembly"] = "moved"


class Plugin:
    def __init__(self):
        self.link = None

    @hookimpl
    def pipeline_register_backends(self, register):
        register.backend("line_scanner", "tiny_scanner", factory=lambda p, c: TinyScanner(), params=Opts)

    @hookimpl
    def pipeline_register_stages(self, register):
        register.stage("matcher", "fixed_match", factory=FixedMatcher, params=Opts, consumes=["scan"],
                       produces=["poses"])
        register.stage("phase_executor", "move_exec", factory=MoveExecutor, params=Opts, consumes=["poses"],
                       produces=["assembly"])

    @hookimpl
    def pipeline_run_start(self, context):
        self.link = context.plc


RECIPE = """schema_version: 3
name: line-ur
cell:
  line_scanner: {plugin: tiny_scanner}
  robot: {plugin: ur_rtde, params: {host: 10.0.0.5, move_timeout_margin_s: 0.5}}
  ft_sensor: {plugin: netft, params: {host: 127.0.0.1, port: RDT_PORT, http_port: HTTP_PORT}}
  plc:
    plugin: sim_plc
    params:
      robot_peer: false   # as modbus_plc without robot: the PC is the only client of the PLCs
      behaviour: {brace_delay_s: 0.0, scan_travel_s: 0.01}
guard: {plugin: wrench_guard}
stages:
  - {kind: scanner, plugin: line_scan, name: scan, params: {min_points: 0}}
  - {kind: matcher, plugin: fixed_match, name: match}
  - {kind: line, plugin: line_publish, name: publish}
  - {kind: phase_executor, plugin: move_exec, name: assemble}
"""


def test_a_cycle_with_ur_rtde_driving_the_arm_and_the_pc_as_the_plcs_only_client(tmp_path, monkeypatch):
    state = FakeUr()
    monkeypatch.setattr(ur_robot, "_real_classes", lambda: make_fake_ur(state))
    plugin = Plugin()
    plugins = load_plugins(extra=[("line_ur_test", plugin)])
    path = tmp_path / "line.yaml"
    emu = RdtEmulator()  # the Net F/T box (real UDP and HTTP)
    try:
        http = emu.config_url.split(":")[2].split("/")[0]
        path.write_text(RECIPE.replace("RDT_PORT", str(emu.port)).replace("HTTP_PORT", http))
        code, report = Engine(load_recipe(path, plugins.registry), plugins, Path(tmp_path / "out")).run()
    finally:
        emu.close()
    assert code == 0, report["failure"]
    peers = plugin.link.cell.peers
    assert peers["master"].results == [{"job_id": 1, "success": True, "code": 0}]
    assert peers["robot"].requests == 0  # nothing waited on a robot program's registers
    assert "robot" not in plugin.link.peers and plugin.link.published[1]["left_housing"][:3] == [450.0, 18.0, 5.0]
    assert report["extra"]["line"]["poses_sent"] == ["left_housing"]
    # ur_rtde uploaded its own control script (default flags) and moved the arm within the cycle
    control = next(c for c in state.calls if c[0] == "control_init")
    assert control[3] == ur_robot.FLAG_UPLOAD_SCRIPT
    assert any(c[0] == "moveL" for c in state.calls) and state.pose[2] == pytest.approx(0.055)


def test_modbus_plc_takes_no_robot_endpoint_by_default():
    p = ModbusPlcParams.model_validate({"master": {"host": "10.0.0.20"}, "slave": {"host": "10.0.0.21"}})
    assert p.robot is None
    p = ModbusPlcParams.model_validate({"master": {"host": "10.0.0.20"}, "slave": {"host": "10.0.0.21"},
                                        "robot": {"host": "10.0.0.10"}})
    assert p.robot.port == 502
