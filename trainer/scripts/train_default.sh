#!/bin/sh
# Reproduces models/default.* (the runtime's embedded default model): generates the six
# whole-range training families trainer/scenarios/default-*.toml (seeds 12001-12006: pushes of
# both signs up to 400 N and 0.05-2 s, several per run, speeds 0-3000 rpm with steps and
# ramps, friction and noise drawn per run, 3 s runs), trains trainer/configs/default.toml,
# exports the weight table, and writes the report with held-out sets (seeds never used in
# training, nor by `trainer compare`'s 90001-90012).
# Usage: sh trainer/scripts/train_default.sh
# Data go to $PUSHSENSE_DATA (default target/pushsense-data); existing datasets are reused
# (trainer/scripts/common.sh): remove them after changing a scenario file.
set -eu
. "$(dirname "$0")/common.sh"
TRAIN=""
for f in shoves leans moderate standstill quiet steps; do
    gen "default-$f" --scenario "trainer/scenarios/default-$f.toml"
    TRAIN="$TRAIN $DATA/default-$f"
done
# Held-out and generalisation sets of the report: seeds never used in training.
gen case6-heldout --case 6 --seed 60606 --runs 500
for c in 1 2 3 4; do gen "case$c-check" --case "$c" --seed "$((70000 + c))" --runs 300; done
gen push-100-200 --scenario trainer/scenarios/push-100-200.toml
gen speed-outside --scenario trainer/scenarios/speed-outside.toml
gen demo-heldout --scenario tools/scenarios/demo.toml --seed 70777 --runs 100

rm -rf models/default models/default.pstable
# shellcheck disable=SC2086 # TRAIN is a list of directories without spaces
"$BIN/trainer" train --data $TRAIN --config trainer/configs/default.toml --out models/default
"$BIN/trainer" export models/default
cp models/default/model.pstable models/default.pstable
"$BIN/trainer" report models/default --out models/default/report --extra \
    "$DATA/case6-heldout" "$DATA/case1-check" "$DATA/case2-check" "$DATA/case3-check" \
    "$DATA/case4-check" "$DATA/push-100-200" "$DATA/speed-outside" "$DATA/demo-heldout"
