"""Path length along the centerlines: hand-computed answers on a synthetic Y, agreement
with an independent graph search on generated arches."""

import numpy as np
import pytest

from endoarch.anatomy import AorticArch, Branch


def line(*pts):
    return np.array(pts, dtype=float)


@pytest.fixture
def y_arch():
    """Trunk along z (0..100 mm, 10 mm steps); at z = 60 (index 6) a left branch goes to
    +x for 20 mm and a right branch goes 10 mm to -x and then 20 mm up; the right branch
    carries a twig that leaves its end (-10, 0, 80) towards -x for 5 mm."""
    trunk = Branch("aorta", line(*[(0, 0, z) for z in range(0, 101, 10)]), np.full(11, 5.0))
    left = Branch("lsa", line((0, 0, 60), (10, 0, 60), (20, 0, 60)), np.full(3, 2.0),
                  "aorta", 6)
    right = Branch("bct", line((0, 0, 60), (-10, 0, 60), (-10, 0, 70), (-10, 0, 80)),
                   np.full(4, 2.0), "aorta", 6)
    twig = Branch("rsa", line((-10, 0, 80), (-15, 0, 80)), np.full(2, 1.0), "bct", 3)
    return AorticArch([trunk, left, right, twig])


@pytest.mark.parametrize("point,target,expected", [
    ((0, 0, 0), (20, 0, 60), 60 + 20),            # up the trunk, into the left branch
    ((0, 0, 100), (20, 0, 60), 40 + 20),          # down the trunk from above the junction
    ((10, 0, 60), (-10, 0, 80), 10 + 10 + 20),    # across the junction
    ((-10, 0, 75), (20, 0, 60), 15 + 10 + 20),    # from mid-segment
    ((-10, 0, 80), (0, 0, 90), 20 + 10 + 30),     # branch to trunk above the junction
    ((3, 1, 30), (0, 0, 50), 20),                 # off-axis point projects onto the trunk
    ((0, 0, 31), (0, 0, 37), 6),                  # same segment
    ((0, 0, 31), (0, 0, 31), 0),
    ((-15, 0, 80), (0, 0, 0), 5 + 20 + 10 + 60),  # from the twig (two levels down)
    ((-14, 2, 81), (15, -1, 60.5), 4 + 20 + 10 + 15),
    ((5, 0, 60), (-10, 0, 65), 5 + 10 + 5),
])
def test_y_geometry_hand_computed(y_arch, point, target, expected):
    assert y_arch.path_length(point, target) == pytest.approx(expected, abs=1e-9)
    assert y_arch.path_length(target, point) == pytest.approx(expected, abs=1e-9)


def test_path_polyline(y_arch):
    path = y_arch.graph.path((0, 0, 0), (20, 0, 60))
    np.testing.assert_allclose(path[0], [0, 0, 0])
    np.testing.assert_allclose(path[-1], [20, 0, 60])
    assert np.linalg.norm(np.diff(path, axis=0), axis=1).sum() == pytest.approx(80)


def test_tree_validation():
    trunk = Branch("aorta", line((0, 0, 0), (0, 0, 10)), np.ones(2))
    with pytest.raises(ValueError, match="unknown parent"):
        AorticArch([trunk, Branch("x", line((0, 0, 0), (1, 0, 0)), np.ones(2), "nope", 0)])
    with pytest.raises(ValueError, match="origin"):
        AorticArch([trunk, Branch("x", line((0, 0, 0), (1, 0, 0)), np.ones(2), "aorta", 5)])
    with pytest.raises(ValueError, match="radii"):
        Branch("x", line((0, 0, 0), (1, 0, 0)), np.array([1.0, -1.0]))


def test_matches_independent_dijkstra_on_generated_arches():
    """Against networkx on the raw centerline points (branch starts joined to their
    parent's origin by a zero-length edge) for node-to-node queries."""
    nx = pytest.importorskip("networkx")
    rng = np.random.default_rng(1)
    for t in ("I", "II", "VI", "Vb"):
        arch = AorticArch.generate(t, 3, width_scale=1.2)
        g = nx.Graph()
        for b in arch.branches.values():
            for i in range(len(b.centerline) - 1):
                g.add_edge((b.name, i), (b.name, i + 1),
                           w=float(np.linalg.norm(b.centerline[i + 1] - b.centerline[i])))
            if b.parent:
                g.add_edge((b.name, 0), (b.parent, b.origin), w=0.0)
        nodes = list(g.nodes)
        for _ in range(20):
            a, z = (nodes[k] for k in rng.integers(len(nodes), size=2))
            ref = nx.dijkstra_path_length(g, a, z, weight="w")
            got = arch.path_length(arch[a[0]].centerline[a[1]], arch[z[0]].centerline[z[1]])
            assert got == pytest.approx(ref, abs=1e-6)


def test_path_length_properties():
    arch = AorticArch.generate("IV", 8)
    rng = np.random.default_rng(2)
    _, target = arch.sample_target(rng)
    lengths = arch["aorta"].length
    # along the aorta from the insertion point to the target, at least the straight line
    d = arch.path_length(arch.insertion_point, target)
    assert np.linalg.norm(target - arch.insertion_point) <= d <= lengths + 300
    # continuity: a small step changes the path length by at most the step
    p = arch["aorta"].centerline[40]
    step = np.array([0.3, 0.0, 0.4])
    assert abs(arch.path_length(p + step, target) - arch.path_length(p, target)) <= 0.5 + 1e-9
