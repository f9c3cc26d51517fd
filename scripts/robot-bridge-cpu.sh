#!/usr/bin/env bash
# CPU of `pushsense-bridge can --robot` at 1 kHz (BENCHMARKS.md "Robot bridge"): replays in real
# time a robot's candump log (drive-sim's foc-steer robot as four ODrive axes,
# scripts/robot_candump.py) through the robot bridge, next to the same log's node 0 alone
# through the one-drive bridge and a runtime answering the robot; ROUNDS rounds, each process's
# CPU (user + system over its wall time) printed per round.
# Usage: scripts/robot-bridge-cpu.sh [SECONDS (multiple of 3, default 60)] [ROUNDS (default 2)]
set -euo pipefail
seconds=${1:-60}
rounds=${2:-2}
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
cargo build --release -q -p drive-sim -p pushsense-bridge -p pushsense-runtime
bin="${CARGO_TARGET_DIR:-$root/target}/release"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$bin/drive-sim" generate --scenario trainer/scenarios/robot-foc-steer-mixed.toml \
    --runs $((seconds / 3)) --seed 5 --out "$work/data" 2>/dev/null
python3 scripts/robot_candump.py "$work/data" "$work/robot.log"
# Node 0's frames alone (ids 0x000-0x01F).
grep -E ' can0 0[01][0-9A-F]#' "$work/robot.log" > "$work/single.log"
cat > "$work/robot.toml" <<'TOML'
[[module]]
drive = { protocol = "odrive", node = 0 }
steer = { protocol = "odrive", node = 1, gear_ratio = 12.0, zero_rev = 0.25 }
[[module]]
drive = { protocol = "odrive", node = 2, negate = ["speed", "motor-current"] }
steer = { protocol = "odrive", node = 3, gear_ratio = 12.0, zero_rev = 0.25 }
TOML
cpu() { # NAME CMD...: the command's CPU, % of a core over its wall time
    local name=$1; shift
    /usr/bin/time -f "%U %S %e" -o "$work/time" "$@" >/dev/null 2>"$work/$name.err"
    awk -v n="$name" '{printf "%-8s %5.2f %% (%.1f s)\n", n, 100 * ($1 + $2) / $3, $3}' "$work/time"
}
for round in $(seq "$rounds"); do
    echo "round $round"
    cpu single "$bin/pushsense-bridge" can --candump "$work/single.log" --protocol odrive \
        --node 0 --domain "rbc-s$$-$round" --stats-s 0
    domain="rbc-r$$-$round"
    /usr/bin/time -f "%U %S %e" -o "$work/rt-time" "$bin/pushsense-runtime" run \
        --domain "$domain" --stats-s 0 --model models/robot-foc/model.pstable \
        --robot-mass-kg 80 >/dev/null 2>"$work/rt.err" &
    rt=$!
    cpu robot "$bin/pushsense-bridge" can --robot "$work/robot.toml" --candump "$work/robot.log" \
        --domain "$domain" --stats-s 0 --wait-subscribers 1
    pkill -INT -P "$rt" # the runtime itself: time(1) ignores SIGINT
    wait "$rt" || true
    awk '{printf "runtime  %5.2f %% (%.1f s, start-up included)\n", 100 * ($1 + $2) / $3, $3}' "$work/rt-time"
done
