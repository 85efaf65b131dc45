"""Type stubs of the compiled module: writes python/endoarch/_core.pyi with pybind11-stubgen (the
``test`` extra installs it) from the ``endoarch._core`` this interpreter imports; ``--check``
compares instead and exits 1 if the checked-in file differs (tests/python/test_stubs.py runs the
same comparison, so a binding changed without its stubs fails the tests).

    PYTHONPATH=python python scripts/gen_stubs.py [--check]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

STUBS = Path(__file__).resolve().parent.parent / "python" / "endoarch" / "_core.pyi"


def generate() -> str:
    """The stubs of ``endoarch._core`` as pybind11-stubgen writes them."""
    with tempfile.TemporaryDirectory() as out:
        subprocess.run([sys.executable, "-m", "pybind11_stubgen", "endoarch._core", "--exit-code", "-o", out],
                       check=True, capture_output=True, text=True)
        return (Path(out) / "endoarch" / "_core.pyi").read_text()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="compare with the checked-in stubs instead of writing them")
    args = ap.parse_args()
    text = generate()
    if args.check:
        if not STUBS.is_file() or STUBS.read_text() != text:
            sys.exit(f"{STUBS} is out of date: run python scripts/gen_stubs.py")
        print(f"{STUBS} is up to date")
    else:
        STUBS.write_text(text)
        print(f"wrote {STUBS}")


if __name__ == "__main__":
    main()
