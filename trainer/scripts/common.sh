# Sourced by the train_*.sh and search_*.sh scripts: the repo root, the data directory, release
# builds of drive-sim and trainer, and `gen`.
# Data go to $PUSHSENSE_DATA (default target/pushsense-data); existing datasets are reused.
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
cd "$ROOT"
DATA=${PUSHSENSE_DATA:-$ROOT/target/pushsense-data}
cargo build --release -p drive-sim -p trainer
BIN=${CARGO_TARGET_DIR:-$ROOT/target}/release
gen() { # NAME ARGS...: generate a dataset unless it exists
    name=$1; shift
    [ -d "$DATA/$name" ] || "$BIN/drive-sim" generate "$@" --out "$DATA/$name"
}
robot_training_data() { # generates the robot model's training families; sets TRAIN to them
    TRAIN=""
    for f in mixed standing quiet; do
        gen "robot-$f" --scenario "trainer/scenarios/robot-$f.toml"
        TRAIN="$TRAIN $DATA/robot-$f"
    done
}
robot_yielding_data() { # the closed-loop families (a robot yielding under the controller); adds them to TRAIN
    cargo build --release -p pushsense-tools
    for f in yielding walked; do
        [ -d "$DATA/robot-$f" ] || "$BIN/pushsense" closed-loop --scenario "trainer/scenarios/robot-$f.toml" \
            --estimator truth --out "$DATA/robot-$f"
        TRAIN="$TRAIN $DATA/robot-$f"
    done
}
robot_heldout_data() { # drive-sim's robot families with seeds never used in training
    gen robot-mixed-heldout --scenario drive-sim/scenarios/robot-mixed.toml --seed 71301 --runs 300
    gen robot-lean-heldout --scenario drive-sim/scenarios/robot-lean.toml --seed 71302 --runs 150
}
robot_foc_heldout_data() { # drive-sim's FOC robot family with a seed never used in training
    gen robot-foc-mixed-heldout --scenario drive-sim/scenarios/robot-foc-mixed.toml --seed 71311 --runs 300
}
