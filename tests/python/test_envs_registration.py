"""`import endoarch` alone registers the environment (lazily: nothing heavy is imported)."""

import subprocess
import sys


def test_import_endoarch_registers_the_env_lazily():
    code = ("import sys, endoarch, gymnasium; "
            "assert 'endoarch/AorticArchNav-v0' in gymnasium.registry; "
            "assert 'endoarch.envs' not in sys.modules and 'endoarch._core' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)
