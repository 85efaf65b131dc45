#!/usr/bin/env bash
# Installs everything endoarch needs on a fresh Debian 12 machine, then the package itself:
#   Debian: Eigen 3, FCL, SuiteSparse (CHOLMOD), GoogleTest, a C++ compiler;
#   Python: torch==2.13.0 (only where torch is missing: an unpinned torch pulls a multi-GB CUDA
#   build), then `pip install .[test]` (builds the C++ core and the pybind11 module).
set -euo pipefail
cd "$(dirname "$0")/.."

packages="libeigen3-dev libfcl-dev libsuitesparse-dev libgtest-dev g++ cmake"
missing=""
for p in $packages; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
if [ -n "$missing" ]; then
  sudo=""
  [ "$(id -u)" -ne 0 ] && sudo="sudo"
  echo "[setup] apt-get install:$missing"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq $missing >/dev/null
fi

python=${PYTHON:-python3}
if ! "$python" -c "import torch" >/dev/null 2>&1; then
  echo "[setup] pip install torch==2.13.0"
  "$python" -m pip install -q torch==2.13.0
fi
echo "[setup] pip install .[test] (compiles the C++ core; a few minutes on 2 cores)"
"$python" -m pip install -q ".[test]"
echo "[setup] done"
