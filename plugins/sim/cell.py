"""Build a simulated cell outside a recipe run (tests, benchmarks, teaching scripts)."""

from __future__ import annotations

from dataclasses import dataclass

from pipeline_core.variant import Variant

from .params import SimGammaParams, SimLaserParams, SimUR5Params


@dataclass
class SimBackends:
    """A world and the three sim backends built on it (the PLCs' ``SimCell`` is :mod:`.plc.cell`)."""

    world: object
    robot: object
    ft_sensor: object
    line_scanner: object


def make_cell(seed: int = 0, variant: Variant | None = None, robot: dict | None = None, ft: dict | None = None,
              laser: dict | None = None, first_brace: int = 0) -> SimBackends:
    """World + sim_ur5 + sim_gamma + sim_laser from plain dicts of their params (as in a recipe);
    ``first_brace``: the brace at the stop (as ``line.first_brace``)."""
    from .ftsensor import SimGamma
    from .laser import SimLaser
    from .robot import SimUR5
    from .world import SimWorld

    p = SimUR5Params(**(robot or {}))
    lp = SimLaserParams(**(laser or {}))
    world = SimWorld(p, variant or Variant(), seed, first_brace=first_brace, laser=lp)
    return SimBackends(world, SimUR5(p, world), SimGamma(SimGammaParams(**(ft or {})), world), SimLaser(lp, world))
