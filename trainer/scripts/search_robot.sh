#!/bin/sh
# The robot model's architecture search: the small grid (hidden 16-48, layers 1-3, learning
# rates 0.001-0.003; trainer/README.md "Search") on the robot model's training families
# (trainer/configs/robot.toml as the base, at most 6 epochs per trial), as the array-job
# shares given (default 1/9 and 4/9: the 1- and 2-layer models at learning rate 0.002), then
# --collect into $SEARCH_DIR/summary.md with the Pareto fronts.
# Usage: sh trainer/scripts/search_robot.sh [i/N ...]   (e.g. 0/1 for the whole grid)
# Results go to $SEARCH_DIR (default target/search-robot); finished trials are skipped.
set -eu
. "$(dirname "$0")/common.sh"
robot_training_data
OUT=${SEARCH_DIR:-$ROOT/target/search-robot}
for share in ${*:-1/9 4/9}; do
    # shellcheck disable=SC2086 # TRAIN is a list of directories without spaces
    "$BIN/trainer" search --data $TRAIN --config trainer/configs/robot.toml --grid small \
        --max-epochs 6 --out "$OUT" --trial "$share"
done
"$BIN/trainer" search --out "$OUT" --collect
