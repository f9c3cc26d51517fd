#!/usr/bin/env bash
# P3 on two bases (BENCHMARKS.md "Where P3's accelerations come from"): the closed-loop
# families of tools/scenarios on the reference six-step base and on the same robots with
# FOC hub drive motors (the [robot.drive] tables of drive-sim/scenarios/robot-foc-mixed.toml
# appended to each family), with a perfect estimate (`truth`) and the robot LSTM: the
# embedded (six-step) robot model on the six-step base, models/robot-foc on the FOC base.
#
#   scripts/closed-loop-bases.sh [ESTIMATORS, default "truth lstm"]
#
# Prints one line per family, base and estimator: the largest 20 ms acceleration, the
# largest while nobody pushed, the top speed and the direction error p95.
set -euo pipefail
cd "$(dirname "$0")/.."
ESTIMATORS=${1:-truth lstm}
cargo build --release --quiet -p pushsense-tools --bin pushsense
BIN=${CARGO_TARGET_DIR:-target}/release/pushsense
DIR=$(mktemp -d)
trap 'rm -rf "$DIR"' EXIT
FOC_DRIVE=$(sed -n '/^\[robot.drive\]/,/^max_modulation/p' drive-sim/scenarios/robot-foc-mixed.toml)
[ -n "$FOC_DRIVE" ] || { echo "no [robot.drive] table in robot-foc-mixed.toml" >&2; exit 1; }
printf '%-14s %-9s %-9s %9s %11s %10s %9s\n' family base estimator "max acc" "unpushed" "max speed" "dir p95"
for family in walk walk-turning person-shove lean shove; do
    six=tools/scenarios/closed-loop-$family.toml
    foc=$DIR/closed-loop-$family-foc.toml
    { cat "$six"; echo; echo "$FOC_DRIVE"; } >"$foc"
    for base in six-step foc; do
        file=$six
        [ "$base" = foc ] && file=$foc
        for estimator in $ESTIMATORS; do
            model=()
            if [ "$base" = foc ] && [ "$estimator" = lstm ]; then
                model=(--model models/robot-foc/model.pstable)
            fi
            "$BIN" closed-loop --scenario "$file" --estimator "$estimator" "${model[@]}" --json |
                python3 -c '
import json, sys
d = json.load(sys.stdin)
print("%-14s %-9s %-9s %9.2f %11.2f %10.2f %9.1f" % (sys.argv[1], sys.argv[2], sys.argv[3],
      d["max_accel_mps2"], d["max_accel_unpushed_mps2"], d["max_speed_mps"],
      d["direction_err_deg_p95"]))' "$family" "$base" "$estimator"
        done
    done
done
