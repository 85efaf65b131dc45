"""Fluoroscopy-style LAO frames, rasterised with numpy (no matplotlib on the hot path).

A frame shows what an interventionalist's screen would: a bright background, the vessel
roadmap as a faint darker silhouette (the union of centerline disks in the tracking
projection), the wire as a dark line, the three tracking points (red) and the target
(green ring). Coordinates are the tracking frame's (x', z') in mm relative to the insertion
point; image rows run downwards, so z' (cranial) points up on screen.
"""

from __future__ import annotations

import numpy as np

from .observation import TrackingFrame

_BACKGROUND = 0.80
_VESSEL = 0.64          # roadmap grey: faint, like a subtracted contrast overlay
_WIRE = 0.08
_TRACK_RGB = np.array([0.85, 0.15, 0.10])
_TARGET_RGB = np.array([0.10, 0.75, 0.20])


class FluoroRenderer:
    """Draws frames of one arch at ``size = (height, width)`` pixels.

    The roadmap is rasterised once here (a few ms); :meth:`frame` then costs about a
    millisecond for a wire of a few hundred mm.
    """

    def __init__(self, arch, frame: TrackingFrame, size=(256, 256), margin_mm: float = 5.0):
        self.height, self.width = int(size[0]), int(size[1])
        lo, hi = frame.low - margin_mm, frame.high + margin_mm
        # One isotropic scale (px per mm) so that the picture is not distorted; centre the box.
        self.scale = min((self.width - 1) / (hi[0] - lo[0]), (self.height - 1) / (hi[1] - lo[1]))
        self.centre_mm = 0.5 * (lo + hi)
        self.frame = frame
        self.background = self._roadmap(arch)

    # ------------------------------------------------------------------ geometry
    def to_pixels(self, points_2d) -> np.ndarray:
        """(N, 2) mm (x', z') -> (N, 2) float pixel coordinates (column, row)."""
        p = (np.asarray(points_2d, dtype=float).reshape(-1, 2) - self.centre_mm) * self.scale
        return np.column_stack([0.5 * (self.width - 1) + p[:, 0], 0.5 * (self.height - 1) - p[:, 1]])

    def _roadmap(self, arch) -> np.ndarray:
        img = np.full((self.height, self.width), _BACKGROUND, dtype=np.float32)
        rows, cols = np.mgrid[0:self.height, 0:self.width]
        for b in arch.branches.values():
            # Subsample the centerline so consecutive disks overlap by about half a radius.
            step = max(1, int(0.5 * b.radii.min() / max(1e-6, np.median(
                np.linalg.norm(np.diff(b.centerline, axis=0), axis=1)))))
            pts, radii = b.centerline[::step], b.radii[::step]
            px = self.to_pixels(self.frame.project(pts))
            for (c, r), rad in zip(px, radii * self.scale):
                r0, r1 = max(0, int(r - rad - 1)), min(self.height, int(r + rad + 2))
                c0, c1 = max(0, int(c - rad - 1)), min(self.width, int(c + rad + 2))
                if r0 >= r1 or c0 >= c1:
                    continue
                d = np.hypot(rows[r0:r1, c0:c1] - r, cols[r0:r1, c0:c1] - c)
                # A one-pixel soft edge instead of a hard step: less aliasing at small sizes.
                shade = _BACKGROUND - (_BACKGROUND - _VESSEL) * np.clip(rad - d + 0.5, 0.0, 1.0)
                np.minimum(img[r0:r1, c0:c1], shade, out=img[r0:r1, c0:c1])
        return img

    # ------------------------------------------------------------------ drawing
    def _splat(self, img: np.ndarray, px: np.ndarray, radius: float, value) -> None:
        """Paint disks of ``radius`` pixels at ``px`` (N, 2); ``value``: grey level (darken) or RGB."""
        k = int(np.ceil(radius))
        dy, dx = np.mgrid[-k:k + 1, -k:k + 1]
        keep = dx ** 2 + dy ** 2 <= radius ** 2 + 1e-9
        dx, dy = dx[keep], dy[keep]
        c = np.rint(px[:, 0]).astype(int)[:, None] + dx[None]
        r = np.rint(px[:, 1]).astype(int)[:, None] + dy[None]
        inside = (c >= 0) & (c < self.width) & (r >= 0) & (r < self.height)
        r, c = r[inside], c[inside]
        img[r, c] = value

    def frame_image(self, wire_3d, tracking_2d, target_2d) -> np.ndarray:
        """(H, W, 3) uint8: roadmap, wire (N, 3) mm, tracking points (K, 2) mm, target (2,) mm."""
        grey = self.background.copy()
        wire_px = self.to_pixels(self.frame.project(np.asarray(wire_3d, dtype=float).reshape(-1, 3)))
        if len(wire_px) > 1:
            # Resample each segment at <= 0.5 px so the splatted line has no gaps.
            seg = np.diff(wire_px, axis=0)
            n = np.maximum(1, np.ceil(np.linalg.norm(seg, axis=1) / 0.5).astype(int))
            t = np.concatenate([np.arange(m) / m for m in n])
            idx = np.repeat(np.arange(len(seg)), n)
            wire_px = np.vstack([wire_px[idx] + t[:, None] * seg[idx], wire_px[-1:]])
        self._splat(grey, wire_px, 1.0, _WIRE)
        rgb = np.repeat(grey[:, :, None], 3, axis=2)
        # Target: a ring of the 5 mm success radius would be invisible at small sizes, so the
        # ring has at least 4 px radius.
        tgt = self.to_pixels(target_2d)
        ring_r = max(4.0, 5.0 * self.scale)
        ang = np.linspace(0, 2 * np.pi, 64, endpoint=False)
        ring = tgt + ring_r * np.column_stack([np.cos(ang), np.sin(ang)])
        self._splat(rgb, ring, 0.8, _TARGET_RGB)
        self._splat(rgb, tgt, 1.2, _TARGET_RGB)
        self._splat(rgb, self.to_pixels(tracking_2d), 1.5, _TRACK_RGB)
        return (np.clip(rgb, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def show_human(image: np.ndarray, state: dict, fps: float) -> None:
    """Show a frame in a matplotlib window (``render_mode="human"``); silently does nothing
    without an interactive backend (headless machines)."""
    import matplotlib
    if matplotlib.get_backend().lower() in ("agg", "pdf", "ps", "svg", "cairo", "template"):
        return
    import matplotlib.pyplot as plt
    if state.get("fig") is None or not plt.fignum_exists(state["fig"].number):
        state["fig"], ax = plt.subplots()
        state["im"] = ax.imshow(image)
        ax.set_axis_off()
        ax.set_title("endoarch: LAO view")
    else:
        state["im"].set_data(image)
    plt.pause(1.0 / fps)
