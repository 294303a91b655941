# Sourced by scripts/run.sh and scripts/test.sh: create .venv once and install the package into it.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
PY="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
  echo "[eed] creating .venv with $($PY --version)" >&2
  "$PY" -m venv .venv
fi
# shellcheck disable=SC1091
. .venv/bin/activate
stamp=.venv/.eed-installed-$1
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  echo "[eed] installing eed[$1] into .venv (first run only)" >&2
  python -m pip install -q --disable-pip-version-check -e ".[$1]"
  touch "$stamp"
fi
