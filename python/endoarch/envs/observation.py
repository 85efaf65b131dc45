"""The tracking observation: LAO projection of the wire, tracking points, normalisation.

Frames and units. Positions come from the simulation in the patient frame (mm; +z cranial,
+x patient's left). The tracking frame is the paper's LAO fluoroscopy view: rotate the
patient frame by -25 deg about z, then by 5 deg about x, and drop the depth axis (y'), which
leaves 2-D image coordinates (x', z') in mm. Observation positions are taken relative to the
insertion point and mapped affinely to [-1, 1] per axis by the projected bounding box of the
current arch (see :class:`TrackingFrame`).
"""

from __future__ import annotations

import numpy as np

from endoarch.anatomy.frames import LAO_ROT_X_DEG, LAO_ROT_Z_DEG, lao_rotation

#: Arc lengths (mm, measured along the PROJECTED wire from the tip) of the tracking points.
TRACKING_OFFSETS_MM = (0.0, 2.0, 4.0)


class TrackingFrame:
    """The LAO projection and the per-arch normalisation of one episode.

    ``project(points)``: (N, 3) mm patient frame -> (N, 2) mm (x', z') relative to the
    insertion point. ``normalise(points_2d)``: mm relative to the insertion point -> [-1, 1]
    (not clipped: the caller clips to the observation space). The box is the exact 2-D
    bounding box of the arch's union of centerline spheres (a sphere projects to a disk of
    the same radius, so each projected centerline point is grown by its radius).
    """

    def __init__(self, arch, rot_z_deg: float = LAO_ROT_Z_DEG, rot_x_deg: float = LAO_ROT_X_DEG):
        rot = lao_rotation(rot_z_deg, rot_x_deg)
        # Rows of the rotation that give x' and z' (row 1 is the dropped depth axis y').
        self.matrix = np.ascontiguousarray(rot[[0, 2]])  # (2, 3)
        self.origin = np.asarray(arch.insertion_point, dtype=float)
        pts = np.concatenate([b.centerline for b in arch.branches.values()])
        radii = np.concatenate([b.radii for b in arch.branches.values()])[:, None]
        p2 = self.project(pts)
        self.low = (p2 - radii).min(axis=0)
        self.high = (p2 + radii).max(axis=0)
        self._centre = 0.5 * (self.low + self.high)
        self._half = 0.5 * (self.high - self.low)

    def project(self, points) -> np.ndarray:
        """(..., 3) mm patient frame -> (..., 2) mm tracking frame, relative to the insertion point."""
        return (np.asarray(points, dtype=float) - self.origin) @ self.matrix.T

    def normalise(self, points_2d) -> np.ndarray:
        """(..., 2) mm relative to the insertion point -> box coordinates in [-1, 1]."""
        return (np.asarray(points_2d, dtype=float) - self._centre) / self._half


def tracking_points(wire_3d: np.ndarray, frame: TrackingFrame,
                    offsets=TRACKING_OFFSETS_MM) -> tuple[np.ndarray, np.ndarray]:
    """The tracking points of a wire (tip first): ``(points_2d (K, 2) mm, points_3d (K, 3) mm)``.

    ``wire_3d``: (N, 3) mm, tip first, ending at the insertion point. The points lie at the
    given arc lengths along the projected polyline (what a tracker on a fluoroscopy image
    sees), and the 3-D points are the wire points at the same polyline parameter. Offsets
    beyond the deployed wire are held at its last point (the insertion point): right after
    reset only a fraction of a millimetre is inserted.
    """
    wire_3d = np.asarray(wire_3d, dtype=float)
    w2 = frame.project(wire_3d)
    off = np.asarray(offsets, dtype=float)
    if len(w2) == 1:
        return np.repeat(w2, len(off), axis=0), np.repeat(wire_3d, len(off), axis=0)
    seg = np.linalg.norm(np.diff(w2, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    # Interpolating each coordinate against the cumulative arc length is exact on a
    # polyline; np.interp clamps beyond the end as documented above.
    p2 = np.column_stack([np.interp(off, s, w2[:, k]) for k in range(2)])
    p3 = np.column_stack([np.interp(off, s, wire_3d[:, k]) for k in range(3)])
    return p2, p3


def observation_vector(current_2d: np.ndarray, previous_2d: np.ndarray, target_2d: np.ndarray,
                       last_action: np.ndarray, frame: TrackingFrame) -> np.ndarray:
    """The 16-value float32 observation (layout in :class:`endoarch.envs.AorticArchNav`),
    clipped to [-1, 1]."""
    obs = np.concatenate([frame.normalise(current_2d).ravel(), frame.normalise(previous_2d).ravel(),
                          frame.normalise(target_2d).ravel(), np.asarray(last_action, dtype=float).ravel()])
    return np.clip(obs, -1.0, 1.0).astype(np.float32)
