"""The look-ahead expert (the eval sets' reachability oracle): it reaches a clear majority of
targets on type I arches within the eval sets' 143-step budget, it plays exactly what it tried on
the simulation, its guard against simulation failures, its manoeuvres and its argument checks;
and make_evalset's choice of expert and worker processes.
"""

import numpy as np
import pytest

from endoarch.control import LookaheadExpert, Manoeuvre, default_manoeuvres, run_expert_episode
from endoarch.envs import AorticArchNav
from endoarch.control.evalset import make_evalset
from endoarch.anatomy import GeometryDistribution

# Type I arches at scale 1, one episode per arch seed (env seed = arch seed draws the target
# uniformly along the supra-aortic branches), kinematic insertion (the env's default), 200 steps
# as bench/expert_reach.py, which measures the reach over seeds 0-39 (docs/experts.md has the
# figures: 8 of these 12 in the latest measurement; the scripted expert alone, pushing through
# jams, 5). The reach moves with changes to the physics (the rules were tuned on an earlier
# core), so the test asks for a majority, 7 of 12, rather than the measured count.
MAJORITY_SEEDS = range(0, 12)
MAJORITY_STEPS = 200
MAJORITY_MIN = 7  # of 12: a majority


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("lookahead_meshes")


def _env(cache_dir, seed, **kw):
    return AorticArchNav(arch_types=["I"], seeds=[seed], width_scale=1.0, height_scale=1.0,
                         mode="eval", cache_dir=cache_dir, **kw)


@pytest.mark.slow  # about 3-4 minutes on one core
def test_lookahead_expert_reaches_a_clear_majority_of_type_I_targets(cache_dir):
    reached, branches = [], []
    for seed in MAJORITY_SEEDS:
        ctrl = LookaheadExpert(debug=True)
        env = _env(cache_dir, seed, max_episode_steps=MAJORITY_STEPS)
        info = run_expert_episode(env, seed, controller=ctrl)
        reached.append(bool(info["success"]))
        branches.append(info["target_branch"])
        if info["success"]:
            assert info["path_length"] < 6.0 and info["steps"] <= MAJORITY_STEPS
        # every manoeuvre it played took the tip exactly where its trial on the simulation did
        offs = [entry["off"] for entry in ctrl.log if "off" in entry]
        assert all(off == 0.0 for off in offs), offs
    assert sum(reached) >= MAJORITY_MIN, list(zip(branches, reached))
    assert len(set(b for b, r in zip(branches, reached) if r)) >= 3  # not only the lsa


def test_lookahead_guard_backs_off_instead_of_breaking_the_simulation(cache_dir, monkeypatch):
    env = _env(cache_dir, 1, max_episode_steps=40)
    env.reset(seed=1)
    ctrl = LookaheadExpert(max_searches=0)
    ctrl.reset(env)
    for _ in range(25):
        env.step(ctrl.act(env))
    # pretend that the base expert's next command would fail in the simulation
    monkeypatch.setattr(LookaheadExpert, "_steps_cleanly", lambda self, e, a: False)
    a = ctrl.act(env)
    assert a[0] < 0.0 and a[1] == 0.0  # no searches left: it retracts
    assert ctrl._guarded == 1


def test_manoeuvres_and_arguments():
    m = Manoeuvre(retract=2, twist=-3, advance=4, push=0.5, spin=0.25)
    acts = np.array(m.actions())
    assert acts.shape == (9, 2)
    assert np.all(acts[:2] == [-1.0, 0.0]) and np.all(acts[2:5] == [0.0, -1.0]) and np.all(acts[5:] == [0.5, 0.25])
    ms = default_manoeuvres()
    assert len(ms) == 48 and len(set(ms)) == 48
    assert sum(m.follow > 0 for m in ms) == 12
    with pytest.raises(ValueError, match="manoeuvre"):
        LookaheadExpert(manoeuvres=())
    with pytest.raises(TypeError):
        LookaheadExpert(no_such_option=1)
    with pytest.raises(ValueError, match="env"):
        LookaheadExpert().act(np.zeros(16))
    with pytest.raises(ValueError, match="min_gain"):
        LookaheadExpert(min_gain=float("nan"))
    with pytest.raises(ValueError, match="max_searches"):
        LookaheadExpert(max_searches=-1)
    # the base expert pushes through jams and gives up on a line early, so that the look-ahead comes early
    ctrl = LookaheadExpert()
    assert ctrl.base.jam_steps == 1000 and ctrl.base.stuck_steps == 8


# --------------------------------------------------------------------------- make_evalset

def test_make_evalset_expert_choice_and_workers_do_not_change_the_set(cache_dir):
    dist = GeometryDistribution(arch_types=("I",), seeds=(1, 7), width_scale=1.0, height_scale=1.0)
    kw = dict(max_steps=143, progress=False, cache_dir=cache_dir, target_branches=["lsa"], max_draws=3)
    one = make_evalset(dist, 2, seed=3, expert="scripted", **kw)
    two = make_evalset(dist, 2, seed=3, expert="scripted", workers=2, **kw)
    assert len(one) >= 1 and one == two
    assert one.metadata["drawn"] == two.metadata["drawn"]
    assert one.metadata["selector"] == "endoarch.control.ExpertController"
    with pytest.raises(ValueError, match="expert"):
        make_evalset(dist, 1, expert="human", **kw)
    with pytest.raises(ValueError, match="workers"):
        make_evalset(dist, 1, workers=0, **kw)
    with pytest.raises(ValueError, match="workers"):
        make_evalset(dist, 1, workers=2, controller_factory=LookaheadExpert, **kw)
    with pytest.raises(TypeError):
        make_evalset(dist, 1, expert_kwargs={"no_such_option": 1}, **kw)
