"""The Gymnasium environment: API conformance, spaces, determinism, pickling, vector envs,
reward, failure handling, rendering and argument checking.

Kept fast: type I arches of seeds 1 (and 2 for geometry changes) only, short rollouts; the
on-disk mesh cache is shared by the module and the process-wide vessel cache by every test.
"""

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import endoarch.envs as envs
from endoarch.anatomy import AorticArch
from endoarch.envs import AorticArchNav, tracking_points, TrackingFrame
from endoarch.sim import SimulationError, SimulationOptions

TYPE_I = dict(arch_types=["I"], seeds=[1], width_scale=1.0, height_scale=1.0)


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("env_meshes")


def make(cache_dir, **kw):
    args = dict(TYPE_I, cache_dir=cache_dir)
    args.update(kw)
    return AorticArchNav(**args)


def rollout(env, seed, n, action_seed=0):
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(action_seed)
    out = [obs]
    rewards = []
    for _ in range(n):
        obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        out.append(obs)
        rewards.append(r)
        if term or trunc:
            break
    return np.array(out), np.array(rewards), info


# --------------------------------------------------------------------------- API

def test_registered_and_make_works(cache_dir):
    assert envs.ENV_ID in gym.registry
    env = gym.make(envs.ENV_ID, cache_dir=cache_dir, **TYPE_I)
    obs, info = env.reset(seed=0)
    assert obs.shape == (16,) and obs.dtype == np.float32
    assert info["geometry_id"].startswith("I-s1")
    env.close()


def test_check_env_with_warnings_as_errors(cache_dir):
    # Made through gymnasium so that it has a spec: check_env then also re-makes it in the
    # other render mode ("human", a no-op without a display).
    env = gym.make(envs.ENV_ID, render_mode="rgb_array", max_episode_steps=20, cache_dir=cache_dir,
                   **TYPE_I).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, skip_render_check=False)


def test_observation_stays_in_space_and_truncates(cache_dir):
    env = make(cache_dir, max_episode_steps=40, random_start_rotation=True)
    env.action_space.seed(0)
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    for i in range(40):
        # Actions beyond [-1, 1] must be clipped, not passed on.
        action = 1.5 * env.action_space.sample()
        obs, r, term, trunc, info = env.step(action)
        assert env.observation_space.contains(obs), (i, obs)
        assert np.isfinite(r)
        assert np.all(np.abs(obs[14:]) <= 1.0)
        if term:
            break
    assert term or (trunc and info["steps"] == 40)
    for k in ("success", "path_ratio", "steps", "trajectory_length", "average_translation_speed",
              "max_contact_force", "mean_contact_force", "geometry_id", "target_branch", "target_point"):
        assert k in info
    assert info["trajectory_length"] > 0 and 0 <= info["average_translation_speed"] <= 40.0 * 1.0001
    assert info["max_contact_force"] >= info["mean_contact_force"] >= 0
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2))


def test_modes_set_the_episode_length(cache_dir):
    assert make(cache_dir).max_episode_steps == 150
    assert make(cache_dir, mode="eval").max_episode_steps == 450


def test_tracking_points_follow_the_projected_wire(cache_dir):
    env = make(cache_dir, state3d=True)
    env.reset(seed=0)
    for _ in range(8):
        env.step(np.array([1.0, 0.0]))
    wire = env.sim.wire_positions()
    frame = env._frame
    p2, p3 = tracking_points(wire, frame)
    assert np.allclose(p2[0], frame.project(wire[0]))  # tip first
    # 2 and 4 mm back along the projection (a short piece of wire is nearly straight)
    assert np.linalg.norm(p2[1] - p2[0]) == pytest.approx(2.0, abs=0.05)
    assert np.linalg.norm(p2[2] - p2[1]) == pytest.approx(2.0, abs=0.05)
    assert np.allclose(frame.project(p3), p2)
    obs, _, _, _, info = env.step(np.array([0.0, 0.0]))
    s = info["state3d"]
    assert s["tracking"].shape == (3, 3) and s["target"].shape == (3,)
    assert np.allclose(obs[0:6], np.clip(frame.normalise(frame.project(s["tracking"])).ravel(), -1, 1),
                       atol=1e-6)
    assert np.allclose(obs[12:14], frame.normalise(frame.project(s["target"])), atol=1e-6)


def test_lao_frame_matches_the_paper():
    arch = AorticArch.generate("I", 1)
    frame = TrackingFrame(arch)
    # x' after -25 deg about z; z' after 5 deg about x; relative to the insertion point.
    p = arch.insertion_point + np.array([1.0, 0.0, 0.0])
    c, s = np.cos(np.radians(-25)), np.sin(np.radians(-25))
    x_rot = np.array([c, s, 0.0])  # the unit x vector after R_z(-25)
    expect_z = np.sin(np.radians(5)) * x_rot[1]
    assert np.allclose(frame.project(p), [x_rot[0], expect_z])
    # every centerline point normalises into [-1, 1]
    for b in arch.branches.values():
        n = frame.normalise(frame.project(b.centerline))
        assert np.all(np.abs(n) <= 1.0)


# --------------------------------------------------------------------------- reproducibility

def test_same_seed_same_trajectory(cache_dir):
    env = make(cache_dir, random_start_rotation=True)
    o1, r1, i1 = rollout(env, seed=11, n=15)
    rollout(env, seed=5, n=3)  # something else in between
    o2, r2, i2 = rollout(env, seed=11, n=15)
    assert np.array_equal(o1, o2) and np.array_equal(r1, r2)
    assert i1["target_branch"] == i2["target_branch"]
    assert np.array_equal(i1["target_point"], i2["target_point"])
    o3, _, i3 = rollout(env, seed=12, n=2)
    assert not np.array_equal(o1[:1], o3[:1]) or not np.array_equal(i1["target_point"], i3["target_point"])


def test_pickles_before_and_after_reset(cache_dir):
    env = make(cache_dir)
    clone = pickle.loads(pickle.dumps(env))  # before reset
    o1, r1, _ = rollout(env, seed=4, n=6)
    o2, r2, _ = rollout(clone, seed=4, n=6)
    assert np.array_equal(o1, o2) and np.array_equal(r1, r2)
    again = pickle.loads(pickle.dumps(env))  # mid-episode: usable after a reset
    with pytest.raises(RuntimeError, match="reset"):
        again.step(np.zeros(2))
    o3, r3, _ = rollout(again, seed=4, n=6)
    assert np.array_equal(o1, o3)


def test_geometry_changes_every_episode_and_is_cached(cache_dir):
    env = make(cache_dir, seeds=[1, 2])
    ids = [env.reset(seed=s)[1]["geometry_id"] for s in range(6)]
    assert {"I-s1-w1-h1-d0.75", "I-s2-w1-h1-d0.75"} == set(ids)
    env.reset(seed=0)
    unseeded = [env.reset()[1]["geometry_id"] for _ in range(8)]
    assert len(set(unseeded)) == 2  # drawn anew each episode
    import time
    t0 = time.perf_counter()
    for _ in range(5):
        env.reset()
    assert (time.perf_counter() - t0) / 5 < 0.25  # cached: no meshing, no distance field

    sticky = make(cache_dir, seeds=[1, 2], geometry_change_interval=3)
    sticky.reset(seed=0)
    ids = [sticky.reset()[1]["geometry_id"] for _ in range(2)]
    assert len(set(ids + [sticky.arch.geometry_id])) == 1


def test_fixed_geometry_list_and_reset_options(cache_dir):
    arch = AorticArch.generate("I", 1, diameter_scale=0.75)
    env = AorticArchNav(geometry=[arch], cache_dir=cache_dir)
    _, info = env.reset(seed=0, options={"target": "rcca"})
    assert info["target_branch"] == "rcca" and info["geometry_id"] == arch.geometry_id
    point = arch.target_candidates["lcca"][5]
    _, info = env.reset(options={"geometry": {"arch_type": "I", "seed": 1, "diameter_scale": 0.75},
                                 "target": ("lcca", point)})
    assert np.array_equal(info["target_point"], point)
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"bogus": 1})


def test_sync_vector_env_rollout(cache_dir):
    vec = gym.vector.SyncVectorEnv([lambda: make(cache_dir, max_episode_steps=6) for _ in range(2)])
    obs, infos = vec.reset(seed=[0, 1])
    assert obs.shape == (2, 16) and obs.dtype == np.float32
    vec.action_space.seed(0)
    ends = 0
    for _ in range(14):
        obs, rew, term, trunc, infos = vec.step(vec.action_space.sample())
        assert obs.shape == (2, 16) and np.all(np.abs(obs) <= 1.0)
        assert rew.shape == (2,)
        ends += int(np.sum(term | trunc))
    assert ends >= 2  # episodes ended and were auto-reset
    vec.close()


# --------------------------------------------------------------------------- reward

def aorta_target(env, arc_mm):
    """A point on the aorta centerline ``arc_mm`` along it from the insertion point."""
    c = env.arch["aorta"].centerline
    s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(c, axis=0), axis=1))])
    return c[int(np.searchsorted(s, arc_mm))]


def test_reward_follows_the_path_length(cache_dir):
    env = make(cache_dir)
    env.reset(seed=0)
    target = aorta_target(env, 150.0)
    _, info = env.reset(seed=0, options={"target": ("aorta", target)})
    path = info["path_length"]
    assert path == pytest.approx(env.arch.path_length(env.sim.tip_position, target))
    for _ in range(5):  # push straight up the descending aorta, towards the target
        _, r, term, trunc, info = env.step(np.array([1.0, 0.0]))
        assert r > envs.aortic_arch_nav.STEP_COST
        assert r == pytest.approx(-0.005 - 0.001 * (info["path_length"] - path), abs=1e-12)
        path = info["path_length"]
    assert info["path_ratio"] < 1.0 and not term
    _, r, *_ = env.step(np.array([0.0, 0.0]))  # standing still: only the step cost
    assert r == pytest.approx(-0.005, abs=1e-4)
    _, r, *_ = env.step(np.array([-1.0, 0.0]))  # pulling back: worse than standing still
    assert r < -0.005


def test_reaching_the_target_terminates_with_the_bonus(cache_dir):
    env = make(cache_dir)
    env.reset(seed=0)
    # The tip runs along the wall, not the centerline: take as target the point a first
    # (deterministic) push passes through after 8 steps, 2 mm off to the side.
    for _ in range(8):
        env.step(np.array([1.0, 0.0]))
    target = env.sim.tip_position + np.array([2.0, 0.0, 0.0])
    env.reset(seed=0, options={"target": ("aorta", target)})
    for i in range(20):
        _, r, term, trunc, info = env.step(np.array([1.0, 0.0]))
        if term:
            break
    assert term and not trunc and info["success"] and i < 8
    assert r > 0.9
    assert np.linalg.norm(env.sim.tip_position - target) <= 5.0


def test_the_tip_at_an_open_vessel_end_truncates(cache_dir):
    # A straight 70 mm tube (radius 6 mm) with a side branch: pushed straight, the tip reaches
    # the tube's end (within its radius + 1 mm of the last centerline point) after ~60 mm.
    from endoarch.anatomy import Branch
    z = np.linspace(0.0, 70.0, 36)
    tube = Branch("aorta", np.stack([np.zeros_like(z), np.zeros_like(z), z], axis=1), np.full(36, 6.0))
    side = Branch("lsa", np.array([[0.0, 0.0, 30.0], [8.0, 0.0, 30.0], [16.0, 0.0, 30.0]]), np.full(3, 3.0),
                  "aorta", 15)
    arch = AorticArch([tube, side], geometry_id="tube-with-side-branch")
    env = AorticArchNav(geometry=arch, cache_dir=cache_dir)
    env.reset(seed=0, options={"target": "lsa"})
    distances = []
    for _ in range(30):
        _, _, term, trunc, info = env.step(np.array([1.0, 0.0]))
        distances.append(np.linalg.norm(env.sim.tip_position - tube.centerline[-1]))
        if term or trunc:
            break
    assert trunc and not term and info["vessel_end"] == "aorta"
    assert distances[-1] <= 7.0 and info["inserted_length"] > 10.0
    assert min(distances[:-1]) > 7.0  # not truncated before the tip got there



def test_a_bifurcation_is_not_an_open_vessel_end(cache_dir):
    # The bct's last centerline point is where the rsa and rcca start: the lumen goes on there.
    # Here a straight 40 mm "aorta" continued by a 40 mm child branch: pushed straight, the tip
    # passes the aorta's last point and the episode is truncated only at the child's end.
    from endoarch.anatomy import Branch
    from endoarch.envs import open_vessel_ends
    z = np.linspace(0.0, 40.0, 21)
    line = np.stack([np.zeros_like(z), np.zeros_like(z), z], axis=1)
    tube = Branch("aorta", line, np.full(21, 6.0))
    child = Branch("rcca", line + [0.0, 0.0, 40.0], np.full(21, 5.0), "aorta", 20)
    arch = AorticArch([tube, child], geometry_id="tube-continued-by-a-branch")
    assert sorted(open_vessel_ends(arch)) == ["rcca"]
    env = AorticArchNav(geometry=arch, cache_dir=cache_dir)
    # (a target beyond the child's end, so that reaching it cannot end the episode first)
    env.reset(seed=0, options={"target": ("rcca", np.array([0.0, 0.0, 120.0]))})
    tips = []
    for _ in range(30):
        _, _, term, trunc, info = env.step(np.array([1.0, 0.0]))
        tips.append(env.sim.tip_position[2])
        if term or trunc:
            break
    assert trunc and info["vessel_end"] == "rcca" and tips[-1] > 70.0, (tips, info.get("vessel_end"))
    for t in ("I", "IV", "VI"):  # bct and co end in bifurcations; every other branch ends open
        a = AorticArch.generate(t, 3)
        ends = open_vessel_ends(a)
        assert sorted(ends) == ["aorta", "lcca", "lsa", "rcca", "rsa"], (t, sorted(ends))
        assert np.array_equal(ends["rsa"][0], a.branches["rsa"].centerline[-1])

# --------------------------------------------------------------------------- failures

def test_simulation_error_ends_the_episode_cleanly(cache_dir, monkeypatch):
    env = make(cache_dir)
    env.reset(seed=0)
    env.step(np.array([1.0, 0.0]))

    def boom(*args, **kwargs):
        raise SimulationError("injected divergence")

    monkeypatch.setattr(env.sim, "step", boom)
    obs, r, term, trunc, info = env.step(np.array([1.0, 0.0]))
    assert trunc and not term
    assert "injected divergence" in info["sim_error"]
    assert env.observation_space.contains(obs) and np.isfinite(r)
    monkeypatch.undo()
    obs, info = env.reset()
    assert "sim_error" not in info
    obs, r, term, trunc, info = env.step(np.array([1.0, 0.0]))
    assert "sim_error" not in info and not trunc


@pytest.mark.parametrize("kwargs, name", [
    ({"friction": -0.1}, "friction"),
    ({"control_frequency": 0}, "control_frequency"),
    ({"max_translation_speed": float("nan")}, "max_translation_speed"),
    ({"max_rotation_speed": "fast"}, "max_rotation_speed"),
    ({"mode": "test"}, "mode"),
    ({"target_threshold": 0.0}, "target_threshold"),
    ({"max_episode_steps": 0}, "max_episode_steps"),
    ({"geometry_change_interval": 1.5}, "geometry_change_interval"),
    ({"render_mode": "ascii"}, "render_mode"),
    ({"render_size": (8, 8)}, "render_size"),
    ({"arch_types": ["XII"]}, "arch"),
    ({"width_scale": (1.3, 0.7)}, "width_scale"),
    ({"diameter_scale": -1.0}, "diameter_scale"),
    ({"geometry": 42}, "geometry"),
    ({"geometry": [{"seed": 1}]}, "arch_type"),
    ({"target_branches": []}, "target_branches"),
    ({"sim_options": {"friction": 0.2}}, "friction"),
    ({"max_insertion_force": -1.0}, "max_insertion_force"),
    ({"sim_options": {"max_insertion_force": 0.0}}, "max_insertion_force"),
    ({"sim_options": SimulationOptions().updated(friction=0.3)}, "friction"),
    ({"sim_options": {"substeps": 0}}, "substeps"),
    ({"sim_options": {"substeps": "many"}}, "substeps"),
    ({"sim_options": {"contact_stiffness": 1e4}}, "contact_stiffness"),
    ({"sim_options": ["substeps", 4]}, "sim_options"),
])
def test_bad_arguments_raise_value_errors_naming_them(kwargs, name):
    with pytest.raises(ValueError, match=name):
        AorticArchNav(**kwargs)


def test_the_env_passes_its_simulation_options_down(cache_dir):
    # The env's own keywords and sim_options (a dict or a SimulationOptions) make one
    # SimulationOptions, which the simulation is built with.
    for given in ({"substeps": 3}, SimulationOptions(substeps=3)):
        env = make(cache_dir, friction=0.2, max_translation_speed=30.0, sim_options=given)
        assert env.sim_options == SimulationOptions(substeps=3, max_translation_speed=30.0,
                                                    max_insertion_force=0.0).updated(friction=0.2)
        env.reset(seed=0)
        core = env.sim._core.options
        assert (core.substeps, core.contact.friction, core.max_translation_speed, core.max_insertion_force) == (
            3, 0.2, 0.03, 0.0)
        env.close()


def test_bad_geometry_combination():
    with pytest.raises(ValueError, match="exclusive"):
        AorticArchNav(geometry=AorticArch.generate("I", 1), seeds=[1])


# --------------------------------------------------------------------------- rendering

def test_rgb_array_frame(cache_dir):
    env = make(cache_dir, render_mode="rgb_array", render_size=(120, 96))
    env.reset(seed=0)
    for _ in range(10):
        env.step(np.array([1.0, 0.2]))
    img = env.render()
    assert img.shape == (120, 96, 3) and img.dtype == np.uint8
    grey = img.mean(axis=2)
    assert grey.min() < 60          # the wire is dark
    assert np.median(grey) > 150    # on a bright background
    red = (img[:, :, 0] > 150) & (img[:, :, 1] < 80)
    green = (img[:, :, 1] > 150) & (img[:, :, 0] < 80)
    assert red.any() and green.any()  # tracking points and target are drawn
    assert AorticArchNav(**TYPE_I).render_mode is None


def test_async_vector_env_rollout(cache_dir):
    # Worker processes, gymnasium's default autoreset mode (NEXT_STEP: the step after an episode
    # ends returns the first observation of the next one).
    vec = gym.vector.AsyncVectorEnv([lambda: make(cache_dir, max_episode_steps=4) for _ in range(2)])
    assert vec.metadata.get("autoreset_mode", gym.vector.AutoresetMode.NEXT_STEP) == gym.vector.AutoresetMode.NEXT_STEP
    obs, _ = vec.reset(seed=[0, 1])
    assert obs.shape == (2, 16)
    vec.action_space.seed(1)
    ends = 0
    for _ in range(10):
        obs, rew, term, trunc, _ = vec.step(vec.action_space.sample())
        assert np.all(np.abs(obs) <= 1.0) and np.all(np.isfinite(rew))
        ends += int(np.sum(term | trunc))
    assert ends >= 2
    vec.close()
