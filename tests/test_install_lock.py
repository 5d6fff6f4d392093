"""The environment the tests run in is the lock: every installed distribution is in uv.lock at exactly the
installed version (docs/install.md). A package installed by hand, or a resolve that drifted, fails here."""

from __future__ import annotations

import re
import sys
import tomllib
from importlib import metadata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _locked() -> dict[str, set[str]]:
    lock = tomllib.loads((ROOT / "uv.lock").read_text())
    out: dict[str, set[str]] = {}
    for p in lock["package"]:
        out.setdefault(_norm(p["name"]), set()).add(p["version"])
    return out


def test_every_installed_distribution_is_the_locked_version():
    if Path(sys.prefix).resolve() != (ROOT / ".venv").resolve():
        pytest.skip("not run from the project's .venv (bash scripts/bootstrap.sh test makes it from uv.lock)")
    locked = _locked()
    off = []
    for dist in metadata.distributions():
        name = _norm(dist.metadata["Name"])
        if name not in locked:
            off.append(f"{name} {dist.version}: not in uv.lock")
        elif dist.version not in locked[name]:
            off.append(f"{name} {dist.version}: uv.lock has {', '.join(sorted(locked[name]))}")
    assert not off, "the environment is not the lock:\n" + "\n".join(off)


def test_the_lock_pins_every_package_with_hashes():
    lock = tomllib.loads((ROOT / "uv.lock").read_text())
    missing = [p["name"] for p in lock["package"]
               if p.get("source", {}).get("registry")
               and not all(f.get("hash") for f in [*p.get("wheels", []), *([p["sdist"]] if "sdist" in p else [])])]
    assert not missing, missing
    assert {"ray", "mujoco", "open3d-cpu", "pymodbus", "ur-rtde"} <= {p["name"] for p in lock["package"]}
