#!/bin/sh
# Runs libFuzzer on pushsense's harnesses: `fuzzing/run.sh [SECONDS] [TARGET...]` (default 120 s
# each, every target); with RUNS=N in the environment each target stops after N executions
# instead (e.g. RUNS=1000000 fuzzing/run.sh 0 session). Needs nightly and cargo-fuzz (`cargo install cargo-fuzz`). The corpus
# starts from the repository's own files (pushsense-fuzz-seeds) and grows in
# target/fuzz-corpus/<target>; crashes land in fuzzing/fuzz/artifacts/<target>/. Prints each
# target's last libFuzzer status line (executions, coverage) and exits non-zero on a crash.
set -eu
cd "$(dirname "$0")"
secs=${1:-120}
[ $# -gt 0 ] && shift
targets=${*:-"weight_table observer_table platform_table scenario manifest candump_line csv can_frame controller_params robot_file session"}
root=$(cd .. && pwd)
export CARGO_TARGET_DIR="$root/target/fuzz"
corpus="$root/target/fuzz-corpus"
cargo run -q -p pushsense-fuzzing --bin pushsense-fuzz-seeds -- "$corpus" >/dev/null
status=0
for t in $targets; do
    log="$corpus/$t.log"
    if [ -n "${RUNS:-}" ]; then limit="-runs=$RUNS"; else limit="-max_total_time=$secs"; fi
    start=$(date +%s)
    if cargo +nightly fuzz run -O "$t" "$corpus/$t" -- "$limit" -timeout=10 \
        -rss_limit_mb=4096 -print_final_stats=1 >"$log" 2>&1; then
        result=ok
    else
        result=CRASH
        status=1
    fi
    runs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo '?')
    cov=$(grep -E '^#[0-9]+' "$log" | tail -1 | grep -o 'cov: [0-9]* ft: [0-9]*' || echo '?')
    echo "$t: $result, $runs executions in $(( $(date +%s) - start )) s, $cov (log: $log)"
done
exit $status
