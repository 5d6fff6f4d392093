"""Running ``teach`` on a recipe's cell: open the backends, locate the parts, pick the horn, teach.

The housing is located as the paper does (Section IV-B: "with the help of the 3D laser sensor"):
the recipe's scanner and matcher stages run first and their ``poses`` give the housing of the
variant's side (and the horn in its nest). ``--housing-pose`` / ``--horn-pose`` replace them.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np

from pipeline_core import transforms as tf
from pipeline_core.context import RunContext
from pipeline_core.engine import Engine
from pipeline_core.errors import Issue, UserInputError
from pipeline_core.validation import validate

from .dataset import write_dataset
from .teach import R_DOWN, sidecar, teach
from .teach_params import TeachParams

PICK_CLEARANCE_MM = 20.0
GRIPPER_OUTPUT = 0
GRIPPER_CLOSE_S = 0.1  # wait for the gripper to close


class GuardedSensor:
    """The F/T sensor seen through the guard: every read is checked by it; a bias resets its stream history."""

    def __init__(self, guard, sensor):
        self.guard, self.sensor = guard, sensor
        self.rated_range = getattr(sensor, "rated_range", None)

    def read(self):
        return self.guard.read()

    def bias(self) -> None:
        self.sensor.bias()
        self.guard.reset_stream()


def build_guard(loaded, backends: dict, out_dir: Path):
    """The recipe's guard (``guard:``, e.g. wrench_guard) over the teach cell, as the engine builds it."""
    from pipeline_core.plugins import get_plugins

    if loaded.recipe.guard is None:
        raise UserInputError([Issue(loaded.path, None, None, "guard", "teach runs under the recipe's guard: add "
                                    "guard: {plugin: wrench_guard}")])
    ctx = RunContext(loaded, out_dir, loaded.recipe.seed, backends)
    info = get_plugins().registry.stage("safety_guard", loaded.recipe.guard.plugin)
    return info.factory(loaded.guard_params, ctx)


def teach_params(values: dict) -> TeachParams:
    """``--teach`` values (a dotted key goes into its block: ``probe.tilt_deg=4``) as :class:`TeachParams`;
    a key that moved (``tilt_deg``) is refused with its new place (``TeachParams.moved_keys``)."""
    nested: dict = {}
    issues = []
    for key, value in values.items():
        *blocks, last = str(key).split(".")
        d = nested
        for b in blocks:
            d = d.setdefault(b, {})
            if not isinstance(d, dict):
                issues.append(Issue("--teach", None, None, key, f"{b!r} is a value, not a block"))
                break
        else:
            d[last] = value
    if issues:
        raise UserInputError(issues)
    return validate(TeachParams, nested, "--teach")


def parse_pose_mm(text: str, where: str) -> np.ndarray:
    """``x,y,z,rx,ry,rz`` (mm, axis-angle rad) -> 4x4 (mm)."""
    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        v = []
    if len(v) != 6 or not np.all(np.isfinite(v)):
        raise UserInputError([Issue(where, None, None, where.lstrip("-"), f"expected 6 numbers x,y,z (mm),rx,ry,rz "
                                                                          f"(rad), got {text!r}")])
    return tf.pose_to_T(v)


def open_cell(loaded, stack: contextlib.ExitStack, seed: int | None = None) -> dict:
    """Build the recipe's backends exactly as ``pipeline run`` does (the engine's own builder);
    they are closed with ``stack``."""
    from pipeline_core.plugins import get_plugins

    engine = Engine(loaded, get_plugins(), Path("."), seed)
    return engine.build_backends(stack)


def locate_parts(loaded, backends: dict, out_dir: Path) -> dict:
    """Run the recipe's scanner and matcher stages; returns the ``poses`` artifact's matches."""
    from pipeline_core.plugins import get_plugins

    ctx = RunContext(loaded, out_dir, loaded.recipe.seed, backends)
    artifacts = Engine(loaded, get_plugins(), out_dir).run_stages(ctx, ("scanner", "matcher"))
    poses = artifacts.get("poses")
    return {} if poses is None else dict(poses.matches)


def pick_horn(robot, T_base_N: np.ndarray, speed_m_s: float) -> None:
    """Pick the horn (frame {N}: bottom centre, z up) with the TCP at its bottom, tool z down."""
    T = np.eye(4)
    T[:3, :3] = T_base_N[:3, :3] @ R_DOWN
    T[:3, 3] = T_base_N[:3, 3]
    above = T.copy()
    above[:3, 3] = T[:3, 3] + T_base_N[:3, 2] * PICK_CLEARANCE_MM
    robot.setStandardDigitalOut(GRIPPER_OUTPUT, False)
    robot.moveL(tf.T_mm_to_pose_m(above), speed_m_s, 0.5)
    robot.moveL(tf.T_mm_to_pose_m(T), speed_m_s / 5, 0.5)
    robot.setStandardDigitalOut(GRIPPER_OUTPUT, True)
    dt = float(getattr(robot, "control_period_s", 0.002))
    for _ in range(max(1, int(round(GRIPPER_CLOSE_S / dt)))):  # let the gripper close
        t = robot.initPeriod()
        robot.waitPeriod(t)
    robot.moveL(tf.T_mm_to_pose_m(above), speed_m_s / 5, 0.5)


def executor_params(loaded):
    """The recipe's ``six_phase`` parameters (its phase_executor stage): what phase II probes with."""
    for ref, prm in zip(loaded.recipe.stages, loaded.stage_params):
        if ref.kind == "phase_executor":
            return prm
    raise UserInputError([Issue(loaded.path, None, None, "stages", "--teach protocol=phase2 teaches the probes of "
                                "the recipe's phase_executor stage (six_phase); the recipe has none")])


def run_phase2(loaded, backends: dict, guard, T_base_H: np.ndarray, p: TeachParams, out_dir: Path, progress=None):
    """:func:`.teach_phase2.teach_phase2` on the cell: the executor's control loop (under ``guard``) and
    phases with the recipe's executor parameters, the horn already gripped."""
    from earphone_plugins.assembly.teaching import executor_phases
    from pipeline_core.plugins import get_plugins

    from .teach_phase2 import teach_phase2

    params = executor_params(loaded).with_tool(loaded.recipe.tool)
    ctx = RunContext(loaded, out_dir, loaded.recipe.seed, backends)
    ctx.guard = guard
    hole_depth = float(loaded.recipe.variant.housing.hole_depth_mm)
    phases = executor_phases(ctx, guard, params, get_plugins())  # the plugin set that loaded the recipe
    return teach_phase2(phases, T_base_H, p, hole_depth, progress=progress)


def run_teach(loaded, p: TeachParams, out: Path, stack: contextlib.ExitStack, *, mode: str = "auto",
              pose: int | None = None, housing_pose: str | None = None, horn_pose: str | None = None,
              pick: bool = True, console=None, keys=None, plan=None) -> int:
    """Teach on the recipe's cell and write ``out`` (+ sidecar). Returns the number of contacts.
    ``plan``: an :class:`.active_teach.ActivePlan` choosing the points (``teach --active``), in both modes."""
    from rich.progress import Progress

    recipe = loaded.recipe
    p = p.with_tool(recipe.tool)  # the sensor's mounting and the tool's mass: the recipe's `tool:` block
    if recipe.cell.robot is None or recipe.cell.ft_sensor is None:
        raise UserInputError([Issue(loaded.path, None, None, "cell", "teach needs cell.robot and cell.ft_sensor")])
    T_base_H = parse_pose_mm(housing_pose, "--housing-pose") if housing_pose else None
    T_base_N = parse_pose_mm(horn_pose, "--horn-pose") if horn_pose else None
    backends = open_cell(loaded, stack)
    sensor = backends["ft_sensor"]
    if mode == "auto":  # the backend's declared capability (RobotBackend.simulated), not its name
        mode = "scripted" if getattr(backends["robot"], "simulated", False) else "operator"
    if T_base_H is None or (pick and T_base_N is None):
        matches = locate_parts(loaded, backends, out.parent)
        label = f"{recipe.variant.side}_housing"
        if T_base_H is None:
            if label not in matches:
                raise UserInputError([Issue(loaded.path, None, None, "stages",
                                            f"no {label!r} located: add scanner and matcher stages to the recipe "
                                            "or give --housing-pose")])
            T_base_H = np.asarray(matches[label].T_base_part, float)
        if pick and T_base_N is None and "horn" in matches:
            T_base_N = np.asarray(matches["horn"].T_base_part, float)
    guard = build_guard(loaded, backends, out.parent)
    robot, sensor = guard.robot, GuardedSensor(guard, sensor)  # both modes run under the recipe's guard
    if pick:  # the horn is picked as in a cycle, in both modes
        if T_base_N is None:
            raise UserInputError("no horn located to pick: give --horn-pose, or --no-pick if it is gripped")
        pick_horn(robot, T_base_N, p.move_speed_m_s)
    records = None
    if p.protocol == "phase2":
        if mode != "scripted":
            raise UserInputError("--teach protocol=phase2 runs --mode scripted (the executor's own probes)")
        with Progress(console=console, transient=False) as bar:
            task = bar.add_task("teach (phase2)", total=p.n_points)
            result, records = run_phase2(loaded, backends, guard, T_base_H, p, out.parent,
                                         progress=lambda k, n: bar.update(task, completed=k))
    elif mode == "operator":  # the live view owns the terminal: plain lines between points
        from .operator import TerminalKeys, operator_teach

        def said(k, n):
            if console is not None:
                console.print(f"teach (operator): {k}/{n} points done", markup=False)

        with contextlib.ExitStack() as keys_stack:
            if keys is None:
                keys = keys_stack.enter_context(TerminalKeys())
            result = operator_teach(guard, sensor, T_base_H, p, p.operator, keys, console=console, progress=said,
                                    plan=plan)
    else:
        with Progress(console=console, transient=False) as bar:
            task = bar.add_task(f"teach ({mode})", total=p.n_points)
            result = teach(robot, sensor, T_base_H, p, mode=mode, plan=plan,
                           progress=lambda k, n: bar.update(task, completed=k))
    cell = {k: getattr(recipe.cell, k).plugin for k in ("robot", "ft_sensor") if getattr(recipe.cell, k)}
    side = sidecar(result, p, recipe.variant, pose, mode, cell, T_base_H)
    if records is not None:
        probe = executor_params(loaded).probe  # the executor's probe block: what phase II probes with
        side["phase2"] = {"probe_mode": probe.mode, "probe": probe.model_dump(mode="json"), "points": records}
    if plan is not None:
        side["active"] = plan.info()
    # what the cell was (after --set): e.g. whether the scanner calibration error was switched off
    side["recipe"] = {"path": str(loaded.path), "name": recipe.name, "seed": recipe.seed,
                      "cell_params": {k: v.model_dump(mode="json") for k, v in loaded.backend_params.items()
                                      if v is not None}}
    n = len(result.theta_deg)
    extra = {"pose": ["" if pose is None else pose] * n, "point": result.point,
             "phi_deg": [f"{x:.1f}" for x in result.phi_deg], "contact": result.kind}
    if result.turned:
        extra["turn_deg"] = [f"{x:.3f}" for x in result.turned]
    write_dataset(out, result.wrench, result.theta_deg, extra, side)
    return n
