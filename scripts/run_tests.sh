#!/usr/bin/env bash
# All tests: the C++ solver tests (GoogleTest via ctest) and the Python tests (pytest) against the
# package installed in .venv (the environment scripts/setup.sh installed into). Run setup first.
set -euo pipefail
cd "$(dirname "$0")/.."
python=$(pwd -P)/.venv/bin/python
if [ ! -x "$python" ]; then
  echo "[tests] error: no .venv/bin/python: run 'bash scripts/setup.sh' first" >&2
  exit 1
fi

generator=""
command -v ninja >/dev/null 2>&1 && generator="-G Ninja"
cmake -S . -B build/ctest $generator -DCMAKE_BUILD_TYPE=Release -DENDOARCH_BUILD_TESTS=ON >/dev/null
cmake --build build/ctest --parallel "$(nproc)"
ctest --test-dir build/ctest --output-on-failure

# pytest from the repository root imports the installed endoarch (python/ is not on sys.path).
# The Ray tests run in a pytest process of their own: they start a local Ray (its own processes
# and session) in the test process, which the rest of the suite then need not share.
"$python" -m pytest tests/python -q --ignore=tests/python/test_rl_ray.py
"$python" -m pytest tests/python/test_rl_ray.py -q
