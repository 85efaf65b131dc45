"""A simulation's snapshot is its whole state: restored into another Simulation built from the
same wire, vessel and options, whatever that one ran before, and after a pickle round trip or in
another process, the steps that follow repeat bit for bit. Its pickled form is checked on load."""

import copy
import multiprocessing
import pickle

import numpy as np
import pytest

from endoarch import _core
from endoarch.anatomy import AorticArch
from endoarch.sim import Simulation, VesselMesh, WireSpec

COMMANDS = [(30.0, -3.0), (30.0, 3.0), (-10.0, 2.0), (40.0, -1.0), (25.0, 0.5), (40.0, 3.1)]


def _vessel(cache_dir):
    arch = AorticArch.generate("I", 1)
    return arch, VesselMesh.from_lumen_mesh(arch.lumen_mesh(cache_dir=cache_dir))


def _sim(arch, vessel):
    return Simulation(WireSpec.jtip_paper(), vessel, arch.insertion_point, arch.insertion_direction)


def _continue(sim):
    out = []
    for v, w in COMMANDS:
        sim.step(v, w)
        out.append((sim.wire_positions().copy(), sim.contacts()["normal_force"].copy()))
    return out


def _assert_same(a, b):
    assert len(a) == len(b)
    for (xa, fa), (xb, fb) in zip(a, b):
        np.testing.assert_array_equal(xa, xb)
        np.testing.assert_array_equal(fa, fb)


@pytest.fixture(scope="module")
def arch_vessel(tmp_path_factory):
    cache = tmp_path_factory.mktemp("meshes")
    return (*_vessel(cache), cache)


@pytest.fixture(scope="module")
def pushed(arch_vessel):
    """A wire pushed and twisted into the arch, in contact with the wall: (snapshot, what follows)."""
    arch, vessel, _ = arch_vessel
    sim = _sim(arch, vessel)
    for k in range(25):
        sim.step(40.0, 1.5 if k % 3 else -2.0)
    snap = sim.snapshot()
    after = _continue(sim)
    assert any(len(f) for _, f in after)  # contacts are part of the state that must come back
    return snap, after


def test_a_snapshot_restores_into_another_simulation_with_another_history(arch_vessel, pushed):
    arch, vessel, _ = arch_vessel
    snap, after = pushed
    other = _sim(arch, vessel)
    for k in range(40):  # a different past: deeper, other twists, a pull back
        other.step(40.0 if k < 30 else -20.0, -3.0 if k % 2 else 2.5)
    other.restore(snap)
    assert other.inserted_length == pytest.approx(snap.inserted_length * 1e3)
    _assert_same(_continue(other), after)


def test_a_pickled_snapshot_and_a_copy_restore_exactly(arch_vessel, pushed):
    arch, vessel, _ = arch_vessel
    snap, after = pushed
    for clone in (pickle.loads(pickle.dumps(snap)), copy.deepcopy(snap), copy.copy(snap)):
        assert isinstance(clone, _core.SimulationSnapshot) and clone is not snap
        sim = _sim(arch, vessel)
        sim.restore(clone)
        _assert_same(_continue(sim), after)
    state = snap.state()
    assert state["rod_position"].shape == (snap.num_nodes, 3) and state["rod_orientation"].shape == (snap.num_nodes, 4)
    np.testing.assert_allclose(np.linalg.norm(state["rod_orientation"], axis=1), 1.0, atol=1e-12)
    assert state["contact_values"].shape[0] == state["contact_flags"].shape[0] > 0


def _steps_in_child(cache_dir, payload, queue):
    arch, vessel = _vessel(cache_dir)
    sim = _sim(arch, vessel)
    sim.restore(pickle.loads(payload))
    queue.put(_continue(sim))


def test_a_pickled_snapshot_steps_the_same_in_another_process(arch_vessel, pushed):
    _, _, cache = arch_vessel
    snap, after = pushed
    ctx = multiprocessing.get_context("spawn")  # a fresh interpreter: nothing shared but the pickle
    queue = ctx.Queue()
    proc = ctx.Process(target=_steps_in_child, args=(cache, pickle.dumps(snap), queue))
    proc.start()
    try:
        got = queue.get(timeout=300)
    finally:
        proc.join(timeout=60)
    assert proc.exitcode == 0
    _assert_same(got, after)


def test_a_bad_snapshot_state_is_refused_naming_the_entry(pushed):
    snap, _ = pushed
    good = snap.state()

    def changed(**kw):
        d = dict(good)
        for k, v in kw.items():
            if v is None:
                del d[k]
            else:
                d[k] = v
        return d

    nan_pos = good["rod_position"].copy()
    nan_pos[3, 1] = np.nan
    bad_quat = good["rod_orientation"].copy()
    bad_quat[2] *= 1.5
    bad_flags = good["contact_flags"].copy()
    bad_flags[0, 0] = 0.5
    cases = [
        (changed(format=2), "format 2"),
        (changed(rod_velocity=None), "missing 'rod_velocity'"),
        (changed(rod_position=nan_pos), "'rod_position' must be finite"),
        (changed(rod_velocity=good["rod_velocity"][:-1]), r"'rod_velocity' must have shape \(%d, 3\)" % snap.num_nodes),
        (changed(rod_orientation=bad_quat), "row 2 is not a unit quaternion"),
        (changed(contact_values=good["contact_values"][:, :5]), "'contact_values' must have shape"),
        (changed(contact_flags=bad_flags), "must be 0 or 1"),
        (changed(inserted_length=float("inf")), "'inserted_length' must be finite"),
    ]
    for state, match in cases:
        with pytest.raises(ValueError, match=match):
            _core.SimulationSnapshot.from_state(state)
    for key in ("rod_time", "format"):
        with pytest.raises(TypeError, match=f"'{key}' must be a number"):
            _core.SimulationSnapshot.from_state(changed(**{key: "x"}))
    with pytest.raises(TypeError, match="real numbers"):
        _core.SimulationSnapshot.from_state(changed(rod_time=0.0, rod_position=good["rod_position"].astype(complex)))
    restored = _core.SimulationSnapshot.from_state(good)
    assert restored.inserted_length == snap.inserted_length and restored.rotation == snap.rotation


def test_a_snapshot_of_another_wire_is_refused_after_a_pickle(arch_vessel, pushed):
    arch, vessel, _ = arch_vessel
    snap, _ = pushed
    other = Simulation(WireSpec.straight_sample(0.3), None, [0, 0, 0], [0, 0, 1])
    with pytest.raises(ValueError, match="snapshot"):
        other.restore(pickle.loads(pickle.dumps(snap)))
