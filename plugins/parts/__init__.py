"""Part geometry shared by the simulated cell and the matcher: meshes in millimetres.

Not a plugin (no hooks): a library the sim and matching plugins both import, so the
surface the scanner sees and the model the matcher looks for come from one definition.
"""

from .geometry import (
    horn_mesh,
    housing_collision_boxes,
    housing_mesh,
    load_mesh_mm,
    part_mesh,
    side_sign,
)
from .mesh import TriMesh, box_mesh

__all__ = ["TriMesh", "box_mesh", "horn_mesh", "housing_collision_boxes", "housing_mesh", "load_mesh_mm", "part_mesh",
           "side_sign"]
