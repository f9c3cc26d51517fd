#!/bin/sh
# Reproduces models/robot/ (the robot's push-vector model), or models/NAME/ from
# trainer/configs/NAME.toml (`robot-imu`: with the robot's IMU): generates the three robot
# training families trainer/scenarios/robot-*.toml (3 s runs, seeds 14001-14003: driving and
# turning with pushes, standing with pushes, hard manoeuvres without any push) and, for NAME
# other than robot, the two closed-loop ones (robot-yielding, robot-walked: seeds 14201-14202,
# `pushsense closed-loop --estimator truth --out`), trains the config, exports the weight
# table, and writes the report with held-out robot sets of fresh seeds (drive-sim's robot
# families, never used in training).
# Usage: sh trainer/scripts/train_robot.sh [NAME]   (default robot)
# Data go to $PUSHSENSE_DATA (default target/pushsense-data); existing datasets are reused
# (trainer/scripts/common.sh): remove them after changing a scenario file.
set -eu
NAME=${1:-robot}
. "$(dirname "$0")/common.sh"
robot_training_data
# The IMU model (the runtime's embedded robot model, the one the controller runs on) also
# learns from a robot that yields to its pushes; models/robot predates these families.
[ "$NAME" = robot ] || robot_yielding_data
robot_heldout_data

rm -rf "models/$NAME"
# shellcheck disable=SC2086 # TRAIN is a list of directories without spaces
"$BIN/trainer" train --data $TRAIN --config "trainer/configs/$NAME.toml" --out "models/$NAME"
"$BIN/trainer" export "models/$NAME"
"$BIN/trainer" report "models/$NAME" --out "models/$NAME/report" --extra \
    "$DATA/robot-mixed-heldout" "$DATA/robot-lean-heldout"
