"""The guidewire simulation through Python (millimetres): insertion in a generated aortic arch,
no tunnelling under random actions at full speed (validation case 14), determinism, threads,
failures and bad input."""

import threading

import numpy as np
import pytest

from endoarch.anatomy import AorticArch
from endoarch.sim import Simulation, SimulationError, VesselMesh, WireSpec


@pytest.fixture(scope="module")
def arch_vessel(tmp_path_factory):
    arch = AorticArch.generate("I", 1)
    mesh = arch.lumen_mesh(cache_dir=tmp_path_factory.mktemp("meshes"))
    return arch, VesselMesh.from_lumen_mesh(mesh)


def make_sim(arch_vessel, **kw):
    arch, vessel = arch_vessel
    return Simulation(WireSpec.jtip_paper(), vessel, arch.insertion_point, arch.insertion_direction, **kw)


def test_insertion_follows_the_aorta_and_reports_contacts(arch_vessel):
    sim = make_sim(arch_vessel)
    for _ in range(15):  # 15 x 5.33 mm = 80 mm
        st = sim.step(40.0, 0.0)
        # every Newton iteration factorises its Hessian at least once (more when it is shifted)
        assert st["factorisations"] >= st["newton_iterations"] > 0
        # the time split's parts (in the wall from the first step) add up to less than the step
        parts = [st[k] for k in ("seconds_assembly", "seconds_factor", "seconds_solve", "seconds_contact_detection")]
        assert min(parts) > 0 and sum(parts) < st["seconds_total"]
    assert sim.inserted_length == pytest.approx(15 * 40.0 / 7.5)
    wire = sim.wire_positions()
    assert wire.shape[1] == 3 and np.allclose(wire[-1], arch_vessel[0].insertion_point)
    arc = np.linalg.norm(np.diff(wire, axis=0), axis=1).sum()
    assert arc == pytest.approx(sim.inserted_length, abs=0.05)  # deployed length = inserted length
    # inside the lumen: every collision point keeps at least (radius - 0.1 mm) from the wall
    d, _ = arch_vessel[1].signed_distance_mm(sim.collision_positions())
    assert d.min() > 0.35 - 0.1
    c = sim.contacts()
    assert set(c) == {"position", "normal", "normal_force", "tangential_force", "gap"}
    assert np.all(c["normal_force"] >= 0)


def test_case14_no_tunnelling_under_random_actions(arch_vessel):
    # Random actions at the maximum speeds (40 mm/s, 180 deg/s): no collision point ever ends a
    # control step outside the lumen by more than 0.1 mm.
    rng = np.random.default_rng(3)
    worst = 0.0
    for episode in range(2):
        sim = make_sim(arch_vessel)
        for _ in range(60):
            v = 40.0 * rng.choice([-1.0, 1.0, 1.0])
            w = 3.14 * rng.choice([-1.0, 1.0])
            sim.step(v, w)
            d, _ = arch_vessel[1].signed_distance_mm(sim.collision_positions())
            r = np.where(np.arange(len(d)) < 40, 0.35, 0.445)  # tip points first (0.5 mm spacing)
            worst = max(worst, float(np.max(r - d)))
    assert worst < 0.1, f"a collision point ended {worst:.3f} mm inside the wall"


def test_same_inputs_give_bitwise_the_same_outputs(arch_vessel):
    runs = []
    for _ in range(2):
        sim = make_sim(arch_vessel)
        for k in range(12):
            sim.step(40.0, 3.14 * np.sin(k))
        runs.append(sim.wire_positions())
    np.testing.assert_array_equal(runs[0], runs[1])


def test_snapshot_and_restore_repeat_the_steps_bit_for_bit(arch_vessel):
    sim = make_sim(arch_vessel)
    for _ in range(25):
        sim.step(40.0, 1.5)
    snap = sim.snapshot()

    def run():
        out = []
        for k in range(6):
            sim.step(30.0, -3.0 if k % 2 else 3.0)
            out.append((sim.wire_positions().copy(), sim.contacts()["normal_force"].copy()))
        return out

    first = run()
    assert any(len(f) for _, f in first)  # contact state is part of what must come back
    sim.restore(snap)
    second = run()
    for (xa, fa), (xb, fb) in zip(first, second):
        np.testing.assert_array_equal(xa, xb)
        np.testing.assert_array_equal(fa, fb)
    other = Simulation(WireSpec.straight_sample(0.3), None, [0, 0, 0], [0, 0, 1])
    with pytest.raises(ValueError, match="snapshot"):
        other.restore(snap)


def test_simulations_step_in_threads(arch_vessel):
    results = {}

    def run(key):
        sim = make_sim(arch_vessel)
        for _ in range(8):
            sim.step(40.0, 1.0)
        results[key] = sim.tip_position

    threads = [threading.Thread(target=run, args=(k,)) for k in range(2)]
    [t.start() for t in threads]
    [t.join() for t in threads]
    np.testing.assert_array_equal(results[0], results[1])


def test_speed_limits_and_inserted_length_bounds(arch_vessel):
    sim = make_sim(arch_vessel)
    sim.step(1000.0, 0.0)  # clipped to 40 mm/s
    assert sim.inserted_length == pytest.approx(40.0 / 7.5)
    for _ in range(3):
        sim.step(-40.0, 0.0)
    assert sim.inserted_length == 0.0
    sim.step(0.0, 100.0, duration=1.0)  # clipped to 3.14 rad/s
    assert sim.rotation == pytest.approx(3.14)


def test_bad_input_raises_clear_errors(arch_vessel, tmp_path):
    arch, vessel = arch_vessel
    with pytest.raises(ValueError, match="outside the vessel lumen"):
        Simulation(WireSpec.jtip_paper(), vessel, arch.insertion_point + np.array([0.0, 0.0, -60.0]),
                   arch.insertion_direction)
    with pytest.raises(ValueError, match="insertion_point"):
        Simulation(WireSpec.jtip_paper(), vessel, [0.0, np.nan, 0.0], arch.insertion_direction)
    with pytest.raises(ValueError, match="insertion_direction"):
        Simulation(WireSpec.jtip_paper(), vessel, arch.insertion_point, [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="substeps"):
        Simulation(WireSpec.jtip_paper(), vessel, arch.insertion_point, arch.insertion_direction, substeps=0)
    sim = make_sim(arch_vessel)
    with pytest.raises(ValueError, match="speeds must be finite"):
        sim.step(np.nan, 0.0)
    with pytest.raises(ValueError, match="duration"):
        sim.step(1.0, 0.0, duration=-1.0)
    # a non-watertight mesh: drop one face
    open_mesh = (vessel.vertices_mm, vessel.faces[1:])
    with pytest.raises(ValueError, match="watertight"):
        VesselMesh.from_mm(*open_mesh)


def test_a_failed_step_raises_and_the_simulation_can_be_reset(arch_vessel):
    # One Newton iteration per substep and no bisection cannot follow a fast insertion into the
    # arch: the step fails with SimulationError, the state is that of the start of the step.
    sim = make_sim(arch_vessel)
    for _ in range(10):
        sim.step(40.0, 0.0)
    arch, vessel = arch_vessel
    strict = Simulation(WireSpec.jtip_paper(), vessel, arch.insertion_point, arch.insertion_direction,
                        max_newton_iterations=1, hold_when_stuck=False)
    with pytest.raises(SimulationError, match="failed"):
        for _ in range(30):
            before = strict.wire_positions()
            strict.step(40.0, 3.14)
    np.testing.assert_array_equal(strict.wire_positions(), before)
    strict.reset()
    assert strict.inserted_length == 0.0
    del sim


class StatSum:
    """Sums one entry of the statistics the env's simulation steps return (wraps sim.step)."""

    def __init__(self, env, key):
        self.total = 0
        step = env.unwrapped.sim.step

        def counting(*args, **kwargs):
            stats = step(*args, **kwargs)
            self.total += stats[key]
            return stats
        env.unwrapped.sim.step = counting


def test_a_jammed_push_is_held_instead_of_failing():
    """A recorded scenario (type I arch seed 1, the 2 N hand limit, forward-biased random
    commands from default_rng(16)) in which a step fails even at the smallest bisection without
    hold_when_stuck; with it the same step goes through holding the proximal end
    (step()["held_substeps"] > 0). Snap damping is off in both runs (it rescues such steps first;
    with it on the hold is rarely needed). If a core change makes the first run pass, refresh the
    scenario. (Re-recorded 2026-12-17: on the AMD EPYC machine without AVX-512, where the
    default_rng(18) scenario of the Intel AVX-512 machine no longer failed; then again for the
    curved wall expansion, the sliding predictor and 4 substeps, which got the default_rng(49), (44)
    and (19) scenarios through. The libm and kernel paths a CPU selects can move such knife-edge steps.)"""
    from endoarch.envs import AorticArchNav

    def run(hold):
        env = AorticArchNav(arch_types=["I"], seeds=[1], width_scale=1.0, height_scale=1.0,
                            max_episode_steps=80, max_insertion_force=2.0,  # recorded with the hand limit
                            sim_options={"hold_when_stuck": hold, "snap_damping_rate": 0.0})
        env.reset(seed=16)
        rng = np.random.default_rng(16)
        held = StatSum(env, "held_substeps")
        while True:
            _, _, term, trunc, info = env.step(np.array([rng.uniform(0.3, 1.0), rng.uniform(-1, 1)]))
            if term or trunc:
                return info, held.total

    info, _ = run(False)
    assert "sim_error" in info and info["steps"] == 60
    info, held = run(True)
    assert info["steps"] > 60 and held > 0  # the failing step went through (a later one may fail)


def twist_and_push_commands(seed, n):
    """Random command runs (1-7 repeats each) of a push at full, 60% or no speed with a twist:
    a wire twisted while pushed into the arch, the load under which a J-tip whips round."""
    rng = np.random.default_rng(seed)
    commands = []
    while len(commands) < n:
        repeats = int(rng.integers(1, 8))
        commands += [np.array([rng.choice([1.0, 0.6, 0.0]), rng.uniform(-1, 1)])] * repeats
    return commands[:n]


def test_a_snapping_twisted_wire_is_damped_instead_of_failing():
    """A recorded scenario (type I arch seed 4 at scale 1, env seed 4, twist_and_push_commands(9)):
    without snap damping the 82nd step fails at every bisection (the snapping wire has no
    equilibrium near its start, and the iterates throw a collision point through the wall);
    with it (the default) the step goes through with damped substeps. If a core change makes the
    first run pass, refresh the scenario. (Re-recorded 2026-12-17 for the curved wall expansion,
    which got the scripted-expert twist scenario of before through without damping, then for 4
    substeps per control step.)"""
    from endoarch.envs import AorticArchNav

    actions = twist_and_push_commands(9, 82)

    def run(rate):
        env = AorticArchNav(arch_types=["I"], seeds=[4], width_scale=1.0, height_scale=1.0, mode="eval",
                            max_insertion_force=2.0, max_episode_steps=len(actions),
                            sim_options={"snap_damping_rate": rate})
        env.reset(seed=4)
        damped = StatSum(env, "damped_substeps")
        for a in actions:
            _, _, term, trunc, info = env.step(a)
            if term or trunc:
                break
        return info, damped.total

    info, _ = run(0.0)
    assert info["steps"] == len(actions) and "through the vessel wall" in info.get("sim_error", "")
    info, damped = run(1e4)
    assert "sim_error" not in info and info["steps"] == len(actions) and damped > 0


def test_negative_snap_damping_is_rejected(arch_vessel):
    with pytest.raises(ValueError, match="snap_damping_rate"):
        make_sim(arch_vessel, snap_damping_rate=-1.0)
