"""Lumen mesh: closed, manifold, outward, one body without inner walls, wall at the
nominal radius, cached on disk."""

import time

import numpy as np
import pytest

from endoarch.anatomy import AorticArch
from endoarch.anatomy import meshing

trimesh = pytest.importorskip("trimesh")

CASES = [("I", 3, 1.0, 1.0, 0.75), ("IV", 7, 1.0, 1.0, 0.75), ("VI", 5, 1.3, 0.7, 0.75),
         ("Vb", 2, 0.7, 1.3, 1.0)]


@pytest.fixture(scope="module")
def meshes(tmp_path_factory):
    cache = tmp_path_factory.mktemp("mesh_cache")
    out = []
    for t, seed, w, h, d in CASES:
        arch = AorticArch.generate(t, seed, w, h, d)
        t0 = time.perf_counter()
        mesh = arch.lumen_mesh(cache_dir=cache)
        out.append((arch, mesh, time.perf_counter() - t0))
    print("mesh seconds per arch:", [round(x[2], 2) for x in out])
    return out


def winding_numbers(mesh, points, chunk=200):
    """Generalised winding number of a closed triangle mesh at each point (1 inside, 0
    outside), from the solid angles of the faces (Van Oosterom and Strackee)."""
    tri = mesh.vertices[mesh.faces]
    out = []
    for i in range(0, len(points), chunk):
        r = tri[None, :, :, :] - points[i:i + chunk, None, None, :]
        n = np.linalg.norm(r, axis=3)
        a, b, c = r[:, :, 0], r[:, :, 1], r[:, :, 2]
        det = np.einsum("pfi,pfi->pf", a, np.cross(b, c))
        na, nb, nc = n[:, :, 0], n[:, :, 1], n[:, :, 2]
        den = (na * nb * nc + np.einsum("pfi,pfi->pf", a, b) * nc
               + np.einsum("pfi,pfi->pf", b, c) * na + np.einsum("pfi,pfi->pf", c, a) * nb)
        out.append(2 * np.arctan2(det, den).sum(axis=1) / (4 * np.pi))
    return np.concatenate(out)


K = 32


def sphere_union_distance(points, arch):
    """Signed distance to the union of centerline spheres (the nominal wall), mm. Per
    branch the minimising sphere is searched among the K nearest centres; K = 32 spans
    over +-16 points (+-16 mm on a branch), beyond which a sphere could only win if the
    radius grew faster than the distance (checked against brute force once: K = 8 was not
    enough where a strongly curved branch brings far points close, K = 16 already was)."""
    from scipy.spatial import cKDTree
    out = np.full(len(points), np.inf)
    for b in arch.branches.values():
        k = min(K, len(b.centerline))
        d, i = cKDTree(b.centerline).query(points, k=k)
        out = np.minimum(out, (d - b.radii[i]).min(axis=1))
    return out


def distance_beyond_junctions(points, arch):
    """Distance of each point from the junction spheres (parent point and radius at every
    branch origin); <= 0 inside one."""
    junctions = [(arch[b.parent].centerline[b.origin], arch[b.parent].radii[b.origin])
                 for b in arch.branches.values() if b.parent]
    return np.min([np.linalg.norm(points - p, axis=1) - r for p, r in junctions], axis=0)


def test_mesh_is_closed_manifold_and_outward(meshes):
    for arch, mesh, _ in meshes:
        assert mesh.vertices.dtype == np.float64 and mesh.vertices.shape[1] == 3
        assert mesh.faces.dtype in (np.int32, np.int64) and mesh.faces.shape[1] == 3
        tm = mesh.to_trimesh()
        assert tm.is_watertight and tm.is_winding_consistent, arch.geometry_id
        assert meshing.is_closed_and_oriented(mesh.faces)
        assert tm.volume > 0  # outward normals
        assert tm.body_count == 1  # one lumen: the branches are merged
        assert tm.euler_number == 2  # a tree of tubes is a topological sphere
        assert len(mesh.faces) <= meshing.DEFAULT_TRIANGLE_BUDGET * 1.01


def test_every_centerline_point_is_inside_once(meshes, tmp_path):
    """Winding number 1 (not 0: outside, not 2: an inner wall) at every centerline point:
    all points against a 10k-triangle mesh, a sample against the full contact meshes."""
    rng = np.random.default_rng(0)
    for k, (arch, mesh, _) in enumerate(meshes):
        pts = np.concatenate([b.centerline for b in arch.branches.values()])
        if k == 0:
            small = arch.lumen_mesh(triangle_budget=10_000, cache_dir=tmp_path)
            np.testing.assert_allclose(winding_numbers(small, pts), 1.0, atol=1e-6)
        sample = pts[rng.choice(len(pts), 40, replace=False)]
        np.testing.assert_allclose(winding_numbers(mesh, sample), 1.0, atol=1e-6)


def test_points_outside_the_wall_are_outside(meshes):
    arch, mesh, _ = meshes[0]
    b = arch["lcca"]
    i = len(b.centerline) // 2
    t = b.centerline[i + 1] - b.centerline[i - 1]
    n = np.cross(t, [1.0, 0, 0])
    n /= np.linalg.norm(n)
    w = winding_numbers(mesh, np.array([b.centerline[i] + (b.radii[i] + 1.0) * n,
                                        b.centerline[i] + (b.radii[i] - 1.0) * n]))
    np.testing.assert_allclose(w, [0.0, 1.0], atol=1e-6)


def test_wall_lies_at_the_nominal_radius(meshes):
    """Away from bifurcations (beyond 2 mm from the junction spheres) every vertex and face
    centre lies within 0.5 mm of the nominal wall; at the junctions the fillet adds at most
    blend / 4 = 0.25 mm, so 0.75 mm bounds the whole mesh."""
    for arch, mesh, _ in meshes:
        centres = mesh.vertices[mesh.faces].mean(axis=1)
        pts = np.concatenate([mesh.vertices, centres])
        err = sphere_union_distance(pts, arch)
        away = distance_beyond_junctions(pts, arch) > 2.0
        assert away.mean() > 0.8
        assert np.abs(err[away]).max() < 0.5, (arch.geometry_id, np.abs(err[away]).max())
        assert np.abs(err).max() < 0.75, arch.geometry_id
        assert abs(err[away].mean()) < 0.1  # no systematic shrinking or swelling


@pytest.mark.parametrize("arch_type, seed, blend", [("I", 0, 1.0), ("IV", 7, 1.0), ("VI", 3, 0.0)])
def test_field_kernel_matches_numpy_reference_bit_for_bit(arch_type, seed, blend):
    """The C++ field kernel repeats the numpy reference's float32 operations, so the meshes
    (and their disk cache) do not depend on which computed the field."""
    arch = AorticArch.generate(arch_type, seed, width_scale=1.2, height_scale=0.8)
    branches = list(arch.branches.values())
    centers = np.concatenate([b.centerline for b in branches])
    radii = np.concatenate([b.radii for b in branches])
    voxel = np.array([0.7, 0.8, 0.9])
    lo = (centers - radii[:, None]).min(axis=0) - 5 * voxel
    hi = (centers + radii[:, None]).max(axis=0) + 5 * voxel
    shape = tuple(int(n) for n in np.ceil((hi - lo) / voxel).astype(int) + 1)
    fast = meshing._distance_field(branches, voxel, lo, shape, blend)
    ref = meshing._distance_field_reference(branches, voxel, lo, shape, blend)
    assert fast.dtype == np.float32 and fast.shape == shape
    assert np.array_equal(fast, ref)
    assert (fast > 0).sum() > 1000 and fast.max() == pytest.approx(3.0)


def test_build_lumen_mesh_reports_stage_timings():
    arch = AorticArch.generate("I", 2)
    timings = {}
    mesh = meshing.build_lumen_mesh(arch.branches.values(), triangle_budget=8000, timings=timings)
    assert set(timings) == {"field_s", "marching_cubes_s", "decimation_s"}
    assert all(v >= 0 for v in timings.values()) and mesh.n_faces <= 8000 * 2.5


def test_disk_cache_is_reused(tmp_path, monkeypatch):
    arch = AorticArch.generate("VII", 1, diameter_scale=0.75)
    first = arch.lumen_mesh(triangle_budget=8000, cache_dir=tmp_path)
    assert len(list(tmp_path.glob("*.npz"))) == 1

    def fail(*a, **k):
        raise AssertionError("the cache should have been used")

    monkeypatch.setattr(meshing, "build_lumen_mesh", fail)
    again = AorticArch.generate("VII", 1, diameter_scale=0.75)  # same parameters
    cached = again.lumen_mesh(triangle_budget=8000, cache_dir=tmp_path)
    np.testing.assert_array_equal(cached.vertices, first.vertices)
    np.testing.assert_array_equal(cached.faces, first.faces)
    other = AorticArch.generate("VII", 1, diameter_scale=0.8)
    with pytest.raises(AssertionError, match="cache"):
        other.lumen_mesh(triangle_budget=8000, cache_dir=tmp_path)


def test_cache_dir_from_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("ENDOARCH_CACHE_DIR", str(tmp_path))
    assert meshing.default_cache_dir() == tmp_path / "meshes"
    arch = AorticArch.generate("I", 0, diameter_scale=0.75)
    mesh = arch.lumen_mesh(triangle_budget=5000)
    assert len(list((tmp_path / "meshes").glob("*.npz"))) == 1
    assert mesh.n_faces <= 5050 and meshing.is_closed_and_oriented(mesh.faces)


def test_bad_mesh_options():
    arch = AorticArch.generate("I", 0)
    with pytest.raises(ValueError, match="triangle_budget"):
        arch.lumen_mesh(triangle_budget=0, cache_dir=False)
    with pytest.raises(ValueError, match="voxel_size"):
        arch.lumen_mesh(voxel_size=0, cache_dir=False)


def test_orientation_check_catches_flipped_faces():
    box = trimesh.creation.box()
    assert meshing.is_closed_and_oriented(box.faces)
    faces = box.faces.copy()
    faces[0] = faces[0][::-1]
    assert not meshing.is_closed_and_oriented(faces)
    assert not meshing.is_closed_and_oriented(box.faces[1:])
