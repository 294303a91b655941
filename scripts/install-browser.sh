#!/usr/bin/env bash
# Install Debian's chromium for the real-browser tests (tests/browser), idempotently.
# The package never downloads a browser itself (no `playwright install`): playwright drives
# /usr/bin/chromium through `executable_path`. Needs root (apt-get); prints what it did.
set -euo pipefail
CHROMIUM=/usr/bin/chromium
if [ -x "$CHROMIUM" ]; then
  echo "[install-browser] $CHROMIUM already present: $("$CHROMIUM" --version 2>/dev/null || echo 'version unknown')"
  exit 0
fi
if [ "$(id -u)" -ne 0 ]; then
  SUDO=sudo
  command -v sudo >/dev/null || { echo "[install-browser] need root (or sudo) to apt-get install chromium" >&2; exit 1; }
else
  SUDO=
fi
echo "[install-browser] $CHROMIUM missing: apt-get update && apt-get install -y chromium"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -q
$SUDO apt-get install -y -q chromium
echo "[install-browser] installed: $("$CHROMIUM" --version 2>/dev/null || echo "$CHROMIUM")"
