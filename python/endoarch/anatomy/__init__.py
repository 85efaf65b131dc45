"""Aortic arch anatomy: parametric generator, lumen mesh, centerline paths (millimetres).

Knows nothing about the physics: only numpy/scipy here at import time; scikit-image,
trimesh and matplotlib are imported where meshing, I/O or drawing need them.
"""

from .arch import AorticArch, Branch
from .arch_types import ARCH_TYPES, PAPER_ARCH_TYPES, SUPRA_AORTIC, VALID_ARCH_TYPES
from .distribution import GeometryDistribution
from .meshing import LumenMesh

__all__ = ["AorticArch", "Branch", "GeometryDistribution", "LumenMesh", "ARCH_TYPES",
           "PAPER_ARCH_TYPES", "SUPRA_AORTIC", "VALID_ARCH_TYPES"]
