"""Cubic Hermite splines of (x, y, z, diameter) and their fixed arc-length resampling (mm)."""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicHermiteSpline

# Dense evaluation step (in spline parameter units, ~mm) used to measure arc length before
# resampling; 0.05 mm keeps the arc-length error far below a micrometre per mm.
_DENSE_STEP = 0.05


class HermiteCurve:
    """A cubic Hermite spline through control values ``(x, y, z, diameter)`` in mm.

    The spline parameter is the cumulative Euclidean distance between control positions
    (anatomy.md); ``derivatives`` are d(value)/d(parameter).
    """

    def __init__(self, values: np.ndarray, derivatives: np.ndarray):
        values = np.asarray(values, dtype=float)
        derivatives = np.asarray(derivatives, dtype=float)
        if values.ndim != 2 or values.shape[1] != 4 or values.shape != derivatives.shape:
            raise ValueError("values and derivatives must both have shape (n, 4)")
        steps = np.linalg.norm(np.diff(values[:, :3], axis=0), axis=1)
        if np.any(steps <= 0):
            raise ValueError("consecutive control points must be distinct")
        self.knots = np.concatenate([[0.0], np.cumsum(steps)])
        self._spline = CubicHermiteSpline(self.knots, values, derivatives)

    @property
    def end_parameter(self) -> float:
        return float(self.knots[-1])

    def __call__(self, u) -> np.ndarray:
        return self._spline(u)

    def derivative_at(self, u: float) -> np.ndarray:
        """d(x, y, z, diameter)/du at parameter ``u``."""
        return self._spline(u, 1)

    def resample(self, spacing: float) -> tuple[np.ndarray, np.ndarray]:
        """Points every ``spacing`` mm of arc length, plus the spline's end point.

        Returns ``(points (N, 3), diameters (N,))``. The last segment is the remainder of the
        length (shorter than ``spacing``); it is dropped when under 1 % of ``spacing`` so
        that no two points nearly coincide.
        """
        n_dense = max(int(np.ceil(self.end_parameter / _DENSE_STEP)), 8)
        u = np.linspace(0.0, self.end_parameter, n_dense + 1)
        dense = self._spline(u)
        seg = np.linalg.norm(np.diff(dense[:, :3], axis=0), axis=1)
        arc = np.concatenate([[0.0], np.cumsum(seg)])
        length = arc[-1]
        s = np.arange(0.0, length, spacing)
        if length - s[-1] >= 0.01 * spacing:
            s = np.append(s, length)
        else:
            s[-1] = length
        out = np.column_stack([np.interp(s, arc, dense[:, k]) for k in range(4)])
        return out[:, :3], out[:, 3]
