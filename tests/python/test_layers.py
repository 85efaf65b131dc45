"""The package's layers hold: the import contract of pyproject.toml ([tool.importlinter]: cli > rl >
control > envs > sim > anatomy, the simulator independent of the anatomy, no import circles) is kept
by the endoarch that these tests import, and the environment is registered with gymnasium once."""

import ast
import os
import subprocess
import sys
from pathlib import Path

import endoarch

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = Path(endoarch.__file__).resolve().parent

# lint-imports through the interpreter running the tests (its console script need not be on PATH);
# --no-cache: nothing is written into the repository.
_LINT = "import sys; from importlinter.cli import lint_imports_command; lint_imports_command()"


def test_import_contract_is_kept():
    # check the endoarch under test (the source tree or the installed copy), not another one on the path
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(PACKAGE.parent), os.environ.get("PYTHONPATH", "")]),
               NO_COLOR="1", COLUMNS="200")
    proc = subprocess.run([sys.executable, "-c", _LINT, "--no-cache", str(ROOT / "pyproject.toml")], cwd=ROOT,
                          env=env, capture_output=True, text=True)
    out = proc.stdout + proc.stderr
    assert "No module named 'importlinter'" not in out, \
        "import-linter is missing: it is in the test extra (pip install -e .[test] or pip install import-linter)"
    broken = out[out.find("Broken contracts"):] if "Broken contracts" in out else out
    assert proc.returncode == 0, "the import contract of pyproject.toml is broken:\n" + broken
    assert "0 broken" in out, out


def test_the_env_is_registered_once():
    # every gymnasium registration (a register(..., entry_point=...) call) in the package's source
    calls = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Call) and any(k.arg == "entry_point" for k in node.keywords):
                name = node.func.attr if isinstance(node.func, ast.Attribute) else getattr(node.func, "id", "")
                if name == "register":
                    calls.append(f"{path.relative_to(PACKAGE)}:{node.lineno}")
    assert len(calls) == 1, f"the env is registered at {calls}: once, in endoarch/__init__.py, is enough"
