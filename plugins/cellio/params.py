"""Parameter models of the cellio backends (light: pydantic only)."""

from __future__ import annotations

import ipaddress
from typing import Literal

from pydantic import Field, model_validator

from pipeline_core.params import StrictModel

from .netft_config import COUNTS_PER_UNIT_RANGE
from .regmap import RegisterMap

#: a dead peer must be reported within this (pymodbus defaults take ~12 s)
DEAD_PEER_BUDGET_S = 0.5


class Endpoint(StrictModel):
    """One Modbus TCP server on the line."""

    host: str = Field(description="IP address or host name of the device")
    port: int = Field(502, ge=1, le=65535, description="Modbus TCP port")
    unit_id: int = Field(1, ge=0, le=255, description="Modbus unit (device) id")


class LinkTiming(StrictModel):
    """Timeouts of the PC's Modbus clients; defaults report a dead peer within 0.5 s."""

    timeout_s: float = Field(0.15, gt=0, le=DEAD_PEER_BUDGET_S, description="reply timeout of one request")
    retries: int = Field(1, ge=0, le=3, description="resends of a request that got no reply")
    reconnect_attempts: int = Field(3, ge=0, le=10, description="reconnects after a dropped connection")
    reconnect_backoff_s: float = Field(0.02, gt=0, le=1.0, description="first reconnect delay; doubles each attempt")
    poll_s: float = Field(0.002, ge=0, le=0.1, description="pause between polls while waiting for a peer")
    heartbeat_timeout_s: float = Field(3.0, gt=0, le=30,
                                       description="a peer heartbeat unchanged this long is dead (3 periods at 1 Hz)")
    handshake_timeout_s: float = Field(1.0, gt=0, le=30, description="time a peer may take to acknowledge")
    pc_heartbeat_period_s: float = Field(0.1, ge=0.01, le=0.2, description="the PC increments pc_heartbeat on "
                                         "the master and slave PLC this often (its own connections, a thread); "
                                         "the PLCs stop the line when it stays unchanged (docs/register_map.md)")

    @model_validator(mode="after")
    def _budget(self) -> LinkTiming:
        worst = self.timeout_s * (self.retries + 1)
        if worst > DEAD_PEER_BUDGET_S + 1e-9:
            raise ValueError(f"timeout_s x (retries + 1) = {worst:.3f} s; a silent peer must be detected "
                             f"within {DEAD_PEER_BUDGET_S} s")
        return self


class ModbusPlcParams(StrictModel):
    """Real PLCs and the UR controller's Modbus server, by address."""

    master: Endpoint = Field(description="master (line) PLC")
    slave: Endpoint = Field(description="slave PLC driving the scanner's ball screw")
    robot: Endpoint | None = Field(
        None, description="UR controller Modbus server (port 502) for a robot program that takes the poses "
        "from its registers; None (the default): the PC drives the arm through ur_rtde and is the PLCs' only "
        "client, the poses stay on the PC (docs/hardware.md)")
    register_map: RegisterMap = Field(default_factory=RegisterMap)
    timing: LinkTiming = Field(default_factory=LinkTiming)


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def bind_problem(host: str, allowed: bool, option: str) -> str | None:
    """Why binding ``host`` is refused (None: loopback, or a non-loopback bind explicitly allowed)."""
    if is_loopback(host) or allowed:
        return None
    return (f"host {host!r} is not loopback: the simulated servers would be reachable from the network; "
            f"set {option} to bind it")


MAX_HTTP_TIMEOUT_S = 10.0  # the longest a request to the Net F/T box may take


class NetFtParams(StrictModel):
    """ATI Net F/T box streaming RDT over UDP, configured from its netftapi2.xml."""

    host: str = Field(description="IP address of the Net F/T box")
    port: int = Field(49152, ge=1, le=65535, description="RDT UDP port")
    http_port: int = Field(80, ge=1, le=65535, description="the box's web server (netftapi2.xml, CGI pages)")
    counts_per_force: float | None = Field(None, ge=COUNTS_PER_UNIT_RANGE[0], le=COUNTS_PER_UNIT_RANGE[1],
                                           description="cfgcpf (1..1e9); None = read netftapi2.xml")
    counts_per_torque: float | None = Field(None, ge=COUNTS_PER_UNIT_RANGE[0], le=COUNTS_PER_UNIT_RANGE[1],
                                            description="cfgcpt (1..1e9); None = read netftapi2.xml")
    force_units: str = Field("N", description="with both counts given (no HTTP): the box's force unit "
                             "(N, lbf, klbf, kN, kgf, gf); otherwise read from the box")
    torque_units: str = Field("N-m", description="with both counts given (no HTTP): the box's torque unit "
                              "(N-m, N-mm, lbf-in, lbf-ft, kgf-cm, kN-m); otherwise read from the box")
    config_url: str | None = Field(None, description="default http://HOST:HTTP_PORT/netftapi2.xml")
    http_timeout_s: float = Field(1.0, gt=0, le=MAX_HTTP_TIMEOUT_S, description="each HTTP request to the box "
                                  "as a whole (connect, headers and body) ends within this")
    rdt_rate_hz: int | None = Field(None, ge=1, le=7000, description="set the box's RDT output rate "
                                    "(comm.cgi comrdtrate) at start when it differs; None: leave it")
    user_filter: int | None = Field(None, ge=0, le=20, description="set the box's low-pass filter setting "
                                    "(setting.cgi setuserfilter, 0 = none) at start when it differs; None: leave")
    allow_tool_transform: bool = Field(
        False, description="accept a box that applies a tool transform (cfgtfx not zero); the executor's "
        "tool.tcp_in_sensor_mm and tool.sensor_yaw_deg must then be given in the transformed frame")
    sensor_model: str = Field("gamma_si_130_10", description="rated and overload ranges by model "
                              "(gamma_si_130_10) or custom (rated_range and overload_range below)")
    rated_range: list[float] | None = Field(None, min_length=6, max_length=6,
                                            description="custom: rated range per axis (N, N·m)")
    overload_range: list[float] | None = Field(None, min_length=6, max_length=6,
                                               description="custom: overload range per axis (N, N·m)")
    rating_tolerance: float = Field(0.02, ge=0, le=0.5, description="the box's calibration rating (cfgmr) may "
                                    "differ from the model's rated range by this fraction; more is refused")
    overload_status_mask: int = Field(
        0x00030000, ge=0, le=0xFFFFFFFF, description="RDT status bits that mean overload / gage saturation "
        "(WrenchSample.overload); any nonzero status word is still a sensor fault")
    start_timeout_s: float = Field(0.3, gt=0, le=5, description="first record must arrive within this")
    stale_timeout_s: float = Field(0.05, gt=0, le=1, description="newest record older than this: stream lost")
    start_repeats: int = Field(3, ge=1, le=10, description="start-streaming requests sent (UDP may lose one)")
    loss_window: int = Field(1000, ge=10, le=1_000_000, description="records per loss-rate window")
    max_loss_fraction: float = Field(0.05, gt=0, le=1, description="more lost records per window: stream unusable")
    bias_on_start: bool = Field(False, description="send the software-bias command after the stream starts")

    @model_validator(mode="after")
    def _model(self) -> NetFtParams:
        from .netft_models import SENSOR_MODELS

        if self.sensor_model == "custom":
            if self.rated_range is None or self.overload_range is None:
                raise ValueError("sensor_model custom needs rated_range and overload_range (6 values each)")
            if any(not 0 < r < o for r, o in zip(self.rated_range, self.overload_range)):
                raise ValueError("rated_range and overload_range: each axis needs 0 < rated < overload")
        elif self.sensor_model not in SENSOR_MODELS:
            raise ValueError(f"sensor_model {self.sensor_model!r} is not one of {sorted(SENSOR_MODELS)} or custom")
        elif self.rated_range is not None or self.overload_range is not None:
            raise ValueError("rated_range / overload_range are for sensor_model: custom")
        return self


class UrRtdeParams(StrictModel):
    """A UR robot through ur_rtde (RTDE control, receive and IO interfaces, and the dashboard server)."""

    host: str = Field(description="robot IP (Remote Control mode on PolyScope >= 5.6; URSim: 127.0.0.1)")
    controller: Literal["auto", "cb3", "e_series"] = Field(
        "auto", description="controller generation; auto: read from the dashboard server (PolyScope 3.x = CB3, "
        "5.x = e-Series). Named: used when the dashboard does not answer, refused when it disagrees")
    control_rate_hz: Literal[125, 500] | None = Field(
        None, description="RTDE control rate the recipe was written for; None: the controller's (CB3 125 Hz, "
        "e-Series 500 Hz). Refused when it disagrees with the controller")
    dashboard_port: int = Field(29999, ge=1, le=65535, description="the controller's dashboard server")
    dashboard_timeout_s: float = Field(2.0, gt=0, le=10, description="dashboard connect timeout")
    use_ext_ur_cap: bool = Field(
        False, description="FLAG_USE_EXT_UR_CAP: the control script runs inside the External Control URCap's "
        "program node (the PolyScope program keeps running) instead of replacing the running program")
    ur_cap_port: int = Field(50002, ge=1, le=65535, description="External Control URCap port")
    upper_range_registers: bool = Field(
        False, description="ur_rtde uses the upper RTDE registers (24-47), leaving 0-23 to a PolyScope program")
    speed_slider: Literal["refuse", "scale"] = Field(
        "refuse", description="pendant speed slider below 100 %: refuse (the run does not start, a change "
        "during it stops the arm) or scale (move timeouts stretched by 1 / fraction, down to min_speed_fraction)")
    min_speed_fraction: float = Field(0.25, gt=0, le=1, description="speed_slider: scale refuses below this")
    watchdog_min_hz: float = Field(10.0, ge=0, le=500,
                                   description="from the first motion on, the controller stops unless kicked "
                                   "this often; 0 = off")
    move_timeout_margin_s: float = Field(2.0, gt=0, le=60, description="a move may exceed its nominal time by this")
    position_tolerance_m: float = Field(2e-4, gt=0, le=0.01, description="a move is done within this of the target")
    joint_tolerance_rad: float = Field(2e-3, gt=0, le=0.1, description="a joint move is done within this")
    force_mode_damping: float = Field(0.005, ge=0, le=1, description="forceModeSetDamping before entering forceMode")
    force_mode_gain_scaling: float = Field(1.0, ge=0, le=2, description="forceModeSetGainScaling before forceMode")
    payload_kg: float | None = Field(None, ge=0, le=5, description="setPayload mass at connect (None: leave)")
    payload_cog_m: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0], min_length=3, max_length=3)
    contact_force_n: float = Field(10.0, gt=0, le=200, description="CB3 moveUntilContact (run by the PC on the "
                                   "controller's wrench estimate): contact above this force against the motion")
    contact_timeout_s: float = Field(10.0, gt=0, le=120, description="moveUntilContact gives up after this")
    data_timeout_s: float = Field(0.3, gt=0, le=5, description="the controller's data packages stopping this "
                                  "long before a motion call is a lost connection (checked on the timestamp)")
