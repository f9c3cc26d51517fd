#!/bin/sh
# Reproduces models/default.*: generates cases 5 and 6 (their scenario seeds), trains the
# default configuration, exports the weight table, and writes the report with held-out and
# generalisation datasets. Usage: sh trainer/scripts/train_default.sh
# Data go to $PUSHSENSE_DATA (default target/pushsense-data); existing datasets are reused
# (trainer/scripts/common.sh).
set -eu
. "$(dirname "$0")/common.sh"
gen case5 --case 5
gen case6 --case 6
# Held-out and generalisation sets: seeds never used in training.
gen case6-heldout --case 6 --seed 60606 --runs 500
for c in 1 2 3 4; do gen "case$c-check" --case "$c" --seed "$((70000 + c))" --runs 300; done
gen push-100-200 --scenario trainer/scenarios/push-100-200.toml
gen speed-outside --scenario trainer/scenarios/speed-outside.toml

rm -rf models/default models/default.pstable
"$BIN/trainer" train --data "$DATA/case5" "$DATA/case6" \
    --config trainer/configs/default.toml --out models/default
"$BIN/trainer" export models/default
cp models/default/model.pstable models/default.pstable
"$BIN/trainer" report models/default --out models/default/report --extra \
    "$DATA/case6-heldout" "$DATA/case1-check" "$DATA/case2-check" "$DATA/case3-check" \
    "$DATA/case4-check" "$DATA/push-100-200" "$DATA/speed-outside"
