"""Scan parameters checked for what they mean: a pass's memory is known before it starts and bounded
(limit scan_bytes), an axis speed is a finite speed a ball screw can run."""

from __future__ import annotations

import subprocess
import sys

import pytest
from hostile_helpers import ROOT, assert_refused, run_limited
from pydantic import ValidationError

from earphone_plugins.gige.params import GigeProfilerParams
from earphone_plugins.sim.params import SCAN_BYTES_PER_RAY, SimLaserParams

SCAN = str(ROOT / "recipes" / "sim_scan.yaml")


def test_a_pitch_of_a_nanometre_is_refused_before_any_memory_is_taken():
    r = run_limited(["run", SCAN, "--set", "cell.line_scanner.params.profile_pitch_mm=1e-9", "--out", "-"],
                    as_mb=2048)
    assert_refused(r, "cell.line_scanner.params", "72000000001 profiles of n_px = 2048 rays",
                   "limit scan_bytes", "EARPHONE_CELL_LIMIT_SCAN_BYTES", peak_mb=64)
    assert "MemoryError" not in r.stderr


@pytest.mark.parametrize("value", [".inf", ".nan", "0", "-5", "1e6"])
def test_a_scan_speed_that_is_no_speed_is_refused(value):
    r = run_limited(["validate", SCAN, "--set", f"cell.line_scanner.params.scan_speed_mm_s={value}"], as_mb=None)
    assert_refused(r, "cell.line_scanner.params.scan_speed_mm_s")


def test_the_limit_is_the_environments(monkeypatch):
    p = SimLaserParams(profile_pitch_mm=0.1)
    monkeypatch.setenv("EARPHONE_CELL_LIMIT_SCAN_BYTES", str(p.pass_bytes() - 1))
    with pytest.raises(ValidationError, match=r"721 profiles of n_px = 2048 rays"):
        SimLaserParams(profile_pitch_mm=0.1)
    monkeypatch.setenv("EARPHONE_CELL_LIMIT_SCAN_BYTES", str(p.pass_bytes()))
    assert SimLaserParams(profile_pitch_mm=0.1).pass_bytes() == 721 * 2048 * SCAN_BYTES_PER_RAY


@pytest.mark.parametrize("field, value", [("scan_speed_mm_s", float("inf")), ("scan_speed_mm_s", float("nan")),
                                          ("profile_pitch_mm", float("inf")), ("profile_pitch_mm", 0.0)])
def test_gige_profiler_refuses_the_same(field, value):
    with pytest.raises(ValidationError, match=field):
        GigeProfilerParams(**{field: value})


_MEASURE = """
import sys
sys.path.insert(0, {tests!r})
from sim_helpers import make_cell
from earphone_plugins.sim.laser import SimLaser
from earphone_plugins.sim.params import SimLaserParams
def hwm():
    return next(int(x.split()[1]) for x in open('/proc/self/status') if x.startswith('VmHWM')) * 1024
world, _, _ = make_cell()
SimLaser(SimLaserParams(profile_pitch_mm=2.0), world).scan()  # imports and first-use allocations
before = hwm()
p = SimLaserParams(profile_pitch_mm=0.05, n_px=1024)
scan = SimLaser(p, world).scan()
print(hwm() - before, p.pass_bytes(), scan.profiles_z_mm.size)
"""


def test_a_pass_stays_within_its_estimate():
    out = subprocess.run([sys.executable, "-c", _MEASURE.format(tests=str(ROOT / "tests"))], capture_output=True,
                         text=True, timeout=120, env={"OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr[-2000:]
    used, estimate, rays = (int(v) for v in out.stdout.split()[-3:])
    assert rays == 1441 * 1024
    assert used <= estimate, (used, estimate)
