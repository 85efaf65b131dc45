"""docs/benchmarks.md from the committed benchmark results (bench/results/*.json).

    python bench/report.py            # rewrites docs/benchmarks.md

Each section states what was measured, on which commit and machine, and the figures; nothing
here is typed by hand, so the page follows the results files.
"""

from __future__ import annotations

import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"
OUT = ROOT / "docs" / "benchmarks.md"


def _prov(d: dict) -> str:
    p = d.get("provenance", {})
    text = (f"commit `{p.get('commit', '?')}`, {p.get('cpu', '?')}, {p.get('cores', '?')} cores, "
            f"{p.get('memory_gb', '?')} GB, Python {p.get('python', '?')}, {p.get('utc', '?')}")
    return text + (f" ({p['note']})" if p.get("note") else "")


def geometry(d: dict) -> list[str]:
    s = d["split_median_s"]
    b = d["before_first_step_s"]
    lines = [
        "## A new arch (`bench/geometry_timing.py`)", "",
        f"{d['arches']} arches of the paper's distribution (seed {d['seed']}), each meshed without the disk cache, "
        f"then one {d['episode_steps']}-step episode of forward-biased random commands. {_prov(d)}.", "",
        "| before the first step | median | max |", "|---|---|---|",
        f"| total | {b['median']:.3f} s | {b['max']:.3f} s |",
    ]
    names = {"generate_s": "arch generation", "mesh_field_s": "mesh: voxel field",
             "mesh_marching_cubes_s": "mesh: marching cubes", "mesh_decimation_s": "mesh: decimation",
             "vessel_mesh_s": "VesselMesh (validation, normals)", "field_index_s": "distance field: brick index",
             "simulation_s": "Simulation"}
    lines += [f"| {names[k]} | {v:.3f} s | |" for k, v in s.items()]
    e = d["episode_bricks_built_s"]
    lines += ["", "| during the first episode | median | max |", "|---|---|---|",
              f"| episode wall time (simulation + bricks) | {d['episode_s']['median']:.3f} s | {d['episode_s']['max']:.3f} s |",
              f"| field bricks built on first read | {e['median']:.3f} s | {e['max']:.3f} s |",
              f"| share of the band's bricks built | {100 * d['episode_bricks_built_fraction']:.1f}% | |",
              f"| field memory after the episode | {d['field_mb_after_episode']['median']:.1f} MB | "
              f"{d['field_mb_after_episode']['max']:.1f} MB |",
              f"| resident memory per cached geometry (cache of {d['cache']}) | "
              f"{d['rss_growth_mb_per_cached_geometry']:.0f} MB | |"]
    if "eager_field_s" in d:
        lines += ["", f"Side by side in the same run, the eager field build of the same meshes (all bricks up "
                      f"front, all cores): {d['eager_field_s']['median']:.2f} s median "
                      f"({d['eager_field_s']['max']:.2f} s max), {d['eager_field_mb']['median']:.0f} MB."]
    return lines


def soak(d: dict) -> list[str]:
    st, it = d["step_ms"], d["newton_iterations_per_step"]
    lines = [
        "## Soak (`bench/soak.py`)", "",
        f"{d['steps']:,} control steps in {d['episodes']:,} episodes of {d['episode_steps']} steps over "
        f"{d['arches']:,} arches of the paper's distribution, {d['workers']} worker processes, "
        f"{d['wall_s'] / 60:.1f} min. {_prov(d)}.", "",
        "| figure | value |", "|---|---|",
        f"| unhandled exceptions | {d['unhandled_exceptions']} |",
        f"| episodes ending in a SimulationError | {d['sim_error_episodes']} "
        f"({d['sim_errors_per_10k_episodes']} per 10,000) |",
        f"| worst contact gap at an accepted step (field / exact check) | {d['worst_gap_mm']} mm / "
        f"{d['worst_exact_gap_mm']} mm |",
        f"| step time median / p99 / p99.9 / worst | {st['median']} / {st['p99']} / {st['p99.9']} / {st['max']} ms |",
    ]
    if "step_ms_without_field_builds" in d:
        sb = d["step_ms_without_field_builds"]
        lines.append(f"| the same without first-read brick builds | {sb['median']} / {sb['p99']} / {sb['p99.9']} / "
                     f"{sb['max']} ms |")
    cases = d.get("sim_error_cases", [])
    if cases:
        fwd = sum(c["forward"] for c in cases)
        lines.append(f"| of those, in forward-biased episodes | {fwd} of {len(cases)} |")
    if "hard_stretches" in d:
        lines.append(f"| hard stretches (>= 60 Newton iterations per step for >= 5 steps) | {d['hard_stretches']} "
                     f"({d['hard_stretches_per_10k_episodes']} per 10,000 episodes) |")
    lines += [f"| Newton iterations per step median / p99 / max | {it['median']:.0f} / {it['p99']:.0f} / {it['max']} |",
              f"| geometry per arch median / max | {d['geometry_s_per_arch']['median']} / "
              f"{d['geometry_s_per_arch']['max']} s |"]
    for k, w in enumerate(d["rss_mb_per_worker"]):
        lines.append(f"| worker {k} resident memory: first / last tenth of its {w['arches']} arches, max | "
                     f"{w['first_tenth_mean']} / {w['last_tenth_mean']} MB, {w['max']} MB |")
    return lines


SECTIONS = {"geometry_timing": geometry, "soak": soak}


def main():
    lines = ["# Benchmarks", "",
             "Generated by `python bench/report.py` from `bench/results/*.json`; rerun the benchmarks to refresh.", ""]
    for name, fn in SECTIONS.items():
        path = RESULTS / f"{name}.json"
        if path.exists():
            lines += fn(json.loads(path.read_text())) + [""]
    OUT.parent.mkdir(exist_ok=True)
    OUT.write_text("\n".join(lines))
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
