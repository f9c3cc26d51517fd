#!/bin/sh
# The sim-to-real curve (BENCHMARKS.md "Sim to real"). "The user's robot" is a hub-motor wheel
# under a VESC (drive-sim's FOC drive, a drive the shipped six-step model never saw), twice:
# with the motor's Halls as its speed sensor (trainer/scenarios/finetune-foc-user.toml) and
# with an encoder (finetune-foc-encoder-user.toml). Its runs go through the path a real
# robot's data takes: written as a CSV log with a load cell (2 N noise, 5 ms delay; `pushsense
# log-csv`), imported by the bridge (`pushsense-bridge replay --to-dataset`); then the shipped
# default is fine-tuned (`trainer train --init models/default --config
# trainer/configs/finetune.toml`: its inputs plus the drive's signed Iq and the speed's change
# per sample; the log imported as a FOC drive's, `--field-oriented`) on the first 1, 2, 5,
# 10 and 20 minutes — alone ("init"), and mixed with 6 minutes of the default's own training
# families ("mix": 20 fresh runs of each, the user's log cut into 3 s runs to match) — a model
# trained from scratch on each for comparison, and every model scored in fixed point on 30
# held-out runs of the same robot (the simulator's truth) and on case 1-6 sets. Each robot's
# held-out set also gets physics_bound.py's figure: what its signals allow a linear
# rigid-body estimator fitted to the very windows it is scored on (needs numpy).
# Usage: sh trainer/scripts/sim_to_real_curve.sh   (logs, models and scores go to $OUT,
# default $PUSHSENSE_DATA/sim-to-real)
#        sh trainer/scripts/sim_to_real_curve.sh seeds   the issue's 5-minute point alone —
# the encoder robot's "mix" — trained with the configuration's seed 1-5 and the log weighted
# 1 (as in the curve) and 4 (`--weights 4,1,…`): how much of the worst window is the seed's
# (scores in $OUT/seeds.jsonl)
set -eu
. "$(dirname "$0")/common.sh"
cargo build --release -p pushsense-tools -p pushsense-bridge
OUT=${OUT:-$DATA/sim-to-real}
mkdir -p "$OUT"
for n in 1 2 3 4 5 6; do
    gen "s2r-case$n" --case "$n" --seed "9100$n" --runs 50
done
REHEARSE=""
for f in shoves leans moderate standstill quiet steps; do
    gen "s2r-rehearse-$f" --scenario "trainer/scenarios/default-$f.toml" --seed 7901 --runs 20
    REHEARSE="$REHEARSE $DATA/s2r-rehearse-$f"
done

import() { # LOG RUN_S DIR SCENARIO: the bridge's import of a log
    [ -d "$3" ] || "$BIN/pushsense-bridge" replay "$1" --time-col t_s \
        --current-col dc_current_a --voltage-col dc_voltage_v --speed-col speed_rpm \
        --motor-current-col motor_current_a --force-col load_cell_n --field-oriented \
        --to-dataset "$3" --run-s "$2" --drive-description "$4"
}

score() { # MODEL_DIR ROBOT LABEL HELDOUT: one JSON line per held-out set
    for set in "$4" s2r-case1 s2r-case2 s2r-case3 s2r-case4 s2r-case5 s2r-case6; do
        printf '{"robot":"%s","model":"%s","data":"%s","eval":' "$2" "$3" \
            "$(echo "$set" | sed 's/.*-heldout$/user/')"
        "$BIN/trainer" eval "$1" --data "$DATA/$set" --json 2>/dev/null | tr -d '\n'
        printf '}\n'
    done
}

user_robot() { # ROBOT: sets scenario and user, generates its log and held-out sets
    case $1 in
    halls) scenario=trainer/scenarios/finetune-foc-user.toml user=foc-user ;;
    encoder) scenario=trainer/scenarios/finetune-foc-encoder-user.toml user=foc-encoder-user ;;
    esac
    gen "$user" --scenario "$scenario"
    gen "$user-heldout" --scenario "$scenario" --seed 7802 --runs 30
    python3 trainer/scripts/physics_bound.py "$DATA/$user-heldout" | sed "s/^{/{\"robot\":\"$1\",/" >> "$OUT/bounds.jsonl"
}

user_log() { # MINUTES: the first MINUTES of the user's robot as a CSV log, imported in 10 s
    # and 3 s runs (sets data)
    log="$OUT/$user-$1min.csv"
    data="$DATA/$user-$1min"
    [ -f "$log" ] || "$BIN/pushsense" log-csv --data "$DATA/$user" --runs $((6 * $1)) \
        --out "$log" --load-cell-noise-n 2 --load-cell-delay 5 --seed "$1"
    import "$log" 10 "$data" "$scenario"
    import "$log" 3 "$data-3s" "$scenario"
}

fine_tune() { # HOW LABEL ROBOT SCORES CONFIG [trainer train args]: train, export and score
    how=$1 label=$2 robot=$3 scores=$4 config=$5
    shift 5
    model="$OUT/$robot-$label"
    rm -rf "$model"
    case $how in
    init) set -- --data "$data" --init models/default "$@" ;;
    mix)
        # shellcheck disable=SC2086 # REHEARSE is a list of directories without spaces
        set -- --data "$data-3s" $REHEARSE --init models/default "$@"
        ;;
    scratch) set -- --data "$data" "$@" ;;
    esac
    "$BIN/trainer" train "$@" --config "$config" --out "$model"
    "$BIN/trainer" export "$model"
    score "$model" "$robot" "$label" "$user-heldout" >> "$scores"
}

: > "$OUT/bounds.jsonl"
if [ "${1:-}" = seeds ]; then
    : > "$OUT/seeds.jsonl"
    user_robot encoder
    user_log 5
    for weight in 1 4; do
        for seed in 1 2 3 4 5; do
            config="$OUT/finetune-seed$seed.toml"
            sed "s/^seed = .*/seed = $seed/" trainer/configs/finetune.toml > "$config"
            fine_tune mix "mix-5min-w$weight-seed$seed" encoder "$OUT/seeds.jsonl" "$config" \
                --weights "$weight,1,1,1,1,1,1"
        done
    done
    python3 trainer/scripts/sim_to_real_table.py "$OUT/seeds.jsonl" "$OUT/bounds.jsonl"
    exit 0
fi
: > "$OUT/scores.jsonl"
for robot in halls encoder; do
    user_robot "$robot"
    score models/default "$robot" shipped "$user-heldout" >> "$OUT/scores.jsonl"
    for minutes in 1 2 5 10 20; do
        user_log "$minutes"
        for how in init mix scratch; do
            fine_tune "$how" "$how-${minutes}min" "$robot" "$OUT/scores.jsonl" \
                trainer/configs/finetune.toml
        done
    done
done
python3 trainer/scripts/sim_to_real_table.py "$OUT/scores.jsonl" "$OUT/bounds.jsonl"
