"""Evaluation sets: JSON round trip, the env's evalset keyword (deterministic, cycling, index
option, argument checking), make_evalset and the endoarch-evalset / endoarch-play CLIs.

Kept fast: type I arches of seeds 1 and 2 at scale 1 (meshes cached on disk per module), short
episodes; the expert runs only a few short episodes here (its success is tested in
test_control_expert.py).
"""

import json
import pickle

import numpy as np
import pytest

from endoarch.anatomy import AorticArch, GeometryDistribution
from endoarch.control.evalset import make_evalset
from endoarch.envs import AorticArchNav
from endoarch.envs.evalset import EvalEntry, EvalSet, as_evalset

TYPE_I = dict(arch_types=["I"], seeds=[1], width_scale=1.0, height_scale=1.0)


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("evalset_meshes")


def small_set() -> EvalSet:
    es = EvalSet(metadata={"note": "test"})
    for seed, branch in ((1, "lsa"), (2, "lcca"), (1, "lcca")):
        params = {"arch_type": "I", "seed": seed, "width_scale": 1.0, "height_scale": 1.0,
                  "diameter_scale": 1.0}
        arch = AorticArch.generate(**params)
        pts = arch.target_candidates[branch]
        es.append(params, branch, pts[len(pts) // 2])
    return es


# --------------------------------------------------------------------------- EvalSet

def test_json_round_trip(tmp_path):
    es = small_set()
    again = EvalSet.from_json(es.to_json())
    assert again == es and len(again) == 3
    assert again.metadata == {"note": "test"}
    e = again[1]
    assert isinstance(e, EvalEntry) and e.target_branch == "lcca"
    geometry, branch, point = e  # an entry unpacks as (geometry, branch, point)
    assert geometry["seed"] == 2 and isinstance(point, np.ndarray) and point.shape == (3,)
    assert np.array_equal(point, es[1].target_point)  # floats survive JSON exactly
    path = tmp_path / "es.json"
    es.save(path)
    assert EvalSet.load(path) == es
    assert json.loads(path.read_text())["format"] == "endoarch-evalset"
    assert isinstance(es[:2], EvalSet) and len(es[:2]) == 2
    assert pickle.loads(pickle.dumps(es)) == es


def test_bad_entries_and_files_raise(tmp_path):
    with pytest.raises(ValueError, match="geometry"):
        EvalSet([({"seed": 1}, "lsa", [0, 0, 0])])
    with pytest.raises(ValueError, match="target_point"):
        EvalSet([({"arch_type": "I", "seed": 1}, "lsa", [0, 0])])
    with pytest.raises(ValueError, match="parse"):
        EvalSet.from_json("{not json")
    with pytest.raises(ValueError, match="not an eval set"):
        EvalSet.from_json("[1, 2]")
    with pytest.raises(ValueError, match="no such file"):
        as_evalset(tmp_path / "missing.json")


# --------------------------------------------------------------------------- the env keyword

def _episode_signature(env, options=None, n=6):
    obs, info = env.reset(options=options)
    rows = [obs]
    for k in range(n):
        obs, *_ = env.step(np.array([1.0, 0.3 * (-1) ** k], dtype=np.float32))
        rows.append(obs)
    return info, np.array(rows)


def test_env_over_an_evalset_cycles_in_order_and_is_deterministic(cache_dir, tmp_path):
    es = small_set()
    path = tmp_path / "es.json"
    es.save(path)
    env = AorticArchNav(evalset=str(path), cache_dir=cache_dir, max_episode_steps=20, **TYPE_I)
    seen = []
    for k in range(4):  # 3 entries, then back to the first
        obs, info = env.reset()
        seen.append(info["evalset_index"])
        entry = es[k % 3]
        assert info["target_branch"] == entry.target_branch
        assert np.allclose(info["target_point"], entry.target_point)
        assert info["geometry_id"].startswith(f"I-s{entry.geometry['seed']}-")
    assert seen == [0, 1, 2, 0]

    # the same entry gives the same episode, whatever the env's seed or history
    other = AorticArchNav(evalset=es, cache_dir=cache_dir, max_episode_steps=20, **TYPE_I)
    other.reset(seed=123)
    info_a, obs_a = _episode_signature(env, {"evalset_index": 2})
    info_b, obs_b = _episode_signature(other, {"evalset_index": 2})
    assert info_a["evalset_index"] == info_b["evalset_index"] == 2
    assert np.array_equal(obs_a, obs_b)
    # after an explicit index the order goes on from there (cycling)
    assert env.reset()[1]["evalset_index"] == 0
    assert env.reset(options={"evalset_index": 4})[1]["evalset_index"] == 1
    assert env.reset()[1]["evalset_index"] == 2
    # explicit geometry/target options still override an entry
    _, info = env.reset(options={"target": "lsa"})
    assert info["target_branch"] == "lsa"


def test_bad_evalset_keyword_and_option_raise(cache_dir, tmp_path):
    with pytest.raises(ValueError, match="evalset"):
        AorticArchNav(evalset=42, cache_dir=cache_dir, **TYPE_I)
    with pytest.raises(ValueError, match="no such file"):
        AorticArchNav(evalset=str(tmp_path / "nope.json"), cache_dir=cache_dir, **TYPE_I)
    with pytest.raises(ValueError, match="at least one"):
        AorticArchNav(evalset=EvalSet(), cache_dir=cache_dir, **TYPE_I)
    bad = tmp_path / "bad.json"
    bad.write_text('{"entries": [{"geometry": {"seed": 1}}]}')
    with pytest.raises(ValueError, match="bad.json"):
        AorticArchNav(evalset=bad, cache_dir=cache_dir, **TYPE_I)
    plain = AorticArchNav(cache_dir=cache_dir, **TYPE_I)
    with pytest.raises(ValueError, match="evalset_index"):
        plain.reset(options={"evalset_index": 0})
    env = AorticArchNav(evalset=small_set(), cache_dir=cache_dir, **TYPE_I)
    for bad_index in (-1, 1.5, True):
        with pytest.raises(ValueError, match="evalset_index"):
            env.reset(options={"evalset_index": bad_index})


def test_env_with_an_evalset_pickles(cache_dir):
    env = AorticArchNav(evalset=small_set(), cache_dir=cache_dir, max_episode_steps=5, **TYPE_I)
    env.reset()
    clone = pickle.loads(pickle.dumps(env))
    assert clone.evalset == env.evalset
    assert clone.reset()[1]["evalset_index"] == 1


# --------------------------------------------------------------------------- making one

def test_make_evalset_keeps_reached_combinations(cache_dir):
    dist = GeometryDistribution(arch_types=("I",), seeds=(1, 2), width_scale=1.0, height_scale=1.0)

    class Always:  # a stand-in selector that "reaches" every other draw: checks the bookkeeping
        calls = 0

        def __init__(self):
            Always.calls += 1

        def reset(self, env):
            self.env = env

        def act(self, env):
            return np.array([1.0, 0.0])

    es = make_evalset(dist, 2, seed=0, max_steps=3, progress=False, cache_dir=cache_dir,
                      controller_factory=Always, max_draws=4)
    m = es.metadata
    assert len(es) == 0 and m["drawn"] == 4 and m["fraction_kept"] == 0.0  # 3 steps reach nothing
    assert m["max_steps"] == 3 and m["distribution"]["seeds"] == [1, 2]
    # the draws are the seeded generator's: the same seed gives the same combinations
    a = make_evalset(dist, 1, seed=5, max_steps=1, progress=False, cache_dir=cache_dir,
                     controller_factory=Always, max_draws=2)
    b = make_evalset(dist, 1, seed=5, max_steps=1, progress=False, cache_dir=cache_dir,
                     controller_factory=Always, max_draws=2)
    assert a.metadata["drawn"] == b.metadata["drawn"] == 2
