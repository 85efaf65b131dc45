"""Evaluation over Ray against the serial evaluation: the same fixed episodes of a committed
policy run by ``endoarch-eval`` serially and with ``--backend ray --workers W`` (a local Ray),
and their per-episode files compared byte for byte.

    python bench/ray_eval_identity.py [--checkpoint results/full-variation/ff/best.pt] [--episodes 100] [--workers 2]

The target (issue: Ray backend): 100 fixed episodes with 2 Ray workers give bit for bit the
per-episode results of the serial run. Every episode is deterministic given its index, so any
difference is a bug. Ends with one JSON line of the figures, also written to --out (default
bench/results/ray_eval_identity.json).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from endoarch.cli import evaluate as cli_eval

sys.path.insert(0, str(Path(__file__).resolve().parent))
from provenance import write_result  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default=str(ROOT / "results" / "full-variation" / "ff" / "best.pt"))
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", default=None, help="JSON file (default bench/results/ray_eval_identity.json)")
    args = p.parse_args()
    seconds, files = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for backend in ("serial", "ray"):
            out = Path(tmp) / backend
            argv = [args.checkpoint, "--episodes", str(args.episodes), "--out", str(out), "--backend", backend,
                    "--trajectories", "0"]
            if backend == "ray":
                argv += ["--workers", str(args.workers)]
            t0 = time.perf_counter()
            if cli_eval.main(argv) != 0:
                sys.exit(f"endoarch-eval --backend {backend} failed")
            seconds[backend] = round(time.perf_counter() - t0, 1)
            files[backend] = {name: (out / name).read_bytes() for name in ("eval_episodes.csv", "results.json")}
        rows = files["serial"]["eval_episodes.csv"].decode().strip().splitlines()[1:]
        same = files["serial"]["eval_episodes.csv"] == files["ray"]["eval_episodes.csv"]
        serial_results = json.loads(files["serial"]["results.json"])["results"]
        ray_results = json.loads(files["ray"]["results.json"])["results"]
    figures = {
        "checkpoint": str(Path(args.checkpoint).resolve().relative_to(ROOT)) if Path(args.checkpoint).resolve()
        .is_relative_to(ROOT) else args.checkpoint,
        "episodes": args.episodes, "ray_workers": args.workers, "episode_rows": len(rows),
        "per_episode_identical": same, "summary_identical": serial_results == ray_results,
        "success": serial_results[next(iter(serial_results))]["success"],
        "serial_s": seconds["serial"], "ray_s": seconds["ray"],
    }
    write_result("ray_eval_identity", figures, args.out)
    print(f"{len(rows)} episodes: per-episode results {'identical' if same else 'DIFFER'} "
          f"(serial {seconds['serial']} s, Ray with {args.workers} workers {seconds['ray']} s)")
    print(json.dumps(figures))
    if not same:
        sys.exit(1)


if __name__ == "__main__":
    main()
