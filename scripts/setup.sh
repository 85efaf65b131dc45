#!/usr/bin/env bash
# Installs everything endoarch needs on a fresh Debian 12 machine, then the package itself.
#
#   Debian (apt-get): Eigen 3, FCL, SuiteSparse (CHOLMOD), GoogleTest, g++, cmake, and, when the
#     environment is built on Debian's own Python, python3-venv and python3-dev (Debian ships that
#     interpreter without venv's pip and without the headers the extension is compiled against).
#   Python: into a virtual environment, never into a system interpreter (Debian marks its python3
#     as externally managed, PEP 668, and pip refuses to install there):
#       - the active one, if any ($VIRTUAL_ENV from a venv, $CONDA_PREFIX from conda);
#       - otherwise .venv in the project, created with ${PYTHON:-python3} (pyenv, Debian's python3).
#     There: torch==2.13.0 where torch is missing (an unpinned torch pulls a multi-GB CUDA build),
#     then `pip install .[test,ray]`, which compiles the C++ core and the pybind11 module (the ray
#     extra: Ray, for backend=ray and its tests; `pip install .` alone leaves it out).
#   .venv always names the environment installed into (a link to the active one where that was
#   used), so `.venv/bin/endoarch-train` and scripts/run_tests.sh find it either way.
#
# `bash scripts/setup.sh --which` prints the environment it would install into and exits.
set -euo pipefail
cd "$(dirname "$0")/.."
project=$(pwd -P)

fail() { echo "[setup] error: $*" >&2; exit 1; }

# ---- which environment ---------------------------------------------------------------------
active=""
if [ -n "${VIRTUAL_ENV:-}" ]; then
  active=$VIRTUAL_ENV
elif [ -n "${CONDA_PREFIX:-}" ]; then
  active=$CONDA_PREFIX
fi
if [ -n "$active" ]; then
  [ -x "$active/bin/python" ] || fail "the active environment $active has no bin/python"
  active=$(cd "$active" && pwd -P)
fi

if [ -n "$active" ]; then
  target=$active
else
  target=$project/.venv
fi

if [ "${1:-}" = "--which" ]; then
  echo "$target"
  exit 0
fi
[ $# -eq 0 ] || fail "unknown argument '$1' (the only option is --which)"

# .venv must not be a second, different environment: the README's commands run .venv's programs.
if [ -n "$active" ] && [ "$active" != "$project/.venv" ] && [ -e .venv ] && [ ! -L .venv ]; then
  fail "an environment is active ($active) but .venv is a different one; deactivate it to use .venv, or remove .venv"
fi

# The interpreter a new .venv is made from, and whether it is Debian's own (prefix /usr).
base_python=""
if [ -z "$active" ] && [ ! -x .venv/bin/python ]; then
  base_python=${PYTHON:-python3}
  command -v "$base_python" >/dev/null 2>&1 || fail "no Python interpreter '$base_python' (set PYTHON=/path/to/python3)"
fi
debian_python=0
if [ -n "$base_python" ]; then
  prefix=$("$base_python" -c "import sys; print(sys.base_prefix)")
  [ "$prefix" = "/usr" ] && debian_python=1
fi

# ---- Debian packages -----------------------------------------------------------------------
packages="libeigen3-dev libfcl-dev libsuitesparse-dev libgtest-dev g++ cmake"
[ "$debian_python" -eq 1 ] && packages="$packages python3-venv python3-dev"
missing=""
for p in $packages; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
if [ -n "$missing" ]; then
  sudo=""
  if [ "$(id -u)" -ne 0 ]; then
    command -v sudo >/dev/null 2>&1 || fail "Debian packages missing:$missing (install them as root, or install sudo)"
    sudo="sudo"
  fi
  echo "[setup] apt-get install:$missing"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq $missing >/dev/null
fi

# ---- the environment -----------------------------------------------------------------------
if [ -n "$active" ]; then
  echo "[setup] installing into the active environment $active"
  if [ "$active" != "$project/.venv" ]; then
    ln -sfn "$active" .venv
  fi
elif [ ! -x .venv/bin/python ]; then
  echo "[setup] creating .venv with $(command -v "$base_python") ($("$base_python" --version 2>&1))"
  rm -rf .venv
  "$base_python" -m venv .venv || fail "could not create .venv with $base_python (on Debian: apt-get install python3-venv)"
else
  echo "[setup] installing into .venv"
fi
python=$project/.venv/bin/python
"$python" -c "import sys; sys.exit(sys.prefix == sys.base_prefix and not '${CONDA_PREFIX:-}')" \
  || fail "$python is not a virtual environment's interpreter"

if ! "$python" -c "import torch" >/dev/null 2>&1; then
  echo "[setup] pip install torch==2.13.0"
  "$python" -m pip install -q torch==2.13.0
fi
echo "[setup] pip install .[test,ray] (compiles the C++ core; a few minutes on 2 cores)"
"$python" -m pip install -q ".[test,ray]"
echo "[setup] done: programs in .venv/bin (endoarch-train, endoarch-eval, ...); 'source .venv/bin/activate' puts them on PATH"
