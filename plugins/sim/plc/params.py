"""Parameter models of the simulated PLCs (``sim_plc``; pydantic only)."""

from __future__ import annotations

import ipaddress

from pydantic import Field, model_validator

from earphone_plugins.cellio.mbserver import LOOPBACK_CLIENTS
from earphone_plugins.cellio.params import DEAD_PEER_BUDGET_S, LinkTiming, bind_problem
from earphone_plugins.cellio.regmap import RegisterMap
from pipeline_core.params import StrictModel


class SimPorts(StrictModel):
    master: int = Field(0, ge=0, le=65535, description="0 = an ephemeral port")
    slave: int = Field(0, ge=0, le=65535, description="0 = an ephemeral port")
    robot: int = Field(0, ge=0, le=65535, description="0 = an ephemeral port")


class SimBehaviour(StrictModel):
    """How the simulated peers behave (wall-clock seconds)."""

    brace_delay_s: float = Field(0.02, ge=0, le=60, description="first brace announced this long after start")
    brace_interval_s: float = Field(0.02, ge=0, le=60, description="next brace this long after a result")
    scan_travel_s: float = Field(0.03, ge=0, le=60, description="ball-screw pass time of the slave PLC")
    scan_length_mm: float = Field(200.0, gt=0, le=655.0, description="ball-screw travel of one pass")
    heartbeat_period_s: float = Field(0.1, gt=0, le=10, description="every peer's heartbeat period")
    robot_ack_delay_s: float = Field(0.0, ge=0, le=10, description="robot program's delay before acknowledging poses")
    slave_fault_code: int = Field(0, ge=0, le=65535, description="nonzero: the slave PLC faults with it on every pass")
    pc_heartbeat_timeout_s: float = Field(0.3, gt=0, le=DEAD_PEER_BUDGET_S,
                                          description="master and slave PLC: the PC's heartbeat unchanged this long "
                                          "(once it has started) stops the line with PC_HEARTBEAT_LOST")


class SimPlcParams(StrictModel):
    """Simulated master PLC, slave PLC and UR Modbus registers as Modbus/TCP servers on loopback."""

    host: str = Field("127.0.0.1", description="address the simulated servers bind (loopback unless "
                                               "allow_remote)")
    allow_remote: bool = Field(False, description="allow a host other than loopback: the servers become reachable "
                                                  "from the network")
    write_clients: list[str] = Field(default_factory=lambda: list(LOOPBACK_CLIENTS), min_length=1, max_length=64,
                                     description="client addresses or networks (CIDR) whose writes are accepted: "
                                                 "they move the axis and the robot; others get exception 01")
    ports: SimPorts = Field(default_factory=SimPorts)
    unit_id: int = Field(1, ge=1, le=255, description="unit id every simulated server answers")
    robot_peer: bool = Field(True, description="the PC talks to the simulated UR registers (a robot program takes "
                             "the poses); false: the PC is the PLCs' only client and keeps the poses, as with "
                             "ur_rtde driving the arm (modbus_plc without robot:)")
    behaviour: SimBehaviour = Field(default_factory=SimBehaviour)
    register_map: RegisterMap = Field(default_factory=RegisterMap)
    timing: LinkTiming = Field(default_factory=LinkTiming)

    @model_validator(mode="after")
    def _bind(self) -> SimPlcParams:
        problem = bind_problem(self.host, self.allow_remote, "allow_remote: true")
        if problem:
            raise ValueError(problem)
        for net in self.write_clients:
            try:
                ipaddress.ip_network(net, strict=False)
            except ValueError:
                raise ValueError(f"write_clients: {net!r} is not an IP address or network") from None
        return self
