#!/bin/sh
# The robot's sim-to-real curve (BENCHMARKS.md "Fine-tuning the robot model on the user's
# robot"). "The user's robot" is one 110 kg robot on hub-motor FOC drives
# (trainer/scenarios/robot-user-foc.toml). Its runs are what drive-sim generates of them —
# what `pushsense record --robot-mass-kg 110` writes of the same runs live, bit for bit but
# for the command inputs no model reads (tests/tests/record.rs). The start, $INIT, is
# fine-tuned (`trainer train --init $INIT --config trainer/configs/robot-imu-finetune.toml`)
# on the first 1, 2, 5 and 10 minutes of it: alone ("init"), and mixed with 25 minutes of
# fresh runs of the start's own training families ("mix": mixed, standing, quiet, 300/100/100
# runs of 3 s); a model trained from scratch on each mix for comparison ("scratch"; on the
# robot alone its one mass cannot be z-scored). Every model is scored through
# `pushsense-runtime eval` (fixed point, the session path, each run's mass) on 100 held-out
# runs of the user's robot and on the held-out set of the start's mixed family (what the
# start knew). Prints a Markdown table; scores (JSON lines) in $OUT/scores.jsonl.
# Starts: models/robot-foc-imu (the default; the model the runtime's robot default answers
# this robot with: FOC drive motors, rehearsed on trainer/scenarios/robot-foc-*.toml, seed
# 15111) or models/robot-imu (the six-step model, a kind of drive this robot's are not:
# robot-*.toml, seed 15101).
# Usage: sh trainer/scripts/robot_sim_to_real.sh   ($INIT as above; $OUT defaults to
# $PUSHSENSE_DATA/robot-sim-to-real-<start>; existing datasets are reused, models
# retrained; $CONFIG, default trainer/configs/robot-imu-finetune.toml, is the training
# configuration; $REHEARSE_SCALE, default 5, is the rehearsal's length in units of 5 minutes)
set -eu
. "$(dirname "$0")/common.sh"
cargo build --release -p pushsense-runtime
INIT=${INIT:-models/robot-foc-imu}
case $INIT in
models/robot-foc-imu) FAMILY=robot-foc SEED=15111 START_HELDOUT=robot-foc-mixed-heldout ;;
models/robot-imu) FAMILY=robot SEED=15101 START_HELDOUT=robot-mixed-heldout ;;
*) echo "INIT: models/robot-foc-imu or models/robot-imu, not $INIT" >&2; exit 2 ;;
esac
OUT=${OUT:-$DATA/robot-sim-to-real-${INIT#models/}}
CONFIG=${CONFIG:-trainer/configs/robot-imu-finetune.toml}
REHEARSE_SCALE=${REHEARSE_SCALE:-5}
mkdir -p "$OUT"
robot_heldout_data
robot_foc_heldout_data
user=robot-user-foc
scenario=trainer/scenarios/robot-user-foc.toml
gen "$user-heldout" --scenario "$scenario" --seed 15002 --runs 100
REHEARSE=""
for f in mixed:60 standing:20 quiet:20; do
    family=${f%%:*} runs=$((${f##*:} * REHEARSE_SCALE))
    gen "$FAMILY-rehearse-$family-$runs" --scenario "trainer/scenarios/$FAMILY-$family.toml" \
        --seed "$SEED" --runs "$runs"
    REHEARSE="$REHEARSE $DATA/$FAMILY-rehearse-$family-$runs"
done

score() { # MODEL_TABLE LABEL MINUTES: one JSON line per held-out set
    for set in "$user-heldout" "$START_HELDOUT"; do
        printf '{"model":"%s","minutes":%s,"data":"%s","eval":' "$2" "$3" "$set"
        "$BIN/pushsense-runtime" eval --data "$DATA/$set" --model "$1" --json 2>/dev/null |
            tr -d '\n'
        printf '}\n'
    done >> "$OUT/scores.jsonl"
}

: > "$OUT/scores.jsonl"
score "$INIT/model.pstable" start 0
for minutes in 1 2 5 10; do
    # The first MINUTES of the robot's log: 20 runs of 3 s a minute (the same seed's runs).
    data="$DATA/$user-${minutes}min"
    gen "$user-${minutes}min" --scenario "$scenario" --runs $((20 * minutes))
    for how in init mix scratch; do
        model="$OUT/$how-${minutes}min"
        rm -rf "$model"
        case $how in
        init) set -- --data "$data" --init "$INIT" ;;
        # shellcheck disable=SC2086 # REHEARSE is a list of directories without spaces
        mix) set -- --data "$data" $REHEARSE --init "$INIT" ;;
        # shellcheck disable=SC2086
        scratch) set -- --data "$data" $REHEARSE ;;
        esac
        "$BIN/trainer" train "$@" --config "$CONFIG" \
            --out "$model" 2>"$model.log"
        "$BIN/trainer" export "$model" >/dev/null 2>&1
        score "$model/model.pstable" "$how" "$minutes"
    done
done
python3 - "$OUT/scores.jsonl" "$user-heldout" "$START_HELDOUT" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
by = {}
for r in rows:
    by.setdefault((r["model"], r["minutes"]), {})[r["data"]] = r["eval"]
f = lambda v, d: "–" if v is None else ("%." + str(d) + "f") % v
print("| model | minutes | user's robot: vector RMSE (N) | max (N) | within 20 N | direction p95 (°) | false alarms | out of range | %s: vector RMSE (N) | within 20 N | out of range |" % sys.argv[3])
print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
for (model, minutes), sets in by.items():
    u, m = sets[sys.argv[2]], sets[sys.argv[3]]
    print("| %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s |" % (
        model, minutes, f(u["vector_window_rmse_n"], 1), f(u["vector_window_max_err_n"], 0),
        f(u["vector_r1_pass_rate"], 3), f(u["direction_err_deg_p95"], 1),
        f(u["false_alarm_rate"], 3), f(u["out_of_range_rate"], 3),
        f(m["vector_window_rmse_n"], 1), f(m["vector_r1_pass_rate"], 3),
        f(m["out_of_range_rate"], 3)))
PY
