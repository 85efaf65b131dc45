"""End-to-end: tiny training runs of each embedder (train, evaluate, checkpoint, resume), configs
and the command-line tools."""

import json
import os

import numpy as np
import pytest
import torch

from endoarch.rl import PRESETS, TrainConfig, apply_overrides, load_config, load_policy, preset, train
from endoarch.rl.collect import InlineSource

from tiny_runs import TINY
from tiny_runs import csv_rows as _rows
from tiny_runs import tiny_config as _tiny


@pytest.mark.parametrize("embedder", ["lstm", "ff", "none"])
def test_tiny_run_trains_evaluates_checkpoints_and_resumes(tmp_path, embedder):
    cfg = _tiny(tmp_path, f"embedder='{embedder}'", f"name='{embedder}'")
    s = train(cfg, progress=False)
    run = tmp_path / embedder
    assert s["env_steps"] >= 120 and s["stop_reason"] == "total_steps"
    # updates keep the configured ratio after heat-up: (steps - 40) / 4 + 1
    assert s["updates"] == int((s["env_steps"] - 40) / 4) + 1
    for f in ("config.json", "episodes.csv", "eval.csv", "last.pt", "replay.npz", "best.pt",
              "summary.json", "curves.png"):
        assert (run / f).exists(), f
    assert len(list((run / "tb").iterdir())) >= 1
    evals = _rows(run / "eval.csv")
    assert [int(r["env_steps"]) for r in evals][0] >= 60 and len(evals) >= 2
    # one periodic evaluation per interval crossed, however far exploration ran past it
    marks = [int(r["env_steps"]) // 60 for r in evals[:-1]]  # the last row: the final evaluation
    assert marks == sorted(set(marks))
    episodes = _rows(run / "episodes.csv")
    assert sum(int(r["steps"]) for r in episodes) == s["env_steps"]

    # resume with a larger budget: counters, replay and networks continue
    before = torch.load(run / "last.pt", weights_only=False)
    cfg2 = apply_overrides(TrainConfig.from_dict(json.loads((run / "config.json").read_text())),
                           ["total_steps=200"])
    s2 = train(cfg2, resume=run, progress=False)
    assert s2["env_steps"] >= 200 and s2["episodes"] > s["episodes"]
    assert s2["updates"] == int((s2["env_steps"] - 40) / 4) + 1
    after = torch.load(run / "last.pt", weights_only=False)
    assert after["counters"]["generation"] == 1
    assert len(_rows(run / "episodes.csv")) == s2["episodes"]
    # the resumed learner started from the saved weights (then trained on)
    k = next(iter(before["sac"]["actor"]))
    assert not torch.equal(before["sac"]["actor"][k], after["sac"]["actor"][k])

    pol = load_policy(run)
    pol.reset()
    a = pol.act(np.zeros(16, np.float32))
    assert a.shape == (2,) and np.all(np.abs(a) <= 1)


def test_a_learner_behind_its_exploration_makes_the_due_updates_before_it_ends(tmp_path, monkeypatch):
    # Episodes arriving in bursts (many workers, a loaded learner) leave the learner behind:
    # at most 25 updates per loop pass. The run still ends with exactly the updates its steps
    # are due, not with whatever the lag was when the last episode came in.
    from endoarch.rl.train import Trainer
    real_collect = Trainer._collect
    passes = []

    def bursty(self, source):
        passes.append(self._due_updates() - self.sac.updates)
        return sum(real_collect(self, source) for _ in range(12))  # ~240 steps: ~60 updates due
    monkeypatch.setattr(Trainer, "_collect", bursty)
    s = train(_tiny(tmp_path, "total_steps=600", "eval_every=100000"), progress=False)
    assert max(passes) > 25  # the learner was behind at some pass
    assert s["env_steps"] >= 600 and s["updates"] == int((s["env_steps"] - 40) / 4) + 1


FULL_TINY = ["embed_dim=8", "hidden=[16, 16]", "batch_size=4", "window=6", "burn_in=3",
             "max_episode_steps=20", "heatup_steps=40", "steps_per_update=4", "total_steps=160",
             "eval_every=80", "eval_episodes=2", "eval_max_steps=15", "checkpoint_every=80",
             "num_workers=0", "max_minutes=None", "geometry_cache_size=2"]


@pytest.mark.parametrize("embedder", ["lstm", "ff", "none"])
def test_full_variation_presets_train_and_evaluate_on_held_out_arches(tmp_path, embedder):
    """The full-variation presets (the paper's task) in a tiny run: they train on arches of the
    training seed range, evaluate on the disjoint range, and write the run's files."""
    from endoarch.rl.evaluation import RandomController, evaluate

    cfg = apply_overrides(preset(f"full-{embedder}"), FULL_TINY + [f"runs_dir='{tmp_path}'", f"name='{embedder}'"])
    assert cfg.embedder == embedder and cfg.seeds is None and cfg.target_branches is None
    assert cfg.max_insertion_force == 0.0 and (cfg.max_episode_steps, cfg.eval_max_steps) == (20, 15)
    s = train(cfg, progress=False)
    run = tmp_path / embedder
    for f in ("config.json", "episodes.csv", "eval.csv", "last.pt", "best.pt", "summary.json", "curves.png"):
        assert (run / f).exists(), f
    assert s["env_steps"] >= 160 and len(_rows(run / "eval.csv")) >= 2
    # the summary says which code and machine made it (this test runs from a git checkout)
    from endoarch.provenance import git_commit
    assert s["commit"] == s["provenance"]["commit"] == (git_commit() or "unknown")
    assert s["eval_episodes"] == s["final_eval"]["eval_episodes"] == cfg.eval_episodes
    assert s["provenance"]["cores"] == os.cpu_count()
    trained = {r["geometry_id"] for r in _rows(run / "episodes.csv")}
    seeds = {int(g.split("-s")[1].split("-")[0]) for g in trained}
    assert seeds and max(seeds) < 2**30
    # each training arch serves geometry_change_interval (4) episodes in a row
    assert len(trained) <= -(-s["episodes"] // 4)
    _, records = evaluate(lambda env: RandomController(0, env.action_space), cfg.eval_env_kwargs(), 3, eval_seed=cfg.eval_seed)
    held_out = {int(r["geometry_id"].split("-s")[1].split("-")[0]) for r in records}
    assert min(held_out) >= 2**30 and len(held_out) == 3


def test_background_evaluation_run(tmp_path):
    """Periodic evaluations in their own process: rows logged in step order, best.pt the policy
    of the best one, the final evaluation in the learner at the last step."""
    cfg = _tiny(tmp_path, "eval_in_background=True", "name='bg'", "total_steps=200")
    s = train(cfg, progress=False)
    rows = _rows(tmp_path / "bg" / "eval.csv")
    steps = [int(r["env_steps"]) for r in rows]
    assert len(rows) >= 2 and steps == sorted(steps) and steps[-1] == s["env_steps"]
    best = torch.load(tmp_path / "bg" / "best.pt", weights_only=False)
    best_row = max(rows, key=lambda r: float(r["success"]))
    assert float(best_row["success"]) == s["best_eval_success"] or s["best_eval_success"] == 0.0
    assert best["env_steps"] in steps
    load_policy(tmp_path / "bg" / "best.pt")


def test_clipped_target_share_is_logged_over_all_updates_since_the_last_row(tmp_path, monkeypatch):
    # Only the first update clips (patched): the first learner row must show it as a share of
    # the updates in its interval, the later rows 0, whatever update came last before a row.
    from endoarch.rl.experiments import export_learner_log
    from endoarch.rl.sac import SAC
    real_update = SAC.update

    def first_clips(self, batch):
        out = real_update(self, batch)
        out["q_target_clipped"] = 1.0 if self.updates == 1 else 0.0
        return out
    monkeypatch.setattr(SAC, "update", first_clips)
    train(_tiny(tmp_path, "name='clip'", "total_steps=400", "eval_every=100000", "log_every_episodes=2",
                "q_target_range=[-1000.0, 1000.0]"), progress=False)
    assert export_learner_log(tmp_path / "clip" / "tb", tmp_path / "learner.csv")
    shares = [float(r["q_target_clipped"]) for r in _rows(tmp_path / "learner.csv") if r["q_target_clipped"]]
    assert len(shares) >= 3
    # two 20-step episodes per row at one update per 4 steps: the first row's interval holds
    # the first update and about ten more
    assert 0.05 < shares[0] < 1.0 and all(s == 0.0 for s in shares[1:])


def test_inline_training_is_reproducible(tmp_path):
    out = []
    for name in ("a", "b"):
        s = train(_tiny(tmp_path, f"name='{name}'", "total_steps=80", "eval_every=1000"), progress=False)
        out.append((s, torch.load(tmp_path / name / "last.pt", weights_only=False)["sac"]["actor"]))
    assert out[0][0]["final_eval"]["return"] == out[1][0]["final_eval"]["return"]
    for k in out[0][1]:
        assert torch.equal(out[0][1][k], out[1][1][k])


def test_worker_process_run(tmp_path):
    s = train(_tiny(tmp_path, "name='proc'", "num_workers=1", "total_steps=80", "eval_every=1000"),
              progress=False)
    assert s["env_steps"] >= 80
    rows = _rows(tmp_path / "proc" / "episodes.csv")
    assert {r["worker"] for r in rows} == {"0"}
    # the first episodes are heat-up (version 1); later ones used broadcast weights
    assert int(rows[-1]["version"]) >= 1


def _largest_update_lag(tmp_path, name, heatup_steps=40):
    """The most updates run `name` (one update due per step after the tiny heat-up) was behind
    its schedule at any collected episode, from its episodes.csv."""
    rows = _rows(tmp_path / name / "episodes.csv")
    return max(int(r["env_steps"]) - heatup_steps + 1 - int(r["updates"])
               for r in rows if int(r["env_steps"]) >= heatup_steps)


def test_max_update_lag_makes_exploration_wait_for_the_learner(tmp_path, monkeypatch):
    """A worker-process run whose learner is slowed to about 40 updates/s."""
    import time
    from endoarch.rl.sac import SAC
    update = SAC.update

    def slow_update(self, batch):
        time.sleep(0.025)
        return update(self, batch)

    monkeypatch.setattr(SAC, "update", slow_update)
    common = ["num_workers=1", "steps_per_update=1", "total_steps=400", "eval_every=1000"]
    train(_tiny(tmp_path, "name='free'", *common), progress=False)
    train(_tiny(tmp_path, "name='held'", "max_update_lag=5", *common), progress=False)
    # Free, the worker outran the learner by hundreds of updates (375 measured); held, by the lag
    # plus what the bounded queue holds (two 20-step episodes), the one being put, and at most
    # one more finished while the queue is drained (60 measured).
    assert _largest_update_lag(tmp_path, "free") > 150
    assert _largest_update_lag(tmp_path, "held") <= 5 + 4 * 20
    with pytest.raises(ValueError, match="max_update_lag"):
        _tiny(tmp_path, "max_update_lag=-1").validate()


def test_sim_error_ends_the_episode_and_training_goes_on(tmp_path, monkeypatch):
    from endoarch.sim import Simulation, SimulationError
    calls = {"n": 0}
    real = Simulation.step

    def flaky(self, *a, **k):
        calls["n"] += 1
        if calls["n"] % 7 == 0:
            raise SimulationError("injected divergence")
        return real(self, *a, **k)
    monkeypatch.setattr(Simulation, "step", flaky)
    s = train(_tiny(tmp_path, "name='err'", "total_steps=60", "eval_every=1000"), progress=False)
    assert s["sim_error_episodes"] >= 1
    rows = _rows(tmp_path / "err" / "episodes.csv")
    assert any("injected" in r["sim_error"] for r in rows)


def test_full_fast_presets_change_only_the_learner():
    """full-fast-* is an ablation of full-*: the same task, reward, evaluation and budget; only the
    networks, learning rate and update ratio differ (those of the generalisation grids' cells)."""
    learner = {"embed_dim", "hidden", "lr", "lr_end_factor", "steps_per_update", "max_update_lag", "preset"}
    for embedder in ("lstm", "ff", "none"):
        full, fast = preset(f"full-{embedder}").to_dict(), preset(f"full-fast-{embedder}").to_dict()
        assert {k for k in full if full[k] != fast[k]} == learner
        assert fast["embedder"] == embedder and fast["total_steps"] == 3_500_000
        assert (fast["embed_dim"], fast["hidden"], fast["steps_per_update"], fast["max_update_lag"]) == \
            (64, [128, 128], 4.0, 100)
        assert preset(f"full-fast-{embedder}").eval_env_kwargs() == preset(f"full-{embedder}").eval_env_kwargs()


def test_presets_and_overrides():
    assert {"quick", "paper-lstm", "paper-ff", "paper-none", "cpu-lstm", "cpu-ff", "cpu-none"} <= set(PRESETS)
    assert load_config(None).preset == "quick"
    p = preset("paper-lstm")
    assert (p.embedder, p.gamma, p.tau, p.target_entropy, p.steps_per_update, p.batch_size) == \
        ("lstm", 0.99, 0.005, -2.0, 20.0, 32)
    assert p.hidden == [900, 900, 900, 900] and p.heatup_steps == 500_000 and p.lr_end_factor == 0.15
    assert preset("cpu-ff").embedder == "ff" and preset("cpu-none").embedder == "none"
    cfg = apply_overrides(preset("quick"), ["embedder=ff", "hidden=[32, 32]", "evalset=None", "lr=1e-3"])
    assert cfg.embedder == "ff" and cfg.hidden == [32, 32] and cfg.lr == 1e-3
    with pytest.raises(ValueError, match="unknown config key 'nope'"):
        apply_overrides(cfg, ["nope=1"])
    with pytest.raises(ValueError, match="embedder must be"):
        apply_overrides(cfg, ["embedder=gru"])
    with pytest.raises(ValueError, match="batch_size"):
        apply_overrides(cfg, ["batch_size=0"])
    with pytest.raises(ValueError, match="key=value"):
        apply_overrides(cfg, ["embedder"])
    with pytest.raises(ValueError, match="neither a preset"):
        load_config("no-such-preset")
    kin = apply_overrides(preset("quick"), ["max_insertion_force=0"])
    assert kin.env_kwargs()["max_insertion_force"] == 0.0 and kin.eval_env_kwargs()["max_insertion_force"] == 0.0
    assert preset("paper-lstm").env_kwargs()["max_insertion_force"] == 0.0  # the reference's kinematic insertion
    hand = apply_overrides(preset("quick"), ["max_insertion_force=2"])
    assert hand.env_kwargs()["max_insertion_force"] == hand.eval_env_kwargs()["max_insertion_force"] == 2.0
    with pytest.raises(ValueError, match="max_insertion_force"):
        apply_overrides(cfg, ["max_insertion_force=-1"])


def test_config_sim_options_reach_the_environment(tmp_path):
    cfg = apply_overrides(preset("quick"), ["sim_options={'substeps': 3, 'curvature_range': 0.5}"])
    assert cfg.env_kwargs()["sim_options"] == cfg.eval_env_kwargs()["sim_options"] == {
        "substeps": 3, "curvature_range": 0.5}
    with pytest.raises(ValueError, match="substeps"):
        apply_overrides(cfg, ["sim_options={'substeps': 0}"])
    with pytest.raises(ValueError, match="wall_curvature"):
        apply_overrides(cfg, ["sim_options={'wall_curvature': False}"])
    with pytest.raises(ValueError, match="friction"):  # a config field of its own
        apply_overrides(cfg, ["sim_options={'friction': 0.2}"])
    # a config saved before the field existed loads with none
    saved = cfg.to_dict()
    del saved["sim_options"]
    (tmp_path / "old.json").write_text(json.dumps(saved))
    assert load_config(tmp_path / "old.json").sim_options == {}


def test_gpu_preset_without_a_gpu_is_a_clear_error(tmp_path):
    cfg = apply_overrides(preset("paper-lstm"), [f"runs_dir='{tmp_path}'", "device='cuda:0'"])
    if torch.cuda.is_available():
        pytest.skip("this machine has a CUDA GPU")
    with pytest.raises(ValueError, match="no CUDA GPU"):
        train(cfg, progress=False)


def test_config_files(tmp_path):
    (tmp_path / "a.toml").write_text('preset = "cpu-ff"\nlr = 1e-4\nhidden = [64, 64]\n')
    cfg = load_config(tmp_path / "a.toml")
    assert cfg.embedder == "ff" and cfg.lr == 1e-4 and cfg.hidden == [64, 64]
    (tmp_path / "b.json").write_text(json.dumps(preset("cpu-lstm").to_dict()))
    assert load_config(tmp_path / "b.json") == preset("cpu-lstm")


def test_learning_rates_decay_linearly_to_the_end_factor():
    from endoarch.rl.train import lr_factor
    assert lr_factor(0, 1000, 0.15) == 1.0
    assert lr_factor(250, 1000, 0.15) == pytest.approx(0.7875)
    assert lr_factor(1000, 1000, 0.15) == pytest.approx(0.15)
    assert lr_factor(1500, 1000, 0.15) == pytest.approx(0.15)  # exploration ran past total_steps
    assert lr_factor(600, 1000, 1.0) == 1.0  # end factor 1: no decay


def test_inline_source_heatup_actions_are_uniform():
    cfg = _tiny("/tmp")
    src = InlineSource(cfg.env_kwargs(), cfg, seed=0)
    ep = src.collect()[0]
    assert ep.actions.min() < -0.5 and ep.actions.max() > 0.5 and len(ep) == 20


def test_cli_train_eval_plot(tmp_path, capsys):
    from endoarch.cli import evaluate as cli_eval
    from endoarch.cli import plot as cli_plot
    from endoarch.cli import train as cli_train
    assert cli_train.main(["--list-presets"]) == 0
    assert "cpu-lstm" in capsys.readouterr().out
    assert cli_train.main(["--no-progress", *TINY, f"runs_dir='{tmp_path}'", "name='cli'",
                           "total_steps=60", "eval_every=1000"]) == 0
    assert "final evaluation" in capsys.readouterr().out
    run = tmp_path / "cli"
    assert cli_eval.main([str(run / "best.pt"), "--episodes", "2", "--baselines", "random"]) == 0
    out = capsys.readouterr().out
    assert "success per target branch" in out and "random" in out
    res = json.loads((run / "results.json").read_text())
    assert set(res["results"]) == {"sac-lstm", "random"} and res["results"]["random"]["episodes"] == 2
    assert (run / "trajectories.png").stat().st_size > 1000
    rows = _rows(run / "eval_episodes.csv")  # one per episode and controller, beside the run's own episodes.csv
    assert [(r["controller"], r["index"]) for r in rows] == [("sac-lstm", "0"), ("sac-lstm", "1"), ("random", "0"),
                                                             ("random", "1")]
    assert sum(r["success"] == "True" for r in rows if r["controller"] == "random") == \
        round(res["results"]["random"]["success"] * 2)
    assert "controller" not in _rows(run / "episodes.csv")[0]  # the training's own log is left as it was
    assert cli_plot.main([str(run), "--out", str(tmp_path / "c.png")]) == 0
    assert (tmp_path / "c.png").stat().st_size > 1000
    assert cli_train.main(["bad_key=1"]) == 2
    assert cli_eval.main([str(tmp_path / "missing.pt")]) == 2


def test_cli_eval_reports_the_reachable_subset(tmp_path, capsys):
    """--reachable: the look-ahead expert labels the same episodes within its step limit, and every
    controller is summarised again over the labelled ones; the summary agrees with the per-episode
    rows filtered by the labels, and --reachable-from reuses the labels only on the same episodes."""
    from endoarch.cli import evaluate as cli_eval
    from endoarch.cli import train as cli_train
    from endoarch.rl.evaluation import check_reachability
    assert cli_train.main(["--no-progress", *TINY, f"runs_dir='{tmp_path}'", "name='r'", "total_steps=60",
                           "eval_every=1000"]) == 0
    run = tmp_path / "r"
    out = tmp_path / "eval"
    assert cli_eval.main([str(run / "best.pt"), "--episodes", "4", "--eval-max-steps", "40", "--reachable",
                          "--reachable-steps", "60", "--baselines", "forward", "--out", str(out),
                          "--trajectories", "0"]) == 0
    assert "look-ahead expert reaches within 60 steps" in capsys.readouterr().out
    labels = json.loads((out / "reachable.json").read_text())
    assert len(labels["reached"]) == 4 and labels["max_steps"] == 60
    assert all(s <= 60 for s, r in zip(labels["steps"], labels["reached"]) if r)
    assert any(labels["reached"])  # the left subclavian of type I at scale 1 is within its reach
    report = json.loads((out / "results.json").read_text())
    sub = report["reachable"]
    assert sub["episodes"] == sum(labels["reached"])
    rows = _rows(out / "eval_episodes.csv")
    for name in ("sac-lstm", "forward"):
        kept = [r["success"] == "True" for r in rows if r["controller"] == name and labels["reached"][int(r["index"])]]
        assert sub["results"][name]["episodes"] == len(kept)
        assert sub["results"][name]["success"] == pytest.approx(sum(kept) / len(kept))
    assert cli_eval.main([str(run / "last.pt"), "--episodes", "4", "--reachable-from", str(out / "reachable.json"),
                          "--out", str(tmp_path / "again"), "--trajectories", "0"]) == 0
    again = json.loads((tmp_path / "again" / "results.json").read_text())["reachable"]
    assert again["episodes"] == sub["episodes"]
    capsys.readouterr()
    assert cli_eval.main([str(run / "best.pt"), "--episodes", "5", "--reachable-from",
                          str(out / "reachable.json")]) == 2
    assert "labels 4 episodes, 5 asked for" in capsys.readouterr().err
    from endoarch.rl import load_policy
    cfg = load_policy(run / "best.pt").config
    with pytest.raises(ValueError, match="eval_seed"):
        check_reachability(labels, cfg.eval_env_kwargs(), 4, eval_seed=cfg.eval_seed + 1, evalset=None)
    with pytest.raises(ValueError, match="width_scale"):
        check_reachability(labels, dict(cfg.eval_env_kwargs(), width_scale=[0.9, 1.1]), 4,
                           eval_seed=cfg.eval_seed, evalset=None)
