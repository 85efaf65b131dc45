"""The privileged scripted expert: it reaches targets that random actions never reach, its
interface (reset(env) / act(env), construction with an env and act(obs)), run_expert_episode,
and the endoarch-play / endoarch-evalset command lines that use it.

Kept fast: type I arches at scale 1 (meshes cached on disk per module), one episode each.
"""

import json

import numpy as np
import pytest

from endoarch.control import ExpertController, run_expert_episode
from endoarch.envs import AorticArchNav
from recorded_scenarios import PUSH_LIMIT_LCCA, run_push_limit

# (arch seed, episode seed) cases of type I arches at scale 1 that the expert was verified to
# reach; the episode seed draws the target (AorticArchNav(seeds=[s]).reset(seed=s)).
REACHED = [(1, 1), (7, 7), (19, 19), (3, 3)]


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("expert_meshes")


def _env(cache_dir, seed, **kw):
    return AorticArchNav(arch_types=["I"], seeds=[seed], width_scale=1.0, height_scale=1.0,
                         mode="eval", cache_dir=cache_dir, **kw)


def test_expert_reaches_most_verified_targets(cache_dir):
    reached = []
    for arch_seed, seed in REACHED:
        info = run_expert_episode(_env(cache_dir, arch_seed), seed, max_steps=200)
        reached.append(bool(info["success"]))
        if info["success"]:
            assert info["steps"] <= 200 and info["path_length"] < 6.0
    assert sum(reached) >= 3, reached


def test_the_push_limit_decides_whether_a_deep_lcca_target_is_reached(cache_dir):
    # A recorded scenario (recorded_scenarios.PUSH_LIMIT_LCCA): the target lies in the lcca, and
    # the stiff shaft must bend into the branch. Pushing through (no jam or stuck fallbacks), the
    # expert reaches it with a kinematic insertion at a push above 5 N; with the 2 N hand limit it
    # ends short, the push staying below 3 N. If a core change moves that, re-record with
    # tests/python/record_scenarios.py.
    arch_seed = PUSH_LIMIT_LCCA["arch_seed"]
    hand = run_push_limit(arch_seed, 2.0, cache_dir)
    assert not hand["success"] and hand["max_push"] < 3.0, (hand["path_length"], hand["max_push"])
    kin = run_push_limit(arch_seed, 0.0, cache_dir)  # 0: kinematic insertion, the env's default
    assert kin["success"] and kin["target_branch"] == "lcca" and kin["max_push"] > 5.0, (
        f"the recorded lcca case no longer holds ({kin['path_length']}, {kin['max_push']}): "
        "re-record with tests/python/record_scenarios.py")


def test_expert_interface(cache_dir):
    env = _env(cache_dir, 1, max_episode_steps=30)
    obs, info = env.reset(seed=1)
    ctrl = ExpertController()
    ctrl.reset(env)
    a = ctrl.act(env)
    assert a.shape == (2,) and np.all(np.abs(a) <= 1.0) and np.all(np.isfinite(a))
    # constructed with the env, it also acts on observations (evaluation loops pass obs)
    bound = ExpertController(env)
    for _ in range(10):
        a = bound.act(obs)
        assert env.action_space.contains(a.astype(np.float32))
        obs, *_ = env.step(a)
    # the same episode twice gives the same actions (the expert is deterministic)
    first = run_expert_episode(env, 1, max_steps=12)
    second = run_expert_episode(env, 1, max_steps=12)
    assert first["path_length"] == second["path_length"] and first["steps"] == second["steps"] == 12
    with pytest.raises(ValueError):
        ExpertController().act(np.zeros(16))  # no env to read the wire from


# --------------------------------------------------------------------------- command lines


def test_evalset_cli_passes_the_push_limit_and_the_expert_options(cache_dir, tmp_path, capsys):
    from endoarch.cli.evalset import main
    out = tmp_path / "kin.json"
    rc = main(["--n", "1", "--out", str(out), "--arch-types", "I", "--seeds", "9", "--width-scale", "1", "1",
               "--height-scale", "1", "1", "--target-branches", "lsa", "--max-draws", "1", "--seed", "0",
               "--max-insertion-force", "2", "--expert", "scripted", "--push-through", "--quiet",
               "--cache-dir", str(cache_dir)])
    assert rc == 0
    m = json.loads(out.read_text())["metadata"]
    assert m["env_kwargs"]["max_insertion_force"] == 2.0
    assert m["expert_kwargs"] == {"jam_steps": 1000, "stuck_steps": 30}
    assert m["selector"] == "endoarch.control.ExpertController"
    capsys.readouterr()
    assert main(["--n", "1", "--out", str(out), "--max-insertion-force", "-1", "--quiet"]) == 2
    assert "max_insertion_force" in capsys.readouterr().err
    assert main(["--n", "1", "--out", str(out), "--push-through", "--quiet"]) == 2  # lookahead: no
    assert "--expert scripted" in capsys.readouterr().err

def test_play_writes_gif_and_png(cache_dir, tmp_path, capsys):
    from endoarch.cli.play import main
    for policy, name in (("random", "random.gif"), ("expert", "expert.png"), ("expert", "expert.gif")):
        out = tmp_path / name
        rc = main(["--seed", "1", "--policy", policy, "--out", str(out), "--arch-type", "I",
                   "--arch-seeds", "1", "--scale-one", "--max-steps", "8", "--size", "64",
                   "--cache-dir", str(cache_dir)])
        assert rc == 0 and out.stat().st_size > 1000
    from PIL import Image
    with Image.open(tmp_path / "random.gif") as im:
        assert im.n_frames >= 2  # Pillow merges identical consecutive frames
    assert "wrote" in capsys.readouterr().out


def test_play_reports_bad_arguments(tmp_path, capsys):
    from endoarch.cli.play import main
    assert main(["--policy", str(tmp_path / "missing.pt"), "--out", str(tmp_path / "x.gif")]) == 2
    assert "missing.pt" in capsys.readouterr().err
    assert main(["--out", str(tmp_path / "x.avi")]) == 2


def test_evalset_cli_writes_json_and_reports_fraction(cache_dir, tmp_path, capsys):
    # the scripted expert keeps the set, so the scripted expert replays it
    from endoarch.cli.evalset import main
    out = tmp_path / "es.json"
    rc = main(["--n", "3", "--out", str(out), "--arch-types", "I", "--seeds", "1", "7",
               "--width-scale", "1", "1", "--height-scale", "1", "1", "--diameter-scale", "1",
               "--target-branches", "lsa", "--max-draws", "6", "--seed", "0", "--quiet", "--expert", "scripted",
               "--cache-dir", str(cache_dir)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "fraction kept" in text
    d = json.loads(out.read_text())
    m = d["metadata"]
    assert m["drawn"] <= 6 and m["kept"] == len(d["entries"]) >= 1
    assert m["fraction_kept"] == pytest.approx(m["kept"] / m["drawn"])
    # the kept combinations replay in the env
    env = AorticArchNav(evalset=str(out), cache_dir=cache_dir, mode="eval", max_episode_steps=143)
    info = run_expert_episode(env, options={"evalset_index": 0})
    assert info["success"] and info["evalset_index"] == 0
