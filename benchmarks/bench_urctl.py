"""The UR backend through the real ur_rtde against the controller emulator, at both control rates:

* streamed speedL commands the control script read / commands sent, through ``UrRtdeRobot`` (must be 1.0)
  beside the same stream through plain ``RTDEControlInterface`` (the baseline, same emulator, same run);
* the round trip per command type (ur_rtde's call, client side; a streamed command: arrival to the script's
  read, emulator side);
* faults while the arm streams (protective stop, e-stop, stopped program, speed slider 50 %, the emulator
  killed): the time until the backend raises the InfrastructureError (exit 3) naming it (target < 0.5 s).

    OMP_NUM_THREADS=1 python -m benchmarks.bench_urctl [--quick]

On a loaded machine the emulator runs slower than real time (its late cycles are printed): commands sent
faster than it cycles overwrite each other as they would on a controller, and the ratio drops below 1.0.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from benchmarks.common import Figure, print_table

FAULTS = {  # name -> (console fault, value, the words the error must contain)
    "protective stop": ("protective_stop", None, "protective stop"),
    "e-stop": ("estop", None, "emergency stop"),
    "stopped program": ("stop_program", None, "control script not running"),
    "speed slider 50 %": ("speed_slider", 0.5, "speed slider at 50%"),
    "emulator killed": (None, None, "lost the RTDE connection"),
}


def _stream_ratio(emu, robot, n: int, plain: bool) -> float:
    name = "speedL"
    before = emu.stats()["stats"]["streaming"].get(name, {"executed": 0})["executed"]
    c = robot.rtde_c
    with robot.lock:  # the plain stream: the backend's watchdog kicker must not send in between
        for k in range(n):
            t = c.initPeriod()
            v = [0.0, 0.0, 0.002 * (1 if (k // 50) % 2 == 0 else -1), 0.0, 0.0, 0.0]
            if plain:
                c.speedL(v, 0.5, 0.0)
            else:
                robot.speedL(v, 0.5, 0.0)
            c.waitPeriod(t)
        if plain:
            c.speedStop(2.0)
        else:
            robot.stopL(2.0)
    after = emu.stats()["stats"]["streaming"].get(name, {"executed": 0})["executed"]
    return (after - before) / n


def _latencies(robot, reps: int) -> dict[str, float]:
    c = robot.rtde_c
    q, pose = robot.getActualQ(), robot.getActualTCPPose()
    calls = {"getInverseKinematics": lambda: c.getInverseKinematics(pose, q),
             "getForwardKinematics": lambda: c.getForwardKinematics(q, robot.tcp_offset),
             "isSteady": c.isSteady, "zeroFtSensor": c.zeroFtSensor,
             "moveL (async, sent)": lambda: c.moveL(pose, 0.05, 0.5, True)}
    out = {}
    for name, fn in calls.items():
        ts = []
        for _ in range(reps):
            with robot.lock:
                t0 = time.perf_counter()
                fn()
                ts.append(time.perf_counter() - t0)
        out[name] = float(np.median(ts)) * 1e3
    return out


def _fault_time(emu, robot, fault: str) -> tuple[float | None, str]:
    from pipeline_core.errors import InfrastructureError

    console, value, words = FAULTS[fault]
    t_fault = None
    try:
        for k in range(20000):
            if k == 20:
                t_fault = time.monotonic()
                if console is None:
                    emu.kill()
                else:
                    emu.fault(console, value)
            t = robot.initPeriod()
            robot.speedL([0.0] * 6, 0.5)
            robot.waitPeriod(t)
    except InfrastructureError as exc:
        dt = time.monotonic() - t_fault if t_fault else None
        return dt, ("" if words in str(exc) else f"unexpected message: {exc}")
    return None, "no error"


def _bounded(fn, timeout_s: float) -> tuple[float | None, str]:
    """``fn()`` in a thread; (None, why) when it does not return in time (a call hanging inside ur_rtde)."""
    import threading

    out: list = []
    th = threading.Thread(target=lambda: out.append(fn()), daemon=True)
    th.start()
    th.join(timeout_s)
    if not out:
        return None, f"no error within {timeout_s:g} s: the call hangs inside ur_rtde (its reconnect loop)"
    return out[0]


def run(series: str, quick: bool) -> list[Figure]:
    from earphone_plugins.cellio.params import UrRtdeParams
    from earphone_plugins.cellio.ur_robot import UrRtdeRobot
    from earphone_plugins.cellio.urctl.process import EmulatorProcess, loopback_for

    area = f"urctl {series}"
    n = 150 if quick else 1000
    figs: list[Figure] = []
    emu = EmulatorProcess(series, loopback_for(os.getpid() + (11 if series == "cb3" else 13)))
    emu.ask("quick_unlock")
    # a 2 Hz watchdog: on a loaded machine the emulator's 10 Hz one trips inside the latency loop (open)
    params = UrRtdeParams(host=emu.host, move_timeout_margin_s=30.0, watchdog_min_hz=2.0)
    robot = UrRtdeRobot(params)
    try:
        robot.moveL(robot.getActualTCPPose(), 0.05, 0.5)  # arms the watchdog
        ratio = _stream_ratio(emu, robot, n, plain=False)
        base = _stream_ratio(emu, robot, n, plain=True)
        figs.append(Figure(area, "speedL read/sent, UrRtdeRobot", ratio, "ratio", "plain RTDEControlInterface",
                           base, better="higher", target="1.0"))
        delay = emu.stats()["stats"]["streaming"]["speedL"]["delay_ms_median"]
        figs.append(Figure(area, "speedL arrival to script read (median)", delay, "ms", target="< 1 period"))
        try:
            lat = _latencies(robot, 5 if quick else 30)
        except RuntimeError as exc:
            raise RuntimeError(f"{exc}; the emulator's log: {emu.messages()}") from None
        for name, ms in lat.items():
            figs.append(Figure(area, f"{name} round trip (median)", ms, "ms"))
        late = emu.stats()
        figs.append(Figure(area, "emulator late cycles", late["late_cycles"] / max(late["cycles"], 1), "fraction",
                           target="0 on an idle machine"))
        robot.close()
        for fault in FAULTS:
            robot = UrRtdeRobot(params)
            dt, problem = _bounded(lambda f=fault, rb=robot: _fault_time(emu, rb, f), 5.0)
            figs.append(Figure(area, f"fault: {fault} -> exit 3" + (f" ({problem})" if problem else ""), dt, "s",
                               target="< 0.5 s"))
            if FAULTS[fault][0] is None:
                break  # the emulator is gone (and the robot's call may still hang in ur_rtde)
            robot.close()
            _recover(emu, FAULTS[fault][0])
    finally:
        if emu.proc.poll() is None:
            robot.close()
        emu.close()
    return figs


def _recover(emu, console: str) -> None:
    import dashboard_client

    if console == "speed_slider":
        emu.fault("speed_slider", 1.0)
    if console == "estop":
        emu.fault("estop_release")
    d = dashboard_client.DashboardClient(emu.host)
    d.connect()
    d.unlockProtectiveStop()
    if console == "estop":
        d.powerOn()
        d.brakeRelease()
    d.disconnect()


def collect(quick: bool = False) -> list[Figure]:
    try:
        import rtde_control  # noqa: F401 - needed by the benchmark
    except ImportError:
        return []
    return run("cb3", quick) + run("e-series", quick)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    print_table(collect(a.quick), "UR backend against the controller emulator")
    sys.stdout.flush()
    os._exit(0)  # a call left hanging in ur_rtde's reconnect loop must not hold the interpreter
