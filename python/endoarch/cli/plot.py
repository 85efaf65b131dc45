"""endoarch-plot: training curves of one or more runs in one figure (like the paper's Fig. 5).

    endoarch-plot runs/cpu-lstm-... runs/cpu-ff-... --out curves.png

Evaluation success, translation speed and trajectory length against exploration steps (top)
and episodes (bottom); the exploration episodes' rolling means are dashed.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="endoarch-plot", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dirs", nargs="+")
    p.add_argument("--out", default="curves.png")
    args = p.parse_args(argv)
    missing = [d for d in args.run_dirs if not (Path(d) / "eval.csv").exists() and not (Path(d) / "episodes.csv").exists()]
    if missing:
        print(f"endoarch-plot: error: no eval.csv / episodes.csv in {missing}", file=sys.stderr)
        return 2
    from endoarch.rl.plots import plot_runs
    print(f"[endoarch-plot] wrote {plot_runs(args.run_dirs, args.out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
