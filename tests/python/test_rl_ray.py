"""The Ray backend on a local Ray started by these tests: a tiny training run with backend=ray,
an exploration actor killed mid-episode, evaluation over Ray against the serial evaluation, and
the errors for a missing Ray and a bad address."""

import json
import logging
import os
import signal
import socket
import sys
import time

import numpy as np
import pytest
import torch

from endoarch.rl import apply_overrides, preset, train
from endoarch.rl.ray_backend import INSTALL_HINT, RayBackendError, RayEvaluator, RaySource

try:
    import ray
except ImportError:
    ray = None

needs_ray = pytest.mark.skipif(ray is None, reason="Ray is not installed (pip install 'endoarch[ray]')")

from processes import alive, cmdline, descendants, training_process
from tiny_runs import TINY
from tiny_runs import csv_rows as _rows
from tiny_runs import tiny_config as _tiny


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ---------------------------------------------------------------------- without a cluster

def test_missing_ray_names_the_extra(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    cfg = _tiny(tmp_path, "backend='ray'", "num_workers=1", "name='noray'")  # the config needs no Ray
    with pytest.raises(RayBackendError, match="ray extra") as e:
        train(cfg, progress=False)
    assert INSTALL_HINT in str(e.value) and INSTALL_HINT == "pip install 'endoarch[ray]'"
    from endoarch.cli import train as cli_train
    assert cli_train.main(["--no-progress", *TINY, f"runs_dir='{tmp_path}'", "name='noray-cli'",
                           "backend=ray", "num_workers=1"]) == 2
    assert INSTALL_HINT in capsys.readouterr().err


def test_backend_and_address_are_checked():
    for bad, match in (("backend='threads'", "backend must be"), ("ray_address='nowhere'", "ray_address must be"),
                       ("ray_address='ray://host'", "ray_address must be"), ("ray_address=6379", "ray_address"),
                       ("ray_address='http://h:1'", "ray_address must be")):
        with pytest.raises(ValueError, match=match):
            apply_overrides(preset("quick"), [bad])
    with pytest.raises(ValueError, match="num_workers must be >= 1"):
        apply_overrides(preset("quick"), ["backend=ray", "num_workers=0"])
    for good in ("auto", "ray://10.1.2.3:10001", "head.example:6379", "[::1]:6379"):
        assert apply_overrides(preset("quick"), ["backend=ray", f"ray_address='{good}'"]).ray_address == good


@needs_ray
@pytest.mark.parametrize("scheme", ["", "ray://"])
def test_unreachable_address_is_a_clear_error(scheme):
    if ray.is_initialized():
        pytest.skip("this process already has a Ray session (the address would not be used)")
    address = f"{scheme}127.0.0.1:{_free_port()}"
    cfg = preset("quick")
    t0 = time.monotonic()
    with pytest.raises(RayBackendError, match="cannot reach the Ray cluster") as e:
        RaySource(cfg.env_kwargs(), cfg, 0, 1, address=address)
    assert repr(address) in str(e.value)
    assert time.monotonic() - t0 < 30  # said at once, not after Ray's own minutes of retries
    assert not ray.is_initialized()


@needs_ray
def test_the_learners_death_ends_its_local_ray_and_actors(tmp_path):
    """A training run with backend=ray and its own local Ray, SIGKILLed in the learner alone (as
    the out-of-memory killer would): its exploration actors and the Ray it started go with it."""
    args = ["--no-progress", *TINY, f"runs_dir='{tmp_path}'", "name='ray-killed'", "backend=ray", "num_workers=2",
            "total_steps=1000000", "eval_every=1000000"]
    log_path = tmp_path / "learner.log"
    with training_process(args, log_path) as proc:
        deadline = time.monotonic() + 240
        while True:  # until both actors have delivered episodes
            assert proc.poll() is None, f"training ended early:\n{log_path.read_text()[-3000:]}"
            assert time.monotonic() < deadline, f"no episodes from two actors:\n{log_path.read_text()[-3000:]}"
            rows = (tmp_path / "ray-killed" / "episodes.csv")
            if rows.exists() and {r["worker"] for r in _rows(rows)} == {"0", "1"}:
                break
            time.sleep(0.5)
        ray_procs = descendants(proc.pid)
        actors = [pid for pid in ray_procs if cmdline(pid).startswith("ray::_Explorer")]
        assert len(actors) == 2, [cmdline(p) for p in ray_procs]
        os.kill(proc.pid, signal.SIGKILL)  # the learner alone
        assert proc.wait(timeout=10) == -signal.SIGKILL

    def survivors(pids, seconds):
        deadline = time.monotonic() + seconds
        while True:
            left = [pid for pid in pids if alive(pid, ray_procs[pid]["start"])]
            if not left or time.monotonic() > deadline:
                return left
            time.sleep(1.0)

    assert not survivors(actors, 60), "exploration actors outlived the learner by a minute"
    # Ray's agents notice their raylet's end by polling (within about two minutes)
    left = survivors(list(ray_procs), 180)
    assert not left, f"processes of the run's Ray outlived the learner: {[cmdline(p) for p in left]}"


# ---------------------------------------------------------------------- on a local cluster

@pytest.fixture(scope="module")
def cluster():
    """A local Ray with 2 CPUs for this module, or (ENDOARCH_TEST_RAY_ADDRESS set) a running Ray
    with 2 CPUs to join, for machines too loaded for Ray's fixed start-up timeouts."""
    if ray is None:
        pytest.skip("Ray is not installed")
    address = os.environ.get("ENDOARCH_TEST_RAY_ADDRESS")
    if address:
        ray.init(address=address, logging_level=logging.WARNING)
        assert ray.cluster_resources().get("CPU") == 2, "the tests expect a Ray with 2 CPUs"
        yield ray
        ray.shutdown()
        return
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no network beyond this machine
    os.environ.setdefault("RAY_worker_niceness", "0")  # actors beside the learner, as endoarch's own local Ray
    for attempt in range(3):  # Ray's start-up has fixed timeouts that a loaded machine can miss
        try:
            # address="local": a new Ray of its own even where one runs on this machine
            ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level=logging.WARNING)
            break
        except Exception:
            ray.shutdown()
            if attempt == 2:
                raise
    yield ray
    ray.shutdown()


@needs_ray
def test_tiny_ray_training_run_writes_its_run_directory(cluster, tmp_path):
    cfg = _tiny(tmp_path, "backend='ray'", "num_workers=2", "name='ray'", "total_steps=160")
    s = train(cfg, progress=False)
    run = tmp_path / "ray"
    assert s["env_steps"] >= 160 and s["stop_reason"] == "total_steps"
    assert s["updates"] == int((s["env_steps"] - 40) / 4) + 1
    for f in ("config.json", "episodes.csv", "eval.csv", "last.pt", "replay.npz", "best.pt", "summary.json"):
        assert (run / f).exists(), f
    assert json.loads((run / "config.json").read_text())["backend"] == "ray"
    rows = _rows(run / "episodes.csv")
    assert {r["worker"] for r in rows} == {"0", "1"}
    assert sum(int(r["steps"]) for r in rows) == s["env_steps"]
    assert int(rows[-1]["version"]) > 1  # the actors picked up weights broadcast after the first
    evals = _rows(run / "eval.csv")
    assert len(evals) >= 2 and int(evals[-1]["env_steps"]) == s["env_steps"]
    assert all(int(r["eval_episodes"]) == 2 for r in evals)
    # the run's actors are gone with it (the local cluster's CPUs are free again)
    deadline = time.monotonic() + 30
    while ray.available_resources().get("CPU", 0) < 2 and time.monotonic() < deadline:
        time.sleep(0.5)
    assert ray.available_resources().get("CPU", 0) == 2


@needs_ray
def test_killed_actor_is_replaced_and_training_goes_on(cluster, tmp_path, monkeypatch, caplog):
    seen = {}
    real = RaySource.collect

    def collect(self, timeout=0.0):
        eps = real(self, timeout)
        seen["source"] = self
        for ep in eps:
            seen.setdefault("before", []).append(ep.info["worker"])
        # once a worker has delivered an episode it runs the next one: kill it mid-episode (the
        # first to deliver: an actor that starts late may deliver nothing in so short a run)
        if "killed" not in seen and seen.get("before"):
            k = seen["slot"] = seen["before"][0]
            seen["killed"] = self.actors[k]
            ray.kill(self.actors[k])
            deadline = time.monotonic() + 300  # the liveness probe asks after 60 s of silence
            while self.replaced == 0 and time.monotonic() < deadline:  # until the death is noticed,
                eps = eps + real(self, 1.0)                            # before training ends
        return eps
    monkeypatch.setattr(RaySource, "collect", collect)
    cfg = _tiny(tmp_path, "backend='ray'", "num_workers=2", "name='kill'", "total_steps=200", "eval_every=1000")
    with caplog.at_level(logging.WARNING, logger="endoarch.rl.ray_backend"):
        s = train(cfg, progress=False)
    src, k = seen["source"], seen["slot"]
    assert src.replaced == 1 and src.lost_episodes == 1 and src.incarnation == [int(k == 0), int(k == 1)]
    assert any(f"exploration actor {k} died" in r.getMessage() for r in caplog.records)
    assert s["env_steps"] >= 200 and s["stop_reason"] == "total_steps"
    assert src.actors[k]._actor_id != seen["killed"]._actor_id  # a new actor took the worker's place
    rows = _rows(tmp_path / "kill" / "episodes.csv")
    assert sum(int(r["steps"]) for r in rows) == s["env_steps"] and src.closed


def _tiny_weights():
    """The tiny run's config and the actor weights of a SAC made with torch seed 0."""
    from endoarch.rl.collect import env_spaces
    from endoarch.rl.sac import SAC
    cfg = apply_overrides(preset("quick"), TINY)
    torch.manual_seed(0)
    return cfg, SAC(cfg, *env_spaces(cfg.env_kwargs())).actor_weights()


@needs_ray
def test_replacement_actor_explores_with_a_seed_of_its_own(cluster):
    """After a kill the replacement delivers episodes as worker 0, seeded as a worker of its own
    (not a repeat of its predecessor's episodes); one episode is lost."""
    cfg, weights = _tiny_weights()
    src = RaySource(cfg.env_kwargs(), cfg, 5, 2)
    try:
        src.broadcast(weights, 1, False)
        firsts, deadline = {}, time.monotonic() + 300
        while 0 not in firsts and time.monotonic() < deadline:
            for ep in src.collect(timeout=1.0):
                firsts.setdefault(ep.info["worker"], ep)
        old_pid = ray.get(src.actors[0].pid.options(concurrency_group="control").remote())
        ray.kill(src.actors[0])
        src.broadcast(weights, 2, False)
        # an episode the predecessor finished just before the kill may still be delivered (its
        # weights are version 1); version 2 was published after the kill: only its replacement has it
        after = None
        while after is None and time.monotonic() < deadline:
            after = next((ep for ep in src.collect(timeout=1.0)
                          if ep.info["worker"] == 0 and ep.info["version"] == 2), None)
        assert after is not None, "the replacement delivered no episode within 5 minutes"
        assert src.lost_episodes == 1 and src.replaced == 1
        assert ray.get(src.actors[0].pid.options(concurrency_group="control").remote()) != old_pid
        # its first episode is not its predecessor's first one (another seed)
        assert not np.array_equal(after.obs[0], firsts[0].obs[0]) or \
            not np.array_equal(after.actions, firsts[0].actions)
    finally:
        src.close()


@needs_ray
def test_a_death_whose_episode_errors_are_lost_is_found_by_the_liveness_probe(cluster):
    """An actor silent for probe_after seconds is asked whether it lives (a call of its own): a
    dead one is replaced though the errors of its queued episodes never came back (dropped here),
    a live one that answers is left alone."""
    cfg, weights = _tiny_weights()
    src = RaySource(cfg.env_kwargs(), cfg, 9, 2)
    try:
        src.broadcast(weights, 1, False)
        delivered, deadline = set(), time.monotonic() + 300
        while delivered != {0, 1} and time.monotonic() < deadline:
            delivered |= {ep.info["worker"] for ep in src.collect(timeout=1.0)}
        assert delivered == {0, 1}
        lost = [r for r, (slot, _) in src.pending.items() if slot == 0]
        for r in lost:  # their errors will not be seen: only the probe can find the death
            del src.pending[r]
        old_id = src.actors[0]._actor_id
        ray.kill(src.actors[0])
        src.probe_after = 0.5
        while src.replaced == 0 and time.monotonic() < deadline:
            src.collect(timeout=0.5)
        assert src.replaced == 1 and src.incarnation == [1, 0] and src.actors[0]._actor_id != old_id
        after = None
        while after is None and time.monotonic() < deadline:
            after = next((ep for ep in src.collect(timeout=1.0) if ep.info["worker"] == 0), None)
        assert after is not None and src.replaced == 1  # worker 1, probed all along, lives on
    finally:
        src.close()


@needs_ray
def test_source_seeds_workers_like_worker_processes(cluster):
    """Worker k's first episode is ProcessSource's worker k's first episode (same seed)."""
    from endoarch.rl.collect import ProcessSource
    cfg, weights = _tiny_weights()
    firsts = {}
    for name, make in (("ray", lambda: RaySource(cfg.env_kwargs(), cfg, 5, 2)),
                       ("process", lambda: ProcessSource(cfg.env_kwargs(), cfg, 5, 2))):
        src = make()
        try:
            src.broadcast(weights, 1, False)
            got = {}
            deadline = time.monotonic() + 240
            while len(got) < 2 and time.monotonic() < deadline:
                for ep in src.collect(timeout=1.0):
                    got.setdefault(ep.info["worker"], ep)
            firsts[name] = got
        finally:
            src.close()
    for k in (0, 1):
        a, b = firsts["ray"][k], firsts["process"][k]
        assert a.info["target_branch"] == b.info["target_branch"]
        assert np.array_equal(a.obs, b.obs) and np.array_equal(a.actions, b.actions)
    assert not np.array_equal(firsts["ray"][0].actions, firsts["ray"][1].actions)


def _policy_and_weights(seed=3):
    from endoarch.rl.collect import env_spaces
    from endoarch.rl.sac import ActorModel
    cfg = preset("quick")
    torch.manual_seed(seed)
    actor = ActorModel(cfg, *env_spaces(cfg.eval_env_kwargs()))
    return cfg, actor, {k: v.detach().numpy().copy() for k, v in actor.state_dict().items()}


def _same_records(a, b):
    assert [r["index"] for r in a] == [r["index"] for r in b] == list(range(len(a)))
    for x, y in zip(a, b):
        assert json.dumps(x, sort_keys=True) == json.dumps(y, sort_keys=True)  # bit for bit, NaN-safe


@needs_ray
def test_evaluation_over_ray_equals_the_serial_one(cluster, caplog):
    """Fixed episodes of one policy: the records that 2 Ray actors return, in whatever order they
    ran, are those of the serial run, also when an actor is killed in the middle (its episodes
    run again on the replacement) and for the background evaluator."""
    from endoarch.rl.evaluation import BackgroundEvaluator, RandomController, evaluate
    from endoarch.rl.sac import Policy
    cfg, actor, weights = _policy_and_weights()
    kw = dict(cfg.eval_env_kwargs(), max_episode_steps=25)
    n = 6
    serial_summary, serial = evaluate(lambda env: Policy(actor, deterministic=True), kw, n, eval_seed=77)
    pool = RayEvaluator(2)
    try:
        done = []
        summary, records = evaluate(lambda env: Policy(actor, deterministic=True), kw, n, eval_seed=77,
                                    backend=pool, progress=lambda i, k: done.append((i, k)))
        _same_records(records, serial)
        assert json.dumps(summary, sort_keys=True) == json.dumps(serial_summary, sort_keys=True)
        assert done == [(i, n) for i in range(1, n + 1)]
        pids = {ray.get(a.pid.remote()) for a in pool.actors}
        assert len(pids) == 2  # two processes ran them

        # a kill in the middle: nothing is lost, the results are the same
        run = pool.start(lambda env: Policy(actor, deterministic=True), kw, n, eval_seed=77)
        assert run.poll(timeout=0.0) is None
        with caplog.at_level(logging.WARNING, logger="endoarch.rl.ray_backend"):
            ray.kill(pool.actors[0])
            records = None
            deadline = time.monotonic() + 300
            while records is None and time.monotonic() < deadline:
                records = run.poll(timeout=1.0)
        assert pool.replaced == 1 and any("evaluation actor 0 died" in r.getMessage() for r in caplog.records)
        _same_records(records, serial)

        # another controller and the trajectories of the first k episodes
        _, rand_serial = evaluate(lambda env: RandomController(0, env.action_space), kw, 3, eval_seed=5, record=2)
        _, rand_ray = evaluate(lambda env: RandomController(0, env.action_space), kw, 3, eval_seed=5, record=2, backend=pool)
        assert ["tip_2d" in r for r in rand_ray] == [True, True, False]
        for x, y in zip(rand_serial, rand_ray):
            assert {k: v for k, v in x.items() if k not in ("tip_2d", "target_2d", "arch", "frame")} == \
                {k: v for k, v in y.items() if k not in ("tip_2d", "target_2d", "arch", "frame")}
            if "tip_2d" in x:
                assert np.array_equal(x["tip_2d"], y["tip_2d"]) and np.array_equal(x["target_2d"], y["target_2d"])
                assert x["arch"].geometry_id == y["arch"].geometry_id

        bg = BackgroundEvaluator(cfg, kw, n, eval_seed=77, backend=pool)
        assert bg.proc is None and bg.submit({"env_steps": 5}, weights) and not bg.submit({"env_steps": 6}, weights)
        got = None
        deadline = time.monotonic() + 300
        while got is None and time.monotonic() < deadline:
            got = bg.poll(timeout=1.0)
        assert got is not None and got[0] == {"env_steps": 5} and not bg.busy
        assert json.dumps(got[2], sort_keys=True) == json.dumps(serial_summary, sort_keys=True)
        bg.close()
    finally:
        pool.close()
    assert pool.actors == []


@needs_ray
def test_cli_eval_over_ray_equals_serial(cluster, tmp_path, capsys):
    from endoarch.cli import evaluate as cli_eval
    from endoarch.cli import train as cli_train
    assert cli_train.main(["--no-progress", *TINY, f"runs_dir='{tmp_path}'", "name='cli'",
                           "total_steps=40", "eval_every=1000"]) == 0
    run = tmp_path / "cli"
    outs = {}
    for backend in ("serial", "ray"):
        out = tmp_path / backend
        args = [str(run), "--episodes", "3", "--eval-max-steps", "12", "--baselines", "forward",
                "--trajectories", "2", "--out", str(out), "--backend", backend]
        assert cli_eval.main(args + (["--workers", "2"] if backend == "ray" else [])) == 0
        outs[backend] = json.loads((out / "results.json").read_text())["results"]
        assert (out / "trajectories.png").exists()
        rows = _rows(out / "eval_episodes.csv")
        assert [(r["controller"], r["index"]) for r in rows] == [(c, str(i)) for c in ("sac-lstm", "forward")
                                                                 for i in range(3)]
    assert json.dumps(outs["serial"], sort_keys=True) == json.dumps(outs["ray"], sort_keys=True)
    assert (tmp_path / "serial" / "eval_episodes.csv").read_bytes() == (tmp_path / "ray" / "eval_episodes.csv").read_bytes()
    capsys.readouterr()
    assert cli_eval.main([str(run), "--backend", "ray", "--workers", "0"]) == 2
    assert "--workers must be >= 1" in capsys.readouterr().err
