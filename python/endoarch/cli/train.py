"""endoarch-train: train the recurrent SAC controller.

    endoarch-train                               # the quick preset (about 14 minutes)
    endoarch-train --config cpu-lstm total_steps=500000 num_workers=2
    endoarch-train --config my_run.toml          # a file: full config or {preset = ..., overrides}
    endoarch-train --resume runs/<run>           # a run folder: go on from its last checkpoint
    endoarch-train --list-presets
"""

from __future__ import annotations

import argparse
import json
import sys


def main(argv=None) -> int:
    from endoarch.rl import PRESETS, apply_overrides, load_config, train
    p = argparse.ArgumentParser(prog="endoarch-train", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default=None, help=f"a preset ({', '.join(PRESETS)}) or a .json/.toml file "
                                                   "(default: quick)")
    p.add_argument("--resume", default=None, metavar="RUN_DIR", help="continue a run from its last checkpoint")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (log lines only)")
    p.add_argument("--list-presets", action="store_true")
    p.add_argument("overrides", nargs="*", help="config overrides key=value (e.g. embedder=ff seed=3)")
    args = p.parse_args(argv)
    if args.list_presets:
        for name, d in PRESETS.items():
            print(f"{name:<11} {json.dumps(d)}")
        return 0
    try:
        if args.resume:
            import pathlib
            saved = load_config(str(pathlib.Path(args.resume) / "config.json"))
            cfg = apply_overrides(saved, args.overrides) if args.overrides else None
            summary = train(cfg, resume=args.resume, progress=not args.no_progress)
        else:
            cfg = apply_overrides(load_config(args.config), args.overrides)
            summary = train(cfg, progress=not args.no_progress)
    except (ValueError, FileNotFoundError, FileExistsError) as e:
        print(f"endoarch-train: error: {e}", file=sys.stderr)
        return 2
    fe = summary["final_eval"]
    print(f"[endoarch-train] {summary['stop_reason']}: {summary['env_steps']} steps, {summary['episodes']} "
          f"episodes, {summary['updates']} updates in {summary['wall_s']:.0f} s")
    print(f"[endoarch-train] final evaluation: success {100 * fe['success']:.1f}% over {fe['eval_episodes']} "
          f"episodes (best {100 * summary['best_eval_success']:.1f}%), translation speed "
          f"{fe['average_translation_speed']:.1f} mm/s, trajectory {fe['trajectory_length']:.0f} mm")
    print(f"[endoarch-train] run directory: {summary['run_dir']} (curves.png, eval.csv, best.pt)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
