#!/usr/bin/env bash
# The ROS 2 figures of BENCHMARKS.md "ROS 2", on this machine, over loopback only:
#   1. drive-sim (robot, 1 kHz) → runtime → pushsense-ros2 (every estimate, 1 kHz) → a real
#      rclpy subscriber: sample → rclpy callback latency, with the runtime's own latency from
#      the node's diagnostics next to it; pushsense-ros2's CPU and resident memory over the run;
#   2. the runtime's latency (pushsense-latency, 1 kHz) side by side: without pushsense-ros2,
#      with it and no ROS subscriber, and with a subscriber that stopped reading (SIGSTOP);
#      the node's CPU with no subscriber and with the stopped one;
#   3. the node's CPU with no subscriber, woken by each estimate and with --batch-ms 2 and 5,
#      interleaved (two rounds of SECS each).
#
#   scripts/ros2-bench.sh [SECS [PARTS [NODE_ARGS]]]   # SECS per measurement (default 30),
#                                          # PARTS "1 2" (default); NODE_ARGS: part 1's node options
#   scripts/ros2-bench.sh 20 3             # part 3 only: the batches' CPU
#   scripts/ros2-bench.sh 600 1            # part 1 only, 10 minutes: is the node's memory flat?
#   scripts/ros2-bench.sh 20 1 "--batch-ms 2"   # part 1 with the node forwarding in batches
#
# Root (a network namespace). CPU is the threads' scheduler run time (/proc/PID/task/*/schedstat,
# in ns), not the 100 Hz tick sampling of /proc/PID/stat, which misattributes threads that wake
# for a few µs 1000 times a second.
#
# Release binaries (`cargo build --release -p drive-sim -p pushsense-runtime -p pushsense-ros2
# -p pushsense-tools`) and the peers' venv (scripts/ros2-peers.sh) are needed.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
if [[ ${PUSHSENSE_ROS2_BENCH_NETNS:-} != 1 ]]; then
    exec unshare --net env PUSHSENSE_ROS2_BENCH_NETNS=1 "$0" "$@"
fi
ip link set lo up multicast on
ip route add 224.0.0.0/4 dev lo
secs="${1:-30}"
parts="${2:-1 2}"
read -r -a node_args <<<"${3:-}"
for part in $parts; do
    [[ $part == [123] ]] || { echo "ros2-bench: no part $part (1, 2, 3)" >&2; exit 2; }
done
bin="$root/target/release"
for b in drive-sim pushsense-runtime pushsense-ros2 pushsense-latency; do
    [[ -x $bin/$b ]] || { echo "ros2-bench: $bin/$b missing (cargo build --release ...)" >&2; exit 1; }
done
python="$("$root/scripts/ros2-peers.sh")"
peer="$root/tests/ros2/peer.py"
tmp="$(mktemp -d)"
pids=()
cleanup() { kill "${pids[@]}" 2>/dev/null || true; wait 2>/dev/null || true; rm -rf "$tmp"; }
trap cleanup EXIT
run_ns() { cat /proc/"$1"/task/*/schedstat | awk '{ns += $1} END {print ns}'; }
rss_kib() { awk '/^VmRSS/ {print $2}' "/proc/$1/status"; }

part1() { # the chain into rclpy: latency, CPU, memory
echo "== 1. 1 kHz into rclpy for ${secs} s (pushsense-ros2 ${node_args[*]:-woken per estimate})"
d=rosbench1
"$bin/pushsense-runtime" run --domain $d --drive robot0 --robot-mass-kg 80 --stats-s 0 2>/dev/null &
pids+=($!)
"$bin/pushsense-ros2" run --domain $d --drive robot0 ${node_args[@]+"${node_args[@]}"} 2>"$tmp/ros2.log" &
ros2=$!
pids+=($ros2)
"$bin/drive-sim" run --scenario "$root/drive-sim/scenarios/robot-mixed.toml" --domain $d \
    --drive robot0 --repeat 2>/dev/null &
pids+=($!)
"$python" "$peer" rclpy-diagnostics --topic /diagnostics --count 100000 --timeout $((secs + 60)) \
    >"$tmp/diag.jsonl" 2>/dev/null &
pids+=($!)
sleep 3
t0=$(run_ns $ros2) rss0=$(rss_kib $ros2) s0=$(date +%s.%N)
"$python" "$peer" rclpy-wrench-latency --topic /pushsense/wrench --duration "$secs" >"$tmp/lat.jsonl" &
latpid=$!
rss_max=$rss0 rss_series=() n=0
while kill -0 $latpid 2>/dev/null; do
    r=$(rss_kib $ros2)
    ((r > rss_max)) && rss_max=$r
    ((n++ % 60 == 0)) && rss_series+=("$r")
    sleep 1
done
t1=$(run_ns $ros2) rss1=$(rss_kib $ros2) s1=$(date +%s.%N)
tail -n 1 "$tmp/lat.jsonl"
python3 - "$tmp/diag.jsonl" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1]) if '"status"' in l]
v = [r["status"][0]["values"] for r in rows[-5:]]
print("runtime sample->estimate (last 5 windows): p50 %s us, p99 %s us; levels %s" % (
    [x["runtime_latency_p50_us"] for x in v], [x["runtime_latency_p99_us"] for x in v],
    [r["status"][0]["level"] for r in rows[-5:]]))
PY
awk -v t0="$t0" -v t1="$t1" -v s0="$s0" -v s1="$s1" -v a="$rss0" -v b="$rss1" -v m="$rss_max" \
    'BEGIN { printf "pushsense-ros2: CPU %.2f %% of a core; RSS %d -> %d kB (max %d)\n", 100 * (t1 - t0) / 1e9 / (s1 - s0), a, b, m }'
echo "pushsense-ros2 RSS every 60 s, kB: ${rss_series[*]}"
kill "${pids[@]}" 2>/dev/null || true
wait 2>/dev/null || true
pids=()
}

latency() { # $1: label; the runtime's latency over $secs s at 1 kHz
    "$bin/pushsense-latency" --domain "$2" --duration "${secs}s" --json 2>/dev/null |
        python3 -c "import json,sys; r=json.load(sys.stdin); print('%-34s p50 %5.1f us  p99 %7.1f us  lost %d' % (sys.argv[1], r['p50_us'], r['p99_us'], r['lost']))" "$1"
}
part2() { # the runtime latency with and without the node
echo "== 2. runtime latency, ${secs} s each, same run"
for config in none node stalled; do
    d=rosbench2$config
    "$bin/pushsense-runtime" run --domain $d --stats-s 0 2>/dev/null &
    pids+=($!)
    if [[ $config != none ]]; then
        "$bin/pushsense-ros2" run --domain $d 2>/dev/null &
        node=$!
        pids+=($node)
    fi
    if [[ $config == stalled ]]; then
        "$python" "$peer" rclpy-wrench --topic /pushsense/wrench --count 100000000 --timeout 100000 >/dev/null 2>&1 &
        sub=$!
        pids+=($sub)
        sleep 4
        kill -STOP $sub
    fi
    sleep 1
    [[ $config != none ]] && n0=$(run_ns $node) s0=$(date +%s.%N)
    case $config in
        none) latency "no pushsense-ros2" $d ;;
        node) latency "pushsense-ros2, no subscriber" $d ;;
        stalled) latency "pushsense-ros2, stopped subscriber" $d ;;
    esac
    if [[ $config != none ]]; then
        awk -v a="$n0" -v b="$(run_ns $node)" -v s0="$s0" -v s1="$(date +%s.%N)" \
            'BEGIN { printf "    pushsense-ros2 CPU %.2f %% of a core\n", 100 * (b - a) / 1e9 / (s1 - s0) }'
    fi
    [[ $config == stalled ]] && kill -CONT $sub
    kill "${pids[@]}" 2>/dev/null || true
    wait 2>/dev/null || true
    pids=()
done
}

part3() { # the node's CPU, woken per estimate or in batches
echo "== 3. pushsense-ros2 CPU, no subscriber, ${secs} s per run"
for round in 1 2; do
    for mode in event 2 5; do
        d="rosbench3$mode$round"
        extra=()
        [[ $mode == event ]] || extra=(--batch-ms "$mode")
        "$bin/pushsense-runtime" run --domain "$d" --drive robot0 --robot-mass-kg 80 \
            --stats-s 0 2>/dev/null &
        pids+=($!)
        "$bin/pushsense-ros2" run --domain "$d" --drive robot0 "${extra[@]}" 2>/dev/null &
        ros2=$!
        pids+=($ros2)
        "$bin/drive-sim" run --scenario "$root/drive-sim/scenarios/robot-mixed.toml" \
            --domain "$d" --drive robot0 --repeat 2>/dev/null &
        pids+=($!)
        sleep 3
        t0=$(run_ns $ros2) s0=$(date +%s.%N)
        sleep "$secs"
        t1=$(run_ns $ros2) s1=$(date +%s.%N)
        awk -v a="$t0" -v b="$t1" -v x="$s0" -v y="$s1" -v r="$round" -v m="$mode" \
            'BEGIN { printf "round %s, %-9s pushsense-ros2 CPU %.2f %% of a core\n", r,
                     (m == "event" ? "event" : "batch " m), (b - a) / ((y - x) * 1e9) * 100 }'
        kill "${pids[@]}" 2>/dev/null || true
        wait 2>/dev/null || true
        pids=()
    done
done
}

for part in $parts; do
    "part$part"
done
