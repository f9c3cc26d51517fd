#!/bin/sh
# The robot LSTM (models/robot) against the platform observer (models/platform, embedded in
# the runtime) on held-out robot sets: drive-sim's robot families with fresh seeds and
# trainer/scenarios/robot-check-*.toml (standing, driving straight, turning, no push, beyond
# the training ranges). Both run through `pushsense-runtime eval` (the session path) with each
# run's mass; prints one Markdown row per set and estimator (BENCHMARKS.md, "Robot").
# Usage: sh trainer/scripts/compare_robot.sh   (needs python3 to read the JSON)
# Data go to $PUSHSENSE_DATA (default target/pushsense-data); existing datasets are reused.
set -eu
. "$(dirname "$0")/common.sh"
cargo build --release -p pushsense-runtime
robot_heldout_data
SETS="robot-mixed-heldout robot-lean-heldout"
for f in standing straight turning quiet beyond; do
    gen "robot-check-$f" --scenario "trainer/scenarios/robot-check-$f.toml"
    SETS="$SETS robot-check-$f"
done
echo "| set | estimator | vector window RMSE (N) | max (N) | within 20 N | direction p50 / p95 / p99 (°) | false alarms | out of range |"
echo "|---|---|---:|---:|---:|---|---:|---:|"
for s in $SETS; do
    for e in lstm platform; do
        if [ "$e" = lstm ]; then how="--model models/robot/model.pstable"; else how="--estimator platform"; fi
        # shellcheck disable=SC2086 # $how is two words
        "$BIN/pushsense-runtime" eval --data "$DATA/$s" $how --json 2>/dev/null |
            python3 -c '
import json, sys
m = json.loads(sys.stdin.read())
f = lambda k, d: "–" if m[k] is None else ("%." + str(d) + "f") % m[k]
print("| %s | %s | %s | %s | %s | %s / %s / %s | %s | %s |" % (sys.argv[1], sys.argv[2],
      f("vector_window_rmse_n", 1), f("vector_window_max_err_n", 0), f("vector_r1_pass_rate", 3),
      f("direction_err_deg_p50", 1), f("direction_err_deg_p95", 1), f("direction_err_deg_p99", 1),
      f("false_alarm_rate", 3), f("out_of_range_rate", 3)))' "$s" "$e"
    done
done
