"""Backend factories of the cellio plugin (imported only when a recipe uses one)."""

from __future__ import annotations

from .link import ModbusPlcLink
from .params import ModbusPlcParams, SimPlcParams
from .simcell import SimCell


class SimPlcLink(ModbusPlcLink):
    """A ``ModbusPlcLink`` whose peers are the simulated cell's servers; closing it stops them."""

    def __init__(self, params: SimPlcParams):
        self.cell = SimCell(params.register_map, params.behaviour, host=params.host,
                            ports=params.ports.model_dump(), unit_id=params.unit_id).start()
        host = "127.0.0.1" if params.host in ("0.0.0.0", "") else params.host
        try:
            endpoints = {k: (host, port, params.unit_id) for k, port in self.cell.ports.items()}
            super().__init__(endpoints, params.register_map, params.timing)
        except BaseException:
            self.cell.close()
            raise

    def close(self) -> None:
        try:
            super().close()
        finally:
            self.cell.close()


def make_sim_plc(params: SimPlcParams, bctx) -> SimPlcLink:
    return SimPlcLink(params)


def make_modbus_plc(params: ModbusPlcParams, bctx) -> ModbusPlcLink:
    endpoints = {k: (e.host, e.port, e.unit_id) for k, e in
                 (("master", params.master), ("slave", params.slave), ("robot", params.robot))}
    return ModbusPlcLink(endpoints, params.register_map, params.timing)


def make_netft(params, bctx):
    from .netft import NetFtSensor

    return NetFtSensor(params)


def make_ur_rtde(params, bctx):
    from .ur_robot import UrRtdeRobot

    return UrRtdeRobot(params)
