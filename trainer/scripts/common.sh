# Sourced by train_default.sh and train_wide.sh: the repo root, the data directory, release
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
