#!/usr/bin/env bash
# Build the ROS 2 interface packages in interfaces/ (tf2_msgs, control_msgs: the messages the
# live node needs that have no wheel on PyPI) into a virtual environment whose ROS 2 packages
# are PyPI wheels, with the generators those wheels' versions came from (requirements.txt).
# usage: scripts/build_interfaces.sh [VENV]   (default .venv; about a minute, once)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
venv=$(cd "${1:-$root/.venv}" && pwd)
missing() { for tool in cmake make cc c++; do command -v "$tool" >/dev/null 2>&1 || return 0; done
  return 1; }
# a fresh Debian machine: install the compilers as the browser target installs chromium
if missing && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
  echo "installing cmake and build-essential (needed once to build the ROS 2 interfaces)"
  { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
      --no-install-recommends cmake build-essential >/dev/null; } || true
fi
for tool in cmake make cc c++; do
  command -v "$tool" >/dev/null 2>&1 || {
    echo "building the ROS 2 interfaces needs $tool: install cmake, make, gcc and g++" \
      "(Debian: apt-get install cmake build-essential)" >&2
    exit 1
  }
done
build=$(mktemp -d)
trap 'rm -rf "$build"' EXIT
for pkg in tf2_msgs control_msgs; do
  log="$build/$pkg.log"
  if ! { cmake -S "$root/interfaces/$pkg" -B "$build/$pkg" -DCMAKE_BUILD_TYPE=Release \
           -DCMAKE_INSTALL_PREFIX="$venv" -DCMAKE_PREFIX_PATH="$venv" \
           -DPython3_EXECUTABLE="$venv/bin/python" -DBUILD_TESTING=OFF &&
         cmake --build "$build/$pkg" && cmake --install "$build/$pkg"; } >"$log" 2>&1; then
    tail -n 40 "$log" >&2
    echo "building the ROS 2 interface package $pkg into $venv failed (the end of its log" \
      "is above)" >&2
    exit 1
  fi
done
"$venv/bin/python" -c "from tf2_msgs.msg import TFMessage
from control_msgs.msg import JointTrajectoryControllerState"
echo "built tf2_msgs and control_msgs into $venv"
