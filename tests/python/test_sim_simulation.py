"""The guidewire simulation through Python (millimetres): insertion in a generated aortic arch,
no tunnelling under random actions at full speed (validation case 14), determinism, threads,
failures and bad input."""

import dataclasses
import json
import threading
from pathlib import Path

import numpy as np
import pytest

from endoarch import _core
from endoarch.anatomy import AorticArch
from endoarch.sim import ContactParams, NewtonOptions, Simulation, SimulationError, SimulationOptions, VesselMesh, WireSpec
from endoarch.sim.options import to_core
from recorded_scenarios import STARVED_PUSH, TWISTED_PUSH, run_starved_push, run_twisted_push


@pytest.fixture(scope="module")
def arch_vessel(tmp_path_factory):
    arch = AorticArch.generate("I", 1)
    mesh = arch.lumen_mesh(cache_dir=tmp_path_factory.mktemp("meshes"))
    return arch, VesselMesh.from_lumen_mesh(mesh)


def make_sim(arch_vessel, options=None, **kw):
    arch, vessel = arch_vessel
    return Simulation(WireSpec.jtip_paper(), vessel, arch.insertion_point, arch.insertion_direction, options, **kw)


def test_the_tip_path_in_an_arch_hardly_depends_on_the_substep_count(arch_vessel):
    # Validation case 13 in an arch: 25 control steps of full push with random twist, then 15 of
    # random push and twist, friction 0.1 and the 2 N limit. The tip's path with 2 (the default)
    # and 4 substeps per control step stays within 1 mm (measured 0.2-0.4 mm in types I, II, IV)
    # of the path with the reference's 22 substeps.
    def tip_path(substeps):
        sim = make_sim(arch_vessel, substeps=substeps)
        rng = np.random.default_rng(1)
        path = []
        for k in range(40):
            sim.step(40.0 if k < 25 else rng.uniform(-10.0, 40.0), rng.uniform(-3.14, 3.14))
            path.append(sim.tip_position)
        return np.array(path), sim.inserted_length

    reference, length = tip_path(22)
    assert length > 150.0  # deep in the arch
    for substeps in (2, 4):
        path, inserted = tip_path(substeps)
        assert inserted == pytest.approx(length)
        deviation = np.linalg.norm(path - reference, axis=1)
        assert deviation.max() < 1.0, (substeps, deviation.max())
        assert deviation.mean() < 0.3, (substeps, deviation.mean())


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


@pytest.mark.parametrize("first_episode_steps", [2, 5])
def test_an_episode_after_reset_steps_as_in_a_new_simulation(arch_vessel, first_episode_steps):
    # The first episode ends at a depth that the second one's insertion passes between two
    # substeps: its base node, left clamped by reset(), pinned the wire there (soak failures).
    used = make_sim(arch_vessel)
    for _ in range(first_episode_steps):
        used.step(33.0, 1.0)
    used.reset()
    fresh = make_sim(arch_vessel)
    for k in range(20):
        used.step(40.0, 0.5)
        fresh.step(40.0, 0.5)
        np.testing.assert_array_equal(used.wire_positions(), fresh.wire_positions(), err_msg=f"step {k}")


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
                        max_iterations=1, hold_when_stuck=False, patient_iterations=0)
    with pytest.raises(SimulationError, match="failed"):
        for _ in range(30):
            before = strict.wire_positions()
            strict.step(40.0, 3.14)
    np.testing.assert_array_equal(strict.wire_positions(), before)
    strict.reset()
    assert strict.inserted_length == 0.0
    del sim


def test_a_substep_that_fails_at_every_bisection_is_held_instead_of_failing():
    """hold_when_stuck redoes a substep that fails even at the smallest bisection holding the
    proximal end. The jams it was made for (a tip that the push would drive through the wall) are
    rare with the in-step multiplier update: 192 episodes of forward-biased random commands in 8
    type I arches (as bench/sim_robustness.py drives them), kinematic and 2 N pushes, snap damping
    and the hold off, had no failed step. A solver starved to a few Newton iterations stands in
    (recorded_scenarios.STARVED_PUSH): an advancing substep fails at every bisection, a held one
    converges. Re-record with tests/python/record_scenarios.py if that changes."""
    steps, _, error = run_starved_push(STARVED_PUSH["seed"], False, STARVED_PUSH["max_newton_iterations"])
    assert steps < 10 and "did not converge" in error, (
        f"the starved push no longer fails early ({steps} steps): re-record with tests/python/record_scenarios.py")
    steps, held, error = run_starved_push(STARVED_PUSH["seed"], True, STARVED_PUSH["max_newton_iterations"])
    assert steps == 30 and held > 0, (steps, held, error)


def test_a_snapping_twisted_wire_is_damped_instead_of_failing():
    """A recorded scenario (recorded_scenarios.TWISTED_PUSH: type I arch seed 4 at scale 1,
    twist_and_push_commands, the patient last try off): without snap damping a step fails at
    every bisection (the snapping wire has no equilibrium near its start, and the iterates throw
    a collision point through the wall); with it (the default) the step goes through with damped
    substeps. If a core change makes the first run pass, re-record with
    tests/python/record_scenarios.py."""
    seed, fail_step = TWISTED_PUSH["seed"], TWISTED_PUSH["fail_step"]
    info, _ = run_twisted_push(seed, fail_step, 0.0)
    assert info["steps"] == fail_step and "through the vessel wall" in info.get("sim_error", ""), (
        f"the recorded twisted push no longer fails at step {fail_step} ({info['steps']} steps, "
        f"{info.get('sim_error', 'no error')}): re-record with tests/python/record_scenarios.py")
    info, damped = run_twisted_push(seed, fail_step, 1e4)
    assert "sim_error" not in info and info["steps"] == fail_step and damped > 0


def test_negative_snap_damping_is_rejected(arch_vessel):
    with pytest.raises(ValueError, match="snap_damping_rate"):
        make_sim(arch_vessel, snap_damping_rate=-1.0)


def _core_fields(obj) -> dict:
    """A core options object's fields (its properties) and their values."""
    return {name: getattr(obj, name) for name, attr in vars(type(obj)).items() if isinstance(attr, property)}


# The mm face's fields in SI: lengths and speeds, the rest as they are.
MM_FIELDS = {"max_translation_speed", "tip_element_length", "shaft_element_length", "tip_point_spacing",
             "tip_point_length", "shaft_point_spacing", "alarm_distance", "curvature_range"}


@pytest.mark.parametrize("face, nested", [(SimulationOptions, None), (ContactParams, "contact"),
                                          (NewtonOptions, "newton")])
def test_the_mm_options_are_the_cores_fields_with_its_defaults(face, nested):
    # The same names, and each default is the core's SimulationOptions' (its newton ones are not
    # NewtonOptions' own), converted: stated once, in C++.
    fields = {f.name: f for f in dataclasses.fields(face)}
    core = _core.SimulationOptions()
    defaults = _core_fields(core if nested is None else getattr(core, nested))
    assert set(fields) == set(defaults)
    for name, value in defaults.items():
        if name in ("contact", "newton"):
            continue
        scale = 1e-3 if name in MM_FIELDS else 1.0
        assert fields[name].metadata["unit"] == scale, name
        assert getattr(face(), name) * scale == value, name


def test_the_default_options_convert_to_exactly_the_cores():
    core, default = to_core(SimulationOptions()), _core.SimulationOptions()
    for nested in (None, "contact", "newton"):
        a = core if nested is None else getattr(core, nested)
        b = default if nested is None else getattr(default, nested)
        assert {k: v for k, v in _core_fields(a).items() if k not in ("contact", "newton")} == \
               {k: v for k, v in _core_fields(b).items() if k not in ("contact", "newton")}


def test_options_in_mm_reach_the_core_in_si(arch_vessel):
    sim = make_sim(arch_vessel, SimulationOptions(substeps=3, tip_element_length=2.0), friction=0.25,
                   curvature_range=0.5, step_tolerance=2e-6, max_translation_speed=30.0)
    core = sim._core.options
    assert core.substeps == 3 and core.tip_element_length == 2e-3 and core.max_translation_speed == 0.03
    assert core.contact.friction == 0.25 and core.contact.curvature_range == 0.5e-3
    assert core.newton.step_tolerance == 2e-6
    assert sim.options.contact.friction == 0.25 and sim.options.substeps == 3
    # clipped to the option's 30 mm/s: 6 mm in two steps of 0.1 s
    sim.step(1000.0, 0.0, duration=0.1)
    sim.step(1000.0, 0.0, duration=0.1)
    assert sim.inserted_length == pytest.approx(6.0)


def test_options_are_changed_by_their_names_wherever_nested():
    base = SimulationOptions()
    o = base.updated(friction=0.3, max_iterations=7, substeps=5, newton={"max_backtracks": 3})
    assert (o.contact.friction, o.newton.max_iterations, o.newton.max_backtracks, o.substeps) == (0.3, 7, 3, 5)
    assert base == SimulationOptions()  # a copy: the original is unchanged
    assert o.option("friction") == 0.3 and o.option("substeps") == 5
    with pytest.raises(TypeError, match="contact_stiffness"):
        base.updated(contact_stiffness=1e4)
    with pytest.raises(TypeError, match="wall_curvature"):
        base.updated(contact={"wall_curvature": False})
    with pytest.raises(TypeError, match="newton"):
        base.updated(newton=ContactParams())


@pytest.mark.parametrize("change, error, words", [
    ({"friction": -0.1}, ValueError, "friction must be a finite number >= 0, got -0.1"),
    ({"tip_element_length": -1.0}, ValueError, "tip_element_length must be a finite number > 0, got -0.001 m"),
    ({"max_iterations": 0}, ValueError, "newton.max_iterations must be >= 1, got 0"),
    ({"max_bisections": 40}, ValueError, "max_bisections must be <= 30, got 40"),
    ({"substeps": 2.5}, TypeError, "substeps must be an integer, got 2.5"),
    ({"kinematic_twist": 1}, TypeError, "kinematic_twist must be True or False"),
    ({"normal_stiffness": "stiff"}, TypeError, "contact.normal_stiffness must be a real number"),
    ({"substeps": 2**40}, ValueError, "substeps must be an integer within a C int's range"),
])
def test_a_bad_option_names_itself(change, error, words):
    with pytest.raises(error) as e:
        to_core(SimulationOptions().updated(**change))
    assert words in str(e.value)


def test_step_returns_every_step_stats_field(arch_vessel):
    sim = make_sim(arch_vessel)
    st = sim.step(40.0, 0.0)
    fields = [name for name, attr in vars(_core.StepStats).items() if isinstance(attr, property)]
    assert sorted(st) == sorted(fields) and len(fields) == 16
    assert st["newton_iterations"] > 0 and st["seconds_total"] > 0


def _soak_cases():
    """The recorded hard steps (tests/python/record_soak_cases.py): (case, snapshot state) params."""
    data = np.load(Path(__file__).parent / "data" / "soak_cases.npz")
    for case in json.loads(str(data["meta"])):
        prefix = case["name"] + "."
        state = {k[len(prefix):]: data[k] for k in data.files if k.startswith(prefix)}
        yield pytest.param(case, state, id=f"arch{case['arch_index']}")


# Every fallback off, at the iteration limit the cases were recorded with (within the default 80
# a few of them converge in one solve).
NO_FALLBACKS = {"max_bisections": 0, "snap_damping_rate": 0.0, "hold_when_stuck": False, "patient_iterations": 0,
                "max_iterations": 40}


def _soak_case_simulation(case, state, cache_dir):
    """sim(**options): a Simulation of the case's arch restored to its recorded state."""
    arch = AorticArch.generate(**case["params"])
    assert arch.geometry_id == case["geometry_id"]
    vessel = VesselMesh.from_lumen_mesh(arch.lumen_mesh(cache_dir=cache_dir))
    snap = _core.SimulationSnapshot.from_state(state)

    def sim(**options):
        s = Simulation(WireSpec.jtip_paper(), vessel, arch.insertion_point, arch.insertion_direction,
                       max_insertion_force=0.0, **options)
        s.restore(snap)
        return s
    return sim


@pytest.mark.parametrize("case,state", list(_soak_cases()))
def test_the_soaks_hard_steps_get_through(case, state, tmp_path_factory):
    """Steps of a wire pushed hard into a branch that failed in a soak run with every fallback of
    its day (recorded from bench/soak.py by tests/python/record_soak_cases.py). Each still fails
    without any fallback at the 40 iterations per solve it was recorded with; the defaults (80
    iterations, then the fallbacks) get it through, and the wire goes on."""
    sim = _soak_case_simulation(case, state, tmp_path_factory.mktemp("soak"))
    v, w = case["command"]
    with pytest.raises(SimulationError, match="failed"):
        sim(**NO_FALLBACKS).step(v, w)  # still a hard step (else re-record the cases)
    s = sim()
    stats = s.step(v, w)
    assert stats["bisections"] > 0 or stats["newton_iterations"] > NO_FALLBACKS["max_iterations"]
    assert np.isfinite(s.wire_positions()).all()
    s.step(v, w)  # and the wire goes on from there


def test_the_patient_try_gets_a_wound_up_wire_through(tmp_path_factory):
    """The recorded soak step of arch 742 (310 mm of wire in a type V arch, 156 contacts), at the
    40 iterations per solve it was recorded with: every fallback but the patient last try fails
    it; with the last try (the default) it passes. (At the default 80 it needs no last try.)"""
    case, state = next(p.values for p in _soak_cases() if p.values[0]["arch_index"] == 742)
    sim = _soak_case_simulation(case, state, tmp_path_factory.mktemp("soak"))
    v, w = case["command"]
    with pytest.raises(SimulationError, match="failed"):
        sim(patient_iterations=0, max_iterations=40).step(v, w)
    stats = sim(max_iterations=40).step(v, w)
    assert stats["patient_substeps"] >= 1
