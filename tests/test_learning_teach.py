"""`teach` in the simulated MuJoCo cell (sim_ur5 + sim_gamma), through the device interfaces only.

The test harness reads the world's truth for the housing and nest poses (as a fixture would be
taught once); the teach code itself never touches the simulator.
"""

from __future__ import annotations

import contextlib
import dataclasses
import textwrap

import numpy as np
import pytest

pytest.importorskip("mujoco")

from earphone_plugins.learning.angles import err_deg
from earphone_plugins.learning.cellrun import open_cell, pick_horn, run_teach
from earphone_plugins.learning.contact_gpr import contact_angle_deg
from earphone_plugins.learning.dataset import load_dataset
from earphone_plugins.learning.teach import teach
from earphone_plugins.learning.teach_params import TeachParams
from pipeline_core import hookimpl
from pipeline_core import transforms as tf
from pipeline_core.errors import SafetyStop
from pipeline_core.interfaces import ForceTorqueSensor
from pipeline_core.plugins import get_plugins
from pipeline_core.recipe import load_recipe

RECIPE = textwrap.dedent("""\
    schema_version: 3
    name: teach_test
    seed: 2
    cell:
      robot: {plugin: sim_ur5, params: {scene: {housing_pose: pose0}}}
      ft_sensor: {plugin: sim_gamma}
    guard: {plugin: wrench_guard}
    stages:
      - {kind: regressor, plugin: gpr, params: {model: unused.npz}}
    """)


@pytest.fixture
def cell(tmp_path):
    path = tmp_path / "teach.yaml"
    path.write_text(RECIPE)
    loaded = load_recipe(path, get_plugins().registry, check_files=False)  # unused.npz: teaching comes first
    with contextlib.ExitStack() as stack:
        backends = open_cell(loaded, stack)
        truth = backends["robot"].world.truth()  # harness only
        yield loaded, backends, truth["T_base_housing_mm"]["left"], truth["T_base_horn_mm"]


def _pose_arg(T):
    return ",".join(f"{x:.6f}" for x in tf.T_to_pose(T))  # --housing-pose: mm and rad


def test_scripted_teach_records_point_contacts_with_theta_prime(cell):
    loaded, b, T_H, T_N = cell
    robot, sensor = b["robot"], b["ft_sensor"]
    pick_horn(robot, T_N, 0.05)
    assert robot.world.truth()["horn_grasped"]
    p = TeachParams(n_points=4, spacing_deg=90.0, start_deg=10.0)
    r = teach(robot, sensor, T_H, p)
    assert r.point == [0, 1, 2, 3] and not r.skipped
    phi = np.array(r.phi_deg)
    # θ' = direction of OO' in the sensor frame; tool z down mirrors y: θ' = 180° − φ here
    assert np.all(err_deg(r.theta_deg, 180.0 - phi) < 2.0), r.theta_deg  # measured: the horn may slide a little
    F = np.linalg.norm(r.wrench[:, :3], axis=1)
    assert np.all(0.5 * p.probe.force_n < F) and np.all(p.force_limit_n > F)
    # a point contact: T = p × F puts the contact on the rim side opposite OO' (sensor 60 mm above the TCP)
    psi = contact_angle_deg(r.wrench, 0.060)
    assert np.all(err_deg(psi, r.theta_deg + 180.0) < 25.0), (psi, r.theta_deg)
    assert not robot.isProtectiveStopped()


def test_run_teach_writes_dataset_and_sidecar(tmp_path, cell):
    loaded, _, T_H, T_N = cell
    out = tmp_path / "taught.csv"
    with contextlib.ExitStack() as stack:  # run_teach opens its own cell from the recipe
        n = run_teach(loaded, TeachParams(n_points=3, spacing_deg=120.0), out, stack, mode="auto", pose=0,
                      housing_pose=_pose_arg(T_H), horn_pose=_pose_arg(T_N))
    assert n == 3
    ds = load_dataset(out)
    assert len(ds) == 3 and ds.extra["pose"] == ["0"] * 3 and ds.extra["point"] == ["0", "1", "2"]
    side = ds.sidecar
    assert side["mode"] == "scripted" and side["pose"] == 0 and side["spacing_deg"] == 120.0
    assert side["robot"] == "sim_ur5" and side["sensor"] == "sim_gamma" and "date" in side and "tare" in side
    assert side["variant"]["side"] == "left"


def test_operator_mode_needs_a_robot_with_force_mode(tmp_path, cell):
    """The simulated robot has no controller force mode: operator teaching is refused, clearly (the operator
    loop itself runs against the fake UR controller: tests/test_learning_operator.py)."""
    from earphone_plugins.learning.operator import ScriptedKeys
    from pipeline_core.errors import UserInputError

    loaded, _, T_H, T_N = cell
    with contextlib.ExitStack() as stack, pytest.raises(UserInputError, match="has no forceMode"):
        run_teach(loaded, TeachParams(n_points=2, spacing_deg=180.0), tmp_path / "op.csv", stack, mode="operator",
                  housing_pose=_pose_arg(T_H), horn_pose=_pose_arg(T_N), keys=ScriptedKeys([]))
    assert not (tmp_path / "op.csv").exists()


@dataclasses.dataclass
class _Faulty(ForceTorqueSensor):
    """A real sim sensor whose stream goes bad after ``after`` reads (NaN or frozen)."""

    inner: object
    after: int
    fault: str
    n: int = 0
    last: object = None

    def read(self):
        self.n += 1
        s = self.inner.read()
        if self.n <= self.after:
            self.last = s
            return s
        if self.fault == "nan":
            return dataclasses.replace(s, wrench=np.full(6, np.nan))
        return self.last  # frozen: the sequence number stops advancing

    def bias(self):
        self.inner.bias()


@pytest.mark.parametrize("fault,rule", [("nan", "ft_nonfinite"), ("stale", "ft_stale")])
def test_bad_sensor_stream_ends_in_a_protective_stop(cell, fault, rule):
    loaded, b, T_H, T_N = cell
    robot = b["robot"]
    pick_horn(robot, T_N, 0.05)
    with pytest.raises(SafetyStop) as ei:
        teach(robot, _Faulty(b["ft_sensor"], after=20, fault=fault), T_H, TeachParams(n_points=2, spacing_deg=90))
    assert ei.value.event["rule"] == rule and ei.value.event["phase"] == "teach"
    assert robot.isProtectiveStopped()


def test_teach_command_end_to_end(tmp_path, cell):
    from click.testing import CliRunner

    from pipeline_core.cli import cli

    loaded, _, T_H, T_N = cell
    out = tmp_path / "cli.csv"
    r = CliRunner().invoke(cli, ["teach", loaded.path, "--out", str(out), "--pose", "0",
                                 "--housing-pose", _pose_arg(T_H), "--horn-pose", _pose_arg(T_N),
                                 "--teach", "n_points=3", "--teach", "spacing_deg=120"])
    assert r.exit_code == 0, r.output
    assert "wrote 3 contacts" in r.output and len(load_dataset(out)) == 3
    r = CliRunner().invoke(cli, ["teach", loaded.path, "--out", str(tmp_path / "x.csv"),
                                 "--teach", "probe.tilt_deg=90"])
    assert r.exit_code == 2 and "probe.tilt_deg" in r.output and not (tmp_path / "x.csv").exists()
    # the flat key of the old schema names its new place in the shared probe block
    r = CliRunner().invoke(cli, ["teach", loaded.path, "--out", str(tmp_path / "x.csv"), "--teach", "tilt_deg=4"])
    assert r.exit_code == 2 and "moved to 'probe.tilt_deg'" in r.output and not (tmp_path / "x.csv").exists()


def test_freedrive_names_are_ur_rtde_names():
    rtde_control = pytest.importorskip("rtde_control")
    from pipeline_core.interfaces import RobotBackend

    for name in ("teachMode", "endTeachMode"):
        assert hasattr(RobotBackend, name) and hasattr(rtde_control.RTDEControlInterface, name)


def test_scripted_outliers_show_in_the_data(cell):
    loaded, b, T_H, T_N = cell
    robot, sensor = b["robot"], b["ft_sensor"]
    pick_horn(robot, T_N, 0.05)
    clean = teach(robot, sensor, T_H, TeachParams(n_points=2, spacing_deg=180.0))
    off = teach(robot, sensor, T_H, TeachParams(n_points=2, spacing_deg=180.0, non_point_prob=1.0))
    drag = teach(robot, sensor, T_H, TeachParams(n_points=2, spacing_deg=180.0, interference_prob=1.0))
    assert clean.kind == ["point"] * 2 and off.kind == ["off_point"] * 2 and drag.kind == ["interference"] * 2
    # θ' stays the taught geometry; a mis-tilted press touches ~50° beside it, a drag adds a lateral force
    np.testing.assert_allclose(err_deg(off.theta_deg, clean.theta_deg), 0.0, atol=2.0)
    psi = lambda res: contact_angle_deg(res.wrench, 0.060)
    assert np.all(err_deg(psi(clean), clean.theta_deg + 180.0) < 15.0)
    assert np.all(err_deg(psi(off), off.theta_deg + 180.0) > 30.0)
    lateral = lambda res: np.linalg.norm(res.wrench[:, :2], axis=1)
    assert np.all(lateral(drag) > lateral(clean) + 0.3)


class _RenamedSim:
    """Registers the simulated arm under keys that say nothing about a simulator, one of them declaring
    itself a real arm: ``--mode auto`` must follow ``RobotBackend.simulated``, never the plugin name."""

    @staticmethod
    def _hands_on(params, bctx):
        from earphone_plugins.sim.backends import make_robot

        robot = make_robot(params, bctx)
        robot.simulated = False  # as a hardware arm declares it
        return robot

    @hookimpl
    def pipeline_register_backends(self, register):
        from earphone_plugins.sim.backends import make_robot
        from earphone_plugins.sim.params import SimUR5Params

        register.backend("robot", "lab_arm", factory=make_robot, params=SimUR5Params)
        register.backend("robot", "sim_ur5_hands_on", factory=self._hands_on, params=SimUR5Params)


@pytest.mark.parametrize("plugin,mode", [("lab_arm", "scripted"), ("sim_ur5_hands_on", "operator")])
def test_auto_mode_follows_the_declared_capability_not_the_plugin_name(tmp_path, monkeypatch, cell, plugin, mode):
    import json

    import pipeline_core.plugins as plugins
    from earphone_plugins.learning.dataset import sidecar_path
    from pipeline_core.errors import UserInputError

    _, _, T_H, T_N = cell
    monkeypatch.setattr(plugins, "_cached", plugins.load_plugins(extra=[("renamed_sim", _RenamedSim())]))
    path = tmp_path / "renamed.yaml"
    path.write_text(RECIPE.replace("plugin: sim_ur5,", f"plugin: {plugin},"))
    loaded = load_recipe(path, plugins.get_plugins().registry, check_files=False)  # unused.npz: teaching comes first
    from earphone_plugins.learning.operator import ScriptedKeys

    out = tmp_path / "taught.csv"
    with contextlib.ExitStack() as stack:
        if mode == "scripted":
            run_teach(loaded, TeachParams(n_points=1), out, stack, housing_pose=_pose_arg(T_H),
                      horn_pose=_pose_arg(T_N), keys=ScriptedKeys([]))
            assert json.loads(sidecar_path(out).read_text())["mode"] == "scripted"
        else:  # chose operator teaching: on this arm (no controller force mode) that is refused, clearly
            with pytest.raises(UserInputError, match="has no forceMode"):
                run_teach(loaded, TeachParams(n_points=1), out, stack, housing_pose=_pose_arg(T_H),
                          horn_pose=_pose_arg(T_N), keys=ScriptedKeys([]))
