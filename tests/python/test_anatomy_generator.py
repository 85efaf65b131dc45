"""Generator statistics against the paper's tables (docs/paper.md), determinism, scaling, errors."""

import numpy as np
import pytest

from endoarch.anatomy import ARCH_TYPES, AorticArch

N_SEEDS = 200

# Reference table (docs/paper.md, "Figures a generator must reproduce"): mean length in mm
# per branch and type, and mean diameters start -> end.
REF_LENGTH = {
    "aorta": {t: 276.1 for t in ARCH_TYPES},
    "bct": {t: 52.2 for t in ("I", "II", "Va", "VI")},
    "co": {"IV": 26.3, "VI": 26.6},
    "rcca": {"I": 52.8, "II": 52.6, "IV": 53.7, "Va": 55.2, "Vb": 87.7, "VII": 82.0},
    "rsa": {"I": 60.7, "II": 60.6, "IV": 89.0, "Va": 123.5, "Vb": 134.5, "VI": 98.0,
            "VII": 87.6},
    "lcca": {"I": 87.1, "II": 74.4, "IV": 62.1, "Va": 61.0, "Vb": 75.8, "VI": 61.0,
             "VII": 74.2},
    "lsa": {"I": 80.3, "II": 81.5, "IV": 62.3, "Va": 81.4, "Vb": 71.9, "VI": 51.7,
            "VII": 69.8},
}
REF_LENGTH_SD = {"aorta": 6.4, "bct": 3.4, "co": 3.1}
REF_DIAMETER = {"aorta": (19.9, 40.0), "bct": (22.0, 12.1), "co": (22.0, 12.1),
                "rcca": (10.0, 9.0), "lcca": (10.0, 9.5), "lsa": (10.0, 9.0)}
REF_RSA_DIAMETER = {"I": 12.0, "II": 12.0, "VI": 12.0, "IV": 10.0, "Va": 10.0, "Vb": 10.0,
                    "VII": 10.0}


@pytest.fixture(scope="module")
def samples():
    """Per type: {branch: {"length": [...], "d0": [...], "d1": [...]}} over 200 seeds,
    plus aorta point counts and bounding boxes (centerlines only, no meshing: ~5 s)."""
    out = {}
    for t in ARCH_TYPES:
        per = {"_npoints": [], "_bbox": []}
        for seed in range(N_SEEDS):
            arch = AorticArch.generate(t, seed)
            for name, b in arch.branches.items():
                rec = per.setdefault(name, {"length": [], "d0": [], "d1": []})
                rec["length"].append(b.length)
                rec["d0"].append(b.diameters[0])
                rec["d1"].append(b.diameters[-1])
            per["_npoints"].append(len(arch["aorta"].centerline))
            per["_bbox"].append(np.concatenate(arch.bounding_box()))
        out[t] = per
    return out


def _cases():
    return [(b, t) for b, per_type in REF_LENGTH.items() for t in per_type]


@pytest.mark.parametrize("branch,arch_type", _cases())
def test_mean_length_matches_reference(samples, branch, arch_type):
    """Mean branch length within 3 standard errors plus an allowance of 1 mm + 1 %.

    The allowance covers what the table leaves open: its values are rounded, and the
    resampling convention (we keep the final partial segment of every centerline, which
    adds up to one spacing, on average half of it: 1 mm on the aorta, whose reference mean
    we exceed by 1.3 mm) and details such as where the parent's end tangent is taken move
    the means by about a percent; a wrong table entry (a swapped offset, a wrong absolute
    coordinate) moves them by 5-50 %.
    """
    lengths = np.array(samples[arch_type][branch]["length"])
    ref = REF_LENGTH[branch][arch_type]
    se = lengths.std(ddof=1) / np.sqrt(len(lengths))
    tol = 3 * se + 1.0 + 0.01 * ref
    assert abs(lengths.mean() - ref) <= tol, (branch, arch_type, lengths.mean(), ref, tol)


@pytest.mark.parametrize("branch", sorted(REF_LENGTH_SD))
def test_length_spread_matches_reference(samples, branch):
    """Standard deviation within 25 % (its own standard error is ~5 % at n = 200)."""
    for t in REF_LENGTH[branch]:
        sd = np.std(samples[t][branch]["length"], ddof=1)
        assert 0.75 <= sd / REF_LENGTH_SD[branch] <= 1.25, (branch, t, sd)


def test_diameters_match_reference(samples):
    """Mean start / end diameters within 0.3 mm (table rounded to 0.1; SE < 0.1 mm)."""
    for t, per in samples.items():
        for name, (d0, d1) in REF_DIAMETER.items():
            if name in per:
                assert abs(np.mean(per[name]["d0"]) - d0) <= 0.3, (t, name)
                assert abs(np.mean(per[name]["d1"]) - d1) <= 0.3, (t, name)
        d = REF_RSA_DIAMETER[t]
        assert abs(np.mean(per["rsa"]["d0"]) - d) <= 0.3, t
        assert abs(np.mean(per["rsa"]["d1"]) - d) <= 0.3, t


def test_aorta_point_count_and_bounding_box(samples):
    n = np.concatenate([per["_npoints"] for per in samples.values()])
    assert 129 <= n.min() and n.max() <= 149  # reference: 131-147 points at 2 mm
    box = np.concatenate([per["_bbox"] for per in samples.values()]).reshape(-1, 6).mean(0)
    ref = np.array([-62, -87, -10, 63, 14, 234])
    assert np.all(np.abs(box - ref) <= 2.0), box


def test_branch_sets_per_type():
    expected = {
        "I": {"aorta", "bct", "rcca", "rsa", "lcca", "lsa"},
        "II": {"aorta", "bct", "rcca", "rsa", "lcca", "lsa"},
        "IV": {"aorta", "co", "rcca", "rsa", "lcca", "lsa"},
        "Va": {"aorta", "bct", "rcca", "rsa", "lcca", "lsa"},
        "Vb": {"aorta", "rcca", "rsa", "lcca", "lsa"},
        "VI": {"aorta", "bct", "co", "rcca", "rsa", "lcca", "lsa"},
        "VII": {"aorta", "rcca", "rsa", "lcca", "lsa"},
    }
    parents = {"I": {"rsa": "bct", "rcca": "bct", "lcca": "aorta"},
               "II": {"lcca": "bct"}, "IV": {"rcca": "co", "lcca": "co", "rsa": "aorta"},
               "Va": {"rcca": "bct", "lcca": "bct", "rsa": "aorta"},
               "VI": {"rsa": "co", "lsa": "co", "lcca": "bct"}}
    for t, names in expected.items():
        arch = AorticArch.generate(t, 1)
        assert set(arch.names) == names
        for child, parent in parents.get(t, {}).items():
            assert arch[child].parent == parent


@pytest.mark.parametrize("arch_type", list(ARCH_TYPES) + ["V"])
def test_branches_start_exactly_on_parent(arch_type):
    for seed in (0, 7):
        arch = AorticArch.generate(arch_type, seed, width_scale=1.2, height_scale=0.8)
        for b in arch.branches.values():
            if b.parent is None:
                assert b.name == "aorta" and np.all(b.centerline[0] == 0)
                continue
            np.testing.assert_array_equal(b.centerline[0],
                                          arch[b.parent].centerline[b.origin])


def test_resampling_spacing():
    arch = AorticArch.generate("I", 2)
    for b in arch.branches.values():
        step = np.linalg.norm(np.diff(b.centerline, axis=0), axis=1)
        h = 2.0 if b.name == "aorta" else 1.0
        np.testing.assert_allclose(step[:-1], h, rtol=5e-3)  # chords of 1-2 mm arcs
        assert 0 < step[-1] <= h * 1.02


def test_origins_from_the_root_follow_the_table():
    """Type I: BCT at N(36, 5) mm from the aorta's end, LCCA +N(16, 4), LSA +N(28, 3)."""
    d = {"bct": [], "lcca": [], "lsa": []}
    for seed in range(N_SEEDS):
        arch = AorticArch.generate("I", seed)
        aorta = arch["aorta"].centerline
        arc = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(aorta, axis=0), axis=1))])
        for name in d:
            d[name].append(arc[-1] - arc[arch[name].origin])
    for name, mean in (("bct", 36), ("lcca", 52), ("lsa", 80)):
        assert abs(np.mean(d[name]) - mean) < 1.5, (name, np.mean(d[name]))


def test_determinism_per_type_and_seed():
    for t in ("I", "VI", "V"):
        a, b = AorticArch.generate(t, 42), AorticArch.generate(t, 42)
        assert a.names == b.names and a.geometry_id == b.geometry_id
        for n in a.names:
            np.testing.assert_array_equal(a[n].centerline, b[n].centerline)
            np.testing.assert_array_equal(a[n].radii, b[n].radii)
            assert a[n].origin == b[n].origin
        c = AorticArch.generate(t, 43)
        assert not np.array_equal(a["aorta"].centerline[-1], c["aorta"].centerline[-1])


def test_type_v_picks_va_or_vb_evenly():
    resolved = [AorticArch.generate("V", s).resolved_type for s in range(400)]
    assert set(resolved) == {"Va", "Vb"}
    assert 160 <= resolved.count("Va") <= 240  # binomial(400, 1/2): +-4 sd
    arch = AorticArch.generate("V", 3)
    assert arch.arch_type == "V" and arch.params["arch_type"] == "V"


def test_scaling_acts_on_the_right_axes():
    base = AorticArch.generate("II", 5)
    scaled = AorticArch.generate("II", 5, width_scale=1.3, height_scale=0.7)
    thin = AorticArch.generate("II", 5, width_scale=0.8, diameter_scale=0.75)
    for n in base.names:
        np.testing.assert_allclose(scaled[n].centerline,
                                   base[n].centerline * [1.3, 1.3, 0.7], atol=1e-12)
        np.testing.assert_array_equal(scaled[n].radii, base[n].radii)  # not scaled
        np.testing.assert_allclose(thin[n].radii, base[n].radii * 0.75)
        np.testing.assert_allclose(thin[n].centerline, base[n].centerline * [0.8, 0.8, 1])
    assert scaled.geometry_id != base.geometry_id


def test_rotation_then_scaling():
    from scipy.spatial.transform import Rotation
    base = AorticArch.generate("I", 9)
    angles = [0.1, -0.2, 0.3]
    rot = Rotation.from_euler("xyz", angles).as_matrix()
    arch = AorticArch.generate("I", 9, width_scale=1.1, height_scale=0.9, rotation=angles)
    for n in base.names:
        np.testing.assert_allclose(arch[n].centerline,
                                   (base[n].centerline @ rot.T) * [1.1, 1.1, 0.9],
                                   atol=1e-9)
    same = AorticArch.generate("I", 9, width_scale=1.1, height_scale=0.9, rotation=rot)
    np.testing.assert_allclose(same["lsa"].centerline, arch["lsa"].centerline, atol=1e-12)


def test_insertion_and_bounding_box():
    arch = AorticArch.generate("IV", 4)
    np.testing.assert_array_equal(arch.insertion_point, arch["aorta"].centerline[0])
    d = arch.insertion_direction
    assert abs(np.linalg.norm(d) - 1) < 1e-12 and d[2] > 0.8  # upwards, along P0's tangent
    lo, hi = arch.bounding_box()
    for b in arch.branches.values():
        assert np.all(b.centerline - b.radii[:, None] >= lo - 1e-9)
        assert np.all(b.centerline + b.radii[:, None] <= hi + 1e-9)


@pytest.mark.parametrize("kwargs,match", [
    (dict(arch_type="III", seed=0), "arch_type must be one of"),
    (dict(arch_type="I", seed=-1), "seed must be >= 0"),
    (dict(arch_type="I", seed=1.5), "seed must be a non-negative integer"),
    (dict(arch_type="I", seed=0, width_scale=-1), "width_scale must be > 0"),
    (dict(arch_type="I", seed=0, height_scale=0), "height_scale must be > 0"),
    (dict(arch_type="I", seed=0, diameter_scale=0.0), "diameter_scale must be > 0"),
    (dict(arch_type="I", seed=0, width_scale=float("nan")), "width_scale must be > 0"),
    (dict(arch_type="I", seed=0, rotation=[1, 2]), "rotation must be"),
    (dict(arch_type="I", seed=0, rotation=np.eye(3) * 2), "rotation must be a proper"),
])
def test_bad_parameters_raise_clear_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        AorticArch.generate(**kwargs)


def test_targets_are_supra_aortic_and_outside_the_aorta():
    arch = AorticArch.generate("I", 11)
    rng = np.random.default_rng(0)
    aorta = arch["aorta"]
    counts = {}
    for _ in range(3000):
        name, p = arch.sample_target(rng)
        assert name in ("bct", "rcca", "rsa", "lcca", "lsa")
        counts[name] = counts.get(name, 0) + 1
        d = np.linalg.norm(aorta.centerline - p, axis=1)
        assert np.all(d >= aorta.radii)  # not inside any aorta sphere
        assert np.min(np.linalg.norm(arch[name].centerline - p, axis=1)) == 0.0
    cands = arch.target_candidates
    total = sum(len(v) for v in cands.values())
    for name, pts in cands.items():  # uniform over points: counts ~ candidate numbers
        expected = 3000 * len(pts) / total
        assert abs(counts.get(name, 0) - expected) < 5 * np.sqrt(expected) + 5
    # the BCT's first points lie in the aorta's lumen and are never targets
    assert len(cands["bct"]) < len(arch["bct"].centerline)
