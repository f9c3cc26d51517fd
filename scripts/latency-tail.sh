#!/usr/bin/env bash
# The latency tail side by side (BENCHMARKS.md "Latency tail"): the runtime and
# pushsense-latency at 1 kHz in configurations that each remove one suspected cause of the
# blocking-mode p99, interleaved round after round so the machine's load hits them alike:
#
#   plain       blocking, nothing set
#   locked      runtime --lock-memory (mlockall after start-up: no page faults in the loop)
#   rt          runtime --lock-memory --pin 1 --fifo 50, harness --pin 0 --fifo 50
#   busy-pinned --wait busy-poll on both sides, runtime --lock-memory --pin 1, harness --pin 0
#               (no SCHED_FIFO: two spinning FIFO threads would starve this 2-core machine)
#
#   scripts/latency-tail.sh [SECONDS per run, default 30] [ROUNDS, default 2]
#
# Prints one line per run (p50, p99, p99.9, max, lost, runtime CPU) and what each side ran
# with. Needs root (or CAP_SYS_NICE + CAP_IPC_LOCK) for the rt rows; otherwise the runtime
# refuses to start and says which privilege is missing.
set -euo pipefail
cd "$(dirname "$0")/.."
SECS=${1:-30}
ROUNDS=${2:-2}
cargo build --release --quiet -p pushsense-runtime -p pushsense-tools --bins
BIN=${CARGO_TARGET_DIR:-target}/release
run() { # name, wait mode, runtime flags, harness flags
    local name=$1 wait=$2 rt_flags=$3 h_flags=$4
    local domain="tail-$name-$$"
    # shellcheck disable=SC2086
    "$BIN/pushsense-runtime" run --domain "$domain" --wait "$wait" --stats-s 0 $rt_flags \
        2>"/tmp/$domain.log" &
    local pid=$!
    sleep 1
    # shellcheck disable=SC2086
    "$BIN/pushsense-latency" --domain "$domain" --wait "$wait" --duration "${SECS}s" \
        --runtime-pid "$pid" --json $h_flags | python3 -c "
import json, sys
r = json.loads(sys.stdin.read())
print(f\"$name: p50 {r['p50_us']} p99 {r['p99_us']} p99.9 {r['p999_us']} max {r['max_us']} us, \"
      f\"(in p99 {r['to_runtime']['p99_us']:.0f}, back p99 {r['back']['p99_us']:.0f}), \"
      f\"lost {r['lost']}, late {r['late']}, runtime CPU {r['runtime_cpu_percent']:.2f} %, \"
      f\"runtime [{r['runtime_settings']}], harness [{r['harness_settings']}]\")"
    kill -TERM "$pid"
    wait "$pid" || true
    rm -f "/tmp/$domain.log"
}
for round in $(seq 1 "$ROUNDS"); do
    echo "round $round ($SECS s per run)"
    run plain blocking "" ""
    run locked blocking "--lock-memory" ""
    run rt blocking "--lock-memory --pin 1 --fifo 50" "--pin 0 --fifo 50"
    run busy-pinned busy-poll "--lock-memory --pin 1" "--pin 0"
done
