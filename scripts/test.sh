#!/usr/bin/env bash
# README command 2: set up (seconds when nothing changed), then run the test suite with pytest.
# Arguments go to pytest, e.g. scripts/test.sh test/test_build.py -x. test/conftest.py gives the
# run a random ROS_DOMAIN_ID and loopback-only discovery.
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
"$repo/scripts/setup.sh"
# shellcheck source=/dev/null
source "$repo/.env.sh"
cd "$repo"
status=0
python -m pytest "$@" || status=$?
if ((status == 5)); then
  echo "[test] pytest collected no tests, which counts as a failure" >&2
  exit 1
fi
exit "$status"
