#!/bin/sh
# Reproduces models/robot-foc/ (the robot's push-vector model on FOC hub-motor drives), or with
# CONFIG robot-imu models/robot-foc-imu/ (with the robot's IMU): the robot model's recipe
# (trainer/configs/robot.toml, or CONFIG's) on the FOC versions of its three training
# families, trainer/scenarios/robot-foc-*.toml (3 s runs, seeds 14101-14103; VESC 6 +
# hoverboard hub drive motors, battery 10-100 %), then the weight table and the report with
# held-out sets of fresh seeds: FOC (drive-sim's robot-foc-mixed) and six-step (robot-mixed,
# to show what the other drive kind does to it).
# With FAMILY foc-steer: models/robot-foc-steer[-imu]/ on the same families with the steering
# motors field-oriented too (trainer/scenarios/robot-foc-steer-*.toml, seeds 14111-14113: a
# robot whose steering runs on ODrives, the bridge's `can --robot`), held out on its mixed
# family's fresh seed and on robot-foc-mixed (six-step steers).
# Usage: sh trainer/scripts/train_robot_foc.sh [CONFIG] [FAMILY]   (default robot foc)
# Data go to $PUSHSENSE_DATA (default target/pushsense-data); existing datasets are reused
# (trainer/scripts/common.sh): remove them after changing a scenario file.
set -eu
CONFIG=${1:-robot}
FAMILY=${2:-foc}
OUT=models/robot-$FAMILY${CONFIG#robot}
. "$(dirname "$0")/common.sh"
TRAIN=""
for f in mixed standing quiet; do
    gen "robot-$FAMILY-$f" --scenario "trainer/scenarios/robot-$FAMILY-$f.toml"
    TRAIN="$TRAIN $DATA/robot-$FAMILY-$f"
done
robot_heldout_data
robot_foc_heldout_data
case $FAMILY in
foc) EXTRA="$DATA/robot-foc-mixed-heldout $DATA/robot-mixed-heldout" ;;
foc-steer)
    gen robot-foc-steer-mixed-heldout --scenario trainer/scenarios/robot-foc-steer-mixed.toml \
        --seed 71312 --runs 300
    EXTRA="$DATA/robot-foc-steer-mixed-heldout $DATA/robot-foc-mixed-heldout"
    ;;
*) echo "FAMILY: foc or foc-steer, not $FAMILY" >&2; exit 2 ;;
esac

rm -rf "$OUT"
# shellcheck disable=SC2086 # TRAIN and EXTRA are lists of directories without spaces
"$BIN/trainer" train --data $TRAIN --config "trainer/configs/$CONFIG.toml" --out "$OUT"
"$BIN/trainer" export "$OUT"
# shellcheck disable=SC2086
"$BIN/trainer" report "$OUT" --out "$OUT/report" --extra $EXTRA
