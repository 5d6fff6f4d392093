"""The UR controller's dashboard server (port 29999) through ur_rtde's ``DashboardClient``: which controller
it is (CB3 or e-Series, from the PolyScope version) and the operator's recovery commands."""

from __future__ import annotations

import re
from typing import Any, Literal

from pipeline_core.errors import InfrastructureError, UserInputError

Series = Literal["cb3", "e_series"]
#: RTDE control rate of each controller generation (Hz): the rate its control script runs at
CONTROL_RATE_HZ: dict[str, int] = {"cb3": 125, "e_series": 500}
SERIES_NAME = {"cb3": "CB3", "e_series": "e-Series"}

#: dashboard commands offered as ``pipeline robot ...``: subcommand -> (the dashboard command, the start of the
#: reply UR documents for success, the robot modes that show it took effect (empty: none to wait for), what)
COMMANDS: dict[str, tuple[str, str, tuple[str, ...], str]] = {
    "power-on": ("power on", "Powering on", ("IDLE", "RUNNING"), "power the arm on (it then idles with the brakes on)"),
    "brake-release": ("brake release", "Brake releasing", ("RUNNING",),
                      "release the brakes (the arm may move slightly)"),
    "unlock-protective-stop": ("unlock protective stop", "Protective stop releasing", (),
                               "clear a protective stop once its cause is gone"),
    "close-safety-popup": ("close safety popup", "closing safety popup", (), "close the safety pop-up on the pendant"),
    "power-off": ("power off", "Powering off", ("POWER_OFF",), "power the arm off"),
}


def command(dash: Any, text: str, success: str, modes: tuple[str, ...], wait_s: float) -> str:
    """Send one dashboard command and check it: the controller's reply must be the documented success, and the
    robot mode must reach one of ``modes`` within ``wait_s``. The reply; InfrastructureError otherwise."""
    import time

    dash.send(text + "\n")
    reply = str(dash.receive()).strip()
    if not reply.lower().startswith(success.lower()):
        raise InfrastructureError(f"the controller refused {text!r}: {reply!r}")
    deadline = time.monotonic() + wait_s
    mode = ""
    while modes:
        mode = str(dash.robotmode()).strip()
        if any(mode.upper().endswith(m) for m in modes):
            break
        if time.monotonic() > deadline:
            raise InfrastructureError(f"the controller accepted {text!r} ({reply!r}) but the robot mode stayed "
                                      f"{mode!r} for {wait_s:g} s (an emergency stop pressed? the pendant in "
                                      f"local control?)")
        time.sleep(0.1)
    return reply


def dashboard_class() -> Any:
    """ur_rtde's DashboardClient (tests replace this function)."""
    try:
        import dashboard_client
    except ImportError as exc:
        raise InfrastructureError(f"ur_rtde is not installed ({exc}); pip install 'earphone-cell[hardware]'") from None
    return dashboard_client.DashboardClient


def open_dashboard(cls: Any, host: str, port: int = 29999, timeout_s: float = 2.0) -> Any:
    """A connected DashboardClient; InfrastructureError naming the address otherwise."""
    dash = cls(host, port, False)
    try:
        dash.connect(int(timeout_s * 1000))
    except RuntimeError as exc:
        raise InfrastructureError(f"UR dashboard server at {host}:{port}: cannot connect ({exc}); is the "
                                  f"controller on and reachable?") from None
    return dash


def series_of_version(version: str) -> Series | None:
    """'URSoftware 3.15.7.106331 (...)' -> cb3; 5.x (and PolyScope X, 10.x) -> e_series; None if unreadable."""
    m = re.search(r"(\d+)\.(\d+)", version or "")
    if not m:
        return None
    major = int(m.group(1))
    if major == 3:
        return "cb3"
    if major >= 5:
        return "e_series"
    return None


def controller_series(dash: Any) -> tuple[Series | None, str]:
    """(series, the PolyScope version text) read from a connected dashboard."""
    try:
        version = str(dash.polyscopeVersion()).strip()
    except RuntimeError as exc:
        return None, f"(polyscopeVersion failed: {exc})"
    return series_of_version(version), version


def status_lines(dash: Any) -> list[tuple[str, str]]:
    """What ``pipeline robot status`` prints: each query the controller answers (CB3 lacks some)."""
    out = []
    for label, method in (("PolyScope", "polyscopeVersion"), ("model", "getRobotModel"),
                          ("serial", "getSerialNumber"), ("robot mode", "robotmode"),
                          ("safety", "safetystatus"), ("program", "programState"),
                          ("loaded program", "getLoadedProgram"), ("remote control", "isInRemoteControl")):
        try:
            value = getattr(dash, method)()
        except (RuntimeError, AttributeError) as exc:
            value = f"(not answered: {exc})"
        out.append((label, str(value).strip()))
    series = series_of_version(out[0][1])
    out.insert(1, ("controller", f"{SERIES_NAME[series]}, RTDE at {CONTROL_RATE_HZ[series]} Hz" if series
                   else "unknown (set cell.robot.params.controller)"))
    return out


def controller_of(p: Any, dashboard_cls: Any, label: str) -> tuple[str, str]:
    """(series, PolyScope version) from the dashboard, checked against the recipe's controller and rate."""
    version, read = "", None
    try:
        dash = open_dashboard(dashboard_cls, p.host, p.dashboard_port, p.dashboard_timeout_s)
    except InfrastructureError as exc:
        if p.controller == "auto":
            raise InfrastructureError(f"{exc}; the control rate comes from it: name the controller "
                                      f"(cell.robot.params.controller: cb3 or e_series) to run without") from None
    else:
        try:
            read, version = controller_series(dash)
        finally:
            dash.disconnect()
        if read is None and p.controller == "auto":
            raise InfrastructureError(f"{label}: cannot tell CB3 from e-Series by the PolyScope version "
                                      f"{version!r}; set cell.robot.params.controller")
    if p.controller != "auto" and read is not None and read != p.controller:
        raise UserInputError(f"cell.robot.params.controller: {p.controller}, but the controller at {p.host} "
                             f"is a {SERIES_NAME[read]} (PolyScope {version})")
    series = read or p.controller
    rate = CONTROL_RATE_HZ[series]
    if p.control_rate_hz is not None and p.control_rate_hz != rate:
        raise UserInputError(
            f"cell.robot.params.control_rate_hz: {p.control_rate_hz} Hz, but the controller at {p.host} is a "
            f"{SERIES_NAME[series]}{f' (PolyScope {version})' if version else ''} and runs RTDE at "
            f"{rate} Hz: set control_rate_hz: {rate} (or leave it out) and check the recipe's timing")
    return series, version
