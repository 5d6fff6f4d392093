"""The simulated cell on MuJoCo: robot ``sim_ur5``, F/T sensor ``sim_gamma``, line scanner
``sim_laser``, the ``line_scan`` scanner stage and the ``pipeline scan`` command.

Only hookimpls here; MuJoCo and Open3D are imported inside the implementation modules.
"""

from __future__ import annotations

from pipeline_core import hookimpl


@hookimpl
def pipeline_register_backends(register):
    from . import backends
    from .params import SimGammaParams, SimLaserParams, SimUR5Params

    register.backend("robot", "sim_ur5", factory=backends.make_robot, params=SimUR5Params,
                     description="simulated UR5 (MuJoCo) and its world: brace, housings, horn nest, scanner mount")
    register.backend("ft_sensor", "sim_gamma", factory=backends.make_ft_sensor, params=SimGammaParams,
                     description="simulated ATI Gamma SI-130-10 at the flange (needs robot sim_ur5)")
    register.backend("line_scanner", "sim_laser", factory=backends.make_line_scanner, params=SimLaserParams,
                     description="simulated C5-2040CS23-100 laser line scanner on a ball-screw axis")


@hookimpl
def pipeline_register_stages(register):
    from .stage import LineScanParams, make_line_scan

    register.stage("scanner", "line_scan", factory=make_line_scan, params=LineScanParams,
                   needs_backends=("line_scanner",), produces=("scan", "job"),
                   description="PLC handshake (if configured), then one pass of the line scanner")


@hookimpl
def pipeline_register_commands(cli):
    from .commands import scan_command

    cli.add_command(scan_command)


@hookimpl
def pipeline_run_end(context, report):
    """Sim-only evaluation: the phase II θ error against the simulator's truth
    (``extra.theta_error_deg``, for regression expectations and sweeps); and, with
    ``render_report_png: true`` on sim_ur5, a render of the final cell to OUT/cell.png."""
    robot = context.robot
    world = getattr(robot, "world", None)
    if world is not None and type(robot).__name__ == "SimUR5":
        from .truth import theta_error

        report.setdefault("extra", {}).update(theta_error(world, context.variant.side, report))
    params = getattr(robot, "p", None)
    if world is None or not getattr(params, "render_report_png", False) or type(robot).__name__ != "SimUR5":
        return
    from .render import render_png

    msg = render_png(world, context.out_dir / "cell.png")
    report.setdefault("extra", {})["cell_render"] = msg
