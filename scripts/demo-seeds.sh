#!/usr/bin/env bash
# The README's demo on many seeds (R1 on every one?): runs `pushsense demo --seed S --json`
# for S = 1..N (default 50), one after the other (each is a 6 s real-time run), and prints
# per seed the worst 100 ms window and the pushes that failed R1, then the worst over all.
#
#   scripts/demo-seeds.sh [N] [-- extra demo arguments, e.g. --model FILE]
#
# A benchmark, not a test: it takes about N × 7 s. Needs python3 (to read the JSON lines).
set -euo pipefail
cd "$(dirname "$0")/.."
N=${1:-50}
shift || true
[[ ${1:-} == -- ]] && shift
cargo build --release --quiet -p pushsense-tools -p pushsense-runtime -p drive-sim --bins
BIN=${CARGO_TARGET_DIR:-target}/release
OUT=$(mktemp "${TMPDIR:-/tmp}/pushsense-demo-seeds.XXXXXX")
trap 'rm -f "$OUT"' EXIT
for seed in $(seq 1 "$N"); do
    # Outside cargo the demo takes the binaries next to it (just built above).
    "$BIN/pushsense" demo --seed "$seed" --json "$@" | grep '^{' | tail -n 1 |
        sed "s/^/$seed /" >>"$OUT"
done
python3 - "$OUT" <<'PY'
import json, sys
worst, failed, rows = 0.0, 0, []
for line in open(sys.argv[1]):
    seed, text = line.split(" ", 1)
    s = json.loads(text)
    m = s["metrics"]
    if m is None:
        print(f"seed {seed}: not scored ({s['lost']} samples lost)")
        failed += 1
        continue
    w = m["window_max_abs_err_n"]
    bad = [p for p in s["pushes"] if not p["within_r1"]]
    failed += bool(bad)
    worst = max(worst, w)
    print(f"seed {seed}: worst window {w:.2f} N, {len(s['pushes'])} pushes, "
          f"{len(bad)} failing R1, lost {s['lost']}")
print(f"{failed} of the seeds failed R1 or were not scored; worst window over all: {worst:.2f} N")
sys.exit(1 if failed else 0)
PY
