#!/usr/bin/env bash
# Builds the ROS 2 package (ros2/: package.xml with the ament_cargo build type) as a colcon
# workspace on the robot does — colcon with colcon-ros-cargo, which runs `cargo ament-build` —
# and checks the install space: the node in lib/, the launch file, parameters and manifest in
# share/, the ament index entry.
#
#   scripts/colcon-build.sh [PROFILE]    # default colcon-check (dev); on a robot: release
#
# The colcon tools come from PyPI (scripts/ros2-peers.sh); no ROS installation is needed to
# build (the node's ROS side is pure Rust), only to `ros2 launch` the result. The workspace is
# target/colcon (colcon-ros-cargo writes its .cargo/config.toml into the directory it runs
# in, so not the repository's root).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
profile="${1:-colcon-check}"
python="$("$root/scripts/ros2-peers.sh")"
ws="$root/target/colcon"
mkdir -p "$ws"
cd "$ws"
PATH="$(dirname "$python"):$PATH" colcon build \
    --base-paths "$root/ros2" --build-base "$ws/build" --install-base "$ws/install" \
    --cargo-args --profile "$profile"

pkg=pushsense-ros2
install="$ws/install/$pkg"
for f in "lib/$pkg/pushsense-ros2" "share/$pkg/package.xml" "share/$pkg/launch/pushsense.launch.py" \
    "share/$pkg/config/pushsense.yaml" "share/ament_index/resource_index/packages/$pkg"; do
    [[ -e $install/$f ]] || { echo "colcon-build: $install/$f was not installed" >&2; exit 1; }
done
"$install/lib/$pkg/pushsense-ros2" --version
echo "colcon-build: $pkg installed in $install"
