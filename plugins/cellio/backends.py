"""Backend factories of the cellio plugin (imported only when a recipe uses one)."""

from __future__ import annotations

from pipeline_core.errors import InfrastructureError

from .regmap import pymodbus_problem


def require_pymodbus() -> None:
    """InfrastructureError naming the fix unless a pymodbus in the tested range is importable."""
    try:
        import pymodbus
    except ImportError:
        version = None
    else:
        version = getattr(pymodbus, "__version__", "unknown")
    problem = pymodbus_problem(version)
    if problem:
        raise InfrastructureError(problem)


def make_modbus_plc(params, bctx):
    require_pymodbus()
    from .link import ModbusPlcLink

    endpoints = {k: (e.host, e.port, e.unit_id) for k, e in
                 (("master", params.master), ("slave", params.slave), ("robot", params.robot)) if e is not None}
    return ModbusPlcLink(endpoints, params.register_map, params.timing)


def make_netft(params, bctx):
    from .netft import NetFtSensor

    return NetFtSensor(params)


def make_ur_rtde(params, bctx):
    from .ur_robot import UrRtdeRobot

    return UrRtdeRobot(params)
