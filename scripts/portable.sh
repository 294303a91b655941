#!/usr/bin/env bash
# Runs a command with the floating point of the AVX2 VMs on which the committed rows were measured,
# so that a CPU with AVX-512 repeats them bit for bit (eed/reproduce/portable.py says what and why).
# usage: bash scripts/portable.sh eed reproduce fig9 --attempts 1 --samples 480
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# the interpreter: EED_PYTHON (the tests pass their own), else the project's .venv, else python3
PY="${EED_PYTHON:-$ROOT/.venv/bin/python}"
[ -x "$PY" ] || PY="$(command -v python3 || command -v python)"
eval "$("$PY" -m eed.reproduce.portable)"
# numba's cache keeps kernels per CPU name and features; a directory of their own keeps them apart
export NUMBA_CACHE_DIR="${NUMBA_CACHE_DIR:-$ROOT/.numba-portable}"
export PATH="$(dirname "$PY"):$PATH"
exec "$@"
