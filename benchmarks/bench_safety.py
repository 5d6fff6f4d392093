"""Guard reaction: how soon the protective stop follows the first bad sample, and what checking
every sample costs in the 2 ms control cycle, in the MuJoCo cell.

    OMP_NUM_THREADS=1 python -m benchmarks.bench_safety [--quick]

Reaction is counted in control cycles between the cycle whose sample breaks a rule and the cycle in
which `triggerProtectiveStop` is issued (target 0: the same cycle). The per-cycle cost of the guard is
printed beside a bare sensor read in the same process.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from benchmarks.common import Figure, print_table


class _Injecting:
    """Passes the sim sensor's samples through, then breaks one rule at a given cycle."""

    def __init__(self, inner, fault: str, at_cycle: int):
        self.inner, self.fault, self.at = inner, fault, at_cycle
        self.rated_range, self.overload_range = inner.rated_range, inner.overload_range
        self.n = 0
        self.frozen = None

    def read(self):
        s = self.inner.read()
        self.n += 1
        if self.n < self.at:
            return s
        if self.fault == "spike":
            return dataclasses.replace(s, wrench=s.wrench + np.array([0, 0, 90.0, 0, 0, 0]))
        if self.fault == "nan":
            return dataclasses.replace(s, wrench=np.full(6, np.nan))
        if self.fault == "status":
            return dataclasses.replace(s, status=0x4000)
        if self.fault == "lost":
            raise ConnectionError("Net F/T stream lost")
        if self.fault == "dropout":
            self.frozen = self.frozen or s
            return self.frozen
        return s


def reaction_cycles(fault: str, at_cycle: int = 50, seed: int = 0) -> int:
    from earphone_plugins.safety.guard import GuardParams, WrenchGuard
    from earphone_plugins.sim.cell import make_cell
    from pipeline_core.context import RunState
    from pipeline_core.errors import SafetyStop

    cell = make_cell(seed)
    try:
        sensor = _Injecting(cell.ft_sensor, fault, at_cycle)
        guard = WrenchGuard(GuardParams(), cell.robot, sensor, RunState())
        stop_cycle = None
        real_trigger = cell.robot.triggerProtectiveStop
        cycle = 0  # the control cycle now running: trigger() records it

        def trigger():
            nonlocal stop_cycle
            stop_cycle = cycle
            return real_trigger()

        cell.robot.triggerProtectiveStop = trigger
        bad_from = at_cycle
        try:
            for n in range(1, at_cycle + 400):
                cycle = n
                t0 = cell.robot.initPeriod()
                guard.read()
                cell.robot.waitPeriod(t0)
        except SafetyStop:
            pass
        if fault == "dropout":  # the rule is a timeout: count from when the stream went stale + timeout
            bad_from = at_cycle + int(round(guard.params.stale_timeout_s / cell.robot.control_period_s))
        return -1 if stop_cycle is None else stop_cycle - bad_from
    finally:
        cell.world.close()


def check_cost_us(n: int) -> tuple[float, float]:
    from earphone_plugins.safety.guard import GuardParams, WrenchGuard
    from earphone_plugins.sim.cell import make_cell
    from pipeline_core.context import RunState

    cell = make_cell(1)
    try:
        guard = WrenchGuard(GuardParams(), cell.robot, cell.ft_sensor, RunState())
        bare, guarded = [], []
        for _ in range(n):
            t0 = cell.robot.initPeriod()
            a = time.perf_counter()
            cell.ft_sensor.read()
            b = time.perf_counter()
            guard.read()
            c = time.perf_counter()
            bare.append(b - a)
            guarded.append(c - b)
            cell.robot.waitPeriod(t0)
        return 1e6 * float(np.median(guarded)), 1e6 * float(np.median(bare))
    finally:
        cell.world.close()


def collect(quick: bool = False) -> list[Figure]:
    figs = []
    for fault in ("spike", "nan", "status", "lost", "dropout"):
        c = reaction_cycles(fault)
        figs.append(Figure("safety", f"{fault}: cycles from bad sample to protective stop", float(c), "cycles",
                           target="0 (same cycle)"))
    g, b = check_cost_us(300 if quick else 3000)
    figs.append(Figure("safety", "guard.read per cycle (read + every rule), median", g, "µs",
                       "bare sensor read", b, target="<< 2000 µs cycle"))
    return figs


def main() -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.bench_safety")
    ap.add_argument("--quick", action="store_true")
    print_table(collect(ap.parse_args().quick), "guard reaction")


if __name__ == "__main__":
    main()
