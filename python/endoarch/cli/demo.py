"""endoarch-demo: the paper's J-tip guidewire bending under a tip load (static, geometrically
exact), then springing back (backward-Euler dynamics). Prints a table and writes a PNG.

It shows the rod core alone, without anatomy, contact or learning (endoarch-train is the main
command).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from endoarch.sim import Rod, Section, WireSpec


def distal_jtip(free_length: float) -> WireSpec:
    """The paper's J-tip wire shortened to its distal free_length metres (the part that sticks
    out of a catheter), with a quarter of the elements in the tip arc."""
    shaft, tip = WireSpec.jtip_paper().sections

    def copy(s: Section, length: float, n: int) -> Section:
        return Section(kind=s.kind, length=length, radius=s.radius, youngs_modulus=s.youngs_modulus,
                       poisson_ratio=s.poisson_ratio, density=s.density, arc_radius=s.arc_radius,
                       num_elements=n)

    return WireSpec([copy(shaft, free_length - tip.length, 30), copy(tip, tip.length, 10)], "jtip_distal")


def run(out: str, free_length: float = 0.1) -> dict:
    spec = distal_jtip(free_length)
    rod = Rod(spec)
    rod.clamp(0)  # proximal end held; the J-tip curls towards +y in the x-y plane
    tip = rod.num_nodes - 1
    rest_tip = rod.positions[tip].copy()
    shapes, rows = {}, []
    print(f"J-tip wire '{spec.name}': {spec.total_length * 1e3:.1f} mm, {rod.num_nodes} nodes")
    print(f"{'tip force mN (-z)':>18} {'tip deflection mm':>18} {'Newton its':>11} {'solve ms':>9}")
    for force_mn in (0.0, 25.0, 50.0, 100.0, 200.0):
        rod.reset()
        rod.set_force(tip, [0.0, 0.0, -force_mn * 1e-3])
        t0 = time.perf_counter()
        report = rod.solve_static(load_steps=4)
        ms = (time.perf_counter() - t0) * 1e3
        deflection = np.linalg.norm(rod.positions[tip] - rest_tip) * 1e3
        rows.append((force_mn, deflection, report.iterations, ms))
        shapes[force_mn] = rod.positions.copy()
        print(f"{force_mn:>18.1f} {deflection:>18.2f} {report.iterations:>11d} {ms:>9.1f}")

    # Release the largest load and let the wire spring back with light damping.
    rod.clear_loads()
    rod.damping_rate = 5.0
    history = []
    for _ in range(150):
        rod.step(1e-3)
        history.append((rod.time, np.linalg.norm(rod.positions[tip] - rest_tip) * 1e3))
    print(f"released: tip {history[-1][1]:.3f} mm from rest after {history[-1][0]:.2f} s")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.2))
    for force_mn, pos in shapes.items():
        ax0.plot(pos[:, 0] * 1e3, pos[:, 2] * 1e3, label=f"{force_mn:g} mN")
    ax0.set(xlabel="x [mm]", ylabel="z [mm]", title=f"distal {free_length * 1e3:.0f} mm under a tip load (side view)")
    ax0.axis("equal")
    ax0.legend()
    t, d = np.array(history).T
    ax1.plot(t, d)
    ax1.set(xlabel="time [s]", ylabel="tip distance from rest [mm]", title="spring-back after release")
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    print(f"picture -> {out}")
    return {"rows": rows, "spring_back_mm": history[-1][1]}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="jtip_demo.png", help="PNG to write")
    parser.add_argument("--free-length-mm", type=float, default=100.0, help="free wire length, mm")
    args = parser.parse_args(argv)
    if not 20.0 <= args.free_length_mm <= 450.0:
        parser.error("--free-length-mm must lie in [20, 450]")
    run(args.out, args.free_length_mm * 1e-3)


if __name__ == "__main__":
    main()
