#!/usr/bin/env bash
# The test command (README): installs what it needs, then runs the default suite in the CI
# Hypothesis profile. Extra arguments go to pytest (e.g. `scripts/test.sh -m slow`).
# EED_TEST_EXTRAS picks the extras installed (default "test"; CI uses "test,ray" so that the
# real-Ray sweep test runs instead of skipping).
source "$(dirname "$0")/_venv.sh" "${EED_TEST_EXTRAS:-test}"
# Debian's chromium for the real-browser tests (tests/browser); without it they skip, saying why.
bash scripts/install-browser.sh || echo "[eed] chromium could not be installed: browser tests will skip" >&2
export HYPOTHESIS_PROFILE="${HYPOTHESIS_PROFILE:-ci}"
export EED_FAST=1
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
python -m pytest "$@"
