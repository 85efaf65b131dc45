"""The rod bindings (endoarch.sim): validation figures through Python, solver agreement,
dynamics, threads, and clear errors for bad input. Figures: the validation cases of
docs/physics.md."""

import threading

import numpy as np
import pytest

from endoarch.sim import Rod, Section, SolverError, WireSpec

L = 0.1  # m


def cantilever(n=20, length=L):
    rod = Rod(WireSpec.straight_sample(length), n)
    rod.clamp(0)
    return rod


def test_sample_wire_stiffness_matches_reference():
    s = WireSpec.straight_sample(1.0).sections[0]
    assert s.bending_stiffness == pytest.approx(1.8479e-3, rel=1e-4)
    assert s.torsional_stiffness == pytest.approx(1.3894e-3, rel=1e-4)
    assert s.axial_stiffness == pytest.approx(3.733e4, rel=5e-4)


@pytest.mark.parametrize(
    "alpha, x, y, rot",
    [(0.25, 0.99588, 0.08275, 0.12429), (1.0, 0.9435668, 0.3017208, 0.4613519), (10.0, 0.4450044, 0.8106090, 1.4302855)],
)
def test_elastica_through_bindings(alpha, x, y, rot):
    rod = cantilever()
    ei = rod_ei = WireSpec.straight_sample(L).sections[0].bending_stiffness
    rod.set_force(20, [0.0, alpha * ei / L**2, 0.0])
    report = rod.solve_static(load_steps=int(np.ceil(alpha)))
    assert report.converged
    tip = rod.positions[-1] / L
    assert tip[0] == pytest.approx(x, rel=5e-3)
    assert tip[1] == pytest.approx(y, rel=5e-3)
    w, qx, qy, qz = rod.orientations[-1]
    assert 2 * np.arctan2(qz, w) == pytest.approx(rot, rel=5e-3)
    del rod_ei


def test_jtip_preset_rest_shape_and_zero_internal_force():
    # docs/paper.md's wire / validation case 12: arc radius 12.1 mm, 72 deg: tip length 15.205 mm,
    # lateral offset 8.361 mm, axial extent 11.508 mm; shaft 434.8 mm.
    spec = WireSpec.jtip_paper()
    assert spec.total_length == pytest.approx(0.45, abs=1e-5)
    shaft, tip = spec.sections
    assert tip.kind == "arc" and tip.length == pytest.approx(15.205e-3, abs=1e-6)
    rod = Rod(spec, 80)
    assert rod.positions[-1] * 1e3 == pytest.approx([434.8 + 11.508, 8.361, 0.0], abs=1e-3)
    forces = rod.internal_forces()
    assert np.abs(forces["force"]).max() < 1e-9 and np.abs(forces["moment"]).max() < 1e-12
    assert rod.elastic_energy < 1e-24


def test_torsion_and_rigid_base_rotation():
    rod = cantilever(20, 1.0)
    rod.set_moment(20, [1e-3, 0.0, 0.0])
    rod.solve_static()
    w, qx = rod.orientations[-1][:2]
    assert 2 * np.arctan2(qx, w) == pytest.approx(0.720, abs=1e-3)  # T L / GJ


def test_block_tridiagonal_and_cholmod_agree():
    tips = []
    for solver in ("block_tridiagonal", "cholmod"):
        rod = cantilever(40)
        rod.linear_solver = solver
        rod.set_force(40, [0.0, 0.3, 0.05])
        rod.solve_static(load_steps=2)
        tips.append(rod.positions)
    np.testing.assert_allclose(tips[0], tips[1], rtol=0, atol=1e-13)


def test_dynamics_settle_to_static_sag_under_gravity():
    rod = cantilever(10)
    rod.set_gravity([0.0, 0.0, -9.81])
    rod.damping_rate = 200.0
    for _ in range(200):
        rod.step(2e-3)
    sag = 4.0126e-3 * 9.81 * L**4 / (8 * 1.8479e-3)  # w L^4 / (8 EI)
    assert rod.positions[-1, 2] == pytest.approx(-sag, rel=0.01)
    assert rod.time == pytest.approx(0.4)


def test_steps_in_threads_match_sequential():
    def run(out, k):
        rod = cantilever(30)
        rod.set_force(30, [0.0, 0.05 * (k + 1), 0.0])
        for _ in range(20):
            rod.step(1e-3)
        out[k] = rod.positions

    seq, par = {}, {}
    for k in range(2):
        run(seq, k)
    threads = [threading.Thread(target=run, args=(par, k)) for k in range(2)]
    [t.start() for t in threads]
    [t.join() for t in threads]
    for k in range(2):
        np.testing.assert_array_equal(seq[k], par[k])  # deterministic, bitwise


def test_failed_solve_raises_and_restores_state():
    rod = cantilever(10)
    rod.set_force(10, [0.0, 1e3, 0.0])
    before = rod.positions.copy()
    with pytest.raises(SolverError, match="did not converge"):
        rod.solve_static(max_iterations=1)
    np.testing.assert_array_equal(rod.positions, before)
    report = rod.solve_static(max_iterations=1, check=False)
    assert not report.converged and "iteration limit" in report.status


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(length=-1.0, radius=1e-3, youngs_modulus=1e9), "length"),
        (dict(length=0.1, radius=-1e-3, youngs_modulus=1e9), "radius"),
        (dict(length=0.1, radius=1e-3, youngs_modulus=float("nan")), "youngs_modulus"),
        (dict(length=0.1, radius=1e-3, youngs_modulus=1e9, poisson_ratio=0.7), "poisson_ratio"),
        (dict(kind="arc", length=0.1, radius=1e-3, youngs_modulus=1e9), "arc_radius"),
        (dict(kind="helix", length=0.1, radius=1e-3, youngs_modulus=1e9), "kind"),
    ],
)
def test_bad_sections_raise_value_error_naming_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Section(**kwargs)


def test_bad_rod_input_raises_clear_errors():
    rod = cantilever(10)
    with pytest.raises(IndexError, match="node index 11 out of range"):
        rod.set_force(11, [0.0, 0.0, 0.0])
    with pytest.raises(IndexError, match="out of range"):
        rod.clamp(-1)
    with pytest.raises(ValueError, match="force must be finite"):
        rod.set_force(3, [np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"force must have shape \(3,\), got \(2,\)"):
        rod.set_force(3, [0.0, 1.0])
    with pytest.raises(ValueError, match="positions must have shape"):
        rod.set_state(np.zeros((5, 3)), rod.orientations)
    with pytest.raises(ValueError, match="unit quaternion"):
        rod.set_state(rod.positions, np.zeros((11, 4)))
    with pytest.raises(ValueError, match="gravity must be finite"):
        rod.set_gravity([0.0, np.inf, 0.0])
    with pytest.raises(ValueError, match="dt must be"):
        rod.step(-1.0)
    with pytest.raises(ValueError, match="load_steps"):
        rod.solve_static(load_steps=0)
    with pytest.raises(ValueError, match="linear_solver"):
        rod.linear_solver = "lu"
    with pytest.raises(ValueError, match="num_elements"):
        Rod(WireSpec.jtip_paper(), 1)
    with pytest.raises(ValueError, match="sections must not be empty"):
        WireSpec([])


def test_rod_from_rest_shape_arc_is_stress_free():
    radius, angle, n = 0.02, np.pi / 2, 16
    t = np.linspace(0.0, angle, n + 1)
    pos = np.stack([radius * np.sin(t), radius * (1 - np.cos(t)), np.zeros_like(t)], axis=1)
    quat = np.stack([np.cos(t / 2), 0 * t, 0 * t, np.sin(t / 2)], axis=1)
    material = Section(length=1.0, radius=0.445e-3, youngs_modulus=60e9)
    rod = Rod.from_rest_shape(pos, quat, material)
    assert rod.total_length == pytest.approx(radius * angle, rel=1e-12)
    rod.clamp(0)
    rod.solve_static()
    np.testing.assert_allclose(rod.positions, pos, atol=1e-14)
