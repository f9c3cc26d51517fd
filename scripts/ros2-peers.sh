#!/usr/bin/env bash
# The ROS 2 tooling of the tests and CI (the interop tests' peers, colcon): a Python venv with the pinned
# wheels of tests/ros2/requirements.txt (rclpy + Fast DDS, the message packages, Cyclone DDS,
# colcon with colcon-ros-cargo and cargo-ament-build).
# Created once per requirements file and cached in ${PUSHSENSE_CACHE:-~/.cache/pushsense}
# (an interrupted install is redone, never used); checked on every call. Prints the venv's python on stdout; fails loudly naming what is missing.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
req="$root/tests/ros2/requirements.txt"
[[ -f $req ]] || { echo "ros2-peers: $req not found" >&2; exit 1; }
cache="${PUSHSENSE_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/pushsense}"
venv="$cache/ros2-peers-$(sha256sum "$req" | cut -c1-16)"
check='import rclpy, rclpy.qos, geometry_msgs.msg, diagnostic_msgs.msg, sensor_msgs.msg, cyclonedds.domain, colcon_ros_cargo'
# Tests call this in parallel: one installs, the others wait.
mkdir -p "$cache"
exec 9>"$cache/.ros2-peers.lock"
flock 9
# A venv cannot move (its scripts name their python by path): it is built in place, and the
# marker written last says it is complete; an incomplete one (an interrupted install) is
# removed and built again.
if [[ ! -e $venv/.complete ]]; then
    python3 -c 'import ensurepip, venv' 2>/dev/null ||
        { echo "ros2-peers: python3 cannot create a venv (Debian: apt-get install python3-venv)" >&2; exit 1; }
    rm -rf "$venv"
    echo "ros2-peers: installing $req into $venv" >&2
    python3 -m venv "$venv"
    "$venv/bin/python" -m pip install -q --disable-pip-version-check -r "$req" >&2 ||
        { echo "ros2-peers: pip could not install $req (is PyPI reachable?)" >&2; exit 1; }
    "$venv/bin/python" -c "$check" >&2 ||
        { echo "ros2-peers: the installed wheels do not import" >&2; exit 1; }
    touch "$venv/.complete"
fi
"$venv/bin/python" -c "$check" >&2 ||
    { echo "ros2-peers: $venv is broken (remove it to reinstall)" >&2; exit 1; }
echo "$venv/bin/python"
