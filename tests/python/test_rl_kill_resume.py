"""Kill and resume: a training run SIGKILLed mid-run (learner and workers) resumes from its last
checkpoint, losing only the work since then; a kill during a checkpoint write leaves the previous
checkpoint whole; a corrupt checkpoint is a clear error.

What a kill may lose, and what resume must show for it: the checkpoint (last.pt + replay.npz)
counts N episodes, E env steps, U updates and K evaluations. episodes.csv / eval.csv may hold
rows written after it (received episodes, evaluations) that the replay and counters never saw:
resume cuts the logs back to their first N / K rows, so afterwards episode numbers run 1, 2, ...
without a gap or a repeat and the steps column adds up to the run's env steps.
"""

import csv
import io
import json
import os
import shutil
import signal
import time
import traceback
from pathlib import Path

import numpy as np
import pytest
import torch

from endoarch.cli import train as cli_train
from endoarch.rl import TrainConfig, apply_overrides, load_policy, preset, train
from endoarch.rl.train import CheckpointError, Trainer, _atomic_write

from processes import alive as _alive
from processes import cmdline as _cmdline
from processes import descendants as _descendants
from processes import stat as _stat
from processes import training_process
from tiny_runs import TINY


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _updates_for(env_steps):
    return int((env_steps - 40) / 4) + 1


def _check_run_consistent(run):
    """The finished run's files load and agree with each other and with summary.json."""
    s = json.loads((run / "summary.json").read_text())
    ck = torch.load(run / "last.pt", weights_only=False)
    rows, evals = _rows(run / "episodes.csv"), _rows(run / "eval.csv")
    assert [int(r["episode"]) for r in rows] == list(range(1, s["episodes"] + 1))
    assert sum(int(r["steps"]) for r in rows) == s["env_steps"] == ck["counters"]["env_steps"]
    assert s["updates"] == _updates_for(s["env_steps"]) == ck["sac"]["updates"]
    assert [int(r["env_steps"]) for r in evals] == [e["env_steps"] for e in ck["evals"]]
    with np.load(run / "replay.npz") as z:
        assert int(z["lengths"].sum()) == s["env_steps"] and len(z["lengths"]) == s["episodes"]
        assert str(z["token"]) == ck["replay"]["token"]
    TrainConfig.from_dict(json.loads((run / "config.json").read_text()))
    for policy in (load_policy(run / "best.pt"), load_policy(run / "last.pt")):
        policy.reset()
        assert policy.act(np.zeros(16, np.float32)).shape == (2,)
    assert not list(run.glob("*.tmp"))
    return s, ck, rows, evals


def _stop_group(pid):
    """SIGSTOP the learner's process group; returns its descendants once all are stopped."""
    os.killpg(pid, signal.SIGSTOP)
    for _ in range(100):
        kids = _descendants(pid)
        if all(st["state"] in "TtZ" for st in [_stat(pid), *kids.values()] if st is not None):
            return kids
        time.sleep(0.05)
    raise AssertionError("the training process group did not stop")


def test_sigkill_mid_run_then_resume(tmp_path, monkeypatch):
    run = tmp_path / "killed"
    # Never ends by itself; a checkpoint every 2-3 episodes; no evaluations (seconds each on a
    # busy machine: eval.csv after a kill is tested in test_kill_during_checkpoint_write_...).
    args = ["--no-progress", *TINY, f"runs_dir='{tmp_path}'", "name='killed'", "num_workers=1",
            "total_steps=1000000", "checkpoint_every=50", "eval_every=1000000"]
    log_path = tmp_path / "learner.log"
    with training_process(args, log_path) as proc:
        # Freeze the whole group at moments after a checkpoint, until one shows episodes logged
        # after it (the work the kill will lose); kill it right there, frozen.
        deadline = time.monotonic() + 180  # a loaded machine starts the run slowly
        while True:
            assert proc.poll() is None, f"training ended early:\n{log_path.read_text()[-3000:]}"
            assert time.monotonic() < deadline, f"no kill point found:\n{log_path.read_text()[-3000:]}"
            if (run / "last.pt").exists():
                kids = _stop_group(proc.pid)
                ck = torch.load(run / "last.pt", weights_only=False)
                killed_rows = _rows(run / "episodes.csv")
                # not inside a save (its .tmp files): that kill is the other test's, made exactly
                if len(killed_rows) > ck["counters"]["episodes"] and not list(run.glob("*.tmp")):
                    break
                os.killpg(proc.pid, signal.SIGCONT)
            time.sleep(0.2)
        workers = [pid for pid in kids if "spawn_main" in _cmdline(pid)]
        assert workers, f"no exploration worker process among the learner's children {kids}"
        assert all(st["pgrp"] == proc.pid for st in kids.values())
        os.killpg(proc.pid, signal.SIGKILL)
        assert proc.wait(timeout=10) == -signal.SIGKILL
    for _ in range(100):
        survivors = [pid for pid, st in kids.items() if _alive(pid, st["start"])]
        if not survivors:
            break
        time.sleep(0.05)
    assert not survivors, f"processes outlived the kill: {[_cmdline(p) for p in survivors]}"

    # What the checkpoint holds: the first N logged episodes, exactly, and its replay.
    c = ck["counters"]
    N, E, U = c["episodes"], c["env_steps"], ck["sac"]["updates"]
    assert [int(r["episode"]) for r in killed_rows[:N]] == list(range(1, N + 1))
    assert sum(int(r["steps"]) for r in killed_rows[:N]) == E
    with np.load(run / "replay.npz") as z:
        assert len(z["lengths"]) == N and int(z["lengths"].sum()) == E
    assert not (run / "summary.json").exists()

    seen = {}
    real_load = Trainer.load

    def load(self):
        real_load(self)
        seen.update(env_steps=self.env_steps, episodes=self.episodes, updates=self.sac.updates,
                    replay=len(self.replay), replay_steps=self.replay.steps, generation=self.generation)
    monkeypatch.setattr(Trainer, "load", load)
    assert cli_train.main(["--resume", str(run), "--no-progress", f"total_steps={E + 60}",
                           "num_workers=0"]) == 0
    # the resumed learner started from the checkpoint: the kill lost only the work since then
    assert seen == {"env_steps": E, "episodes": N, "updates": U, "replay": N, "replay_steps": E,
                    "generation": c["generation"] + 1}

    s, final, rows, evals = _check_run_consistent(run)
    assert s["env_steps"] >= E + 60 and final["counters"]["generation"] == c["generation"] + 1
    assert rows[:N] == killed_rows[:N]  # kept as they were; the lost episodes' rows are gone
    first = rows[N]  # the first resumed episode continues the counters
    assert int(first["env_steps"]) == E + int(first["steps"]) and int(first["updates"]) >= U
    assert int(first["version"]) > c["version"]


# ---------------------------------------------------------------------- kills inside a write
@pytest.fixture(scope="module")
def base_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("base")
    train(apply_overrides(preset("quick"), TINY + [f"runs_dir='{root}'", "name='base'", "total_steps=80",
                                                   "eval_every=40", "checkpoint_every=40"]), progress=False)
    return root / "base"


def _copy(base_run, tmp_path):
    return Path(shutil.copytree(base_run, tmp_path / "run"))


def _killed_in_child(fn):
    """Runs fn in a forked child, which must die by SIGKILL (a kill mid-write, nothing cleaned up)."""
    pid = os.fork()
    if pid == 0:
        try:
            fn()
        except BaseException:
            traceback.print_exc()
        os._exit(3)  # fn returned or raised: the kill point was never reached
    return os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])


def _sigkill_self():
    os.kill(os.getpid(), signal.SIGKILL)


def _dies_halfway(real, file_arg):
    """real (torch.save / np.savez) that writes half of its bytes to the file, then is killed."""
    def fake(*args, **kwargs):
        args = list(args)
        f, args[file_arg] = args[file_arg], io.BytesIO()
        real(*args, **kwargs)
        data = args[file_arg].getvalue()
        f = open(f, "wb") if isinstance(f, (str, os.PathLike)) else f
        f.write(data[:len(data) // 2])
        f.flush()
        _sigkill_self()
    return fake


def _dies_renaming(name):
    real = os.replace

    def fake(src, dst):
        if Path(dst).name == name:
            _sigkill_self()
        real(src, dst)
    return fake


def test_kill_during_checkpoint_write_keeps_the_previous_one(tmp_path, base_run):
    run = _copy(base_run, tmp_path)
    cfg = TrainConfig.from_dict(json.loads((run / "config.json").read_text()))
    files = ("last.pt", "replay.npz", "best.pt")

    def trainer():
        t = Trainer(cfg, run, progress=False)
        t.load()
        t.t0 = time.time() - 1000.0  # a save now records 1000 s more wall time than last.pt holds
        return t

    # A resumed run killed halfway through writing last.pt, at the checkpoint right after an
    # evaluation (at 120 steps): its episodes and evaluation since the checkpoint at 80 are lost.
    ck = torch.load(run / "last.pt", weights_only=False)
    N, K = ck["counters"]["episodes"], len(ck["evals"])
    real_save = torch.save

    def save_dies_on_last_pt(obj, f, *args, **kwargs):
        if Path(getattr(f, "name", f)).name == "last.pt.tmp":
            _dies_halfway(real_save, 1)(obj, f, *args, **kwargs)
        real_save(obj, f, *args, **kwargs)

    before = {n: (run / n).read_bytes() for n in files}
    assert _killed_in_child(lambda: (setattr(torch, "save", save_dies_on_last_pt),
                                     train(apply_overrides(cfg, ["total_steps=200"]), resume=run,
                                           progress=False))) == -signal.SIGKILL
    assert {n: (run / n).read_bytes() for n in files} == before
    killed_rows, killed_evals = _rows(run / "episodes.csv"), _rows(run / "eval.csv")
    assert len(killed_rows) > N and len(killed_evals) == K + 1  # the lost work's rows

    t = trainer()
    old_wall = t.wall_before

    def kill_in_save(patch):
        def child():
            patch()
            t.save()
        return _killed_in_child(child)

    kills = {"mid replay.npz": lambda: setattr(np, "savez", _dies_halfway(np.savez, 0)),
             "mid last.pt": lambda: setattr(torch, "save", _dies_halfway(torch.save, 1)),
             "before the renames": lambda: setattr(os, "replace", _dies_renaming("replay.npz"))}
    for where, patch in kills.items():
        before = {n: (run / n).read_bytes() for n in files}
        assert kill_in_save(patch) == -signal.SIGKILL, where
        assert {n: (run / n).read_bytes() for n in files} == before, where  # nothing committed
        assert trainer().wall_before == old_wall, where
        assert not list(run.glob("*.tmp")), where  # load cleared the leftovers

    # Between the renames: replay.npz is the new one, last.pt the old; the new last.pt.tmp is
    # whole, and resume rolls it forward.
    before = (run / "last.pt").read_bytes()
    assert kill_in_save(lambda: setattr(os, "replace", _dies_renaming("last.pt"))) == -signal.SIGKILL
    assert (run / "last.pt").read_bytes() == before and (run / "last.pt.tmp").exists()
    assert trainer().wall_before >= old_wall + 999
    with np.load(run / "replay.npz") as z:
        assert str(z["token"]) == torch.load(run / "last.pt", weights_only=False)["replay"]["token"]
    assert not (run / "last.pt.tmp").exists()

    # best.pt, summary.json, config.json: the same write-then-rename
    before = (run / "best.pt").read_bytes()
    assert _killed_in_child(lambda: (setattr(torch, "save", _dies_halfway(torch.save, 1)),
                                     t.save_policy(run / "best.pt"))) == -signal.SIGKILL
    assert (run / "best.pt").read_bytes() == before
    load_policy(run / "best.pt")
    summary = (run / "summary.json").read_text()

    def half_then_killed(f):
        f.write(summary[:len(summary) // 2].encode())
        f.flush()
        _sigkill_self()
    assert _killed_in_child(lambda: _atomic_write(run / "summary.json", half_then_killed)) == -signal.SIGKILL
    assert (run / "summary.json").read_text() == summary

    # and the run goes on from there, its logs cut back to the checkpoint's N episodes, K evaluations
    s = train(apply_overrides(cfg, ["total_steps=160"]), resume=run, progress=False)
    assert s["env_steps"] >= 160
    _, _, rows, evals = _check_run_consistent(run)
    assert rows[:N] == killed_rows[:N] and evals[:K] == killed_evals[:K]
    assert int(rows[N]["env_steps"]) == ck["counters"]["env_steps"] + int(rows[N]["steps"])
    assert len(evals) > K and all(int(r["env_steps"]) > ck["counters"]["env_steps"] for r in evals[K:])


def test_corrupt_checkpoint_is_a_clear_error(tmp_path, base_run, capsys):
    run = _copy(base_run, tmp_path)
    good = {n: (run / n).read_bytes() for n in ("last.pt", "replay.npz")}
    logs = {n: (run / n).read_bytes() for n in ("episodes.csv", "eval.csv", "config.json")}
    with np.load(run / "replay.npz") as z:
        other = io.BytesIO()
        np.savez(other, **{**{k: z[k] for k in z.files}, "token": "0" * 16})
    cases = [("last.pt", good["last.pt"][:len(good["last.pt"]) // 2], "last.pt is unreadable"),
             ("last.pt", b"not a checkpoint " * 64, "last.pt is unreadable"),
             ("replay.npz", good["replay.npz"][:len(good["replay.npz"]) // 2], "replay.npz is unreadable"),
             ("replay.npz", None, "replay.npz is missing"),
             ("replay.npz", other.getvalue(), "replay.npz does not belong to last.pt")]
    for name, data, message in cases:
        if data is None:
            (run / name).unlink()
        else:
            (run / name).write_bytes(data)
        with pytest.raises(CheckpointError, match=message):
            train(None, resume=run, progress=False)
        assert cli_train.main(["--resume", str(run), "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert err.startswith("endoarch-train: error:") and message in err and "Traceback" not in err, err
        (run / name).write_bytes(good[name])
    # a failed resume changes nothing; with the good files back it resumes
    assert {n: (run / n).read_bytes() for n in logs} == logs
    assert cli_train.main(["--resume", str(run), "--no-progress"]) == 0
    _check_run_consistent(run)
