"""Import / export of meshes and centerlines, geometry distributions, the endoarch-arch CLI."""

import json
from xml.etree import ElementTree as ET

import numpy as np
import pytest

from endoarch.anatomy import AorticArch, GeometryDistribution
from endoarch.anatomy.io import load_centerlines, load_mesh, tree_from_polylines
from endoarch.vtp import PolyData, read_vtp, write_vtp


@pytest.fixture(scope="module")
def arch_and_mesh(tmp_path_factory):
    arch = AorticArch.generate("IV", 3, 1.1, 0.9, 0.75)
    return arch, arch.lumen_mesh(triangle_budget=6000, cache_dir=tmp_path_factory.mktemp("c"))


def _tree(arch):
    return [(b.name, b.parent, b.origin) for b in arch.branches.values()]


@pytest.mark.parametrize("ext", ["json", "npz", "vtp"])
def test_centerline_round_trip(tmp_path, arch_and_mesh, ext):
    arch, _ = arch_and_mesh
    path = tmp_path / f"c.{ext}"
    arch.save_centerlines(path)
    branches, meta = load_centerlines(path, names=arch.names if ext == "vtp" else None)
    loaded = AorticArch(branches)
    assert _tree(loaded) == _tree(arch)
    for b in branches:
        np.testing.assert_allclose(b.centerline, arch[b.name].centerline, rtol=0, atol=1e-12)
        np.testing.assert_allclose(b.radii, arch[b.name].radii, rtol=0, atol=1e-12)
    if ext != "vtp":
        assert meta["units"] == "mm" and meta["params"]["seed"] == 3


@pytest.mark.parametrize("ext", ["stl", "obj", "vtp"])
def test_from_files_round_trip(tmp_path, arch_and_mesh, ext):
    arch, mesh = arch_and_mesh
    mesh.save(tmp_path / f"m.{ext}")
    arch.save_centerlines(tmp_path / "c.json")
    loaded = AorticArch.from_files(tmp_path / f"m.{ext}", tmp_path / "c.json")
    got = loaded.lumen_mesh()
    assert len(got.faces) == len(mesh.faces) and len(got.vertices) == len(mesh.vertices)
    # the same surface (STL stores float32): every vertex of one is a vertex of the other
    from scipy.spatial import cKDTree
    d, _ = cKDTree(mesh.vertices).query(got.vertices)
    assert d.max() < 1e-4
    tm = got.to_trimesh()
    assert tm.is_watertight and tm.volume > 0
    # the loaded arch answers the same queries
    _, target = arch.sample_target(np.random.default_rng(0))
    p = arch["aorta"].centerline[30]
    assert loaded.path_length(p, target) == pytest.approx(arch.path_length(p, target))
    assert loaded.params["source"] == "files"


def test_vtp_centerlines_from_another_tool_in_cm(tmp_path):
    """VMTK-like file: overlapping polylines from one inlet, radius array
    'MaximumInscribedSphereRadius', coordinates in cm (scale=10 gives mm)."""
    trunk = np.array([[0, 0, z] for z in np.arange(0, 10.01, 0.2)])  # 10 cm up the z axis
    side = np.vstack([trunk[:31], [[0.2 * k, 0, 6.0] for k in range(1, 16)]])  # off at 6 cm
    pts = np.vstack([trunk, side])
    write_vtp(tmp_path / "cl.vtp", PolyData(
        pts, lines=[np.arange(len(trunk)), len(trunk) + np.arange(len(side))],
        point_data={"MaximumInscribedSphereRadius": np.full(len(pts), 0.5)}))
    branches, _ = load_centerlines(tmp_path / "cl.vtp", scale=10, names=["aorta", "lsa"])
    assert [(b.name, b.parent, b.origin) for b in branches] == \
        [("aorta", None, None), ("lsa", "aorta", 30)]
    lsa = branches[1]
    np.testing.assert_allclose(lsa.centerline[0], [0, 0, 60])
    assert lsa.length == pytest.approx(30.0)
    np.testing.assert_allclose(lsa.radii, 5.0)
    arch = AorticArch(branches)
    assert arch.path_length((0, 0, 0), (30, 0, 60)) == pytest.approx(90.0)


def test_vtp_reader_decodes_binary_compressed_arrays(tmp_path):
    """Binary zlib-compressed arrays, as ParaView writes them: take meshio's .vtu writer
    output and turn its grid into PolyData."""
    import meshio
    box = __import__("trimesh").creation.box()
    meshio.write(tmp_path / "b.vtu", meshio.Mesh(box.vertices, [("triangle", box.faces)],
                                                 point_data={"Radius": box.vertices[:, 0]}),
                 binary=True, compression="zlib")
    root = ET.parse(tmp_path / "b.vtu").getroot()
    root.set("type", "PolyData")
    grid = root.find("UnstructuredGrid")
    grid.tag = "PolyData"
    piece = grid.find("Piece")
    piece.set("NumberOfPolys", piece.attrib.pop("NumberOfCells"))
    cells = piece.find("Cells")
    cells.tag = "Polys"
    for da in list(cells):
        if da.get("Name") == "types":
            cells.remove(da)
    ET.ElementTree(root).write(tmp_path / "b.vtp")
    data = read_vtp(tmp_path / "b.vtp")
    np.testing.assert_allclose(data.points, box.vertices)
    np.testing.assert_array_equal(np.array(data.polys), box.faces)
    np.testing.assert_allclose(data.point_data["Radius"], box.vertices[:, 0])
    mesh = load_mesh(tmp_path / "b.vtp")
    assert len(mesh.faces) == 12


def test_tree_from_split_polylines_matches_generator():
    for t in ("I", "II", "IV", "VI"):
        arch = AorticArch.generate(t, 5)
        branches = tree_from_polylines([(b.centerline, b.radii) for b in arch.branches.values()],
                                       arch.names)
        assert [(b.name, b.parent, b.origin) for b in branches] == _tree(arch)


def test_bad_file_names(tmp_path, arch_and_mesh):
    arch, mesh = arch_and_mesh
    with pytest.raises(ValueError, match="mesh file must end in"):
        mesh.save(tmp_path / "m.ply")
    with pytest.raises(ValueError, match="centerline file must end in"):
        arch.save_centerlines(tmp_path / "c.txt")


# --------------------------------------------------------------------------- distributions

def test_distribution_union_of_intervals():
    dist = GeometryDistribution(arch_types=["I"], seeds=[1, 2, 3],
                                width_scale=[(0.7, 0.88), (1.12, 1.3)], height_scale=1.0,
                                diameter_scale=0.75)
    rng = np.random.default_rng(0)
    draws = [dist.sample_params(rng) for _ in range(2000)]
    w = np.array([d["width_scale"] for d in draws])
    assert np.all(((w >= 0.7) & (w <= 0.88)) | ((w >= 1.12) & (w <= 1.3)))
    assert 0.4 < np.mean(w < 1) < 0.6  # equal widths: equally likely
    assert {d["seed"] for d in draws} == {1, 2, 3}
    assert all(d["height_scale"] == 1.0 and d["diameter_scale"] == 0.75 for d in draws)
    arch = dist.sample(np.random.default_rng(5))
    assert arch.arch_type == "I" and arch.params["diameter_scale"] == 0.75


def test_distribution_serialises_and_reproduces():
    dist = GeometryDistribution.paper()
    again = GeometryDistribution.from_json(dist.to_json())
    assert again == dist
    assert json.loads(dist.to_json())["seeds"] is None
    a = again.sample_params(np.random.default_rng(3))
    b = dist.sample_params(np.random.default_rng(3))
    assert a == b and 0 <= a["seed"] < 2 ** 31 and a["arch_type"] in dist.arch_types


@pytest.mark.parametrize("kwargs,match", [
    (dict(arch_types=["III"]), "arch_type must be one of"),
    (dict(arch_types=[]), "at least one type"),
    (dict(seeds=[-1]), "seed must be >= 0"),
    (dict(width_scale=(1.3, 0.7)), "hi < lo"),
    (dict(height_scale=[(0, 1)]), "height_scale must be > 0"),
    (dict(diameter_scale=-0.5), "diameter_scale must be > 0"),
    (dict(seed_range=(5, 5)), "0 <= lo < hi"),
    (dict(seed_range=(0, 2**32)), "0 <= lo < hi"),
    (dict(seed_range="abc"), "two integers"),
])
def test_distribution_rejects_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        GeometryDistribution(**kwargs)


def test_disjoint_seed_ranges_share_no_arch():
    """Training on [0, 2**30) and evaluating on [2**30, 2**31) never draws the same arch seed
    (the default range is the full one, [0, 2**31))."""
    train = GeometryDistribution.paper(seed_range=(0, 2**30))
    held_out = GeometryDistribution.paper(seed_range=(2**30, 2**31))
    rng = np.random.default_rng(1)
    a = {train.sample_params(rng)["seed"] for _ in range(2000)}
    b = {held_out.sample_params(rng)["seed"] for _ in range(2000)}
    assert max(a) < 2**30 <= min(b) and len(a) == 2000 == len(b)
    assert GeometryDistribution.from_json(held_out.to_json()) == held_out
    reference = np.random.default_rng(3)
    reference.integers(6)  # the type is drawn first
    assert GeometryDistribution.paper().sample_params(np.random.default_rng(3))["seed"] == int(reference.integers(2**31))


def test_distribution_rejects_unknown_keys():
    with pytest.raises(ValueError, match="unknown"):
        GeometryDistribution.from_dict({"arch_type": ["I"]})


# --------------------------------------------------------------------------- CLI

def _is_png(path):
    return path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_single_arch_with_mesh_and_exports(tmp_path, capsys):
    from endoarch.cli.arch import main
    out = tmp_path / "arch.png"
    rc = main(["--type", "I", "--seed", "3", "--out", str(out), "--triangles", "1500",
               "--cache-dir", str(tmp_path / "cache"), "--dpi", "50", "--target-seed", "0",
               "--export-centerlines", str(tmp_path / "c.json")])
    assert rc == 0 and _is_png(out)
    summary = capsys.readouterr().out
    assert '"bct"' in summary and "picture ->" in summary
    assert (tmp_path / "c.json").exists()


def test_cli_gallery_without_mesh(tmp_path):
    from endoarch.cli.arch import main
    out = tmp_path / "gallery.png"
    assert main(["--gallery", "--seed", "1", "--out", str(out), "--no-mesh",
                 "--dpi", "40"]) == 0
    assert _is_png(out)


def test_cli_rejects_bad_type(capsys):
    from endoarch.cli.arch import main
    assert main(["--type", "III"]) == 2
    assert "arch_type must be one of" in capsys.readouterr().err


def test_lao_projection():
    from endoarch.anatomy.frames import lao_rotation, project_lao
    r = lao_rotation()
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(project_lao([[0, 0, 10]]), [[0, 10 * np.cos(np.radians(5))]])
    x = project_lao([[1, 0, 0]])[0]
    assert x[0] == pytest.approx(np.cos(np.radians(-25)))
