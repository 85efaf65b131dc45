"""Pictures of arches (matplotlib, Agg): a 3-D view and the LAO tracking projection, a
gallery of the arch types and a scaling strip like the paper's Figs. 2 and 3."""

from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import numpy as np

from .arch import AorticArch
from .frames import LAO_ROT_X_DEG, LAO_ROT_Z_DEG, project_lao

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

#: Triangles of the display mesh (3-D rendering of the full contact mesh is slow).
DRAWING_TRIANGLES = 6000
_CENTERLINE_COLOR = "#1a9641"  # green, as in the paper's figures
_WALL_COLOR = np.array([0.85, 0.35, 0.32])


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _shaded_colors(vertices, faces, alpha):
    tri = vertices[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
    light = np.array([-0.4, -0.7, 0.6]) / np.linalg.norm([-0.4, -0.7, 0.6])
    shade = 0.45 + 0.55 * np.clip(n @ light, 0, 1)
    return np.column_stack([shade[:, None] * _WALL_COLOR, np.full(len(faces), alpha)])


def _label_point(branch) -> np.ndarray:
    return branch.centerline[min(len(branch.centerline) - 1,
                                 int(0.85 * len(branch.centerline)))]


def draw_3d(ax: "Axes", arch: AorticArch, *, mesh: bool = True, labels: bool = True,
            triangles: int = DRAWING_TRIANGLES, cache_dir=None, alpha: float = 0.35,
            target=None, path=None) -> None:
    """Lumen mesh (shaded), centerlines, insertion point and branch names on a 3-D axis."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection
    if mesh:
        m = arch.lumen_mesh(triangle_budget=triangles, cache_dir=cache_dir)
        coll = Poly3DCollection(m.vertices[m.faces], facecolors=_shaded_colors(
            m.vertices, m.faces, alpha), edgecolors="none")
        ax.add_collection3d(coll)
    for b in arch.branches.values():
        c = b.centerline
        ax.plot(c[:, 0], c[:, 1], c[:, 2], color=_CENTERLINE_COLOR, lw=1.2)
        if labels:
            ax.text(*_label_point(b), b.name, fontsize=7)
    p = arch.insertion_point
    ax.scatter(*p, color="k", s=12)
    if target is not None:
        ax.scatter(*np.asarray(target), color="#d7191c", s=25, marker="*")
    if path is not None:
        ax.plot(*np.asarray(path).T, color="#2b83ba", lw=2)
    lo, hi = arch.bounding_box()
    centre, half = (lo + hi) / 2, (hi - lo).max() / 2
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x [mm]", fontsize=7)
    ax.set_ylabel("y [mm]", fontsize=7)
    ax.set_zlabel("z [mm]", fontsize=7)
    ax.tick_params(labelsize=6)
    ax.view_init(elev=10, azim=-75)


def draw_lao(ax: "Axes", arch: AorticArch, *, mesh: bool = True, labels: bool = True,
             triangles: int = DRAWING_TRIANGLES, cache_dir=None, target=None,
             path=None) -> None:
    """The LAO tracking projection (x', z') of the mesh silhouette and the centerlines."""
    from matplotlib.collections import PolyCollection
    if mesh:
        m = arch.lumen_mesh(triangle_budget=triangles, cache_dir=cache_dir)
        ax.add_collection(PolyCollection(project_lao(m.vertices)[m.faces],
                                         facecolors=(*_WALL_COLOR, 0.08), edgecolors="none"))
    for b in arch.branches.values():
        c = project_lao(b.centerline)
        ax.plot(c[:, 0], c[:, 1], color=_CENTERLINE_COLOR, lw=1.2)
        if labels:
            ax.annotate(b.name, project_lao(_label_point(b)), fontsize=7)
    p = project_lao(arch.insertion_point)
    ax.plot(*p, "ko", ms=3)
    if target is not None:
        ax.plot(*project_lao(target), "*", color="#d7191c", ms=8)
    if path is not None:
        ax.plot(*project_lao(path).T, color="#2b83ba", lw=2)
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("x' [mm]", fontsize=7)
    ax.set_ylabel("z' [mm]", fontsize=7)
    ax.tick_params(labelsize=6)


def _title(arch: AorticArch) -> str:
    p = arch.params
    if "seed" not in p:
        return arch.geometry_id
    shown = p["arch_type"] if p["arch_type"] == p.get("resolved_type") else \
        f"{p['arch_type']} ({p['resolved_type']})"
    return (f"type {shown}, seed {p['seed']}, width {p['width_scale']:g}, "
            f"height {p['height_scale']:g}")


def figure_arch(arch: AorticArch, *, mesh: bool = True, cache_dir=None,
                triangles: int = DRAWING_TRIANGLES, target=None) -> "Figure":
    """One arch: 3-D view and LAO projection side by side (target and path if given)."""
    plt = _pyplot()
    fig = plt.figure(figsize=(10, 5))
    path = None if target is None else arch.graph.path(arch.insertion_point, target)
    draw_3d(fig.add_subplot(1, 2, 1, projection="3d"), arch, mesh=mesh, cache_dir=cache_dir,
            triangles=triangles, target=target, path=path)
    ax = fig.add_subplot(1, 2, 2)
    draw_lao(ax, arch, mesh=mesh, cache_dir=cache_dir, triangles=triangles, target=target,
             path=path)
    ax.set_title(f"LAO ({LAO_ROT_Z_DEG:g} deg z, {LAO_ROT_X_DEG:g} deg x)", fontsize=8)
    fig.suptitle(_title(arch), fontsize=10)
    fig.tight_layout()
    return fig


def figure_gallery(seed: int = 0, *, types: Sequence[str] = ("I", "II", "IV", "Va", "Vb",
                                                               "VI", "VII"),
                   scales: Sequence[float] = (0.7, 1.0, 1.3), mesh: bool = True,
                   diameter_scale: float = 1.0, cache_dir=None,
                   triangles: int = DRAWING_TRIANGLES) -> "Figure":
    """All arch types (top row, cf. Fig. 2) and a type I scaling strip: height, then width
    at each of ``scales`` (bottom rows, cf. Fig. 3)."""
    plt = _pyplot()
    ncol = max(len(types), len(scales))
    fig = plt.figure(figsize=(2.6 * ncol, 8.4))
    kw = dict(mesh=mesh, cache_dir=cache_dir, triangles=triangles, labels=False)
    for i, t in enumerate(types):
        ax = fig.add_subplot(3, ncol, 1 + i, projection="3d")
        draw_3d(ax, AorticArch.generate(t, seed, diameter_scale=diameter_scale), **kw)
        ax.set_title(f"type {t}", fontsize=9)
    for row, axis in ((1, "height"), (2, "width")):
        for j, s in enumerate(scales):
            arch = AorticArch.generate("I", seed, diameter_scale=diameter_scale,
                                       **{f"{axis}_scale": s})
            ax = fig.add_subplot(3, ncol, row * ncol + 1 + j)
            draw_lao(ax, arch, **kw)
            ax.set_title(f"type I, {axis} x{s:g}", fontsize=9)
            ax.set_xlim(-110, 110)
            ax.set_ylim(-20, 320)
    fig.suptitle(f"Aortic arch types (seed {seed}) and scaling (LAO projection)")
    fig.tight_layout()
    return fig
