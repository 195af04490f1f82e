#!/usr/bin/env bash
# Unary Solve's own cost, by hand, not in ctest: Solve by id at new
# actuations (ccr-load's trajectory walk, every request a new actuation, so a
# cold solve by the one-answer rule) through a ccrd with --workers W, and the
# same lanes' cold solves in-process on W threads (ccr-load --in-process),
# alternating ROUNDS times so that both see the same machine. Prints each
# run's rate and the CPU seconds of ccrd, of the client and of the
# in-process run, and the CPU time per request: on a shared host the rates
# move with the other load, the CPU per request much less.
#
#   deploy/solve-cost.sh [BUILD_DIR] [CCRD_BIN]     # default build/, its ccrd
#
# Environment: WORKERS (2), LANES (8), DURATION_S (6), ROUNDS (3).
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
BUILD=${1:-$ROOT/build}
CCRD=${2:-$BUILD/server/ccrd}
WORKERS=${WORKERS:-2}
LANES=${LANES:-8}
DURATION_S=${DURATION_S:-6}
ROUNDS=${ROUNDS:-3}
CASE=$ROOT/tests/data/paper-supportive.json
LOAD=$BUILD/client/ccr-load
for bin in "$CCRD" "$LOAD" /usr/bin/time; do
  [[ -x "$bin" ]] || { echo "solve-cost: $bin is missing" >&2; exit 1; }
done
WORK=$(mktemp -d)
PID=
cleanup() {
  [[ -n "$PID" ]] && kill "$PID" 2>/dev/null || true
  rm -rf "$WORK"
}
trap cleanup EXIT

field() { grep -o "\"$1\": [0-9.]*" | head -1 | grep -o '[0-9.]*$'; }
cpu() { awk '{print $1 + $2}' "$1"; }

for round in $(seq 1 "$ROUNDS"); do
  rm -f "$WORK/ready"
  /usr/bin/time -f "%U %S" -o "$WORK/ccrd.time" "$CCRD" --listen 127.0.0.1:0 --metrics-listen "" \
    --workers "$WORKERS" --ready-file "$WORK/ready" 2>"$WORK/ccrd.log" &
  PID=$!
  until [[ -s "$WORK/ready" ]]; do sleep 0.05; done
  port=$(cut -d' ' -f1 "$WORK/ready")
  /usr/bin/time -f "%U %S" -o "$WORK/load.time" "$LOAD" --server "127.0.0.1:$port" --case "$CASE" --by-id \
    --rpc solve --concurrency "$LANES" --duration-s "$DURATION_S" --warmup-s 0.5 >"$WORK/load.json"
  pkill -TERM -P "$PID" 2>/dev/null || kill -TERM "$PID"
  wait "$PID" || true
  PID=
  requests=$(field requests <"$WORK/load.json")
  rate=$(field throughput_rps <"$WORK/load.json")
  /usr/bin/time -f "%U %S" -o "$WORK/in.time" "$LOAD" --in-process "$WORKERS" --case "$CASE" \
    --concurrency "$LANES" --duration-s "$DURATION_S" --warmup-s 0.5 >"$WORK/in.json"
  in_requests=$(field requests <"$WORK/in.json")
  in_rate=$(field throughput_rps <"$WORK/in.json")
  awk -v r="$round" -v n="$requests" -v rate="$rate" -v sc="$(cpu "$WORK/ccrd.time")" -v cc="$(cpu "$WORK/load.time")" \
    -v ni="$in_requests" -v irate="$in_rate" -v ic="$(cpu "$WORK/in.time")" 'BEGIN {
      printf "round %d: ccrd %.1f/s (ccrd %.0f us + client %.0f us CPU a request) | in-process %.1f/s (%.0f us CPU a solve) | rate ratio %.2f, CPU ratio %.2f\n",
        r, rate, 1e6 * sc / n, 1e6 * cc / n, irate, 1e6 * ic / ni, rate / irate, (ic / ni) / ((sc + cc) / n) }'
done
