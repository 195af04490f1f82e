#!/usr/bin/env bash
# The README's test command (and what CI runs, through .ci/run): on a fresh
# Debian 12 machine, install the dependencies, then
#   1. check the formatting of the project's own C/C++ sources (clang-format),
#   2. build Release into build/ and run every test (ctest),
#   3. build the libFuzzer targets with clang into build-fuzz/ and run each for
#      a bounded time (CCR_FUZZ_SECONDS, default 20),
#   4. build with AddressSanitizer + UndefinedBehaviorSanitizer into build-asan/
#      and run every test again, with CCR_SANITIZER_BUILD=1 in the environment,
#   5. with CCR_TSAN_STAGE=1, build the server, DDS and web tests with
#      ThreadSanitizer into build-tsan/ and run them (ctest label tsan).
# A failing stage does not stop the independent ones; a summary comes at the end
# and the exit status is non-zero if anything failed.
#
#   deploy/test.sh [CTEST_ARGS...]     # e.g. deploy/test.sh -R Solver
#
# Environment:
#   CCR_JOBS              build parallelism (default 2, the CI machine's cores)
#   CCR_TSAN_STAGE        1: run the ThreadSanitizer stage (default 0, skipped)
#   CTEST_PARALLEL_LEVEL  ctest's own: tests run at once (default 2, the CI machine's cores;
#                         the sanitizer run takes 90 s instead of 175 s; 1 runs one at a time)
#
# For test authors: under the sanitizer run CCR_SANITIZER_BUILD=1 is set (the solver
# runs 10-30 times slower there), so a long test should shorten itself when it sees it;
# a test labelled `no_sanitizer` (ctest LABELS property) is left out of that run.
# Tests run two at a time, so none may rely on having a core to itself.
# The whole script must stay under 30 minutes on 2 cores (CI allows 90; the
# rest is headroom for a slow host). The Release run includes the container
# test (tests/deploy/container_test.py): an image from the install tree of
# that build on a cached Debian base, not a compile inside the image.
set -uo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$ROOT"

JOBS=${CCR_JOBS:-2}
export CTEST_PARALLEL_LEVEL=${CTEST_PARALLEL_LEVEL:-2}
CTEST_ARGS=("$@")
SCRIPT_START=$SECONDS

SUMMARY=()      # one line per stage
FAILED=()       # names of failed stages

record() {  # record NAME STATUS SECONDS
  SUMMARY+=("$(printf '%-22s %-34s %5ss' "$1" "$2" "$3")")
  if [[ "$2" == FAIL* ]]; then FAILED+=("$1"); fi
}

# run_stage NAME COMMAND...: runs the command, records PASS/FAIL and its time.
run_stage() {
  local name=$1
  shift
  local start=$SECONDS
  echo
  echo "==================== $name ===================="
  if "$@"; then
    record "$name" PASS $((SECONDS - start))
    return 0
  else
    local rc=$?
    record "$name" "FAIL (exit $rc)" $((SECONDS - start))
    return 1
  fi
}

skip_stage() {  # skip_stage NAME REASON
  record "$1" "SKIPPED ($2)" 0
}

print_summary() {
  local total=$((SECONDS - SCRIPT_START))
  echo
  echo "==================== summary ===================="
  printf '%s\n' "${SUMMARY[@]}"
  printf 'total: %dm%02ds' $((total / 60)) $((total % 60))
  if ((total > 1800)); then printf "  (over the 30 min budget)"; fi
  echo
  if ((${#FAILED[@]} == 0)); then
    echo "RESULT: PASS"
  else
    local list
    list=$(printf '%s, ' "${FAILED[@]}")
    echo "RESULT: FAIL (${list%, })"
  fi
}

# ---- stage: formatting ------------------------------------------------------
# The project's own sources: tracked files (plus new, not ignored ones when run in
# a working copy); generated code lives in build*/ and is never checked.
list_own_sources() {
  local patterns=('*.cpp' '*.cc' '*.c' '*.hpp' '*.h')
  if git -C "$ROOT" rev-parse --is-inside-work-tree >/dev/null 2>&1; then
    git -C "$ROOT" ls-files --cached --others --exclude-standard -- "${patterns[@]}" |
      grep -Ev '^build[^/]*/' | sort -u
  else
    find . \( -path ./.git -o -path './build*' \) -prune -o -type f \
      \( -name '*.cpp' -o -name '*.cc' -o -name '*.c' -o -name '*.hpp' -o -name '*.h' \) -print |
      sed 's|^\./||' | sort
  fi
}

format_check() {
  local files=() unformatted=() f
  mapfile -t files < <(list_own_sources)
  local checked=0
  for f in "${files[@]}"; do
    [[ -f "$f" ]] || continue  # tracked but deleted in the working copy
    checked=$((checked + 1))
    if ! clang-format --style=file --dry-run --Werror "$f" >/dev/null 2>&1; then
      unformatted+=("$f")
    fi
  done
  if ((${#unformatted[@]} > 0)); then
    echo "clang-format: ${#unformatted[@]} of $checked file(s) are not formatted:"
    printf '  %s\n' "${unformatted[@]}"
    echo "fix with: clang-format -i ${unformatted[*]}"
    echo "first differences:"
    clang-format --style=file --dry-run "${unformatted[0]}" 2>&1 | head -20
    return 1
  fi
  echo "clang-format: all $checked file(s) formatted ($(clang-format --version))"
}

# ---- stages: configure, build, test ------------------------------------------
configure() {  # configure BUILD_DIR CMAKE_ARGS...
  local dir=$1
  shift
  local generator=()
  # Keep the generator of an existing build directory (cmake refuses to switch).
  [[ -f "$dir/CMakeCache.txt" ]] || generator=(-G Ninja)
  cmake -S "$ROOT" -B "$dir" "${generator[@]}" "$@"
}

build() {  # build BUILD_DIR
  cmake --build "$1" -j "$JOBS"
}

run_tests() {  # run_tests BUILD_DIR EXTRA_CTEST_ARGS...
  local dir=$1
  shift
  ctest --test-dir "$dir" --output-on-failure --no-tests=error "$@" "${CTEST_ARGS[@]}"
}

# configure_build_test LABEL BUILD_DIR CTEST_EXTRA -- CMAKE_ARGS...
# A failed configure or build skips that build's tests (they could not run).
configure_build_test() {
  local label=$1 dir=$2 ctest_extra=()
  shift 2
  while [[ $# -gt 0 && "$1" != -- ]]; do
    ctest_extra+=("$1")
    shift
  done
  shift  # the --
  if run_stage "$label: configure" configure "$dir" "$@"; then
    if run_stage "$label: build" build "$dir"; then
      run_stage "$label: ctest" run_tests "$dir" "${ctest_extra[@]}"
    else
      skip_stage "$label: ctest" "build failed"
    fi
  else
    skip_stage "$label: build" "configure failed"
    skip_stage "$label: ctest" "configure failed"
  fi
}

# ---- the run ----------------------------------------------------------------
if ! run_stage "install deps" "$ROOT/deploy/install-deps.sh"; then
  print_summary
  exit 1
fi

run_stage "clang-format" format_check

configure_build_test "release" build -- \
  -DCMAKE_BUILD_TYPE=Release -DCCR_SANITIZE=OFF -DCCR_BUILD_TESTS=ON

# Fuzzing, bounded: the libFuzzer targets of tests/fuzz (clang, with ASan and
# UBSan) over the case JSON parser and validator and over the wire message
# path, CCR_FUZZ_SECONDS (default 20) each from the reference cases. A long run:
#   tests/fuzz/run_fuzz.sh build-fuzz . build-fuzz/long -runs=1000000
fuzz_build() {
  configure build-fuzz -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_C_COMPILER=clang \
    -DCCR_FUZZ=ON -DCCR_BUILD_TESTS=OFF "-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O1 -g1" &&
    cmake --build build-fuzz -j "$JOBS" --target ccr_fuzzers
}
FUZZ_SECONDS=${CCR_FUZZ_SECONDS:-20}
if run_stage "fuzz: build" fuzz_build; then
  run_stage "fuzz: 2 x ${FUZZ_SECONDS} s" "$ROOT/tests/fuzz/run_fuzz.sh" "$ROOT/build-fuzz" "$ROOT" \
    "$ROOT/build-fuzz/fuzz-run" "-max_total_time=$FUZZ_SECONDS"
else
  skip_stage "fuzz: run" "build failed"
fi

# Sanitizer build at -O1 with line tables (-g1): reports name file:line, and on
# this code it both compiles about twice as fast as -O2 -g (the Eigen-heavy solver
# takes ~3 min at -O2 -g under ASan+UBSan on 2 cores) and runs no slower. Any
# report fails the test (no recovery, halt on error). The test code itself is
# compiled at -O0 there (tests/CMakeLists.txt): half the compile of its units, for
# a slower ctest. The variables stay exported to the end: only the TSan run
# (as slow, and wanting CCR_SANITIZER_BUILD too) comes after this build.
export CCR_SANITIZER_BUILD=1
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:check_initialization_order=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
configure_build_test "asan+ubsan" build-asan -LE no_sanitizer -- \
  -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCCR_SANITIZE=ON -DCCR_BUILD_TESTS=ON -DCCR_BUILD_BENCHMARKS=OFF \
  "-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O1 -g1 -DNDEBUG" "-DCMAKE_C_FLAGS_RELWITHDEBINFO=-O1 -g1 -DNDEBUG"

# ThreadSanitizer (CCR_TSAN_STAGE=1 deploy/test.sh): data races between
# gRPC's threads, the solver pool, Cyclone DDS's receive threads, the DDS
# bridge's worker and the web thread, in the tests that run them (ctest label
# tsan: the server, DDS and web tests, and the ccrd, ccr and simulator
# processes they start, built with TSan too). Only those executables are built
# (TSan cannot share a process with ASan, so this is a build of its own). Any
# report fails (halt_on_error, exit 66). Opt-in, because Debian's gRPC is not
# instrumented: its callback API hands every call's objects between threads
# inside libgrpc (absl::Mutex on futexes, atomics), which TSan cannot see, so
# each call's reactor and messages look raced between the thread that made
# them and the one that finishes them; docs/operations.md says what a clean
# run needs. ignore_noninstrumented_modules: libc calls made from inside
# uninstrumented libraries (memcpy, epoll) are theirs, not ccr's accesses.
tsan_build() {
  configure build-tsan -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCCR_TSAN=ON -DCCR_BUILD_TESTS=ON -DCCR_BUILD_BENCHMARKS=OFF \
    "-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O1 -g1 -DNDEBUG" "-DCMAKE_C_FLAGS_RELWITHDEBINFO=-O1 -g1 -DNDEBUG" &&
    cmake --build build-tsan -j "$JOBS" --target ccr_server_tests ccr_dds_tests ccr_web_tests
}
if [[ "${CCR_TSAN_STAGE:-0}" == 1 ]]; then
  export TSAN_OPTIONS=${TSAN_OPTIONS:-ignore_noninstrumented_modules=1:halt_on_error=1:exitcode=66:second_deadlock_stack=1:suppressions=$ROOT/tests/tsan.supp}
  if run_stage "tsan: build" tsan_build; then
    run_stage "tsan: ctest" run_tests build-tsan -L tsan
  else
    skip_stage "tsan: ctest" "build failed"
  fi
else
  skip_stage "tsan" "CCR_TSAN_STAGE=1 runs it"
fi

print_summary
((${#FAILED[@]} == 0))
