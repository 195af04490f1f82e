#!/usr/bin/env bash
# The DDS bridge's benchmark (docs/performance.md's DDS rows), by hand, not in
# ctest: ccrd --dds on loopback, N simulated drivers at RATE_HZ for
# DURATION_S, one subscriber (ccr dds-echo --brief) on every shape. Per
# system: shapes received, latency from the driver's write (the newest source
# timestamp of the inputs) to the shape received, p50 / p99 / max, and the
# bridge's own counters (solved, superseded). Then the same for more systems,
# to see how many one machine keeps up with at that rate.
#
#   deploy/dds-bench.sh [BUILD_DIR]      # default build/
#
# Environment: RATE_HZ (default 1000), DURATION_S (60), SYSTEMS ("1 2 3 4":
# the system counts to run), DOMAIN (60), WORKERS (ccrd's gRPC workers, 1),
# ROS2 (none: the bridge's own topics only, the default; path: plus the ROS 2
# Path and tip pose; all: plus TF and markers, docs/ros2.md).
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
BUILD=${1:-$ROOT/build}
RATE_HZ=${RATE_HZ:-1000}
DURATION_S=${DURATION_S:-60}
SYSTEMS=${SYSTEMS:-"1 2 3 4"}
DOMAIN=${DOMAIN:-60}
ROS2=${ROS2:-none}
case "$ROS2" in none|path|all) ;; *) echo "dds-bench: ROS2=$ROS2 is not none, path or all" >&2; exit 2 ;; esac
export CYCLONEDDS_URI=file://$ROOT/deploy/cyclonedds-loopback.xml
for bin in "$BUILD/server/ccrd" "$BUILD/ccr" "$BUILD/client/ccr-sim-driver"; do
  [[ -x "$bin" ]] || { echo "dds-bench: $bin is missing (cmake --build $BUILD)" >&2; exit 1; }
done

WORK=$(mktemp -d)
PIDS=()
cleanup() {
  for pid in "${PIDS[@]}"; do kill "$pid" 2>/dev/null || true; done
  rm -rf "$WORK"
}
trap cleanup EXIT

echo "dds-bench: $RATE_HZ Hz for $DURATION_S s per driver, systems: $SYSTEMS; ROS 2 topics: $ROS2; $(nproc) cores; loopback"
for n in $SYSTEMS; do
  # The config: system 1 is the built-in default, the others the same
  # catheter pair registered from its case file; driver ids sK-<robot>.
  python3 - "$n" "$ROOT/tests/data/paper-supportive.json" "$ROS2" >"$WORK/ccrd.json" <<'PY'
import json, sys
n, case, ros2 = int(sys.argv[1]), sys.argv[2], sys.argv[3]
systems = []
for k in range(1, n + 1):
    s = {"system": "default" if k == 1 else f"s{k}",
         "robots": [{"driver_id": f"s{k}-operative", "robot": "operative"},
                    {"driver_id": f"s{k}-supportive", "robot": "supportive"}]}
    if k > 1:
        s["case_file"] = case
    systems.append(s)
print(json.dumps({"dds": {"systems": systems, "ros2": ros2 != "none",
                          "tf": ros2 == "all", "markers": ros2 == "all"}}))
PY
  "$BUILD/server/ccrd" --dds --dds-domain "$DOMAIN" --config "$WORK/ccrd.json" --listen 127.0.0.1:0 \
    --metrics-listen "" --workers "${WORKERS:-1}" --ready-file "$WORK/ready" 2>"$WORK/ccrd.err" &
  CCRD=$!
  PIDS+=("$CCRD")
  for _ in $(seq 200); do [[ -f "$WORK/ready" ]] && break; sleep 0.05; done
  "$BUILD/ccr" dds-echo --dds-domain "$DOMAIN" --topic shape --brief --timeout-s $((DURATION_S + 8)) \
    >"$WORK/shapes.jsonl" 2>/dev/null &
  ECHO=$!
  PIDS+=("$ECHO")
  if [[ "$ROS2" == all ]]; then
    # Real ROS-side subscribers, so that TF and markers are delivered, not only written.
    for topic in tf markers; do
      "$BUILD/ccr" dds-echo --dds-domain "$DOMAIN" --topic "$topic" --brief --timeout-s $((DURATION_S + 8)) \
        >/dev/null 2>&1 &
      PIDS+=($!)
    done
  fi
  sleep 1  # discovery
  DRIVERS=()
  for k in $(seq "$n"); do
    "$BUILD/client/ccr-sim-driver" --dds-domain "$DOMAIN" --rate-hz "$RATE_HZ" --duration-s "$DURATION_S" \
      --robot-ids "s$k-operative,s$k-supportive" 2>"$WORK/driver$k.err" &
    DRIVERS+=($!)
  done
  PIDS+=("${DRIVERS[@]}")
  wait "${DRIVERS[@]}"
  sleep 1
  "$BUILD/ccr" dds-echo --dds-domain "$DOMAIN" --topic status --count "$n" --timeout-s 10 >"$WORK/status.jsonl"
  kill "$ECHO" 2>/dev/null || true
  kill -TERM "$CCRD"
  wait "$CCRD" 2>/dev/null || true
  python3 - "$n" "$RATE_HZ" "$DURATION_S" "$WORK/shapes.jsonl" "$WORK/status.jsonl" <<'PY'
import json, sys
n, rate, duration = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
shapes = {}
for line in open(sys.argv[4]):
    try:
        s = json.loads(line)
    except ValueError:
        continue  # the last line, cut by kill
    shapes.setdefault(s["system_id"], []).append((s["received_ns"] - s["actuation_timestamp_ns"]) / 1000.0)
status = {s["system_id"]: s for s in map(json.loads, open(sys.argv[5]))}
ticks = rate * duration
print(f"\n{n} system(s) at {rate:g} Hz, {duration:g} s ({ticks:.0f} driver ticks each, 2 robots a tick):")
print(f"  {'system':8} {'shapes':>7} {'solved':>7} {'samples':>8} {'consumed':>8} {'supersed.':>9} {'unaccounted':>11} "
      f"{'p50 us':>8} {'p99 us':>8} {'max us':>9}")
for sid in sorted(status):
    lat = sorted(shapes.get(sid, [0.0]))
    q = lambda p: lat[min(len(lat) - 1, int(p * len(lat)))]
    st = status[sid]
    # Every accepted sample is consumed by a solve or superseded (or, at the
    # very end, still pending: at most one per robot).
    unaccounted = st['received'] - st['rejected'] - st['consumed'] - st['superseded']
    print(f"  {sid:8} {len(shapes.get(sid, [])):7d} {st['solved']:7d} {st['received']:8d} {st['consumed']:8d} "
          f"{st['superseded']:9d} {unaccounted:11d} {q(0.5):8.0f} {q(0.99):8.0f} {lat[-1]:9.0f}")
PY
  rm -f "$WORK/ready"
  DOMAIN=$((DOMAIN + 1))
done
