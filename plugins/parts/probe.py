"""The taught point contact (paper Fig. 6), shared by ``pipeline teach`` and phase II's probes.

Not a plugin (no hooks): the learning plugin records contacts with these values and the assembly
plugin probes with the same ones, so the regressor sees at run time the contact it was taught.
Both recipes' blocks nest it as ``probe:`` (``stages.<executor>.params.probe``, ``--teach probe.KEY=V``).
"""

from __future__ import annotations

from pydantic import Field

from pipeline_core.params import StrictModel


class ProbeParams(StrictModel):
    """The point contact as taught: the horn tilted by ``tilt_deg`` so its rim on one side goes down,
    pressed on the housing's top face with ``force_n``. The wrench is the tared sensor reading, torque about
    the sensor origin, in the sensor axes (= the tool axes)."""

    tilt_deg: float = Field(3.0, gt=0, le=10, description="tilt of the horn into point contact (Fig. 6), about "
                            "an axis in the tool's xy plane; phase II re-probes at 1.5x")
    force_n: float = Field(5.0, gt=0, le=50, description="|F| at which the contact is recorded (teach: the "
                           "descent's end, then held; phase II: the axial force held while probing)")


__all__ = ["ProbeParams"]
