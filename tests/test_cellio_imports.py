"""The cellio plugin (and the sim plugin's simulated PLCs) register on a machine without pymodbus or ur_rtde, and
say what to install."""

from __future__ import annotations

import subprocess
import sys

CODE = """
import sys
for name in ("pymodbus", "rtde_control", "rtde_receive", "rtde_io"):
    sys.modules[name] = None  # import fails as if not installed
from pipeline_core.plugins import load_plugins
reg = load_plugins().registry
print(sorted(n for (k, n), i in reg.backends.items() if i.provider.startswith(("cellio", "sim")) and k == "plc"
             or i.provider.startswith("cellio")))
from earphone_plugins.cellio.backends import make_ur_rtde
from earphone_plugins.cellio.params import UrRtdeParams
from earphone_plugins.sim.backends import make_sim_plc
from earphone_plugins.sim.plc.params import SimPlcParams
for make, params in ((make_sim_plc, SimPlcParams()), (make_ur_rtde, UrRtdeParams(host="10.0.0.5"))):
    try:
        make(params, None)
    except Exception as exc:
        print(type(exc).__name__, exc)
print(sorted(m for m in sys.modules if m.startswith(("pymodbus", "rtde")) and sys.modules[m] is not None))
"""


def test_registers_without_pymodbus_or_ur_rtde_and_names_the_extra():
    r = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert lines[0] == "['modbus_plc', 'netft', 'sim_plc', 'ur_rtde']"
    assert lines[1].startswith("InfrastructureError pymodbus is not installed; pip install 'earphone-cell[cellio]'")
    assert lines[2].startswith("InfrastructureError ur_rtde is not installed")
    assert lines[3] == "[]"
