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
    for w in d.get("warmup", []):
        lines += ["", f"Not in the figures above: the process's first geometry ({w['arch']}, the largest the "
                      f"distribution draws), made before them, took {w['before_first_step_s']:.3f} s before its "
                      f"first step (a fresh process's arrays fault their pages in; a worker pays it once)."]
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
        f"{d['wall_s'] / 60:.1f} min"
        + (", simulation options changed: " + ", ".join(f"`{k}={v}`" for k, v in d["options"].items()) if d.get("options") else "")
        + f". {_prov(d)}.", "",
        "| figure | value |", "|---|---|",
        f"| unhandled exceptions | {d['unhandled_exceptions']} |",
        f"| episodes ending in a SimulationError | {d['sim_error_episodes']} "
        f"({d['sim_errors_per_10k_episodes']} per 10,000) |",
        f"| worst contact gap at an accepted step (field / exact check) | {d['worst_gap_mm']} mm / "
        f"{d['worst_exact_gap_mm']} mm |",
        f"| step time median / p99 / p99.9 / worst | {st['median']} / {st['p99']} / {st['p99.9']} / {st['max']} ms |",
    ]
    if "exact_checks" in d:
        lines.insert(-1, f"| penetrations beyond 0.1 mm: steps by the field / exact checks | "
                         f"{d['penetrating_steps_by_field']} / {d['penetrating_exact_checks']} of {d['exact_checks']:,} |")
    if "step_ms_without_field_builds" in d:
        sb = d["step_ms_without_field_builds"]
        lines.append(f"| the same without first-read brick builds | {sb['median']} / {sb['p99']} / {sb['p99.9']} / "
                     f"{sb['max']} ms |")
    if "slow_steps" in d:
        sl = d["slow_steps"]
        lines.append(f"| first-read brick builds' share of all step time | {100 * d['field_build_share_of_step_time']:.0f}% |")
        lines.append(f"| steps over {sl['over_ms']:g} ms | {sl['steps']:,} ({sl['per_10k_steps']} per 10,000); "
                     f"{sl['builds_over_half']:,} of them spent more than half of it building bricks |")
    cases = d.get("sim_error_cases", [])
    if cases:
        fwd = sum(c["forward"] for c in cases)
        lines.append(f"| of those, in forward-biased episodes | {fwd} of {len(cases)} |")
    if "hard_stretches" in d:
        lines.append(f"| hard stretches (>= 60 Newton iterations per step for >= 5 steps) | {d['hard_stretches']} "
                     f"({d['hard_stretches_per_10k_episodes']} per 10,000 episodes) |")
    if "fallbacks_per_10k_steps" in d:
        fb = d["fallbacks_per_10k_steps"]
        lines.append("| fallbacks per 10,000 steps: " + " / ".join(fb) + " | " + " / ".join(str(v) for v in fb.values()) + " |")
    if "mean" in it:
        lines.append(f"| Newton iterations per step mean / median / p99 / p99.9 / max | {it['mean']:.2f} / "
                     f"{it['median']:.0f} / {it['p99']:.0f} / {it['p99.9']:.0f} / {it['max']} |")
    else:
        lines.append(f"| Newton iterations per step median / p99 / max | {it['median']:.0f} / {it['p99']:.0f} / {it['max']} |")
    lines += [
              f"| geometry per arch median / max | {d['geometry_s_per_arch']['median']} / "
              f"{d['geometry_s_per_arch']['max']} s |"]
    for k, w in enumerate(d["rss_mb_per_worker"]):
        lines.append(f"| worker {k} resident memory: first / last tenth of its {w['arches']} arches, max | "
                     f"{w['first_tenth_mean']} / {w['last_tenth_mean']} MB, {w['max']} MB |")
    for k, w in enumerate(d.get("trimmed_rss_mb_per_worker", [])):
        lines.append(f"| the same after malloc_trim, worker {k} | "
                     f"{w['first_tenth_mean']} / {w['last_tenth_mean']} MB, {w['max']} MB |")
    return lines


def hard_steps(d: dict) -> list[str]:
    t = d["defaults"]["totals"]
    lines = [
        "## The soak's hard steps (`bench/hard_steps.py`)", "",
        f"The {t['cases']} recorded hard steps of the soak (wound-up wires; "
        f"`{d['cases_file']}`), each restored and stepped on a fresh distance field (cold: the step builds every "
        f"block it reads, those an episode would have built earlier included), then {d['reps']} times on the built "
        f"field (warm: the solver and its wall queries alone, median). {_prov(d)}.", "",
        "| case | arch | cold / warm ms | Newton iterations | backtracks | regularisations | follows | bisections |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in d["defaults"]["rows"]:
        if "error" in r:
            lines.append(f"| {r['arch_index']} | {r['geometry_id']} | error: {r['error']} | | | | | |")
            continue
        lines.append(f"| {r['arch_index']} | {r['geometry_id']} | {r['cold_ms']:.0f} / {r['warm_ms']:.0f} | "
                     f"{r['newton_iterations']} | {r['backtracks']} | {r['regularisations']} | "
                     f"{r['contact_follows']} | {r['bisections']} |")
    lines += ["", f"In total: {t['warm_ms']:.0f} ms warm ({t['warm_ms_per_iteration']} ms per Newton iteration), "
              f"{t['cold_ms']:.0f} ms cold; {t['backtracks_per_iteration']} backtracks and "
              f"{t['regularisations_per_iteration']} regularisations per iteration."]
    if "changed" in d:
        c = d["changed"]["totals"]
        lines.append(f"With {d['changed']['options']}: {c['warm_ms']:.0f} ms warm, {c['newton_iterations']:.0f} "
                     f"iterations, {c['errors']} errors.")
    return lines


def _load(d: dict) -> str:
    la = d.get("load_average_at_start")
    return f"; load average at the start {la[0]} / {la[1]} / {la[2]} (1 / 5 / 15 min)" if la else ""


def _step_rows(d: dict) -> list[str]:
    return [f"| ms per control step median / p90 / p95 / max | {d['median_ms_per_step']} / {d['p90_ms_per_step']} / "
            f"{d['p95_ms_per_step']} / {d['max_ms_per_step']} |",
            *([f"| CPU ms per control step median / p90 / max (leaves out the waits for a core) | "
               f"{d['cpu_median_ms_per_step']} / {d['cpu_p90_ms_per_step']} / {d['cpu_max_ms_per_step']} |"]
              if "cpu_median_ms_per_step" in d else []),
            f"| control steps per second / real-time factor | {d['steps_per_second']} / {d['real_time_factor']} |",
            f"| Newton iterations / factorisations per step | {d['newton_iterations_per_step']} / "
            f"{d['factorisations_per_step']} |",
            f"| time split: assembly / factor / solve / contact detection / rest | {d['split_assembly']:.0%} / "
            f"{d['split_factor']:.0%} / {d['split_solve']:.0%} / {d['split_contact_detection']:.0%} / "
            f"{d['split_rest']:.0%} |",
            f"| positions sha256 over {d['hashed_steps']} steps | `{d['positions_sha256']}` |"]


def step_arch(d: dict) -> list[str]:
    lines = [
        "## Control step in an arch (`bench/step_timing.py`)", "",
        f"The J-tip wire in a type {d['arch']} arch (seed {d['seed']}), {d['substeps']} substeps, contact and "
        f"friction on, {d['field']} distance field: 150 mm inserted, then {d['timed_steps']} timed control steps "
        f"of forward-biased random commands, single thread. {_prov(d)}{_load(d)}.", "",
        "| figure | value |", "|---|---|",
    ] + _step_rows(d)
    if d.get("failed_steps"):
        lines.append(f"| failed steps (reset and went on) | {d['failed_steps']} |")
    return lines + ["", "The hash is of the wire's node positions after every step the bench ran: a change that "
                        "should leave behaviour alone must leave it unchanged."]


def step_tube(d: dict) -> list[str]:
    w, f = d["window_timed_mm"], d["first_insertion_with_field_builds"]
    lines = [
        "## Control step in the reference simulator's tube (`bench/step_timing.py --scenario tube`)", "",
        f"The reference's speed set-up: a rigid tube of 10 mm lumen radius (160 mm straight, a 90-degree bend of "
        f"50 mm centerline radius, 200 mm straight), the wire pushed in from the mouth at "
        f"{d['insertion_speed_mm_per_s']:g} mm/s without rotation, {d['substeps']} substeps, contact and friction on. "
        f"Timed over the reference's window, {w[0]} to {w[1]} mm inserted ({d['timed_steps'] // d['repeats']} steps "
        f"per insertion), pooled over {d['repeats']} fresh insertions after a first one that built the "
        f"{f['field']} field's bricks. {_prov(d)}{_load(d)}.", "",
        "| figure | value |", "|---|---|",
    ] + _step_rows(d) + [
        f"| median per insertion | {' / '.join(str(x) for x in d['median_ms_per_step_per_repeat'])} ms |",
    ]
    if "fastest_of_repeats_ms_per_step" in d:
        q = d["fastest_of_repeats_ms_per_step"]
        lines.append(f"| each step's fastest insertion: median / p90 / max | {q['median']} / {q['p90']} / {q['max']} ms |")
    lines += [
        f"| first insertion, with the field's brick builds: median / max | {f['median_ms_per_step']} / "
        f"{f['max_ms_per_step']} ms |",
        f"| all insertions bit for bit alike | {'yes' if d['insertions_identical'] else 'no'} |",
        "", "The reference simulator (SOFA + BeamAdapter, 22 substeps of 6 ms) took 95-114 ms per control step in this "
            "tube with 22 + 40 beams and 177-227 ms with 22 + 218 beams, on one core of a machine of this kind.",
    ]
    return lines


def env(d: dict) -> list[str]:
    lines = [
        "## Environment against the bare simulation (`bench/env_timing.py`)", "",
        f"{d['steps']} control steps of forward-biased random commands in eval episodes on one type I arch "
        f"({d['episodes']} episodes; endings {', '.join(f'{k} {v}' for k, v in sorted(d['episode_endings'].items()))}"
        f"; mean inserted length {d['inserted_mm']['mean']} mm). The bare simulation replays the env's episode "
        f"boundaries and start rotations on the env's own Simulation, and every pass gave the same positions hash, "
        f"so both sides did the same simulation work; {d['repeats']} passes per side, alternating. "
        f"{_prov(d)}{_load(d)}.", "",
        "| ms per control step | env | bare simulation | overhead |", "|---|---|---|---|",
        f"| CPU time, median pass | {d['env_ms_per_step']:.3f} | {d['sim_ms_per_step']:.3f} | "
        f"{d['overhead_ms_per_step']:+.3f} ({d['overhead_fraction']:+.0%}) |",
    ]
    for key, name in (("wall_fastest_pass_per_step", "wall time, each step's fastest pass"),
                      ("wall_as_run", "wall time, median pass as run")):
        w = d[key]
        lines.append(f"| {name} | {w['env_ms_per_step']:.3f} | {w['sim_ms_per_step']:.3f} | "
                     f"{w['overhead_ms_per_step']:+.3f} ({w['overhead_fraction']:+.0%}) |")
    if "env_ms_per_reset" in d:
        lines.append(f"| CPU time per reset (median) | {d['env_ms_per_reset']:.3f} | {d['sim_ms_per_reset']:.3f} | |")
    per = ", ".join(f"{x:+.0%}" for x in d["overhead_fraction_per_repeat"])
    lines += ["", f"By CPU time the environment runs {d['env_steps_per_second']} steps per second against "
                  f"{d['sim_steps_per_second']} for the bare simulation: it adds {d['overhead_ms_per_step']:.3f} ms, "
                  f"{d['overhead_fraction']:+.0%} of the bare step (per pair of passes {per}). Target: at most +20%."]
    if "split_ms_per_step" in d:
        s = d["split_ms_per_step"]
        lines += ["", "Where an env step goes (CPU ms per step in an instrumented pass, not the figures above):", "",
                  "| part | ms per step |", "|---|---|"]
        lines += [f"| {k.replace('_', ' ')} | {v:.3f} |" for k, v in s.items() if k != "env_step_total"]
        lines += [f"| **env step** | {s['env_step_total']:.3f} |", "",
                  f"Rendering is off in these steps (render_mode None, as in training); an rgb_array frame costs "
                  f"{d['render_rgb_array_ms_per_frame']} ms of CPU (median)."]
    return lines


def throughput(d: dict) -> list[str]:
    lines = ["## Training throughput (`bench/train_throughput.py`)", "",
             f"Exploration with the untrained policy in one type I arch, and the learner's SAC updates on a synthetic "
             f"replay; each exploration figure is the median of {d.get('rounds', 1)} timings of {d.get('seconds', '?')} s, "
             f"the backends' order reversed every other round. {_prov(d)}.", ""]
    for emb in ("lstm", "ff", "none"):
        r = d.get(emb)
        if r is None:
            continue
        ex = r["explore_steps_per_s_by_backend_workers"]
        lines += [f"**{r['preset']}** ({'x'.join(map(str, r['hidden']))} MLP, embedding {r['embed_dim']}, batch "
                  f"{r['batch']} windows of {r['window']} steps):", "",
                  "| figure | value |", "|---|---|",
                  f"| learner updates/s, alone | {r['updates_per_s']} |"]
        for key in sorted(ex, key=lambda k: (int(k.split('-')[1]), k)):
            backend, w = key.split("-")
            line = f"| exploration steps/s, {w} worker{'s' if w != '1' else ''}, {backend} backend | {ex[key]:.0f}"
            other = ex.get(f"process-{w}")
            if backend == "ray" and other:
                line += f" ({ex[key] / other:.2f} x process)"
            lines.append(line + " |")
        for backend, (c_sps, c_ups) in r.get("concurrent_by_backend", {
                d["backends"][0]: (r["concurrent_explore_steps_per_s"], r["concurrent_updates_per_s"])}).items():
            lines.append(f"| {max(1, d['workers'] - 1)} worker beside the learner, {backend} backend | {c_sps:.0f} "
                         f"steps/s, {c_ups} updates/s |")
        one = ex.get("process-1")
        if one:
            lines.append(f"| workers one learner feeds at 1 update per 20 steps | {r['updates_per_s']} x 20 / {one:.0f} "
                         f"= {r['updates_per_s'] * 20 / one:.2f} |")
        lines.append("")
    return lines


def ray_identity(d: dict) -> list[str]:
    return ["## Evaluation over Ray against the serial run (`bench/ray_eval_identity.py`)", "",
            f"{d['episodes']} fixed episodes of `{d['checkpoint']}` with `endoarch-eval`, serially and on a local Ray "
            f"with {d['ray_workers']} workers: per-episode results (`eval_episodes.csv`) "
            f"{'identical byte for byte' if d['per_episode_identical'] else 'DIFFERENT'}, summaries "
            f"{'identical' if d['summary_identical'] else 'DIFFERENT'} (success {d['success']:.0%}); "
            f"{d['serial_s']} s serially, {d['ray_s']} s on Ray. {_prov(d)}.", ""]


def soak_hard_arches(d: dict) -> list[str]:
    """The soak on the arches of its hard stretches, after a solver change, beside the run before it."""
    before_path = RESULTS / "soak_hard_arches_before.json"
    if not before_path.exists():
        return []
    b = json.loads(before_path.read_text())
    lines = [
        "## The soak's hard arches, before and after a solver change (`bench/soak.py --only`)", "",
        f"The {d['arches']} arches of a 200-arch soak's hard stretches (seed {d['seed']}; arch indices "
        f"{', '.join(str(i) for i in d['only_arches'])}), {d['steps']:,} control steps each run, the same arches and "
        f"commands in both. Before: {_prov(b)}. After: {_prov(d)}. The two ran one after the other, each beside one "
        "other process, so their times are rough; the counts do not depend on the load.", "",
        "| figure | before | after |", "|---|---|---|",
    ]

    def row(name, f):
        lines.append(f"| {name} | {f(b)} | {f(d)} |")
    row("Newton iterations per step mean / p99 / p99.9 / max", lambda x: (
        f"{x['newton_iterations_per_step']['mean']:.2f} / {x['newton_iterations_per_step']['p99']:.0f} / "
        f"{x['newton_iterations_per_step']['p99.9']:.0f} / {x['newton_iterations_per_step']['max']}"))
    for name in ("bisections", "damped_substeps", "held_substeps", "patient_substeps"):
        row(f"{name} per 10,000 steps", lambda x, n=name: x["fallbacks_per_10k_steps"][n])
    row("hard stretches (>= 60 iterations per step for >= 5 steps)", lambda x: x["hard_stretches"])
    row("episodes ending in a SimulationError", lambda x: x["sim_error_episodes"])
    row("penetrations beyond 0.1 mm / worst exact gap", lambda x: f"{x['penetrations_beyond_0.1mm']} / {x['worst_exact_gap_mm']} mm")
    row("step ms without field builds p99 / p99.9 / max", lambda x: (
        f"{x['step_ms_without_field_builds']['p99']} / {x['step_ms_without_field_builds']['p99.9']} / "
        f"{x['step_ms_without_field_builds']['max']}"))
    row("wall time", lambda x: f"{x['wall_s']} s")
    return lines


SECTIONS = {"step_timing": step_arch, "step_timing_tube": step_tube, "env_timing": env,
            "geometry_timing": geometry, "soak": soak, "soak_hard_arches": soak_hard_arches, "hard_steps": hard_steps,
            "train_throughput": throughput, "train_throughput_2workers": throughput,
            "ray_eval_identity": ray_identity}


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
