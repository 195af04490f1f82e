#!/usr/bin/env bash
# The ccrd benchmark of the README: ccr-load against a ccrd on this machine,
# over loopback, with the paper's case. Prints one JSON line per run:
#   1. health checks (the trivial-RPC baseline), closed loop
#   2. Solve, closed loop, full case in every request and by system id
#   3. Solve, open loop at half the closed-loop rate of 2 (p99 at half load)
#   4. cold against warm: the server's mean solve time with the cache off / on
#
#   deploy/load-test.sh [BUILD_DIR]     # default build/ (needs ccrd and ccr-load built)
#
# Environment: DURATION (seconds per run, default 10), CONCURRENCY (default 32).
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
BUILD=${1:-$ROOT/build}
DURATION=${DURATION:-10}
CONCURRENCY=${CONCURRENCY:-32}
CASE=$ROOT/tests/data/paper-supportive.json
WORK=$(mktemp -d)
trap 'kill "${CCRD_PID:-}" 2>/dev/null || true; wait 2>/dev/null || true; rm -rf "$WORK"' EXIT

start_ccrd() {  # start_ccrd EXTRA_FLAGS...: ccrd on a free loopback port, PORT set
  rm -f "$WORK/ready"
  "$BUILD/server/ccrd" --listen 127.0.0.1:0 --metrics-listen "" --ready-file "$WORK/ready" "$@" 2>>"$WORK/ccrd.log" &
  CCRD_PID=$!
  for _ in $(seq 200); do [[ -s "$WORK/ready" ]] && break; sleep 0.05; done
  PORT=$(cut -d' ' -f1 "$WORK/ready")
}

stop_ccrd() {
  kill "$CCRD_PID"
  wait "$CCRD_PID" || true
  CCRD_PID=
}

load() {  # load LABEL ARGS...
  local label=$1
  shift
  printf '{"run": "%s", "result": %s}\n' "$label" \
    "$("$BUILD/client/ccr-load" --server "127.0.0.1:$PORT" --case "$CASE" --duration-s "$DURATION" "$@")"
}

echo "# $(date -u +%FT%TZ) $(nproc) cores, load average $(cut -d' ' -f1-3 /proc/loadavg)" >&2
start_ccrd
load health --rpc health --concurrency "$CONCURRENCY"
load solve-full-case --concurrency "$CONCURRENCY"
by_id=$(load solve-by-id --concurrency "$CONCURRENCY" --by-id)
echo "$by_id"
rate=$(sed -E 's/.*"throughput_rps": ([0-9.]+).*/\1/' <<<"$by_id")
half=$(awk -v r="$rate" 'BEGIN { printf "%d", r / 2 }')
load "solve-by-id-open-loop-at-half-rate" --concurrency 64 --by-id --rate "$half"
load "solve-full-case-open-loop-at-half-rate" --concurrency 64 --rate "$half"
load health-open-loop-at-half-rate --rpc health --concurrency 64 --rate "$half"
load warm-mean-solve --concurrency 4 --by-id
stop_ccrd
start_ccrd --cache-max-entries 0
load cold-mean-solve --concurrency 4 --by-id
stop_ccrd
