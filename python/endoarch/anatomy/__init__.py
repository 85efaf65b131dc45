"""Aortic arch anatomy: parametric generator, lumen mesh, centerline paths (millimetres).

Knows nothing about the physics: only numpy/scipy here at import time; scikit-image,
trimesh and matplotlib are imported where meshing, I/O or drawing need them.

Modules, each importing only those before it: ``arch_types`` (the generator's tables),
``spline``, ``tree`` (:class:`Branch`), ``paths`` (centerline graph), ``frames`` (the LAO view),
``surface`` (:class:`LumenMesh` and its files), ``centerlines`` (centerline files), ``meshing``
(lumen surface from centerlines), ``arch`` (:class:`AorticArch`), ``distribution``, ``io`` (all
file I/O in one place) and ``drawing``.
"""

from .arch import AorticArch, Branch
from .arch_types import ARCH_TYPES, PAPER_ARCH_TYPES, SUPRA_AORTIC, VALID_ARCH_TYPES
from .distribution import GeometryDistribution
from .meshing import LumenMesh

__all__ = ["AorticArch", "Branch", "GeometryDistribution", "LumenMesh", "ARCH_TYPES",
           "PAPER_ARCH_TYPES", "SUPRA_AORTIC", "VALID_ARCH_TYPES"]
