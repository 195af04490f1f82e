#!/usr/bin/env bash
# The README's run command: on a fresh Debian 12 machine, install the
# dependencies, build Release into build/ and run the main job. For now that is
# the in-process solve of the paper's case (supportive framework); it will become
# the ccrd server once that lands.
#
#   deploy/run.sh [EXTRA_ARGS...]    # e.g. deploy/run.sh --shape-points 11
#
# Extra arguments go to `ccr solve` after the case file. Installation and build
# output goes to stderr, so stdout is exactly the result JSON, and the exit
# status is ccr's (0 converged, 3 not converged, 2 bad input).
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
JOBS=${CCR_JOBS:-2}

{
  "$ROOT/deploy/install-deps.sh"
  generator=()
  # Keep the generator of an existing build directory (cmake refuses to switch).
  [[ -f "$ROOT/build/CMakeCache.txt" ]] || generator=(-G Ninja)
  cmake -S "$ROOT" -B "$ROOT/build" "${generator[@]}" -DCMAKE_BUILD_TYPE=Release -DCCR_SANITIZE=OFF
  cmake --build "$ROOT/build" -j "$JOBS" --target ccr
} >&2

exec "$ROOT/build/ccr" solve "$ROOT/tests/data/paper-supportive.json" "$@"
