#!/usr/bin/env bash
# The ROS 2 and DDS peers of the pushsense-ros2 interop tests: a Python venv with the pinned
# wheels of tests/ros2/requirements.txt (rclpy + Fast DDS, the message packages, Cyclone DDS).
# Created once per requirements file and cached in ${PUSHSENSE_CACHE:-~/.cache/pushsense}
# (built in a temporary directory, then renamed: never half-installed); checked on every
# call. Prints the venv's python on stdout; fails loudly naming what is missing.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
req="$root/tests/ros2/requirements.txt"
[[ -f $req ]] || { echo "ros2-peers: $req not found" >&2; exit 1; }
cache="${PUSHSENSE_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/pushsense}"
venv="$cache/ros2-peers-$(sha256sum "$req" | cut -c1-16)"
check='import rclpy, rclpy.qos, geometry_msgs.msg, diagnostic_msgs.msg, cyclonedds.domain'
if [[ ! -x $venv/bin/python ]]; then
    python3 -c 'import ensurepip, venv' 2>/dev/null ||
        { echo "ros2-peers: python3 cannot create a venv (Debian: apt-get install python3-venv)" >&2; exit 1; }
    mkdir -p "$cache"
    tmp="$(mktemp -d "$cache/.ros2-peers.XXXXXX")"
    trap 'rm -rf "$tmp"' EXIT
    echo "ros2-peers: installing $req into $venv" >&2
    python3 -m venv "$tmp"
    "$tmp/bin/python" -m pip install -q --disable-pip-version-check -r "$req" >&2 ||
        { echo "ros2-peers: pip could not install $req (is PyPI reachable?)" >&2; exit 1; }
    # Moved after the install: python is run by its path, which works from anywhere (the
    # venv's bin/ scripts would name the temporary path; nothing here uses them).
    "$tmp/bin/python" -c "$check" >&2 ||
        { echo "ros2-peers: the installed wheels do not import" >&2; exit 1; }
    mv -T "$tmp" "$venv"
    trap - EXIT
fi
"$venv/bin/python" -c "$check" >&2 ||
    { echo "ros2-peers: $venv is broken (remove it to reinstall)" >&2; exit 1; }
echo "$venv/bin/python"
