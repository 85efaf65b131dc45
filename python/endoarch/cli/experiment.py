"""endoarch-experiment: the paper's generalisation experiments (its Fig. 8) as grids of training runs.

    endoarch-experiment seed-count --list              # the grid and each cell's state
    endoarch-experiment seed-count --build-evalset --workers 2   # once: the protocol's eval set
    endoarch-experiment seed-count                     # train every cell not done yet
    endoarch-experiment seed-count --only 'lstm-*'     # some cells (names or globs)
    endoarch-experiment scale-interpolation --only lstm-p10 lstm-p20 --steps 100000
    endoarch-experiment scale-extrapolation --dry-run  # each cell's endoarch-train command
    endoarch-experiment seed-count --collect           # only rebuild table and figure

Experiments: seed-count (type I, scale 1, training seed counts and a random-seed baseline,
evaluated on reachable combinations from seeds never trained on), scale-interpolation and
scale-extrapolation (type I, seed 13, training on the ends / the middle of the width/height
scale range 0.7-1.3, evaluated over all of it). Each cell trains in RUNS/<experiment>/<cell>/
(a normal run directory); its config.json, eval.csv, summary.json and curves.png are copied to
RESULTS/<experiment>/cells/<cell>/, and the grid is collected into RESULTS/<experiment>/
table.csv, table.md and figure.png. Cells with a summary.json are skipped; a cell whose run was
interrupted resumes from its last checkpoint. --set key=value overrides the config of every
cell (not the keys that define the grid). See endoarch.rl.experiments for the recipe.
"""

from __future__ import annotations

import argparse
import sys


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def build_parser() -> argparse.ArgumentParser:
    from endoarch.rl.experiments import DEFAULT_MAX_MINUTES, DEFAULT_STEPS, EMBEDDERS, EXPERIMENT_NAMES
    p = argparse.ArgumentParser(prog="endoarch-experiment", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("name", metavar="NAME", help=f"the experiment: {', '.join(EXPERIMENT_NAMES)}")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--list", action="store_true", help="show the grid's cells and their state (done/partial/todo)")
    mode.add_argument("--dry-run", action="store_true", help="print each selected cell's config, run nothing")
    mode.add_argument("--collect", action="store_true", help="only rebuild table and figure from finished cells")
    mode.add_argument("--build-evalset", action="store_true",
                      help="make the experiment's eval set with the look-ahead expert (seconds to half a "
                           "minute per draw per worker), then stop")
    p.add_argument("--only", nargs="+", metavar="CELL", default=None,
                   help="cells to run (names or glob patterns, e.g. 'lstm-*' ff-seeds16)")
    p.add_argument("--values", nargs="+", type=_int, metavar="V", default=None,
                   help="the grid's seed counts (seed-count) or range percentages (scale-*) instead of the "
                        "default ones")
    p.add_argument("--embedders", nargs="+", choices=EMBEDDERS, default=["lstm", "ff"],
                   help="embedders trained on each training set (default: lstm ff)")
    p.add_argument("--steps", type=_int, default=DEFAULT_STEPS,
                   help=f"exploration steps per cell (default {DEFAULT_STEPS})")
    p.add_argument("--max-minutes", type=float, default=DEFAULT_MAX_MINUTES,
                   help=f"cap on each cell's training wall time (default {DEFAULT_MAX_MINUTES:g}; 0 = none)")
    p.add_argument("--evalset", default=None, metavar="PATH",
                   help="the eval-set file (default RESULTS/evalsets/<protocol>.json)")
    p.add_argument("--runs-dir", default="runs", help="where the cells' run directories go (default runs)")
    p.add_argument("--results-dir", default="results", help="where tables, figures and cell files go "
                                                             "(default results)")
    p.add_argument("--workers", type=_int, default=1, help="processes for --build-evalset (default 1)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--set", nargs="+", action="extend", default=[], metavar="KEY=VALUE", dest="overrides",
                   help="config overrides for every cell (as endoarch-train's, e.g. --set num_workers=0 "
                        "eval_max_steps=450); not the keys that define the grid")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from endoarch.rl.experiments import EXPERIMENT_NAMES, Experiment
    if args.name not in EXPERIMENT_NAMES:
        print(f"endoarch-experiment: unknown experiment {args.name!r}; experiments: {', '.join(EXPERIMENT_NAMES)}",
              file=sys.stderr)
        return 2
    try:
        if args.workers < 1:
            raise ValueError(f"--workers must be >= 1, got {args.workers}")
        exp = Experiment(args.name, values=args.values, embedders=args.embedders, steps=args.steps,
                         max_minutes=args.max_minutes if args.max_minutes > 0 else None,
                         overrides=args.overrides, runs_dir=args.runs_dir, results_dir=args.results_dir,
                         evalset=args.evalset)
        cells = exp.select(args.only)
        if args.list:
            print(exp.listing())
            return 0
        if args.dry_run:
            print(exp.dry_run(cells))
            return 0
        if args.collect:
            rows = exp.collect()
            out = exp.results_dir / exp.name
            print(f"{len(rows)} finished cells of {len(exp.cells)} -> {out / 'table.csv'}, {out / 'table.md'}, "
                  f"{out / 'figure.png'}")
            return 0
        if args.build_evalset:
            es = exp.build_evalset(workers=args.workers, progress=not args.no_progress)
            m = es.metadata
            print(f"wrote {exp.evalset_path}: {len(es)} entries, kept {m['kept']}/{m['drawn']} draws")
            return 0
        outcomes = exp.run(cells, progress=not args.no_progress)
    except ValueError as e:
        print(f"endoarch-experiment: {e}", file=sys.stderr)
        return 2
    failed = [(n, o) for n, o in outcomes if o.startswith("failed")]
    ran = sum(o in ("ran", "resumed") for _, o in outcomes)
    print(f"[{exp.name}] {ran} cells trained, {sum(o == 'done' for _, o in outcomes)} already done, "
          f"{len(failed)} failed; table: {exp.results_dir / exp.name / 'table.md'}")
    for n, o in failed:
        print(f"[{exp.name}] {n}: {o}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
