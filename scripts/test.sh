#!/usr/bin/env bash
# Set up .venv with every extra, install the browser the viewer's tests drive, and run ruff and the whole test
# suite (what CI runs).
# Usage: scripts/test.sh [pytest args...]
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/venv.sh

# apt_install WHAT_IS_SKIPPED PACKAGE...: Debian packages with apt-get (as root or through sudo); without apt-get,
# says what will be skipped instead, since the tests that need them skip.
apt_install() {
  local skipped="$1"
  shift
  if ! command -v apt-get >/dev/null; then
    echo "no apt-get here: $skipped"
    return
  fi
  local sudo=""
  [ "$(id -u)" -eq 0 ] || sudo="sudo"
  $sudo apt-get update -qq
  $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$@"
}

# Debian's chromium and chromedriver, installed with apt-get when missing; without apt-get the browser tests skip.
ensure_browser() {
  if command -v chromedriver >/dev/null && { command -v chromium >/dev/null || command -v chromium-browser >/dev/null; }; then
    return
  fi
  apt_install "chromium and chromedriver not installed, the viewer's browser tests will be skipped" \
    chromium chromium-driver
}

# Debian's ROS 1 (roscore, rospy, tf2, message_filters) and the client's dependencies for the system python3 that
# runs the ROS 1 node, installed with apt-get when missing; without apt-get the ROS 1 node's tests skip.
ROS1_PACKAGES="ros-core python3-rospy python3-sensor-msgs python3-geometry-msgs python3-visualization-msgs \
python3-std-msgs python3-tf2-ros python3-message-filters python3-numpy python3-httpx python3-opencv"
ensure_ros1() {
  if command -v roscore >/dev/null && /usr/bin/python3 -c "import rospy, tf2_ros, message_filters, numpy, httpx, cv2, \
visualization_msgs.msg" 2>/dev/null; then
    return
  fi
  # shellcheck disable=SC2086
  apt_install "ROS 1 not installed, the ROS 1 node's tests will be skipped" $ROS1_PACKAGES
}

ensure_venv all with-torch
ensure_browser
ensure_ros1
"$VENV/bin/ruff" check .
set +e
"$PY" -m pytest -q "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "pytest collected no tests"
  rc=0
fi
exit "$rc"
