"""Bad input, searched (issue 18, item 5): hypothesis over the env's actions and reset options,
TrainConfig dicts and ``key=value`` overrides, mesh and centerline files, and the bindings' array
arguments. Every bad input must raise a clear exception that names the argument or the file:
never a crash, a hang, or a NaN that travels on.

What the C++ core, the bindings or ``endoarch.sim.vessel`` still get wrong is pinned by exact
reproducers marked ``xfail(strict=True)``, so that a fix shows up as an XPASS.

Kept fast: one type I arch (seed 0, scale 1) meshed once into a module cache, a 20 x 20 x 400 mm
box as the vessel of the simulation tests, modest example counts.
"""

from __future__ import annotations

import json
import math
import os
import re
import struct
import subprocess
import sys
import warnings

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
trimesh = pytest.importorskip("trimesh")

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.extra import numpy as hnp  # noqa: E402

from endoarch import _core  # noqa: E402
from endoarch.anatomy import AorticArch, meshing  # noqa: E402
from endoarch.anatomy.arch import SCALE_RANGE  # noqa: E402
from endoarch.anatomy.io import load_arch, load_centerlines, load_mesh  # noqa: E402
from endoarch.vtp import PolyData, write_vtp  # noqa: E402
from endoarch.envs import AorticArchNav  # noqa: E402
from endoarch.rl.config import TrainConfig, apply_overrides  # noqa: E402
from endoarch.sim import Rod, Simulation, VesselMesh, WireSpec  # noqa: E402

# deadline=None: the first call of a test may build a mesh or import torch.
# database=None: no .hypothesis directory in the tree; derandomize: the same examples on every run,
# so that CI does not pass or fail by luck (to hunt further, raise max_examples and drop
# derandomize locally).
FEW = settings(max_examples=25, deadline=None, database=None, derandomize=True,
               suppress_health_check=[HealthCheck.too_slow])
SOME = settings(max_examples=60, deadline=None, database=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow])

NON_FINITE = st.sampled_from([math.nan, math.inf, -math.inf])
ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True)
JUNK = st.one_of(st.none(), st.text(max_size=8), st.binary(max_size=8), st.booleans(),
                 st.complex_numbers(allow_nan=False, max_magnitude=10),
                 st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
                 st.lists(st.integers(), max_size=3), st.just(object()))


def names(exc: BaseException, *words: str) -> bool:
    """The exception's message mentions one of ``words``."""
    msg = str(exc)
    return any(w in msg for w in words)


# =========================================================================== fixtures
@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("bad_input_meshes")


@pytest.fixture(scope="module")
def env(cache_dir):
    e = AorticArchNav(arch_types=["I"], seeds=[0], width_scale=1.0, height_scale=1.0, cache_dir=cache_dir)
    e.reset(seed=0)
    yield e
    e.close()


def ready(env):
    """The env mid-episode (reset when the last episode ended or a reset failed)."""
    if env._needs_reset:
        env.reset()
    return env


@pytest.fixture(scope="module")
def box():
    b = trimesh.creation.box(extents=[20.0, 20.0, 400.0])  # mm
    return np.asarray(b.vertices, dtype=float), np.asarray(b.faces, dtype=np.int64)


@pytest.fixture(scope="module")
def box_vessel(box):
    return VesselMesh.from_mm(*box)


@pytest.fixture(scope="module")
def box_sdf(box_vessel):
    return box_vessel.distance_field()


@pytest.fixture(scope="module")
def sim(box_vessel):
    return Simulation(WireSpec.jtip_paper(), box_vessel, [0.0, 0.0, -190.0], [0.0, 0.0, 1.0])


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """The directory of the files these tests write (good ones: good_bytes, arch_files)."""
    return tmp_path_factory.mktemp("bad_input_files")


@pytest.fixture(scope="module")
def arch_files(files):
    arch = AorticArch.generate("I", 0)
    for ext in ("json", "npz", "vtp"):
        arch.save_centerlines(files / f"good.{ext}")
    return arch


def write_mesh(path, vertices, faces):
    """A triangle mesh in the format of ``path``'s suffix (NaN kept where the format can)."""
    suffix = os.path.splitext(str(path))[1]
    if suffix == ".vtp":
        write_vtp(path, PolyData(np.asarray(vertices, float), polys=list(np.asarray(faces))))
    elif suffix in (".vtk", ".vtu"):
        import meshio
        meshio.write(str(path), meshio.Mesh(np.asarray(vertices, float), [("triangle", np.asarray(faces))]))
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # NaN / inf vertices
            trimesh.Trimesh(vertices, faces, process=False).export(str(path))


def good_bytes(files, box, suffix):
    path = files / f"good_box{suffix}"
    if not path.exists():
        write_mesh(path, *box)
    return path.read_bytes()


# =========================================================================== env: actions
two_non_finite = st.tuples(NON_FINITE, ANY_FLOAT).flatmap(lambda t: st.permutations(list(t)))


@FEW
@given(action=two_non_finite, dtype=st.sampled_from([np.float64, np.float32, list]))
def test_step_refuses_non_finite_actions(env, action, dtype):
    env = ready(env)
    steps, tip = env._steps, env.sim.tip_position.copy()
    a = list(action) if dtype is list else np.array(action, dtype=dtype)
    with pytest.raises(ValueError, match="action must be finite"):
        env.step(a)
    with pytest.raises(ValueError, match="action must be finite"):
        env.simulate_command(a)
    assert env._steps == steps and np.array_equal(env.sim.tip_position, tip)  # nothing moved


@FEW
@given(action=st.tuples(st.floats(-1e300, 1e300), st.floats(-1e300, 1e300)),
       dtype=st.sampled_from([np.float64, np.float32, np.float16, np.int64, np.int8, list]))
def test_huge_finite_actions_are_clipped_and_nothing_nan_comes_out(env, action, dtype):
    env = ready(env)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # overflow casting to a small dtype
        a = list(action) if dtype is list else np.array(action).astype(dtype)
    if not np.all(np.isfinite(np.asarray(a, dtype=float))):  # float16 / float32 overflow -> inf
        with pytest.raises(ValueError, match="action must be finite"):
            env.step(a)
        return
    obs, reward, terminated, truncated, info = env.step(a)
    assert env.observation_space.contains(obs) and np.all(np.isfinite(obs))
    assert math.isfinite(reward) and math.isfinite(info["path_length"])
    assert np.all(np.abs(obs[14:16]) <= 1.0)  # the last action, clipped


bad_action = st.one_of(
    hnp.arrays(hnp.floating_dtypes() | hnp.integer_dtypes(), hnp.array_shapes(min_dims=0, max_dims=3, max_side=4)
               ).filter(lambda a: a.shape != (2,)),
    st.sampled_from([np.array([1 + 1j, 0]), np.array(["1", "0"]), np.array([1, 0], dtype=object),
                     np.array([b"1", b"0"])]),
    st.lists(ANY_FLOAT, max_size=5).filter(lambda x: len(x) != 2),
    st.tuples(JUNK, JUNK).filter(lambda t: not all(isinstance(x, bool) for x in t)),  # bools are numbers
    JUNK.filter(lambda x: not (isinstance(x, list) and len(x) == 2)),
    st.lists(st.lists(st.floats(-1, 1), min_size=1, max_size=2), min_size=1, max_size=3),  # ragged / (n, m)
)


@SOME
@given(action=bad_action)
def test_step_refuses_wrong_shapes_and_dtypes_naming_the_action(env, action):
    env = ready(env)
    steps = env._steps
    with pytest.raises((ValueError, TypeError)) as e:
        env.step(action)
    assert names(e.value, "action"), e.value
    assert env._steps == steps


# =========================================================================== env: reset options
@FEW
@given(options=st.one_of(st.lists(st.text(max_size=5), max_size=3), st.text(max_size=5), st.integers(),
                         st.tuples(st.text(max_size=3))))
def test_reset_options_that_are_not_a_dict(env, options):
    with pytest.raises((TypeError, ValueError), match="reset options"):
        env.reset(options=options)
    with pytest.raises(RuntimeError, match="reset"):  # a failed reset leaves nothing to step
        env.step([0.0, 0.0])


@FEW
@given(extra=st.dictionaries(st.text(max_size=8).filter(lambda k: k not in ("geometry", "target", "evalset_index")),
                             JUNK, min_size=1, max_size=3))
def test_unknown_reset_options(env, extra):
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options=extra)


bad_target = st.one_of(
    st.tuples(NON_FINITE, ANY_FLOAT, ANY_FLOAT).flatmap(lambda t: st.permutations(list(t))),
    st.lists(st.floats(-100, 100), max_size=5).filter(lambda p: len(p) != 3),
    st.tuples(st.sampled_from(["lsa", "bct"]),
              st.one_of(st.lists(st.floats(-100, 100), max_size=4).filter(lambda p: len(p) != 3),
                        st.tuples(NON_FINITE, st.floats(-1, 1), st.floats(-1, 1)))),
    st.tuples(st.text(max_size=3), st.floats(), st.floats(), st.floats()),
    st.integers(), st.floats(), st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
    st.binary(max_size=4), st.just(object()), st.lists(st.sampled_from(["lsa", "rsa"]), min_size=2, max_size=3),
)


@SOME
@given(target=bad_target)
def test_bad_reset_targets_raise_naming_the_target(env, target):
    with pytest.raises(ValueError, match="target"):
        env.reset(options={"target": target})
    with pytest.raises(RuntimeError, match="reset"):
        env.step([0.0, 0.0])


@FEW
@given(name=st.text(max_size=6).filter(lambda s: s not in ("bct", "lcca", "lsa", "rcca", "rsa")))
def test_unknown_target_branch(env, name):
    with pytest.raises(ValueError, match="no target candidates"):
        env.reset(options={"target": name})


@FEW
@given(point=st.tuples(st.floats(-1e300, 1e300), st.floats(-1e300, 1e300), st.floats(-1e300, 1e300)),
       labelled=st.booleans())
def test_far_away_finite_targets_give_finite_observations_and_rewards(env, point, labelled):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # norms of 1e300 overflow to inf: not reached
        obs, info = env.reset(options={"target": ("lsa", point) if labelled else point})
        assert np.all(np.isfinite(obs)) and np.all(np.abs(obs) <= 1)
        obs, reward, *_ = env.step([1.0, 0.0])
    assert np.all(np.isfinite(obs)) and math.isfinite(reward), (obs, reward)


GENERATE_BAD = {
    "arch_type": st.one_of(st.text(max_size=4).filter(lambda t: t not in ("I", "II", "IV", "Va", "Vb", "VI", "VII",
                                                                          "V")),
                           st.integers(), st.none()),
    "seed": st.one_of(st.integers(max_value=-1), st.floats(), st.text(max_size=3), st.none(), st.booleans()),
    "width_scale": st.one_of(st.floats(max_value=0), NON_FINITE, st.text(max_size=3), st.booleans()),
    "height_scale": st.one_of(st.floats(max_value=0), NON_FINITE, st.text(max_size=3)),
    "diameter_scale": st.one_of(st.floats(max_value=0), NON_FINITE, st.text(max_size=3)),
    "rotation": st.one_of(st.lists(st.floats(-1, 1), max_size=5).filter(lambda r: len(r) != 3), NON_FINITE,
                          st.tuples(NON_FINITE, st.just(0.0), st.just(0.0))),
}


@SOME
@given(data=st.data(), field=st.sampled_from(sorted(GENERATE_BAD)))
def test_bad_geometry_reset_option_names_the_field(env, data, field):
    geometry = {"arch_type": "I", "seed": 0, field: data.draw(GENERATE_BAD[field])}
    with pytest.raises(ValueError) as e:
        env.reset(options={"geometry": geometry})
    assert names(e.value, field), e.value


@pytest.mark.parametrize("rotation", ["x", ["1", "a", "2"], [[1.0, 0.0], [0.0, 1.0, 0.0]], object()])
def test_non_numeric_rotation_in_a_geometry_option_names_the_rotation(env, rotation):
    with pytest.raises(ValueError, match="rotation must be None, 3 Euler angles .* of numbers, got"):
        env.reset(options={"geometry": {"arch_type": "I", "seed": 0, "rotation": rotation}})


@FEW
@given(geometry=st.one_of(st.text(max_size=4), st.integers(), st.lists(st.integers(), max_size=2),
                          st.dictionaries(st.text(max_size=4), st.integers(), max_size=3)))
def test_geometry_option_of_the_wrong_kind(env, geometry):
    with pytest.raises(ValueError, match="geometry"):
        env.reset(options={"geometry": geometry})


@FEW
@given(seed=st.one_of(st.integers(max_value=-1), st.floats(), st.text(max_size=3)))
def test_bad_reset_seed(env, seed):
    with pytest.raises(Exception, match="(?i)seed"):
        env.reset(seed=seed)


def test_evalset_index_without_an_evalset(env):
    with pytest.raises(ValueError, match="evalset_index"):
        env.reset(options={"evalset_index": 0})


@pytest.mark.parametrize("field", ["width_scale", "height_scale", "diameter_scale"])
@pytest.mark.parametrize("value", [1e6, 100, 4.001, 0.249, 1e-9])
def test_absurd_scale_in_a_geometry_option_names_the_scale(env, field, value):
    # refused before meshing: width_scale=100 alone would ask the mesher for a grid of ~200 GiB
    with pytest.raises(ValueError, match=rf"{field} must lie in \[0.25, 4\], got {re.escape(f'{value:g}')}"):
        env.reset(options={"geometry": {"arch_type": "I", "seed": 0, field: value}})


def test_scales_at_the_bounds_are_accepted():
    assert SCALE_RANGE == (0.25, 4.0)  # the range the messages above quote
    for scale in SCALE_RANGE:
        arch = AorticArch.generate("I", 0, width_scale=scale, height_scale=scale, diameter_scale=scale)
        unit = AorticArch.generate("I", 0)
        np.testing.assert_allclose(arch["aorta"].radii, scale * unit["aorta"].radii)
        np.testing.assert_allclose(arch["aorta"].centerline, scale * unit["aorta"].centerline)


# =========================================================================== TrainConfig
FIELDS = {f.name: str(f.type) for f in __import__("dataclasses").fields(TrainConfig)}
BAD_VALUE = st.one_of(NON_FINITE, st.floats(-1e6, 0), st.integers(-5, 0), st.text(max_size=5), st.none(),
                      st.booleans(),
                      st.lists(st.one_of(st.integers(-2, 3), st.text(max_size=2), NON_FINITE), max_size=3),
                      st.dictionaries(st.text(max_size=2), st.integers(), max_size=2),
                      st.complex_numbers(max_magnitude=3, allow_nan=False), st.integers(min_value=2**62),
                      st.floats(1e300, 1e308))


def accepted_config_is_sane(cfg: TrainConfig) -> None:
    """What validate lets through has the declared types, finite numbers and round-trips."""
    for name, kind in FIELDS.items():
        v = getattr(cfg, name)
        assert not isinstance(v, (tuple, set, complex, bytes)), (name, v)
        assert isinstance(v, dict) == kind.startswith("dict["), (name, v)  # sim_options only
        if isinstance(v, float):
            assert math.isfinite(v), (name, v)
        if v is None:
            assert kind.endswith("| None"), (name, v)
    assert TrainConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))).to_dict() == cfg.to_dict()
    cfg.env_kwargs(), cfg.eval_env_kwargs()


@SOME
@given(field=st.sampled_from(sorted(FIELDS)), value=BAD_VALUE)
def test_from_dict_with_a_bad_field_names_it_or_is_sane(field, value):
    d = TrainConfig().to_dict()
    d[field] = value
    try:
        cfg = TrainConfig.from_dict(d)
    except (ValueError, TypeError) as e:
        # GeometryDistribution says arch_type / seed for arch_types / seeds
        assert names(e, field, field.rstrip("s")), (field, value, e)
    else:
        accepted_config_is_sane(cfg)


@SOME
@given(field=st.sampled_from(sorted(FIELDS)),
       text=st.one_of(st.sampled_from(["nan", "inf", "-inf", "1e999", "-1e999", "", "[", "[1,", "None", "{}", "1j",
                                       "b'x'", "(1, 2)", "{1, 2}", "-1", "0", "True", "[nan]", "'x'", " ", "1e6",
                                       "__import__('os')", "[" * 300 + "]" * 300, "9" * 5000]),
                      st.text(max_size=12)))
def test_override_with_a_bad_value_names_the_key_or_is_sane(field, text):
    key = field.replace("_", "-") if len(text) % 2 else field
    try:
        cfg = apply_overrides(TrainConfig(), [f"{key}={text}"])
    except (ValueError, TypeError) as e:
        assert names(e, field, field.rstrip("s"), "override"), (field, text, e)
    else:
        accepted_config_is_sane(cfg)


@FEW
@given(item=st.one_of(st.text(max_size=10).filter(lambda s: "=" not in s),
                      st.text(max_size=6).filter(lambda s: s.strip().replace("-", "_") not in FIELDS)
                      .map(lambda k: f"{k}=1")))
def test_override_items_that_are_not_key_value_or_unknown(item):
    with pytest.raises(ValueError, match="override|unknown config key"):
        apply_overrides(TrainConfig(), [item])


@pytest.mark.parametrize("overrides", ["lr=1", None, 5, b"lr=1", [5], [None], [["lr=1"]]])
def test_overrides_must_be_a_list_of_strings(overrides):
    with pytest.raises((TypeError, ValueError), match="override"):
        apply_overrides(TrainConfig(), overrides)


@pytest.mark.parametrize("d", [None, [("lr", 1.0)], "lr=1", {1: 2, "lr": 1.0}, {"nonsense": 1}])
def test_from_dict_of_not_a_config_dict(d):
    with pytest.raises((TypeError, ValueError), match="config"):
        TrainConfig.from_dict(d)


# =========================================================================== anatomy io: mesh files
MESH_IO_SUFFIXES = (".stl", ".obj", ".vtp")


def check_loaded_mesh_or_named_error(path, load=load_mesh):
    try:
        mesh = load(path)
    except ValueError as e:
        assert str(path) in str(e), e  # names the file
        return None
    assert len(mesh.faces) and np.all(np.isfinite(mesh.vertices))
    assert mesh.faces.min() >= 0 and mesh.faces.max() < len(mesh.vertices)
    return mesh


@FEW
@given(suffix=st.sampled_from(MESH_IO_SUFFIXES), blob=st.binary(max_size=3000))
def test_load_mesh_of_binary_garbage_names_the_file(files, suffix, blob):
    path = files / f"garbage{suffix}"
    path.write_bytes(blob)
    check_loaded_mesh_or_named_error(path)


@FEW
@given(suffix=st.sampled_from(MESH_IO_SUFFIXES), data=st.data())
def test_load_mesh_of_a_truncated_file_names_the_file(files, box, suffix, data):
    good = good_bytes(files, box, suffix)
    cut = data.draw(st.integers(0, len(good) - 1))
    path = files / f"truncated{suffix}"
    path.write_bytes(good[:cut])
    check_loaded_mesh_or_named_error(path)


@FEW
@given(suffix=st.sampled_from(MESH_IO_SUFFIXES), vertex=st.integers(0, 7), axis=st.integers(0, 2), value=NON_FINITE)
def test_load_mesh_refuses_non_finite_vertices(files, box, suffix, vertex, axis, value):
    v, f = box[0].copy(), box[1]
    v[vertex, axis] = value
    path = files / f"non_finite{suffix}"
    write_mesh(path, v, f)
    with pytest.raises(ValueError, match=re.escape(str(path)) + ".*non-finite"):
        load_mesh(path)


def mutate_faces(f, drop, flip, duplicate):
    """The box's faces with some dropped (open), flipped (inside out / inconsistent) and
    duplicated (edges of more than two faces: non-manifold)."""
    f = f.copy()
    f[flip] = f[flip][:, ::-1]
    out = f[~drop]
    return np.vstack([out, f[duplicate]]) if duplicate.any() else out


faces_mutation = st.tuples(hnp.arrays(bool, 12), hnp.arrays(bool, 12), hnp.arrays(bool, 12))


@SOME
@given(suffix=st.sampled_from(MESH_IO_SUFFIXES), m=faces_mutation)
def test_load_mesh_and_load_arch_on_open_non_manifold_inside_out_meshes(files, box, arch_files, suffix, m):
    v, f = box
    faces = mutate_faces(f, *m)
    if not len(faces):
        return
    path = files / f"mutated{suffix}"
    write_mesh(path, v, faces)
    mesh = check_loaded_mesh_or_named_error(path)
    if mesh is None:
        return
    # the oracle: every directed edge once and its reverse once, enclosing a positive volume
    closed = meshing.is_closed_and_oriented(mesh.faces) and meshing.signed_volume(mesh.vertices, mesh.faces) > 0
    try:
        arch = load_arch(path, files / "good.json")
    except ValueError as e:
        assert not closed and str(path) in str(e) and "closed" in str(e), e
    else:  # closed: made outward, whatever the file's winding
        assert closed and mesh.to_trimesh().is_watertight and arch.lumen_mesh() is not None


@pytest.mark.parametrize("scale", [math.nan, math.inf, 0.0, -1.0, "10", None, True])
def test_readers_refuse_bad_scales(files, box, arch_files, scale):
    good_bytes(files, box, ".stl")
    with pytest.raises(ValueError, match="scale"):
        load_mesh(files / "good_box.stl", scale=scale)
    with pytest.raises(ValueError, match="scale"):
        load_centerlines(files / "good.json", scale=scale)


def test_readers_on_missing_files_and_directories(files):
    for fn, suffix in ((load_mesh, ".stl"), (load_centerlines, ".json")):
        with pytest.raises(FileNotFoundError, match="missing"):
            fn(files / f"missing{suffix}")
        (files / f"a_dir{suffix}").mkdir(exist_ok=True)
        with pytest.raises(FileNotFoundError, match="a_dir"):
            fn(files / f"a_dir{suffix}")


# =========================================================================== anatomy io: centerline files
@FEW
@given(suffix=st.sampled_from([".json", ".npz", ".vtp"]), blob=st.binary(max_size=2000))
def test_load_centerlines_of_binary_garbage_names_the_file(files, suffix, blob):
    path = files / f"garbage_cl{suffix}"
    path.write_bytes(blob)
    with pytest.raises(ValueError, match=re.escape(str(path))):
        load_centerlines(path)


@FEW
@given(suffix=st.sampled_from([".json", ".npz", ".vtp"]), data=st.data())
def test_load_centerlines_of_a_truncated_file_names_the_file(files, arch_files, suffix, data):
    good = (files / f"good{suffix}").read_bytes()
    cut = data.draw(st.integers(0, len(good) - 1))
    path = files / f"truncated_cl{suffix}"
    path.write_bytes(good[:cut])
    with pytest.raises(ValueError, match=re.escape(str(path))):
        load_centerlines(path)


json_value = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=4),
                          lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=4), c, max_size=3),
                          max_leaves=12)
BRANCH_BAD = {
    "name": st.one_of(st.integers(), st.none(), st.lists(st.integers(), max_size=2)),
    "parent": st.one_of(st.integers(), st.text(max_size=3).filter(lambda p: p not in ("aorta", "bct")),
                        st.lists(st.text(max_size=2), max_size=2)),
    "origin": st.one_of(st.integers(max_value=-1), st.integers(min_value=10**4), st.floats(), st.text(max_size=3)),
    "centerline": st.one_of(json_value, st.just([[0.0, 0.0, float("nan")], [1.0, 2.0, 3.0]]),
                            st.lists(st.lists(st.floats(-10, 10), min_size=2, max_size=2), min_size=2, max_size=4)),
    "radii": st.one_of(json_value, st.lists(st.floats(max_value=0), min_size=1, max_size=3),
                       st.just([float("nan")] * 3)),
}


@SOME
@given(data=st.data(), key=st.sampled_from(sorted(BRANCH_BAD) + ["<drop>", "<top>"]))
def test_load_centerlines_of_a_damaged_json_names_the_file(files, arch_files, data, key):
    meta = json.loads((files / "good.json").read_text())
    k = data.draw(st.integers(0, len(meta["branches"]) - 1))
    if key == "<top>":
        meta = data.draw(json_value)
    elif key == "<drop>":
        del meta["branches"][k][data.draw(st.sampled_from(sorted(BRANCH_BAD)))]
    else:
        meta["branches"][k][key] = data.draw(BRANCH_BAD[key])
    path = files / "damaged.json"
    path.write_text(json.dumps(meta))
    try:
        branches, _ = load_centerlines(path)
    except ValueError as e:
        assert str(path) in str(e), e
    else:  # the damage happened to be harmless: a valid tree of finite numbers
        arch = AorticArch(branches)
        for b in arch.branches.values():
            assert np.all(np.isfinite(b.centerline)) and np.all(b.radii > 0)


@FEW
@given(point=st.integers(0, 50), value=NON_FINITE, suffix=st.sampled_from([".json", ".npz", ".vtp"]))
def test_load_centerlines_refuses_non_finite_points(files, arch_files, point, value, suffix):
    branches = list(arch_files.branches.values())
    aorta = branches[0]
    bad = aorta.centerline.copy()
    bad[point % len(bad), 1] = value
    arch = AorticArch([type(aorta)(aorta.name, bad, aorta.radii)] + branches[1:])
    path = files / f"non_finite_cl{suffix}"
    arch.save_centerlines(path)
    with pytest.raises(ValueError, match=re.escape(str(path)) + ".*non-finite"):
        load_centerlines(path, names=arch.names if suffix == ".vtp" else None)


@pytest.mark.parametrize("merge_tol", [math.nan, -1.0, math.inf, "1"])
def test_load_centerlines_refuses_bad_merge_tol(files, arch_files, merge_tol):
    with pytest.raises(ValueError, match="merge_tol"):
        load_centerlines(files / "good.vtp", merge_tol=merge_tol)


# =========================================================================== VesselMesh.from_file
FROM_FILE_SUFFIXES = (".stl", ".obj", ".ply", ".vtk", ".vtu", ".vtp")


@SOME
@given(suffix=st.sampled_from(FROM_FILE_SUFFIXES), m=faces_mutation)
def test_from_file_on_open_non_manifold_inside_out_meshes(files, box, suffix, m):
    faces = mutate_faces(box[1], *m)
    if not len(faces):
        return
    path = files / f"vessel_mutated{suffix}"
    write_mesh(path, box[0], faces)
    try:
        vessel = VesselMesh.from_file(path)
    except ValueError as e:
        assert str(e).startswith("vessel mesh"), e  # the core's validation names the defect
    else:
        assert vessel.volume_mm3 == pytest.approx(20 * 20 * 400)  # outward, flipped if need be


@FEW
@given(suffix=st.sampled_from([".vtk", ".vtu", ".vtp"]), vertex=st.integers(0, 7), value=NON_FINITE)
def test_from_file_refuses_non_finite_vertices(files, box, suffix, vertex, value):
    v = box[0].copy()
    v[vertex, 2] = value
    path = files / f"vessel_non_finite{suffix}"
    write_mesh(path, v, box[1])
    with pytest.raises(ValueError, match="non-finite"):
        VesselMesh.from_file(path)


def corrupt(kind, good: bytes) -> bytes:
    if kind == "empty":
        return b""
    if kind == "truncated":
        return good[: len(good) // 2]
    return np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes()  # garbage


@pytest.mark.parametrize("suffix,kind", [(s, k) for s in FROM_FILE_SUFFIXES for k in ("empty", "truncated", "garbage")])
def test_from_file_of_an_unreadable_file_names_the_file_or_the_defect(files, box, suffix, kind):
    path = files / f"unreadable_{kind}{suffix}"
    path.write_bytes(corrupt(kind, good_bytes(files, box, suffix)))
    with pytest.raises(ValueError) as e:
        VesselMesh.from_file(path)
    assert str(path) in str(e.value) or str(e.value).startswith("vessel mesh"), e.value


def test_from_file_obj_with_a_face_index_out_of_range(files):
    path = files / "bad_index.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99\n")
    with pytest.raises(ValueError, match="out of range|bad_index"):
        VesselMesh.from_file(path)


@pytest.mark.parametrize("text", [
    '<VTKFile type="PolyData"><PolyData><Piece NumberOfPoints="3"></Piece></PolyData></VTKFile>',
    '<VTKFile type="PolyData"><PolyData><Piece NumberOfPoints="5"><Points><DataArray type="Float64" '
    'NumberOfComponents="3" format="ascii">0 0 0 1 0 0 0 1 0</DataArray></Points></Piece></PolyData></VTKFile>'])
def test_from_file_vtp_with_inconsistent_pieces(files, text):
    path = files / "inconsistent.vtp"
    path.write_text(text)
    with pytest.raises(ValueError, match="inconsistent.vtp"):
        VesselMesh.from_file(path)


def test_from_file_stl_claiming_four_billion_triangles_is_quick(files):
    path = files / "huge_count.stl"
    path.write_bytes(b"\0" * 80 + struct.pack("<I", 2**32 - 1) + b"\0" * 100)
    with pytest.raises(Exception):  # any error, but at once (no 200 GB allocation)
        VesselMesh.from_file(path)


# =========================================================================== bindings: VesselMesh / VesselSdf
def point_arrays(finite: bool):
    elements = st.floats(-1.0, 1.0) if finite else st.floats(allow_nan=True, allow_infinity=True, width=64)
    return hnp.arrays(np.float64, hnp.array_shapes(min_dims=0, max_dims=3, max_side=5), elements=elements)


def views(a: np.ndarray):
    """The array as a C copy, a Fortran copy and a strided (non-contiguous) view."""
    wide = np.repeat(a, 2, axis=-1) if a.ndim else a
    return [np.ascontiguousarray(a), np.asfortranarray(a), wide[..., ::2] if a.ndim else a]


@SOME
@given(points=point_arrays(finite=False))
def test_sdf_sample_any_array(box_sdf, points):
    ok_shape = points.shape == (3,) or (points.ndim == 2 and points.shape[1] == 3)
    results = []
    for p in views(points):
        if not ok_shape:
            with pytest.raises(ValueError, match=r"points must have shape \(3,\) or \(N, 3\)"):
                box_sdf.sample(p)
            continue
        value, grad, in_band = box_sdf.sample(p)
        value, grad, in_band = np.atleast_1d(value), np.atleast_2d(grad), np.atleast_1d(in_band)
        # NaN / inf points read as far outside: nothing non-finite comes out
        assert np.all(np.isfinite(value)) and np.all(np.isfinite(grad))
        assert np.all(np.abs(value) <= _core.VesselSdf.FAR_VALUE)
        bad = ~np.isfinite(np.atleast_2d(p)).all(axis=1)
        assert np.all(~in_band[bad]) and np.all(value[bad] == -_core.VesselSdf.FAR_VALUE)
        results.append(value)
    for r in results[1:]:
        np.testing.assert_array_equal(r, results[0])  # memory layout does not matter


@SOME
@given(points=point_arrays(finite=False), query=st.sampled_from(["signed_distance", "closest", "contains"]))
def test_exact_mesh_queries_any_array(box_vessel, box_sdf, points, query):
    ok_shape = points.shape == (3,) or (points.ndim == 2 and points.shape[1] == 3)
    for fn in (getattr(box_vessel.core, query), box_sdf.sample_exact):
        if not ok_shape or not np.all(np.isfinite(points)):
            with pytest.raises(ValueError, match="points must"):
                fn(points)
        else:
            out = fn(views(points)[2])
            for o in out if isinstance(out, tuple) else (out,):
                assert np.all(np.isfinite(np.asarray(o, dtype=float)))


@SOME
@given(vertices=st.one_of(point_arrays(finite=True), hnp.arrays(np.float64, (8, 3), elements=ANY_FLOAT)),
       faces=st.one_of(*(hnp.arrays(dtype, hnp.array_shapes(min_dims=0, max_dims=3, max_side=14), elements=elements)
                         for dtype, elements in ((np.int64, st.integers(-2, 9)), (np.uint8, st.integers(0, 9)),
                                                 (np.float64, st.floats(0, 9)), (np.bool_, st.booleans())))))
def test_core_vessel_mesh_any_arrays(vertices, faces):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the bindings cast what they are given
        try:
            m = _core.VesselMesh(vertices, faces)
        except ValueError as e:
            assert names(e, "vertices", "faces", "vessel mesh"), e
        else:  # a valid closed surface
            assert m.num_faces >= 4 and m.volume > 0 and np.all(np.isfinite(m.vertices))


def test_core_vessel_mesh_takes_non_contiguous_arrays(box):
    v, f = box
    ref = _core.VesselMesh(v, f).volume
    for vv, ff in zip(views(v), views(f)):
        assert _core.VesselMesh(vv, ff).volume == pytest.approx(ref)


@pytest.mark.parametrize("dtype", [np.complex128, np.dtype("U8"), np.dtype("S8"), object])
def test_core_vessel_mesh_refuses_complex_and_string_vertices(box, box_vessel, box_sdf, dtype):
    # force-casting would drop the imaginary part or parse the strings, silently
    v, f = box
    with pytest.raises(TypeError, match=r"vertices must be an array of real numbers, got dtype"):
        _core.VesselMesh(v.astype(dtype), f)
    points = np.zeros((2, 3)).astype(dtype)
    for query in (box_vessel.core.signed_distance, box_vessel.core.closest, box_sdf.sample):
        with pytest.raises(TypeError, match=r"points must be an array of real numbers, got dtype"):
            query(points)


def test_core_vessel_mesh_takes_integer_and_bool_arrays(box):
    v, f = box
    ref = _core.VesselMesh(v, f)
    assert _core.VesselMesh(v.astype(np.int64), f).volume == ref.volume  # the box's corners are integers (mm)
    assert ref.contains(np.zeros(3, dtype=np.int32)) and ref.contains(np.zeros(3, dtype=bool))


# Beyond 1e9 bounding-box diagonals (4e8 m for the box) the core answers without FCL, whose face choice
# fails some 1e14 diagonals out (3.5e13 m: signed_distance([1e15, 0, 0]) read +1e15, inside). Either
# side of that threshold the answer is the distance to the box's +x face at x = 10 mm.
@pytest.mark.parametrize("x", [1e3, 1e8, 1e10, 1e15, 1e155, 1e300])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_exact_queries_of_far_points_are_outside_and_finite(box_vessel, box_sdf, x, sign):
    p = [sign * x, 0.0, 0.0]
    expected = x - 0.01  # m
    for value, grad in (box_vessel.core.signed_distance(p), box_sdf.sample_tree(p)[:2], box_sdf.sample_exact(p)[:2]):
        assert value == pytest.approx(-expected, rel=1e-14)
        # back towards the wall: within the angle the box (0.2 m half-length) subtends, and the
        # distances to its points are equal to rounding well before the far path takes over
        np.testing.assert_allclose(grad, [-sign, 0.0, 0.0], rtol=0, atol=0.21 / x)
    distance, point, face = box_vessel.core.closest(p)
    assert distance == pytest.approx(expected, rel=1e-14) and point[0] == pytest.approx(sign * 0.01)
    assert 0 <= face < box_vessel.core.num_faces
    assert not box_vessel.core.contains(p)


def test_exact_queries_of_the_farthest_points_stay_finite(box_vessel, box_sdf):
    big = np.finfo(float).max
    points = np.array([[big, big, big], [-big, big, -big], [big, 0.0, 0.0]])
    values, grads = box_vessel.core.signed_distance(points)
    assert np.all(np.isfinite(grads)) and np.allclose(np.linalg.norm(grads, axis=1), 1.0)
    assert list(values) == [-big, -big, pytest.approx(-big)]  # |p| overflows a double: the largest one
    assert np.array_equal(box_sdf.sample_tree(points)[0], values)
    assert not np.any(box_vessel.core.contains(points))


# =========================================================================== bindings: Rod
@pytest.fixture(scope="module")
def rod():
    return Rod(WireSpec.straight_sample(0.1), 10)  # 11 nodes


ARRAY_ARGS = {  # method -> (call, argument name, required shape)
    "set_force": (lambda r, a: r.set_force(3, a), "force", (3,)),
    "set_moment": (lambda r, a: r.set_moment(3, a), "moment", (3,)),
    "set_gravity": (lambda r, a: r.set_gravity(a), "gravity", (3,)),
    "clamp_position": (lambda r, a: r.clamp(0, position=a), "position", (3,)),
    "set_state_positions": (lambda r, a: r.set_state(a, r.orientations), "positions", (11, 3)),
    "set_state_velocities": (lambda r, a: r.set_state(r.positions, r.orientations, velocities=a),
                             "velocities", (11, 3)),
    "set_state_angular": (lambda r, a: r.set_state(r.positions, r.orientations, angular_velocities=a),
                          "angular_velocities", (11, 3)),
}


@SOME
@given(method=st.sampled_from(sorted(ARRAY_ARGS)), data=st.data())
def test_rod_array_arguments(rod, method, data):
    call, name, shape = ARRAY_ARGS[method]
    a = data.draw(st.one_of(
        hnp.arrays(np.float64, st.sampled_from([shape, (2,), (4,), (1, 3), (3, 1), (11, 2), (10, 3), (0, 3), ()])),
        hnp.arrays(np.float64, shape, elements=ANY_FLOAT)))
    rod.reset()
    rod.clear_loads()
    try:
        for v in views(a):
            call(rod, v)
    except ValueError as e:
        assert name in str(e) and (a.shape != shape or not np.all(np.isfinite(a))), e
    else:
        assert a.shape == shape and np.all(np.isfinite(a))
    assert np.all(np.isfinite(rod.positions))


@FEW
@given(q=hnp.arrays(np.float64, st.sampled_from([(4,), (3,), (1, 4)]), elements=ANY_FLOAT))
def test_rod_clamp_orientation(rod, q):
    unit = q.shape == (4,) and np.all(np.isfinite(q)) and abs(np.linalg.norm(q) - 1) <= 1e-6
    if unit:
        rod.clamp(0, orientation=q)
    else:
        with pytest.raises(ValueError, match="orientation"):
            rod.clamp(0, orientation=q)


@FEW
@given(n=st.integers(0, 6), nan=st.booleans())
def test_rod_from_rest_shape_arrays(n, nan):
    material = _core.Section(length=1.0, radius=0.445e-3, youngs_modulus=60e9)
    x = np.zeros((n, 3))
    x[:, 0] = np.linspace(0.0, 0.1, n)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    if nan and n:
        x[n // 2, 1] = math.nan
    if n == 1:
        return  # see test_rod_from_rest_shape_with_one_node
    if n < 2 or nan:
        with pytest.raises(ValueError, match="positions|nodes"):
            Rod.from_rest_shape(x, q, material)
    else:
        for xv, qv in zip(views(x), views(q)):
            assert Rod.from_rest_shape(xv, qv, material).num_nodes == n


def test_rod_from_rest_shape_with_one_node():
    # one row of orientations is a (1, 4) matrix, not a (4,) vector
    material = _core.Section(length=1.0, radius=0.445e-3, youngs_modulus=60e9)
    with pytest.raises(ValueError, match="at least 2 nodes are needed, got 1"):
        Rod.from_rest_shape(np.zeros((1, 3)), np.array([[1.0, 0.0, 0.0, 0.0]]), material)
    with pytest.raises(ValueError, match=r"orientations must have shape \(1, 4\), got \(4,\)"):
        Rod.from_rest_shape(np.zeros((1, 3)), np.array([1.0, 0.0, 0.0, 0.0]), material)


@pytest.mark.parametrize("dtype", [np.complex128, np.dtype("U8"), object])
def test_rod_array_arguments_refuse_non_real_dtypes(rod, dtype):
    with pytest.raises(TypeError, match="force must be an array of real numbers, got dtype"):
        rod.set_force(3, np.zeros(3).astype(dtype))
    with pytest.raises(TypeError, match="positions must be an array of real numbers, got dtype"):
        rod.set_state(rod.positions.astype(dtype), rod.orientations)


@pytest.mark.parametrize("value", [-1.0, -1e-300, math.nan, math.inf, -math.inf])
def test_rod_damping_rate_is_checked(value):
    r = Rod(WireSpec.straight_sample(0.1), 4)
    r.damping_rate = 2.5
    with pytest.raises(ValueError, match=r"damping_rate must be a finite number >= 0 \(1/s\), got"):
        r.damping_rate = value
    assert r.damping_rate == 2.5  # the refused value was not taken
    with pytest.raises(TypeError, match="damping_rate must be a number, got 'x'"):
        r.damping_rate = "x"
    r.damping_rate = 0  # no drag is allowed
    assert r.damping_rate == 0.0


def run_limited(code: str, timeout: float, memory_bytes: int | None = None):
    """Run ``code`` in a fresh interpreter (a hang or an OOM must not take pytest with it)."""
    pre = ""
    if memory_bytes:
        pre = f"import resource; resource.setrlimit(resource.RLIMIT_AS, ({memory_bytes}, {memory_bytes}))\n"
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    try:
        return subprocess.run([sys.executable, "-c", pre + code], capture_output=True, text=True,
                              timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        return None


CHECK = "\ntry:\n    {call}\nexcept ValueError as e:\n    print('VALUE_ERROR', e)\n"


# In a fresh interpreter under a 2 GB limit: without the bound (100 000 elements, rod.hpp kMaxElements)
# Rod(spec, 10**7) would allocate ~50 GB (about 5 KB a node) and be OOM-killed.
MANY_ELEMENTS = {
    "num_elements must be <= 100000": "Rod(WireSpec.straight_sample(0.1), 10**7)",
    "section 0.*num_elements must lie in \\[0, 100000\\], got 10000000":
        "_core.Section(length=0.1, radius=4e-4, youngs_modulus=6e10, num_elements=10**7)",
    "num_elements add up to 100002, more than the 100000":
        "Rod(WireSpec([_core.Section(length=0.1, radius=4e-4, youngs_modulus=6e10, num_elements=50001)] * 2))",
    "at most 100001 nodes \\(100000 elements\\), got 200000":
        "Rod.from_rest_shape(np.c_[np.linspace(0, 1, 200000), np.zeros((200000, 2))], np.tile([1.0, 0, 0, 0], "
        "(200000, 1)), _core.Section(length=1.0, radius=4e-4, youngs_modulus=6e10))",
}


@pytest.mark.parametrize("message", sorted(MANY_ELEMENTS))
def test_rod_with_absurdly_many_elements_is_refused(message):
    out = run_limited("import numpy as np\nfrom endoarch import _core\nfrom endoarch.sim import Rod, WireSpec"
                      + CHECK.format(call=MANY_ELEMENTS[message]), timeout=120, memory_bytes=2 << 30)
    assert out is not None and re.search("VALUE_ERROR .*" + message, out.stdout), out


def test_rod_static_solve_with_absurdly_many_load_steps_is_refused():
    # a fresh interpreter: without the bound, load_steps=10**9 runs for hours
    out = run_limited("from endoarch.sim import Rod, WireSpec\nr = Rod(WireSpec.straight_sample(0.1), 10)\n"
                      "r.clamp(0)" + CHECK.format(call="r.solve_static(load_steps=10**9)"), timeout=120)
    assert out is not None and "VALUE_ERROR load_steps must be <= 1000, got 1000000000" in out.stdout, out
    r = Rod(WireSpec.straight_sample(0.1), 10)
    r.clamp(0)
    with pytest.raises(ValueError, match="load_steps must be <= 1000, got 1001"):
        r.solve_static(load_steps=1001)


# =========================================================================== Simulation (mm wrapper)
SCALAR = st.one_of(ANY_FLOAT, st.integers(-10**20, 10**20), JUNK,
                   hnp.arrays(np.float64, st.sampled_from([(2,), (1,), (0,)])))


def is_real(v) -> bool:
    return not isinstance(v, (bool, str, bytes)) and np.ndim(v) == 0 and np.asarray(v).dtype.kind in "iuf"


@SOME
@given(speed=SCALAR, spin=SCALAR, duration=st.one_of(SCALAR, st.floats(1e-3, 0.5)))
def test_simulation_step_scalars(sim, speed, spin, duration):
    sim.reset()
    try:
        sim.step(speed, spin, duration)
    except (TypeError, ValueError) as e:
        assert names(e, "speed", "duration"), e
        assert not (is_real(speed) and is_real(spin) and is_real(duration)
                    and all(math.isfinite(float(v)) for v in (speed, spin, duration)) and float(duration) > 0), e
    except _core.SimulationError as e:  # a legitimate failed step: state of the step's start
        assert np.all(np.isfinite(sim.wire_positions())), e
    else:
        assert np.all(np.isfinite(sim.wire_positions())) and math.isfinite(sim.inserted_length)


@SOME
@given(length=SCALAR, rotation=SCALAR)
def test_simulation_reset_scalars(sim, length, rotation):
    try:
        sim.reset(length, rotation)
    except (TypeError, ValueError) as e:
        assert names(e, "inserted_length", "rotation"), e
    else:
        assert np.all(np.isfinite(sim.wire_positions())) and 0 <= sim.inserted_length <= sim.total_length
    sim.reset()


SIM_KWARGS = ["friction", "substeps", "max_translation_speed", "max_rotation_speed", "tip_element_length",
              "shaft_element_length", "tip_point_spacing", "tip_point_length", "shaft_point_spacing",
              "damping_rate", "sdf_spacing", "max_iterations", "step_tolerance", "max_backtracks",
              "max_bisections", "normal_stiffness", "tangential_stiffness", "alarm_distance", "curvature_range",
              "max_insertion_force", "snap_damping_rate", "patient_iterations"]


@SOME
@given(name=st.sampled_from(SIM_KWARGS),
       value=st.one_of(NON_FINITE, st.floats(-1e3, 0), st.integers(-3, 0), JUNK, st.integers(2**31, 2**70)))
def test_simulation_keyword_arguments(box_vessel, name, value):
    if name == "sdf_spacing" and is_real(value) and value > 10:
        return  # test_simulation_with_a_coarse_field
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        try:
            Simulation(WireSpec.jtip_paper(), box_vessel, [0.0, 0.0, -190.0], [0.0, 0.0, 1.0], **{name: value})
        except (TypeError, ValueError) as e:
            assert names(e, name), e


@SOME
@given(which=st.sampled_from(["insertion_point", "insertion_direction"]),
       value=st.one_of(hnp.arrays(np.float64, hnp.array_shapes(min_dims=0, max_dims=2, max_side=4), elements=ANY_FLOAT),
                       st.lists(JUNK, max_size=4), JUNK))
def test_simulation_insertion_arguments(box_vessel, which, value):
    args = {"insertion_point": [0.0, 0.0, -190.0], "insertion_direction": [0.0, 0.0, 1.0], which: value}
    try:
        s = Simulation(WireSpec.jtip_paper(), box_vessel, args["insertion_point"], args["insertion_direction"])
    except (TypeError, ValueError) as e:
        assert names(e, which), e
    else:
        assert np.all(np.isfinite(s.wire_positions())) and np.isclose(np.linalg.norm(s.insertion_direction), 1)


def test_simulation_with_a_coarse_field(box):
    # unchecked, a 50 mm grid in the 20 mm box read the insertion point as outside the lumen
    vessel = VesselMesh.from_mm(*box)
    with pytest.raises(ValueError, match=r"sdf_spacing 50 mm: spacing_mm must be <= min\(band_mm, band_outside_mm\) = 1 mm"):
        Simulation(WireSpec.jtip_paper(), vessel, [0.0, 0.0, -190.0], [0.0, 0.0, 1.0], sdf_spacing=50.0)


def test_field_spacing_is_bounded_by_the_thinner_band(box_vessel):
    with pytest.raises(ValueError, match=r"spacing_mm must be <= min\(band_mm, band_outside_mm\) = 0.5 mm, got 0.6 mm"):
        box_vessel.distance_field(spacing_mm=0.6, band_mm=2.0, band_outside_mm=0.5)
    with pytest.raises(ValueError, match=r"spacing must be <= min\(band, band_outside\) = 0.0005 m, got 0.0006 m"):
        _core.VesselSdf(box_vessel.core, spacing=6e-4, band=2e-3, band_outside=5e-4)
    # at the bound the field still resolves its band: 0.6 mm inside the box's +x wall (x = 10 mm)
    sdf = _core.VesselSdf(box_vessel.core, spacing=1e-3, band=2e-3, band_outside=1e-3)
    value, _, in_band = sdf.sample([9.4e-3, 0.3e-3, 0.1e-3])
    assert in_band and value == pytest.approx(0.6e-3, abs=0.1e-3)


@pytest.mark.parametrize("direction", [[1e-320, 0.0, 0.0], [1e300, 1e300, 1e300]])
def test_simulation_direction_of_extreme_magnitude_is_normalised(box_vessel, direction):
    s = Simulation(WireSpec.jtip_paper(), None, [0.0, 0.0, -190.0], direction)
    assert np.isclose(np.linalg.norm(s.insertion_direction), 1.0)


@pytest.mark.parametrize("wire", [None, "jtip", object(), 5])
def test_simulation_wire_spec_type(box_vessel, wire):
    with pytest.raises(TypeError, match="wire_spec"):
        Simulation(wire, box_vessel, [0.0, 0.0, -190.0], [0.0, 0.0, 1.0])


def test_simulation_step_with_a_vanishing_duration(sim):
    # 1 / dt^2 of the smallest bisected substep would overflow: a ValueError naming duration,
    # and the simulation steps on as before.
    sim.reset()
    with pytest.raises(ValueError, match=r"duration must be at least .* got 1e-300 s"):
        sim.step(40.0, 0.0, duration=1e-300)
    sim.step(40.0, 0.0, duration=1e-150)
    assert np.all(np.isfinite(sim.wire_positions()))
