"""Draws docs/figures/dataflow.png: endoarch's data flow from the anatomy to the policy.

    python docs/figures/dataflow.py            # writes dataflow.png next to this file

Only matplotlib is needed (no endoarch import), so the figure can be redrawn anywhere.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch  # noqa: E402

# (title, what it holds, where it lives); one box per stage, left to right.
STAGES = [
    ("anatomy", "AorticArch:\ncenterlines, radii,\nbranch tree,\npath lengths",
     "anatomy/arch.py\narch_types.py\nspline.py, paths.py"),
    ("mesh", "LumenMesh:\nwatertight lumen\nsurface (disk cache)",
     "anatomy/meshing.py\ncpp/src/lumen_field.cpp"),
    ("wire", "WireSpec sections\n-> rod model\n(6-DOF nodes)\nand rod state",
     "cpp/src/rod.cpp\ncpp/src/element.cpp"),
    ("contact", "VesselMesh +\ndistance field;\ncollision points;\naugmented Lagrangian\n+ Coulomb friction",
     "cpp/src/vessel.cpp\ncpp/src/contact.cpp\ncpp/src/wall_contact.cpp"),
    ("step", "insertion, substeps,\nNewton + line search,\nblock-tridiagonal\nLDL^T, fallbacks",
     "cpp/src/simulation.cpp\ncpp/src/rod_system.cpp\ncpp/src/btd_solver.cpp"),
    ("observation", "LAO projection,\n16 floats in [-1, 1];\nreward from the\npath length",
     "envs/observation.py\nenvs/aortic_arch_nav.py"),
    ("policy", "embedder\n(lstm / ff / none)\n-> tanh-Gaussian\npolicy",
     "rl/networks.py\nrl/sac.py\n(control/: experts)"),
]
# Unit regions: (first stage, last stage, label, colour).
REGIONS = [
    (0, 1, "Python, millimetres\n(endoarch.anatomy)", "#dbe9f6"),
    (2, 4, "C++ core (endoarch._core, bindings/), SI units: m, kg, s, N", "#fbe3cf"),
    (5, 6, "Python, millimetres -> normalised\n(endoarch.envs, endoarch.rl)", "#dbe9f6"),
]

BOX_W, BOX_H, GAP = 2.0, 2.5, 0.45
Y_BOX = 1.3


def box_x(i: int) -> float:
    return 0.3 + i * (BOX_W + GAP)


def main(out: Path) -> None:
    width = box_x(len(STAGES)) + 0.05
    fig, ax = plt.subplots(figsize=(width, 5.4))
    ax.set_xlim(0, width)
    ax.set_ylim(0, 5.4)
    ax.axis("off")

    for first, last, label, colour in REGIONS:
        x0 = box_x(first) - GAP / 2 + 0.04
        x1 = box_x(last) + BOX_W + GAP / 2 - 0.04
        ax.add_patch(FancyBboxPatch((x0, 0.25), x1 - x0, 4.05, boxstyle="round,pad=0,rounding_size=0.15",
                                    facecolor=colour, edgecolor="none", zorder=0))
        ax.text((x0 + x1) / 2, 0.55, label, ha="center", va="center", fontsize=8.5, style="italic")

    for i, (title, what, where) in enumerate(STAGES):
        x = box_x(i)
        ax.add_patch(FancyBboxPatch((x, Y_BOX), BOX_W, BOX_H, boxstyle="round,pad=0.02,rounding_size=0.08",
                                    facecolor="white", edgecolor="#333333", linewidth=1.0, zorder=2))
        ax.text(x + BOX_W / 2, Y_BOX + BOX_H - 0.22, title, ha="center", va="center", fontsize=11,
                weight="bold", zorder=3)
        ax.text(x + BOX_W / 2, Y_BOX + BOX_H - 0.45, what, ha="center", va="top", fontsize=8, zorder=3)
        ax.text(x + BOX_W / 2, Y_BOX + 0.1, where, ha="center", va="bottom", fontsize=6.8,
                family="monospace", color="#444444", zorder=3)
        if i + 1 < len(STAGES):
            ax.add_patch(FancyArrowPatch((x + BOX_W + 0.03, Y_BOX + BOX_H / 2),
                                         (box_x(i + 1) - 0.03, Y_BOX + BOX_H / 2),
                                         arrowstyle="-|>", mutation_scale=14, color="#333333", zorder=4))

    # The two crossings of the unit boundary, both in endoarch.sim.
    for i, label in ((2, "mm -> m"), (5, "m -> mm")):
        xb = box_x(i) - GAP / 2
        ax.plot([xb, xb], [0.95, 4.25], ls="--", lw=1.0, color="#aa3333", zorder=1)
        ax.text(xb, Y_BOX - 0.22, label, ha="center", va="center", fontsize=7.5,
                color="#aa3333", zorder=5, bbox=dict(facecolor="white", edgecolor="none", pad=1.0))
    ax.text((box_x(2) + box_x(5)) / 2 - GAP / 2, 4.05,
            "endoarch.sim converts at both crossings: sim/vessel.py (MM = 1e-3) and sim/simulation.py",
            ha="center", va="center", fontsize=8, color="#aa3333")

    # The control loop: the policy's action drives the next step.
    start = (box_x(6) + BOX_W / 2, Y_BOX + BOX_H + 0.02)
    end = (box_x(4) + BOX_W / 2, Y_BOX + BOX_H + 0.02)
    ax.add_patch(FancyArrowPatch(start, end, connectionstyle="arc3,rad=0.35", arrowstyle="-|>",
                                 mutation_scale=14, color="#226622", lw=1.3, zorder=4))
    ax.text((start[0] + end[0]) / 2, 4.95, "action (v, w) in [-1, 1]^2 x (40 mm/s, 3.14 rad/s), 7.5 Hz",
            ha="center", va="center", fontsize=8, color="#226622")
    ax.text(0.3, 5.05, "endoarch: one control step", fontsize=12, weight="bold", va="center")

    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)


if __name__ == "__main__":
    main(Path(__file__).with_suffix(".png"))
