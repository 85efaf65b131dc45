"""The branch tree of an arch: :class:`Branch` (one artery's centerline and radii, in mm) and
:func:`check_tree`, the consistency rules of a tree of branches."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

import numpy as np


@dataclass(eq=False)
class Branch:
    """One artery: its centerline (N, 3) in mm, radii (N,) in mm and place in the tree.

    ``parent`` is the parent branch's name (``None`` for the root, the aorta) and ``origin``
    the index of the parent centerline point where this branch starts; the branch's first
    point coincides with that parent point.
    """

    name: str
    centerline: np.ndarray
    radii: np.ndarray
    parent: str | None = None
    origin: int | None = None

    def __post_init__(self):
        self.centerline = np.ascontiguousarray(self.centerline, dtype=float)
        self.radii = np.ascontiguousarray(self.radii, dtype=float)
        if self.centerline.ndim != 2 or self.centerline.shape[1] != 3:
            raise ValueError(f"branch {self.name!r}: centerline must have shape (N, 3)")
        if len(self.centerline) < 2:
            raise ValueError(f"branch {self.name!r}: a centerline needs at least 2 points")
        if self.radii.shape != (len(self.centerline),):
            raise ValueError(f"branch {self.name!r}: radii must have shape (N,) matching "
                             f"the centerline, got {self.radii.shape}")
        if np.any(~np.isfinite(self.radii)) or np.any(self.radii <= 0):
            raise ValueError(f"branch {self.name!r}: radii must be finite and > 0")
        if (self.parent is None) != (self.origin is None):
            raise ValueError(f"branch {self.name!r}: parent and origin go together")

    @property
    def length(self) -> float:
        """Arc length of the centerline polyline in mm."""
        return float(np.linalg.norm(np.diff(self.centerline, axis=0), axis=1).sum())

    @property
    def diameters(self) -> np.ndarray:
        return 2.0 * self.radii


def check_tree(branches: Iterable[Branch]) -> tuple[dict[str, Branch], str]:
    """The branches by name and the root's name, or ValueError naming the defect: duplicate
    names, not exactly one root (parent None), an unknown parent, an origin outside the parent's
    points, a cycle."""
    by_name: dict[str, Branch] = {}
    for b in branches:
        if b.name in by_name:
            raise ValueError(f"duplicate branch name {b.name!r}")
        by_name[b.name] = b
    roots = [b for b in by_name.values() if b.parent is None]
    if len(roots) != 1:
        raise ValueError(f"exactly one root branch (parent None) expected, "
                         f"got {[b.name for b in roots]}")
    for b in by_name.values():
        if b.parent is None:
            continue
        if b.parent not in by_name:
            raise ValueError(f"branch {b.name!r}: unknown parent {b.parent!r}")
        n = len(by_name[b.parent].centerline)
        if not 0 <= b.origin < n:
            raise ValueError(f"branch {b.name!r}: origin {b.origin} outside its "
                             f"parent's {n} points")
    for name in by_name:
        seen = set()
        while name is not None:
            if name in seen:
                raise ValueError(f"branch tree has a cycle through {name!r}")
            seen.add(name)
            name = by_name[name].parent
    return by_name, roots[0].name
