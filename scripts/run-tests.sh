#!/usr/bin/env bash
# Set up (scripts/setup.sh, ~1 s when warm) and run the test suite.
#
#   bash scripts/run-tests.sh [pytest args...]     e.g.  -k roundtrip   or   -x test/test_x.py
#
# Environment:
#   TRUSSBOT_LINT=strict|warn|off   ruff check + mypy (trussbot_core trussbot_ros strict, bench tools): fail the run on findings (default),
#                                   report only, or skip
#   TRUSSBOT_SKIP_COLCON=1          skip the colcon workspace build test (~25 s)
#   TRUSSBOT_BROWSER=auto|off       auto (default): install headless Chromium for the viewer's
#                                   browser test (scripts/install-browser.sh) when CI is set, or
#                                   when it is missing and apt-get is usable as root; off: never
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
# setup.sh, PY, and DDS kept on this machine (test/conftest.py also gives each pytest process
# its own ROS_DOMAIN_ID)
source scripts/env.sh

if [[ "${TRUSSBOT_BROWSER:-auto}" != "off" ]] && ! command -v chromium >/dev/null && ! command -v chromium-browser >/dev/null; then
  if [[ -n "${CI:-}" ]] || { command -v apt-get >/dev/null && [[ "$(id -u)" == 0 ]]; }; then
    bash scripts/install-browser.sh || echo "run-tests: no Chromium; the viewer's browser test will be skipped" >&2
  fi
fi

LINT="${TRUSSBOT_LINT:-strict}"
lint_failed=0
if [[ "$LINT" != "off" ]]; then
  echo "== ruff check"
  "$PY" -m ruff check --no-cache . || lint_failed=1
  if [[ -d trussbot_core ]]; then
    echo "== mypy trussbot_core trussbot_ros (strict: pyproject.toml), bench tools"
    "$PY" -m mypy trussbot_core trussbot_ros bench tools || lint_failed=1
  fi
  if [[ "$lint_failed" == 1 ]]; then
    if [[ "$LINT" == "strict" ]]; then
      echo "run-tests: lint failed (TRUSSBOT_LINT=strict)" >&2
      exit 1
    fi
    echo "run-tests: lint findings above are advisory (TRUSSBOT_LINT=warn)" >&2
  fi
fi

echo "== pytest"
set +e
"$PY" -m pytest -q test/ "$@"
rc=$?
set -e
if [[ $rc == 5 ]]; then
  # The suite always has tests (test/test_ros_package.py at least): none collected means the
  # selection or the collection is broken, which must not pass as green.
  echo "run-tests: pytest collected no tests (exit 5)" >&2
fi
exit $rc
