#!/usr/bin/env bash
# Runs the libFuzzer targets of tests/fuzz, seeded from the reference cases
# (tests/data/ and the shared cases), each for a bounded time or input count.
# Exit non-zero, with the crashing input kept in WORK/artifacts, if any input
# crashes or draws a sanitizer report.
#
#   run_fuzz.sh BUILD_DIR SOURCE_DIR WORK_DIR [-max_total_time=S | -runs=N] [LIBFUZZER_FLAGS...]
set -euo pipefail
BUILD=$1 SOURCE=$2 WORK=$3
shift 3
LIMIT=("$@")
((${#LIMIT[@]})) || LIMIT=(-max_total_time=30)

mkdir -p "$WORK/corpus/json" "$WORK/corpus/proto" "$WORK/artifacts"
cases=("$SOURCE"/tests/data/*.json)
for f in "${cases[@]}"; do cp "$f" "$WORK/corpus/json/$(basename "$(dirname "$f")")-$(basename "$f")"; done
"$BUILD/tests/fuzz/ccr_fuzz_proto_seeds" "$WORK/corpus/proto" "${cases[@]}"

status=0
for target in case_json_fuzz case_proto_fuzz; do
  corpus=$WORK/corpus/${target#case_}
  corpus=${corpus%_fuzz}
  echo "== $target ${LIMIT[*]}"
  # One worker: the machine has two cores and the build or other tests may be
  # running. Inputs up to 64 KiB (a case with long shape requests is larger
  # than the default 4 KiB), 10 s per input at most.
  if ! ASAN_OPTIONS=detect_leaks=1:allocator_may_return_null=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
    "$BUILD/tests/fuzz/$target" -max_len=65536 -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
    -artifact_prefix="$WORK/artifacts/$target-" "${LIMIT[@]}" "$corpus" 2>"$WORK/$target.log"; then
    status=1
    tail -60 "$WORK/$target.log"
  fi
  grep -E "stat::number_of_executed_units|stat::new_units_added|Done [0-9]+ runs" "$WORK/$target.log" || true
done
exit "$status"
