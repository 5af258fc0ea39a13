#!/usr/bin/env bash
# README command 2: set up (seconds when nothing changed), then run the test suite with pytest.
# Arguments go to pytest, e.g. scripts/test.sh test/test_build.py -x. test/conftest.py gives the
# run a random ROS_DOMAIN_ID and loopback-only discovery.
# Where ../shared/ros-src exists (the project's machines and CI), the real ROS 2 Jazzy clients
# that PyPI lacks (ros2cli, ros2 launch, launch_ros, message_filters) are installed into the venv
# first, so the suite runs the code paths of an apt ROS install; without it, the tests of those
# paths skip and the fallbacks are tested alone.
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
"$repo/scripts/setup.sh"
# shellcheck source=/dev/null
source "$repo/.env.sh"
ros_src=$repo/../shared/ros-src
if [[ -f $ros_src/install.sh ]]; then
  bash "$ros_src/install.sh" "$VIRTUAL_ENV/ros-src"
  set +u
  # shellcheck source=/dev/null
  COLCON_TRACE='' source "$VIRTUAL_ENV/ros-src/local_setup.bash"
  set -u
fi
cd "$repo"
status=0
python -m pytest "$@" || status=$?
if ((status == 5)); then
  echo "[test] pytest collected no tests, which counts as a failure" >&2
  exit 1
fi
exit "$status"
