#!/usr/bin/env bash
# Smoke test of the aarch64 deliverables under qemu-user: the aarch64 `pushsense-runtime run`
# and the aarch64 `drive-sim run` (case 5, run 0: 1000 samples at 1 kHz) exchange samples and
# estimates over iceoryx2 in a private domain, as two emulated processes.
#
#   scripts/aarch64-smoke.sh [DIR]     # DIR: the binaries, default dist/aarch64
#
# Checks, from what the two processes report: drive-sim's `--json` report (samples published)
# and the runtime's final `stopped by signal` log line after SIGTERM (its LiveReport: samples
# received and answered, samples lost in sequence gaps, STALE heartbeats, messages published
# on the force stream). It passes when all 1000 samples were received and answered, none was
# lost, one estimate per answer plus the heartbeats was published and the runtime exited 0.
set -euo pipefail
cd "$(dirname "$0")/.."

DIR=${1:-dist/aarch64}
QEMU=(qemu-aarch64 -L /usr/aarch64-linux-gnu)
DOMAIN="smoke-$$"
LOGS=$(mktemp -d "${TMPDIR:-/tmp}/pushsense-smoke.XXXXXX")
runtime_pid=

die() {
    echo "aarch64-smoke: FAIL: $*" >&2
    for f in "$LOGS"/*.log; do
        [[ -f $f ]] && { echo "--- $f (tail)" >&2; tail -n 20 "$f" >&2; }
    done
    exit 1
}
cleanup() {
    if [[ -n $runtime_pid ]] && kill -0 "$runtime_pid" 2>/dev/null; then
        kill -KILL "$runtime_pid" 2>/dev/null || true
    fi
}
trap cleanup EXIT

command -v qemu-aarch64 >/dev/null || die "qemu-aarch64 not found: apt-get install qemu-user"
[[ -d /usr/aarch64-linux-gnu/lib ]] ||
    die "/usr/aarch64-linux-gnu (the aarch64 glibc) not found: apt-get install libc6-dev-arm64-cross"
for b in pushsense-runtime drive-sim; do
    [[ -x $DIR/$b ]] || die "$DIR/$b not found: run scripts/jetson-dist.sh first"
done
echo "== aarch64 smoke test under qemu: domain $DOMAIN, logs in $LOGS"

# Plain log lines (no ANSI colours) so the report can be parsed.
export NO_COLOR=1 RUST_LOG=info
"${QEMU[@]}" "$DIR/pushsense-runtime" run --domain "$DOMAIN" --stats-s 1 \
    >"$LOGS/runtime.log" 2>&1 &
runtime_pid=$!

# The runtime logs `running` once its subscriber exists (iceoryx2 keeps no history, so the
# publisher must start after it).
for _ in $(seq 300); do
    grep -q ' running' "$LOGS/runtime.log" && break
    kill -0 "$runtime_pid" 2>/dev/null || die "the runtime exited before running"
    sleep 0.1
done
grep -q ' running' "$LOGS/runtime.log" || die "the runtime did not start within 30 s"

timeout 120 "${QEMU[@]}" "$DIR/drive-sim" run --case 5 --run 0 --domain "$DOMAIN" --linger-ms 500 \
    --json >"$LOGS/drive-sim.json" 2>"$LOGS/drive-sim.log" || die "drive-sim failed or timed out ($?)"
published=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["published"])' \
    "$LOGS/drive-sim.json") || die "no JSON report from drive-sim"

# Wait (at most 30 s) until the runtime's once-a-second stats line counts every sample, so a
# slow emulation host cannot stop it early; its STALE heartbeats accrue meanwhile. Then stop it.
for _ in $(seq 300); do
    seen=$(grep -o 'received=[0-9]*' "$LOGS/runtime.log" | tail -n 1 | cut -d= -f2 || true)
    [[ -n $seen ]] && ((seen >= published)) && break
    kill -0 "$runtime_pid" 2>/dev/null || die "the runtime exited before SIGTERM"
    sleep 0.1
done
kill -TERM "$runtime_pid"
for _ in $(seq 100); do
    kill -0 "$runtime_pid" 2>/dev/null || break
    sleep 0.1
done
kill -0 "$runtime_pid" 2>/dev/null && die "the runtime did not stop within 10 s of SIGTERM"
status=0
wait "$runtime_pid" || status=$?
runtime_pid=
((status == 0)) || die "the runtime exited with status $status after SIGTERM"

report=$(grep 'stopped by signal' "$LOGS/runtime.log") || die "no final report from the runtime"
field() {
    sed -n "s/.*[ {]$1: \([0-9]*\).*/\1/p" <<<"$report"
}
received=$(field received) answered=$(field answered) lost=$(field lost)
stale=$(field stale_heartbeats) estimates=$(field published)
for v in received answered lost stale estimates; do
    [[ -n ${!v} ]] || die "the runtime's report has no '$v' count: $report"
done
echo "drive-sim published $published samples; runtime received $received, answered $answered," \
    "lost $lost, published $estimates = $answered estimates + $stale STALE heartbeats"
((published == 1000)) || die "drive-sim published $published samples, expected 1000"
((received == published)) || die "the runtime received $received of $published samples"
((answered == received)) || die "the runtime answered $answered of $received samples"
((lost == 0)) || die "the runtime counted $lost lost samples"
((estimates == answered + stale)) ||
    die "the runtime published $estimates messages for $answered answers and $stale heartbeats"
rm -rf "$LOGS"
echo "== aarch64 smoke test passed"
