#!/bin/sh
# Robot LSTMs (models/robot-imu, the runtime's embedded robot model, by default; any model
# directories given) against the platform observer (models/platform, embedded in the
# runtime) on held-out robot sets: drive-sim's robot families with fresh seeds and
# trainer/scenarios/robot-check-*.toml (standing, driving straight, turning, no push, beyond
# the training ranges). All run through
# `pushsense-runtime eval` (the session path) with each run's mass; prints one Markdown row
# per set and estimator (BENCHMARKS.md, "Robot"), an LSTM named by its directory.
# Usage: sh trainer/scripts/compare_robot.sh [MODEL_DIR...]   (needs python3 for the JSON)
# Data go to $PUSHSENSE_DATA (default target/pushsense-data); existing datasets are reused.
set -eu
MODELS=${*:-models/robot-imu}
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
    for e in $MODELS platform; do
        if [ "$e" = platform ]; then how="--estimator platform"; else how="--model $e/model.pstable"; fi
        # shellcheck disable=SC2086 # $how is two words
        "$BIN/pushsense-runtime" eval --data "$DATA/$s" $how --json 2>/dev/null |
            python3 -c '
import json, sys
m = json.loads(sys.stdin.read())
f = lambda k, d: "–" if m[k] is None else ("%." + str(d) + "f") % m[k]
print("| %s | %s | %s | %s | %s | %s / %s / %s | %s | %s |" % (sys.argv[1], sys.argv[2],
      f("vector_window_rmse_n", 1), f("vector_window_max_err_n", 0), f("vector_r1_pass_rate", 3),
      f("direction_err_deg_p50", 1), f("direction_err_deg_p95", 1), f("direction_err_deg_p99", 1),
      f("false_alarm_rate", 3), f("out_of_range_rate", 3)))' "$s" "${e##*/}"
    done
done
