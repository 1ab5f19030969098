#!/bin/sh
# Install the independent MCAP reader (@mcap/core) the tests check our files with.
# Without npm the JS checks are skipped (pytest says so); set SUPCOV_REQUIRE_JS=1 (CI does)
# to make a missing npm an error instead.
case $0 in */*) cd "${0%/*}" || exit 1 ;; esac
if ! command -v npm >/dev/null 2>&1; then
  if [ "${SUPCOV_REQUIRE_JS:-0}" = 1 ]; then
    echo "tests/js/install.sh: npm not found, and SUPCOV_REQUIRE_JS=1 requires the @mcap/core check" >&2
    exit 1
  fi
  echo "tests/js/install.sh: npm not found: the @mcap/core file checks will be skipped (install Node.js 20 to run them)"
  exit 0
fi
exec npm ci --no-audit --no-fund --silent
