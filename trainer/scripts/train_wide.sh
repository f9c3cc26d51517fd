#!/bin/sh
# Reproduces models/wide/: a second model with the first default model's architecture
# (trainer/configs/wide.toml: DC-link current and voltage, 1 x 16), trained on the breadth
# the disturbance observer covers — cases 1-6 (800 runs each, their scenario seeds 1-6)
# plus trainer/scenarios/wide-*.toml (loading pushes up to 220 N, assisting pushes,
# 100-2400 rpm; seeds 11001-11004). Then
# exports the weight table and writes the report with the default model's held-out and
# generalisation datasets. None of these seeds is one of `trainer compare`'s held-out seeds
# (90001-90012). Not the runtime default (models/default: trainer/scripts/train_default.sh).
# Usage: sh trainer/scripts/train_wide.sh
# Data go to $PUSHSENSE_DATA (default target/pushsense-data); existing datasets are reused
# (trainer/scripts/common.sh).
set -eu
. "$(dirname "$0")/common.sh"
TRAIN=""
for c in 1 2 3 4 5 6; do
    gen "wide-case$c" --case "$c" --runs 800
    TRAIN="$TRAIN $DATA/wide-case$c"
done
for f in push assist speed-low speed-high; do
    gen "wide-$f" --scenario "trainer/scenarios/wide-$f.toml"
    TRAIN="$TRAIN $DATA/wide-$f"
done
# Held-out and generalisation sets of the default model's report (same seeds as
# train_default.sh, never used in training).
gen case6-heldout --case 6 --seed 60606 --runs 500
for c in 1 2 3 4; do gen "case$c-check" --case "$c" --seed "$((70000 + c))" --runs 300; done
gen push-100-200 --scenario trainer/scenarios/push-100-200.toml
gen speed-outside --scenario trainer/scenarios/speed-outside.toml

rm -rf models/wide
# shellcheck disable=SC2086 # TRAIN is a list of directories without spaces
"$BIN/trainer" train --data $TRAIN --config trainer/configs/wide.toml --out models/wide
"$BIN/trainer" export models/wide
"$BIN/trainer" report models/wide --out models/wide/report --extra \
    "$DATA/case6-heldout" "$DATA/case1-check" "$DATA/case2-check" "$DATA/case3-check" \
    "$DATA/case4-check" "$DATA/push-100-200" "$DATA/speed-outside"
