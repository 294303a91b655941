#!/usr/bin/env bash
# The main job (README): installs what it needs, then learns to walk in the MuJoCo replica with the
# live browser view. Extra arguments go to `eed learn` (see `eed learn --help`).
source "$(dirname "$0")/_venv.sh" test
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
exec eed learn --view --out "runs/main-$(date +%Y%m%d-%H%M%S)" "$@"
