"""The aortic arch generator's parameter tables, as data (their sources: docs/paper.md).

Every length is in millimetres. Nothing here draws random numbers: :mod:`.arch` walks these
tables in a fixed order with one ``numpy.random.Generator``.

Conventions (see anatomy.md, "Sampling one control point"):

* A control point's position is ``start + N(pos_mean, pos_sd)`` per component, where
  ``start`` is the artery's first point on its parent (``(0, 0, 0)`` for the aorta). An axis
  flagged in ``pos_abs`` is absolute instead (the value is ``pos_mean`` exactly).
* Its derivative is ``normalise(N(dir_mean, dir_sd)) * N(magnitude)``. ``dir_mean=None``
  means "the unit tangent at the end of the parent artery" (RCCA V, RSA std / VI).
* Its diameter is ``ref + N(diameter)`` where ``ref`` is 0 (``"abs"``), the previous
  point's diameter (``"prev"``) or the parent's end diameter (``"parent_end"``).
* Its diameter derivative is ``N(d_diameter)``, or the parent's end diameter derivative
  when ``d_diameter == "parent_end"``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Union

Vec3 = tuple[float, float, float]
Normal = tuple[float, float]  # (mean, standard deviation)

#: Resampling step of the centerlines in mm (anatomy.md, "Frame and units").
AORTA_SPACING_MM = 2.0
BRANCH_SPACING_MM = 1.0


@dataclass(frozen=True)
class PointSpec:
    """How one spline control point is drawn (all lengths in mm)."""

    pos_mean: Vec3
    pos_sd: Vec3
    dir_mean: Vec3 | None
    dir_sd: Vec3
    magnitude: Normal
    diameter: Normal
    diameter_ref: Literal["abs", "prev", "parent_end"] = "abs"
    d_diameter: Union[Normal, Literal["parent_end"]] = (0.0, 0.0)
    pos_abs: tuple[bool, bool, bool] = (False, False, False)


_ZERO: Vec3 = (0.0, 0.0, 0.0)


def _start(dir_mean, dir_sd, magnitude, diameter=(10.0, 0.33), diameter_ref="abs",
           d_diameter=(0.0, 0.0)) -> PointSpec:
    """First point of a supra-aortic artery: exactly on its parent's centerline."""
    return PointSpec(_ZERO, _ZERO, dir_mean, dir_sd, magnitude, diameter, diameter_ref,
                     d_diameter)


def _end(pos_mean, pos_sd, dir_mean, dir_sd, magnitude, diameter, d_diameter=(0.0, 0.0),
         pos_abs=(False, False, False)) -> PointSpec:
    """Second point of a supra-aortic artery; its diameter is relative to the first's."""
    return PointSpec(pos_mean, pos_sd, dir_mean, dir_sd, magnitude, diameter, "prev",
                     d_diameter, pos_abs)


#: The aorta: four points, absolute positions (the start offset is the origin).
AORTA: tuple[PointSpec, ...] = (
    PointSpec((0, 0, 0), (0, 0, 0), (0, 0, 1), (0.1, 0, 0.3), (1.0, 0.1), (20, 1.0),
              "abs", (0.02, 0.005)),
    PointSpec((30, 0, 90), (2, 1, 3), (1, 0, 2), (0.4, 0.3, 0.2), (1.2, 0.15), (5, 0.7),
              "prev", (0.02, 0.005)),
    PointSpec((20, -40, 160), (1.5, 3, 2), (-4, -6, -0.5), (0.8, 1, 0.7), (1.4, 0.15),
              (7, 0.7), "prev", (0.07, 0.008)),
    PointSpec((-5, -60, 100), (1, 2, 1), (3, 4, -8), (0.3, 0.3, 0.5), (1.6, 0.15),
              (8, 0.7), "prev", (0.0, 0.0)),
)

_X_ABS = (True, False, False)
_Z_ABS = (False, False, True)

_LSA_START = _start((0.1, 0.1, 2), (0.1, 0.1, 0.3), (2.0, 0.4))
_RSA_AORTA_START = _LSA_START  # RSA IV and V leave the aorta like a standard LSA
_RCCA_END_STD = _end((0, 0, 230), (2, 2, 0), (0, 0, 1), (0.1, 0.1, 0), (1.5, 0.2),
                     (-1, 0.33), pos_abs=_Z_ABS)
_LCCA_END = _end((2, 8, 230), (1, 3, 0), (0, 0, 1), (0.2, 0.3, 0), (1.5, 0.2), (-0.5, 0.2),
                 pos_abs=_Z_ABS)
_TRUNK_END = _end((-20, 5, 45), (3, 2, 3), (-0.3, 0.3, 0.7), (0.3, 0.2, 0.3), (0.8, 0.1),
                  (-10, 0.7), (-0.1, 0.033))


def _lsa_end(y, z, dir_z=0.0) -> PointSpec:
    return _end((59, y, z), (0, 2, 2), (1, 0.3, dir_z), (0.2, 0.07, 0.15), (1.7, 0.4),
                (-1, 0.33), (-0.1, 0.03), pos_abs=_X_ABS)


def _rsa_end(y, z, dir_mean, dir_sd, sd_z=1.0) -> PointSpec:
    return _end((-57, y, z), (0, 2, sd_z), dir_mean, dir_sd, (1.5, 0.2), (0.0, 0.0),
                pos_abs=_X_ABS)


#: Two control points per supra-aortic artery variant (anatomy.md, second table).
ARTERY_VARIANTS: dict[str, tuple[PointSpec, PointSpec]] = {
    "bct": (_start((0, 0.1, 1), (0.7, 0.6, 0.3), (1.0, 0.1), (22, 1)), _TRUNK_END),
    "co": (_start((0, 0.6, 1), (0.7, 0.2, 0.3), (1.0, 0.1), (22, 1)),
           _end((5, 5, 25), (1.5, 1.5, 3), (-0.3, 0.3, 0.7), (0.3, 0.2, 0.3), (0.8, 0.1),
                (-10, 0.7), (-0.1, 0.033))),
    "lcca_std": (_start((0.3, 0, 1), (0.3, 0.3, 0), (1.5, 0.2)), _LCCA_END),
    "lcca_II": (_start((0.6, 0, 1), (0.2, 0.3, 0.3), (1.5, 0.2)),
                _end((25, 8, 230), (1, 3, 0), (0, 0, 1), (0.2, 0.3, 0), (1.5, 0.2),
                     (-0.5, 0.2), pos_abs=_Z_ABS)),
    "lsa_std": (_LSA_START, _lsa_end(5, 50)),
    "lsa_IV": (_LSA_START, _lsa_end(5, 40)),
    "lsa_VI": (_LSA_START, _lsa_end(15, 20, dir_z=-0.1)),
    "rcca_std": (_start((0.2, 0, 1), (0.2, 0.2, 0.3), (1.5, 0.2)), _RCCA_END_STD),
    "rcca_V": (_start(None, (0.1, 0.2, 0.3), (1.5, 0.2)), _RCCA_END_STD),
    "rcca_VII": (_start((0.2, 0, 1), (0.2, 0.2, 0.3), (1.5, 0.2)),
                 _end((-10, 0, 230), (2, 2, 0), (-0.2, 0, 1), (0.1, 0.1, 0), (1.5, 0.2),
                      (-1, 0.33), pos_abs=_Z_ABS)),
    "rsa_std": (_start(None, _ZERO, (1.5, 0.2), (0.0, 0.0), "parent_end", "parent_end"),
                _rsa_end(35, 25, (-1.2, 0, 0), (0.3, 0.2, 0.1))),
    "rsa_IV": (_RSA_AORTA_START, _rsa_end(2, 50, (-1.2, 0, 0), (0.3, 0.2, 0.1))),
    "rsa_V": (_RSA_AORTA_START, _rsa_end(2, 42, (-1.2, -2.5, 0), (0.3, 0.2, 0.1))),
    # The table copies only the diameter from the CO's end here (d-diameter stays 0).
    "rsa_VI": (_start(None, _ZERO, (1.5, 0.2), (0.0, 0.0), "parent_end"),
               _rsa_end(15, 20, (-0.6, 0, -0.1), (0.1, 0.2, 0.1))),
}


@dataclass(frozen=True)
class BranchSpec:
    """One artery of an arch type and where it leaves its parent.

    ``origin`` is one of
    * ``("root", (mean, sd))``: on the aorta, ``N(mean, sd)`` mm further from the aorta's
      END (the root) than the previous aorta-origin branch of the type (the first is
      measured from the end itself);
    * ``("end", None)``: the last centerline point of the parent;
    * ``("fraction", (mean, sd))``: on the parent at ``|N(mean*L, sd*L)|`` mm from its
      start (capped at ``L``), ``L`` being the parent's length.
    """

    name: str
    variant: str
    parent: str
    origin: tuple[str, Normal | None]


def _root(mean, sd, name, variant):
    return BranchSpec(name, variant, "aorta", ("root", (mean, sd)))


def _at_end(parent, name, variant):
    return BranchSpec(name, variant, parent, ("end", None))


#: Arch types (anatomy.md, third table). The order of each list is the draw order.
ARCH_TYPES: dict[str, tuple[BranchSpec, ...]] = {
    "I": (
        _root(36, 5, "bct", "bct"),
        _at_end("bct", "rsa", "rsa_std"),
        _at_end("bct", "rcca", "rcca_std"),
        _root(16, 4, "lcca", "lcca_std"),
        _root(28, 3, "lsa", "lsa_std"),
    ),
    "II": (
        _root(36, 3, "bct", "bct"),
        _at_end("bct", "rsa", "rsa_std"),
        _at_end("bct", "rcca", "rcca_std"),
        BranchSpec("lcca", "lcca_II", "bct", ("fraction", (2.0 / 3.0, 0.1))),
        _root(41, 2.5, "lsa", "lsa_std"),
    ),
    "IV": (
        _root(42, 5, "rsa", "rsa_IV"),
        _root(20, 4, "co", "co"),
        _at_end("co", "rcca", "rcca_std"),
        _at_end("co", "lcca", "lcca_II"),
        _root(38, 3, "lsa", "lsa_IV"),
    ),
    "Va": (
        _root(36, 3, "bct", "bct"),
        _at_end("bct", "rcca", "rcca_V"),
        _at_end("bct", "lcca", "lcca_II"),
        _root(41, 2.5, "lsa", "lsa_std"),
        _root(20, 1, "rsa", "rsa_V"),
    ),
    "Vb": (
        _root(50, 2.5, "rcca", "rcca_VII"),
        _root(22, 3, "lcca", "lcca_std"),
        _root(26, 2.5, "lsa", "lsa_std"),
        _root(20, 1, "rsa", "rsa_V"),
    ),
    "VI": (
        _root(36, 3, "bct", "bct"),
        _at_end("bct", "rcca", "rcca_V"),
        _at_end("bct", "lcca", "lcca_II"),
        _root(50, 1.5, "co", "co"),
        _at_end("co", "rsa", "rsa_VI"),
        _at_end("co", "lsa", "lsa_VI"),
    ),
    "VII": (
        _root(38, 3.5, "rsa", "rsa_IV"),
        _root(20, 3, "rcca", "rcca_VII"),
        _root(20, 3, "lcca", "lcca_std"),
        _root(27, 3, "lsa", "lsa_std"),
    ),
}

#: "V" is not a table of its own: the seed's generator picks Va or Vb (probability 1/2).
COMPOUND_TYPES: dict[str, tuple[str, ...]] = {"V": ("Va", "Vb")}

#: Every accepted ``arch_type`` string.
VALID_ARCH_TYPES: tuple[str, ...] = tuple(ARCH_TYPES) + tuple(COMPOUND_TYPES)

#: The six types of the paper (Fig. 2).
PAPER_ARCH_TYPES: tuple[str, ...] = ("I", "II", "IV", "V", "VI", "VII")

#: Names of the supra-aortic arteries (target branches).
SUPRA_AORTIC = ("bct", "co", "rcca", "rsa", "lcca", "lsa")
