#!/usr/bin/env bash
# Install headless Chromium (Debian's `chromium` package) for the viewer's browser test
# (test/test_viewer.py): it loads the `trussbot view` page and checks a screenshot.
#
#   bash scripts/install-browser.sh        # no-op when chromium is on PATH
#
# Optional: without Chromium that test is skipped with a message. Needs apt-get and root
# (or sudo without a password). scripts/run-tests.sh runs it when CI is set, or when chromium
# is missing and apt-get is usable.
set -euo pipefail

for b in chromium chromium-browser; do
  if command -v "$b" >/dev/null; then
    echo "[install-browser] $b present: $("$b" --version 2>/dev/null | head -1)"
    exit 0
  fi
done
command -v apt-get >/dev/null || { echo "[install-browser] no apt-get: install Chromium by hand to run the browser test" >&2; exit 1; }
SUDO=()
if [[ "$(id -u)" != 0 ]]; then
  if sudo -n true 2>/dev/null; then SUDO=(sudo -n); else
    echo "[install-browser] not root and no password-less sudo: skipping" >&2; exit 1
  fi
fi
export DEBIAN_FRONTEND=noninteractive
echo "[install-browser] apt-get install chromium (~1-2 min)"
"${SUDO[@]}" apt-get update -qq
"${SUDO[@]}" apt-get install -y -qq --no-install-recommends chromium >/dev/null
chromium --version 2>/dev/null | head -1
