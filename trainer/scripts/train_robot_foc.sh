#!/bin/sh
# Reproduces models/robot-foc/ (the robot's push-vector model on FOC hub-motor drives), or with
# CONFIG robot-imu models/robot-foc-imu/ (with the robot's IMU): the robot model's recipe
# (trainer/configs/robot.toml, or CONFIG's) on the FOC versions of its three training
# families, trainer/scenarios/robot-foc-*.toml (3 s runs, seeds 14101-14103; VESC 6 +
# hoverboard hub drive motors, battery 10-100 %), then the weight table and the report with
# held-out sets of fresh seeds: FOC (drive-sim's robot-foc-mixed) and six-step (robot-mixed,
# to show what the other drive kind does to it).
# Usage: sh trainer/scripts/train_robot_foc.sh [CONFIG]   (default robot)
# Data go to $PUSHSENSE_DATA (default target/pushsense-data); existing datasets are reused
# (trainer/scripts/common.sh): remove them after changing a scenario file.
set -eu
CONFIG=${1:-robot}
OUT=models/robot-foc${CONFIG#robot}
. "$(dirname "$0")/common.sh"
TRAIN=""
for f in mixed standing quiet; do
    gen "robot-foc-$f" --scenario "trainer/scenarios/robot-foc-$f.toml"
    TRAIN="$TRAIN $DATA/robot-foc-$f"
done
robot_heldout_data
gen robot-foc-mixed-heldout --scenario drive-sim/scenarios/robot-foc-mixed.toml --seed 71311 --runs 300

rm -rf "$OUT"
# shellcheck disable=SC2086 # TRAIN is a list of directories without spaces
"$BIN/trainer" train --data $TRAIN --config "trainer/configs/$CONFIG.toml" --out "$OUT"
"$BIN/trainer" export "$OUT"
"$BIN/trainer" report "$OUT" --out "$OUT/report" --extra \
    "$DATA/robot-foc-mixed-heldout" "$DATA/robot-mixed-heldout"
