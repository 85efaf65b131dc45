"""scripts/setup.sh picks a virtual environment, never a system interpreter: the active venv or
conda environment if any, otherwise the project's .venv (checked with --which, which installs
nothing)."""

import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SETUP = ROOT / "scripts" / "setup.sh"


def which(**env):
    base = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "CONDA_PREFIX")}
    return subprocess.run(["bash", str(SETUP), "--which"], env={**base, **env}, capture_output=True, text=True,
                          timeout=60)


def fake_env(path: Path) -> Path:
    (path / "bin").mkdir(parents=True)
    (path / "bin" / "python").symlink_to("/bin/true")
    return path


def test_no_active_environment_means_the_project_venv():
    r = which()
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == str(ROOT.resolve() / ".venv")


@pytest.mark.parametrize("variable", ["VIRTUAL_ENV", "CONDA_PREFIX"])
def test_an_active_environment_is_used(tmp_path, variable):
    env = fake_env(tmp_path / "env")
    r = which(**{variable: str(env)})
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == str(env.resolve())


def test_an_active_environment_without_python_is_refused(tmp_path):
    r = which(VIRTUAL_ENV=str(tmp_path))
    assert r.returncode != 0 and "has no bin/python" in r.stderr


def test_unknown_arguments_are_refused():
    r = subprocess.run(["bash", str(SETUP), "--frobnicate"], capture_output=True, text=True, timeout=60,
                       env={k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "CONDA_PREFIX")})
    assert r.returncode != 0 and "unknown argument" in r.stderr


def test_setup_never_installs_into_a_system_interpreter():
    text = SETUP.read_text()
    assert "--break-system-packages" not in text
    # every pip call goes through the environment's interpreter
    pip_lines = [line for line in text.splitlines()
                 if "pip install" in line and not line.lstrip().startswith(("#", "echo"))]
    assert pip_lines and all('"$python" -m pip' in line for line in pip_lines)
