"""Viewing frames of the anatomy (patient frame in mm: +z cranial, +x patient's left).

The LAO frame is the paper's fluoroscopy view, in which the wire is tracked: rotate the patient
frame by -25 deg about z, then by 5 deg about x, and drop the depth axis (y'), leaving image
coordinates (x', z') in mm. The environments' observations and the drawings both use it.
"""

from __future__ import annotations

import numpy as np

#: The paper's tracking view: -25 deg about z, then 5 deg about x (LAO).
LAO_ROT_Z_DEG = -25.0
LAO_ROT_X_DEG = 5.0


def lao_rotation(rot_z_deg: float = LAO_ROT_Z_DEG, rot_x_deg: float = LAO_ROT_X_DEG):
    """Rotation matrix of the tracking frame: first about z, then about x."""
    cz, sz = np.cos(np.radians(rot_z_deg)), np.sin(np.radians(rot_z_deg))
    cx, sx = np.cos(np.radians(rot_x_deg)), np.sin(np.radians(rot_x_deg))
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    return rx @ rz


def project_lao(points, rot_z_deg: float = LAO_ROT_Z_DEG,
                rot_x_deg: float = LAO_ROT_X_DEG) -> np.ndarray:
    """(N, 3) mm -> (N, 2) tracking coordinates (x', z') in mm."""
    p = np.asarray(points, dtype=float) @ lao_rotation(rot_z_deg, rot_x_deg).T
    return p[..., [0, 2]]
