"""The experiment runner (endoarch.rl.experiments, endoarch-experiment): each experiment's grid
(cell names, training sets against the paper's examples, held-out evaluation seeds), eval-set
checks, and tiny grids (two or three cells of about a hundred steps, hand-made two-entry eval
sets) that train, skip finished cells, resume an interrupted one, and collect table and figure."""

import csv
import dataclasses
import json
import re
import shlex
import shutil

import pytest

from endoarch.anatomy import AorticArch
from endoarch.cli import experiment as cli
from endoarch.envs.evalset import EvalSet
from endoarch.rl import apply_overrides, preset
from endoarch.rl.experiments import (EXPERIMENT_NAMES, Experiment, extrapolation_intervals,
                                     interpolation_intervals)

# tiny networks and episodes (as test_rl_train's TINY), applied to every cell
TINY = ["embed_dim=8", "hidden=[16, 16]", "batch_size=4", "window=6", "burn_in=3", "max_episode_steps=20",
        "heatup_steps=40", "steps_per_update=4", "eval_max_steps=15", "checkpoint_every=60", "num_workers=0",
        "geometry_cache_size=4", "log_every_episodes=1"]


def _evalset(path, geometries, branch="lsa"):
    es = EvalSet(metadata={"note": "hand-made for tests"})
    for g in geometries:
        pts = AorticArch.generate(**g).target_candidates[branch]
        es.append(g, branch, pts[len(pts) // 2])
    es.save(path)
    return path


def _held_out(path, seeds=(2**30, 2**30 + 1)):
    return _evalset(path, [{"arch_type": "I", "seed": s, "width_scale": 1.0, "height_scale": 1.0,
                            "diameter_scale": 1.0} for s in seeds])


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# --------------------------------------------------------------------------- the grids

def test_seed_count_grid(tmp_path):
    exp = Experiment("seed-count", results_dir=tmp_path)
    counts = [c.value for c in exp.cells if c.embedder == "lstm" and c.value is not None]
    assert counts[0] == 1 and max(counts) >= 2048 and counts == sorted(counts)
    assert {c.embedder for c in exp.cells} == {"lstm", "ff"}
    assert [c.name for c in exp.cells if c.baseline] == ["lstm-random", "ff-random"]
    assert "lstm-seeds16" in [c.name for c in exp.cells]
    for c in exp.cells:
        cfg = exp.config(c)
        assert cfg.embedder == c.embedder and cfg.name == c.name and cfg.arch_types == ["I"]
        assert cfg.width_scale == [1.0, 1.0] and cfg.height_scale == [1.0, 1.0] and cfg.seeds is None
        # a finite set [0, n) of seeds; the baseline draws from [0, 2^30); evaluation from [2^30, 2^31)
        assert cfg.seed_range == ([0, 2**30] if c.value is None else [0, c.value])
        assert cfg.eval_seed_range == [2**30, 2**31]
        assert cfg.total_steps == exp.steps and cfg.eval_episodes == 231 and cfg.evalset.endswith(".json")
    protocol = exp.spec.protocol.distribution
    assert protocol["seed_range"] == [2**30, 2**31] and protocol["arch_types"] == ["I"]
    assert exp.spec.protocol.n >= 200


def test_scale_grids_match_the_papers_examples(tmp_path):
    # the paper: 60% interpolation trains on 0.7-0.88 and 1.12-1.3, 60% extrapolation on 0.82-1.18
    # (the bounds are rounded to 6 decimals, so they compare equal to the paper's figures)
    assert interpolation_intervals(60) == [[0.7, 0.88], [1.12, 1.3]]
    assert extrapolation_intervals(60) == [[0.82, 1.18]]
    assert interpolation_intervals(100) == extrapolation_intervals(100) == [[0.7, 1.3]]
    for p in range(10, 101, 10):
        for pieces in (interpolation_intervals(p), extrapolation_intervals(p)):
            assert sum(hi - lo for lo, hi in pieces) == pytest.approx(0.6 * p / 100)
            assert all(0.7 - 1e-12 <= lo <= hi <= 1.3 + 1e-12 for lo, hi in pieces)
    for name, intervals in (("scale-interpolation", interpolation_intervals),
                            ("scale-extrapolation", extrapolation_intervals)):
        exp = Experiment(name, results_dir=tmp_path)
        assert [c.value for c in exp.cells if c.embedder == "ff"] == [10, 30, 50, 70, 90, 100]
        assert [c.name for c in exp.cells if c.baseline] == ["lstm-p100", "ff-p100"]
        cfg = exp.config(exp.cell("lstm", 30))
        assert cfg.seeds == [13] and cfg.width_scale == cfg.height_scale == intervals(30)
        # evaluated over the whole range, on the same single seed
        assert exp.spec.protocol.distribution["width_scale"] == [0.7, 1.3]
        assert exp.spec.protocol.distribution["seeds"] == [13]
    assert Experiment("scale-interpolation").evalset_path == Experiment("scale-extrapolation").evalset_path


def test_bad_input_is_refused(tmp_path, capsys):
    with pytest.raises(ValueError, match="unknown experiment 'seeds'.*seed-count"):
        Experiment("seeds")
    assert cli.main(["bogus", "--list"]) == 2
    assert "unknown experiment 'bogus'" in capsys.readouterr().err
    with pytest.raises(ValueError, match="range percentage"):
        Experiment("scale-interpolation", values=[0])
    with pytest.raises(ValueError, match="seed count"):
        Experiment("seed-count", values=[2**31])
    with pytest.raises(ValueError, match="seed_range is set by the experiment"):
        Experiment("seed-count", overrides=["seed_range=[0, 9]"])
    with pytest.raises(ValueError, match="--steps"):
        Experiment("seed-count", overrides=["total_steps=9"])
    with pytest.raises(ValueError, match="lr must be"):
        Experiment("seed-count", overrides=["lr=-1"])
    with pytest.raises(ValueError, match="matches no cell"):
        Experiment("seed-count").select(["lstm-seeds3"])
    assert [c.name for c in Experiment("seed-count", values=[1, 2]).select(["*-seeds2", "ff-random"])] == \
        ["lstm-seeds2", "ff-seeds2", "ff-random"]


def test_dry_run_prints_configs_that_endoarch_train_reads_back(tmp_path):
    exp = Experiment("scale-interpolation", values=[60], embedders=["ff"], results_dir=tmp_path)
    text = exp.dry_run()
    command = [line for line in text.splitlines() if line.startswith("endoarch-train")][0]
    args = shlex.split(command)
    assert args[:3] == ["endoarch-train", "--config", "quick"]
    assert apply_overrides(preset("quick"), args[3:]).to_dict() == exp.config(exp.cells[0]).to_dict()


def test_eval_set_checks(tmp_path):
    exp = Experiment("seed-count", values=[1, 4], results_dir=tmp_path, evalset=_held_out(tmp_path / "ok.json"))
    exp.load_evalset()  # held out: passes
    bad = Experiment("seed-count", values=[1, 4], evalset=_held_out(tmp_path / "bad.json", seeds=(2**30, 3)))
    # seed 3 lies in no protocol range (it is among the seeds of the 4-seed cell)
    with pytest.raises(ValueError, match="entry 1: seed 3 is outside"):
        bad.load_evalset()
    scale = Experiment("scale-extrapolation", values=[50], evalset=_evalset(
        tmp_path / "s.json", [{"arch_type": "I", "seed": 13, "width_scale": 1.31, "height_scale": 1.0,
                               "diameter_scale": 1.0}]))
    with pytest.raises(ValueError, match="width_scale 1.31 is outside"):
        scale.load_evalset()
    with pytest.raises(ValueError, match="does not exist.*--build-evalset"):
        Experiment("seed-count", results_dir=tmp_path / "none").run()
    with pytest.raises(ValueError, match="exists already"):  # an eval set is never overwritten
        exp.build_evalset()


def test_build_evalset_keeps_what_the_lookahead_expert_reaches(tmp_path):
    exp = Experiment("scale-extrapolation", values=[50], results_dir=tmp_path)
    # one entry instead of the protocol's 231 (the look-ahead expert takes seconds per draw)
    exp.spec = dataclasses.replace(exp.spec, protocol=dataclasses.replace(exp.spec.protocol, n=1))
    es = exp.build_evalset(progress=False)
    assert exp.evalset_path == tmp_path / "evalsets" / "typeI-seed13-scale0.7-1.3.json"
    again = exp.load_evalset()  # passes the protocol's checks
    assert again == es and len(es) == 1 and es.metadata["selector"].endswith("LookaheadExpert")
    g = es[0].geometry
    assert g["seed"] == 13 and 0.7 <= g["width_scale"] <= 1.3 and es[0].target_branch in ("lsa", "lcca")
    assert exp.config(exp.cells[0]).eval_episodes == 1


# --------------------------------------------------------------------------- tiny grids

def test_tiny_seed_count_grid_runs_skips_resumes_and_collects(tmp_path, capsys):
    es = _held_out(tmp_path / "held_out.json")
    common = ["seed-count", "--values", "1", "2", "--embedders", "lstm", "--steps", "120",
              "--runs-dir", str(tmp_path / "runs"), "--results-dir", str(tmp_path / "results"),
              "--evalset", str(es), "--no-progress", "--set", *TINY]
    exp = Experiment("seed-count", values=[1, 2], embedders=["lstm"], steps=120, overrides=TINY,
                     runs_dir=tmp_path / "runs", results_dir=tmp_path / "results", evalset=es)
    assert [c.name for c in exp.cells] == ["lstm-seeds1", "lstm-seeds2", "lstm-random"]
    assert [exp.state(c) for c in exp.cells] == ["todo"] * 3

    assert cli.main([*common, "--only", "lstm-seeds*"]) == 0
    assert [exp.state(c) for c in exp.cells] == ["done", "done", "todo"]
    out = tmp_path / "results" / "seed-count"
    for cell in ("lstm-seeds1", "lstm-seeds2"):
        files = sorted(p.name for p in (out / "cells" / cell).iterdir())
        assert files == sorted(["config.json", "eval.csv", "summary.json", "curves.png", "learner.csv"])
        learner = _rows(out / "cells" / cell / "learner.csv")
        assert list(learner[0]) == ["env_steps", "q1_loss", "q2_loss", "q_mean", "alpha", "entropy", "policy_loss"]
        steps = [int(r["env_steps"]) for r in learner]
        assert steps == sorted(steps) and steps[-1] <= json.loads((out / "cells" / cell / "summary.json").read_text())["env_steps"]
        assert all(0.0 < float(r["alpha"]) <= 1.0 for r in learner)
        cfg = json.loads((out / "cells" / cell / "config.json").read_text())
        assert cfg["seed_range"] == [0, int(cell[len("lstm-seeds"):])] and cfg["eval_episodes"] == 2
    # trained only on its seeds: the 2-seed cell's episodes ran on seeds 0 and 1
    with open(tmp_path / "runs" / "seed-count" / "lstm-seeds2" / "episodes.csv", newline="") as f:
        seeds = {int(re.search(r"-s(\d+)", r["geometry_id"]).group(1)) for r in csv.DictReader(f)}
    assert seeds <= {0, 1}
    assert not list(out.glob("**/last.pt")) and not list(out.glob("**/replay.npz"))
    assert (out / "best.pt").is_file() and json.loads((out / "best.json").read_text())["cell"].startswith("lstm-seeds")

    # the collected table holds the summaries' numbers
    rows = {r["cell"]: r for r in _rows(out / "table.csv")}
    assert set(rows) == {"lstm-seeds1", "lstm-seeds2"}
    for cell, r in rows.items():
        s = json.loads((out / "cells" / cell / "summary.json").read_text())
        fe = s["final_eval"]
        assert float(r["success"]) == fe["success"] and int(r["eval_episodes"]) == fe["eval_episodes"] == 2
        assert [float(r["ci95_lo"]), float(r["ci95_hi"])] == pytest.approx(fe["success_ci95"])
        assert int(r["successes"]) == round(fe["success"] * 2)
        assert int(r["env_steps"]) == s["env_steps"] >= 120 and int(r["train_episodes"]) == s["episodes"]
        assert int(r["updates"]) == s["updates"] and float(r["hours"]) == pytest.approx(s["wall_s"] / 3600, abs=1e-3)
        evals = _rows(out / "cells" / cell / "eval.csv")
        earlier = [float(e["success"]) for e in evals if int(e["env_steps"]) < s["env_steps"]]
        assert r["halfway_success"] == (repr(earlier[-1]) if earlier else "")
        losses = [float(x["q1_loss"]) for x in _rows(out / "cells" / cell / "learner.csv") if x["q1_loss"]]
        assert float(r["q1_loss_max"]) == max(losses)
        branches = fe["per_branch"]
        assert branches and {k for k in r if k.startswith("success_")} == {f"success_{b}" for b in branches}
        assert all(float(r[f"success_{b}"]) == v["success"] for b, v in branches.items())
    md = (out / "table.md").read_text()
    assert "| lstm-seeds2 | lstm | 2 seeds [0, 2) |" in md and "Not finished yet (1 of 3): lstm-random" in md
    assert (out / "figure.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    # finished cells are skipped (their summaries stay as they were); --list shows the states
    before = (out / "cells" / "lstm-seeds1" / "summary.json").read_text()
    assert exp.run(exp.select(["lstm-seeds1"]), progress=False, log=lambda *_: None) == [("lstm-seeds1", "done")]
    assert (out / "cells" / "lstm-seeds1" / "summary.json").read_text() == before
    random_run = tmp_path / "runs" / "seed-count" / "lstm-random"
    random_run.mkdir(parents=True)
    (random_run / "episodes.csv").write_text("episode\n")
    capsys.readouterr()
    assert cli.main([*common, "--list"]) == 0
    listing = capsys.readouterr().out
    assert re.search(r"lstm-seeds1\s+done", listing) and re.search(r"lstm-random\s+partial", listing)

    # an interrupted cell (a checkpoint, no summary) resumes from it; one started with other
    # settings is refused, and the grid goes on
    run2 = tmp_path / "runs" / "seed-count" / "lstm-seeds2"
    (run2 / "summary.json").unlink()
    (out / "cells" / "lstm-seeds2" / "summary.json").unlink()
    assert exp.state(exp.cells[1]) == "partial"
    other = Experiment("seed-count", values=[1, 2], embedders=["lstm"], steps=120, overrides=TINY + ["lr=5e-4"],
                       runs_dir=tmp_path / "runs", results_dir=tmp_path / "results", evalset=es)
    [(name, outcome)] = other.run(other.select(["lstm-seeds2"]), progress=False, log=lambda *_: None)
    assert name == "lstm-seeds2" and outcome.startswith("failed") and "lr" in outcome
    assert exp.run(exp.select(["lstm-seeds2"]), progress=False, log=lambda *_: None) == [("lstm-seeds2", "resumed")]
    assert exp.state(exp.cells[1]) == "done"

    # --collect rebuilds table and figure from the finished cells only (from the committed copies
    # where the run is gone); a critic whose loss ran away is marked (here by a learner.csv
    # edited to hold one)
    shutil.rmtree(tmp_path / "runs" / "seed-count" / "lstm-seeds1")
    (out / "table.csv").unlink()
    (out / "figure.png").unlink()
    learner = out / "cells" / "lstm-seeds1" / "learner.csv"
    lines = learner.read_text().splitlines()
    cols = lines[1].split(",")
    cols[1] = "4.5e10"
    learner.write_text("\n".join([lines[0], ",".join(cols), *lines[2:]]) + "\n")
    assert cli.main([*common, "--collect"]) == 0
    rows = {r["cell"]: r for r in _rows(out / "table.csv")}
    assert set(rows) == {"lstm-seeds1", "lstm-seeds2"} and float(rows["lstm-seeds1"]["q1_loss_max"]) == 4.5e10
    md = (out / "table.md").read_text()
    assert "| 4.5e+10 (unstable) |" in md and md.count("(unstable)") == 1
    assert (out / "figure.png").stat().st_size > 0


def test_tiny_scale_interpolation_cell_trains_on_both_ends(tmp_path):
    geometries = [{"arch_type": "I", "seed": 13, "width_scale": w, "height_scale": h, "diameter_scale": 1.0}
                  for w, h in ((1.0, 1.0), (0.75, 1.25))]
    exp = Experiment("scale-interpolation", values=[20], embedders=["ff"], steps=100, overrides=TINY,
                     runs_dir=tmp_path / "runs", results_dir=tmp_path / "results",
                     evalset=_evalset(tmp_path / "scale.json", geometries, branch="lcca"))
    assert exp.run(progress=False, log=lambda *_: None) == [("ff-p20", "ran")]
    with open(tmp_path / "runs" / "scale-interpolation" / "ff-p20" / "episodes.csv", newline="") as f:
        ids = [r["geometry_id"] for r in csv.DictReader(f)]
    assert ids
    for gid in ids:  # every training arch: seed 13, width and height in 0.7-0.76 or 1.24-1.3
        assert "-s13-" in gid
        for key in ("w", "h"):
            v = float(re.search(rf"-{key}([0-9.]+)", gid).group(1))
            assert 0.7 <= v <= 0.76 or 1.24 <= v <= 1.3, gid
    rows = _rows(tmp_path / "results" / "scale-interpolation" / "table.csv")
    assert [(r["cell"], r["training_set"], r["eval_episodes"]) for r in rows] == \
        [("ff-p20", "20%: 0.7-0.76 + 1.24-1.3", "2")]
    assert (tmp_path / "results" / "scale-interpolation" / "figure.png").is_file()


def test_every_experiment_has_a_grid():
    assert EXPERIMENT_NAMES == ("seed-count", "scale-interpolation", "scale-extrapolation")


def test_the_scale_experiments_share_their_full_range_cells(tmp_path):
    geometries = [{"arch_type": "I", "seed": 13, "width_scale": w, "height_scale": h, "diameter_scale": 1.0}
                  for w, h in ((1.0, 1.0), (0.75, 1.25))]
    es = _evalset(tmp_path / "scale.json", geometries, branch="lcca")
    kw = dict(values=[30, 100], embedders=["ff"], steps=100, overrides=TINY, runs_dir=tmp_path / "runs",
              results_dir=tmp_path / "results", evalset=es)
    interp, extrap = Experiment("scale-interpolation", **kw), Experiment("scale-extrapolation", **kw)
    # only the full range is the same training set in both; other settings make another run
    assert interp.twin(interp.cell("ff", 30)) is None
    twin_exp, twin_cell = extrap.twin(extrap.cell("ff", 100))
    assert (twin_exp.name, twin_cell.name) == ("scale-interpolation", "ff-p100")
    assert extrap.twin(extrap.cell("ff", 30)) is None

    assert interp.run(interp.select(["ff-p100"]), progress=False, log=lambda *_: None) == [("ff-p100", "ran")]
    assert extrap.state(extrap.cell("ff", 100)) == "done" and extrap.differs(extrap.cell("ff", 100)) == []
    # a grid with other settings sees the twin's run as done with settings that differ, as its own
    other = Experiment("scale-extrapolation", **{**kw, "overrides": TINY + ["lr=5e-4"]})
    assert other.state(other.cell("ff", 100)) == "done" and other.differs(other.cell("ff", 100)) == ["lr"]
    assert extrap.run(extrap.select(["ff-p100"]), progress=False, log=lambda *_: None) == [("ff-p100", "done")]
    assert not (tmp_path / "runs" / "scale-extrapolation").exists()  # nothing trained twice
    a, b = (tmp_path / "results" / name / "cells" / "ff-p100" for name in ("scale-interpolation", "scale-extrapolation"))
    for f in ("summary.json", "eval.csv", "config.json", "learner.csv"):
        assert (b / f).read_bytes() == (a / f).read_bytes()
    [row] = _rows(tmp_path / "results" / "scale-extrapolation" / "table.csv")
    assert row["cell"] == "ff-p100" and row["baseline"] == "True"
    assert float(row["success"]) == json.loads((a / "summary.json").read_text())["final_eval"]["success"]
    md = (tmp_path / "results" / "scale-extrapolation" / "table.md").read_text()
    assert "ff-p100 (scale-interpolation)" in md and "Not finished yet (1 of 2): ff-p30" in md
    assert "[shared with scale-interpolation]" in extrap.listing()
