#!/usr/bin/env bash
# The ccrd load test of the README: ccr-load scenarios against ccrd on this
# machine, over loopback, with the paper's case; a report in Markdown and JSON.
#
#   deploy/load-test.sh [--build DIR] [--out DIR] [--duration-s S] [--concurrency C]
#                       [--soak-min N] [--quick]
#
# Scenarios (each a ccr-load run of --duration-s seconds, default 10):
#   health           the trivial-RPC baseline (grpc.health.v1 Check), closed loop
#   solve-trajectory Solve by system id along each lane's trajectory (each answer
#                    the cold solve's: a new actuation is a cold solve)
#   solve-repeated   Solve by id of the same actuation again (the cached cold answer)
#   stream-trajectory the trajectory on one SolveStream per lane (follows its history warm)
#   solve-full-case  Solve along the trajectory, every request carrying the whole case
#   cold-random      Solve at random actuations inside the limits (cold solves)
#   jacobian         Jacobian along the trajectory
#   ik               IK tracking the tip's trajectory from the last answer
#   workspace        small Workspace calls (50 samples each)
#   mixed            14 solve : 3 jacobian : 2 ik : 1 workspace
#   open-loop-half   Solve by id, open loop at half the solve-trajectory rate (p99 at half load)
#   replicas-1/-3    solve-trajectory against 1 and against 3 ccrd replicas (round_robin)
#                    with the cache hit ratio of each (every replica warms its own cache)
# --soak-min N adds a soak: mixed traffic, open loop at 80% of the mixed
# scenario's measured capacity, for N minutes; ccrd's RSS sampled every 10 s.
# The pass criteria of the soak: no error, RSS growth under 10% (from the first
# sample after one minute of warm-up to the last).
# --quick: 2 s per scenario (a smoke test of the script itself).
#
# Prints the Markdown report; writes OUT/load-report.md and OUT/load-report.json
# (default OUT: BUILD/load-report). Exit 0 when every run had no error (and the
# soak passed), 1 otherwise. Everything runs on 127.0.0.1 and stops by itself.
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
BUILD=$ROOT/build
OUT=
DURATION=10
CONCURRENCY=32
SOAK_MIN=0
while (($#)); do
  case "$1" in
    --build) BUILD=$2; shift 2 ;;
    --out) OUT=$2; shift 2 ;;
    --duration-s) DURATION=$2; shift 2 ;;
    --concurrency) CONCURRENCY=$2; shift 2 ;;
    --soak-min) SOAK_MIN=$2; shift 2 ;;
    --quick) DURATION=2; shift ;;
    -h | --help) sed -n '2,28p' "$0"; exit 0 ;;
    *) echo "load-test.sh: unknown argument $1" >&2; exit 2 ;;
  esac
done
OUT=${OUT:-$BUILD/load-report}
mkdir -p "$OUT"
CCRD=$BUILD/server/ccrd
LOAD=$BUILD/client/ccr-load
for program in "$CCRD" "$LOAD"; do
  [[ -x "$program" ]] || { echo "load-test.sh: $program not built (cmake --build $BUILD --target ccrd ccr-load)" >&2; exit 2; }
done
CASE=$ROOT/tests/data/paper-supportive.json
WORK=$(mktemp -d)
PIDS=()
cleanup() {
  for pid in "${PIDS[@]}"; do kill "$pid" 2>/dev/null || true; done
  wait 2>/dev/null || true
  rm -rf "$WORK"
}
trap cleanup EXIT

start_ccrd() {  # start_ccrd NAME EXTRA_FLAGS...: ccrd on a free loopback port; sets PORT and PID
  local name=$1
  shift
  rm -f "$WORK/$name.ready"
  "$CCRD" --listen 127.0.0.1:0 --metrics-listen "" --ready-file "$WORK/$name.ready" "$@" 2>>"$WORK/$name.log" &
  PID=$!
  PIDS+=("$PID")
  for _ in $(seq 600); do [[ -s "$WORK/$name.ready" ]] && break; sleep 0.05; done
  [[ -s "$WORK/$name.ready" ]] || { cat "$WORK/$name.log" >&2; echo "ccrd $name did not start" >&2; exit 1; }
  PORT=$(cut -d' ' -f1 "$WORK/$name.ready")
}

stop_all() {
  for pid in "${PIDS[@]}"; do kill "$pid" 2>/dev/null || true; done
  for pid in "${PIDS[@]}"; do wait "$pid" 2>/dev/null || true; done
  PIDS=()
}

RESULTS=$WORK/results.jsonl
: >"$RESULTS"
FAILED=0
run() {  # run LABEL TARGET CCR_LOAD_ARGS...: one scenario, its JSON appended to RESULTS
  local label=$1 target=$2
  shift 2
  local result status=0
  result=$("$LOAD" --server "$target" --case "$CASE" --duration-s "$DURATION" "$@" 2>"$WORK/$label.err") || status=$?
  [[ -n "$result" ]] || result='{"requests": 0, "errors": -1}'
  ((status == 0)) || FAILED=1
  printf '{"scenario": "%s", "args": "%s", "result": %s}\n' "$label" "$*" "$result" >>"$RESULTS"
  echo "  $label: $(cut -c1-150 <<<"$result")" >&2
}
field() { /usr/bin/python3 -c 'import json,sys; print(json.loads(sys.argv[1])["result"][sys.argv[2]])' "$1" "$2"; }

echo "# load test, $(date -u +%FT%TZ), $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)" >&2
start_ccrd main
MAIN=127.0.0.1:$PORT
run health "$MAIN" --rpc health --concurrency "$CONCURRENCY"
run solve-trajectory "$MAIN" --by-id --concurrency "$CONCURRENCY"
run solve-repeated "$MAIN" --by-id --perturb-mm 0 --concurrency "$CONCURRENCY"
run stream-trajectory "$MAIN" --rpc stream --by-id --concurrency "$CONCURRENCY"
run solve-full-case "$MAIN" --concurrency "$CONCURRENCY"
run cold-random "$MAIN" --by-id --walk random --concurrency "$CONCURRENCY"
run jacobian "$MAIN" --rpc jacobian --by-id --concurrency "$CONCURRENCY"
run ik "$MAIN" --rpc ik --by-id --concurrency 8
run workspace "$MAIN" --rpc workspace --by-id --concurrency 4 --workspace-samples 50
run mixed "$MAIN" --rpc mixed --by-id --concurrency "$CONCURRENCY" --workspace-samples 20
warm_rate=$(field "$(grep '"solve-trajectory"' "$RESULTS")" throughput_rps)
run open-loop-half "$MAIN" --by-id --concurrency 64 --rate "$(awk -v r="$warm_rate" 'BEGIN { printf "%d", r / 2 }')"
stop_all

# One replica against three (each a fresh cache), the same total concurrency.
start_ccrd one
run replicas-1 "127.0.0.1:$PORT" --concurrency "$CONCURRENCY"
stop_all
addresses=()
for i in 0 1 2; do
  start_ccrd "replica$i"
  addresses+=("127.0.0.1:$PORT")
done
target=ipv4:$(IFS=,; echo "${addresses[*]}")
run replicas-3 "$target" --concurrency "$CONCURRENCY"
stop_all

SOAK_JSON=null
if ((SOAK_MIN > 0)); then
  mixed_rate=$(field "$(grep '"mixed"' "$RESULTS")" throughput_rps)
  soak_rate=$(awk -v r="$mixed_rate" 'BEGIN { printf "%d", r * 0.8 }')
  start_ccrd soak
  echo "  soak: $SOAK_MIN min of mixed traffic at $soak_rate/s (80% of $mixed_rate)" >&2
  rss_samples=$WORK/rss.txt
  : >"$rss_samples"
  (
    start=$SECONDS
    while kill -0 "$PID" 2>/dev/null; do
      echo "$((SECONDS - start)) $(awk '/VmRSS/ { print $2 }' "/proc/$PID/status" 2>/dev/null || echo 0)" >>"$rss_samples"
      sleep 10
    done
  ) &
  sampler=$!
  soak_result=$("$LOAD" --server "127.0.0.1:$PORT" --case "$CASE" --by-id --rpc mixed --workspace-samples 20 \
    --duration-s "$((SOAK_MIN * 60))" --warmup-s 0 --concurrency 256 --rate "$soak_rate" 2>"$WORK/soak.err") || true
  echo "$(($(tail -1 "$rss_samples" | cut -d' ' -f1) + 10)) $(awk '/VmRSS/ { print $2 }' "/proc/$PID/status")" >>"$rss_samples"
  stop_all
  kill "$sampler" 2>/dev/null || true
  SOAK_JSON=$(/usr/bin/python3 - "$soak_result" "$rss_samples" "$SOAK_MIN" <<'PY'
import json, sys
result = json.loads(sys.argv[1]) if sys.argv[1] else {"errors": -1}
samples = [tuple(map(int, l.split())) for l in open(sys.argv[2]) if l.strip()]
after_warmup = [kb for t, kb in samples if t >= 60] or [kb for _, kb in samples]
start_kb, end_kb = after_warmup[0], after_warmup[-1]
growth = (end_kb - start_kb) / start_kb if start_kb else 0.0
print(json.dumps({"minutes": float(sys.argv[3]), "result": result, "rss_kb": samples,
                  "rss_start_kb": start_kb, "rss_end_kb": end_kb, "rss_growth": growth,
                  "pass": result.get("errors") == 0 and growth < 0.10}))
PY
)
  grep -q '"pass": true' <<<"$SOAK_JSON" || FAILED=1
fi

/usr/bin/python3 - "$RESULTS" "$SOAK_JSON" "$OUT" "$(nproc)" "$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)" <<'PY'
import datetime, json, sys
runs = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
soak = json.loads(sys.argv[2])
out, cores, cpu = sys.argv[3], sys.argv[4], sys.argv[5]
date = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
by = {r["scenario"]: r["result"] for r in runs}
health = by.get("health", {}).get("throughput_rps", 0) or 1
lines = [f"# ccrd load test, {date}", "",
         f"{cores} cores ({cpu}), loopback, `tests/data/paper-supportive.json`; "
         "command: `deploy/load-test.sh` (latencies of successful calls, µs).", "",
         "| scenario | calls | errors | calls/s | vs health | p50 | p90 | p99 | max | cache hits |",
         "|---|---|---|---|---|---|---|---|---|---|"]
for r in runs:
    x = r["result"]
    lat = x.get("latency_us", {})
    lines.append(f"| {r['scenario']} | {x.get('requests', 0)} | {x.get('errors')} | {x.get('throughput_rps', 0):.0f} | "
                 f"{x.get('throughput_rps', 0) / health:.2f} | {lat.get('p50', 0):.0f} | {lat.get('p90', 0):.0f} | "
                 f"{lat.get('p99', 0):.0f} | {lat.get('max', 0):.0f} | {x.get('cache_hit_ratio', 0):.3f} |")
if soak:
    x = soak["result"]
    lat = x.get("latency_us", {})
    lines += ["", f"Soak: {soak['minutes']:g} min of mixed traffic, open loop at {x.get('rate', 0):.0f} calls/s "
              f"(80% of the mixed scenario's capacity): {x.get('requests', 0)} calls, {x.get('errors')} errors, "
              f"p50 / p99 {lat.get('p50', 0):.0f} / {lat.get('p99', 0):.0f} µs; ccrd RSS "
              f"{soak['rss_start_kb'] / 1024:.1f} MiB after the first minute, {soak['rss_end_kb'] / 1024:.1f} MiB "
              f"at the end ({100 * soak['rss_growth']:+.1f}%): **{'PASS' if soak['pass'] else 'FAIL'}**."]
text = "\n".join(lines) + "\n"
open(f"{out}/load-report.md", "w").write(text)
json.dump({"date": date, "cores": int(cores), "cpu": cpu, "runs": runs, "soak": soak},
          open(f"{out}/load-report.json", "w"), indent=1)
print(text)
PY
exit "$FAILED"
