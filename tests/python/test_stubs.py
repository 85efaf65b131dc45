"""The checked-in type stubs of the compiled module match the module, and the package ships them
(``py.typed`` and ``_core.pyi`` beside the installed ``endoarch``)."""

from __future__ import annotations

import importlib.util
import subprocess
from pathlib import Path

import pytest

import endoarch

ROOT = Path(__file__).resolve().parents[2]


def _gen_stubs():
    spec = importlib.util.spec_from_file_location("gen_stubs", ROOT / "scripts" / "gen_stubs.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_checked_in_stubs_are_those_of_the_module():
    pytest.importorskip("pybind11_stubgen", reason="pybind11-stubgen (the test extra) generates the stubs")
    gen = _gen_stubs()
    try:
        generated = gen.generate()
    except subprocess.CalledProcessError as e:
        pytest.fail(f"pybind11-stubgen failed: {e.stderr}")
    assert generated == gen.STUBS.read_text(), "python/endoarch/_core.pyi is out of date: run scripts/gen_stubs.py"
    # They describe the bound option classes field by field.
    assert "class SimulationOptions:" in generated and "def substeps(self) -> int:" in generated


def test_the_package_ships_its_type_information():
    package = Path(endoarch.__file__).parent
    assert (package / "py.typed").is_file()
    assert (package / "_core.pyi").is_file()
