"""``endoarch-arch``: draw, inspect and export generated aortic arches.

    endoarch-arch --type I --seed 3 --out arch.png
    endoarch-arch --gallery --seed 0 --out gallery.png
    endoarch-arch --type VI --seed 5 --export-mesh arch.stl --export-centerlines arch.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from endoarch.anatomy.arch_types import VALID_ARCH_TYPES


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="endoarch-arch", description=__doc__.split("\n\n")[0])
    p.add_argument("--type", default="I", help=f"arch type: {', '.join(VALID_ARCH_TYPES)}")
    p.add_argument("--seed", type=int, default=0, help="generator seed (>= 0)")
    p.add_argument("--width", type=float, default=1.0, help="width scale (x and y)")
    p.add_argument("--height", type=float, default=1.0, help="height scale (z)")
    p.add_argument("--diameter", type=float, default=1.0, help="lumen diameter scale")
    p.add_argument("--out", help="PNG to write (3-D view + LAO projection, or the gallery)")
    p.add_argument("--gallery", action="store_true",
                   help="draw every arch type and a width / height scaling strip")
    p.add_argument("--target-seed", type=int, default=None,
                   help="also draw a target sampled with this seed and the path to it")
    p.add_argument("--no-mesh", action="store_true", help="centerlines only (fast)")
    p.add_argument("--triangles", type=int, default=None,
                   help="triangles of the drawn mesh (default 6000)")
    p.add_argument("--dpi", type=int, default=120)
    p.add_argument("--cache-dir", default=None, help="mesh cache folder")
    p.add_argument("--export-mesh", help="write the lumen mesh (.stl, .obj, .vtp)")
    p.add_argument("--export-centerlines", help="write centerlines (.json, .npz, .vtp)")
    return p


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    from endoarch.anatomy import AorticArch
    from endoarch.anatomy.drawing import DRAWING_TRIANGLES

    triangles = args.triangles or DRAWING_TRIANGLES
    try:
        arch = None if args.gallery else AorticArch.generate(
            args.type, args.seed, args.width, args.height, args.diameter)
    except ValueError as e:
        print(f"endoarch-arch: {e}", file=sys.stderr)
        return 2

    if arch is not None:
        lo, hi = arch.bounding_box()
        summary = {"geometry_id": arch.geometry_id, "type": arch.resolved_type,
                   "bounding_box_mm": [lo.round(1).tolist(), hi.round(1).tolist()],
                   "branches": {n: {"parent": b.parent, "origin": b.origin,
                                    "points": len(b.centerline),
                                    "length_mm": round(b.length, 1),
                                    "diameter_mm": [round(2 * b.radii[0], 1),
                                                    round(2 * b.radii[-1], 1)]}
                                for n, b in arch.branches.items()}}
        print(json.dumps(summary, indent=1))
        if args.export_mesh:
            t = time.perf_counter()
            arch.save_mesh(args.export_mesh, cache_dir=args.cache_dir)
            print(f"mesh -> {args.export_mesh} ({time.perf_counter() - t:.2f} s)")
        if args.export_centerlines:
            arch.save_centerlines(args.export_centerlines)
            print(f"centerlines -> {args.export_centerlines}")

    if args.out:
        from endoarch.anatomy.drawing import figure_arch, figure_gallery
        if args.gallery:
            fig = figure_gallery(args.seed, mesh=not args.no_mesh, cache_dir=args.cache_dir,
                                 diameter_scale=args.diameter, triangles=triangles)
        else:
            target = None
            if args.target_seed is not None:
                import numpy as np
                _, target = arch.sample_target(np.random.default_rng(args.target_seed))
            fig = figure_arch(arch, mesh=not args.no_mesh, cache_dir=args.cache_dir,
                              triangles=triangles, target=target)
        fig.savefig(args.out, dpi=args.dpi)
        print(f"picture -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
