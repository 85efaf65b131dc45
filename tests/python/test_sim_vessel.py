"""endoarch.sim.vessel and the bound core types: mm -> m boundary, exact queries, the SDF.

Shapes: a generated type-I arch (meshed into a temporary cache), a trimesh capsule and torus
(analytic distances known). Sign oracles: the analytic shapes, a numpy winding number (trimesh's
``contains`` needs rtree, not installed), and the arch's centerlines.
"""

from __future__ import annotations

import gc

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")

from endoarch import _core  # noqa: E402
from endoarch.sim.vessel import MM, VesselMesh  # noqa: E402


# ----------------------------------------------------------------------------- helpers
def winding_number(vertices, faces, points):
    """Generalised winding number (1 inside, 0 outside) by summed solid angles (Van Oosterom
    and Strackee); independent of the C++ pseudo-normal sign test."""
    tri = vertices[faces]  # (F, 3, 3)
    out = np.empty(len(points))
    for i, p in enumerate(points):
        a, b, c = (tri[:, k] - p for k in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
        num = np.einsum("ij,ij->i", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", b, c) * la
               + np.einsum("ij,ij->i", c, a) * lb)
        out[i] = np.sum(2.0 * np.arctan2(num, den)) / (4.0 * np.pi)
    return out


def capsule_sdf(p, radius, half_length):  # mm, > 0 inside, axis z, centred
    z = np.clip(p[:, 2], -half_length, half_length)
    return radius - np.linalg.norm(p - np.stack([0 * z, 0 * z, z], axis=1), axis=1)


def torus_sdf(p, major, minor):  # mm, > 0 inside, axis z
    rho = np.hypot(p[:, 0], p[:, 1])
    return minor - np.hypot(rho - major, p[:, 2])


def band_points(mesh_mm_vertices, faces, rng, n, lo_mm, hi_mm):
    """Points offset from random wall points along the inward face normal by U(lo, hi) mm."""
    f = rng.integers(len(faces), size=n)
    w = rng.dirichlet([1.0, 1.0, 1.0], size=n)
    tri = mesh_mm_vertices[faces[f]]
    p = np.einsum("ij,ijk->ik", w, tri)
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    return p - rng.uniform(lo_mm, hi_mm, size=n)[:, None] * nrm  # outward faces: inside is -n


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def arch(tmp_path_factory):
    from endoarch.anatomy import AorticArch
    a = AorticArch.generate("I", 0)
    lumen = a.lumen_mesh(cache_dir=tmp_path_factory.mktemp("mesh_cache"))
    return a, lumen


@pytest.fixture(scope="module")
def arch_vessel(arch):
    return VesselMesh.from_lumen_mesh(arch[1])


@pytest.fixture(scope="module")
def arch_sdf(arch_vessel):
    return arch_vessel.distance_field()  # defaults: 0.25 mm, 2 mm inside, 1 mm outside


@pytest.fixture(scope="module")
def capsule():
    tm = trimesh.creation.capsule(height=10.0, radius=3.0, count=[48, 48])  # mm, z in [-8, 8]
    return tm, VesselMesh.from_mm(tm.vertices, tm.faces)


@pytest.fixture(scope="module")
def torus():
    tm = trimesh.creation.torus(major_radius=8.0, minor_radius=2.5, major_sections=96, minor_sections=32)
    return tm, VesselMesh.from_mm(tm.vertices, tm.faces)


# ----------------------------------------------------------------------------- arch
def test_arch_mesh_is_valid_and_in_metres(arch, arch_vessel):
    _, lumen = arch
    assert arch_vessel.num_faces == len(lumen.faces) > 10_000
    lo, hi = arch_vessel.core.bounds
    np.testing.assert_allclose(lo, lumen.vertices.min(axis=0) * MM, rtol=0, atol=1e-12)
    np.testing.assert_allclose(hi, lumen.vertices.max(axis=0) * MM, rtol=0, atol=1e-12)
    np.testing.assert_allclose(arch_vessel.bounds_mm[1], lumen.vertices.max(axis=0), atol=1e-9)
    assert arch_vessel.volume_mm3 == pytest.approx(abs(trimesh.Trimesh(lumen.vertices, lumen.faces,
                                                                        process=False).volume), rel=1e-9)
    assert not arch_vessel.core.orientation_flipped  # the meshing winds outward


def test_arch_sdf_matches_exact_in_band(arch, arch_sdf):
    _, lumen = arch
    rng = np.random.default_rng(1)
    q = band_points(lumen.vertices, lumen.faces, rng, 5000, -0.95, 1.95) * MM
    exact, g_exact, exact_band = arch_sdf.sample_exact(q)
    assert exact_band.all()
    value, grad, in_band = arch_sdf.sample(q)
    keep = (exact < arch_sdf.band) & (exact > -arch_sdf.band_outside)
    assert keep.mean() > 0.95
    assert in_band[keep].all()  # every point of the band is covered
    err = np.abs(value - exact)[keep] / MM
    gerr = np.linalg.norm(grad - g_exact, axis=1)[keep]
    # Stated tolerances (h = 0.25 mm): value error below 0.1 mm everywhere (0.4 h; the largest
    # errors sit at the junction creases, where the field has a kink) and below 0.02 mm for 99 %
    # of the points; gradient within 0.15 of the exact unit normal for 99 %, median below 0.03.
    assert err.max() < 0.1
    assert np.percentile(err, 99) < 0.02
    assert np.percentile(gerr, 99) < 0.15
    assert np.median(gerr) < 0.03
    # Sign agrees wherever the point is more than one cell diagonal from the wall.
    far = np.abs(exact[keep]) > np.sqrt(3) * arch_sdf.spacing
    assert np.array_equal(value[keep][far] > 0, exact[keep][far] > 0)


def test_arch_centerlines_inside_at_local_radius(arch, arch_vessel, arch_sdf):
    a, _ = arch
    checked = branches_checked = 0
    for name, b in a.branches.items():
        pts = b.centerline
        phi, _ = arch_vessel.signed_distance_mm(pts)
        assert (phi > 0).all(), name  # every centerline point is inside the lumen
        assert arch_vessel.contains_mm(pts).all(), name
        value, _, in_band = arch_sdf.sample(pts * MM)
        assert (value > 0).all(), name  # the field agrees on the sign (in band or far inside)
        # Away from bifurcations -- no other branch's lumen within the own radius + 2 mm --
        # the wall is the branch's own tube: phi = r within 0.1 mm (the mesh lies ~0.03 mm
        # inside the nominal radius: marching cubes at 0.7 mm voxels and decimation).
        clear = np.ones(len(pts), dtype=bool)
        for other, o in a.branches.items():
            if other == name:
                continue
            gap = np.min(np.linalg.norm(pts[:, None] - o.centerline[None], axis=2) - o.radii[None], axis=1)
            clear &= gap > b.radii + 2.0
        np.testing.assert_allclose(phi[clear], b.radii[clear], atol=0.1, err_msg=name)
        checked += clear.sum()
        branches_checked += clear.any()
    assert checked > 200 and branches_checked >= 5  # the short bct is all junction


def test_arch_sdf_stats(arch, arch_sdf):
    arch_sdf.sample(arch[1].vertices[:50] * MM)  # wall points: their bricks get built
    st = arch_sdf.stats
    assert st["lazy"] and arch_sdf.lazy
    assert 0 < st["bricks_allocated"] <= st["bricks_band"] < st["bricks_total"]
    assert st["nodes_exact"] > 0 and st["memory_bytes"] > 0 and st["build_seconds"] > 0
    assert arch_sdf.spacing == pytest.approx(0.25 * MM)
    assert arch_sdf.band == pytest.approx(2.0 * MM) and arch_sdf.band_outside == pytest.approx(1.0 * MM)
    assert len(arch_sdf.origin) == 3 and all(n > 1 for n in arch_sdf.node_counts)


# ----------------------------------------------------------------------------- analytic shapes
@pytest.mark.parametrize("shape", ["capsule", "torus"])
def test_analytic_shapes_exact_and_field(shape, capsule, torus):
    tm, vessel = {"capsule": capsule, "torus": torus}[shape]
    analytic = (lambda p: capsule_sdf(p, 3.0, 5.0)) if shape == "capsule" else (lambda p: torus_sdf(p, 8.0, 2.5))
    sdf = vessel.distance_field(spacing_mm=0.2, band_mm=1.5, band_outside_mm=0.75)
    rng = np.random.default_rng(2)
    lo, hi = tm.bounds
    p = rng.uniform(lo - 1.0, hi + 1.0, size=(3000, 3))
    exact_mm, _ = vessel.signed_distance_mm(p)
    # Facets lie within the chord gap of the analytic surface: a few hundredths of a mm here.
    gap = 0.03 if shape == "capsule" else 0.05
    assert np.max(np.abs(exact_mm - analytic(p))) < gap
    # Signs against an independent winding number, away from the wall.
    sub = p[:400]
    wn = winding_number(np.asarray(tm.vertices), np.asarray(tm.faces), sub)
    assert np.all(np.isclose(wn, 0.0, atol=1e-6) | np.isclose(wn, 1.0, atol=1e-6))
    clear = np.abs(analytic(sub)) > gap
    assert np.array_equal((wn > 0.5)[clear], vessel.contains_mm(sub)[clear])
    assert np.array_equal((wn > 0.5)[clear], (exact_mm[:400] > 0)[clear])
    # Field vs exact in the band: value within 0.01 mm (5 % of h) on these smooth shapes.
    value, _, in_band = sdf.sample(p * MM)
    keep = (exact_mm < 1.5) & (exact_mm > -0.75)
    assert keep.sum() > 300 and in_band[keep].all()
    assert np.max(np.abs(value[keep] / MM - exact_mm[keep])) < 0.01
    far = ~in_band
    assert np.all((exact_mm[far] >= 1.5) | (exact_mm[far] <= -0.75))
    assert np.array_equal(value[far] > 0, exact_mm[far] > 0)
    np.testing.assert_array_equal(np.abs(value[far]), _core.VesselSdf.FAR_VALUE)


def test_single_point_and_vector_forms(capsule):
    _, vessel = capsule
    core = vessel.core
    d, q, f = core.closest(np.array([0.0, 0.0, 0.0]))
    assert d == pytest.approx(3.0 * MM, rel=1e-2) and q.shape == (3,) and isinstance(f, int)
    v, g = core.signed_distance([0.0, 0.0, 0.0])
    assert v > 0 and g.shape == (3,)
    assert core.contains([0.0, 0.0, 0.0]) is True and core.contains([0.0, 0.0, 1.0]) is False
    pts = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0085], [0.0029, 0.0, 0.0]])
    dists, points, faces = core.closest(pts)
    assert dists.shape == (3,) and points.shape == (3, 3) and faces.shape == (3,)
    sdf = vessel.distance_field()
    assert sdf is vessel.distance_field()  # built once per option set
    val, grad, band = sdf.sample(pts)
    assert val.shape == (3,) and grad.shape == (3, 3) and band.dtype == bool
    assert sdf.sample(pts[2])[2] is True
    assert sdf.sample_exact(pts)[2].all()
    # Not-a-number probes are "far outside" on the fast path (never a crash), refused on the exact one.
    v_nan, g_nan, b_nan = sdf.sample([np.nan, 0.0, 0.0])
    assert v_nan == -_core.VesselSdf.FAR_VALUE and not b_nan and not g_nan.any()
    with pytest.raises(ValueError, match="finite"):
        sdf.sample_exact([np.nan, 0.0, 0.0])


def test_sdf_keeps_its_mesh_alive(capsule):
    tm, _ = capsule
    sdf = VesselMesh.from_mm(tm.vertices, tm.faces).distance_field(spacing_mm=0.5)
    gc.collect()  # the wrapper and its core mesh have no Python reference left but the SDF's
    assert sdf.mesh.num_faces == len(tm.faces)
    v, _, _ = sdf.sample_exact([0.0, 0.0, 0.0])
    assert v == pytest.approx(3.0 * MM, rel=1e-2)


# ----------------------------------------------------------------------------- files
@pytest.mark.parametrize("suffix", [".stl", ".obj", ".ply", ".vtk", ".vtp"])
def test_from_file(tmp_path, capsule, suffix):
    tm, vessel = capsule
    path = tmp_path / f"capsule{suffix}"
    if suffix == ".vtk":
        import meshio
        meshio.write(str(path), meshio.Mesh(np.asarray(tm.vertices) / 10.0, [("triangle", np.asarray(tm.faces))]))
        loaded = VesselMesh.from_file(path, scale=10.0)  # the file is in cm
    elif suffix == ".vtp":
        from endoarch.vtp import PolyData, write_vtp
        write_vtp(path, PolyData(np.asarray(tm.vertices), polys=list(np.asarray(tm.faces))))
        loaded = VesselMesh.from_file(path)
    else:
        tm.export(str(path))
        loaded = VesselMesh.from_file(path)
    assert loaded.num_faces == vessel.num_faces
    assert loaded.volume_mm3 == pytest.approx(vessel.volume_mm3, rel=1e-5)


def test_from_file_rejects(tmp_path):
    with pytest.raises(ValueError, match="unsupported"):
        VesselMesh.from_file(tmp_path / "x.step")
    with pytest.raises(FileNotFoundError):
        VesselMesh.from_file(tmp_path / "missing.stl")


# ----------------------------------------------------------------------------- bad input
def test_bad_meshes_raise_value_error():
    box = trimesh.creation.box(extents=[2.0, 3.0, 4.0])
    v, f = np.asarray(box.vertices), np.asarray(box.faces)
    VesselMesh.from_mm(v, f)  # the intact box is fine
    with pytest.raises(ValueError, match="not watertight"):
        VesselMesh.from_mm(v, f[1:])
    bad = v.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        VesselMesh.from_mm(bad, f)
    with pytest.raises(ValueError, match="out of range"):
        VesselMesh.from_mm(v, np.where(f == 0, 99, f))
    with pytest.raises(ValueError, match=r"vertices must have shape \(V, 3\)"):
        VesselMesh.from_mm(v[:, :2], f)
    with pytest.raises(ValueError, match=r"faces must have shape \(F, 3\)"):
        VesselMesh.from_mm(v, np.hstack([f, f[:, :1]]))
    with pytest.raises(ValueError, match="integer"):
        VesselMesh.from_mm(v, f.astype(float))
    with pytest.raises(ValueError, match="vertices must have shape"):
        _core.VesselMesh(v.ravel(), f)
    with pytest.raises(TypeError):
        VesselMesh.from_lumen_mesh(object())


def test_bad_queries_and_options(capsule):
    _, vessel = capsule
    with pytest.raises(ValueError, match=r"points must have shape \(3,\) or \(N, 3\)"):
        vessel.core.signed_distance(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="points must have shape"):
        vessel.core.closest(np.zeros(4))
    with pytest.raises(ValueError, match="spacing_mm"):
        vessel.distance_field(spacing_mm=0.0)
    with pytest.raises(ValueError, match="band_outside"):
        _core.VesselSdf(vessel.core, band_outside=-1.0)
    with pytest.raises(ValueError, match="spacing"):
        _core.VesselSdf(vessel.core, spacing=float("nan"))
    with pytest.raises(ValueError, match="grid too large"):
        _core.VesselSdf(vessel.core, spacing=1e-9)


# ----------------------------------------------------------------------------- lazy field
def points_off_the_wall(lumen, n, lo_mm, hi_mm, rng):
    """n random wall points moved by U(lo, hi) mm along the outward face normal (metres)."""
    v, f = lumen.vertices, lumen.faces
    tri = v[f[rng.integers(len(f), size=n)]]
    p = np.einsum("ij,ijk->ik", rng.dirichlet([1.0, 1.0, 1.0], size=n), tri)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    return (p + rng.uniform(lo_mm, hi_mm, size=n)[:, None] * normal) * MM


def test_lazy_field_equals_eager_on_an_arch(arch, arch_vessel):
    """The default (lazy) field against the eager build of the same mesh: bit for bit at points
    around the wall, and holding only the blocks read."""
    lazy = VesselMesh.from_lumen_mesh(arch[1]).distance_field()
    eager = arch_vessel.distance_field(lazy=False)
    assert lazy.lazy and not eager.lazy
    assert lazy.stats["bricks_allocated"] == 0
    pts = points_off_the_wall(arch[1], 30_000, -3.0, 1.5, np.random.default_rng(3))
    (vl, gl, bl), (ve, ge, be) = lazy.sample(pts), eager.sample(pts)
    assert np.array_equal(bl, be) and np.array_equal(vl, ve) and np.array_equal(gl, ge)
    st = lazy.stats
    assert 0 < st["bricks_allocated"] < st["bricks_band"]
    assert st["bricks_allocated"] < st["blocks_built"] <= 8 * st["bricks_allocated"]
    assert st["memory_bytes"] < eager.stats["memory_bytes"]


def test_simulations_sharing_a_lazy_field_in_threads(arch):
    """Two simulations on one vessel step in two threads (step releases the GIL) while the
    field's bricks are built on first read: each repeats, bit for bit, its run on an eager field."""
    from concurrent.futures import ThreadPoolExecutor

    from endoarch.sim import Simulation, WireSpec

    a = arch[0]

    def run(vessel, seed):
        sim = Simulation(WireSpec.jtip_paper(), vessel, a.insertion_point, a.insertion_direction)
        rng = np.random.default_rng(seed)
        for _ in range(40):
            sim.step(40.0 * rng.uniform(0.5, 1.0), 3.14 * rng.uniform(-1, 1))
        return sim.wire_positions()

    shared = VesselMesh.from_lumen_mesh(a.lumen_mesh())
    with ThreadPoolExecutor(2) as pool:
        lazy_runs = list(pool.map(lambda s: run(shared, s), (1, 2)))
    eager_vessel = _EagerVessel(VesselMesh.from_lumen_mesh(a.lumen_mesh()))
    for seed, got in zip((1, 2), lazy_runs):
        np.testing.assert_array_equal(got, run(eager_vessel, seed))
    assert shared.distance_field().stats["bricks_allocated"] > 0


class _EagerVessel(VesselMesh):
    """A VesselMesh whose default distance field is the eager build."""

    def __init__(self, vessel):
        super().__init__(vessel.core)

    def distance_field(self, *args, **kwargs):
        kwargs["lazy"] = False
        return super().distance_field(*args, **kwargs)


def test_tree_exact_query_matches_fcl_outside_the_arch(arch, arch_sdf):
    """The contact's query beyond the band (the field's own triangle tree) against the exact FCL
    path, at points 0.5-6 mm outside the wall, where nothing else answers."""
    pts = points_off_the_wall(arch[1], 20_000, 0.5, 6.0, np.random.default_rng(8))
    (vt, gt, bt), (vf, gf, bf) = arch_sdf.sample_tree(pts), arch_sdf.sample_exact(pts)
    assert bt.all() and bf.all() and (vt < 0).mean() > 0.95  # a few land inside a neighbouring branch
    np.testing.assert_allclose(vt, vf, rtol=0, atol=1e-15)
    np.testing.assert_allclose(gt, gf, rtol=0, atol=1e-12)


def test_simulation_builds_the_field_it_is_asked_for(arch):
    from endoarch.sim import Simulation, WireSpec

    a = arch[0]
    for lazy in (True, False):
        sim = Simulation(WireSpec.jtip_paper(), VesselMesh.from_lumen_mesh(arch[1]), a.insertion_point,
                         a.insertion_direction, lazy_field=lazy)
        (field,) = sim.vessel._fields.values()  # the one field this simulation uses
        assert field.lazy is lazy
    with pytest.raises(TypeError, match="lazy must be a bool"):
        Simulation(WireSpec.jtip_paper(), VesselMesh.from_lumen_mesh(arch[1]), a.insertion_point,
                   a.insertion_direction, lazy_field="yes")
