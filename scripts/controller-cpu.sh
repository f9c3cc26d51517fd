#!/usr/bin/env bash
# The compliance controller's CPU by command rate, side by side with what a bare timer wake-up
# costs on this machine (BENCHMARKS.md "Closed loop live"): in each round, at once and for
# SECONDS, pushsense-controller at --rate-hz 1000 and 500 (each in its own domain, no
# estimator: every tick drains an empty force stream, steps, publishes a command — its loop
# without the one or two estimates a live stream adds) and a 6-line C program that only
# sleeps to successive absolute 1 ms and 2 ms deadlines (clock_nanosleep, TIMER_ABSTIME).
# Prints each one's run time (/proc/PID/task/*/schedstat) as % of a core.
#
#   scripts/controller-cpu.sh [SECONDS per round, default 20] [ROUNDS, default 3]
#
# Needs a C compiler (cc) for the bare sleeper.
set -euo pipefail
cd "$(dirname "$0")/.."
SECS=${1:-20}
ROUNDS=${2:-3}
cargo build --release --quiet -p pushsense-controller
BIN=${CARGO_TARGET_DIR:-target}/release
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
cc -O2 -x c -o "$WORK/sleeper" - <<'EOF'
#include <stdlib.h>
#include <time.h>
int main(int argc, char **argv) {
    long period = atol(argv[1]);
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    for (;;) {
        t.tv_nsec += period;
        while (t.tv_nsec >= 1000000000) { t.tv_nsec -= 1000000000; t.tv_sec++; }
        clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &t, 0);
    }
}
EOF
cpu_ns() { # PID: the run time of all its threads so far, ns
    cat /proc/"$1"/task/*/schedstat | awk '{s += $1} END {print s}'
}
for round in $(seq 1 "$ROUNDS"); do
    names=() pids=()
    for hz in 1000 500; do
        "$BIN/pushsense-controller" run --domain "ctlcpu-$hz-$$" --drive robot0 --rate-hz "$hz" \
            2>"$WORK/controller-$hz.log" &
        names+=("controller --rate-hz $hz") pids+=($!)
    done
    for ms in 1 2; do
        "$WORK/sleeper" $((ms * 1000000)) &
        names+=("bare sleeper, $ms ms") pids+=($!)
    done
    sleep 2
    start=() ; for p in "${pids[@]}"; do start+=("$(cpu_ns "$p")"); done
    t0=$(date +%s%N)
    sleep "$SECS"
    end=() ; for p in "${pids[@]}"; do end+=("$(cpu_ns "$p")"); done
    t1=$(date +%s%N)
    line="round $round:"
    for i in "${!pids[@]}"; do
        line+=$(awk -v a="${start[$i]}" -v b="${end[$i]}" -v t=$((t1 - t0)) -v n="${names[$i]}" \
            'BEGIN {printf "  %s %.2f %%;", n, 100 * (b - a) / t}')
    done
    echo "$line"
    kill -TERM "${pids[@]}"
    wait "${pids[@]}" 2>/dev/null || true
done
