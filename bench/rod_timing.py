"""Time one Newton iteration (assembly + factorisation + solve) of the rod for 60 and 240 nodes,
block-tridiagonal vs CHOLMOD, in one run. Single thread. Ends with one JSON line of the figures.

Target (issue: rod core): a 240-node Newton iteration well under 100 us on one core.
"""

import json
import os
import platform

import numpy as np

from endoarch.sim import Rod, Section, WireSpec


def jtip_rod(num_nodes: int) -> Rod:
    """The paper's J-tip wire with num_nodes nodes (a quarter of the elements in the tip arc),
    clamped at the proximal end and bent by a tip load so the geometric terms are non-trivial."""
    base = WireSpec.jtip_paper()
    elements = num_nodes - 1
    tip_elements = max(2, elements // 4)
    sections = [
        Section(kind=s.kind, length=s.length, radius=s.radius, youngs_modulus=s.youngs_modulus,
                poisson_ratio=s.poisson_ratio, density=s.density, arc_radius=s.arc_radius,
                num_elements=n)
        for s, n in zip(base.sections, (elements - tip_elements, tip_elements))
    ]
    rod = Rod(WireSpec(sections, "jtip_bench"), 0)
    rod.clamp(0)
    rod.set_force(rod.num_nodes - 1, [0.0, 0.0, 2e-3])
    rod.solve_static(load_steps=4)
    return rod


def main() -> None:
    repeats = int(os.environ.get("ENDOARCH_BENCH_REPEATS", "2000"))
    figures = {"machine": platform.processor() or platform.machine(), "cores": os.cpu_count(), "repeats": repeats}
    print(f"{'nodes':>6} {'solver':>18} {'assembly us':>12} {'factor us':>10} {'solve us':>9} {'total us':>9}")
    for n in (60, 240):
        rod = jtip_rod(n)
        for solver in ("block_tridiagonal", "cholmod"):
            rod.linear_solver = solver
            rod.time_newton_iteration(max(10, repeats // 20))  # warm-up
            best = min((rod.time_newton_iteration(repeats // 5) for _ in range(5)), key=lambda t: t["total"])
            us = {k: v * 1e6 for k, v in best.items()}
            print(f"{n:>6} {solver:>18} {us['assembly']:>12.1f} {us['factor']:>10.1f} {us['solve']:>9.1f} {us['total']:>9.1f}")
            figures[f"newton_iteration_us_{solver}_{n}"] = round(us["total"], 2)
            figures[f"assembly_us_{solver}_{n}"] = round(us["assembly"], 2)
        figures[f"cholmod_over_btd_{n}"] = round(
            figures[f"newton_iteration_us_cholmod_{n}"] / figures[f"newton_iteration_us_block_tridiagonal_{n}"], 2)
    print(json.dumps(figures))


if __name__ == "__main__":
    np.set_printoptions(precision=4)
    main()
